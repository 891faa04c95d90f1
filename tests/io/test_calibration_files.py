"""User-supplied calibration inputs: ``--initial`` extrinsics and ``--intrinsics`` cameras, and their errors."""

import json

import numpy as np
import pytest

from pipeline.core.geometry import euler_xyz_to_matrix, invert_transform, make_transform, matrix_to_quaternion_xyzw
from pipeline.io.calibration_files import InitialGuessError, IntrinsicsError, read_initial_guess, read_intrinsics

T = make_transform(euler_xyz_to_matrix(-1.55, 0.02, -1.6), [0.1, -0.3, 0.05])


@pytest.mark.parametrize("content", [
    {"T_cam_lidar": T.tolist()},
    {"T_lidar_cam": invert_transform(T).tolist()},
    {"translation": T[:3, 3].tolist(), "quaternion_xyzw": matrix_to_quaternion_xyzw(T[:3, :3]).tolist()},
    {"schema_version": 1, "result": {"T_cam_lidar": T.tolist()}},
    T.tolist(),
])
def test_every_form_reads_the_same_transform(tmp_path, content):
    path = tmp_path / "initial.json"
    path.write_text(json.dumps(content))
    np.testing.assert_allclose(read_initial_guess(path), T, atol=1e-12)


def test_yaml_form(tmp_path):
    path = tmp_path / "initial.yaml"
    path.write_text("translation: [0.1, -0.3, 0.05]\nquaternion_xyzw: [0, 0, 0, 2]  # normalised\n")
    np.testing.assert_allclose(read_initial_guess(path), make_transform(np.eye(3), [0.1, -0.3, 0.05]), atol=1e-15)


@pytest.mark.parametrize("content, message", [
    ("T_cam_lidar: [[1, 0], [0, 1]]", r"T_cam_lidar: expected a finite 4x4 matrix, got shape \(2, 2\)"),
    ("T_cam_lidar: [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", "not a rigid transform"),
    ("translation: [1, 2]\nquaternion_xyzw: [0, 0, 0, 1]", "translation: expected 3 finite numbers"),
    ("translation: [1, 2, 3]\nquaternion_xyzw: [0, 0, 0, 0]", "zero quaternion"),
    ("rotation: 5", "found keys rotation"),
    ("[1, 2", "not valid YAML or JSON"),
])
def test_bad_initial_files_name_the_file_and_what_was_expected(tmp_path, content, message):
    path = tmp_path / "bad.yaml"
    path.write_text(content)
    with pytest.raises(InitialGuessError, match=message) as info:
        read_initial_guess(path)
    assert str(info.value).startswith(f"--initial {path}")


def test_missing_initial_file(tmp_path):
    with pytest.raises(InitialGuessError, match="cannot read"):
        read_initial_guess(tmp_path / "nope.yaml")


ROS_YAML = """image_width: 1920
image_height: 1200
camera_name: pylon
camera_matrix: {rows: 3, cols: 3, data: [2813.64, 0, 969.29, 0, 2808.33, 624.05, 0, 0, 1]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [-0.134313, -0.025905, 0.002181, 0.00084, 0]}
"""


def test_ros_camera_calibration_yaml(tmp_path):
    path = tmp_path / "camera.yaml"
    path.write_text(ROS_YAML)
    camera = read_intrinsics(path)
    assert (camera.width, camera.height) == (1920, 1200)
    np.testing.assert_array_equal(camera.K, [[2813.64, 0, 969.29], [0, 2808.33, 624.05], [0, 0, 1]])
    np.testing.assert_array_equal(camera.D, [-0.134313, -0.025905, 0.002181, 0.00084, 0])


def test_plain_form_pads_distortion(tmp_path):
    path = tmp_path / "camera.json"
    path.write_text(
        json.dumps({"width": 640, "height": 480, "K": [500, 0, 320, 0, 500, 240, 0, 0, 1], "D": [0.1, -0.2]})
    )
    camera = read_intrinsics(path)
    np.testing.assert_array_equal(camera.D, [0.1, -0.2, 0, 0, 0])


@pytest.mark.parametrize(
    "content, message",
    [
        (
            ROS_YAML.replace("plumb_bob", "equidistant"),
            "distortion model .equidistant. with 5 coefficients is not supported",
        ),
        (
            "width: 10\nheight: 10\nK: [1, 0, 0, 0, 1, 0, 0, 0, 1]\nD: [0, 0, 0, 0, 0, 0.1, 0, 0]",
            "plumb_bob has 5 coefficients, got 8",
        ),
        ("K: [500, 0, 320, 0, 500, 240, 0, 0, 1]", "missing the image width and height"),
        ("width: 640\nheight: 480\nK: [-5, 0, 320, 0, 500, 240, 0, 0, 1]", "focal lengths must be positive"),
        ("width: 640\nheight: 480", "missing K"),
    ],
)
def test_bad_intrinsics_files(tmp_path, content, message):
    path = tmp_path / "camera.yaml"
    path.write_text(content)
    with pytest.raises(IntrinsicsError, match=message) as info:
        read_intrinsics(path)
    assert str(info.value).startswith(f"--intrinsics {path}")
