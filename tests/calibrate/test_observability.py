"""Observability from the curvature of the drive's score: a sideways offset and a turn about the vertical axis that
shift the image alike are uncertain together at one depth and separate with a second depth."""

from __future__ import annotations

import numpy as np

from pipeline.calibrate.axis_hold import correction_of, hold, moved
from pipeline.calibrate.edge_score import edge_map
from pipeline.calibrate.observability import curvature_observability, finite_difference_steps, observability
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import euler_xyz_to_matrix, make_transform

CAMERA = PinholeCamera.from_intrinsics(300.0, 300.0, 159.5, 119.5, None, 320, 240)
SIGMA_PX = 3.0
NOISE = np.array([0.80, 0.80, 0.81, 0.79])  # the views' scores: the noise of their mean is 0.004


def _scene(boxes: list[tuple[int, int, int, int, float]]) -> list:
    """Four noisy scans of white rectangles on black, ``(u0, u1, v0, v1, depth_m)``: the image and LiDAR points on a
    0.2-pixel grid over each rectangle at its depth (camera frame = LiDAR frame)."""
    image = np.zeros((CAMERA.height, CAMERA.width, 3), np.uint8)
    points = []
    for u0, u1, v0, v1, depth in boxes:
        image[v0:v1, u0:u1] = 255
        u, v = np.meshgrid(np.arange(u0 - 0.4, u1 - 0.5, 0.35), np.arange(v0 - 0.4, v1 - 0.5, 1.3))
        rays = np.stack([(u.ravel() - CAMERA.cx) / CAMERA.fx, (v.ravel() - CAMERA.cy) / CAMERA.fy,
                         np.ones(u.size)], axis=1)
        points.append(rays * depth)
    edges = edge_map(image, sigma_px=SIGMA_PX, profile="gaussian")
    rng = np.random.default_rng(2)
    cloud = np.concatenate(points)
    return [(edges, (cloud + rng.normal(0, 0.001, cloud.shape)).astype(np.float32)) for _ in range(4)]


def _sideways_correlation(H: np.ndarray) -> float:
    return float(H[0, 4] / np.sqrt(H[0, 0] * H[4, 4]))


def test_moved_and_correction_of_are_inverse_and_hold_zeroes_axes() -> None:
    T = make_transform(euler_xyz_to_matrix(-1.5, 0.1, -1.6), [0.2, -0.1, 0.4])
    delta = np.array([0.05, -0.02, 0.1, 0.01, -0.02, 0.03])
    np.testing.assert_allclose(correction_of(T, moved(T, delta)), delta, atol=1e-12)
    keep = np.array([True, False, True, False, True, True])
    np.testing.assert_allclose(correction_of(T, hold(T, moved(T, delta), keep)), np.where(keep, delta, 0), atol=1e-12)


def test_steps_move_the_image_by_a_third_of_the_fall_off() -> None:
    steps = finite_difference_steps(_scene([(100, 220, 70, 150, 2.0)]), CAMERA, np.eye(4), SIGMA_PX)
    np.testing.assert_allclose(steps, [2 / 300] * 3 + [1 / 300] * 3, rtol=1e-2)  # 1 px: 1/300 rad, 2/300 m at 2 m


def test_at_one_depth_the_sideways_offset_and_the_vertical_turn_are_one_unknown() -> None:
    result = observability(_scene([(100, 220, 70, 150, 2.0)]), CAMERA, np.eye(4), NOISE, SIGMA_PX)
    assert result.evaluations == 73 and result.sigma == np.std(NOISE, ddof=1) / 2
    H = result.hessian
    assert H[0, 0] < 0 and H[4, 4] < 0 and abs(_sideways_correlation(H)) > 0.85
    x_alone = np.sqrt(2 * result.sigma / -H[0, 0])
    assert result.std[0] > 10 * x_alone  # judged together, x is known far worse than its own curvature says
    keep = result.observable(0.05, np.deg2rad(0.5))
    assert not keep[0] and not keep[4]  # neither within 5 cm / 0.5 deg (measured 7.0 cm, 1.1 deg)


def test_a_second_depth_separates_them() -> None:
    one = observability(_scene([(100, 220, 70, 150, 2.0)]), CAMERA, np.eye(4), NOISE, SIGMA_PX)
    two = observability(_scene([(40, 120, 70, 150, 2.0), (200, 280, 70, 150, 8.0)]), CAMERA, np.eye(4), NOISE,
                        SIGMA_PX)
    assert abs(_sideways_correlation(two.hessian)) < abs(_sideways_correlation(one.hessian))
    keep = two.observable(0.05, np.deg2rad(0.5))
    assert keep[0] and keep[4]  # x and pitch both within 5 cm / 0.5 deg with the parallax of two depths


def test_the_stencil_scored_in_one_batch_gives_the_same_curvature_as_one_by_one() -> None:
    A = np.diag([1.0, 2.0, 0.5, 30.0, 20.0, 10.0])
    A[0, 4] = A[4, 0] = 2.0
    target = np.array([0.05, -0.03, 0.01, 0.01, 0.0, -0.02])

    def score(T: np.ndarray) -> float:
        e = correction_of(np.eye(4), T) - target
        return -float(e @ A @ e)

    batches = []

    def score_many(Ts: np.ndarray) -> np.ndarray:
        batches.append(len(Ts))
        return np.array([score(T) for T in Ts])

    steps = np.full(6, 0.01)
    axes = np.array([True, True, False, True, True, True])
    one_by_one = curvature_observability(score, np.eye(4), steps, 1e-3, axes)
    batched = curvature_observability(score, np.eye(4), steps, 1e-3, axes, score_many)
    assert batches == [1 + 2 * 5 + 4 * 10] and batched.evaluations == one_by_one.evaluations == batches[0]
    np.testing.assert_array_equal(batched.hessian, one_by_one.hessian)
    np.testing.assert_array_equal(batched.gradient, one_by_one.gradient)
    np.testing.assert_array_equal(batched.std, one_by_one.std)
    np.testing.assert_allclose(batched.hessian[np.ix_(axes, axes)], -2 * A[np.ix_(axes, axes)], atol=1e-6)
