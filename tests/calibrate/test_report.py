"""Report pieces: the result section, the correction reading, and the ROS snippets (exact numbers)."""

import re

import numpy as np

from pipeline.calibrate.report import correction_section, result_section, ros_snippets
from pipeline.core.geometry import euler_xyz_to_matrix, make_transform, quaternion_xyzw_to_matrix


def test_result_section_round_trips():
    T = make_transform(euler_xyz_to_matrix(0.1, -0.2, 0.3), [1.0, 2.0, 3.0])
    r = result_section(T)
    np.testing.assert_allclose(r["T_cam_lidar"], T, atol=0)
    np.testing.assert_allclose(np.array(r["T_lidar_cam"]) @ T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(quaternion_xyzw_to_matrix(r["quaternion_xyzw"]), T[:3, :3], atol=1e-12)
    np.testing.assert_allclose(r["rpy_deg"], np.rad2deg([0.1, -0.2, 0.3]), atol=1e-10)


def test_correction_is_read_in_the_camera_frame():
    T_initial = make_transform(euler_xyz_to_matrix(-1.5, 0.1, -1.6), [0.2, -0.1, 0.4])
    delta = make_transform(euler_xyz_to_matrix(np.deg2rad(1.0), 0, np.deg2rad(-2.0)), [0.03, 0, -0.04])
    c = correction_section(T_initial, delta @ T_initial)
    np.testing.assert_allclose(c["translation_cm"], [3.0, 0.0, -4.0], atol=1e-9)
    np.testing.assert_allclose(c["rotation_deg"], [1.0, 0.0, -2.0], atol=1e-9)
    np.testing.assert_allclose(c["translation_norm_cm"], 5.0, atol=1e-9)


def test_ros_snippets_carry_the_transform():
    T = make_transform(euler_xyz_to_matrix(0.0, 0.0, np.pi / 2), [0.5, -0.25, 1.0])
    s = ros_snippets(T, "base_link", "camera_optical")
    assert s["static_transform_publisher"] == (
        "ros2 run tf2_ros static_transform_publisher --x 0.5 --y -0.25 --z 1 --qx 0 --qy 0 --qz 0.707106781 "
        "--qw 0.707106781 --frame-id base_link --child-frame-id camera_optical")
    assert '<parent link="base_link"/>' in s["urdf_joint"] and '<child link="camera_optical"/>' in s["urdf_joint"]
    rpy = [float(v) for v in re.search(r'rpy="([^"]+)"', s["urdf_joint"]).group(1).split()]
    np.testing.assert_allclose(rpy, [0, 0, np.pi / 2], atol=1e-9)
