"""The score gate of calibrate: keep a refinement (or the part of it) only when the drive says it aligns better.

Candidates (:func:`refinement_candidates`): the whole refinement ``T_refined``, shorter steps along it, its rotation
alone and its translation alone. With the correction ``Delta = T_refined @ inv(T_initial)`` (a transform of the camera
frame, see :mod:`pipeline.core.geometry`), the step of fraction ``s`` (:data:`STEP_FRACTIONS`; candidate ``step_<s>``)
is ``[exp(s log R_Delta) | s t_Delta] @ T_initial``, rotation alone is ``[R_Delta | 0] @ T_initial`` and translation
alone ``[I | t_Delta] @ T_initial``. A refinement that gets the rotation right and the translation wrong can keep the
good half; one that overshoots (an under-trained network often predicts the right direction with the wrong size) can
keep part of the way.

Each candidate is scored on every used frame (:func:`pipeline.calibrate.edge_score.frame_scores`) and compared with the
initial guess *frame by frame*: the mean gain ``d = s_candidate - s_initial`` and its paired t-statistic ``mean(d) /
(std(d) / sqrt(n))`` (``candidates`` in the report; in-sample figures).

The decision is cross-validated, so that choosing among the candidates cannot pass for a gain: the frames are split
into folds (at most :data:`MAX_FOLDS`); for each fold the candidate with the largest mean gain above ``min_gain`` on
the *other* folds is chosen (none: the initial guess, gain 0), and its gain is measured on the held-out fold. The
result is accepted when the held-out gains, one per held-out unit, have a mean above ``min_gain`` and a paired
t-statistic of at least ``min_t``; it is then the candidate chosen on all the frames. Frames of one view (a parked
vehicle, a slow drive: :mod:`pipeline.calibrate.views` counts views from the vehicle's motion) count once: a unit is
a view's frames, scored by their mean. A drive of fewer than :data:`SINGLE_VIEW_STRIPS` distinct views is
split into that many vertical image strips per view instead (:func:`alignment_score`'s ``columns``): the choice made
on the other strips is tested on each (two units give a t-statistic of one degree of freedom, which passes 3 by
chance one time in five). With fewer
than two held-out units no t-statistic exists and the initial guess is kept. A consistent gain on a score that
barely sees the change, such as a forward offset, needs many distinct frames.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from pipeline.calibrate.axis_hold import hold
from pipeline.calibrate.edge_score import edge_map, edge_sigma_px, frame_scores
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import invert_transform
from pipeline.core.se3_stats import so3_exp, so3_log
from pipeline.core.t_test import t_threshold

__all__ = ["CANDIDATES", "STEP_FRACTIONS", "AxisVerdict", "FrameScores", "GateDecision", "Unit", "decide_axes",
           "refinement_candidates", "required_t",
           "held_out_units", "unit_scores", "decide", "decide_held_out", "gate_drive",
           "verdict_warnings"]

STEP_FRACTIONS = (0.75, 0.5, 0.25)  # shorter steps along the refinement that are scored too
CANDIDATES = ("full", *(f"step_{s:g}" for s in STEP_FRACTIONS), "rotation_only", "translation_only")
MAX_FOLDS = 5  # cross-validation folds at most (fewer with fewer distinct frames)
SINGLE_VIEW_STRIPS = 4  # held-out units of a drive of one distinct view: vertical image strips

FrameScores = Callable[..., np.ndarray]
"""``scores(T_cam_lidar, columns, subset=None)``: ``(frames,)`` the score of each of a drive's frames under the
extrinsic, within the image columns ``[u_min, u_max)`` (None: whole images), NaN where undefined and on the frames
outside ``subset`` (indices; None: all), which alone are scored: the candidate gate's
:func:`~pipeline.calibrate.edge_score.frame_scores`, or a refinement objective's verdict score
(:meth:`pipeline.calibrate.objective.Objective.frame_scores`)."""


def refinement_candidates(T_initial: np.ndarray, T_refined: np.ndarray) -> dict[str, np.ndarray]:
    """The initial guess and the candidates of the module docstring (:data:`CANDIDATES`), by name."""
    delta = T_refined @ invert_transform(T_initial)
    rotation_only, translation_only = np.eye(4), np.eye(4)
    rotation_only[:3, :3] = delta[:3, :3]
    translation_only[:3, 3] = delta[:3, 3]
    out = {"initial": T_initial, "full": T_refined}
    phi = so3_log(delta[:3, :3])
    for fraction in STEP_FRACTIONS:
        step = np.eye(4)
        step[:3, :3] = so3_exp(fraction * phi)
        step[:3, 3] = fraction * delta[:3, 3]
        out[f"step_{fraction:g}"] = step @ T_initial
    out.update(rotation_only=rotation_only @ T_initial, translation_only=translation_only @ T_initial)
    return out


@dataclass(frozen=True)
class GateDecision:
    choice: str | None  # the candidate kept, or None: the initial guess is kept
    T: np.ndarray  # (4, 4) the result: the candidate's T_cam_lidar or the initial guess
    before: float  # mean score of the initial guess over the frames where it is defined (NaN if none)
    after: float  # mean score of the result (the initial guess's when it is kept)
    candidates: dict[str, dict]  # name -> {"score", "gain", "t", "improved_fraction", "frames"} (NaN if undefined)
    validation: dict = field(default_factory=dict)  # the cross-validation: units, folds, their choices, held-out gain


def _paired(candidate: np.ndarray, initial: np.ndarray) -> dict:
    both = np.isfinite(candidate) & np.isfinite(initial)
    d = candidate[both] - initial[both]
    n = int(both.sum())
    gain = float(d.mean()) if n else float("nan")
    if n >= 2:
        sd = float(d.std(ddof=1))
        t = (float(np.sign(gain)) * float("inf") if gain else 0.0) if sd == 0 else gain / (sd / np.sqrt(n))
    else:
        t = float("nan")
    defined = candidate[np.isfinite(candidate)]
    return {"score": float(defined.mean()) if defined.size else float("nan"), "gain": gain, "t": float(t),
            "improved_fraction": float((d > 0).mean()) if n else float("nan"), "frames": n}


def _best(units: dict[str, np.ndarray], rows: np.ndarray, min_gain: float) -> str | None:
    """The candidate with the largest mean gain above ``min_gain`` over the unit ``rows``, or None."""
    gains = {name: _paired(units[name][rows], units["initial"][rows])["gain"] for name in CANDIDATES}
    passing = [name for name in CANDIDATES if np.isfinite(gains[name]) and gains[name] > min_gain]
    return max(passing, key=lambda name: gains[name]) if passing else None


@dataclass(frozen=True)
class Unit:
    """A held-out unit: frames (indices) and the image columns ``[u_min, u_max)`` whose depth edges count."""

    frames: tuple[int, ...]
    columns: tuple[float, float] = (-np.inf, np.inf)


def held_out_units(groups: np.ndarray, width: int) -> tuple[str, list[Unit]]:
    """The kind and the held-out units of a drive: one per view (``groups``: the view of
    each frame, :mod:`pipeline.calibrate.views`), or,
    with fewer than :data:`SINGLE_VIEW_STRIPS` groups, :data:`SINGLE_VIEW_STRIPS` vertical image strips of each
    group's frames."""
    groups = np.asarray(groups, dtype=np.int64)
    views = [tuple(int(i) for i in np.flatnonzero(groups == g)) for g in range(_groups(groups))]
    if len(views) >= SINGLE_VIEW_STRIPS:
        return "frames", [Unit(view) for view in views]
    edges = [-np.inf, *(width * k / SINGLE_VIEW_STRIPS for k in range(1, SINGLE_VIEW_STRIPS)), np.inf]
    return "image strips", [Unit(view, (float(a), float(b))) for view in views for a, b in zip(edges[:-1], edges[1:])]


