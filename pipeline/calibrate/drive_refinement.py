"""The refinement of one drive and its verdict: the search on the drive's own frames, then the held-out test that
decides what of it is kept.

:func:`refine_on_drive` is what ``calibrate`` runs after the chain when ``calibrate.refine.enabled`` (the default):
the frames are grouped into distinct views by the vehicle's motion (:mod:`pipeline.calibrate.views`), the objective
is built on them (:func:`pipeline.calibrate.objective.drive_objective`), :func:`pipeline.calibrate.refine.refine_drive`
searches. Then each searched axis is judged on its own (:func:`_judge_axes`): it is held at the initial guess when
its standard deviation (curvature and the folds' spread, :meth:`pipeline.calibrate.refine.Refinement.std`) exceeds
``calibrate.max_axis_std_*``, or when :func:`pipeline.calibrate.gate.decide_axes` finds that the folds' results do not
beat themselves with that axis at the guess on held-out units. The remaining axes (the held ones at the guess, in the
folds' results too) are judged as a whole by :func:`pipeline.calibrate.gate.decide_held_out`. The benchmark on real
drives (``tests/benchmarks/eval_refine_real.py``) calls the same function, so that what it measures is what a user
gets.

Conventions (:mod:`pipeline.core.geometry`): extrinsics ``T_cam_lidar`` ``(4, 4)``; clouds ``(n, 3)`` in the LiDAR
frame, metres; images BGR at the camera's native size; stamps integer nanoseconds, one per frame (the scan's).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from pipeline.calibrate.axis_hold import correction_of, hold
from pipeline.calibrate.gate import (
    FrameScores,
    GateDecision,
    decide_axes,
    decide_held_out,
    held_out_units,
    verdict_warnings,
)
from pipeline.calibrate.objective import drive_objective
from pipeline.calibrate.refine import Refinement, held_warnings, refine_drive
from pipeline.calibrate.views import DriveViews, count_views
from pipeline.config import CalibrateConfig
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import AXES

__all__ = ["DriveRefinement", "refine_on_drive"]


@dataclass(frozen=True)
class DriveRefinement:
    refinement: Refinement  # the search, its folds and its uncertainty
    gate: GateDecision  # the held-out verdict; gate.T is the result
    views: DriveViews  # the distinct views, counted from the vehicle's motion (the verdict's units)
    warnings: list[str]  # the verdict's and the held axes' warnings, for the report
    T_initial: np.ndarray  # (4, 4) the initial guess

    @property
    def T(self) -> np.ndarray:
        """``(4, 4)`` the result: the refinement where accepted, the initial guess where not."""
        return self.gate.T

    @property
    def accepted(self) -> bool:
        return self.gate.choice is not None

    @property
    def moved_axes(self) -> np.ndarray:
        """``(6,)`` bool: the axes on which the result differs from the initial guess (x y z roll pitch yaw)."""
        return np.abs(correction_of(self.T_initial, self.T)) > 1e-12

    @property
    def std(self) -> np.ndarray:
        """``(6,)`` the result's standard deviation per axis (metres, radians; NaN on an axis held)."""
        return self.refinement.std()


def refine_on_drive(images: list[np.ndarray], clouds_xyz: list[np.ndarray], times_ns: np.ndarray,
                    camera: PinholeCamera, T_initial: np.ndarray, T_chain: np.ndarray | None, settings: CalibrateConfig,
                    proposed: dict | None = None) -> DriveRefinement:
    """Refine from ``T_chain`` (None: from ``T_initial``) on the drive's frames (their scans' times ``times_ns``,
    ``(frames,)`` int64, in recording order) and judge the result (the module docstring); ``proposed`` is the
    chain's correction for the held axes' warning (None without a chain)."""
    views = count_views(clouds_xyz, times_ns, settings.views)
    groups = views.groups
    units = held_out_units(groups, camera.width)[1]
    objective = drive_objective(images, clouds_xyz, camera, settings.refine)
    held: dict[str, str] = {}
    for _ in range(settings.refine.rounds):
        refinement = refine_drive(objective, units, T_initial, T_chain, settings.refine, settings.max_axis_std_cm,
                                  settings.max_axis_std_deg, settings.held_offset_std_cm, held)
        searched = refinement.observed
        scores_at = objective.scores_at if settings.refine.axis_verdict == "paired" else None
        refinement = _judge_axes(refinement, objective.frame_scores, scores_at, camera.width, groups, T_initial,
                                 settings)
        held = refinement.held
        if np.array_equal(refinement.observed, searched) or not refinement.observed.any():
            break
    keep = refinement.observed
    gate = decide_held_out(objective.frame_scores, camera.width, groups, T_initial,
                           hold(T_initial, refinement.T, keep),
                           [(fold.test, hold(T_initial, fold.T, keep)) for fold in refinement.folds],
                           settings.min_score_gain, settings.min_score_t)
    warnings = (held_warnings(refinement, proposed)
                + verdict_warnings(gate, "refined", settings.min_score_t, views.summary()))
    return DriveRefinement(refinement, gate, views, warnings, T_initial)


def _judge_axes(refinement: Refinement, scores: FrameScores, scores_at: Callable[[np.ndarray], FrameScores] | None,
                width: int, groups: np.ndarray, T_initial: np.ndarray, settings: CalibrateConfig) -> Refinement:
    """``refinement`` with the axes that fail the per-axis verdict held (the module docstring): their ``observed``
    cleared and the reason in ``held``."""
    observed, held = refinement.observed.copy(), dict(refinement.held)
    std = refinement.std()
    for i in np.flatnonzero(observed):
        value, limit, unit = ((std[i] * 100.0, settings.max_axis_std_cm, "cm") if i < 3 else
                              (np.rad2deg(std[i]), settings.max_axis_std_deg, "deg"))
        if value > limit:
            observed[i] = False
            held[AXES[i]] = (f"the folds disagree: std {value:.2f} {unit} (curvature and fold spread) > "
                             f"calibrate.max_axis_std_{unit} {limit:g}")
    folds = [(fold.test, fold.T) for fold in refinement.folds]
    verdicts = decide_axes(scores, width, groups, T_initial, folds, observed, settings.min_score_gain,
                           settings.min_score_t, scores_at)
    for i, verdict in verdicts.items():
        if not verdict.passed:
            observed[i] = False
            held[AXES[i]] = (f"its own held-out gain does not pass (gain {verdict.gain:+.4f}, t {verdict.t:.1f} over "
                             f"{verdict.units} units where t {verdict.required_t:.3g} is needed, the result against "
                             f"the result with {AXES[i]} at the guess)")
    return replace(refinement, observed=observed, held={axis: held[axis] for axis in AXES if axis in held})
