"""Tests for pipeline.core.camera: plumb_bob projection vs OpenCV, undistortion, fold-back guard, resizing."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from pipeline.core.camera import PinholeCamera

# RELLIS-3D seq 00000: camera_info.txt and the distortion hard-coded in utils/lidar2img.ipynb
RELLIS_D = [-0.134313, -0.025905, 0.002181, 0.00084, 0.0]


@pytest.fixture
def cam() -> PinholeCamera:
    return PinholeCamera.from_intrinsics(2813.643275, 2808.326079, 969.285772, 624.049972, RELLIS_D, 1920, 1200)


def _cv2_project(camera: PinholeCamera, points: np.ndarray) -> np.ndarray:
    uv, _ = cv2.projectPoints(np.asarray(points, np.float64), np.zeros(3), np.zeros(3), camera.K, camera.D)
    return uv.reshape(-1, 2)


def _points_in_front(rng: np.random.Generator, n: int, half_x: float, half_y: float) -> np.ndarray:
    xn = rng.uniform(-half_x, half_x, n)
    yn = rng.uniform(-half_y, half_y, n)
    z = rng.uniform(0.3, 80.0, n)
    return np.stack([xn * z, yn * z, z], axis=1)


def test_project_matches_cv2_in_view(cam, rng):
    pts = _points_in_front(rng, 2000, 0.40, 0.26)  # the image spans about |x| < 0.37, |y| < 0.24 undistorted
    uv, z = cam.project(pts)
    ref = _cv2_project(cam, pts)
    assert np.abs(uv - ref).max() < 1e-6
    np.testing.assert_array_equal(z, pts[:, 2])
    assert cam.in_view_mask(uv, z).mean() > 0.7  # the sample really is (mostly) in view
    uv32, _ = cam.project(pts.astype(np.float32))  # float32 input is computed in float64
    assert uv32.dtype == np.float64
    assert np.abs(uv32 - _cv2_project(cam, pts.astype(np.float32))).max() < 1e-6


def test_project_matches_cv2_wide_and_other_coefficients(rng):
    # pincushion with k3 and both tangential terms: no fold-back at all, so everything in front must match
    other = PinholeCamera.from_intrinsics(500.0, 480.0, 321.3, 239.7, [0.08, 0.01, -0.001, 0.0015, 0.002], 640, 480)
    assert other.max_r2 == np.inf
    pts = _points_in_front(rng, 1000, 1.5, 1.5)
    uv, _ = other.project(pts)
    assert np.abs(uv - _cv2_project(other, pts)).max() < 1e-6
    # RELLIS-3D well outside the image but inside the monotonic zone (r^2 < 1.6): still cv2's numbers
    cam = PinholeCamera.from_intrinsics(2813.643275, 2808.326079, 969.285772, 624.049972, RELLIS_D, 1920, 1200)
    pts = _points_in_front(rng, 1000, 0.85, 0.85)
    uv, _ = cam.project(pts)
    assert np.isfinite(uv).all()
    assert np.abs(uv - _cv2_project(cam, pts)).max() < 1e-6


def test_distort_formula(cam):
    k1, k2, p1, p2, k3 = RELLIS_D
    x, y = 0.3, -0.2
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd, yd = cam.distort(np.array([x]), np.array([y]))
    assert xd[0] == pytest.approx(x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), abs=1e-15)
    assert yd[0] == pytest.approx(y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y, abs=1e-15)


def test_without_distortion_the_coordinates_come_back_unchanged_and_projection_matches_opencv():
    camera = PinholeCamera.from_intrinsics(718.856, 718.856, 607.1928, 185.2157, [0.0] * 5, 1241, 376)
    x, y = np.array([0.3, -0.7, 0.0]), np.array([-0.2, 0.1, 0.0])
    xd, yd = camera.distort(x, y)
    np.testing.assert_array_equal(xd, x)
    np.testing.assert_array_equal(yd, y)
    assert xd is not x and yd is not y
    pts = _points_in_front(np.random.default_rng(3), 200, 0.8, 0.3)
    uv, _ = camera.project(pts)
    assert np.abs(uv - _cv2_project(camera, pts)).max() < 1e-9


def test_max_r2_is_where_the_radial_model_turns(cam):
    # 1 + 3 k1 s + 5 k2 s^2 = 0 for RELLIS-3D (k3 = 0): s = 1.6289, i.e. 51.9 degrees off axis
    k1, k2 = RELLIS_D[:2]
    expected = (-3 * k1 - np.sqrt(9 * k1**2 - 20 * k2)) / (10 * k2)
    assert cam.max_r2 == pytest.approx(expected, rel=1e-12)
    assert cam.max_r2 == pytest.approx(1.62888, abs=1e-4)
    r = np.linspace(0, np.sqrt(cam.max_r2) * 1.5, 3001)
    rd = r * (1 + k1 * r**2 + k2 * r**4)
    turn = r[np.argmax(rd)]
    assert turn == pytest.approx(np.sqrt(cam.max_r2), abs=2e-3)
    assert PinholeCamera.from_intrinsics(100, 100, 50, 50, None, 100, 100).max_r2 == np.inf


def test_far_outside_fov_is_never_inside(cam):
    k1, k2 = RELLIS_D[:2]
    # radial(s) = 0 at s = 4.14 (r = 2.03, 64 degrees off axis): plumb_bob maps it next to the principal point
    s0 = (-k1 - np.sqrt(k1**2 - 4 * k2)) / (2 * k2)
    far = np.array([[np.sqrt(s0) * 10.0, 0.0, 10.0]])
    ref = _cv2_project(cam, far)[0]
    assert 0 <= ref[0] < cam.width and 0 <= ref[1] < cam.height  # OpenCV folds it back into the image
    uv, z = cam.project(far)
    assert np.isnan(uv).all()
    assert not cam.in_view_mask(uv, z).any()
    # every direction of the hemisphere beyond the guard angle, all azimuths: none reported inside, even with margin
    theta = np.radians(np.linspace(52.0, 89.9, 400))
    phi = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    T, P = np.meshgrid(theta, phi)
    dirs = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], axis=-1).reshape(-1, 3)
    uv, z = cam.project(dirs * 7.0)
    assert not cam.in_view_mask(uv, z, margin_px=200).any()
    assert (cam.in_view_mask(_cv2_project(cam, dirs * 7.0), z)).any()  # whereas plain cv2 has fold-back hits


def test_in_view_mask_boundaries(cam):
    uv = np.array([[0.0, 0.0], [1919.999, 1199.999], [1920.0, 10.0], [-1e-9, 10.0], [10.0, 1200.0], [5.0, 5.0],
                   [np.nan, 5.0]])
    z = np.array([1.0, 1.0, 1.0, 1.0, 1.0, -1.0, 1.0])
    np.testing.assert_array_equal(cam.in_view_mask(uv, z), [True, True, False, False, False, False, False])
    np.testing.assert_array_equal(cam.in_view_mask(uv, z, margin_px=1.0)[:5], [True, True, True, True, True])
    assert not cam.in_view_mask(np.array([[0.5, 0.5]]), np.ones(1), margin_px=-1.0)[0]


def test_pixel_rays_round_trip_whole_image(cam):
    u = np.concatenate([np.arange(0, cam.width, 7.0), [-0.5, cam.width - 1.0, cam.width - 0.5]])
    v = np.concatenate([np.arange(0, cam.height, 7.0), [-0.5, cam.height - 1.0, cam.height - 0.5]])
    U, V = np.meshgrid(u, v)
    rays = cam.pixel_rays(U.ravel(), V.ravel())
    assert rays.shape == (U.size, 3)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    assert (rays[:, 2] > 0).all()
    uv, _ = cam.project(rays * 13.0)
    err = np.abs(uv - np.stack([U.ravel(), V.ravel()], axis=1)).max()
    assert err < 1e-4, err
    # independent check against OpenCV's iterative undistortion
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    src = np.stack([U.ravel(), V.ravel()], axis=1)[::11].reshape(-1, 1, 2)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x
        xy = cv2.undistortPointsIter(src, cam.K, cam.D, np.eye(3), np.eye(3), crit)
    else:  # OpenCV 5 folded it into undistortPoints
        xy = cv2.undistortPoints(src, cam.K, cam.D, R=np.eye(3), P=np.eye(3), criteria=crit)
    xy = xy.reshape(-1, 2)
    np.testing.assert_allclose(rays[::11, :2] / rays[::11, 2:], xy, atol=1e-8)


def test_pixel_grid_rays(cam):
    small = cam.scaled(240, 150)
    grid = small.pixel_grid_rays()
    assert grid.shape == (150, 240, 3)
    uv, _ = small.project(grid.reshape(-1, 3))
    V, U = np.mgrid[0:150, 0:240]
    assert np.abs(uv[:, 0] - U.ravel()).max() < 1e-6
    assert np.abs(uv[:, 1] - V.ravel()).max() < 1e-6
    np.testing.assert_allclose(grid[37, 101], small.pixel_rays(np.array([101.0]), np.array([37.0]))[0])


def test_scaled_intrinsics_and_projection(cam, rng):
    half = cam.scaled(960, 600)
    assert half.fx == pytest.approx(cam.fx * 0.5) and half.fy == pytest.approx(cam.fy * 0.5)
    assert half.cx == pytest.approx((cam.cx + 0.5) * 0.5 - 0.5)
    assert half.cy == pytest.approx((cam.cy + 0.5) * 0.5 - 0.5)
    np.testing.assert_array_equal(half.D, cam.D)
    assert (half.width, half.height) == (960, 600)
    assert cam.scaled(1920, 1200) == cam
    pts = _points_in_front(rng, 500, 0.4, 0.26)
    for w, h in [(960, 600), (640, 400), (1280, 720), (3840, 2400)]:
        sx, sy = w / cam.width, h / cam.height
        uv, _ = cam.project(pts)
        uv2, _ = cam.scaled(w, h).project(pts)
        np.testing.assert_allclose(uv2[:, 0], (uv[:, 0] + 0.5) * sx - 0.5, atol=1e-9)
        np.testing.assert_allclose(uv2[:, 1], (uv[:, 1] + 0.5) * sy - 0.5, atol=1e-9)


def _render_dot(width: int, height: int, u0: float, v0: float, sigma: float) -> np.ndarray:
    V, U = np.mgrid[0:height, 0:width].astype(np.float64)  # pixel centres at integers
    return np.exp(-((U - u0) ** 2 + (V - v0) ** 2) / (2 * sigma**2)).astype(np.float32)


def _centroid(img: np.ndarray) -> np.ndarray:
    V, U = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    w = img.astype(np.float64)
    return np.array([(U * w).sum() / w.sum(), (V * w).sum() / w.sum()])


@pytest.mark.parametrize(
    "size,interp", [((160, 100), cv2.INTER_AREA), ((480, 300), cv2.INTER_LINEAR), ((1280, 800), cv2.INTER_LINEAR)]
)
def test_scaled_matches_cv2_resize(size, interp):
    cam = PinholeCamera.from_intrinsics(700.0, 690.0, 321.7, 198.2, RELLIS_D, 640, 400)
    point = np.array([[0.31, -0.17, 2.0]])
    u0, v0 = cam.project(point)[0][0]
    img = _render_dot(cam.width, cam.height, u0, v0, sigma=8.0)
    small = cv2.resize(img, size, interpolation=interp)
    got = _centroid(small)
    want = cam.scaled(*size).project(point)[0][0]
    assert np.abs(got - want).max() < 0.02, (got, want)
    # the naive cx' = cx * s convention is off by |0.5 * (1 - s)| px (0.125 to 0.375 px here): the test can tell
    naive = np.array([u0 * size[0] / 640, v0 * size[1] / 400])
    assert np.abs(naive - got).max() > 0.1


def test_bad_construction_raises():
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    good = PinholeCamera(K, np.zeros(5), 100, 80)
    assert good.fx == 100.0 and good.cy == 40.0
    PinholeCamera(K, np.zeros((1, 5)), 100, 80)  # OpenCV's (1, 5) layout is accepted
    bad = [
        (np.eye(3)[:2], np.zeros(5), 100, 80, "3x3"),
        (K, np.zeros(4), 100, 80, "5 plumb_bob"),
        (K, np.zeros(8), 100, 80, "5 plumb_bob"),
        (K, np.zeros((5, 5)), 100, 80, "5 plumb_bob"),
        (np.diag([0.0, 100.0, 1.0]), np.zeros(5), 100, 80, "positive"),
        (np.diag([100.0, -1.0, 1.0]), np.zeros(5), 100, 80, "positive"),
        (np.array([[100.0, 1.0, 50], [0, 100.0, 40], [0, 0, 1]]), np.zeros(5), 100, 80, "skew"),
        (np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 2]]), np.zeros(5), 100, 80, "no skew"),
        (K, [np.nan, 0, 0, 0, 0], 100, 80, "finite"),
        (K, np.zeros(5), 0, 80, "width"),
        (K, np.zeros(5), 100, -3, "height"),
        (K, np.zeros(5), 100.0, 80, "width"),
    ]
    for K_, D_, w, h, msg in bad:
        with pytest.raises(ValueError, match=msg):
            PinholeCamera(K_, D_, w, h)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        good.project(np.zeros((4, 2)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        good.width = 5  # type: ignore[misc]
    with pytest.raises(ValueError):
        good.K[0, 0] = 1.0  # read-only copy
