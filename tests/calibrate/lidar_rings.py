"""The ring (beam) of each point of a real LiDAR scan, for thinning a 64-beam cloud to 32 or 16 beams in the tests and
measurements (``tests/benchmarks/eval_refine_real.py``).

Two ways, one per kind of file:

- :func:`scan_order_rings`: a scan stored laser by laser, each laser one full turn in azimuth (KITTI's ``.bin``, top
  laser first). A laser's turn starts at the scan's first azimuth, so the ring of a point is the count of turns
  completed before it, counted from that azimuth. Counting the jumps of ``atan2(y, x)`` at +-180 deg instead (as
  :func:`tests.calibrate.real_drives.read_kitti_frame` does) gives the same count on the part of each turn after the
  first azimuth and one more on the part before it (about half the points of every ring, one of the camera's sides);
  :func:`wrap_count` is that count, kept for comparison.
- :func:`elevation_rings`: a scan in any order (the CLAIM PCDs of KITTI odometry). Each laser of a Velodyne
  HDL-64E is a cone about the sensor's axis from its own origin on the axis: ``z = r tan(theta_i) + h_i`` (``r`` the
  horizontal range), with 64 elevations ``theta_i`` (+2 to -25 deg, spaced about 1/3 deg in the upper block of 32
  lasers and 1/2 deg in the lower one) and heights ``h_i`` (about 0.21 m in the upper block and 0.10-0.13 m in the
  lower). The plain elevation ``atan2(z, r)`` moves by ``h_i / r`` (0.6 deg at 20 m, over four rings at 3 m), so the
  rings are not its clusters; a point is given the laser whose cone ``(theta_i, h_i)`` passes nearest to it in angle
  seen from the laser's own origin. The cones are a :class:`LaserTable`, fitted by :func:`fit_lasers` on a scan whose
  rings are known (a ring-ordered ``.bin`` of the same sensor: KITTI recorded every drive with one HDL-64E) and
  re-fitted on the scan's own assignment (``refits``) to follow a recording's small differences. A sensor whose
  beams all start on its axis (the Velodyne Ultra Puck VLP-32C of RELLIS-3D) is the table of its datasheet
  elevations with ``h = 0`` (:func:`fixed_table`, :data:`VLP32C_ELEVATIONS_DEG`).
- :func:`organised_rings`: an organised cloud stored column by column (the Ouster OS1-64 ``.bin`` of RELLIS-3D:
  2048 columns of 64 beams, top beam first; its PLY's ``ring`` field is this).

Measured (``tests/calibrate/test_lidar_rings.py``): on the 13 ring-ordered real HDL-64E ``.bin`` scans (10
udacity_sfnd, 3 kitti_object_vis), the elevation rings from a table fitted on another recording's scan equal the
scan-order rings on 99.998-100% of the points; the wrap count of ``read_kitti_frame`` equals them on 49-51%. The
CLAIM PCDs of KITTI odometry are in scan order too (64 turns from the forward axis, each one laser: a cone fitted per
45 deg sector of azimuth holds each turn's points), but their cones move with the azimuth (the clouds look motion
compensated), so there the elevation method agrees with the scan order on only 68-94% of the points (85-99.98% ahead
of the car).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LaserTable", "wrap_count", "scan_order_rings", "organised_rings", "fit_lasers",
           "fixed_table", "elevation_rings", "thin"]

#: the Velodyne VLP-32C (Ultra Puck) beam elevations of its datasheet, degrees, top beam first


def _azimuth(xyz: np.ndarray) -> np.ndarray:
    return np.arctan2(xyz[:, 1], xyz[:, 0])


def wrap_count(xyz: np.ndarray) -> np.ndarray:
    """``(n,)`` int: the count of jumps of the azimuth across +-180 deg before each point (file order)."""
    azimuth = _azimuth(xyz)
    return np.concatenate([[0], np.cumsum(np.abs(np.diff(azimuth)) > np.pi)])


def scan_order_rings(xyz: np.ndarray, cut_deg: float = 0.0) -> np.ndarray:
    """``(n,)`` int: the ring of each point of a scan stored laser by laser (the module docstring): the turns of the
    azimuth completed before the point, each turn starting at azimuth ``cut_deg`` (KITTI's turns start at the forward
    axis, 0). The azimuth is unwrapped first, so a point jittering back across the seam does not count a turn."""
    azimuth = _azimuth(xyz) - np.deg2rad(cut_deg)
    turned = np.unwrap(azimuth)
    step = np.diff(turned)
    if np.median(step) < 0:  # a sensor turning the other way
        turned = -turned
    turns = np.floor(turned / (2.0 * np.pi)).astype(np.int64)
    return turns - turns[0]


def organised_rings(count: int, beams: int) -> np.ndarray:
    """``(count,)`` int: the beam of each cell of an organised cloud stored column by column, ``beams`` a column."""
    if count % beams:
        raise ValueError(f"an organised cloud of {beams} beams has a multiple of {beams} cells, got {count}")
    return np.arange(count) % beams


@dataclass(frozen=True)
class LaserTable:
    """The cones of a multi-beam LiDAR, top laser first: ``z = r tan(theta) + h`` per laser."""

    tan_theta: np.ndarray  # (lasers,) tangent of each laser's elevation
    h: np.ndarray  # (lasers,) its origin's height on the sensor axis, metres

    @property
    def elevation_deg(self) -> np.ndarray:
        return np.rad2deg(np.arctan(self.tan_theta))

    def __len__(self) -> int:
        return len(self.h)


def fixed_table(elevation_deg) -> LaserTable:
    """The table of beams that all start on the sensor's axis (``h = 0``), at these elevations, top first."""
    return LaserTable(np.tan(np.deg2rad(np.asarray(elevation_deg, dtype=np.float64))), np.zeros(len(elevation_deg)))


