"""Robust aggregation of per-frame rigid-transform estimates (one ``T_cam_lidar`` per frame of a drive).

Conventions (as :mod:`pipeline.core.geometry`):

- Inputs are ``(n, 4, 4)`` float rigid transforms ``T_cam_lidar`` (``p_cam = T @ p_lidar``); metres, radians.
- The residual of frame ``i`` about an estimate ``T`` is the *left* (camera-frame) perturbation
  ``E_i = T_i @ inv(T)``, the same side as the miscalibration ``H`` of :mod:`pipeline.core.geometry`
  (``T_mis = H @ T_cam_lidar``).
- Its tangent coordinates are the **decoupled** 6-vector ``xi_i = [t(E_i), log(R(E_i))]``: the translation of
  ``E_i`` in metres, then the rotation vector (axis times angle, radians) of its rotation, both in the camera
  optical frame. The matching retraction is ``E(xi) = [[Exp(phi), rho], [0, 1]]`` and an update is
  ``T <- E(xi) @ T``.

Why decoupled rather than the SE(3) logarithm: these coordinates are exactly the per-axis errors calibpipe
reports (``transform_error(E_i)`` reads the translation off ``E_i[:3, 3]``) and exactly the offsets of a sampled
perturbation ``H = Trans(t) @ R`` (its coordinates are ``(t, log R)``), so the robust scales, the outlier test
and the reported spread are all in the units a user reads: centimetres along and degrees about the camera axes.
The SE(3) logarithm would mix each frame's rotation error into its translation coordinates (``rho = V(phi)^-1 t``),
so that two frames with errors ``+-(t, phi)`` would not average to the identity.

Symmetries (tested): the result is exactly equivariant under a change of LiDAR frame (``T_i -> T_i @ G`` gives
``T @ G``: the residuals do not change) and under a rotation of the camera frame (``T_i -> G @ T_i`` with a pure
rotation ``G`` gives ``G @ T`` whenever the inlier set is unchanged, since the residual coordinates rotate with
``G``). Moving the camera *origin* is not a symmetry of any camera-frame per-axis estimator: it turns rotation
errors into translation errors.

Method of :func:`robust_mean_se3`:

1. Robust start: the element-wise median of the rotation matrices projected onto SO(3) (SVD) with the per-component
   median translation, then one step to the per-component median of the residuals about it.
2. Iteratively reweighted mean: each iteration takes the per-component robust scale ``s_k = 1.4826 * MAD_k`` of the
   residuals about the current estimate (``MAD_k = median_i |xi_ik|``, floored at ``1e-6 m`` / ``1e-6 rad`` so
   frames that agree exactly do not give a zero scale), rejects the frames that are more than ``outlier_sigmas``
   scales off on **any** axis (weight 0 in every component), gives the rest per-component Huber weights
   ``min(1, 1.345 / |xi_ik / s_k|)`` and steps ``T <- E(weighted mean xi) @ T`` until ``|step| < tol``.
3. The inliers are the frames within ``outlier_sigmas`` on every axis of that robust estimate; the returned ``T``
   is their exact unweighted barycentre (``sum_inliers xi_i = 0``, iterated to ``|step| < tol``), which is fully
   efficient for Gaussian inlier noise and gives the symmetries above.

The spread is the inliers' root-mean-square residual about ``T`` per axis (their standard deviation, since ``T``
is their barycentre; no ``ddof`` correction): translation x, y, z in cm and rotation-vector components in degrees,
named roll, pitch, yaw as rotations about the camera x (right), y (down) and z (optical) axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.geometry import invert_transform

__all__ = ["RobustEstimate", "robust_mean_se3", "so3_exp", "so3_log"]

MAD_TO_SIGMA = 1.4826  #: 1 / Phi^-1(3/4): MAD of a normal distribution -> its standard deviation
HUBER_K = 1.345  #: Huber's constant (95 % efficiency at the normal), in robust sigmas
SCALE_FLOOR = np.array([1e-6] * 3 + [1e-6] * 3)  #: smallest robust scale per component: 1 um, 1 urad
RIGID_TOL = 1e-6  #: max |R^T R - I| entry, |det R - 1| and |bottom row - [0, 0, 0, 1]| accepted as rigid
_NEAR_PI_COS = -0.9  # below this cos(angle) the rotation axis is read from the symmetric part of R


@dataclass(frozen=True)
class RobustEstimate:
    """Result of :func:`robust_mean_se3` (conventions in the module docstring)."""

    T: np.ndarray  # (4, 4) float64 aggregated transform
    inliers: np.ndarray  # (n,) bool
    inlier_fraction: float
    spread_translation_cm: np.ndarray  # (3,) x, y, z RMS residual of the inliers about T, cm
    spread_rotation_deg: np.ndarray  # (3,) roll, pitch, yaw (about camera x, y, z) RMS residual, degrees
    iterations: int  # update steps taken (robust start, reweighted steps and barycentre steps)


# ---------------------------------------------------------------------------------------------- SO(3) and tangent
def _skew(v: np.ndarray) -> np.ndarray:
    """``(..., 3)`` vectors -> ``(..., 3, 3)`` cross-product matrices."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues: ``(..., 3)`` rotation vectors (radians) -> ``(..., 3, 3)`` rotation matrices."""
    phi = np.asarray(phi, dtype=np.float64)
    theta2 = np.sum(phi * phi, axis=-1)[..., None, None]
    theta = np.sqrt(theta2)
    small = theta2 < 1e-12
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    K = _skew(phi)
    return np.eye(3) + a * K + b * (K @ K)


