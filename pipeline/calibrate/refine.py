"""Refinement on the drive itself: the extrinsic that best aligns the drive's LiDAR scans with its images, by the
objective ``calibrate.refine.objective`` chooses.

After the chain, calibrate searches the 6-DoF correction over all selected frames at the drive's full image
resolution, bounded around where it starts (``calibrate.refine.*``). Extrinsics are ``T_cam_lidar`` (``(4, 4)``,
:mod:`pipeline.core.geometry`), corrections ``delta = [tx, ty, tz, rx, ry, rz]`` in the camera frame (metres,
radians; :func:`pipeline.calibrate.axis_hold.moved`).

Objective (:class:`pipeline.calibrate.objective.Objective`, built by
:func:`pipeline.calibrate.objective.drive_objective`). Everything below sees the drive through it: each level of the
search climbs the objective with its selection fixed at the level's start
(:meth:`~pipeline.calibrate.objective.Objective.fixed`), the curvature measures its smooth version, and the verdict
scores with its own verdict score. The one so far, ``silhouette`` (:mod:`pipeline.calibrate.silhouette_objective`),
lays the LiDAR silhouettes found at the level's start on the image's edges.

Search (:func:`search`). A pyramid over the edge fall-off, not the image size: ``levels`` multiples of the gate's
fall-off (width / 160 px; 4x, 2x, 1x by default: 48, 24, 12 px at 1920 wide), wide first so that the basin is wide,
narrow last so that the optimum is sharp. (Shrinking the image instead merges the grass of a trail into blobs whose
edges pulled the real RELLIS-3D frame the wrong way in a prototype.) The coarsest level first scores a grid of turns
(:func:`grid_start`: about each free rotation axis, one fall-off apart, within ``max_rotation_deg``), because the
truth's basin may lie beside the start; then each level runs a compass search (:func:`pattern_search`) in the
correction ``delta``: each free direction is tried at +-step in turn and a move is kept when it raises the
objective; when none does, the steps halve (``halvings`` times per level). Steps start at the level's fall-off: an
angle of ``sigma / f`` radians, and the offset that moves the point at the objective's median depth as far. The
sideways and vertical offsets move together with the turn that keeps the median point in place
(:func:`search_directions`: ``x`` with ``-x / depth`` about ``y``, ``y`` with ``+y / depth`` about ``x``), so that
an offset changes only the parallax between near and far points and does not compete with a turn for the same image
shift. Offsets are searched only on the finest ``offset_levels`` levels (0 by default: the refinement turns only,
see docs/calibrate.md for the measurement). Moves beyond ``max_translation_cm`` / ``max_rotation_deg`` from the
start are not tried.

Axes (:func:`refine_drive`). At the optimum of that search, the curvature of the smooth objective (at the gate's
fall-off; the silhouettes' Gaussian profile), :func:`pipeline.calibrate.observability.curvature_observability`, with
the noise of its changes over its entries (:func:`change_noise`) gives each axis's marginal standard deviation; an
axis beyond the limits (``calibrate.max_axis_std_cm`` / ``max_axis_std_deg``, passed in), or one not searched, keeps
the **initial guess** (not the chain's proposal, which is reported beside it), and the other axes are searched again
from there. The curvature is judged at the optimum because far from it (a 3 deg guess is 150 px off at 1920 wide)
the objective's curvature says nothing about the drive.

Honest verdict (:func:`refine_drive`). The held-out units are those of the score gate
(:func:`pipeline.calibrate.gate.held_out_units`: the frames of each
distinct view (:mod:`pipeline.calibrate.views`), or vertical image strips of each
view when there are fewer than 4). For each fold the whole search runs again on the other units only, on the axes
judged above, and its result is scored on the held-out ones with the objective's verdict score
(:meth:`~pipeline.calibrate.objective.Objective.frame_scores`, its selection made again, as for any candidate; the
silhouettes': the gate's own score); :func:`pipeline.calibrate.gate.decide_held_out` accepts the search on all units
only when those held-out gains pass. The axes are judged once on all units (a fold does not judge them again): a
small optimism of the verdict.

Uncertainty (:meth:`Refinement.std`): per axis the larger of the curvature's marginal standard deviation at the
result and the delete-a-fold jackknife of the folds' results, combined in quadrature with what the offsets held at the
initial guess do to it: a held offset wrong by ``e`` moves the turns the drive prefers by the curvature's coupling
(:meth:`Refinement.held_offset_shift`), with ``e`` of ``calibrate.held_offset_std_cm``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.calibrate.axis_hold import correction_of, hold, moved
from pipeline.calibrate.edge_score import edge_sigma_px
from pipeline.calibrate.gate import MAX_FOLDS, Unit
from pipeline.calibrate.objective import FixedObjective, Objective
from pipeline.calibrate.observability import (
    STEP_OF_SIGMA,
    Observability,
    curvature_by_size,
    curvature_observability,
)
from pipeline.config import RefineConfig
from pipeline.core.geometry import AXES

__all__ = ["search_directions", "pattern_search", "grid_start", "Level", "Search", "search", "Refinement",
           "refine_drive", "held_warnings"]


def search_directions(steps: np.ndarray, depth_m: float, free: np.ndarray) -> np.ndarray:
    """``(6, 6)`` the compass search's directions (columns, in ``delta``): each free axis's step, the sideways and
    vertical offsets combined with the turn that keeps the point at ``depth_m`` in place (module docstring); the
    directions of held axes and the parts of directions on held axes are 0."""
    directions = np.diag(np.asarray(steps, dtype=np.float64))
    directions[4, 0] = -steps[0] / depth_m  # x right with a turn about y: only nearer or farther points move sideways
    directions[3, 1] = steps[1] / depth_m  # y down with a turn about x: only nearer or farther points move vertically
    return directions * free[:, None] * free[None, :]


def pattern_search(f: Callable[[np.ndarray], float], T_center: np.ndarray, delta0: np.ndarray,
                   directions: np.ndarray, bounds: np.ndarray, halvings: int,
                   max_evaluations: int) -> tuple[np.ndarray, float, int]:
    """Compass search of the module docstring: maximise ``f(moved(T_center, delta))`` from ``delta0`` along
    ``directions`` (``(6, k)`` columns; all-zero columns are skipped), ``|delta| <= bounds`` per axis; returns the
    best ``delta``, its value and the evaluations."""
    delta = np.array(delta0, dtype=np.float64)
    best, evaluations = f(moved(T_center, delta)), 1
    columns = [np.asarray(directions[:, k], dtype=np.float64) for k in range(directions.shape[1])
               if np.any(directions[:, k])]
    scale = 1.0
    for _ in range(halvings + 1):
        improved = True
        while improved and evaluations < max_evaluations:
            improved = False
            for column in columns:
                for sign in (1.0, -1.0):
                    trial = delta + sign * scale * column
                    if np.any(np.abs(trial) > bounds + 1e-12) or evaluations >= max_evaluations:
                        continue
                    value = f(moved(T_center, trial))
                    evaluations += 1
                    if value > best:
                        best, delta, improved = value, trial, True
                        break
        scale /= 2.0
    return delta, best, evaluations


def grid_start(f_many: Callable[[np.ndarray], np.ndarray], T_center: np.ndarray, delta0: np.ndarray, spacing: float,
               axes: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, int]:
    """The best ``delta`` of a grid of turns about the ``axes`` (``(6,)`` bool, rotations only) around ``delta0``,
    ``spacing`` radians apart within the ``bounds``, by ``f_many`` (the objective under each of ``(k, 4, 4)``
    extrinsics ``moved(T_center, delta)``, scored together; the first of equal bests, NaN never); ``delta0`` itself
    is a grid point. Returns it and the evaluations."""
    free = np.flatnonzero(axes)
    if free.size == 0 or spacing <= 0:
        return np.asarray(delta0, dtype=np.float64), 0
    offsets = [np.arange(-np.floor(bounds[a] / spacing), np.floor(bounds[a] / spacing) + 1) * spacing for a in free]
    trials = np.repeat(np.asarray(delta0, dtype=np.float64)[None], np.prod([len(o) for o in offsets]), axis=0)
    trials[:, free] += np.stack(np.meshgrid(*offsets, indexing="ij"), axis=-1).reshape(-1, free.size)
    values = np.asarray(f_many(np.stack([moved(T_center, trial) for trial in trials])), dtype=np.float64)
    values = np.where(np.isnan(values), -np.inf, values)
    best = int(np.argmax(values))
    return (trials[best] if values[best] > -np.inf else np.asarray(delta0, dtype=np.float64)), len(trials)


def newton_polish(f: Callable[[np.ndarray], float], T_center: np.ndarray, delta0: np.ndarray, steps: np.ndarray,
                  free: np.ndarray, bounds: np.ndarray, iterations: int,
                  f_many: Callable[[np.ndarray], np.ndarray] | None = None) -> tuple[np.ndarray, float, int]:
    """Newton steps on ``f(moved(T_center, delta))`` from ``delta0`` over the ``free`` axes: gradient and curvature
    by central differences of ``steps`` (the curvature's eigenvalues taken negative by their size, as
    :mod:`pipeline.calibrate.observability` does; each stencil in one ``f_many`` call when given: ``f`` of each of
    ``(k, 4, 4)`` extrinsics), the step halved up to 4 times until ``f`` rises, ``|delta| <= bounds``; returns the
    best ``delta``, its value and the evaluations."""
    delta = np.array(delta0, dtype=np.float64)
    axes = np.flatnonzero(free)
    best, evaluations = f(moved(T_center, delta)), 1
    if axes.size == 0:
        return delta, best, evaluations
    for _ in range(iterations):
        observed = curvature_observability(f, moved(T_center, delta), steps, 0.0, free, f_many)
        evaluations += observed.evaluations
        H = observed.hessian[np.ix_(axes, axes)]
        g = observed.gradient[axes]
        if not (np.isfinite(H).all() and np.isfinite(g).all()):
            break
        curvature, vectors = curvature_by_size(H)
        step = np.zeros(6)
        step[axes] = (vectors / curvature) @ vectors.T @ g
        for _ in range(5):
            trial = np.clip(delta + step, -bounds, bounds)
            value = f(moved(T_center, trial))
            evaluations += 1
            if value > best:
                break
            step /= 2.0
        else:
            break
        best, delta = value, trial
    return delta, best, evaluations


@dataclass(frozen=True)
class Level:
    sigma_px: float  # the edge fall-off of this level
    before: float  # the objective at the level's start
    after: float  # ... at its end
    evaluations: int


@dataclass(frozen=True)
class Search:
    T: np.ndarray  # (4, 4) the search's result
    levels: list[Level]

    @property
    def evaluations(self) -> int:
        return sum(level.evaluations for level in self.levels)


def search(objective: Objective, units: Sequence[Unit], T_start: np.ndarray, free: np.ndarray,
           settings: RefineConfig) -> Search:
    """The pyramid of :func:`pattern_search` levels of ``objective`` on ``units`` from ``T_start``, moving the axes
    ``free`` (``(6,)`` bool; the module docstring)."""
    camera = objective.camera
    bounds = np.array([settings.max_translation_cm / 100.0] * 3 + [np.deg2rad(settings.max_rotation_deg)] * 3)
    base = edge_sigma_px(camera)
    delta, levels = np.zeros(6), []
    turns_only = np.array([False] * 3 + [True] * 3)
    for k, multiple in enumerate(settings.levels):
        sigma = multiple * base
        axes = free if k >= len(settings.levels) - settings.offset_levels else free & turns_only
        f = objective.fixed(units, moved(T_start, delta), sigma)
        if not len(f):
            break
        angle = sigma / max(camera.fx, camera.fy)
        steps = np.array([angle * f.median_depth] * 3 + [angle] * 3)
        directions = search_directions(steps, f.median_depth, axes)
        before = f(moved(T_start, delta))
        grid_evaluations = 0
        if k == 0:  # the coarsest level looks at a grid of turns first: the basin of the truth may be beside the start
            delta, grid_evaluations = grid_start(f.many, T_start, delta, angle, axes & turns_only, bounds)
        delta, after, evaluations = pattern_search(f, T_start, delta, directions, bounds, settings.halvings,
                                                   settings.max_evaluations)
        if k == len(settings.levels) - 1 and settings.newton_steps:
            smooth = objective.fixed(units, moved(T_start, delta), sigma, smooth=True)
            fd = STEP_OF_SIGMA * angle
            fd_steps = np.array([fd * smooth.median_depth] * 3 + [fd] * 3)
            delta, _, polished = newton_polish(smooth, T_start, delta, fd_steps, axes, bounds, settings.newton_steps,
                                               smooth.many)
            evaluations += polished
            after = f(moved(T_start, delta))
        levels.append(Level(sigma, before, after, evaluations + grid_evaluations + 1))
    return Search(moved(T_start, delta), levels)


def measure_observability(objective: Objective, units: Sequence[Unit], T: np.ndarray) -> Observability:
    """The curvature observability of the smooth ``objective`` (at the gate's fall-off) on ``units`` at ``T``, with
    the noise of its entries' scores."""
    camera = objective.camera
    sigma = edge_sigma_px(camera)
    f = objective.fixed(units, T, sigma, smooth=True)
    if not len(f):
        return Observability(np.full(6, np.inf), np.full((6, 6), np.nan), float("nan"), 0)
    angle = STEP_OF_SIGMA * sigma / max(camera.fx, camera.fy)  # the observability module's steps
    steps = np.array([angle * f.median_depth] * 3 + [angle] * 3)
    return curvature_observability(f, T, steps, change_noise(f, T, steps), score_many=f.many)


def change_noise(f: FixedObjective, T: np.ndarray, steps: np.ndarray) -> float:
    """The standard error of the objective's change over one step: the spread over its entries (frames) of their
    changes under each +-step on each axis, over sqrt(entries), averaged over the 12 moves (NaN below 2 entries)."""
    if len(f) < 2:
        return float("nan")
    here = f.entry_scores(T)
    errors = []
    for axis in range(6):
        for sign in (1.0, -1.0):
            change = f.entry_scores(moved(T, sign * steps[axis] * np.eye(6)[axis])) - here
            errors.append(np.std(change, ddof=1) / np.sqrt(len(change)))
    return float(np.mean(errors))


@dataclass(frozen=True)
class Fold:
    test: list[int]  # indices of the held-out units
    search: Search  # the search on the other units

    @property
    def T(self) -> np.ndarray:
        return self.search.T


@dataclass(frozen=True)
class Refinement:
    T_start: np.ndarray  # (4, 4) where the folds' searches start: the chain's estimate, unconstrained axes held
    T: np.ndarray  # (4, 4) the search's result on all units
    start: str  # "chain" or "initial"
    observed: np.ndarray  # (6,) bool: the axes the drive constrains (the others keep the initial guess)
    at_optimum: Observability  # the curvature at the six-axis search's optimum (judges the axes)
    at_result: Observability  # ... at the result (the uncertainty; the same when every axis is observed)
    full: Search
    folds: list[Fold]
    seconds: float
    held: dict[str, str]  # axis -> why it keeps the initial guess
    constrained: np.ndarray  # (6,) bool: the axes the curvature at the optimum finds within the limits
    held_offset_std_m: float = 0.0  # the error assumed of each offset held at the initial guess (std, metres)

    @property
    def evaluations(self) -> int:
        """Objective evaluations of the whole refinement: both observabilities, every fold and the final search."""
        again = self.at_result.evaluations if self.at_result is not self.at_optimum else 0
        return (self.at_optimum.evaluations + again + self.full.evaluations
                + sum(fold.search.evaluations for fold in self.folds))

    def fold_spread(self) -> np.ndarray:
        """``(6,)`` the delete-a-fold jackknife standard error of the correction (metres, radians; NaN below 2
        folds): ``sqrt((k - 1) / k * sum_i (c_i - mean c)^2)`` over the ``k`` folds' corrections ``c_i``."""
        k = len(self.folds)
        if k < 2:
            return np.full(6, np.nan)
        corrections = np.array([correction_of(self.T_start, fold.T) for fold in self.folds])
        return np.sqrt((k - 1) / k * ((corrections - corrections.mean(axis=0)) ** 2).sum(axis=0))

    def held_offset_shift(self) -> np.ndarray:
        """``(6,)`` the standard deviation of the result's searched axes that comes from the axes held at the initial
        guess, whose error is ``held_offset_std_m`` (metres, per held offset; a held turn counts as exact): the optimum
        of the others moves by ``-H_oo^-1 H_oh e`` for a held error ``e`` (``H`` the curvature at the result, ``o``
        the observed axes, ``h`` the held offsets), so its variance is ``offset_std_m**2`` times the row sums of
        that matrix squared. 0 where nothing is held or the curvature is undefined."""
        offset_std_m = self.held_offset_std_m
        o, h = np.flatnonzero(self.observed), np.flatnonzero(~self.observed[:3])
        H = self.at_result.hessian
        out = np.zeros(6)
        if len(o) == 0 or len(h) == 0 or not np.isfinite(H).all():
            return out
        curvature, vectors = curvature_by_size(H[np.ix_(o, o)])
        shift = (vectors / curvature) @ vectors.T @ H[np.ix_(o, h)]
        out[o] = offset_std_m * np.sqrt((shift ** 2).sum(axis=1))
        return out

    def std(self) -> np.ndarray:
        """``(6,)`` the result's standard deviation per axis: the larger of the curvature's at the result and the
        folds' jackknife (either alone covered too few true errors on synthetic drives), combined in quadrature with
        :meth:`held_offset_shift`; NaN on a held axis."""
        spread = self.fold_spread()
        std = np.where(np.isfinite(spread), np.maximum(self.at_result.std, spread), self.at_result.std)
        std = np.hypot(std, self.held_offset_shift())
        return np.where(self.observed, std, np.nan)


def searched_axes(settings: RefineConfig) -> np.ndarray:
    """``(6,)`` bool: the axes the refinement may move (the offsets only with ``offset_levels``)."""
    return np.array([settings.offset_levels > 0 and bool(settings.levels)] * 3 + [True] * 3)


def refine_drive(objective: Objective, units: Sequence[Unit], T_initial: np.ndarray, T_chain: np.ndarray | None,
                 settings: RefineConfig, max_std_cm: float, max_std_deg: float,
                 held_offset_std_cm: float = 0.0, held: dict[str, str] | None = None) -> Refinement:
    """The refinement of the module docstring by ``objective`` on the gate's held-out ``units``, from the chain's
    estimate (``T_chain``; None: the initial guess); axes whose standard deviation exceeds ``max_std_cm`` /
    ``max_std_deg`` (``calibrate.max_axis_std_*``) keep the initial guess; ``held_offset_std_cm``
    (``calibrate.held_offset_std_cm``) is the error assumed of the offsets held (:meth:`Refinement.std`); ``held``:
    axes already held, and why (an earlier round's verdict): they are not searched."""
    started = time.perf_counter()
    T_start = T_initial if T_chain is None else T_chain
    held = dict(held or {})
    open_axes = np.array([axis not in held for axis in AXES])
    if not open_axes.all():
        T_start = hold(T_initial, T_start, open_axes)
    searched = searched_axes(settings) & open_axes
    full = search(objective, units, T_start, searched, settings)
    at_optimum = measure_observability(objective, units, full.T)
    constrained = at_optimum.observable(max_std_cm / 100.0, np.deg2rad(max_std_deg))
    observed = constrained & searched
    for i, axis in enumerate(AXES):
        if axis in held:
            continue
        if not searched[i]:
            held[axis] = "not searched: calibrate.refine.offset_levels is 0"
        elif not constrained[i]:
            std, limit, unit = ((at_optimum.std[i] * 100.0, max_std_cm, "cm") if i < 3 else
                                (np.rad2deg(at_optimum.std[i]), max_std_deg, "deg"))
            held[axis] = (f"not constrained by the drive: std {std:.2f} {unit} > calibrate.max_axis_std_{unit} "
                          f"{limit:g}")
    if not observed.all():  # the axes the drive does not constrain go back to the initial guess; search the others
        again = search(objective, units, hold(T_initial, full.T, observed), observed, settings)
        full = Search(again.T, full.levels + again.levels)
    T_from = hold(T_initial, T_start, observed)
    folds = []
    n_folds = min(len(units), MAX_FOLDS) if len(units) >= 2 else 0
    for fold in range(n_folds):
        test = [u for u in range(len(units)) if u % n_folds == fold]
        train = [units[u] for u in range(len(units)) if u % n_folds != fold]
        folds.append(Fold(test, search(objective, train, T_from, observed, settings)))
    at_result = measure_observability(objective, units, full.T) if not observed.all() else at_optimum
    return Refinement(T_from, full.T, "initial" if T_chain is None else "chain", observed, at_optimum, at_result, full,
                      folds, time.perf_counter() - started, {axis: held[axis] for axis in AXES if axis in held},
                      constrained, held_offset_std_cm / 100.0)


def held_warnings(refinement: Refinement, proposed: dict | None) -> list[str]:
    """One warning naming the axes that keep the initial guess and why, with the chain's proposal on them
    (``proposed``: its :func:`~pipeline.calibrate.report.correction_section`; None without a chain)."""
    if not refinement.held:
        return []
    values = [*proposed["translation_cm"], *proposed["rotation_deg"]] if proposed else None
    parts = []
    for reason in dict.fromkeys(refinement.held.values()):
        axes = [axis for axis, why in refinement.held.items() if why == reason]
        shown = ", ".join(axis if values is None else
                          f"{axis} (chain {values[AXES.index(axis)]:+.2f} {'cm' if AXES.index(axis) < 3 else 'deg'})"
                          for axis in axes)
        parts.append(f"{shown}: {reason}")
    return [f"kept at the initial guess by the refinement: {'; '.join(parts)}"]
