"""The overlay images beside a report: LiDAR points coloured by depth over camera frames, initial guess left and
result right, for up to :data:`OVERLAY_FRAMES` frames from the start, middle and end of the drive.

Files are ``<report stem>_overlay_<k>.png`` in the report's folder; ``T`` are ``T_cam_lidar``, clouds LiDAR-frame.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.calibrate.pairing import select_evenly
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import transform_points
from pipeline.core.overlay import draw_depth_overlay, side_by_side

OVERLAY_FRAMES = 3


def overlay_image(image: np.ndarray, xyz: np.ndarray, camera: PinholeCamera, T_initial: np.ndarray,
                  T_result: np.ndarray, accepted: bool) -> np.ndarray:
    """One overlay: the cloud projected with the initial guess beside the same cloud with the result."""
    panels = []
    for T in (T_initial, T_result):
        uv, z = camera.project(transform_points(T, xyz.astype(np.float64)))
        panels.append(draw_depth_overlay(image, uv, z))
    return side_by_side(*panels, labels=("initial guess", "result" if accepted else "result = initial (rejected)"))


def write_overlays(report_path: Path, images: list[np.ndarray], clouds_xyz: list[np.ndarray], camera: PinholeCamera,
                   T_initial: np.ndarray, T_result: np.ndarray, accepted: bool) -> list[str]:
    """Write the overlays of a report; returns their file names."""
    names = []
    for k, i in enumerate(select_evenly(len(images), OVERLAY_FRAMES)):
        name = f"{report_path.stem}_overlay_{k}.png"
        cv2.imwrite(str(report_path.parent / name), overlay_image(images[i], clouds_xyz[i], camera, T_initial,
                                                                  T_result, accepted))
        names.append(name)
    return names
