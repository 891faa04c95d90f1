"""What a user says about a drive besides its path (the ``calibrate`` options), and the error of a drive that cannot
be calibrated as asked. The files the options name are read by :mod:`pipeline.io.calibration_files`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import InputError

__all__ = ["CalibrationError", "DriveOptions"]


class CalibrationError(InputError):
    """A drive that cannot be calibrated as asked (no pairs, too few frames, no initial guess, ...)."""


@dataclass(frozen=True)
class DriveOptions:
    """What the user says about a drive besides its path (the ``calibrate`` options)."""

    lidar_topic: str | None = None  # --lidar-topic: the PointCloud2 topic when there are several
    image_topic: str | None = None  # --image-topic
    camera_info_topic: str | None = None  # --camera-info-topic
    initial: Path | None = None  # --initial FILE: the initial T_cam_lidar instead of /tf_static
    intrinsics: Path | None = None  # --intrinsics FILE: camera intrinsics instead of CameraInfo
