"""ROS 2 transform messages <-> 4x4 rigid transforms.

``geometry_msgs/Transform`` is ``{translation: {x, y, z}, rotation: {x, y, z, w}}``. In a
``geometry_msgs/TransformStamped`` with ``header.frame_id = parent`` and ``child_frame_id = child`` it is the
pose of the child frame in the parent frame, which is calibpipe's ``T_parent_child`` (maps points in the
child frame into the parent frame, ``p_parent = T_parent_child @ p_child``; see ``geometry.py``). A
``tf2_msgs/TFMessage`` (``/tf`` and ``/tf_static``) is a list of those.

The writer (``drive_writer.py``) builds messages with :func:`tf_message_from_rigid`; a reader turns decoded
messages back with :func:`rigid_from_tf_message`. Both accept decoded mcap_ros2 objects or plain dicts.
Quaternions are ``[x, y, z, w]``; the one written has ``w >= 0``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from pipeline.core.geometry import make_transform, matrix_to_quaternion_xyzw, quaternion_xyzw_to_matrix
from pipeline.io.ros2_schemas import header_msg, msg_field, ns_from_time_msg

__all__ = [
    "rigid_to_transform_msg",
    "transform_msg_to_rigid",
    "tf_message_from_rigid",
    "rigid_from_tf_message",
]

_ORTHONORMAL_TOL = 1e-6


def rigid_to_transform_msg(T: np.ndarray) -> dict[str, dict[str, float]]:
    """``geometry_msgs/Transform`` dict of a 4x4 rigid transform. Raises ``ValueError`` if ``T`` is not
    a finite rigid transform (rotation orthonormal with det +1 to 1e-6, last row ``[0, 0, 0, 1]``)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"expected a finite 4x4 transform, got shape {T.shape}")
    R = T[:3, :3]
    if (
        not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=_ORTHONORMAL_TOL)
        or not np.allclose(R.T @ R, np.eye(3), atol=_ORTHONORMAL_TOL)
        or np.linalg.det(R) <= 0
    ):
        raise ValueError("expected a rigid 4x4 transform (orthonormal rotation, det +1, last row 0 0 0 1)")
    qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion_xyzw(R))
    tx, ty, tz = (float(v) for v in T[:3, 3])
    return {
        "translation": {"x": tx, "y": ty, "z": tz},
        "rotation": {"x": qx, "y": qy, "z": qz, "w": qw},
    }


def transform_msg_to_rigid(msg: Any, name: str = "transform") -> np.ndarray:
    """4x4 float64 transform of a ``geometry_msgs/Transform`` (decoded or dict); the quaternion is
    normalised first. ``ValueError`` starting with ``name`` (e.g. ``base_link -> velodyne``) when the translation is
    not finite or the quaternion is zero or not finite."""
    t, q = msg_field(msg, "translation"), msg_field(msg, "rotation")
    translation = [float(msg_field(t, axis)) for axis in ("x", "y", "z")]
    quaternion_xyzw = [float(msg_field(q, axis)) for axis in ("x", "y", "z", "w")]
    if not np.isfinite(translation).all():
        raise ValueError(f"{name}: the translation {translation} is not finite")
    try:
        rotation = quaternion_xyzw_to_matrix(quaternion_xyzw)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None
    return make_transform(rotation, translation)


def tf_message_from_rigid(
    transforms: Iterable[tuple[str, str, np.ndarray]], stamp_ns: int
) -> dict[str, list[dict[str, Any]]]:
    """``tf2_msgs/TFMessage`` dict of ``(parent_frame_id, child_frame_id, T_parent_child)`` tuples, all
    stamped ``stamp_ns``."""
    out = []
    for parent, child, T in transforms:
        if not parent or not child or parent == child:
            raise ValueError(f"need two distinct, non-empty frame ids, got {parent!r} -> {child!r}")
        out.append(
            {
                "header": header_msg(stamp_ns, parent),
                "child_frame_id": child,
                "transform": rigid_to_transform_msg(T),
            }
        )
    return {"transforms": out}


def rigid_from_tf_message(msg: Any) -> list[tuple[str, str, np.ndarray, int]]:
    """``(parent_frame_id, child_frame_id, T_parent_child, stamp_ns)`` of each transform in a decoded
    ``tf2_msgs/TFMessage``, in message order."""
    out = []
    for stamped in msg_field(msg, "transforms"):
        header = msg_field(stamped, "header")
        parent, child = str(msg_field(header, "frame_id")), str(msg_field(stamped, "child_frame_id"))
        T = transform_msg_to_rigid(msg_field(stamped, "transform"), f"{parent} -> {child}")
        out.append((parent, child, T, ns_from_time_msg(msg_field(header, "stamp"))))
    return out
