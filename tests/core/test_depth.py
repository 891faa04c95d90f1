"""Tests for pipeline.core.depth: z-buffered sparse depth images, agreement with PinholeCamera, batching,
interpolation."""

from __future__ import annotations

import ast
import inspect

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import pipeline.core.depth as depth_module
from pipeline.core.camera import PinholeCamera
from pipeline.core.depth import (
    DEPTH_ENCODINGS,
    INTERPOLATION_MODES,
    CameraTensor,
    depth_image,
    depth_images,
    interpolate_depth,
    network_depth,
    project_points,
)

RELLIS_D = [-0.134313, -0.025905, 0.002181, 0.00084, 0.0]


@pytest.fixture
def rellis() -> PinholeCamera:
    return PinholeCamera.from_intrinsics(2813.643275, 2808.326079, 969.285772, 624.049972, RELLIS_D, 1920, 1200)


@pytest.fixture
def tiny() -> PinholeCamera:
    """8x6 pinhole, fx = fy = 64 and centre (4, 3): dyadic numbers, so every pixel coordinate below is exact."""
    return PinholeCamera.from_intrinsics(64.0, 64.0, 4.0, 3.0, None, 8, 6)


def _t(a, dtype=torch.float64) -> torch.Tensor:
    return torch.tensor(np.asarray(a), dtype=dtype)