def so3_log(R: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices -> ``(..., 3)`` rotation vectors with angle in ``[0, pi]``.

    The angle is ``atan2(|s|, c)`` with ``s`` the axial vector of ``(R - R^T) / 2`` and ``c = (tr R - 1) / 2``
    (accurate at every angle); the axis is ``s / |s|``, or near pi the largest column of ``(R + R^T) / 2 - c I``
    signed like ``s``. ``so3_log(R^T) == -so3_log(R)`` exactly."""
    R = np.asarray(R, dtype=np.float64)
    s = 0.5 * np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    sin = np.linalg.norm(s, axis=-1)
    theta = np.arctan2(sin, c)
    small = sin < 1e-12
    factor = np.where(small, 1.0, theta / np.where(small, 1.0, sin))  # theta / sin(theta) -> 1 at 0
    phi = s * factor[..., None]
    near_pi = c < _NEAR_PI_COS
    if np.any(near_pi):
        B = 0.5 * (R[near_pi] + np.swapaxes(R[near_pi], -1, -2)) - c[near_pi, None, None] * np.eye(3)
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        axis = B[np.arange(k.size), :, k]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.where(np.sum(axis * s[near_pi], axis=-1) < 0, -1.0, 1.0)
        phi[near_pi] = axis * (sign * theta[near_pi])[:, None]
    return phi


def _residuals(transforms: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``(n, 6)`` decoupled left residuals ``[t(E_i), log R(E_i)]`` of ``E_i = T_i @ inv(T)``."""
    E = transforms @ invert_transform(T)
    return np.concatenate([E[:, :3, 3], so3_log(E[:, :3, :3])], axis=1)


def _retract(xi: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``E(xi) @ T`` with ``E(xi) = [[Exp(phi), rho], [0, 1]]``."""
    E = np.eye(4)
    E[:3, :3] = so3_exp(xi[3:])
    E[:3, 3] = xi[:3]
    return E @ T


# ---------------------------------------------------------------------------------------------- validation
def _check_transforms(transforms: np.ndarray) -> np.ndarray:
    T = np.asarray(transforms, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"robust_mean_se3: transforms must have shape (n, 4, 4), got {T.shape}")
    if T.shape[0] == 0:
        raise ValueError("robust_mean_se3: no transforms to aggregate (n = 0)")
    bad = np.flatnonzero(~np.isfinite(T).all(axis=(1, 2)))
    if bad.size:
        raise ValueError(f"robust_mean_se3: transforms {bad.tolist()} have non-finite entries")
    R = T[:, :3, :3]
    orth = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    row = np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
    for name, deviation in (("R^T R - I", orth), ("det(R) - 1", np.abs(det - 1.0)), ("bottom row - [0 0 0 1]", row)):
        bad = np.flatnonzero(deviation > RIGID_TOL)
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"robust_mean_se3: transforms {bad.tolist()} are not rigid: |{name}| reaches {deviation[i]:.3g} "
                f"(transform {i}; tolerance {RIGID_TOL:g})"
            )
    return T


# ---------------------------------------------------------------------------------------------- the estimator
def _chordal_median(transforms: np.ndarray) -> np.ndarray:
    """Element-wise median rotation projected onto SO(3) (SVD) and per-component median translation."""
    U, _, Vt = np.linalg.svd(np.median(transforms[:, :3, :3], axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    T = np.eye(4)
    T[:3, :3] = U @ D @ Vt
    T[:3, 3] = np.median(transforms[:, :3, 3], axis=0)
    return T


def _robust_scale(xi: np.ndarray) -> np.ndarray:
    """Per-component ``1.4826 * median |xi|`` (residuals about the estimate), floored at :data:`SCALE_FLOOR`."""
    return np.maximum(MAD_TO_SIGMA * np.median(np.abs(xi), axis=0), SCALE_FLOOR)


def _inlier_mask(xi: np.ndarray, scale: np.ndarray, outlier_sigmas: float) -> np.ndarray:
    return np.all(np.abs(xi) <= outlier_sigmas * scale, axis=1)


def _huber_step(xi: np.ndarray, outlier_sigmas: float) -> np.ndarray:
    """Per-component Huber-weighted mean of the residuals of the frames within ``outlier_sigmas`` on every axis."""
    scale = _robust_scale(xi)
    z = np.abs(xi) / scale
    weights = np.minimum(1.0, HUBER_K / np.maximum(z, 1e-300)) * _inlier_mask(xi, scale, outlier_sigmas)[:, None]
    total = weights.sum(axis=0)
    return np.where(total > 0, (weights * xi).sum(axis=0) / np.where(total > 0, total, 1.0), 0.0)


def robust_mean_se3(
    transforms: np.ndarray, *, outlier_sigmas: float = 3.0, max_iterations: int = 50, tol: float = 1e-10
) -> RobustEstimate:
    """Robust mean of ``(n, 4, 4)`` rigid transforms (method, coordinates and symmetries in the module docstring).

    ``outlier_sigmas``: a frame farther than this many robust sigmas from the estimate on any axis is an outlier.
    ``max_iterations`` bounds each of the two iterations (reweighted, barycentre); ``tol`` is the step norm
    (metres and radians together) below which an iteration stops. Raises ``ValueError`` for ``n = 0``, a wrong shape,
    non-finite entries or a non-rigid transform (naming which). When no frame is an inlier (every frame is far off on
    some axis) ``T`` is the reweighted estimate, ``inlier_fraction`` is 0 and the spreads are NaN."""
    T_all = _check_transforms(transforms)
    if not outlier_sigmas > 0 or max_iterations < 1 or not tol > 0:
        raise ValueError(f"robust_mean_se3: need outlier_sigmas > 0, max_iterations >= 1 and tol > 0, got "
                         f"{outlier_sigmas}, {max_iterations}, {tol}")
    n = T_all.shape[0]
    if n == 1:
        return RobustEstimate(T_all[0].copy(), np.ones(1, bool), 1.0, np.zeros(3), np.zeros(3), 0)

    T = _chordal_median(T_all)
    T = _retract(np.median(_residuals(T_all, T), axis=0), T)
    iterations = 1
    for _ in range(max_iterations):
        step = _huber_step(_residuals(T_all, T), outlier_sigmas)
        T = _retract(step, T)
        iterations += 1
        if np.linalg.norm(step) < tol:
            break

    xi = _residuals(T_all, T)
    inliers = _inlier_mask(xi, _robust_scale(xi), outlier_sigmas)
    if not inliers.any():  # every frame is far off on some axis: no consensus to average
        nan = np.full(3, np.nan)
        return RobustEstimate(T, inliers, 0.0, nan, nan.copy(), iterations)
    for _ in range(max_iterations):
        step = _residuals(T_all[inliers], T).mean(axis=0)
        T = _retract(step, T)
        iterations += 1
        if np.linalg.norm(step) < tol:
            break

    rms = np.sqrt(np.mean(_residuals(T_all[inliers], T) ** 2, axis=0))
    return RobustEstimate(
        T=T,
        inliers=inliers,
        inlier_fraction=float(inliers.mean()),
        spread_translation_cm=100.0 * rms[:3],
        spread_rotation_deg=np.rad2deg(rms[3:]),
        iterations=iterations,
    )
