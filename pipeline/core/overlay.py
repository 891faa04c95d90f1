"""Overlay images: LiDAR points coloured by depth, drawn over a camera frame (headless, written as files).

Inputs: a BGR ``uint8`` image ``(H, W, 3)``, pixel coordinates ``uv`` ``(N, 2)`` (u right, v down, pixel centres
at integers, as :mod:`pipeline.core.camera`), and the camera depth ``z`` ``(N,)`` in metres. Colours follow OpenCV's
``COLORMAP_JET`` from near (blue) to ``max_depth_m`` (red); far points are drawn first so near ones stay on top.
"""

from __future__ import annotations

import cv2
import numpy as np


def draw_depth_overlay(
    image_bgr: np.ndarray, uv: np.ndarray, z: np.ndarray, max_depth_m: float = 40.0, radius_px: int = 1
) -> np.ndarray:
    """A copy of ``image_bgr`` with the points drawn as filled squares of side ``2 * radius_px + 1``."""
    out = np.ascontiguousarray(image_bgr).copy()
    H, W = out.shape[:2]
    uv = np.asarray(uv, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    keep = np.isfinite(uv).all(axis=1) & (z > 0)
    col = np.floor(uv[keep, 0] + 0.5).astype(np.int64)
    row = np.floor(uv[keep, 1] + 0.5).astype(np.int64)
    depth = z[keep]
    inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    col, row, depth = col[inside], row[inside], depth[inside]
    order = np.argsort(-depth)
    col, row, depth = col[order], row[order], depth[order]
    level = np.clip(depth / max_depth_m * 255.0, 0, 255).astype(np.uint8)
    colours = cv2.applyColorMap(level.reshape(-1, 1), cv2.COLORMAP_JET).reshape(-1, 3)
    for dv in range(-radius_px, radius_px + 1):
        for du in range(-radius_px, radius_px + 1):
            r = np.clip(row + dv, 0, H - 1)
            c = np.clip(col + du, 0, W - 1)
            out[r, c] = colours
    return out


def side_by_side(*images: np.ndarray, labels: tuple[str, ...] = (), gap_px: int = 8) -> np.ndarray:
    """Images of the same height next to each other (white gaps between), with an optional caption on each."""
    if len({image.shape[0] for image in images}) > 1:
        raise ValueError(f"side_by_side: heights differ ({' vs '.join(str(image.shape[0]) for image in images)})")
    gap = np.full((images[0].shape[0], gap_px, 3), 255, dtype=np.uint8)
    panels = []
    for k, image in enumerate(images):
        image = image.copy()
        label = labels[k] if k < len(labels) else ""
        if label:
            scale = max(0.4, image.shape[0] / 600)
            cv2.putText(
                image, label, (8, int(24 * scale)), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 2, cv2.LINE_AA
            )
        panels += [gap, image] if panels else [image]
    return np.concatenate(panels, axis=1)
