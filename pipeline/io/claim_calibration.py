"""The calibration JSON of the CLAIM example datasets (``gt.json``), and the ``--calib FILE`` of
``calibpipe import frames``, which is either that JSON or a file in calibpipe's own forms.

CLAIM ``gt.json`` (:func:`read_claim_calibration`)::

    {"intrinsics": {"K": [fx, fy, cx, cy], "D": [k1, k2, p1, p2, k3]},
     "extrinsics": {"translation": [x, y, z], "rotation": [w, x, y, z]}}

- ``extrinsics`` is **T_cam_lidar**: ``p_cam = R(q) @ p_lidar + t`` maps LiDAR points (metres) into the camera
  optical frame (x right, y down, z forward); ``translation`` in metres.
- ``rotation`` is a unit quaternion in **(w, x, y, z) order, the scalar FIRST**. This is *not* calibpipe's order:
  everywhere else calibpipe (and ROS, ``quaternion_xyzw``, :func:`~pipeline.core.geometry.quaternion_xyzw_to_matrix`)
  writes ``[x, y, z, w]``. Read as xyzw by mistake, the real file's rotation is 120 degrees off. The quaternion is
  normalised; its sign does not matter.
- ``K`` is 4 numbers ``fx, fy, cx, cy`` (pixels), not a 3x3 matrix; ``D`` the 5 plumb_bob coefficients
  (:mod:`pipeline.core.camera`; zeros in the KITTI example, whose images are rectified).
- The file has no image size: the caller gives ``width`` and ``height`` (``import frames`` reads them from the first
  image). KITTI odometry's image_2 is 1241 x 376.
- Checked on the real KITTI example (sequence 00, image_2): ``K = [718.856, 718.856, 607.1928, 185.2157]``, ``D``
  zeros; the rotation equals the rotation of sequence 00's ``Tr`` (calib.txt) to 1e-5 degrees and the translation is
  ``Tr``'s plus image_2's offset ``K^-1 P2[:, 3]`` (0.060 m in x).

All four keys are required, with exactly those lengths and finite numbers; a zero quaternion or a non-positive
focal length is refused. Errors are :class:`~pipeline.io.rellis_files.FormatError` ``"<path>: key '<key>': ..."``
(one line). The file is read as JSON; a key given twice is refused.

``--calib FILE`` of ``calibpipe import frames`` (:func:`read_calib_file`) is one of:

- a CLAIM ``gt.json`` as above (recognised by a top-level ``intrinsics`` or ``extrinsics`` key);
- or one YAML/JSON file in calibpipe's own forms (:mod:`pipeline.io.calibration_files`): the keys of an
  ``--initial`` file and those of an ``--intrinsics`` file side by side at its top level, for example::

      T_cam_lidar: [[0, -1, 0, 0], [0, 0, -1, -0.08], [1, 0, 0, -0.27], [0, 0, 0, 1]]
      width: 1241
      height: 376
      K: [[718.856, 0, 607.1928], [0, 718.856, 185.2157], [0, 0, 1]]
      D: [0, 0, 0, 0, 0]

  The extrinsic may also be ``translation`` + ``quaternion_xyzw`` (``[x, y, z, w]``) or ``T_lidar_cam``, and the
  camera the ROS camera calibration keys ``image_width``, ``image_height``, ``camera_matrix`` and
  ``distortion_coefficients``. The two sets of keys do not overlap, so the same file is also valid as
  ``calibrate --initial FILE --intrinsics FILE``, and it is read by ``read_initial_guess`` and ``read_intrinsics``
  of :mod:`pipeline.io.calibration_files` themselves. Its image size must be the frames' ``width`` x ``height``.

Every error of :func:`read_calib_file` is a :class:`CalibFileError` ``"--calib <path>: ..."`` (one line).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import make_transform, quaternion_xyzw_to_matrix
from pipeline.core.user_yaml import load_yaml, preview
from pipeline.io.calibration_files import (
    CalibrationInputError,
    InitialGuessError,
    IntrinsicsError,
    read_initial_guess,
    read_intrinsics,
)
from pipeline.io.rellis_files import FormatError

__all__ = ["CLAIM_KEYS", "CalibFile", "CalibFileError", "read_calib_file", "read_claim_calibration"]

PathLike = str | os.PathLike

#: key -> (length, what the numbers are), every one required
CLAIM_KEYS = {
    "intrinsics.K": (4, "fx, fy, cx, cy (pixels)"),
    "intrinsics.D": (5, "k1, k2, p1, p2, k3 (plumb_bob)"),
    "extrinsics.translation": (3, "x, y, z (metres)"),
    "extrinsics.rotation": (4, "a quaternion w, x, y, z (scalar first)"),
}


class CalibFileError(CalibrationInputError):
    """The ``--calib`` file of ``calibpipe import frames`` cannot be used."""


@dataclass(frozen=True, eq=False)
class CalibFile:
    """What a calibration file gives: ``T_cam_lidar`` (4x4 float64, LiDAR points into the camera optical frame), the
    camera, and the form it was written in (``"claim"`` or ``"calibpipe"``)."""

    T_cam_lidar: np.ndarray
    camera: PinholeCamera
    form: str


# ---------------------------------------------------------------------------------------------------- CLAIM gt.json
def _refuse_twice(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    keys = [key for key, _ in pairs]
    twice = sorted({key for key in keys if keys.count(key) > 1})
    if twice:
        raise ValueError(f"key {twice[0]!r} given twice")
    return dict(pairs)


def _load_json(path: PathLike) -> Any:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"expected a UTF-8 JSON file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise FormatError(path, f"cannot read the file ({exc.strerror})") from None
    try:
        return json.loads(text, object_pairs_hook=_refuse_twice)
    except json.JSONDecodeError as exc:
        raise FormatError(path, f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    except ValueError as exc:
        raise FormatError(path, f"not valid JSON for calibpipe ({exc})") from None


def _numbers(path: PathLike, doc: dict, key: str) -> np.ndarray:
    length, what = CLAIM_KEYS[key]
    node: Any = doc
    for depth, part in enumerate(key.split(".")):
        if not isinstance(node, dict):
            parent = ".".join(key.split(".")[:depth])
            raise FormatError(path, f"key '{parent}' must be a mapping, got {preview(node)}")
        if part not in node:
            raise FormatError(path, f"missing key '{key}' ({length} numbers {what})")
        node = node[part]
    if not (isinstance(node, list) and len(node) == length and
            all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in node)):
        raise FormatError(path, f"key '{key}': expected {length} finite numbers {what}, got {preview(node)}")
    return np.array(node, dtype=np.float64)


def _claim_parts(path: PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(T_cam_lidar, K4, D)`` of a CLAIM file."""
    doc = _load_json(path)
    if not isinstance(doc, dict):
        raise FormatError(path, f"expected a JSON object with keys 'intrinsics' and 'extrinsics', got {preview(doc)}")
    K4, D, t, q_wxyz = (_numbers(path, doc, key) for key in CLAIM_KEYS)
    if K4[0] <= 0 or K4[1] <= 0:
        raise FormatError(path, f"key 'intrinsics.K': expected positive focal lengths fx, fy, got {K4[0]}, {K4[1]}")
    if np.linalg.norm(q_wxyz) < 1e-9:
        raise FormatError(path, "key 'extrinsics.rotation': the zero quaternion is not a rotation")
    w, x, y, z = q_wxyz
    return make_transform(quaternion_xyzw_to_matrix([x, y, z, w]), t), K4, D


