"""Distinct views of a drive, counted from the vehicle's motion: the units the verdict holds out.

A view is distinct when it lies at least ``calibrate.views.min_travel_m`` of travel or ``min_turn_deg`` of turn from
every other view. The motion between each pair of consecutive used frames (in recording order) comes from scan
registration (:func:`pipeline.core.scan_registration.register_scans`; points that moved by themselves are left out of
it), and is trusted only when it is *checked*: the two scans overlap under it (``min_overlap`` of the later scan's
structure points matched) and it implies no speed above ``max_speed_mps`` over the time between the scans. A
registration between frames far apart in time (a throttled recording: one frame per ~19 s) is checked the same way,
so two different streets, which register "converged" on their ground planes, overlap too little and are told apart;
frames whose motion is not trusted are in different places, hence different views. Frames linked by trusted motions
form a *stretch*: its poses are chained from the first frame, and its frames are grouped greedily, each joining the
first view of its stretch within both limits (its first frame is the view's pose) or starting a new one. Pixels do
not count views: traffic passing a parked vehicle changes the images, not the view.

Caveat: a stretch is not compared with earlier stretches, so a drive that leaves a place (trusted motion lost) and
comes back to it counts the return as a new view.

Conventions: clouds ``(n, 3)`` in the LiDAR frame, metres, z up; times integer nanoseconds, one per frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.config import ViewsConfig
from pipeline.core.geometry import rotation_angle
from pipeline.core.scan_registration import ScanMotion, register_scans

__all__ = ["DriveViews", "count_views"]


@dataclass(frozen=True)
class Step:
    """The motion between two consecutive used frames."""

    seconds_apart: float
    motion: ScanMotion
    trusted: bool  # overlap and speed checks passed
    why: str  # "" when trusted, else what failed


@dataclass(frozen=True)
class DriveViews:
    groups: np.ndarray  # (frames,) int64: the view of each frame, numbered in order of first appearance
    stretches: np.ndarray  # (frames,) int64: the stretch (frames linked by trusted motion) of each frame
    steps: list[Step]  # frames - 1 steps, between frame k and k + 1

    @property
    def count(self) -> int:
        return int(self.groups.max()) + 1 if len(self.groups) else 0

    def travel_m(self) -> float:
        """Metres of trusted travel, summed over the steps."""
        return float(sum(s.motion.travel_m for s in self.steps if s.trusted))

    def section(self) -> dict:
        """The report's ``views``: how they were counted and the measured motion between consecutive frames."""
        return {
            "method": "scan registration of consecutive used frames (GICP, small_gicp)",
            "frames": len(self.groups), "views": self.count, "stretches": int(self.stretches.max()) + 1
            if len(self.stretches) else 0, "trusted_travel_m": round(self.travel_m(), 3),
            "groups": self.groups.tolist(),
            "steps": [{"seconds_apart": round(s.seconds_apart, 3), "travel_m": round(s.motion.travel_m, 3),
                       "turn_deg": round(s.motion.turn_deg, 3), "overlap": round(s.motion.overlap, 3),
                       "moving_fraction": round(s.motion.moving_fraction, 3), "trusted": s.trusted,
                       **({"why": s.why} if s.why else {})} for s in self.steps],
        }

    def summary(self) -> str:
        """One line for the report's warnings: frames, views and the motion that counted them."""
        return (f"{len(self.groups)} frames show {self.count} distinct view{'s' if self.count != 1 else ''} by the "
                f"vehicle's motion ({self.travel_m():.1f} m of travel measured by scan registration, "
                f"{sum(not s.trusted for s in self.steps)} of {len(self.steps)} steps between different places)")


def _check(motion: ScanMotion, seconds: float, settings: ViewsConfig) -> str:
    if motion.overlap < settings.min_overlap:
        return f"overlap {motion.overlap:.2f} < calibrate.views.min_overlap {settings.min_overlap:g}"
    if seconds > 0 and motion.travel_m / seconds > settings.max_speed_mps:
        return (f"{motion.travel_m:.1f} m in {seconds:.3f} s is faster than calibrate.views.max_speed_mps "
                f"{settings.max_speed_mps:g}")
    return ""


def _step(earlier: np.ndarray, later: np.ndarray, seconds: float, guess: np.ndarray | None,
          settings: ViewsConfig) -> Step:
    """The motion from ``earlier`` to ``later``: from the previous step's motion (constant velocity) when given,
    from no motion when that does not check out."""
    tries = [guess, None] if guess is not None else [None]
    best = None
    for start in tries:
        motion = register_scans(earlier, later, start)
        why = _check(motion, seconds, settings)
        if best is None or motion.overlap > best.motion.overlap:
            best = Step(seconds, motion, not why, why)
        if not why:
            break
    return best


def _distinct(pose: np.ndarray, other: np.ndarray, settings: ViewsConfig) -> bool:
    relative = np.linalg.inv(other) @ pose
    return bool(np.linalg.norm(relative[:3, 3]) >= settings.min_travel_m
                or np.degrees(rotation_angle(relative[:3, :3])) >= settings.min_turn_deg)


def count_views(clouds_xyz: list[np.ndarray], times_ns: np.ndarray, settings: ViewsConfig) -> DriveViews:
    """The distinct views of a drive's used frames (the module docstring), in recording order."""
    times = np.asarray(times_ns, dtype=np.int64)
    if len(times) != len(clouds_xyz):
        raise ValueError(f"{len(clouds_xyz)} clouds but {len(times)} times")
    steps, guess = [], None
    for k in range(len(clouds_xyz) - 1):
        seconds = float(times[k + 1] - times[k]) / 1e9
        step = _step(clouds_xyz[k], clouds_xyz[k + 1], seconds, guess, settings)
        steps.append(step)
        guess = step.motion.T_earlier_later if step.trusted else None
    stretches = np.concatenate([[0], np.cumsum([not s.trusted for s in steps])]).astype(np.int64)
    poses, groups, views = [np.eye(4)], [], []  # views: (stretch, pose) of each view's first frame
    for k in range(len(clouds_xyz)):
        if k:
            poses.append(poses[-1] @ steps[k - 1].motion.T_earlier_later if steps[k - 1].trusted else np.eye(4))
        same = [v for v, (stretch, pose) in enumerate(views)
                if stretch == stretches[k] and not _distinct(poses[k], pose, settings)]
        if not same:
            views.append((int(stretches[k]), poses[k]))
        groups.append(same[0] if same else len(views) - 1)
    return DriveViews(np.array(groups, dtype=np.int64), stretches, steps)
