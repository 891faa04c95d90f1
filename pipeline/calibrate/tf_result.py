"""``calibrate --write-tf FILE``: a small MCAP whose ``/tf_static`` holds the corrected edge of the drive's own tf tree.

The edge is the report's ``ros`` section: ``T_parent_child`` from ``parent_frame`` (the camera's parent in the drive's
``/tf_static``, or the LiDAR) to ``child_frame`` (the camera's optical frame), metres, a ROS 2 ``tf2_msgs/TFMessage``
in CDR. Its log time is one nanosecond after the drive's last static transform message (the report's
``initial.tf_static_logged_ns``; the drive's start when the guess came from ``--initial``), so that opened after the
drive (Foxglove, ``ros2 bag play`` of both) it replaces the initial guess. With ``with_initial`` the
initial guess's edge is written too, under the child frame ``<child_frame>_initial`` (same parent), for a side-by-side
look at both.

Refused before any work (:class:`TfPathError`, a usage error): a file that is an output of the same run (the report,
one of its overlays, the drive itself) or an existing folder; in a batch, where the name is written in every drive's
folder, anything but a plain file name (``sub/tf.mcap``, ``..``), ``report.json`` or an overlay's name, and a name
that is a folder in one of the drive folders.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from pipeline.calibrate.user_inputs import CalibrationError
from pipeline.core.atomic_files import replacing
from pipeline.io.mcap_writer import DriveWriter

__all__ = ["INITIAL_SUFFIX", "TfPathError", "check_tf_name", "check_tf_path", "write_tf_result"]

INITIAL_SUFFIX = "_initial"


class TfPathError(CalibrationError):
    """``--write-tf FILE`` would overwrite another output of the run, or is a folder (a usage error)."""

    exit_code = 2


def _overlay_pattern(report_name: str) -> re.Pattern:
    """The names of a report's overlays (:func:`pipeline.calibrate.overlays.write_overlays`: ``STEM_overlay_K.png``,
    ``STEM_edges_K.png`` beside ``STEM.json``)."""
    return re.compile(rf"{re.escape(Path(report_name).stem)}_(overlay|edges)_\d+\.png")


def _where(path: Path) -> Path:
    """``path`` with its folder resolved: where a file written there goes (its last component is not followed: an
    atomic write replaces a link, not its target)."""
    path = Path(path)
    return path.absolute().parent.resolve() / path.name


def check_tf_path(path: Path, report_path: Path, drive: Path) -> None:
    """Refuse (:class:`TfPathError`) a ``--write-tf`` file of a single drive that is its report, one of the report's
    overlays, the drive, or a folder."""
    shown = f"--write-tf {path}"
    if path.is_dir():
        raise TfPathError(f"{shown}: is a folder (expected an MCAP file to write)")
    if _where(path) == _where(report_path):
        raise TfPathError(f"{shown}: is the report --out writes (expected another file)")
    if _where(path).parent == _where(report_path).parent and _overlay_pattern(report_path.name).fullmatch(path.name):
        raise TfPathError(f"{shown}: is one of the overlay images written beside {report_path} (expected another "
                          "file)")
    if _where(path) == _where(drive):
        raise TfPathError(f"{shown}: is the drive being calibrated (expected another file)")


def check_tf_name(name: str, report_paths: list[Path]) -> None:
    """Refuse (:class:`TfPathError`) a batch's ``--write-tf`` name that is not a plain file name, is the reports' or
    an overlay's name, or is a folder in one of the drive folders."""
    shown = f"--write-tf {name}"
    if name in ("", ".", "..") or Path(name).name != name:
        raise TfPathError(f"{shown}: in a batch it is a file name, written in each drive's folder")
    for report in {p.name for p in report_paths}:
        if name == report or _overlay_pattern(report).fullmatch(name):
            raise TfPathError(f"{shown}: is the name of each drive's {report} or its overlays (expected another "
                              "file name)")
    for report in report_paths:
        if (report.parent / name).is_dir():
            raise TfPathError(f"{shown}: {report.parent / name} is a folder (expected an MCAP file to write)")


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
