"""Tests for pipeline.calibrate.edge_score: the edge map, the depth edges, and that the score prefers the true extrinsic
on an exact synthetic scene, on the synthetic world and (when present) on real RELLIS-3D and KITTI frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.calibrate.edge_score import (
    _nearest_along,
    alignment_score,
    depth_discontinuities,
    drive_score,
    edge_distance,
    edge_fall_off,
    edge_map,
    edge_sigma_px,
    sample_bilinear,
)
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import (
    euler_xyz_to_matrix,
    invert_transform,
    make_transform,
    sample_perturbation,
    transform_points,
)
from pipeline.io import rellis_files as rf
from pipeline.synth.rig import T_base_os1, rellis_camera, sample_rig
from pipeline.synth.scene import SceneParams, generate_scene
from pipeline.synth.sensors import LIDAR_MODELS, render_camera, scan_lidar
from tests.calibrate.real_drives import read_kitti_frame

# ---------------------------------------------------------------------------------------------- the rectangle scene
# A pinhole camera looking at a far plane with a nearer rectangle in front of it; the image is a white rectangle on
# black exactly where the near rectangle projects (its boundaries at pixel boundaries: columns 100-219, rows 70-149).
CAMERA = PinholeCamera.from_intrinsics(300.0, 300.0, 159.5, 119.5, None, 320, 240)
Z_NEAR = 2.0
U0, U1, V0, V1 = 99.5, 219.5, 69.5, 149.5  # the rectangle's pixel boundaries


def rectangle_image() -> np.ndarray:
    image = np.zeros((CAMERA.height, CAMERA.width, 3), np.uint8)
    image[70:150, 100:220] = 255
    return image


def _scan_rays(step_az_deg: float = 0.1, step_el_deg: float = 0.4) -> np.ndarray:
    """A LiDAR-like grid of rays (columns every 0.1 deg, rings every 0.4 deg), scaled to z = 1."""
    az, el = np.meshgrid(np.deg2rad(np.arange(-30, 30, step_az_deg)), np.deg2rad(np.arange(-22, 22, step_el_deg)))
    return np.stack([np.tan(az), np.tan(el), np.ones_like(az)], axis=-1).reshape(-1, 3)


def rectangle_points(z_far: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Points of the scene (camera frame) and the mask of those on the near rectangle; ``z_far=None``: no plane."""
    rays = _scan_rays()
    u = CAMERA.fx * rays[:, 0] + CAMERA.cx
    v = CAMERA.fy * rays[:, 1] + CAMERA.cy
    near = (u >= U0) & (u < U1) & (v >= V0) & (v < V1)
    if z_far is None:
        return rays[near] * Z_NEAR, np.ones(int(near.sum()), bool)
    return rays * np.where(near, Z_NEAR, z_far)[:, None], near


# ---------------------------------------------------------------------------------------------- edge map
def test_edge_map_of_a_step_is_one_on_the_edge_and_decays_exponentially():
    image = np.zeros((60, 80), np.uint8)
    image[:, 40:] = 200
    edges = edge_map(image, sigma_px=4.0)
    assert edges.dtype == np.float32 and edges.shape == (60, 80)
    assert edges.min() >= 0.0 and edges.max() == 1.0
    middle = edges[10:50]
    (on_edge,) = np.nonzero((middle == 1.0).all(axis=0))
    assert on_edge.size == 1 and on_edge[0] in (39, 40), on_edge
    k = np.abs(np.arange(80) - on_edge[0])
    np.testing.assert_allclose(middle, np.broadcast_to(np.exp(-k / 4.0), middle.shape), atol=1e-5)


def test_edge_map_without_edges_is_zero():
    assert not edge_map(np.full((40, 50, 3), 90, np.uint8)).any()
    noise = np.random.default_rng(0).integers(100, 103, (40, 50, 3)).astype(np.uint8)  # +-1 grey level: no edge
    assert not edge_map(noise).any()


def test_the_edge_map_is_the_fall_off_of_the_edge_distance_and_none_without_edges():
    image = np.zeros((60, 80), np.uint8)
    image[:, 40:] = 200
    distance = edge_distance(image)
    assert distance.dtype == np.float32 and distance.min() == 0.0
    for profile in ("exponential", "gaussian"):
        np.testing.assert_array_equal(edge_map(image, sigma_px=4.0, profile=profile),
                                      edge_fall_off(distance, 4.0, profile))
    flat = edge_distance(np.full((40, 50), 90, np.uint8))
    assert np.isinf(flat).all() and not edge_fall_off(flat, 3.0, "gaussian").any()
    with pytest.raises(ValueError, match="profile must be 'exponential' or 'gaussian'"):
        edge_fall_off(distance, 4.0, "box")


