"""``calibrate --write-tf FILE``: a small MCAP whose ``/tf_static`` holds the corrected edge of the drive's own tf tree.

The edge is the report's ``ros`` section: ``T_parent_child`` from ``parent_frame`` (the camera's parent in the drive's
``/tf_static``, or the LiDAR) to ``child_frame`` (the camera's optical frame), metres, a ROS 2 ``tf2_msgs/TFMessage``
in CDR. Its log time is one nanosecond after the drive's last static transform message (the report's
``initial.tf_static_logged_ns``; the drive's start when the guess came from ``--initial``), so that opened after the
drive (Foxglove, ``ros2 bag play`` of both) it replaces the initial guess. With ``with_initial`` the
initial guess's edge is written too, under the child frame ``<child_frame>_initial`` (same parent), for a side-by-side
look at both.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.core.atomic_files import replacing
from pipeline.io.mcap_writer import DriveWriter

__all__ = ["INITIAL_SUFFIX", "write_tf_result"]

INITIAL_SUFFIX = "_initial"


def write_tf_result(report: dict, path: Path, with_initial: bool = False) -> None:
    """Write ``path`` (atomically) from a drive's report."""
    ros = report["ros"]
    parent, child = ros["parent_frame"], ros["child_frame"]
    transforms = [(parent, child, np.array(ros["T_parent_child"], dtype=np.float64))]
    if with_initial:
        transforms.append((parent, child + INITIAL_SUFFIX, np.array(ros["T_parent_child_initial"], dtype=np.float64)))
    logged = report["initial"].get("tf_static_logged_ns")
    log_time = logged + 1 if logged is not None else report["drive"]["start_ns"] or 0
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
        with DriveWriter(tmp) as writer:
            writer.write_tf_static(transforms, stamp_ns=log_time, log_time_ns=log_time)