def _equal_nan(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Exact equality with NaN == NaN (torch.testing.assert_close costs a second of imports)."""
    return torch.equal(torch.isnan(a), torch.isnan(b)) and torch.equal(a.nan_to_num(0.0), b.nan_to_num(0.0))


def random_points(rng: np.random.Generator, n: int) -> np.ndarray:
    """Directions well beyond the image (|x|, |y| < 2.5 in normalised units, past the fold-back radius), ranges up to
    120 m, a fifth behind the camera and a few exact zeros (no-return points)."""
    xn = rng.uniform(-2.5, 2.5, n)
    yn = rng.uniform(-2.5, 2.5, n)
    xn[: n // 2] *= 0.16  # half of them near the image, so that there is plenty to compare
    yn[: n // 2] *= 0.1
    z = rng.uniform(0.5, 120.0, n) * np.where(rng.random(n) < 0.2, -1.0, 1.0)
    pts = np.stack([xn * z, yn * z, z], axis=1)
    pts[:10] = 0.0
    return pts


def _reference_depth(cam: PinholeCamera, pts: np.ndarray, max_depth: float = 80.0) -> np.ndarray:
    """PinholeCamera.project + in_view_mask on the exact footprint (uv + 0.5) + np.minimum.at z-buffer, float64."""
    uv, z = cam.project(pts)
    ok = cam.in_view_mask(uv + 0.5, z)
    col = np.floor(uv[ok, 0] + 0.5).astype(np.intp)
    row = np.floor(uv[ok, 1] + 0.5).astype(np.intp)
    ref = np.full((cam.height, cam.width), np.inf)
    np.minimum.at(ref, (row, col), z[ok] / max_depth)
    ref[np.isinf(ref)] = 0.0
    return ref


# ---------------------------------------------------------------------- z-buffer and in-image rules
@pytest.mark.parametrize("order", [(5.0, 10.0), (10.0, 5.0)])
def test_nearest_point_wins_in_either_order(tiny, order):
    pts = _t([[0.0, 0.0, order[0]], [0.0, 0.0, order[1]], [0.0, 0.0, -5.0]])  # the last one is behind the camera
    depth = depth_image(pts, CameraTensor.from_camera(tiny))
    expected = torch.zeros(6, 8, dtype=torch.float64)
    expected[3, 4] = 5.0 / 80.0
    assert torch.equal(depth, expected)


def test_pixel_rounding_and_image_border(tiny):
    # u = 64 X / Z + 4, v = 64 Y / Z + 3 with Z = 1: pixel (col, row) covers [col - 0.5, col + 0.5)
    cases = [  # (u, v, expected pixel or None)
        (7.4375, 3.0, (7, 3)),  # just inside the right border
        (7.5, 3.0, None),  # exactly on it: pixel 8 does not exist
        (-0.5, 3.0, (0, 3)),  # exactly on the left border: pixel 0
        (-0.5625, 3.0, None),  # just outside on the left
        (2.5, 1.5, (3, 2)),  # halves round up
        (2.4375, 5.4375, (2, 5)),  # bottom row
        (2.0, 5.5, None),  # just below the image
        (2.0, -0.5625, None),  # just above
    ]
    cam_t = CameraTensor.from_camera(tiny)
    for i, (u, v, pixel) in enumerate(cases):
        z = 1.0 + i / 8  # distinct depths, still exact
        pts = _t([[(u - 4.0) / 64.0 * z, (v - 3.0) / 64.0 * z, z]])
        uv, zz, valid = project_points(pts, cam_t)
        assert uv.tolist() == [[u, v]] and zz.item() == z
        depth = depth_image(pts, cam_t)
        assert bool(valid) == (pixel is not None)
        if pixel is None:
            assert not depth.any()
        else:
            assert torch.nonzero(depth).tolist() == [[pixel[1], pixel[0]]]
            assert depth[pixel[1], pixel[0]] == z / 80.0


def test_fold_back_point_ignored(rellis):
    # 63 degrees off axis: the plumb_bob polynomial folds it back into the middle of the image
    pts = np.array([[2.0 * 7.0, 0.0, 7.0], [0.0, 0.0, 7.0]])
    xd, yd = rellis.distort(2.0, 0.0)
    u, v = rellis.fx * xd + rellis.cx, rellis.fy * yd + rellis.cy
    assert 4.0 > rellis.max_r2 and 0 <= u < 1920 and 0 <= v < 1200  # without the guard it would be lit
    cam_t = CameraTensor.from_camera(rellis)
    uv, _, valid = project_points(_t(pts), cam_t)
    assert valid.tolist() == [False, True]
    assert torch.isnan(uv[0]).all() and torch.isfinite(uv[1]).all()
    depth = depth_image(_t(pts), cam_t)
    assert torch.count_nonzero(depth) == 1 and depth[624, 969] == 7.0 / 80.0


def test_no_clipping_beyond_max_depth(tiny):
    depth = depth_image(_t([[0.0, 0.0, 120.0]]), CameraTensor.from_camera(tiny), max_depth_m=80.0)
    assert depth[3, 4] == 1.5
    depth = depth_image(_t([[0.0, 0.0, 120.0]]), CameraTensor.from_camera(tiny), max_depth_m=40.0)
    assert depth[3, 4] == 3.0


# ---------------------------------------------------------------------- agreement with PinholeCamera (RELLIS-3D)
def test_project_points_matches_pinhole_camera_float64(rellis, rng):
    pts = random_points(rng, 20000)
    uv_ref, z_ref = rellis.project(pts)
    uv, z, valid = project_points(_t(pts), CameraTensor.from_camera(rellis))
    np.testing.assert_array_equal(uv.numpy(), uv_ref)  # NaN where folded back, bit-identical elsewhere
    np.testing.assert_array_equal(z.numpy(), z_ref)
    np.testing.assert_array_equal(valid.numpy(), rellis.in_view_mask(uv_ref + 0.5, z_ref))
    assert 2000 < int(valid.sum()) < 20000 and np.isnan(uv_ref).any()  # a meaningful sample


def test_depth_image_matches_reference_float64(rellis, rng):
    pts = random_points(rng, 20000)
    pts = np.concatenate([pts, pts[:3000] * 1.01])  # many pixels hit twice: the z-buffer is exercised
    ref = _reference_depth(rellis, pts)
    depth = depth_image(_t(pts), CameraTensor.from_camera(rellis))
    assert depth.dtype == torch.float64 and depth.shape == (1200, 1920)
    np.testing.assert_array_equal(depth.numpy() > 0, ref > 0)  # the same set of lit pixels
    np.testing.assert_array_equal(depth.numpy(), ref)


def test_depth_image_float32(rellis, rng):
    pts = random_points(rng, 20000).astype(np.float32)
    ref = _reference_depth(rellis, pts.astype(np.float64))
    depth = depth_image(torch.from_numpy(pts), CameraTensor.from_camera(rellis))
    assert depth.dtype == torch.float32
    uv32, _, _ = project_points(torch.from_numpy(pts), CameraTensor.from_camera(rellis))
    uv64, z64 = rellis.project(pts.astype(np.float64))
    inside = rellis.in_view_mask(uv64 + 0.5, z64)
    assert np.abs(uv32.numpy()[inside] - uv64[inside]).max() < 5e-4
    # lit pixels may differ only for points within 5e-4 px of a pixel edge (float32 rounding)
    frac = np.abs((uv64 + 0.5) - np.round(uv64 + 0.5))
    ambiguous = (frac < 5e-4).any(axis=1) & (z64 > 0)
    differ = np.argwhere((depth.numpy() > 0) != (ref > 0))
    near = {
        (int(row) + dr, int(col) + dc)
        for col, row in np.floor(uv64[ambiguous] + 0.5)
        for dr in (-1, 0, 1)
        for dc in (-1, 0, 1)
    }
    assert all((int(r), int(c)) in near for r, c in differ)
    both = (depth.numpy() > 0) & (ref > 0)
    np.testing.assert_allclose(depth.numpy()[both], ref[both], rtol=1e-6)


# ---------------------------------------------------------------------- batches
def _three_cameras() -> list[PinholeCamera]:
    return [
        PinholeCamera.from_intrinsics(2813.643275, 2808.326079, 969.285772, 624.049972, RELLIS_D, 1920, 1200).scaled(
            320, 200
        ),
        PinholeCamera.from_intrinsics(300.0, 310.0, 150.2, 101.7, [0.05, 0.01, -0.001, 0.002, 0.001], 320, 200),
        PinholeCamera.from_intrinsics(250.0, 250.0, 160.0, 100.0, None, 320, 200),
    ]


def test_ragged_batch_equals_single_frames(rng):
    cams = _three_cameras()
    clouds = [random_points(rng, n) for n in (3000, 500, 1700)]
    points = np.concatenate(clouds)
    batch_index = np.repeat(np.arange(3), [len(c) for c in clouds])
    order = rng.permutation(len(points))  # frames interleaved: the batch index, not the order, assigns frames
    cams_t = CameraTensor.from_cameras(cams)
    for dtype in (torch.float64, torch.float32):
        batch = depth_images(_t(points[order], dtype), torch.from_numpy(batch_index[order]), cams_t)
        assert batch.shape == (3, 1, 200, 320) and batch.dtype == dtype
        for b in range(3):
            single = depth_image(_t(clouds[b], dtype), CameraTensor.from_camera(cams[b]))
            assert single.any()
            assert torch.equal(batch[b, 0], single)
            assert torch.equal(single, depth_image(_t(clouds[b], dtype), cams_t.camera(b)))
        # the batched projection agrees point by point with single-camera projections
        uv, _, valid = project_points(_t(points, dtype), cams_t, torch.from_numpy(batch_index))
        start = 0
        for b, cloud in enumerate(clouds):
            uv_b, _, valid_b = project_points(_t(cloud, dtype), CameraTensor.from_camera(cams[b]))
            assert torch.equal(valid[start : start + len(cloud)], valid_b)
            assert _equal_nan(uv[start : start + len(cloud)], uv_b)
            start += len(cloud)


def test_batch_with_uniform_cameras_and_empty_frame(rng):
    cam = _three_cameras()[1]
    clouds = [random_points(rng, 800), np.zeros((0, 3)), random_points(rng, 900)]
    points = np.concatenate(clouds)
    batch_index = torch.from_numpy(np.repeat(np.arange(3), [len(c) for c in clouds]))
    cams_t = CameraTensor.from_cameras([cam] * 3)
    assert cams_t.uniform
    batch = depth_images(_t(points), batch_index, cams_t)
    single = CameraTensor.from_camera(cam)
    assert torch.equal(batch[0, 0], depth_image(_t(clouds[0]), single))
    assert not batch[1].any()
    assert torch.equal(batch[2, 0], depth_image(_t(clouds[2]), single))
    empty = depth_images(torch.zeros(0, 3, dtype=torch.float64), torch.zeros(0, dtype=torch.long), cams_t)
    assert empty.shape == (3, 1, 200, 320) and not empty.any()


def test_batch_index_is_checked():
    cams_t = CameraTensor.from_cameras(_three_cameras())
    pts = torch.ones(4, 3, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"\[0, 3\)"):
        depth_images(pts, torch.tensor([0, 1, 2, 3]), cams_t)
    with pytest.raises(ValueError, match="long"):
        depth_images(pts, torch.tensor([0, 1, 2, 2], dtype=torch.int32), cams_t)
    with pytest.raises(ValueError, match="unbatched"):
        depth_image(pts, cams_t)
    with pytest.raises(ValueError, match="batched"):
        depth_images(pts, torch.zeros(4, dtype=torch.long), CameraTensor.from_camera(_three_cameras()[0]))
    with pytest.raises(ValueError, match="image size"):
        CameraTensor.from_cameras([_three_cameras()[0], _three_cameras()[0].scaled(160, 100)])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        depth_image(torch.ones(4, 2, dtype=torch.float64), cams_t.camera(0))
    with pytest.raises(ValueError, match="max_depth_m"):
        depth_image(pts, cams_t.camera(0), max_depth_m=0.0)


def test_camera_tensor_mirrors_pinhole_camera(rellis):
    cam_t = CameraTensor.from_camera(rellis)
    assert cam_t.max_r2.item() == rellis.max_r2 and not cam_t.batched and cam_t.batch_size is None
    assert CameraTensor(cam_t.K, cam_t.D, None, 1200, 1920).max_r2.item() == rellis.max_r2  # computed from D
    for w, h in ((512, 256), (480, 300), (3840, 2400)):
        scaled = cam_t.scaled(w, h)
        ref = rellis.scaled(w, h)
        assert (scaled.width, scaled.height) == (w, h)
        np.testing.assert_array_equal(scaled.K.numpy(), ref.K)
        np.testing.assert_array_equal(scaled.D.numpy(), ref.D)
    assert CameraTensor.from_cameras([rellis, rellis]).scaled(512, 256).K.shape == (2, 3, 3)


# ---------------------------------------------------------------------- interpolation
SPARSE_4x4 = [
    [0.0, 0.5, 0.0, 0.0],
    [0.25, 0.0, 0.0, 0.25],
    [0.125, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0],
]
EXPECTED_2x2 = {
    "maxpool": [[0.5, 0.25], [0.125, 0.0]],  # the farther point (0.5) beats the nearer one (0.25)
    "avgpool": [[0.1875, 0.0625], [0.03125, 0.0]],  # zeros count: (0.5 + 0.25) / 4, 0.25 / 4, 0.125 / 4
    "linear": [[0.1875, 0.0625], [0.03125, 0.0]],  # exact 2x shrink: bilinear samples the centre of each 2x2 block
    "nearest": [[0.0, 0.25], [0.0, 0.0]],  # nearest-exact: source rows/cols floor((i + 0.5) * 2) = 1, 3
}


@pytest.mark.parametrize("mode", sorted(EXPECTED_2x2))
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_interpolation_modes_on_hand_built_image(mode, dtype):
    depth = torch.tensor(SPARSE_4x4, dtype=dtype)[None, None]
    out = interpolate_depth(depth, (2, 2), mode)
    assert out.dtype == dtype and out.shape == (1, 1, 2, 2)
    assert out[0, 0].tolist() == EXPECTED_2x2[mode]


def test_adaptive_pooling_non_integer_ratio():
    # 5 -> 2: adaptive windows [floor(i * 2.5), ceil((i + 1) * 2.5)) = rows/cols 0..2 and 2..4 (they overlap)
    depth = torch.zeros(1, 1, 5, 5, dtype=torch.float64)
    depth[0, 0, 2, 2] = 0.5  # in all four windows
    depth[0, 0, 0, 0] = 0.25  # top-left only
    depth[0, 0, 4, 3] = 0.75  # bottom-right only
    assert interpolate_depth(depth, (2, 2), "maxpool")[0, 0].tolist() == [[0.5, 0.5], [0.5, 0.75]]
    avg = interpolate_depth(depth, (2, 2), "avgpool")[0, 0]
    assert torch.allclose(avg, torch.tensor([[0.75, 0.5], [0.5, 1.25]], dtype=torch.float64) / 9, rtol=0, atol=1e-15)
    # bilinear 4 -> 3 along one axis: source x = (j + 0.5) * 4/3 - 0.5 = 1/6, 3/2, 17/6
    row = torch.tensor([[[[0.0, 0.6, 0.0, 0.3]]]], dtype=torch.float64)
    lin = interpolate_depth(row, (1, 3), "linear")[0, 0, 0]
    assert torch.allclose(lin, torch.tensor([0.6 / 6, 0.3, 0.3 * 5 / 6], dtype=torch.float64), rtol=0, atol=1e-15)


@pytest.mark.parametrize("h,w,oh,ow", [(12, 16, 3, 4), (1200, 1920, 240, 480), (1200, 1920, 300, 480), (8, 8, 8, 8)])
def test_maxpool_equals_max_pool2d_for_integer_ratios(rng, h, w, oh, ow):
    depth = torch.from_numpy(np.where(rng.random((2, 1, h, w)) < 0.03, rng.uniform(0.01, 1.5, (2, 1, h, w)), 0.0))
    stride = (h // oh, w // ow)
    kernel = (h - (oh - 1) * stride[0], w - (ow - 1) * stride[1])  # the paper's formula
    assert kernel == stride
    assert torch.equal(interpolate_depth(depth, (oh, ow), "maxpool"), F.max_pool2d(depth, kernel, stride))
    assert torch.equal(interpolate_depth(depth, (oh, ow), "avgpool"), F.avg_pool2d(depth, kernel, stride))


def test_none_mode_and_unknown_mode():
    depth = torch.tensor(SPARSE_4x4)[None, None]
    assert interpolate_depth(depth, (4, 4), "none") is depth
    with pytest.raises(ValueError, match="output size"):
        interpolate_depth(depth, (2, 2), "none")
    for call in (lambda: interpolate_depth(depth, (2, 2), "bicubic"),
                 lambda: network_depth(torch.zeros(0, 3), None, CameraTensor.from_camera(_three_cameras()[0]),
                                       (2, 2), "bicubic")):
        with pytest.raises(ValueError) as err:
            call()
        assert all(m in str(err.value) for m in INTERPOLATION_MODES)


@pytest.mark.parametrize("mode", INTERPOLATION_MODES)
def test_network_depth_every_mode(rng, mode):
    cams = _three_cameras()
    clouds = [random_points(rng, 2000) for _ in cams]
    points = _t(np.concatenate(clouds))
    batch_index = torch.from_numpy(np.repeat(np.arange(3), [len(c) for c in clouds]))
    cams_t = CameraTensor.from_cameras(cams)
    out = network_depth(points, batch_index, cams_t, (64, 128), mode)
    assert out.shape == (3, 1, 64, 128)
    for b in range(3):
        if mode == "none":  # projected directly with the camera scaled to the output size
            expected = depth_image(_t(clouds[b]), CameraTensor.from_camera(cams[b].scaled(128, 64)))
        else:
            native = depth_image(_t(clouds[b]), CameraTensor.from_camera(cams[b]))
            expected = interpolate_depth(native[None, None], (64, 128), mode)[0, 0]
        assert torch.equal(out[b, 0], expected)
    single = network_depth(_t(clouds[0]), None, CameraTensor.from_camera(cams[0]), (64, 128), mode)
    assert torch.equal(single[0], out[0])


# ---------------------------------------------------------------------- device-agnostic code
def test_no_device_specific_code_path():
    tree = ast.parse(inspect.getsource(depth_module))
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef))
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    for node in ast.walk(tree):
        text = None
        if isinstance(node, ast.Name):
            text = node.id
        elif isinstance(node, ast.Attribute):
            text = node.attr
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            text = node.value
        assert text is None or "cuda" not in text.lower(), f"device-specific code: {text!r}"


def test_explicit_cpu_device(tiny):
    cam_t = CameraTensor.from_camera(tiny, device=torch.device("cpu"))
    assert cam_t.device == torch.device("cpu") and cam_t.to("cpu").K.device.type == "cpu"
    out = network_depth(_t([[0.0, 0.0, 8.0]]), None, cam_t, (3, 4), "maxpool")
    assert out.device.type == "cpu" and out.max().item() == 0.1


# ---------------------------------------------------------------------- depth encodings
def _two_points_one_window(near_z: float, far_z: float, far_first: bool) -> torch.Tensor:
    """On ``tiny``: a point at pixel (col 4, row 3) and one at (col 5, row 3), both in window (1, 2) of a 2x pooling
    to 3x4 (rows 2-3, cols 4-5); the far one at col 4 or 5; and a point 120 m away alone at pixel (0, 0)."""
    z4, z5 = (far_z, near_z) if far_first else (near_z, far_z)
    return _t([[0.0, 0.0, z4], [z5 / 64.0, 0.0, z5], [-120.0 / 16.0, -120.0 * 3.0 / 64.0, 120.0]])


@pytest.mark.parametrize("far_first", [False, True])
def test_maxpool_keeps_the_farther_point_of_linear_and_the_nearer_of_near(tiny, far_first):
    points = _two_points_one_window(20.0, 40.0, far_first)
    cam = CameraTensor.from_camera(tiny)
    linear = network_depth(points, None, cam, (3, 4), "maxpool", 80.0, "linear")[0, 0]
    near = network_depth(points, None, cam, (3, 4), "maxpool", 80.0, "near")[0, 0]
    # linear: the window keeps 40 / 80 (the farther point); the lone far point keeps 120 / 80 (no clipping)
    assert linear.tolist() == [[1.5, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5, 0.0], [0.0, 0.0, 0.0, 0.0]]
    # near: the window keeps 1 - 20 / 80 (the nearer point); beyond max_depth_m clips to 0, like an empty window
    assert near.tolist() == [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.75, 0.0], [0.0, 0.0, 0.0, 0.0]]
    native = depth_image(points, cam, 80.0, "near")  # before pooling: each pixel holds its own point
    assert (native[3, 4].item(), native[3, 5].item(), native[0, 0].item()) == (
        (0.5, 0.75, 0.0) if far_first else (0.75, 0.5, 0.0))


def test_near_z_buffer_keeps_the_nearest_point_of_a_pixel(tiny):
    pts = _t([[0.0, 0.0, 60.0], [0.0, 0.0, 20.0], [0.0, 0.0, 100.0]])  # one pixel; the nearest is 20 m
    assert depth_image(pts, CameraTensor.from_camera(tiny), 80.0, "near")[3, 4].item() == 0.75


@pytest.mark.parametrize("mode", INTERPOLATION_MODES)
def test_near_encoding_under_every_mode(rng, mode):
    """The module docstring's statement for each mode, on a random cloud nearer than max_depth_m (float64)."""
    cams = _three_cameras()
    n = 3000
    z = rng.uniform(0.5, 79.0, n)
    clouds = [np.stack([rng.uniform(-0.6, 0.6, n) * z, rng.uniform(-0.4, 0.4, n) * z, z], axis=1) for _ in cams]
    points = _t(np.concatenate(clouds))
    batch_index = torch.from_numpy(np.repeat(np.arange(3), n))
    cams_t = CameraTensor.from_cameras(cams)
    size = (40, 64)
    near = network_depth(points, batch_index, cams_t, size, mode, 80.0, "near")
    linear = network_depth(points, batch_index, cams_t, size, mode, 80.0, "linear")
    assert near.shape == linear.shape == (3, 1, *size) and (near > 0).any()
    if mode in ("none", "nearest"):  # one pixel copied: the same point, relabelled
        assert torch.equal(near, torch.where(linear > 0, 1.0 - linear, 0.0))
        return
    native = depth_images(points, batch_index, cams_t, 80.0, "linear")
    occupied = (native > 0).to(native.dtype)
    if mode == "maxpool":  # the nearest point of each window: 1 - its smallest z / 80, 0 for an empty window
        nearest = -F.adaptive_max_pool2d(-torch.where(native > 0, native, torch.inf), size)
        assert torch.equal(near, torch.where(torch.isfinite(nearest), 1.0 - nearest, 0.0))
        assert (near != torch.where(linear > 0, 1.0 - linear, 0.0)).any()  # not the farther point, relabelled
    else:  # avgpool, linear: linear operators, so near = (weight of the occupied samples) - linear
        expected = interpolate_depth(occupied, size, mode) - linear
        assert torch.allclose(near, expected, rtol=0, atol=1e-12)


def test_unknown_depth_encoding(tiny):
    with pytest.raises(ValueError) as err:
        network_depth(_t([[0.0, 0.0, 8.0]]), None, CameraTensor.from_camera(tiny), (3, 4), "maxpool", 80.0, "inverse")
    assert all(name in str(err.value) for name in DEPTH_ENCODINGS) and "'inverse'" in str(err.value)