def unit_scores(scores: FrameScores, T: np.ndarray, units: list[Unit],
                per_frame: np.ndarray | None = None) -> np.ndarray:
    """``(len(units),)`` the score of each unit under ``T``: the mean of the ``scores`` of its frames within its
    columns (``per_frame``: those scores over whole images, when already known)."""
    whole = (-np.inf, np.inf)
    known = {} if per_frame is None else {whole: np.asarray(per_frame)}
    out = []
    for unit in units:
        if unit.columns not in known:
            needed = sorted({i for other in units if other.columns == unit.columns for i in other.frames})
            known[unit.columns] = scores(T, None if unit.columns == whole else unit.columns, subset=needed)
        out.append(_nanmean(known[unit.columns][list(unit.frames)]))
    return np.array(out, dtype=np.float64)


def _groups(groups: np.ndarray) -> int:
    return int(groups.max()) + 1 if len(groups) else 0


def view_scores(frames, camera: PinholeCamera, T: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """The score of each distinct view of ``frames`` under ``T`` (the gate's held-out units)."""
    return unit_scores(partial(frame_scores, frames, camera), T, held_out_units(groups, camera.width)[1])


def _nanmean(values: np.ndarray) -> float:
    return float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")


def decide(frames: list[tuple[np.ndarray, np.ndarray]], camera: PinholeCamera, T_initial: np.ndarray,
           T_refined: np.ndarray, min_gain: float, min_t: float, groups: np.ndarray | None = None) -> GateDecision:
    """Score the candidates on ``frames`` (``(edge_map, xyz_lidar)``) and choose by cross-validation (see the module
    docstring); ``groups`` marks the frames of one view, None: every frame distinct."""
    transforms = refinement_candidates(T_initial, T_refined)
    groups = np.arange(len(frames)) if groups is None else np.asarray(groups, dtype=np.int64)
    score = partial(frame_scores, frames, camera)
    scores = {name: score(T) for name, T in transforms.items()}
    stats = {name: _paired(scores[name], scores["initial"]) for name in CANDIDATES}
    unit, held_units = held_out_units(groups, camera.width)
    units = {name: unit_scores(score, T, held_units, scores[name]) for name, T in transforms.items()}
    n_units = len(held_units)
    n_folds = min(n_units, MAX_FOLDS)
    fold_of = np.arange(n_units) % max(n_folds, 1)
    held_out = np.full(n_units, np.nan)
    fold_choices = []
    for fold in range(n_folds):
        train, test = np.flatnonzero(fold_of != fold), np.flatnonzero(fold_of == fold)
        chosen = _best(units, train, min_gain) if len(train) else None
        fold_choices.append(chosen)
        held_out[test] = units[chosen or "initial"][test] - units["initial"][test]  # no choice: gain 0
    held = _paired(held_out, np.zeros(n_units))
    choice = _best(units, np.arange(n_units), min_gain)
    choice = choice if choice is not None and _passes(held, min_gain, min_t, unit) else None
    validation = {"units": unit, "frames": len(frames), "effective_frames": _groups(groups), "folds": n_folds,
                  "fold_choices": fold_choices, "held_out_gain": held["gain"], "held_out_t": held["t"],
                  "held_out_units": held["frames"], "required_t": required_t(min_t, unit, held["frames"])}
    return _decision(choice, transforms, scores["initial"], stats, validation)


def required_t(min_t: float, unit: str, units: int) -> float:
    """The held-out t a gain must reach: ``min_t`` over distinct views; over the image strips of fewer views (one
    scene cut in four, the weakest evidence a drive gives) the t with the same false-pass rate at ``units - 1``
    degrees of freedom (:func:`pipeline.core.t_test.t_threshold`: 9.2 for 4 strips where 3 is asked)."""
    return t_threshold(min_t, units) if unit == "image strips" else min_t


def _passes(held: dict, min_gain: float, min_t: float, unit: str) -> bool:
    return bool(held["gain"] > min_gain and held["t"] >= required_t(min_t, unit, held["frames"]))


def _decision(choice: str | None, transforms: dict[str, np.ndarray], initial_scores: np.ndarray,
              stats: dict[str, dict], validation: dict) -> GateDecision:
    defined = initial_scores[np.isfinite(initial_scores)]
    before = float(defined.mean()) if defined.size else float("nan")
    after = stats[choice]["score"] if choice else before
    return GateDecision(choice, transforms[choice] if choice else transforms["initial"], before, after, stats,
                        validation)


def decide_held_out(scores: FrameScores, width: int, groups: np.ndarray, T_initial: np.ndarray,
                    T_refined: np.ndarray, folds: list[tuple[list[int], np.ndarray]], min_gain: float,
                    min_t: float) -> GateDecision:
    """The verdict on a refinement searched on the drive itself (:mod:`pipeline.calibrate.refine`), scored with
    ``scores`` (the refinement objective's own) on the held-out units (:func:`held_out_units` of ``groups``, images
    ``width`` pixels wide): ``folds`` are ``(held-out unit indices, T)`` pairs, ``T`` found without those units. Each
    held-out unit's gain is its score under its fold's ``T`` less its score under the initial guess; ``T_refined``
    (the search on all units, candidate ``refined``) is accepted when those gains pass as in :func:`decide`."""
    groups = np.asarray(groups, dtype=np.int64)
    unit, units = held_out_units(groups, width)
    initial_scores, refined_scores = scores(T_initial, None), scores(T_refined, None)
    initial_units = unit_scores(scores, T_initial, units, initial_scores)
    held_out = np.full(len(units), np.nan)
    for test, T in folds:
        held_out[test] = unit_scores(scores, T, [units[u] for u in test]) - initial_units[test]
    held = _paired(held_out, np.zeros(len(units)))
    stats = {"refined": _paired(refined_scores, initial_scores)}
    validation = {"units": unit, "frames": len(groups), "effective_frames": _groups(groups), "folds": len(folds),
                  "fold_choices": None, "held_out_gain": held["gain"], "held_out_t": held["t"],
                  "held_out_units": held["frames"], "required_t": required_t(min_t, unit, held["frames"])}
    choice = "refined" if _passes(held, min_gain, min_t, unit) else None
    return _decision(choice, {"initial": T_initial, "refined": T_refined}, initial_scores, stats, validation)


@dataclass(frozen=True)
class AxisVerdict:
    """The held-out test of one axis of a refinement: the gain of each fold's result over that result with the axis
    put back to the initial guess, on the fold's held-out units."""

    gain: float  # mean held-out gain (NaN without two defined units)
    t: float  # its paired t-statistic
    units: int  # held-out units where both are defined
    passed: bool
    required_t: float  # the t it had to reach (:func:`required_t`)


def decide_axes(scores: FrameScores, width: int, groups: np.ndarray, T_initial: np.ndarray,
                folds: list[tuple[list[int], np.ndarray]], axes: np.ndarray, min_gain: float,
                min_t: float, scores_at: Callable[[np.ndarray], FrameScores] | None = None) -> dict[int, AxisVerdict]:
    """Per axis ``a`` of ``axes`` (``(6,)`` bool, x y z roll pitch yaw), the held-out test of :class:`AxisVerdict`:
    for each fold ``(held-out unit indices, T)`` of a refinement searched without those units, the score of each
    held-out unit under ``T`` less its score under ``T`` with axis ``a``'s correction from ``T_initial`` put back to
    0 (:func:`pipeline.calibrate.axis_hold.hold`); the axis passes as a whole refinement does (:func:`decide`). An
    axis that the drive supports adds alignment on frames that did not choose it; one that rides along (a turn that
    trades against another on one scene) does not. With ``scores_at``, both are scored by ``scores_at(T)`` (a score
    whose selection is made at the fold's result ``T``, the same for both) instead of ``scores``."""
    unit, units = held_out_units(np.asarray(groups, dtype=np.int64), width)
    by_fold = [scores if scores_at is None else scores_at(T) for _, T in folds]
    out = {}
    for a in np.flatnonzero(axes):
        keep = np.ones(6, dtype=bool)
        keep[a] = False
        held_out = np.full(len(units), np.nan)
        for (test, T), fold_scores in zip(folds, by_fold):
            chosen = [units[u] for u in test]
            held_out[test] = (unit_scores(fold_scores, T, chosen)
                              - unit_scores(fold_scores, hold(T_initial, T, keep), chosen))
        stats = _paired(held_out, np.zeros(len(units)))
        out[int(a)] = AxisVerdict(stats["gain"], stats["t"], stats["frames"], _passes(stats, min_gain, min_t, unit),
                                  required_t(min_t, unit, stats["frames"]))
    return out


def _shown(score: float) -> str:
    return f"{score:.4f}" if np.isfinite(score) else "undefined: no LiDAR edge in view"


def drive_frames(images: list[np.ndarray], clouds_xyz: list[np.ndarray], camera: PinholeCamera,
                 profile: str = "exponential") -> list[tuple[np.ndarray, np.ndarray]]:
    """``(edge_map, xyz_lidar)`` of a drive's frames, the edge maps at the image's scale
    (:func:`~pipeline.calibrate.edge_score.edge_sigma_px`)."""
    sigma_px = edge_sigma_px(camera)
    return [(edge_map(image, sigma_px=sigma_px, profile=profile), xyz) for image, xyz in zip(images, clouds_xyz)]


def gate_drive(frames: list[tuple[np.ndarray, np.ndarray]], groups: np.ndarray, views_line: str,
               camera: PinholeCamera, T_initial: np.ndarray, T_refined: np.ndarray, min_gain: float,
               min_t: float) -> tuple[GateDecision, list[str]]:
    """:func:`decide` on a drive's frames (:func:`drive_frames`; ``groups``: the view of each,
    :class:`pipeline.calibrate.views.DriveViews`, ``views_line`` its summary), and the warnings the decision
    deserves."""
    gate = decide(frames, camera, T_initial, T_refined, min_gain, min_t, groups)
    warnings = verdict_warnings(gate, "full", min_t, views_line)
    if gate.choice not in (None, "full"):
        full = gate.candidates["full"]
        part = (f"a {gate.choice[5:]} step along the refinement" if gate.choice.startswith("step_")
                else f"the {gate.choice.replace('_', ' ')} of the refinement")
        warnings.append(f"{part} improves the edge alignment score most (gain "
                        f"{gate.candidates[gate.choice]['gain']:+.4f}, whole refinement {full['gain']:+.4f}); "
                        "kept that")
    return gate, warnings


def _at_strips(validation: dict) -> str:
    return (f" at {validation['held_out_units'] - 1} degrees of freedom" if validation["units"] == "image strips"
            else "")


def verdict_warnings(gate: GateDecision, proposal: str, min_t: float, views_line: str) -> list[str]:
    """The warnings a verdict deserves: fewer views than frames (``views_line`` says how they were counted), and a
    proposal (candidate ``proposal``) not kept."""
    v, warnings = gate.validation, []
    if v["units"] == "image strips" or v["effective_frames"] < v["frames"]:
        warnings.append(views_line + ("; the frames of a view count once" if v["effective_frames"] < v["frames"]
                                      else "") + (", and the verdict tests on image strips" if v["units"] ==
                                                  "image strips" else ""))
    if gate.choice is None:
        return warnings + [
            f"the refinement does not improve the edge alignment clearly enough on held-out {v['units']} (held-out "
            f"gain {v['held_out_gain']:+.4f}, t {v['held_out_t']:.1f} over {v['held_out_units']}; it needs t "
            f"{v['required_t']:.3g} (calibrate.min_score_t {min_t:g}{_at_strips(v)}); in-sample: initial "
            f"{_shown(gate.before)}, refined {_shown(gate.candidates[proposal]['score'])}); keeping the initial guess"]
    return warnings
