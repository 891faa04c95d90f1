"""The calibration files a user gives: an extrinsic (``calibrate --initial FILE``, the trusted extrinsics of
``dataset.trusted``) and camera intrinsics (``--intrinsics FILE``, for a drive without ``CameraInfo``). Both are YAML
or JSON (JSON is YAML).

``--initial FILE`` holds one of:

- ``T_cam_lidar``: a 4x4 matrix (list of 4 rows) mapping LiDAR points into the camera optical frame;
- ``T_lidar_cam``: the same, the other way (it is inverted);
- ``translation`` ``[x, y, z]`` (metres) and ``quaternion_xyzw`` ``[x, y, z, w]`` of ``T_cam_lidar``
  (the camera-from-LiDAR transform; the quaternion is normalised);
- a calibpipe ``report.json``: its ``result.T_cam_lidar`` (refine a previous calibration);
- or just a 4x4 matrix at the top level (read as ``T_cam_lidar``).

A matrix must be rigid: finite, last row ``[0, 0, 0, 1]`` and an orthonormal rotation with determinant +1 to 1e-6.

``--intrinsics FILE`` is in one of two forms:

- the ROS camera calibration file (``camera_calibration`` / ``camera_info_manager``)::

      image_width: 1920
      image_height: 1200
      distortion_model: plumb_bob
      camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
      distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}

- or plainly ``width``, ``height``, ``K`` (3x3 rows or 9 numbers) and ``D`` (up to 5 plumb_bob coefficients,
  zero-padded; absent = no distortion).

Only the ``plumb_bob`` model (OpenCV's 5 coefficients, :mod:`pipeline.core.camera`) is supported.

Both kinds of file are read with :class:`~pipeline.core.user_yaml.GuardedLoader`: an alias bomb, a recursive alias,
nesting too deep or a key given twice is a one-line error naming the file, and messages show a short preview of a bad
value.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from pipeline.core.camera import PinholeCamera, plumb_bob_coefficients
from pipeline.core.geometry import invert_transform, make_transform, quaternion_xyzw_to_matrix
from pipeline.core.user_yaml import YamlRefused, load_yaml, preview, shorten
from pipeline.errors import InputError

__all__ = [
    "CalibrationInputError",
    "InitialGuessError",
    "IntrinsicsError",
    "camera_from_parameters",
    "read_initial_guess",
    "read_intrinsics",
]

_RIGID_TOL = 1e-6
FORMS = "T_cam_lidar (4x4), T_lidar_cam (4x4), translation + quaternion_xyzw, or a calibpipe report.json"


class CalibrationInputError(InputError):
    """A calibration file given by the user cannot be used."""


class InitialGuessError(CalibrationInputError):
    """The ``--initial`` file cannot be read as an extrinsic."""


class IntrinsicsError(CalibrationInputError):
    """Camera intrinsics that calibpipe cannot use."""


def _load(path: Path, where: str, error: type[CalibrationInputError]):
    try:
        return load_yaml(path.read_text())
    except OSError as exc:
        raise error(f"{where}: cannot read ({exc.strerror})") from None
    except YamlRefused as exc:
        raise error(f"{where}: {exc}") from None
    except yaml.YAMLError:
        raise error(f"{where}: not valid YAML or JSON") from None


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
        raise InitialGuessError(f"{where}: expected {size} finite numbers, got {preview(value)}")
    return v


def read_initial_guess(path: str | Path, where: str | None = None, accepted_only: bool = False) -> np.ndarray:
    """``T_cam_lidar`` (4x4 float64) from an ``--initial`` file (see the module docstring); messages start with
    ``where`` (``--initial PATH`` by default). With ``accepted_only`` (a trusted extrinsic) a calibpipe report, JSON or
    YAML, is read only when its ``quality.accepted`` is true."""
    path = Path(path)
    where = where or f"--initial {path}"
    data = _load(path, where, InitialGuessError)
    if isinstance(data, list):
        return _matrix(data, where)
    if not isinstance(data, dict):
        raise InitialGuessError(f"{where}: expected {FORMS}")
    if accepted_only and ("quality" in data or isinstance(data.get("result"), dict)):
        quality = data.get("quality")
        if not (isinstance(quality, dict) and quality.get("accepted") is True):
            raise InitialGuessError(f"{where}: a report whose result was not accepted (quality.accepted is not true); "
                                    "trust an accepted one")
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
    raise InitialGuessError(f"{where}: expected {FORMS}; found keys {shorten(', '.join(map(str, data))) or 'none'}")


def camera_from_parameters(K, D, width, height, model: str, where: str) -> PinholeCamera:
    """A :class:`PinholeCamera` from raw values; :class:`IntrinsicsError` prefixed with ``where`` when they are not
    a usable plumb_bob camera."""
    try:
        K = np.array(K, dtype=np.float64).reshape(3, 3)
        D = plumb_bob_coefficients(model, D if D is not None else [])
    except (TypeError, ValueError) as exc:
        raise IntrinsicsError(f"{where}: {exc}") from None
    if width is None or height is None:
        raise IntrinsicsError(f"{where}: missing the image width and height")
    try:
        return PinholeCamera(K, D, int(width), int(height))
    except (TypeError, ValueError) as exc:
        raise IntrinsicsError(f"{where}: {str(exc).removeprefix('PinholeCamera: ')}") from None


def _data(node, key: str, where: str):
    value = node.get(key)
    if isinstance(value, dict):
        value = value.get("data")
    if value is None:
        raise IntrinsicsError(f"{where}: missing {key}")
    return value


def read_intrinsics(path: str | Path) -> PinholeCamera:
    """The camera of an ``--intrinsics`` file (see the module docstring)."""
    path = Path(path)
    where = f"--intrinsics {path}"
    data = _load(path, where, IntrinsicsError)
    if not isinstance(data, dict):
        raise IntrinsicsError(f"{where}: expected a mapping with image_width/image_height/camera_matrix or "
                              "width/height/K")
    if "camera_matrix" in data:
        coefficients = data.get("distortion_coefficients")
        D = coefficients.get("data") if isinstance(coefficients, dict) else coefficients
        return camera_from_parameters(
            _data(data, "camera_matrix", where),
            D,
            data.get("image_width"),
            data.get("image_height"),
            str(data.get("distortion_model", "plumb_bob")),
            where,
        )
    return camera_from_parameters(_data(data, "K", where), data.get("D"), data.get("width"), data.get("height"),
                                  str(data.get("distortion_model", "plumb_bob")), where)
