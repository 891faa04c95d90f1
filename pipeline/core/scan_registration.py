"""The motion between two LiDAR scans, by scan registration (GICP, the ``small_gicp`` library), and how well the
scans overlap under it.

Conventions: clouds are ``(n, 3)`` float in each scan's own LiDAR frame, metres, z up (the sensor's axis); the motion
``T_earlier_later`` ``(4, 4)`` maps points of the later scan into the earlier scan's frame (the later sensor pose in
the earlier's frame), so its translation is the travel between the scans and its rotation angle the turn.

Registration is two passes, coarse then fine (:data:`PASSES`: voxel size and the farthest correspondence). The fine
pass pairs points at most 0.5 m apart after the coarse one, so points that moved by themselves between the scans
(passing cars, people) find no partner and are left out of the motion; :attr:`ScanMotion.moving_fraction` is the
share of the later scan's points (at the fine voxel size) left out so.

A registration always returns *some* motion, also between two different streets (GICP "converges" on their ground
planes), so it is checked: :attr:`ScanMotion.overlap` is the share of the later scan's *structure* points (more than
:data:`GROUND_CLEARANCE_M` above its ground: its 10th height percentile, within :data:`OVERLAP_RANGE_M`) that have a
structure point of the earlier scan within :data:`OVERLAP_DISTANCE_M` under the motion. Consecutive 10 Hz scans of a
KITTI drive overlap 0.96; views of KITTI odometry sequence 00 ~19 s apart 0.07-0.24.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import small_gicp

from pipeline.core.geometry import rotation_angle

__all__ = ["PASSES", "ScanMotion", "register_scans", "structure_points"]

PASSES = ((1.0, 3.0), (0.5, 0.5))  # (voxel size m, farthest correspondence m) of the coarse and the fine pass
GROUND_CLEARANCE_M = 0.4  # structure points lie this far above the scan's 10th height percentile
OVERLAP_RANGE_M = 40.0  # ... and within this horizontal range of the sensor
OVERLAP_DISTANCE_M = 0.3  # a structure point overlaps when the other scan has one this near
OVERLAP_SAMPLE = 4  # every 4th structure point of the later scan is checked
NEIGHBOURS = 10  # points per local covariance of GICP


@dataclass(frozen=True)
class ScanMotion:
    T_earlier_later: np.ndarray  # (4, 4) the later scan's pose in the earlier's frame (module docstring)
    overlap: float  # share of the later scan's structure points matched in the earlier one under the motion
    moving_fraction: float  # share of the later scan's points left out of the fine pass (moved, or newly seen)
    converged: bool  # the fine pass's own convergence flag (not a check: see overlap)
    seconds: float

    @property
    def travel_m(self) -> float:
        return float(np.linalg.norm(self.T_earlier_later[:3, 3]))

    @property
    def turn_deg(self) -> float:
        """The rotation angle of the motion, degrees (on a ground vehicle: its change of heading)."""
        return float(np.degrees(rotation_angle(self.T_earlier_later[:3, :3])))


def structure_points(xyz: np.ndarray) -> np.ndarray:
    """The points of a scan above its ground and within range (the module docstring), ``(m, 3)`` float64."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if len(xyz) == 0:
        return xyz.reshape(0, 3)
    ground = np.percentile(xyz[:, 2], 10.0)
    keep = (xyz[:, 2] > ground + GROUND_CLEARANCE_M) & (np.hypot(xyz[:, 0], xyz[:, 1]) < OVERLAP_RANGE_M)
    return xyz[keep]


def _overlap(earlier: np.ndarray, later: np.ndarray, T: np.ndarray) -> float:
    target, source = structure_points(earlier), structure_points(later)[::OVERLAP_SAMPLE]
    if len(target) == 0 or len(source) == 0:
        return 0.0
    moved = source @ T[:3, :3].T + T[:3, 3]
    _, squared = small_gicp.KdTree(target).batch_nearest_neighbor_search(moved)
    return float(np.mean(np.asarray(squared) < OVERLAP_DISTANCE_M ** 2))


def register_scans(earlier_xyz: np.ndarray, later_xyz: np.ndarray, T_guess: np.ndarray | None = None,
                   threads: int = 1) -> ScanMotion:
    """The motion ``T_earlier_later`` between two scans and its checks (the module docstring), from ``T_guess``
    (None: no motion)."""
    started = time.perf_counter()
    earlier = np.asarray(earlier_xyz, dtype=np.float64)
    later = np.asarray(later_xyz, dtype=np.float64)
    T = np.eye(4) if T_guess is None else np.asarray(T_guess, dtype=np.float64)
    converged, moving = False, 1.0
    for voxel, farthest in PASSES:
        target, target_tree = small_gicp.preprocess_points(earlier, downsampling_resolution=voxel,
                                                           num_neighbors=NEIGHBOURS, num_threads=threads)
        source, _ = small_gicp.preprocess_points(later, downsampling_resolution=voxel, num_neighbors=NEIGHBOURS,
                                                 num_threads=threads)
        if target.size() < NEIGHBOURS or source.size() < NEIGHBOURS:
            break
        result = small_gicp.align(target, source, target_tree, init_T_target_source=T, registration_type="GICP",
                                  max_correspondence_distance=farthest, num_threads=threads, max_iterations=30)
        T, converged = np.asarray(result.T_target_source), bool(result.converged)
        moving = 1.0 - result.num_inliers / max(source.size(), 1)
    return ScanMotion(T, _overlap(earlier, later, T), float(moving), converged, time.perf_counter() - started)
