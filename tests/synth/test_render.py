"""Tests of the synthetic renderer: scene generation, ray casting, the LiDAR models and the camera."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from pipeline.core.geometry import invert_transform, make_transform
from pipeline.synth.raycast import cast_rays, occluded
from pipeline.synth.scene import (
    BOX,
    RELLIS_CLASS,
    SKY_ID,
    TERRAIN_ID,
    Primitives,
    SceneObject,
    SceneParams,
    generate_scene,
)
from pipeline.synth.sensors import LIDAR_MODELS, OS1_64, VLP32_ULTRA_PUCK, render_camera, scan_lidar

R_CAM_IN_X_FORWARD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical frame, x-forward body


def _pinhole_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Unit rays K^-1 [u v 1] for every pixel centre (no distortion)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    rays = pix @ np.linalg.inv(K).T
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


@pytest.fixture(scope="module")
def scene():
    return generate_scene(np.random.default_rng(7), SceneParams(path_length_m=80.0, path_margin_m=30.0))


@pytest.fixture(scope="module")
def flat_scene():
    """Flat, level ground at z = 0 and no objects."""
    params = SceneParams(
        path_length_m=40.0, max_plane_slope_deg=0.0, n_bumps=0, n_trees=0, n_bushes=0, n_poles=0, n_boxes=0,
        n_walls=0, n_people=0, n_rocks=0, n_on_road=0, n_background_trees=0,
    )
    s = generate_scene(np.random.default_rng(3), params)
    assert len(s.primitives) == 0 and s.terrain.bump_bound == 0 and np.all(s.terrain.gradient == 0)
    return s


def _with_box(scene, center_xy, half, yaw=0.0):
    """The scene plus one box standing on the (flat) ground: object id 1."""
    hx, hy, hz = half
    prims = Primitives(
        kind=np.array([BOX], np.int8), center=np.array([[center_xy[0], center_xy[1], hz]]),
        size=np.array([[hx, hy, hz]]), yaw=np.array([yaw]), object_id=np.array([1], np.int32),
        class_id=np.array([RELLIS_CLASS["object"]], np.uint8), albedo=np.array([[0.6, 0.1, 0.1]], np.float32),
        albedo2=np.array([[0.2, 0.05, 0.05]], np.float32), tex_kind=np.array([3], np.int8),
        tex_period=np.array([0.4], np.float32), tex_seed=np.array([5], np.int32), detail=np.array([0.2], np.float32),
        nir=np.array([1.2], np.float32),
    )
    obj = SceneObject(1, "box", RELLIS_CLASS["object"], np.array([center_xy[0], center_xy[1], 0.0]),
                      float(np.hypot(hx, hy)), 2 * hz, slice(0, 1))
    return dataclasses.replace(scene, primitives=prims, objects=(obj,))


def _noiseless(model):
    return dataclasses.replace(model, range_noise_sigma_m=0.0, dropout_prob=0.0, intensity_noise_rel=0.0)


# ----------------------------------------------------------------------------------------------- determinism


def test_same_seed_gives_identical_scene_scan_and_image():
    params = SceneParams(path_length_m=60.0, path_margin_m=20.0)
    outs = []
    for _ in range(2):
        rng = np.random.default_rng(42)
        s = generate_scene(rng, params)
        T_wb = s.sample_vehicle_pose(rng)
        K = np.array([[60.0, 0, 39.5], [0, 60.0, 29.5], [0, 0, 1]])
        img = render_camera(s, _pinhole_rays(K, 80, 60), T_wb @ make_transform(R_CAM_IN_X_FORWARD, [0.2, 0, 1.6]), rng)
        scan = scan_lidar(s, VLP32_ULTRA_PUCK, T_wb @ make_transform(np.eye(3), [0, 0, 1.9]), rng)
        outs.append((s.primitives.center, img.image_bgr, img.depth, scan.points, scan.object_id))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)


# ----------------------------------------------------------------------------------------------- LiDAR geometry


def test_lidar_above_flat_ground_hits_at_expected_range(flat_scene):
    height = 1.5
    T_world_lidar = make_transform(np.eye(3), [3.0, -2.0, height])
    model = _noiseless(OS1_64)
    scan = scan_lidar(flat_scene, model, T_world_lidar, np.random.default_rng(0))
    for ring in (63, 55, 50):  # ground at 5.3, 7.1, 9.1 m
        el = np.radians(model.vertical_angles_deg[ring])
        sel = (scan.ring == ring) & scan.valid
        assert sel.sum() == model.columns  # every column of a downward beam returns from the ground
        np.testing.assert_allclose(scan.range_m[sel], height / np.sin(-el), rtol=1e-5)
        np.testing.assert_allclose(scan.points[sel, 2], -height, atol=1e-4)
        assert np.all(scan.object_id[sel] == TERRAIN_ID)
    # upward beams see nothing; with noise the ranges stay within the noise
    assert not scan.valid[scan.ring < 31].any()
    noisy = dataclasses.replace(OS1_64, dropout_prob=0.0)
    scan = scan_lidar(flat_scene, noisy, T_world_lidar, np.random.default_rng(1))
    sel = (scan.ring == 63) & scan.valid
    err = scan.range_m[sel] - height / np.sin(np.radians(-noisy.vertical_angles_deg[63]))
    assert abs(err.mean()) < 3 * noisy.range_noise_sigma_m / np.sqrt(sel.sum())
    assert 0.8 < err.std() / noisy.range_noise_sigma_m < 1.2
    assert np.mean(np.abs(err) < 3 * noisy.range_noise_sigma_m) > 0.99


def test_ouster_scan_layout(scene):
    rng = np.random.default_rng(5)
    T_world_lidar = scene.sample_vehicle_pose(rng) @ make_transform(np.eye(3), [0, 0, 1.9])
    scan = scan_lidar(scene, OS1_64, T_world_lidar, rng)
    assert scan.points.shape == (131072, 4) and scan.points.dtype == np.float32
    i = np.arange(131072)
    np.testing.assert_array_equal(scan.ring, i % 64)  # column-major, as the real .bin
    np.testing.assert_array_equal(scan.column, i // 64)
    zero = ~scan.valid
    assert 0 < zero.sum() < 131072
    assert np.all(scan.points[zero] == 0.0)  # no-return rows are exact zeros
    assert np.all(np.linalg.norm(scan.points[~zero, :3], axis=1) > 0)
    assert np.all(scan.object_id[zero] == SKY_ID)
    p = scan.points[~zero, :3].astype(np.float64)
    el = np.degrees(np.arcsin(p[:, 2] / np.linalg.norm(p, axis=1)))
    np.testing.assert_allclose(el, np.asarray(OS1_64.vertical_angles_deg)[scan.ring[~zero]], atol=0.01)
    assert OS1_64.vertical_angles_deg[0] > 16 and OS1_64.vertical_angles_deg[63] < -16  # ring 0 is the top beam
    az = np.arctan2(p[:, 1], p[:, 0])
    expected = -2 * np.pi * scan.column[~zero] / 2048
    np.testing.assert_allclose(np.angle(np.exp(1j * (az - expected))), 0.0, atol=1e-4)  # clockwise from +x
    assert scan.time_offset_s.min() == 0.0 and scan.time_offset_s.max() < 0.1
    inten = scan.points[~zero, 3]
    assert inten.min() >= 0.0 and inten.max() <= 0.012 and np.median(inten) > 1e-4


def test_velodyne_scan_layout(scene):
    rng = np.random.default_rng(6)
    T_world_lidar = scene.sample_vehicle_pose(rng) @ make_transform(np.eye(3), [0, 0, 1.9])
    scan = scan_lidar(scene, LIDAR_MODELS["vel"], T_world_lidar, rng)
    assert scan.points.dtype == np.float32 and scan.points.shape[1] == 4
    assert 10000 < len(scan.points) < 57600
    assert np.all(np.linalg.norm(scan.points[:, :3], axis=1) > 0.5)  # no zero rows
    assert np.unique(scan.ring).size == 32
    inten = scan.points[:, 3]
    np.testing.assert_array_equal(inten, np.round(inten))
    assert inten.min() >= 0 and inten.max() <= 255 and inten.max() > 20
    angles = np.asarray(VLP32_ULTRA_PUCK.vertical_angles_deg)
    assert angles[0] == angles.max() and angles.min() == -25.0 and angles.max() == 15.0
    assert np.min(np.abs(np.diff(angles))) < 0.34 and np.max(np.abs(np.diff(angles))) > 5  # dense at the horizon
    assert np.all(np.diff(scan.column.astype(np.int64) * 32 + scan.ring) > 0)  # column-major order kept


# ----------------------------------------------------------------------------------------------- camera + LiDAR agree


def test_box_in_front_of_camera_and_lidar_points_land_on_it(flat_scene):
    s = _with_box(flat_scene, (8.0, 0.0), (1.0, 1.0, 1.0))  # front face at x = 7 m, y in [-1, 1], z in [0, 2]
    K = np.array([[100.0, 0.0, 79.5], [0.0, 100.0, 59.5], [0.0, 0.0, 1.0]])
    rays = _pinhole_rays(K, 160, 120)
    T_world_cam = make_transform(R_CAM_IN_X_FORWARD, [0.0, 0.0, 1.0])  # looks along +x from 1 m height
    render = render_camera(s, rays, T_world_cam, np.random.default_rng(0))
    ids = render.object_id
    # expected box: u = 79.5 -+ 100/7, v from 59.5 - 100/7 (top, z = 2) to 59.5 + 100/7 (bottom, z = 0)
    u0, u1, v0, v1 = 79.5 - 100 / 7, 79.5 + 100 / 7, 59.5 - 100 / 7, 59.5 + 100 / 7
    assert np.all(ids[int(np.ceil(v0)) + 1:int(v1), int(np.ceil(u0)) + 1:int(u1)] == 1)
    outside = np.ones_like(ids, dtype=bool)
    outside[int(v0) - 1:int(np.ceil(v1)) + 2, int(u0) - 1:int(np.ceil(u1)) + 2] = False
    assert not np.any(ids[outside] == 1)
    assert abs(render.depth[60, 80] - 7.0) < 1e-3
    assert np.all(ids[:int(v0) - 2] == SKY_ID) and np.all(ids[-10:] == TERRAIN_ID)
    assert np.all(np.isinf(render.depth[ids == SKY_ID]))

    T_world_lidar = make_transform(np.eye(3), [-0.3, 0.2, 1.4])
    scan = scan_lidar(s, _noiseless(OS1_64), T_world_lidar, np.random.default_rng(0))
    on_box = scan.object_id == 1
    assert on_box.sum() > 200
    T_cam_lidar = invert_transform(T_world_cam) @ T_world_lidar
    p = scan.points[on_box, :3].astype(np.float64) @ T_cam_lidar[:3, :3].T + T_cam_lidar[:3, 3]
    uv = p[:, :2] / p[:, 2:] @ K[:2, :2].T + K[:2, 2]
    col = np.round(uv[:, 0]).astype(int)
    row = np.round(uv[:, 1]).astype(int)
    inside = (col >= 0) & (col < 160) & (row >= 0) & (row < 120)
    assert inside.mean() > 0.5  # the LiDAR sees the box's sides too; those points still project inside here
    assert np.mean(ids[row[inside], col[inside]] == 1) > 0.97


def test_shadow_rays(flat_scene):
    s = _with_box(flat_scene, (0.0, 0.0), (1.0, 1.0, 1.0))
    up = np.array([0.0, 0.0, 1.0])
    origins = np.array([[0.0, 0.0, 2.5], [0.2, 0.1, -0.5], [5.0, 5.0, 0.01]])
    np.testing.assert_array_equal(occluded(s, origins, -up, 100.0), [True, False, False])
    np.testing.assert_array_equal(occluded(s, origins, up, 100.0), [False, True, False])


@pytest.mark.parametrize("fan", ["all-round", "narrow-facing-west"])
def test_culling_paths_agree(scene, fan):
    """The binned fast path (one origin) must give exactly what the brute-force path gives, also for a narrow
    fan of rays around world azimuth 180 deg (the narrow binning mode, objects behind the fan culled)."""
    rng = np.random.default_rng(11)
    T = scene.sample_vehicle_pose(rng)
    origin = T[:3, 3] + np.array([0, 0, 1.8])
    if fan == "all-round":
        d = rng.normal(size=(3000, 3))
        d[:, 2] = np.abs(d[:, 2]) * -0.3
    else:  # within 25 deg of world -x, slightly downwards
        az = np.pi + rng.uniform(-0.45, 0.45, 3000)
        el = rng.uniform(-0.3, 0.1, 3000)
        d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    fast = cast_rays(scene, origin, d, 150.0, shade=False)
    jitter = origin + rng.uniform(-1e-9, 1e-9, size=(3000, 3))  # distinct origins: brute-force path
    slow = cast_rays(scene, jitter, d, 150.0, shade=False)
    np.testing.assert_array_equal(fast.object_id, slow.object_id)
    np.testing.assert_allclose(fast.distance, slow.distance, rtol=1e-4)
    assert len(set(fast.object_id.tolist()) - {0, -1}) > 3


# ----------------------------------------------------------------------------------------------- image content


def test_image_has_texture_and_object_edges(scene):
    rng = np.random.default_rng(2)
    T_world_cam = scene.sample_vehicle_pose(rng) @ make_transform(R_CAM_IN_X_FORWARD, [0.3, 0.0, 1.7])
    K = np.array([[563.0, 0.0, 191.5], [0.0, 562.0, 119.5], [0.0, 0.0, 1.0]])
    render = render_camera(scene, _pinhole_rays(K, 384, 240), T_world_cam, noise_sigma_dn=0.0)
    gray = cv2.cvtColor(render.image_bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
    ids = render.object_id
    assert (ids == SKY_ID).any() and (ids == TERRAIN_ID).any() and np.unique(ids[ids > 0]).size >= 3
    lap = cv2.Laplacian(gray, cv2.CV_32F)
    ground = cv2.erode((ids == TERRAIN_ID).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert lap[ground].std() > 5.0  # the ground is textured, not flat-shaded (measured 12-20)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1)
    grad = np.hypot(gx, gy)
    boundary = np.zeros_like(ids, dtype=bool)
    boundary[:, 1:] |= ids[:, 1:] != ids[:, :-1]
    boundary[1:, :] |= ids[1:, :] != ids[:-1, :]
    boundary &= (ids > 0) | np.roll(ids > 0, 1, axis=1) | np.roll(ids > 0, 1, axis=0)  # edges of objects
    interior = cv2.erode((ids > 0).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert boundary.sum() > 100 and interior.sum() > 500
    assert grad[boundary].mean() > 2.0 * grad[interior].mean()  # depth edges are intensity edges (4.5-18x)
    assert grad[interior].mean() > 5.0  # and objects are textured inside (measured 14-48)
    assert render.image_bgr.dtype == np.uint8 and render.image_bgr.shape == (240, 384, 3)
    assert np.all(render.class_id[ids == SKY_ID] == RELLIS_CLASS["sky"])


def test_scene_density_along_path(scene):
    """From poses on the path, several objects at different depths lie in a 38 deg wide forward view."""
    rng = np.random.default_rng(4)
    counts = []
    for _ in range(10):
        T = scene.sample_vehicle_pose(rng)
        rel = scene.object_positions - T[:3, 3]
        fwd, left = rel @ T[:3, 0], rel @ T[:3, 1]
        in_view = (fwd > 3) & (fwd < 40) & (np.abs(left) < np.tan(np.radians(19)) * fwd)
        counts.append(in_view.sum())
        assert scene.pose_is_clear(T[:3, 3])
    assert np.median(counts) >= 6  # measured 9-12
    x = np.linspace(-50, 50, 7)
    n = scene.terrain_normal(x, x[::-1])
    assert n.shape == (7, 3) and np.allclose(np.linalg.norm(n, axis=1), 1) and np.all(n[:, 2] > 0.9)
    assert scene.terrain_height(x, x).shape == (7,)
