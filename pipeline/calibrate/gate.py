"""The score gate of calibrate: keep a refinement (or the part of it) only when the drive says it aligns better.

Candidates (:func:`refinement_candidates`): the whole refinement ``T_refined``, shorter steps along it, its rotation
alone and its translation alone. With the correction ``Delta = T_refined @ inv(T_initial)`` (a transform of the camera
frame, see :mod:`pipeline.core.geometry`), the step of fraction ``s`` (:data:`STEP_FRACTIONS`; candidate ``step_<s>``)
is ``[exp(s log R_Delta) | s t_Delta] @ T_initial``, rotation alone is ``[R_Delta | 0] @ T_initial`` and translation
alone ``[I | t_Delta] @ T_initial``. A refinement that gets the rotation right and the translation wrong can keep the
good half; one that overshoots (an under-trained network often predicts the right direction with the wrong size) can
keep part of the way.

Each candidate is scored on every used frame (:func:`pipeline.calibrate.edge_score.frame_scores`) and compared with the
initial guess *frame by frame* on the frames where both scores are defined: the mean gain ``d = s_candidate -
s_initial`` and its paired t-statistic ``mean(d) / (std(d) / sqrt(n))``. A candidate passes when its mean gain
exceeds ``min_gain`` and its t-statistic reaches ``min_t`` (one noisy frame cannot carry it, and a tiny but
consistent gain on a score that barely sees the change, such as a forward offset, needs many frames); the passing
candidate with the largest mean gain is the result, and with none the initial guess is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.calibrate.edge_score import edge_map, frame_scores
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import invert_transform
from pipeline.core.se3_stats import so3_exp, so3_log

__all__ = ["CANDIDATES", "STEP_FRACTIONS", "GateDecision", "refinement_candidates", "decide", "gate_drive"]

STEP_FRACTIONS = (0.75, 0.5, 0.25)  # shorter steps along the refinement that are scored too
CANDIDATES = ("full", *(f"step_{s:g}" for s in STEP_FRACTIONS), "rotation_only", "translation_only")
EDGE_SIGMA_DIVISOR = 160.0  # image-edge fall-off: width / 160 px (12 px at 1920), at least 3 px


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


def decide(frames: list[tuple[np.ndarray, np.ndarray]], camera: PinholeCamera, T_initial: np.ndarray,
           T_refined: np.ndarray, min_gain: float, min_t: float) -> GateDecision:
    """Score the candidates on ``frames`` (``(edge_map, xyz_lidar)``) and choose (see the module docstring)."""
    transforms = refinement_candidates(T_initial, T_refined)
    initial = frame_scores(frames, camera, T_initial)
    stats = {name: _paired(frame_scores(frames, camera, transforms[name]), initial) for name in CANDIDATES}
    passing = [name for name in CANDIDATES if stats[name]["gain"] > min_gain and stats[name]["t"] >= min_t]
    choice = max(passing, key=lambda name: stats[name]["gain"]) if passing else None
    defined = initial[np.isfinite(initial)]
    before = float(defined.mean()) if defined.size else float("nan")
    after = stats[choice]["score"] if choice else before
    return GateDecision(choice, transforms[choice] if choice else T_initial, before, after, stats)


def _shown(score: float) -> str:
    return f"{score:.4f}" if np.isfinite(score) else "undefined: no LiDAR edge in view"


def gate_drive(images: list[np.ndarray], clouds_xyz: list[np.ndarray], camera: PinholeCamera, T_initial: np.ndarray,
               T_refined: np.ndarray, min_gain: float, min_t: float) -> tuple[GateDecision, list[str]]:
    """:func:`decide` on a drive's frames (BGR images, LiDAR-frame clouds), with the edge maps at the image's scale
    (:data:`EDGE_SIGMA_DIVISOR`), and the warnings the decision deserves."""
    sigma_px = max(3.0, camera.width / EDGE_SIGMA_DIVISOR)
    frames = [(edge_map(image, sigma_px=sigma_px), xyz) for image, xyz in zip(images, clouds_xyz)]
    gate = decide(frames, camera, T_initial, T_refined, min_gain, min_t)
    full = gate.candidates["full"]
    if gate.choice is None:
        return gate, [f"the refinement does not improve the edge alignment score clearly enough (initial "
                      f"{_shown(gate.before)}, refined {_shown(full['score'])}, paired t {full['t']:.1f}; "
                      f"calibrate.min_score_t is {min_t:g}); keeping the initial guess"]
    if gate.choice != "full":
        part = (f"a {gate.choice[5:]} step along the refinement" if gate.choice.startswith("step_")
                else f"the {gate.choice.replace('_', ' ')} of the refinement")
        return gate, [f"{part} improves the edge alignment score most (gain "
                      f"{gate.candidates[gate.choice]['gain']:+.4f}, whole refinement {full['gain']:+.4f}); kept that"]
    return gate, []