def _slope(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = np.maximum(np.hypot(xyz[:, 0], xyz[:, 1]), 1e-6)
    return xyz[:, 2] / r, 1.0 / r


def fit_lasers(xyz: np.ndarray, ring: np.ndarray, lasers: int = 64, near_m: float = 2.0) -> LaserTable:
    """The cone of each laser ``0 .. lasers - 1`` by least squares on its points farther than ``near_m``:
    ``z / r = tan(theta) + h / r``, twice, the second time without the points off by more than four robust
    deviations (points given the wrong ring). A laser with fewer than 10 points is interpolated from the others."""
    slope, inv_r = _slope(xyz)
    far = inv_r < 1.0 / near_m
    tan_theta, h = np.full(lasers, np.nan), np.full(lasers, np.nan)
    for k in range(lasers):
        mask = far & (ring == k)
        if mask.sum() < 10:
            continue
        A = np.column_stack([np.ones(mask.sum()), inv_r[mask]])
        b = slope[mask]
        coef = np.linalg.lstsq(A, b, rcond=None)[0]
        residual = b - A @ coef
        keep = np.abs(residual) <= 4.0 * 1.4826 * np.median(np.abs(residual)) + 1e-9
        if keep.sum() >= 10:
            coef = np.linalg.lstsq(A[keep], b[keep], rcond=None)[0]
        tan_theta[k], h[k] = coef
    known = np.flatnonzero(np.isfinite(h))
    if known.size < 2:
        raise ValueError(f"fit_lasers: only {known.size} lasers have 10 points or more (expected {lasers})")
    missing = np.flatnonzero(~np.isfinite(h))
    tan_theta[missing] = np.interp(missing, known, tan_theta[known])
    h[missing] = np.interp(missing, known, h[known])
    return LaserTable(tan_theta, h)


def _nearest_laser(xyz: np.ndarray, table: LaserTable, chunk: int = 32768) -> tuple[np.ndarray, np.ndarray]:
    """Each point's nearest cone and the angle to it (radians, seen from the laser's origin, ~ ``(z - h) / r - tan``
    scaled by ``cos^2 theta``)."""
    slope, inv_r = _slope(xyz)
    ring = np.empty(len(xyz), dtype=np.int64)
    off = np.empty(len(xyz))
    cos2 = 1.0 / (1.0 + table.tan_theta ** 2)
    for start in range(0, len(xyz), chunk):
        s, q = slope[start:start + chunk, None], inv_r[start:start + chunk, None]
        d = np.abs(s - table.h[None, :] * q - table.tan_theta[None, :]) * cos2[None, :]
        ring[start:start + chunk] = np.argmin(d, axis=1)
        off[start:start + chunk] = d[np.arange(len(d)), ring[start:start + chunk]]
    return ring, off


def elevation_rings(xyz: np.ndarray, table: LaserTable, refits: int = 2) -> np.ndarray:
    """``(n,)`` int: each point's ring from its elevation (the module docstring): the nearest cone of ``table``, then
    ``refits`` times the table re-fitted on this scan's assignment and the points assigned again."""
    ring, _ = _nearest_laser(xyz, table)
    for _ in range(refits):
        table = fit_lasers(xyz, ring, len(table))
        ring, _ = _nearest_laser(xyz, table)
    return ring


def thin(ring: np.ndarray, native: int, beams: int) -> np.ndarray:
    """``(n,)`` bool: the points of every ``native // beams``-th ring (ring 0 kept)."""
    if native % beams:
        raise ValueError(f"cannot thin {native} beams to {beams} (expected a divisor)")
    return ring % (native // beams) == 0