def test_calibrate_edge_fall_off_is_width_over_160_and_at_least_3_px():
    assert edge_sigma_px(PinholeCamera.from_intrinsics(1000.0, 1000.0, 959.5, 599.5, None, 1920, 1200)) == 12.0
    assert edge_sigma_px(CAMERA) == 3.0  # 320 / 160 = 2 px, raised to 3


def test_bilinear_samples_interpolate_between_pixel_centres_and_replicate_the_border():
    edges = np.array([[0.0, 1.0, 2.0], [10.0, 11.0, 12.0]], np.float32)
    uv = np.array([[0.5, 0.0], [1.0, 0.5], [0.25, 0.75], [-3.0, 0.0], [2.0, 9.0]])
    np.testing.assert_allclose(sample_bilinear(edges, uv), [0.5, 6.0, 7.75, 0.0, 12.0], atol=1e-2)


@pytest.mark.parametrize(
    "image, kwargs, match",
    [
        (np.zeros((10, 10, 3), np.float32), {}, "uint8"),
        (np.zeros((10, 10, 4), np.uint8), {}, r"\(H, W, 3\)"),
        (np.zeros((10, 10), np.uint8), {"sigma_px": 0.0}, "sigma_px"),
    ],
)
def test_edge_map_rejects_bad_input(image, kwargs, match):
    with pytest.raises(ValueError, match=match):
        edge_map(image, **kwargs)


# ---------------------------------------------------------------------------------------------- depth edges
def _boundary_pixel_points(points: np.ndarray) -> np.ndarray:
    """Pixel coordinates, sorted, of the points in the rectangle's first and last pixel columns (100 and 219)."""
    uv, _ = CAMERA.project(points)
    col = np.floor(uv[:, 0] + 0.5)
    return np.sort(uv[(col == 100) | (col == 219)], axis=0)


def test_depth_edges_are_the_near_side_of_the_silhouette():
    """Exactly the near-rectangle points in its left and right boundary pixels, on every scan line, weighted by the
    clipped relative jump."""
    for z_far, weight in ((6.0, 1.0), (3.0, 0.5)):
        points, near = rectangle_points(z_far)
        uv, w = depth_discontinuities(points, CAMERA)
        np.testing.assert_allclose(w, weight, rtol=1e-6)
        np.testing.assert_array_equal(np.sort(uv, axis=0), _boundary_pixel_points(points[near]))
    points, _ = rectangle_points(2.4)  # a 20 % jump is below the default 30 %
    assert depth_discontinuities(points, CAMERA)[1].size == 0


def test_depth_edges_against_no_return_and_not_at_the_image_border():
    """An object against the sky: its boundary points (beam lost beyond them) have weight 1; a plane that fills the
    view has no depth edge at the image border."""
    points, _ = rectangle_points(None)
    uv, w = depth_discontinuities(points, CAMERA)
    assert np.all(w == 1.0)
    np.testing.assert_array_equal(np.sort(uv, axis=0), _boundary_pixel_points(points))
    plane = _scan_rays() * 6.0
    assert depth_discontinuities(plane, CAMERA)[1].size == 0


def test_no_point_in_view_gives_nan():
    edges = edge_map(rectangle_image())
    points, _ = rectangle_points(6.0)
    behind = points * np.array([1.0, 1.0, -1.0])
    uv, w = depth_discontinuities(behind, CAMERA)
    assert uv.shape == (0, 2) and w.shape == (0,)
    assert np.isnan(alignment_score(edges, behind, CAMERA))
    assert np.isnan(alignment_score(edges, np.zeros((0, 3)), CAMERA))
    with pytest.raises(ValueError, match="shape"):
        alignment_score(edges[:, :-1], points, CAMERA)


