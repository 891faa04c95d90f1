"""The static transform tree of a drive: compose the chain of ``/tf_static`` transforms between two frames.

Edges are ``(parent, child, T_parent_child)`` as read from ``tf2_msgs/TFMessage`` (or Foxglove ``FrameTransform``):
``T_parent_child`` maps points in the child frame into the parent frame (:mod:`pipeline.core.geometry`). The tree may be
walked both ways: going from a child up to its parent multiplies by ``T_parent_child``, going down multiplies by its
inverse. :func:`lookup` returns ``T_target_source`` (maps points in ``source`` into ``target``), composed along the
shortest chain of edges, e.g. ``T_cam_lidar = T_cam_base @ T_base_lidar`` for the usual
``base_link -> lidar``, ``base_link -> camera`` layout.

A frame id is compared after stripping one leading ``/`` (ROS 1 habit). When one child is published twice with
different transforms (a re-recorded ``/tf_static``), the last one wins, as tf2's static buffer does; a warning says so.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from pipeline.core.geometry import invert_transform
from pipeline.errors import InputError

__all__ = ["TransformTreeError", "normalise_frame", "lookup"]

Edge = tuple[str, str, np.ndarray]


class TransformTreeError(InputError):
    """No chain of static transforms joins the two frames."""


def normalise_frame(frame_id: str) -> str:
    """``/velodyne`` and ``velodyne`` are the same frame."""
    return frame_id[1:] if frame_id.startswith("/") else frame_id


def _children(edges: list[Edge], warnings: list[str] | None) -> dict[str, tuple[str, np.ndarray]]:
    """child -> (parent, T_parent_child), the last edge of each child winning."""
    parent_of: dict[str, tuple[str, np.ndarray]] = {}
    for parent, child, T in edges:
        parent, child = normalise_frame(parent), normalise_frame(child)
        previous = parent_of.get(child)
        if previous is not None and warnings is not None and (previous[0] != parent or not np.allclose(previous[1], T)):
            warnings.append(f"/tf_static: {child} is published more than once with different parents or transforms; "
                            "using the last")
        parent_of[child] = (parent, np.asarray(T, dtype=np.float64))
    return parent_of


def lookup(edges: list[Edge], target: str, source: str, warnings: list[str] | None = None) -> np.ndarray:
    """``T_target_source`` (4x4 float64) through the static tree; :class:`TransformTreeError` naming both frames and
    the frames that exist when no chain joins them."""
    target, source = normalise_frame(target), normalise_frame(source)
    if target == source:
        return np.eye(4)
    parent_of = _children(edges, warnings)
    neighbours: dict[str, list[tuple[str, np.ndarray]]] = {}
    for child, (parent, T) in parent_of.items():
        neighbours.setdefault(child, []).append((parent, T))  # child -> parent: p_parent = T @ p_child
        neighbours.setdefault(parent, []).append((child, invert_transform(T)))
    # Breadth-first from the source, carrying T_frame_source.
    reached: dict[str, np.ndarray] = {source: np.eye(4)}
    queue = deque([source])
    while queue:
        frame = queue.popleft()
        for other, T_other_frame in neighbours.get(frame, []):
            if other not in reached:
                reached[other] = T_other_frame @ reached[frame]
                queue.append(other)
    if target not in reached:
        frames = ", ".join(sorted(neighbours)) or "none"
        raise TransformTreeError(f"/tf_static has no chain of transforms from {source!r} to {target!r} "
                                 f"(frames: {frames}); pass the extrinsic with --initial FILE")
    return reached[target]
