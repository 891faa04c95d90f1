"""Which axes a drive constrains: the curvature of its edge-alignment score around an extrinsic.

A correction ``delta = [tx, ty, tz, rx, ry, rz]`` (metres, radians) moves the extrinsic in the camera frame
(:func:`pipeline.calibrate.axis_hold.moved`; the six are the report's x, y, z, roll, pitch, yaw). The mean drive
score ``f`` (:func:`pipeline.calibrate.edge_score.frame_scores`) has, around a maximum, ``f(delta) ~ f0 + delta^T H
delta / 2``. The curvature is measured on edge maps of the Gaussian profile
(:func:`pipeline.calibrate.edge_score.edge_map`, ``profile="gaussian"``): the gate's exponential profile has a cusp
on every edge, where finite differences depend on their step. ``H`` comes from central
differences (``1 + 2 * 6 + 4 * 15 = 73`` evaluations of ``f``) with steps that move the image alike on every axis,
:data:`STEP_OF_SIGMA` of the fall-off ``sigma_px``: an angle of ``step_px / f`` radians and an offset of ``step_px / f``
times the median depth of the points in view.

The noise of ``f`` is its standard error ``sigma`` over the drive's distinct views (one score per group of
frames of one view, :mod:`pipeline.calibrate.views`; the image strips of a single view), at least
:data:`SIGMA_FLOOR`. The extrinsics that score within ``sigma`` of ``f0`` form the ellipsoid ``delta^T (-H) delta <=
2*sigma``, taken as one standard deviation: ``Sigma = 2*sigma*(-H)^-1``. The curvature is taken by its size (the
absolute eigenvalues of ``H``): away from the maximum, where the chain's estimate may be, a direction on which the score
bends the other way is still one the drive sees. Eigenvalues below :data:`MIN_CURVATURE` of the largest are raised to it
(a direction the score does not see is as uncertain as that makes it). Each axis's marginal standard deviation
``sqrt(Sigma_ii)`` judges the axes together: an offset and a rotation that shift the image alike (a 1 deg turn about the
vertical axis against 18 cm sideways at 10 m) are each uncertain when the drive cannot tell them apart, though each
alone has curvature.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from pipeline.calibrate.axis_hold import moved
from pipeline.calibrate.edge_score import edge_sigma_px, frame_scores
from pipeline.calibrate.gate import drive_frames, view_scores
from pipeline.config import CalibrateConfig
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import AXES, transform_points

STEP_OF_SIGMA = 1.0 / 3.0  # finite-difference steps move the image by this fraction of the edge fall-off
SIGMA_FLOOR = 1e-3  # the least noise assumed of a drive's mean score
MIN_CURVATURE = 1e-6  # eigenvalues of -H below this fraction of the largest count as this fraction


@dataclass(frozen=True)
class Observability:
    std: np.ndarray  # (6,) marginal standard deviation per axis: x, y, z in metres, roll, pitch, yaw in radians
    hessian: np.ndarray  # (6, 6) of the mean score at the extrinsic
    sigma: float  # the noise of the mean score
    evaluations: int  # how many times the drive was scored
    gradient: np.ndarray | None = None  # (6,) of the mean score at the extrinsic, by the same central differences

    def observable(self, max_std_m: float, max_std_rad: float) -> np.ndarray:
        """Six booleans: the axes whose standard deviation is within the limits."""
        return self.std <= np.array([max_std_m] * 3 + [max_std_rad] * 3)


def finite_difference_steps(frames: list[tuple[np.ndarray, np.ndarray]], camera: PinholeCamera, T: np.ndarray,
                            sigma_px: float) -> np.ndarray:
    """``(6,)`` steps (metres, radians) that move the image by ``STEP_OF_SIGMA * sigma_px`` pixels (the module
    docstring)."""
    depths = []
    for _, xyz in frames:
        uv, z = camera.project(transform_points(T, np.asarray(xyz, dtype=np.float64)))
        depths.append(z[camera.in_view_mask(uv + 0.5, z)])
    depth = float(np.median(np.concatenate(depths))) if sum(len(d) for d in depths) else 10.0
    angle = STEP_OF_SIGMA * sigma_px / max(camera.fx, camera.fy)
    return np.array([angle * depth] * 3 + [angle] * 3)


def observability(frames: list[tuple[np.ndarray, np.ndarray]], camera: PinholeCamera, T: np.ndarray,
                  unit_scores: np.ndarray, sigma_px: float) -> Observability:
    """The curvature of the mean score of ``frames`` (``(edge_map, xyz_lidar)``, Gaussian edge maps of ``sigma_px``)
    at ``T`` and each axis's marginal standard deviation; ``unit_scores`` are the scores of the drive's distinct views
    at ``T``, for the noise."""

    def mean_score(T_moved: np.ndarray) -> float:
        scores = frame_scores(frames, camera, T_moved)
        return float(np.nanmean(scores)) if np.isfinite(scores).any() else float("nan")

    units = np.asarray(unit_scores, dtype=np.float64)
    units = units[np.isfinite(units)]
    noise = float(np.std(units, ddof=1) / np.sqrt(len(units))) if len(units) >= 2 else 0.0
    return curvature_observability(mean_score, T, finite_difference_steps(frames, camera, T, sigma_px), noise)


def curvature_observability(score: Callable[[np.ndarray], float], T: np.ndarray, steps: np.ndarray,
                            noise: float, axes: np.ndarray | None = None,
                            score_many: Callable[[np.ndarray], np.ndarray] | None = None) -> Observability:
    """The curvature of ``score`` (a function of ``T_cam_lidar``, higher is better) at ``T`` by central differences of
    ``steps`` (``(6,)``, metres and radians), and the marginal standard deviations it implies with the score's
    ``noise`` (at least :data:`SIGMA_FLOOR`; the module docstring). With ``axes`` (``(6,)`` bool) only those are
    differenced: the curvature and gradient are 0 on the others. ``score_many`` (the score of each of ``(k, 4, 4)``
    extrinsics at once, the same values) scores the whole stencil in one call."""
    free = np.ones(6, bool) if axes is None else np.asarray(axes, bool)
    differenced = np.flatnonzero(free)

    def at(**offsets: int) -> tuple[int, ...]:
        return tuple(offsets.get(f"a{i}", 0) for i in range(6))

    stencil = [at()] + [at(**{f"a{i}": sign}) for i in differenced for sign in (1, -1)]
    stencil += [at(**{f"a{i}": si, f"a{j}": sj}) for i, j in combinations(differenced, 2)
                for si, sj in ((1, 1), (-1, -1), (1, -1), (-1, 1))]
    extrinsics = [moved(T, np.array(signs) * steps) for signs in stencil]
    values = score_many(np.stack(extrinsics)) if score_many is not None else [score(E) for E in extrinsics]
    cache = {signs: float(value) for signs, value in zip(stencil, values)}

    def f(signs: tuple[int, ...]) -> float:
        return cache[signs]

    f0 = f(at())
    H = np.zeros((6, 6))
    for i in differenced:
        H[i, i] = (f(at(**{f"a{i}": 1})) - 2 * f0 + f(at(**{f"a{i}": -1}))) / steps[i] ** 2
    for i, j in combinations(differenced, 2):
        pp, mm = f(at(**{f"a{i}": 1, f"a{j}": 1})), f(at(**{f"a{i}": -1, f"a{j}": -1}))
        pm, mp = f(at(**{f"a{i}": 1, f"a{j}": -1})), f(at(**{f"a{i}": -1, f"a{j}": 1}))
        H[i, j] = H[j, i] = (pp - pm - mp + mm) / (4 * steps[i] * steps[j])
    gradient = np.zeros(6)
    for i in differenced:
        gradient[i] = (f(at(**{f"a{i}": 1})) - f(at(**{f"a{i}": -1}))) / (2 * steps[i])
    sigma = max(noise, SIGMA_FLOOR) if np.isfinite(noise) else SIGMA_FLOOR
    if not np.isfinite(H).all():
        return Observability(np.full(6, np.inf), H, sigma, len(cache), gradient)
    curvature, vectors = curvature_by_size(H)
    covariance = 2.0 * sigma * (vectors / curvature) @ vectors.T
    return Observability(np.sqrt(np.diag(covariance)), H, sigma, len(cache), gradient)


def curvature_by_size(hessian: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The eigenvalues of ``-hessian`` taken by their size, each at least :data:`MIN_CURVATURE` of the largest (the
    module docstring), and the eigenvectors (columns): ``(vectors / curvature) @ vectors.T`` is the inverse curvature
    the covariance, a Newton step and the held offsets' coupling use."""
    curvature, vectors = np.linalg.eigh(-hessian)
    curvature = np.abs(curvature)
    return np.maximum(curvature, MIN_CURVATURE * float(curvature.max()) + 1e-300), vectors


