"""``--initial FILE``: an initial extrinsic ``T_cam_lidar`` given by the user instead of the drive's ``/tf_static``.

The file is YAML or JSON (JSON is YAML) holding one of:

- ``T_cam_lidar``: a 4x4 matrix (list of 4 rows) mapping LiDAR points into the camera optical frame;
- ``T_lidar_cam``: the same, the other way (it is inverted);
- ``translation`` ``[x, y, z]`` (metres) and ``quaternion_xyzw`` ``[x, y, z, w]`` of ``T_cam_lidar``
  (the camera-from-LiDAR transform; the quaternion is normalised);
- a calibpipe ``report.json``: its ``result.T_cam_lidar`` (refine a previous calibration);
- or just a 4x4 matrix at the top level (read as ``T_cam_lidar``).

A matrix must be rigid: finite, last row ``[0, 0, 0, 1]`` and an orthonormal rotation with determinant +1 to 1e-6.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from pipeline.errors import InputError
from pipeline.geometry import invert_transform, make_transform, quaternion_xyzw_to_matrix

__all__ = ["InitialGuessError", "read_initial_guess"]

_RIGID_TOL = 1e-6
FORMS = "T_cam_lidar (4x4), T_lidar_cam (4x4), translation + quaternion_xyzw, or a calibpipe report.json"


class InitialGuessError(InputError):
    """The ``--initial`` file cannot be read as an extrinsic."""


def _matrix(value, where: str) -> np.ndarray:
    try:
        T = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InitialGuessError(f"{where}: expected a 4x4 matrix of numbers") from None
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InitialGuessError(f"{where}: expected a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if (np.abs(T[3] - [0, 0, 0, 1]).max() > _RIGID_TOL or np.abs(R.T @ R - np.eye(3)).max() > _RIGID_TOL
            or np.linalg.det(R) < 0):
        raise InitialGuessError(f"{where}: not a rigid transform (the rotation must be orthonormal with det +1 and the "
                                "last row 0 0 0 1)")
    return T


def _vector(value, size: int, where: str) -> np.ndarray:
    try:
        v = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (size,) or not np.isfinite(v).all():
        raise InitialGuessError(f"{where}: expected {size} finite numbers, got {value!r}")
    return v


def read_initial_guess(path: str | Path) -> np.ndarray:
    """``T_cam_lidar`` (4x4 float64) from an ``--initial`` file (see the module docstring)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise InitialGuessError(f"--initial {path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError:
        raise InitialGuessError(f"--initial {path}: not valid YAML or JSON") from None
    where = f"--initial {path}"
    if isinstance(data, list):
        return _matrix(data, where)
    if not isinstance(data, dict):
        raise InitialGuessError(f"{where}: expected {FORMS}")
    if isinstance(data.get("result"), dict) and "T_cam_lidar" in data["result"]:
        return _matrix(data["result"]["T_cam_lidar"], f"{where}: result.T_cam_lidar")
    if "T_cam_lidar" in data:
        return _matrix(data["T_cam_lidar"], f"{where}: T_cam_lidar")
    if "T_lidar_cam" in data:
        return invert_transform(_matrix(data["T_lidar_cam"], f"{where}: T_lidar_cam"))
    if "translation" in data and "quaternion_xyzw" in data:
        t = _vector(data["translation"], 3, f"{where}: translation")
        q = _vector(data["quaternion_xyzw"], 4, f"{where}: quaternion_xyzw")
        if np.linalg.norm(q) < 1e-9:
            raise InitialGuessError(f"{where}: quaternion_xyzw: the zero quaternion is not a rotation")
        return make_transform(quaternion_xyzw_to_matrix(q / np.linalg.norm(q)), t)
    raise InitialGuessError(f"{where}: expected {FORMS}; found keys {', '.join(map(str, data)) or 'none'}")
