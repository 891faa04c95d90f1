"""The images beside a report, for up to :data:`OVERLAY_FRAMES` frames from the start, middle and end of the drive:

- ``<report stem>_overlay_<k>.png``: the LiDAR points coloured by depth over the camera frame, initial guess left,
  the chain's estimate in the middle (when a chain ran) and the result right, each point one pixel (a 3-pixel square
  from :data:`LARGE_IMAGE_WIDTH` on), so the image shows between the scan lines;
- ``<report stem>_edges_<k>.png``: what the score gate compares, the image's edges in grey with the LiDAR depth edges
  on top, red under the initial guess and green under the result (yellow where both fall).

``T`` are ``T_cam_lidar``, clouds LiDAR-frame (:mod:`pipeline.core.geometry`).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.calibrate.edge_score import depth_discontinuities, image_edges
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import transform_points
from pipeline.core.overlay import draw_depth_overlay, side_by_side
from pipeline.data.pairing import select_evenly

OVERLAY_FRAMES = 3
LARGE_IMAGE_WIDTH = 1280  # from this width on, points are drawn 3 pixels wide


def overlay_image(image: np.ndarray, xyz: np.ndarray, camera: PinholeCamera, T_initial: np.ndarray,
                  T_result: np.ndarray, accepted: bool, T_chain: np.ndarray | None = None) -> np.ndarray:
    """One overlay: the cloud projected with the initial guess, the chain's estimate (when given) and the result."""
    radius = 1 if camera.width >= LARGE_IMAGE_WIDTH else 0
    shown = [("initial guess", T_initial)] + ([("chain", T_chain)] if T_chain is not None else [])
    shown.append(("result" if accepted else "result = initial (rejected)", T_result))
    panels = []
    for _, T in shown:
        uv, z = camera.project(transform_points(T, xyz.astype(np.float64)))
        panels.append(draw_depth_overlay(image, uv, z, radius_px=radius))
    return side_by_side(*panels, labels=tuple(label for label, _ in shown))


def edge_view(image: np.ndarray, xyz: np.ndarray, camera: PinholeCamera, T_initial: np.ndarray,
              T_result: np.ndarray) -> np.ndarray:
    """The image's edges (grey on black) with the depth-edge points under the initial guess (red) and the result
    (green) drawn over them; where both fall on one pixel it is yellow."""
    out = np.repeat((image_edges(image) // 2)[:, :, None], 3, axis=2)
    radius = 1 if camera.width >= LARGE_IMAGE_WIDTH else 0
    for T, channel in ((T_initial, 2), (T_result, 1)):  # BGR: red, then green
        uv, _ = depth_discontinuities(transform_points(T, xyz.astype(np.float64)), camera)
        col, row = np.floor(uv + 0.5).astype(np.int64).T
        for dv in range(-radius, radius + 1):
            for du in range(-radius, radius + 1):
                out[np.clip(row + dv, 0, camera.height - 1), np.clip(col + du, 0, camera.width - 1), channel] = 255
    return out


def write_overlays(report_path: Path, images: list[np.ndarray], clouds_xyz: list[np.ndarray], camera: PinholeCamera,
                   T_initial: np.ndarray, T_result: np.ndarray, accepted: bool,
                   T_chain: np.ndarray | None = None) -> list[str]:
    """Write the overlays and edge views of a report; returns their file names."""
    names = []
    for k, i in enumerate(select_evenly(len(images), OVERLAY_FRAMES)):
        overlay, edges = f"{report_path.stem}_overlay_{k}.png", f"{report_path.stem}_edges_{k}.png"
        cv2.imwrite(str(report_path.parent / overlay), overlay_image(images[i], clouds_xyz[i], camera, T_initial,
                                                                     T_result, accepted, T_chain))
        cv2.imwrite(str(report_path.parent / edges), edge_view(images[i], clouds_xyz[i], camera, T_initial, T_result))
        names += [overlay, edges]
    return names
