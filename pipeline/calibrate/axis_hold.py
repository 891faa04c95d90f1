"""Corrections of an extrinsic on the six report axes, and holding some axes at a reference.

A correction ``delta = [tx, ty, tz, rx, ry, rz]`` (``(6,)``: metres, radians) moves an extrinsic ``T``
(``T_cam_lidar``, :mod:`pipeline.core.geometry`) in the camera frame: ``T(delta) = [R | t] @ T`` with ``R`` the XYZ
Euler rotation of :func:`pipeline.core.geometry.euler_xyz_to_matrix`, so the six are the report's x, y, z, roll,
pitch, yaw (:data:`pipeline.core.geometry.AXES`). The searches (:mod:`pipeline.calibrate.refine`) and curvatures
(:mod:`pipeline.calibrate.observability`) move extrinsics this way, and an axis the drive does not constrain keeps the
initial guess by :func:`hold`.
"""

from __future__ import annotations

import numpy as np

from pipeline.core.geometry import euler_xyz_to_matrix, make_transform, matrix_to_euler_xyz

__all__ = ["moved", "correction_of", "hold"]


def moved(T: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """``(4, 4)`` ``T(delta) = [R(rx, ry, rz) | t] @ T`` (the module docstring)."""
    return make_transform(euler_xyz_to_matrix(*delta[3:]), delta[:3]) @ T


def correction_of(T_initial: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``(6,)`` the ``delta`` with ``moved(T_initial, delta) == T``."""
    C = T @ np.linalg.inv(T_initial)
    return np.concatenate([C[:3, 3], matrix_to_euler_xyz(C[:3, :3])])


def hold(T_initial: np.ndarray, T: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``(4, 4)`` ``T`` with the correction from ``T_initial`` zeroed on the axes where ``keep`` (``(6,)`` bool) is
    False."""
    return moved(T_initial, np.where(keep, correction_of(T_initial, T), 0.0))
