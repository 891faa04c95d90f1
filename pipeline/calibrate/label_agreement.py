"""Semantic label agreement: an independent measure of an extrinsic where the LiDAR points and the image pixels both
carry class labels (RELLIS-3D's per-point ``.label`` files and per-pixel label images).

The agreement of ``T_cam_lidar`` is the share of in-view LiDAR points whose class equals the class of the pixel they
project to: about 0.77 with RELLIS-3D's 2021 extrinsic on its example frame and 0.59 with the superseded 2020 one.
It needs no image edges and no LiDAR geometry beyond the projection, so it judges a calibration that was found by
optimising an edge score without sharing that score's blind spots.

Conventions: clouds ``(N, 3)`` in the LiDAR frame, ``p_cam = T_cam_lidar @ p_lidar`` (:mod:`pipeline.core.geometry`);
pixel centres at integers, a point lands in pixel ``(floor(u + 0.5), floor(v + 0.5))`` and is in view as
:func:`pipeline.core.depth.depth_image` has it. Label images are ``(H, W)`` integer class ids at the camera's size.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import transform_points


def label_agreement(xyz_lidar: np.ndarray, point_labels: np.ndarray, label_image: np.ndarray, camera: PinholeCamera,
                    T_cam_lidar: np.ndarray) -> tuple[float, int]:
    """``(share, n)``: the share of the ``n`` in-view points whose label equals their pixel's (NaN when none is in
    view). ``point_labels`` are the class ids of ``xyz_lidar``'s points (``(N,)``)."""
    if label_image.shape[:2] != (camera.height, camera.width):
        raise ValueError(f"label_agreement: the label image is {label_image.shape[1]}x{label_image.shape[0]}, the "
                         f"camera's is {camera.width}x{camera.height}")
    uv, z = camera.project(transform_points(np.asarray(T_cam_lidar, np.float64), np.asarray(xyz_lidar, np.float64)))
    inside = camera.in_view_mask(uv + 0.5, z)
    if not inside.any():
        return float("nan"), 0
    col, row = (np.floor(uv[inside] + 0.5).astype(np.int64)).T
    return float(np.mean(np.asarray(point_labels)[inside] == label_image[row, col])), int(inside.sum())


def transfer_labels(xyz_from: np.ndarray, labels_from: np.ndarray, xyz_to: np.ndarray,
                    max_distance_m: float = 0.2) -> np.ndarray:
    """Labels for the points ``xyz_to`` from their nearest neighbours in ``xyz_from`` (both ``(N, 3)`` in one frame;
    for RELLIS-3D's Velodyne, whose labels the dataset derives from the Ouster's the same way); ``-1`` where the
    nearest labelled point is farther than ``max_distance_m``."""
    source = np.ascontiguousarray(xyz_from, dtype=np.float32)
    index = cv2.flann_Index(source, {"algorithm": 1, "trees": 4})  # FLANN_INDEX_KDTREE
    nearest, squared = index.knnSearch(np.ascontiguousarray(xyz_to, dtype=np.float32), 1, params={"checks": 64})
    out = np.asarray(labels_from)[nearest[:, 0]].astype(np.int64)
    out[squared[:, 0] > max_distance_m ** 2] = -1
    return out
