"""``--intrinsics FILE``: the camera's intrinsics for a drive that has no ``CameraInfo`` (or to override it).

YAML or JSON in one of two forms:

- the ROS camera calibration file (``camera_calibration`` / ``camera_info_manager``)::

      image_width: 1920
      image_height: 1200
      distortion_model: plumb_bob
      camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
      distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}

- or plainly ``width``, ``height``, ``K`` (3x3 rows or 9 numbers) and ``D`` (up to 5 plumb_bob coefficients,
  zero-padded; absent = no distortion).

Only the ``plumb_bob`` model (OpenCV's 5 coefficients, :mod:`pipeline.camera`) is supported.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from pipeline.camera import PinholeCamera, plumb_bob_coefficients
from pipeline.errors import InputError

__all__ = ["IntrinsicsError", "camera_from_parameters", "read_intrinsics"]


class IntrinsicsError(InputError):
    """Camera intrinsics that calibpipe cannot use."""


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
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise IntrinsicsError(f"{where}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError:
        raise IntrinsicsError(f"{where}: not valid YAML or JSON") from None
    if not isinstance(data, dict):
        raise IntrinsicsError(f"{where}: expected a mapping with image_width/image_height/camera_matrix or "
                              "width/height/K")
    if "camera_matrix" in data:
        coefficients = data.get("distortion_coefficients")
        D = coefficients.get("data") if isinstance(coefficients, dict) else coefficients
        return camera_from_parameters(_data(data, "camera_matrix", where), D, data.get("image_width"), data.get("image_height"),
                                      str(data.get("distortion_model", "plumb_bob")), where)
    return camera_from_parameters(_data(data, "K", where), data.get("D"), data.get("width"), data.get("height"),
                                  str(data.get("distortion_model", "plumb_bob")), where)
