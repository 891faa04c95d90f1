"""Pairing LiDAR scans with camera frames by time, and choosing the frames a drive is calibrated on.

Times are integer nanoseconds. Each scan is paired with the camera frame whose ``header.stamp`` is nearest
(``np.searchsorted`` on the sorted image stamps, no Python loop over messages); the pair is kept when
``|stamp_image - stamp_scan| <= tolerance``. Header stamps are the sensors' acquisition times and the ones to pair
on; the recorder's ``log_time`` adds transport latency and jitter. When either topic has no usable header stamps
(all zero), or the two topics' stamps are in different epochs (their median offset from log time differs by more
than :data:`EPOCH_MISMATCH_NS`, e.g. a LiDAR stamping in time since boot), pairing falls back to log time and says
so in a warning.

A camera frame may pair with more than one scan only when the camera is slower than the LiDAR; each scan pairs at
most once. :func:`select_evenly` caps the number of pairs by taking them evenly spaced over the drive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["EPOCH_MISMATCH_NS", "Pairs", "pair_nearest", "select_evenly"]

EPOCH_MISMATCH_NS = 10_000_000_000  # 10 s: stamps this far apart from log time on one topic only are another clock


@dataclass(frozen=True)
class Pairs:
    scans: np.ndarray  # (m,) int64 scan ordinals (indices into the scan list)
    images: np.ndarray  # (m,) int64 image ordinals
    offsets_ns: np.ndarray  # (m,) int64 image time minus scan time, on the clock used
    clock: str  # "header.stamp" or "log_time"
    unpaired_scans: int  # scans without an image within the tolerance

    def __len__(self) -> int:
        return len(self.scans)


def _usable(stamps: np.ndarray) -> bool:
    return len(stamps) > 0 and bool(np.all(stamps > 0))


def _choose_clock(scan_stamps, scan_logs, image_stamps, image_logs, warnings: list[str]) -> str:
    if not (_usable(scan_stamps) and _usable(image_stamps)):
        warnings.append("header stamps are missing (zero) on the LiDAR or camera topic; pairing on log time, "
                        "which includes recorder latency")
        return "log_time"
    scan_lag = np.median(scan_logs - scan_stamps)
    image_lag = np.median(image_logs - image_stamps)
    if abs(scan_lag - image_lag) > EPOCH_MISMATCH_NS:
        warnings.append(f"the LiDAR and camera header stamps are on different clocks (median log-time lag "
                        f"{scan_lag / 1e9:.1f} s vs {image_lag / 1e9:.1f} s); pairing on log time")
        return "log_time"
    return "header.stamp"


def pair_nearest(scan_stamps: np.ndarray, scan_logs: np.ndarray, image_stamps: np.ndarray, image_logs: np.ndarray,
                 tolerance_ns: int, warnings: list[str]) -> Pairs:
    """Pair every scan with the nearest camera frame within ``tolerance_ns``; arrays are ``(n,)`` int64 ns."""
    scan_stamps, scan_logs = np.asarray(scan_stamps, np.int64), np.asarray(scan_logs, np.int64)
    image_stamps, image_logs = np.asarray(image_stamps, np.int64), np.asarray(image_logs, np.int64)
    clock = _choose_clock(scan_stamps, scan_logs, image_stamps, image_logs, warnings)
    scans_t = scan_stamps if clock == "header.stamp" else scan_logs
    images_t = image_stamps if clock == "header.stamp" else image_logs
    empty = np.zeros(0, np.int64)
    if len(scans_t) == 0 or len(images_t) == 0:
        return Pairs(empty, empty, empty, clock, len(scans_t))
    order = np.argsort(images_t, kind="stable")
    sorted_t = images_t[order]
    right = np.clip(np.searchsorted(sorted_t, scans_t), 0, len(sorted_t) - 1)
    left = np.clip(right - 1, 0, len(sorted_t) - 1)
    take_left = np.abs(sorted_t[left] - scans_t) <= np.abs(sorted_t[right] - scans_t)
    nearest = np.where(take_left, left, right)
    offsets = sorted_t[nearest] - scans_t
    keep = np.abs(offsets) <= tolerance_ns
    return Pairs(np.flatnonzero(keep).astype(np.int64), order[nearest[keep]].astype(np.int64), offsets[keep],
                 clock, int((~keep).sum()))


def select_evenly(count: int, cap: int) -> np.ndarray:
    """Indices of at most ``cap`` of ``count`` items spread evenly from the first to the last (all when
    ``count <= cap``)."""
    if count <= cap:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, cap)).astype(np.int64))