# ---------------------------------------------------------------------------------------------- exact scene
def _axis_perturbations() -> list[tuple[str, np.ndarray]]:
    """+- 2, 5, 10, 20 cm along and +- 0.5, 1, 2, 3 deg about each camera axis."""
    out = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            for t in (0.02, 0.05, 0.10, 0.20):
                offset = np.zeros(3)
                offset[axis] = sign * t
                out.append((f"t{'xyz'[axis]} {sign * t * 100:+.0f} cm", make_transform(np.eye(3), offset)))
            for deg in (0.5, 1.0, 2.0, 3.0):
                angles = np.zeros(3)
                angles[axis] = np.deg2rad(sign * deg)
                out.append((f"r{'xyz'[axis]} {sign * deg:+.1f} deg", make_transform(euler_xyz_to_matrix(*angles),
                                                                                     np.zeros(3))))
    return out


def test_true_extrinsic_beats_every_perturbation_on_the_rectangle_scene():
    edges = edge_map(rectangle_image())
    points, _ = rectangle_points(6.0)
    true = alignment_score(edges, points, CAMERA)
    assert true > 0.8
    worse = {name: alignment_score(edges, transform_points(H, points), CAMERA) for name, H in _axis_perturbations()}
    assert all(score < true for score in worse.values()), {k: v for k, v in worse.items() if v >= true}


# ---------------------------------------------------------------------------------------------- synthetic world
@pytest.fixture(scope="module")
def synthetic_drive() -> tuple[list[tuple[np.ndarray, np.ndarray]], PinholeCamera, np.ndarray]:
    """Five frames of the synthetic world at 384 x 240 seen by the Velodyne 32-beam (as in pipeline.synth.drive:
    scan and image rendered at the same pose, so the rig's T_cam_vel is exact)."""
    rng = np.random.default_rng([2024, 7])
    scene = generate_scene(rng, SceneParams(path_length_m=80.0, path_margin_m=30.0, n_on_road=0.0))
    rig = sample_rig(rng)
    camera = rellis_camera(384, 240)
    rays = camera.pixel_grid_rays()
    frames = []
    for i in range(5):
        T_world_os1 = scene.sample_vehicle_pose(rng, station=10.0 + 12.0 * i, lateral_sigma_m=0.0,
                                                yaw_sigma_rad=0.0, clearance_m=0.0) @ T_base_os1(1.8)
        scan = scan_lidar(scene, LIDAR_MODELS["vel"], T_world_os1 @ rig.T_os1_vel, rng)
        image = render_camera(scene, rays, T_world_os1 @ rig.T_os1_cam, rng).image_bgr
        frames.append((edge_map(image), scan.points[scan.valid, :3]))
    return frames, camera, rig.T_cam_vel


def _perturbed_scores(frames, camera, T, seed: int, scale: float, n: int = 10) -> np.ndarray:
    """Drive scores at ``n`` perturbations ``H @ T`` drawn within ``scale`` x (3 deg, 15 cm) per axis."""
    rng = np.random.default_rng(seed)
    return np.array([drive_score(frames, camera, sample_perturbation(rng, np.deg2rad(3.0 * scale), 0.15 * scale)[0]
                                 @ T) for _ in range(n)])


def test_synthetic_world_true_extrinsic_beats_perturbations(synthetic_drive):
    frames, camera, T = synthetic_drive
    true = drive_score(frames, camera, T)
    perturbed = _perturbed_scores(frames, camera, T, seed=1, scale=1.0)
    beaten = int((true > perturbed).sum())
    print(f"synthetic world: true {true:.3f}, perturbed (3 deg / 15 cm) {np.round(perturbed, 3)}; "
          f"true beats {beaten}/10")
    assert beaten >= 8


def test_synthetic_world_score_decreases_with_the_perturbation_size(synthetic_drive):
    frames, camera, T = synthetic_drive
    true = drive_score(frames, camera, T)
    means = [float(_perturbed_scores(frames, camera, T, seed=2, scale=s).mean()) for s in (0.1, 0.25, 0.5, 1.0)]
    print(f"synthetic world: true {true:.3f}; mean at 0.3/0.75/1.5/3 deg (1.5/3.75/7.5/15 cm) {np.round(means, 3)}")
    assert true > means[0] > means[1] > means[2] > means[3]