def read_claim_calibration(path: PathLike, width: int, height: int) -> CalibFile:
    """``T_cam_lidar`` and the ``width`` x ``height`` camera of a CLAIM ``gt.json`` (see the module docstring:
    the rotation is **w, x, y, z**)."""
    T_cam_lidar, (fx, fy, cx, cy), D = _claim_parts(path)
    return CalibFile(T_cam_lidar, PinholeCamera.from_intrinsics(fx, fy, cx, cy, D, width, height), "claim")


# ---------------------------------------------------------------------------------------------------- --calib FILE
def _is_claim(path: Path) -> bool:
    """Whether the file looks like a CLAIM ``gt.json`` (a top-level ``intrinsics`` or ``extrinsics`` key); a file
    that cannot be read or parsed is left to the reader of calibpipe's forms to report."""
    try:
        doc = load_yaml(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):  # reported by the reader that follows
        return False
    return isinstance(doc, dict) and ("intrinsics" in doc or "extrinsics" in doc)


def read_calib_file(path: PathLike, width: int, height: int) -> CalibFile:
    """The extrinsic and camera of the ``--calib FILE`` of ``calibpipe import frames``: a CLAIM ``gt.json`` or a file
    holding calibpipe's ``--initial`` and ``--intrinsics`` keys (see the module docstring); ``width`` x ``height``
    is the frames' image size."""
    path = Path(path)
    where = f"--calib {path}"
    if _is_claim(path):
        try:
            return read_claim_calibration(path, width, height)
        except FormatError as exc:
            raise CalibFileError(f"--calib {exc}") from None
    try:
        T_cam_lidar = read_initial_guess(path, where=where)
        camera = read_intrinsics(path)
    except InitialGuessError as exc:
        raise CalibFileError(str(exc)) from None
    except IntrinsicsError as exc:
        raise CalibFileError(str(exc).replace(f"--intrinsics {path}", where, 1)) from None
    if (camera.width, camera.height) != (width, height):
        raise CalibFileError(f"{where}: the intrinsics are for {camera.width}x{camera.height} images, the frames are "
                             f"{width}x{height}")
    return CalibFile(T_cam_lidar, camera, "calibpipe")
