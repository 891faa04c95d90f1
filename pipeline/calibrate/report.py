"""The calibration report: ``report.json`` pieces, and the ROS snippets for the result.

Conventions (:mod:`pipeline.core.geometry`): ``T_cam_lidar`` maps LiDAR points into the camera optical frame; the
correction from the initial guess to the result is ``Delta = T_result @ inv(T_initial)``, a transform of the camera
frame (``p <- Delta @ p`` moves the cloud projected with the initial guess onto the result), read as x, y, z in cm
and roll, pitch, yaw in degrees about the camera axes. ROS snippets publish ``T_parent_child`` for a named
parent/child pair: ``ros2 run tf2_ros static_transform_publisher`` (the flag form of ROS 2 Humble and later) and a
URDF fixed ``<joint>`` whose ``rpy`` is the same fixed-axis roll, pitch, yaw as calibpipe's (``R = Rz Ry Rx``).
The report schema is documented in the README (section "The calibration report"); ``SCHEMA_VERSION`` is bumped on any
change that removes or renames a field.
"""

from __future__ import annotations

import numpy as np

from pipeline.core.geometry import (
    describe_transform,
    invert_transform,
    matrix_to_euler_xyz,
    matrix_to_quaternion_xyzw,
    rotation_angle,
)

__all__ = ["SCHEMA_VERSION", "result_section", "correction_section", "ros_snippets"]

SCHEMA_VERSION = 2


def result_section(T_cam_lidar: np.ndarray) -> dict:
    """``T_cam_lidar`` (4x4), ``translation_m``, ``quaternion_xyzw``, ``rpy_deg`` and the inverse ``T_lidar_cam``."""
    reading = describe_transform(T_cam_lidar)
    return {"T_cam_lidar": reading["matrix"], "translation_m": reading["translation_m"],
            "quaternion_xyzw": reading["quaternion_xyzw"], "rpy_deg": reading["rpy_deg"],
            "T_lidar_cam": invert_transform(T_cam_lidar).tolist()}


def correction_section(T_initial: np.ndarray, T_result: np.ndarray) -> dict:
    """How far the result moved from the initial guess, in the camera frame (cm, degrees)."""
    delta = T_result @ invert_transform(T_initial)
    return {"translation_cm": (delta[:3, 3] * 100.0).tolist(),
            "rotation_deg": np.rad2deg(matrix_to_euler_xyz(delta[:3, :3])).tolist(),
            "translation_norm_cm": float(np.linalg.norm(delta[:3, 3]) * 100.0),
            "angle_deg": float(np.rad2deg(rotation_angle(delta[:3, :3])))}


def _number(value: float) -> str:
    return f"{value:.9f}".rstrip("0").rstrip(".") if value != 0 else "0"


def ros_snippets(T_parent_child: np.ndarray, parent: str, child: str) -> dict:
    """A ``static_transform_publisher`` command line and a URDF ``<joint>`` publishing ``T_parent_child``."""
    t = T_parent_child[:3, 3]
    q = matrix_to_quaternion_xyzw(T_parent_child[:3, :3])
    rpy = matrix_to_euler_xyz(T_parent_child[:3, :3])
    x, y, z = (_number(v) for v in t)
    command = (f"ros2 run tf2_ros static_transform_publisher --x {x} --y {y} --z {z} "
               f"--qx {_number(q[0])} --qy {_number(q[1])} --qz {_number(q[2])} --qw {_number(q[3])} "
               f"--frame-id {parent} --child-frame-id {child}")
    joint = (f'<joint name="{child}_joint" type="fixed">\n'
             f'  <parent link="{parent}"/>\n'
             f'  <child link="{child}"/>\n'
             f'  <origin xyz="{x} {y} {z}" rpy="{" ".join(_number(v) for v in rpy)}"/>\n'
             f'</joint>')
    return {"parent_frame": parent, "child_frame": child, "static_transform_publisher": command, "urdf_joint": joint}
