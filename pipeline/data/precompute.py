"""Network inputs computed once from the frame store: subsampled, culled camera-frame clouds, resized RGB, and the
fixed evaluation perturbations with their depth images.

Conventions: clouds are ``(n, 3)`` float32 in the camera optical frame, ground-truth aligned (``p_cam = T_cam_lidar @
p_lidar``); perturbations follow :mod:`pipeline.core.geometry` (``p_mis = H @ p_cam``), stored as ``[tx, ty, tz, rx, ry,
rz]`` in metres and radians (``H = Trans(t) @ Rz(rz) Ry(ry) Rx(rx)``), the same six numbers and order as LCCNet's CSV
files, whose rows are also the sampled ``H``.

Culling keeps the points a perturbation of the widest stage could bring into the image: those whose angle from the
optical axis is within the camera's half field of view (measured to the image corners) plus ``sqrt(3)`` times the
widest per-axis rotation plus ``cull_margin_deg``, and, whatever their direction, those nearer than twice the
widest translation (a sideways offset moves near points across the image).
"""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import (
    TRANSLATION_AXES,
    euler_xyz_to_matrix,
    make_transform,
    sample_perturbation,
    transform_points,
)
from pipeline.data import store
from pipeline.errors import InputError


def subsample(points: np.ndarray, ring: np.ndarray, rate: int, mode: str) -> np.ndarray:
    """Indices of the points kept: every ``rate``-th point in scan order (``point``) or the points of every
    ``rate``-th beam (``ring``, simulating a sensor with fewer beams)."""
    if rate == 1:
        return np.arange(len(points))
    if mode == "point":
        return np.arange(0, len(points), rate)
    if mode == "ring":
        if len(ring) and ring.min() < 0:
            raise InputError(
                "precompute.subsample_mode: ring needs each point's beam, which this dataset does not give "
                "(use subsample_mode: point)"
            )
        return np.flatnonzero(ring % rate == 0)
    raise ValueError(f"unknown subsample mode {mode!r}")


def half_fov_rad(camera: PinholeCamera) -> float:
    """Largest angle from the optical axis of any image corner (the camera's half diagonal field of view)."""
    corners_u = np.array([0.0, camera.width - 1.0, 0.0, camera.width - 1.0])
    corners_v = np.array([0.0, 0.0, camera.height - 1.0, camera.height - 1.0])
    rays = camera.pixel_rays(corners_u, corners_v)
    return float(np.arccos(np.clip(rays[:, 2], -1.0, 1.0)).max())


def cull_mask(points_cam: np.ndarray, camera: PinholeCamera, max_rotation_rad: float, max_translation_m: float,
              margin_deg: float) -> np.ndarray:
    """Points that a perturbation within the widest range could bring into view (see the module docstring)."""
    distance = np.linalg.norm(points_cam, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        angle = np.arccos(np.clip(points_cam[:, 2] / distance, -1.0, 1.0))
    cone = half_fov_rad(camera) + np.sqrt(3.0) * max_rotation_rad + np.deg2rad(margin_deg)
    near = distance < 2.0 * np.sqrt(3.0) * max_translation_m
    return (distance > 0) & ((angle <= cone) | near)


def camera_frame_cloud(points_lidar: np.ndarray, T_cam_lidar: np.ndarray) -> np.ndarray:
    """``(n, 3)`` float32 points in the camera frame."""
    return transform_points(T_cam_lidar, points_lidar[:, :3].astype(np.float64)).astype(np.float32)


def fixed_perturbations(n: int, max_translation_m: float, max_rotation_deg: float, seed: tuple[int, ...],
                        translation_axes: tuple[str, ...] = TRANSLATION_AXES) -> np.ndarray:
    """``(n, 6)`` seeded perturbations ``[tx, ty, tz, rx, ry, rz]`` (m, rad), one per evaluation frame; offsets only
    on ``translation_axes``."""
    rng = np.random.default_rng(seed)
    return np.stack([sample_perturbation(rng, np.deg2rad(max_rotation_deg), max_translation_m, translation_axes)[1]
                     for _ in range(n)]) \
        if n else np.zeros((0, 6))


def write_lccnet_csv(path: Path, frame_ids: np.ndarray, perturbations: np.ndarray) -> None:
    """LCCNet's format: header ``id,tx,ty,tz,rx,ry,rz``, metres and radians, one row per frame, the sampled H."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["id", "tx", "ty", "tz", "rx", "ry", "rz"])
        for frame_id, row in zip(frame_ids, perturbations):
            writer.writerow([int(frame_id), *(f"{v:.9f}" for v in row)])


class StoreCameras:
    """The native cameras and LiDAR-to-camera transforms of a frame store's frames, from its small per-frame and
    per-sequence arrays read once (``sequence``, ``image_size``, ``sequences/{K,D,T_cam_lidar}``); a damaged chunk of
    them is a CacheCorruptError naming it (:func:`pipeline.data.store.read`)."""

    def __init__(self, group) -> None:
        self.sequence = store.read(group["sequence"], what="the frames' sequence ids")
        self.image_size = store.read(group["image_size"], what="the frames' image sizes")
        self.K = store.read(group["sequences/K"], what="the sequences' camera matrices")
        self.D = store.read(group["sequences/D"], what="the sequences' distortion coefficients")
        self.T_cam_lidar = store.read(group["sequences/T_cam_lidar"], what="the sequences' extrinsics")

    def camera(self, frame: int) -> PinholeCamera:
        """The native camera of a store frame: its sequence's K and D, the frame's own image size."""
        s = int(self.sequence[frame])
        width, height = (int(v) for v in self.image_size[frame])
        return PinholeCamera(self.K[s], self.D[s], width, height)

    def extrinsic(self, frame: int) -> np.ndarray:
        """``(4, 4)`` ``T_cam_lidar`` of a store frame's sequence."""
        return self.T_cam_lidar[int(self.sequence[frame])]


def resize_rgb(image_rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """The RGB image at network resolution (area averaging; aspect not preserved, as LCCNet's resize)."""
    return cv2.resize(image_rgb, (width, height), interpolation=cv2.INTER_AREA)


def perturbed_depth(points_cam: np.ndarray, H: np.ndarray, camera: PinholeCamera, out_size: tuple[int, int],
                    mode: str, max_depth_m: float, encoding: str = "linear") -> np.ndarray:
    """``(h, w)`` float32 network-input depth of the cloud after the perturbation ``H`` (``p_mis = H @ p_cam``),
    interpolated with ``mode`` and encoded with ``encoding`` (:func:`pipeline.core.depth.network_depth`)."""
    import torch

    from pipeline.core.depth import CameraTensor, network_depth

    moved = transform_points(H, points_cam.astype(np.float64)).astype(np.float32)
    depth = network_depth(torch.from_numpy(moved), None, CameraTensor.from_camera(camera), out_size, mode, max_depth_m,
                          encoding)
    return depth[0, 0].numpy()


def perturbation_matrix(params: np.ndarray) -> np.ndarray:
    """``H = Trans(t) @ R(rx, ry, rz)`` from ``[tx, ty, tz, rx, ry, rz]``."""
    return make_transform(euler_xyz_to_matrix(*params[3:]), params[:3])


def perturbation_matrices(table: np.ndarray) -> np.ndarray:
    """``(n, 4, 4)`` matrices of an ``(n, 6)`` perturbation table."""
    return np.stack([perturbation_matrix(row) for row in table]) if len(table) else np.zeros((0, 4, 4))