def drive_observability(images: list[np.ndarray], clouds_xyz: list[np.ndarray], camera: PinholeCamera, T: np.ndarray,
                        groups: np.ndarray) -> Observability:
    """:func:`observability` of a drive's frames (BGR images, LiDAR-frame clouds; ``groups`` from
    :mod:`pipeline.calibrate.views`) at ``T``, on Gaussian edge maps at the gate's scale."""
    smooth = drive_frames(images, clouds_xyz, camera, profile="gaussian")
    return observability(smooth, camera, T, view_scores(smooth, camera, T, groups), edge_sigma_px(camera))


def unobserved_warnings(seen: tuple[Observability, np.ndarray] | None, proposed: dict,
                        settings: CalibrateConfig) -> list[str]:
    """A warning naming the axes held because the drive does not constrain them (``seen``: the observability and its
    six booleans, None when not measured), their standard deviations and what the chain proposed on them."""
    if seen is None or seen[1].all():
        return []
    result, observed = seen
    values = [*proposed["translation_cm"], *proposed["rotation_deg"]]
    stds = [*(result.std[:3] * 100.0), *np.rad2deg(result.std[3:])]
    axes = [f"{axis} ({'cm' if i < 3 else 'deg'}: std {stds[i]:.2f}, chain {values[i]:+.2f})"
            for i, axis in enumerate(AXES) if not observed[i]]
    return [f"the drive does not constrain {', '.join(axes)} within calibrate.max_axis_std_cm = "
            f"{settings.max_axis_std_cm:g} / max_axis_std_deg = {settings.max_axis_std_deg:g}; "
            f"{'they keep' if len(axes) > 1 else 'it keeps'} the initial guess"]
