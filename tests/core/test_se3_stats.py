"""Tests for pipeline.core.se3_stats: exact cases, symmetries, robustness to gross outliers, spread, input checks."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.geometry import (
    euler_xyz_to_matrix,
    make_transform,
    matrix_to_quaternion_xyzw,
    quaternion_xyzw_to_matrix,
    rotation_angle,
)
from pipeline.core.se3_stats import robust_mean_se3, so3_exp, so3_log

T_TRUE = make_transform(euler_xyz_to_matrix(-1.52, 0.03, -1.58), [0.05, -0.17, -0.12])  # a RELLIS-like T_cam_lidar


def _perturbation(xi: np.ndarray) -> np.ndarray:
    """``E(xi) = [[Exp(phi), rho], [0, 1]]`` of decoupled coordinates ``xi = [rho (m), phi (rad)]``."""
    return make_transform(so3_exp(np.asarray(xi[3:])), xi[:3])


def random_rigid(rng: np.random.Generator) -> np.ndarray:
    return make_transform(euler_xyz_to_matrix(*rng.uniform(-np.pi, np.pi, 3)), rng.normal(0, 1, 3))


def _naive_mean(transforms: np.ndarray) -> np.ndarray:
    """Sign-aligned average of the quaternions, normalised, and the mean translation."""
    q = np.stack([matrix_to_quaternion_xyzw(T[:3, :3]) for T in transforms])
    q *= np.where(q @ q[0] < 0, -1.0, 1.0)[:, None]
    return make_transform(quaternion_xyzw_to_matrix(q.mean(axis=0)), transforms[:, :3, 3].mean(axis=0))


def _error(T: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """(translation m, geodesic angle rad) of ``T @ inv(reference)``."""
    E = T @ np.linalg.inv(reference)
    return float(np.linalg.norm(E[:3, 3])), rotation_angle(E[:3, :3])


# ---------------------------------------------------------------------------------------------- SO(3) helpers
def test_so3_log_inverts_exp_at_all_angles(rng):
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([[0.0, 1e-14, 1e-8, 1e-3], rng.uniform(0, np.pi, 190), np.pi - np.array([1e-9, 1e-6, 1e-3,
                                                                                                     0.1, 0.3, 0.5])])
    phi = axes * angles[:, None]
    back = so3_log(so3_exp(phi))
    np.testing.assert_allclose(back, phi, atol=1e-8)
    R = so3_exp(phi)
    np.testing.assert_array_equal(so3_log(np.swapaxes(R, 1, 2)), -so3_log(R))


# ---------------------------------------------------------------------------------------------- exact cases
def test_identical_transforms_give_that_transform_and_zero_spread():
    est = robust_mean_se3(np.stack([T_TRUE] * 7))
    np.testing.assert_allclose(est.T, T_TRUE, atol=1e-12)
    assert est.inliers.all() and est.inlier_fraction == 1.0
    np.testing.assert_allclose(est.spread_translation_cm, 0.0, atol=1e-9)
    np.testing.assert_allclose(est.spread_rotation_deg, 0.0, atol=1e-9)


def test_single_transform():
    est = robust_mean_se3(T_TRUE[None])
    np.testing.assert_array_equal(est.T, T_TRUE)
    assert est.inliers.tolist() == [True] and est.inlier_fraction == 1.0 and est.iterations == 0
    np.testing.assert_array_equal(est.spread_translation_cm, 0.0)
    np.testing.assert_array_equal(est.spread_rotation_deg, 0.0)


def test_two_frame_symmetric_case_averages_to_the_middle():
    """Errors +xi and -xi (every axis non-zero) cancel exactly; the spread is |xi| per axis."""
    xi = np.array([0.03, -0.02, 0.05, np.deg2rad(1.5), np.deg2rad(-0.7), np.deg2rad(2.0)])
    est = robust_mean_se3(np.stack([_perturbation(xi) @ T_TRUE, _perturbation(-xi) @ T_TRUE]))
    np.testing.assert_allclose(est.T, T_TRUE, atol=1e-12)
    assert est.inliers.all()
    np.testing.assert_allclose(est.spread_translation_cm, 100 * np.abs(xi[:3]), rtol=1e-9)
    np.testing.assert_allclose(est.spread_rotation_deg, np.rad2deg(np.abs(xi[3:])), rtol=1e-9)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rotations_plus_minus_about_one_axis_average_to_exactly_the_identity(axis):
    a = np.deg2rad(12.0)
    angles = np.zeros(3)
    angles[axis] = a
    est = robust_mean_se3(np.stack([make_transform(euler_xyz_to_matrix(*angles), np.zeros(3)),
                                    make_transform(euler_xyz_to_matrix(*-angles), np.zeros(3))]))
    np.testing.assert_array_equal(est.T, np.eye(4))
    expected = np.zeros(3)
    expected[axis] = 12.0
    np.testing.assert_allclose(est.spread_rotation_deg, expected, rtol=1e-12)


# ---------------------------------------------------------------------------------------------- symmetries
def _with_outliers(rng: np.random.Generator, n: int = 30, n_out: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """``n`` estimates of T_TRUE, ``n_out`` of them 30 deg off. The inlier noise is uniform (bounded at 1.7 sigma, sigma
    1 cm / 0.3 deg), so no inlier is near the 3-sigma boundary and the inlier set is a property of the method, not
    of the seed."""
    half = np.sqrt(3.0) * np.array([0.01] * 3 + [np.deg2rad(0.3)] * 3)
    xi = rng.uniform(-half, half, (n, 6))
    out = rng.choice(n, n_out, replace=False)
    xi[out, :3] += rng.normal(0, 0.1, (n_out, 3))
    xi[out, 3:] += np.deg2rad(30.0) * np.array([0.2, -0.3, 0.93]) / np.linalg.norm([0.2, -0.3, 0.93])
    return np.stack([_perturbation(x) @ T_TRUE for x in xi]), out


def test_change_of_lidar_frame_moves_the_result_exactly(rng):
    """``T_i -> T_i @ G`` (any rigid G) leaves every residual unchanged: the result is ``T @ G``."""
    transforms, _ = _with_outliers(rng)
    base = robust_mean_se3(transforms)
    for _ in range(3):
        G = random_rigid(rng)
        moved = robust_mean_se3(transforms @ G)
        np.testing.assert_allclose(moved.T, base.T @ G, atol=1e-9)
        np.testing.assert_array_equal(moved.inliers, base.inliers)
        np.testing.assert_allclose(moved.spread_rotation_deg, base.spread_rotation_deg, atol=1e-9)


def test_rotation_of_the_camera_frame_moves_the_result_exactly(rng):
    """``T_i -> G @ T_i`` with a rotation G rotates every residual by G: the result is ``G @ T`` (same inliers)."""
    transforms, _ = _with_outliers(rng)
    base = robust_mean_se3(transforms)
    for _ in range(3):
        G = make_transform(euler_xyz_to_matrix(*rng.uniform(-np.pi, np.pi, 3)), np.zeros(3))
        moved = robust_mean_se3(G @ transforms)
        np.testing.assert_array_equal(moved.inliers, base.inliers)
        np.testing.assert_allclose(moved.T, G @ base.T, atol=1e-9)


def test_moving_the_camera_origin_is_not_an_exact_symmetry_but_stays_close(rng):
    """``G`` with a translation turns rotation errors into translation errors (see the module docstring):
    the result still moves by G to well within the noise (1 cm, 0.3 deg) for a 0.5 m shift."""
    transforms, _ = _with_outliers(rng)
    base = robust_mean_se3(transforms)
    G = make_transform(euler_xyz_to_matrix(0.3, -0.2, 0.5), [0.5, -0.3, 0.2])
    dt, dr = _error(robust_mean_se3(G @ transforms).T, G @ base.T)
    assert dt < 1e-3 and dr < np.deg2rad(0.02), (dt, np.rad2deg(dr))


# ---------------------------------------------------------------------------------------------- robustness
def test_gross_outliers_are_flagged_exactly_and_do_not_move_the_estimate(rng):
    """20 % of the frames 30 deg off (one consistent wrong answer): the robust mean stays at the truth, flags exactly
    those frames, while the naive quaternion average is pulled about 6 deg away."""
    n = 40
    transforms, out = _with_outliers(rng, n, n // 5)

    est = robust_mean_se3(transforms)
    expected = np.ones(n, bool)
    expected[out] = False
    np.testing.assert_array_equal(est.inliers, expected)
    assert est.inlier_fraction == pytest.approx(0.8)
    dt, dr = _error(est.T, T_TRUE)
    assert dt < 0.005 and dr < np.deg2rad(0.15), (dt, np.rad2deg(dr))

    naive_dt, naive_dr = _error(_naive_mean(transforms), T_TRUE)
    assert naive_dr > np.deg2rad(4.0), np.rad2deg(naive_dr)


def test_no_consensus_gives_zero_inliers_and_nan_spread():
    """Six frames, each far off on a different axis: none is an inlier."""
    xi = np.eye(6) * np.array([0.5, 0.5, 0.5, 0.5, 0.5, 0.5])
    est = robust_mean_se3(np.stack([_perturbation(x) @ T_TRUE for x in xi]))
    assert est.inlier_fraction == 0.0 and not est.inliers.any()
    assert np.isnan(est.spread_translation_cm).all() and np.isnan(est.spread_rotation_deg).all()
    assert np.isfinite(est.T).all()


def test_spread_matches_the_noise_sigma(rng):
    sigma_m, sigma_deg = np.array([0.02, 0.01, 0.04]), np.array([0.5, 0.2, 1.0])
    xi = np.concatenate([rng.normal(0, sigma_m, (300, 3)), rng.normal(0, np.deg2rad(sigma_deg), (300, 3))], axis=1)
    est = robust_mean_se3(np.stack([_perturbation(x) @ T_TRUE for x in xi]))
    assert est.inlier_fraction > 0.95
    np.testing.assert_allclose(est.spread_translation_cm, 100 * sigma_m, rtol=0.3)
    np.testing.assert_allclose(est.spread_rotation_deg, sigma_deg, rtol=0.3)
    dt, dr = _error(est.T, T_TRUE)
    assert dt < 0.01 and dr < np.deg2rad(0.15)
    print(f"spread {est.spread_translation_cm.round(2)} cm (sigma {100 * sigma_m}), "
          f"{est.spread_rotation_deg.round(3)} deg (sigma {sigma_deg}); iterations {est.iterations}")


# ---------------------------------------------------------------------------------------------- input checks
def test_empty_input_raises():
    with pytest.raises(ValueError, match="n = 0"):
        robust_mean_se3(np.zeros((0, 4, 4)))


@pytest.mark.parametrize("shape", [(4, 4), (3, 3, 3), (2, 3, 4)])
def test_wrong_shape_raises(shape):
    with pytest.raises(ValueError, match=r"\(n, 4, 4\)"):
        robust_mean_se3(np.zeros(shape))


def test_non_finite_input_raises_naming_the_frame():
    transforms = np.stack([T_TRUE] * 4)
    transforms[2, 0, 3] = np.nan
    with pytest.raises(ValueError, match=r"transforms \[2\] have non-finite"):
        robust_mean_se3(transforms)


@pytest.mark.parametrize(
    "edit, what",
    [
        (lambda T: T.__setitem__((slice(0, 3), slice(0, 3)), 1.01 * T[:3, :3]), r"R\^T R - I"),
        (lambda T: T.__setitem__((slice(0, 3), 0), -T[:3, 0]), r"det\(R\) - 1"),
        (lambda T: T.__setitem__((3, 0), 0.5), r"bottom row"),
    ],
)
def test_non_rigid_input_raises_naming_what_is_wrong(edit, what):
    transforms = np.stack([T_TRUE] * 3)
    edit(transforms[1])
    with pytest.raises(ValueError, match=rf"transforms \[1\] are not rigid: \|{what}"):
        robust_mean_se3(transforms)


@pytest.mark.parametrize("kwargs", [{"outlier_sigmas": 0.0}, {"max_iterations": 0}, {"tol": 0.0}])
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError, match="outlier_sigmas > 0"):
        robust_mean_se3(np.stack([T_TRUE] * 3), **kwargs)