def test_drive_score_is_the_mean_over_the_frames_where_the_score_is_defined(synthetic_drive):
    frames, camera, T = synthetic_drive
    scores = [alignment_score(e, transform_points(T, xyz.astype(np.float64)), camera) for e, xyz in frames[:2]]
    empty = (frames[0][0], np.zeros((0, 3), np.float32))
    assert drive_score([frames[0], empty, frames[1]], camera, T) == pytest.approx(np.mean(scores), rel=1e-12)
    assert np.isnan(drive_score([empty], camera, T))
    assert np.isnan(drive_score([], camera, T))


# ---------------------------------------------------------------------------------------------- real data
RELLIS_EXAMPLE = Path("utils/example")


def test_real_rellis_frame_prefers_the_current_extrinsic(realdata):
    """RELLIS-3D's example at 1920 x 1200: the v1.1 extrinsic scores above the superseded v1.0 one (1.66 deg / 23 cm
    off, a real miscalibration) and above most perturbations within 3 deg / 15 cm (measured 14 of 20)."""
    ex = realdata / "rellis3d" / RELLIS_EXAMPLE
    image = cv2.imread(str(ex / "frame000104-1581624663_149.jpg"))
    xyz = rf.read_bin(ex / "000104.bin")[:, :3]
    camera = PinholeCamera.from_intrinsics(*rf.read_camera_info_txt(ex / "camera_info.txt"), rf.RELLIS_DISTORTION,
                                           1920, 1200)
    T = invert_transform(rf.read_transforms_yaml(ex / "transforms.yaml"))
    T_v10 = invert_transform(rf.read_transforms_yaml(realdata / "rellis3d_v1.0" / RELLIS_EXAMPLE /
                                                     "transforms.yaml"))
    frames = [(edge_map(image), xyz)]
    true, v10 = drive_score(frames, camera, T), drive_score(frames, camera, T_v10)
    perturbed = _perturbed_scores(frames, camera, T, seed=3, scale=1.0, n=20)
    beaten = int((true > perturbed).sum())
    print(f"RELLIS-3D: v1.1 {true:.3f}, v1.0 {v10:.3f}, perturbed {np.round(perturbed, 3)}; v1.1 beats {beaten}/20")
    assert true > v10
    assert beaten >= 12  # measured 14/20: one real instant, dominated by vegetation texture


def test_real_kitti_frames_prefer_the_calibrated_extrinsic(realdata):
    beaten = []
    for index in range(3):
        image, xyz, _, camera, T = read_kitti_frame(realdata, index)
        frames = [(edge_map(image), xyz)]
        true = drive_score(frames, camera, T)
        perturbed = _perturbed_scores(frames, camera, T, seed=4 + index, scale=1.0)
        beaten.append(int((true > perturbed).sum()))
        print(f"KITTI {index:06d}: true {true:.3f}, perturbed {np.round(perturbed, 3)}; true beats {beaten[-1]}/10")
    assert min(beaten) >= 8


def test_the_nearest_occupied_pixels_along_a_line_are_those_of_a_scan_of_the_line() -> None:
    occupied = np.random.default_rng(5).random((7, 40)) < 0.15
    occupied[3] = False  # an empty line
    line, col = np.meshgrid(np.arange(7), np.arange(40), indexing="ij")
    line, col = line.ravel(), col.ravel()  # every pixel, occupied or not
    before, after = _nearest_along(occupied, line, col)
    for r, c, b, a in zip(line, col, before, after):
        left, right = np.flatnonzero(occupied[r, :c]), c + 1 + np.flatnonzero(occupied[r, c + 1:])
        assert b == (left[-1] if left.size else -1) and a == (right[0] if right.size else 40)
    none = _nearest_along(np.zeros((2, 5), bool), np.array([0, 1]), np.array([4, 0]))
    assert none[0].tolist() == [-1, -1] and none[1].tolist() == [5, 5]


def test_bilinear_values_of_more_points_than_a_remap_row_holds_are_those_of_the_points_alone() -> None:
    edges = np.random.default_rng(2).random((50, 70)).astype(np.float32)
    uv = np.random.default_rng(3).uniform([-1.0, -1.0], [70.0, 50.0], (40_000, 2))  # > 32766: laid out in rows
    values = sample_bilinear(edges, uv)
    assert values.shape == (40_000,)
    np.testing.assert_array_equal(values[[0, 32_765, 32_766, 39_999]],
                                  [sample_bilinear(edges, uv[[i]])[0] for i in (0, 32_765, 32_766, 39_999)])
    np.testing.assert_array_equal(values[:1000], sample_bilinear(edges, uv[:1000]))
