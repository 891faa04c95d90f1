"""Tests for pipeline.io.claim_calibration: the CLAIM gt.json (w, x, y, z quaternion), the --calib file of
``calibpipe import frames`` in both forms, every bad input, and the real KITTI example against sequence 00's calib."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.core.geometry import (
    euler_xyz_to_matrix,
    make_transform,
    matrix_to_quaternion_xyzw,
    rotation_angle,
    transform_points,
)
from pipeline.errors import InputError
from pipeline.io.calibration_files import read_initial_guess, read_intrinsics
from pipeline.io.claim_calibration import (
    CLAIM_KEYS,
    CalibFileError,
    read_calib_file,
    read_claim_calibration,
)
from pipeline.io.pcd import read_pcd
from pipeline.io.rellis_files import FormatError

CLAIM_KITTI = Path("claim/example_dataset/KITTI")
KITTI_SIZE = (1241, 376)  # image_2 of odometry sequence 00
KITTI_K = [718.856, 718.856, 607.1928, 185.2157]
# KITTI odometry sequence 00, calib.txt: Tr (Velodyne -> rectified cam0) and P2 (rectified cam2's projection)
KITTI_00_TR = np.array([
    4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02,
    -7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02,
    9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01,
]).reshape(3, 4)
KITTI_00_P2 = np.array([
    7.188560000000e+02, 0.0, 6.071928000000e+02, 4.538225000000e+01,
    0.0, 7.188560000000e+02, 1.852157000000e+02, -1.130887000000e-01,
    0.0, 0.0, 1.0, 3.779761000000e-03,
]).reshape(3, 4)

DOC = {
    "intrinsics": {"K": [700.0, 710.0, 600.0, 180.0], "D": [-0.1, 0.02, 0.001, -0.002, 0.0]},
    "extrinsics": {"translation": [0.05, -0.06, -0.29], "rotation": [0.5, -0.5, 0.5, -0.5]},
}


def random_rigid(rng: np.random.Generator) -> np.ndarray:
    return make_transform(euler_xyz_to_matrix(*rng.uniform(-np.pi, np.pi, 3)), rng.normal(0, 1, 3))


def claim_doc(T: np.ndarray, scale: float = 1.0) -> dict:
    x, y, z, w = matrix_to_quaternion_xyzw(T[:3, :3]) * scale
    doc = copy.deepcopy(DOC)
    doc["extrinsics"] = {"translation": T[:3, 3].tolist(), "rotation": [w, x, y, z]}
    return doc


def write_json(path: Path, doc) -> Path:
    path.write_text(json.dumps(doc, indent=4))
    return path


# ---------------------------------------------------------------------------------------------------- CLAIM form
def test_claim_round_trip(tmp_path, rng):
    for i in range(5):
        T = random_rigid(rng)
        for scale in (1.0, -1.0, 3.5):  # the sign does not matter; the quaternion is normalised
            calib = read_claim_calibration(write_json(tmp_path / f"{i}.json", claim_doc(T, scale)), 640, 480)
            np.testing.assert_allclose(calib.T_cam_lidar, T, atol=1e-12)
            assert calib.form == "claim"
    camera = calib.camera
    assert (camera.width, camera.height) == (640, 480)
    assert (camera.fx, camera.fy, camera.cx, camera.cy) == (700.0, 710.0, 600.0, 180.0)
    np.testing.assert_array_equal(camera.D, DOC["intrinsics"]["D"])


def test_claim_rotation_is_w_first(tmp_path):
    """[cos(a/2), 0, 0, sin(a/2)] is a rotation of a about z when w comes first (and a different one were it read
    x, y, z, w)."""
    a = np.radians(30.0)
    doc = copy.deepcopy(DOC)
    doc["extrinsics"]["rotation"] = [np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)]
    calib = read_claim_calibration(write_json(tmp_path / "gt.json", doc), 10, 10)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(calib.T_cam_lidar[:3, :3], Rz, atol=1e-12)
    np.testing.assert_array_equal(calib.T_cam_lidar[:3, 3], DOC["extrinsics"]["translation"])
    np.testing.assert_array_equal(calib.T_cam_lidar[3], [0, 0, 0, 1])


def _set(doc: dict, key: str, value) -> dict:
    doc = copy.deepcopy(doc)
    *parents, last = key.split(".")
    node = doc
    for part in parents:
        node = node[part]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return doc


_DELETE = object()


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        *((key, _DELETE, f"missing key '{key}' ({n} numbers {what})") for key, (n, what) in CLAIM_KEYS.items()),
        ("intrinsics", _DELETE, "missing key 'intrinsics.K'"),
        ("extrinsics", _DELETE, "missing key 'extrinsics.translation'"),
        ("intrinsics", [1, 2], "key 'intrinsics' must be a mapping, got [1, 2]"),
        ("extrinsics", "T", "key 'extrinsics' must be a mapping, got \"T\""),
        ("intrinsics.K", [700.0, 700.0, 600.0],
         "key 'intrinsics.K': expected 4 finite numbers fx, fy, cx, cy (pixels), got [700.0, 700.0, 600.0]"),
        ("intrinsics.K", [[700, 0, 600], [0, 700, 180], [0, 0, 1]], "key 'intrinsics.K': expected 4 finite numbers"),
        ("intrinsics.K", [700.0, 1e999, 600.0, 180.0], "key 'intrinsics.K': expected 4 finite numbers fx, fy, cx, cy "
                                                       "(pixels), got [700.0, Infinity, 600.0, 180.0]"),
        ("intrinsics.D", [0.0, 0.0, float("nan"), 0.0, 0.0], "key 'intrinsics.D': expected 5 finite numbers"),
        ("intrinsics.K", [700.0, "700", 600.0, 180.0], "key 'intrinsics.K': expected 4 finite numbers"),
        ("intrinsics.K", [700.0, True, 600.0, 180.0], "key 'intrinsics.K': expected 4 finite numbers"),
        ("intrinsics.K", [0.0, 700.0, 600.0, 180.0], "key 'intrinsics.K': expected positive focal lengths fx, fy"),
        ("intrinsics.K", [700.0, -700.0, 600.0, 180.0], "expected positive focal lengths fx, fy, got 700.0, -700.0"),
        ("intrinsics.D", [0.0, 0.0, 0.0, 0.0], "key 'intrinsics.D': expected 5 finite numbers k1, k2, p1, p2, k3"),
        ("intrinsics.D", [0.0] * 8, "key 'intrinsics.D': expected 5 finite numbers"),
        ("intrinsics.D", None, "key 'intrinsics.D': expected 5 finite numbers"),
        ("extrinsics.translation", [0.0, 0.0], "key 'extrinsics.translation': expected 3 finite numbers x, y, z"),
        ("extrinsics.translation", [0.0, -1e999, 0.0], "key 'extrinsics.translation': expected 3 finite numbers"),
        ("extrinsics.rotation", [1.0, 0.0, 0.0], "key 'extrinsics.rotation': expected 4 finite numbers a quaternion "
                                                 "w, x, y, z (scalar first)"),
        ("extrinsics.rotation", [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "key 'extrinsics.rotation': expected 4 finite"),
        ("extrinsics.rotation", [0.0, 0.0, 0.0, 0.0], "key 'extrinsics.rotation': the zero quaternion is not a "
                                                      "rotation"),
    ],
)
def test_bad_claim_file(tmp_path, key, value, match):
    path = write_json(tmp_path / "gt.json", _set(DOC, key, value))
    with pytest.raises(FormatError) as info:
        read_claim_calibration(path, 100, 100)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message and match in message, message
    with pytest.raises(CalibFileError) as info:
        read_calib_file(path, 100, 100)
    assert str(info.value) == f"--calib {message}"


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ('{"intrinsics": {"K": [1, 2, 3, 4]', "not valid JSON (Expecting ',' delimiter at line 1 column 34)"),
        ('{"intrinsics": {"K": [1, 2, 3, 1e999], "D": [0, 0, 0, 0, 0]}}',
         "key 'intrinsics.K': expected 4 finite numbers fx, fy, cx, cy (pixels), got [1, 2, 3, Infinity]"),
        ('{"intrinsics": {"K": [1, 2, 3, 4], "K": [1, 2, 3, 4]}}', "not valid JSON for calibpipe (key 'K' given "
                                                                   "twice)"),
        ("[1, 2, 3]", "expected a JSON object with keys 'intrinsics' and 'extrinsics', got [1, 2, 3]"),
        ("intrinsics:\n  K: [1, 2, 3, 4]\n", "not valid JSON (Expecting value at line 1 column 1)"),
    ],
)
def test_bad_claim_json(tmp_path, content, match):
    path = tmp_path / "gt.json"
    path.write_text(content)
    with pytest.raises(FormatError) as info:
        read_claim_calibration(path, 100, 100)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message and match in message, message


def test_unreadable_claim_file(tmp_path):
    with pytest.raises(FormatError, match="cannot read the file"):
        read_claim_calibration(tmp_path / "missing.json", 100, 100)
    (tmp_path / "latin.json").write_bytes(b'{"intrinsics": "\xe9"}')
    with pytest.raises(FormatError, match="expected a UTF-8 JSON file"):
        read_claim_calibration(tmp_path / "latin.json", 100, 100)


# ---------------------------------------------------------------------------------------------------- --calib FILE
def product_doc(T: np.ndarray) -> dict:
    return {
        "T_cam_lidar": T.tolist(),
        "width": 1241,
        "height": 376,
        "K": [[718.856, 0, 607.1928], [0, 718.856, 185.2157], [0, 0, 1]],
        "D": [0.01, 0, 0, 0, 0],
    }


@pytest.mark.parametrize("suffix", ["yaml", "json"])
def test_calib_file_in_calibpipe_forms(tmp_path, rng, suffix):
    T = random_rigid(rng)
    path = tmp_path / f"calib.{suffix}"
    doc = product_doc(T)
    path.write_text(json.dumps(doc) if suffix == "json" else yaml.safe_dump(doc))
    calib = read_calib_file(path, 1241, 376)
    assert calib.form == "calibpipe"
    np.testing.assert_allclose(calib.T_cam_lidar, T, atol=1e-12)
    assert (calib.camera.width, calib.camera.height, calib.camera.fx, calib.camera.cy) == (1241, 376, 718.856, 185.2157)
    np.testing.assert_array_equal(calib.camera.D, [0.01, 0, 0, 0, 0])
    # the same file is an --initial and an --intrinsics file
    np.testing.assert_array_equal(read_initial_guess(path), calib.T_cam_lidar)
    assert read_intrinsics(path) == calib.camera


def test_calib_file_with_quaternion_xyzw_and_ros_camera_keys(tmp_path, rng):
    T = random_rigid(rng)
    doc = {
        "translation": T[:3, 3].tolist(),
        "quaternion_xyzw": matrix_to_quaternion_xyzw(T[:3, :3]).tolist(),  # x, y, z, w: calibpipe's order
        "image_width": 640,
        "image_height": 480,
        "distortion_model": "plumb_bob",
        "camera_matrix": {"rows": 3, "cols": 3, "data": [500, 0, 320, 0, 500, 240, 0, 0, 1]},
        "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0, 0, 0, 0, 0]},
    }
    path = tmp_path / "calib.yaml"
    path.write_text(yaml.safe_dump(doc))
    calib = read_calib_file(path, 640, 480)
    np.testing.assert_allclose(calib.T_cam_lidar, T, atol=1e-12)
    assert (calib.camera.fx, calib.camera.cx, calib.form) == (500.0, 320.0, "calibpipe")


def test_calib_file_recognises_the_claim_form(tmp_path, rng):
    T = random_rigid(rng)
    path = write_json(tmp_path / "gt.json", claim_doc(T))
    calib = read_calib_file(path, 320, 200)
    assert calib.form == "claim" and (calib.camera.width, calib.camera.height) == (320, 200)
    np.testing.assert_allclose(calib.T_cam_lidar, T, atol=1e-12)
    only_intrinsics = write_json(tmp_path / "half.json", {"intrinsics": DOC["intrinsics"]})
    with pytest.raises(CalibFileError, match=r"^--calib .*half.json: missing key 'extrinsics.translation'"):
        read_calib_file(only_intrinsics, 320, 200)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"T_cam_lidar": _DELETE}, "expected T_cam_lidar (4x4), T_lidar_cam (4x4), translation + quaternion_xyzw, or "
                                   "a calibpipe report.json; found keys width, height, K, D"),
        ({"T_cam_lidar": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "T_cam_lidar: expected a finite 4x4 matrix"),
        ({"K": _DELETE}, "missing K"),
        ({"width": _DELETE}, "missing the image width and height"),
        ({"width": 1920, "height": 1200}, "the intrinsics are for 1920x1200 images, the frames are 1241x376"),
        ({"D": [0, 0, 0, 0, 0, 0, 0, 1]}, "plumb_bob has 5 coefficients"),
    ],
)
def test_bad_calib_file_in_calibpipe_forms(tmp_path, rng, change, match):
    doc = product_doc(random_rigid(rng))
    for key, value in change.items():
        doc = _set(doc, key, value)
    path = tmp_path / "calib.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(CalibFileError) as info:
        read_calib_file(path, 1241, 376)
    message = str(info.value)
    assert isinstance(info.value, InputError)
    assert message.startswith(f"--calib {path}: ") and "\n" not in message and match in message, message


def test_unreadable_calib_file(tmp_path):
    with pytest.raises(CalibFileError, match=r"^--calib .*missing.yaml: cannot read \(No such file or directory\)"):
        read_calib_file(tmp_path / "missing.yaml", 100, 100)
    (tmp_path / "bad.yaml").write_text("T_cam_lidar: [1, 2\n")
    with pytest.raises(CalibFileError, match=r"^--calib .*bad.yaml: not valid YAML or JSON$"):
        read_calib_file(tmp_path / "bad.yaml", 100, 100)
    (tmp_path / "list.yaml").write_text(yaml.safe_dump(np.eye(4).tolist()))  # an extrinsic, but no camera
    with pytest.raises(CalibFileError, match=r"^--calib .*list.yaml: expected a mapping with image_width"):
        read_calib_file(tmp_path / "list.yaml", 100, 100)


# ---------------------------------------------------------------------------------------------------- real data
@pytest.fixture(scope="module")
def claim_kitti(realdata) -> Path:
    folder = realdata / CLAIM_KITTI
    if not (folder / "gt.json").is_file():
        pytest.skip(f"{folder / 'gt.json'} not found")
    return folder


def test_real_claim_gt_json(claim_kitti):
    calib = read_calib_file(claim_kitti / "gt.json", *KITTI_SIZE)
    assert calib.form == "claim"
    camera = calib.camera
    assert [camera.fx, camera.fy, camera.cx, camera.cy] == KITTI_K and (camera.width, camera.height) == KITTI_SIZE
    np.testing.assert_array_equal(camera.D, np.zeros(5))
    R, t = calib.T_cam_lidar[:3, :3], calib.T_cam_lidar[:3, 3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(calib.T_cam_lidar[3], [0, 0, 0, 1])
    # the rotation of sequence 00's Tr: PROVENANCE.md says within 0.015 degrees; it is 3.4e-6 degrees
    assert np.degrees(rotation_angle(R.T @ KITTI_00_TR[:, :3])) < 1e-4
    # the translation is Tr's plus image_2's offset from cam0, K^-1 P2[:, 3] (0.060 m in x)
    offset = np.linalg.solve(KITTI_00_P2[:, :3], KITTI_00_P2[:, 3])
    assert offset[0] == pytest.approx(0.0599, abs=1e-4)
    np.testing.assert_allclose(t, KITTI_00_TR[:, 3] + offset, atol=1e-5)  # gt.json has 7 significant digits


def test_real_claim_projection(claim_kitti):
    """Projecting the first cloud with gt.json puts ~19k points in the 1241x376 image (PROVENANCE.md)."""
    calib = read_calib_file(claim_kitti / "gt.json", *KITTI_SIZE)
    points = read_pcd(claim_kitti / "pcd" / "000000.pcd").points
    in_cam = transform_points(calib.T_cam_lidar, points.astype(np.float64))
    front = in_cam[:, 2] > 0.1
    uv, z = calib.camera.project(in_cam[front])
    in_view = calib.camera.in_view_mask(uv, z).sum()
    assert 17_000 < in_view < 21_000, in_view
