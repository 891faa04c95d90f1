"""Training losses of calibpipe: LCCNet's calibration + cloud distance losses and the supervised contrastive loss.

All functions are torch, batched and device-agnostic: they run on the device and in the floating dtype of their
inputs (float32 or float64), with no Python loop over samples or points and no host synchronisation.

Conventions (see :mod:`pipeline.core.geometry`)
-----------------------------------------
- Units: metres and radians.
- Quaternions are ``[x, y, z, w]`` (``quaternion_xyzw``), shape ``(B, 4)`` (any leading shape ``(..., 4)`` works
  for the conversions). Functions that return a quaternion return the representative with ``w >= 0``; the
  rotation represented does not depend on the quaternion's norm (inputs are normalised first).
- A perturbation ``H = Trans(t) @ R`` (``(B, 4, 4)``) is applied to camera-frame points, ``p_mis = H @ p_cam``.
  The network predicts the *correction* ``C ~ H^-1`` as a translation ``pred_t (B, 3)`` and a quaternion
  ``pred_q (B, 4)``: ``C = [[R(pred_q), pred_t], [0, 1]]``, so ``C @ p_mis ~ p_cam``. The regression targets are
  therefore the translation and quaternion of ``H^-1`` (:func:`correction_targets`); note that the target
  translation ``-R^T t`` depends on the rotation of ``H`` as well as its translation.

Losses (as LCCNet's ``CombinedLoss``; defined in the LCCNet paper, Lv et al. 2021, which MPSCL cites for them)
---------------------------------------------------------------------------------------------------------------
- Calibration loss (:func:`calibration_loss`)::

      L_cal = lambda_t * mean_b sum_xyz SmoothL1_beta=1(pred_t - target_t)  +  lambda_r * mean_b d(pred_q, target_q)

  with ``d`` the geodesic angle :func:`quaternion_geodesic` (radians), ``lambda_t = 2.0``, ``lambda_r = 1.0``.
- Cloud distance loss (:func:`cloud_distance_loss`): ``mean_b mean_{p in cloud b} || C_pred @ (H @ p) - p ||_2``
  (metres) over **all** points of each camera-frame cloud (LCCNet does the same: visible or not).
- Total (:func:`total_loss`): ``(1 - w_pc) * L_cal + w_pc * L_pc`` with ``w_pc = 0.5``.

Supervised contrastive loss (:func:`scl`)
-----------------------------------------
``L_out`` of Khosla et al. (2020) as implemented by SupContrast's ``SupConLoss`` with one view per sample
(facts in the note, section 7); see :func:`scl` for the exact formula.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "quaternion_xyzw_to_matrix",
    "matrix_to_quaternion_xyzw",
    "quaternion_multiply_xyzw",
    "quaternion_conjugate_xyzw",
    "quaternion_geodesic",
    "correction_targets",
    "calibration_loss",
    "cloud_distance_loss",
    "total_loss",
    "scl",
]

_NORM_EPS = 1e-12


# --------------------------------------------------------------------------------------------------
# Quaternions ([x, y, z, w])


def _check_last(x: torch.Tensor, n: int, name: str) -> None:
    if x.ndim < 1 or x.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}), got {tuple(x.shape)}")


def quaternion_xyzw_to_matrix(quaternion_xyzw: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` in ``[x, y, z, w]`` order.

    The quaternion is normalised first (its norm is clamped at 1e-12, so a zero quaternion gives a finite,
    meaningless matrix rather than NaN); ``q`` and ``-q`` give the same matrix. Same formula as
    :func:`pipeline.core.geometry.quaternion_xyzw_to_matrix`."""
    _check_last(quaternion_xyzw, 4, "quaternion_xyzw")
    q = quaternion_xyzw / torch.linalg.vector_norm(quaternion_xyzw, dim=-1, keepdim=True).clamp_min(_NORM_EPS)
    x, y, z, w = q.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = [
        torch.stack([1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)], dim=-1),
        torch.stack([2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)], dim=-1),
        torch.stack([2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)], dim=-1),
    ]
    return torch.stack(rows, dim=-2)


def matrix_to_quaternion_xyzw(rotation: torch.Tensor) -> torch.Tensor:
    """Unit quaternions ``(..., 4)`` ``[x, y, z, w]`` with ``w >= 0`` of rotation matrices ``(..., 3, 3)``.

    Shepperd's method, vectorised: the four candidate formulas (largest of ``|w|, |x|, |y|, |z|`` computed from
    the diagonal, then the other three from the off-diagonal sums/differences) are evaluated for every matrix and
    the one whose pivot ``4 q_k^2`` is largest is kept, so the division is always by at least 2 (stable near
    180 degrees, where the trace formula breaks down). Gradients are finite (the pivots of the discarded branches
    are clamped before the square root). For an exact half-turn (``w == 0``) ``q`` and ``-q`` both have ``w >= 0``;
    which one is returned is not specified."""
    if rotation.ndim < 2 or rotation.shape[-2:] != (3, 3):
        raise ValueError(f"rotation must have shape (..., 3, 3), got {tuple(rotation.shape)}")
    m = rotation
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # Pivots 4 w^2, 4 x^2, 4 y^2, 4 z^2 (they sum to 4 for a rotation, so the largest is >= 1).
    pivots = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], dim=-1
    )
    s = 2.0 * torch.sqrt(pivots.clamp_min(_NORM_EPS))  # s_k = 4 |q_k| for the chosen branch
    sw, sx, sy, sz = s.unbind(-1)
    candidates = torch.stack(
        [
            torch.stack([(m21 - m12) / sw, (m02 - m20) / sw, (m10 - m01) / sw, 0.25 * sw], dim=-1),
            torch.stack([0.25 * sx, (m01 + m10) / sx, (m02 + m20) / sx, (m21 - m12) / sx], dim=-1),
            torch.stack([(m01 + m10) / sy, 0.25 * sy, (m12 + m21) / sy, (m02 - m20) / sy], dim=-1),
            torch.stack([(m02 + m20) / sz, (m12 + m21) / sz, 0.25 * sz, (m10 - m01) / sz], dim=-1),
        ],
        dim=-2,
    )  # (..., 4 branches, 4 components)
    best = pivots.argmax(dim=-1)  # (...,)
    index = best[..., None, None].expand(*best.shape, 1, 4)
    q = torch.gather(candidates, -2, index).squeeze(-2)
    q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True).clamp_min(_NORM_EPS)
    return torch.where(q[..., 3:4] < 0, -q, q)


def quaternion_conjugate_xyzw(q: torch.Tensor) -> torch.Tensor:
    """``[-x, -y, -z, w]`` (the inverse of a unit quaternion)."""
    _check_last(q, 4, "q")
    return torch.cat([-q[..., :3], q[..., 3:]], dim=-1)


def quaternion_multiply_xyzw(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``q1 ⊗ q2`` of ``[x, y, z, w]`` quaternions (``R(q1 ⊗ q2) = R(q1) @ R(q2)``)."""
    _check_last(q1, 4, "q1")
    _check_last(q2, 4, "q2")
    v1, w1 = q1[..., :3], q1[..., 3:]
    v2, w2 = q2[..., :3], q2[..., 3:]
    v = w1 * v2 + w2 * v1 + torch.linalg.cross(v1, v2, dim=-1)
    w = w1 * w2 - (v1 * v2).sum(dim=-1, keepdim=True)
    return torch.cat([v, w], dim=-1)


def quaternion_geodesic(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (radians, in ``[0, pi]``) between the rotations of ``q1`` and ``q2`` (``(B, 4)`` -> ``(B,)``).

    ``d = 2 atan2(||vec(q1 ⊗ conj(q2))||, |w(q1 ⊗ conj(q2))|)`` (LCCNet's ``quaternion_distance``). It is
    invariant to the sign of either quaternion (``|w|``) and to their norms (``atan2`` of a scaled pair), so
    un-normalised network outputs are fine. The angle of ``R(q1) @ R(q2)^T``."""
    d = quaternion_multiply_xyzw(q1, quaternion_conjugate_xyzw(q2))
    return 2.0 * torch.atan2(torch.linalg.vector_norm(d[..., :3], dim=-1), d[..., 3].abs())


# --------------------------------------------------------------------------------------------------
# Targets and LCCNet's losses


def _check_transforms(H: torch.Tensor) -> None:
    if H.ndim != 3 or H.shape[-2:] != (4, 4):
        raise ValueError(f"H must have shape (B, 4, 4), got {tuple(H.shape)}")


def correction_targets(H: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Regression targets of the correction ``C = H^-1`` for perturbations ``H`` ``(B, 4, 4)``.

    Returns ``(translation (B, 3), quaternion_xyzw (B, 4))`` with ``C = [[R^T, -R^T t], [0, 1]]`` where
    ``H = [[R, t], [0, 1]]`` (exact rigid inverse, no matrix inversion); the quaternion has ``w >= 0``."""
    _check_transforms(H)
    R = H[:, :3, :3]
    t = H[:, :3, 3]
    Rt = R.transpose(-1, -2)
    translation = -(Rt @ t.unsqueeze(-1)).squeeze(-1)
    return translation, matrix_to_quaternion_xyzw(Rt)


def _check_pose(pred_t: torch.Tensor, pred_q: torch.Tensor) -> int:
    if pred_t.ndim != 2 or pred_t.shape[1] != 3:
        raise ValueError(f"pred_t must have shape (B, 3), got {tuple(pred_t.shape)}")
    if pred_q.ndim != 2 or pred_q.shape[1] != 4 or pred_q.shape[0] != pred_t.shape[0]:
        raise ValueError(f"pred_q must have shape (B, 4) with B = {pred_t.shape[0]}, got {tuple(pred_q.shape)}")
    return pred_t.shape[0]


def _calibration_parts(
    pred_t: torch.Tensor, pred_q: torch.Tensor, target_t: torch.Tensor, target_q: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Unweighted ``(L_t, L_r)``: mean over the batch of the xyz-summed SmoothL1 (m) and of the geodesic (rad)."""
    _check_pose(pred_t, pred_q)
    if target_t.shape != pred_t.shape or target_q.shape != pred_q.shape:
        raise ValueError(
            f"targets must match the predictions' shapes {tuple(pred_t.shape)}, {tuple(pred_q.shape)}; "
            f"got {tuple(target_t.shape)}, {tuple(target_q.shape)}"
        )
    target_t = target_t.to(pred_t)
    target_q = target_q.to(pred_q)
    loss_t = F.smooth_l1_loss(pred_t, target_t, reduction="none", beta=1.0).sum(dim=-1).mean()
    loss_r = quaternion_geodesic(pred_q, target_q).mean()
    return loss_t, loss_r


def calibration_loss(
    pred_t: torch.Tensor,
    pred_q: torch.Tensor,
    target_t: torch.Tensor,
    target_q: torch.Tensor,
    weight_translation: float = 2.0,
    weight_rotation: float = 1.0,
) -> torch.Tensor:
    """LCCNet's pose loss ``lambda_t * mean_b sum_xyz SmoothL1(pred_t, target_t) + lambda_r * mean_b d(q, q*)``.

    Shapes ``(B, 3)`` and ``(B, 4)``; translations in metres (SmoothL1 with ``beta = 1`` m, no rescaling),
    geodesic ``d`` in radians (:func:`quaternion_geodesic`, sign- and norm-invariant). Returns a scalar.
    Defaults are LCCNet's (``TrainConfig.weight_translation`` / ``weight_rotation``)."""
    loss_t, loss_r = _calibration_parts(pred_t, pred_q, target_t, target_q)
    return weight_translation * loss_t + weight_rotation * loss_r


def cloud_distance_loss(
    pred_t: torch.Tensor,
    pred_q: torch.Tensor,
    H: torch.Tensor,
    points: torch.Tensor,
    batch_index: torch.Tensor,
) -> torch.Tensor:
    """LCCNet's point-cloud distance loss, in metres: ``mean_b mean_{p in b} || C_pred @ (H @ p) - p ||_2``.

    Parameters
    ----------
    pred_t, pred_q:
        Predicted correction ``C_pred`` (``(B, 3)`` metres, ``(B, 4)`` ``[x, y, z, w]``, normalised here).
    H:
        ``(B, 4, 4)`` perturbations that were applied to the clouds (``p_mis = H @ p``).
    points:
        ``(P, 3)`` ground-truth camera-frame points of all clouds of the batch, concatenated (ragged batch).
        All points of each cloud are used, visible in the image or not, as LCCNet does.
    batch_index:
        ``(P,)`` integer sample index in ``[0, B)`` of every point.

    The residual ``M = C_pred @ H`` is applied as ``(R_M - I) p + t_M`` (no cancellation of large coordinates in
    float32). Per-sample sums and counts use ``index_add_``; the batch mean is over the samples that have at least
    one point (a sample without points contributes nothing; if no sample has points the loss is 0). ``H`` and
    ``points`` are cast to ``pred_t``'s dtype and device.
    """
    B = _check_pose(pred_t, pred_q)
    _check_transforms(H)
    if H.shape[0] != B:
        raise ValueError(f"H must hold B = {B} transforms, got {H.shape[0]}")
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (P, 3), got {tuple(points.shape)}")
    if batch_index.shape != (points.shape[0],):
        raise ValueError(f"batch_index must have shape ({points.shape[0]},), got {tuple(batch_index.shape)}")
    if batch_index.dtype.is_floating_point or batch_index.dtype == torch.bool:
        raise ValueError(f"batch_index must be an integer tensor, got {batch_index.dtype}")

    H = H.to(pred_t)
    points = points.to(pred_t)
    batch_index = batch_index.to(device=pred_t.device, dtype=torch.long)

    R_c = quaternion_xyzw_to_matrix(pred_q.to(pred_t))  # (B, 3, 3)
    R_h, t_h = H[:, :3, :3], H[:, :3, 3]
    R_m = R_c @ R_h  # rotation of M = C_pred @ H
    t_m = (R_c @ t_h.unsqueeze(-1)).squeeze(-1) + pred_t  # translation of M
    eye = torch.eye(3, dtype=R_m.dtype, device=R_m.device)
    A = (R_m - eye)[batch_index]  # (P, 3, 3)
    diff = torch.einsum("pij,pj->pi", A, points) + t_m[batch_index]  # M @ p - p
    dist = torch.linalg.vector_norm(diff, dim=-1)  # (P,)

    sums = torch.zeros(B, dtype=dist.dtype, device=dist.device).index_add_(0, batch_index, dist)
    counts = torch.zeros(B, dtype=dist.dtype, device=dist.device).index_add_(0, batch_index, torch.ones_like(dist))
    per_sample = sums / counts.clamp_min(1.0)
    return per_sample.sum() / (counts > 0).sum().clamp_min(1).to(dist.dtype)


def total_loss(
    pred_t: torch.Tensor,
    pred_q: torch.Tensor,
    H: torch.Tensor,
    points: torch.Tensor,
    batch_index: torch.Tensor,
    weight_translation: float = 2.0,
    weight_rotation: float = 1.0,
    weight_point_cloud: float = 0.5,
    range_scale: tuple[float, float] | None = None,
) -> dict[str, torch.Tensor]:
    """LCCNet's combined loss ``(1 - w_pc) * L_cal + w_pc * L_pc`` for predictions of ``C = H^-1``.

    With ``range_scale = (max_t_m, max_r_rad)`` (``train.loss: range``) the terms are in units of the range instead:
    ``translation`` is ``mean_b sum_xyz |t_pred - t| / max_t`` (L1: its gradient does not vanish near the optimum, as
    SmoothL1's quadratic part of 1 m does at a 20 cm range), ``rotation`` the geodesic over ``max_r``, and
    ``cloud_distance`` over ``max_t``; so each is of order one across any range, and the weights mean the same at
    every range. (A range without rotation, an offsets pretraining phase, divides the rotation by 1 rad.)

    The regression targets are derived from ``H`` (:func:`correction_targets`). Weights default to LCCNet's and map
    to ``TrainConfig.weight_translation``, ``weight_rotation`` and ``weight_point_cloud``. Returns scalar tensors:

    - ``translation``: unweighted ``mean_b sum_xyz SmoothL1`` (m), ``rotation``: unweighted mean geodesic (rad);
    - ``calibration``: ``weight_translation * translation + weight_rotation * rotation``;
    - ``cloud_distance``: :func:`cloud_distance_loss` (m);
    - ``total``: ``(1 - weight_point_cloud) * calibration + weight_point_cloud * cloud_distance``.
    """
    if not 0.0 <= weight_point_cloud <= 1.0:
        raise ValueError(f"weight_point_cloud must lie in [0, 1], got {weight_point_cloud}")
    target_t, target_q = correction_targets(H.to(pred_t))
    loss_t, loss_r = _calibration_parts(pred_t, pred_q, target_t, target_q)
    cloud = cloud_distance_loss(pred_t, pred_q, H, points, batch_index)
    if range_scale is not None:
        max_t, max_r = range_scale
        if not max_t > 0:
            raise ValueError(f"range_scale: the range's translation must be positive, got {max_t}")
        loss_t = (pred_t - target_t.to(pred_t)).abs().sum(dim=-1).mean() / max_t
        loss_r = loss_r / (max_r if max_r > 0 else 1.0)
        cloud = cloud / max_t
    calibration = weight_translation * loss_t + weight_rotation * loss_r
    total = (1.0 - weight_point_cloud) * calibration + weight_point_cloud * cloud
    return {
        "translation": loss_t,
        "rotation": loss_r,
        "calibration": calibration,
        "cloud_distance": cloud,
        "total": total,
    }


# --------------------------------------------------------------------------------------------------
# Supervised contrastive loss


def scl(
    features: torch.Tensor,
    labels: torch.Tensor,
    temperature: float = 0.07,
    base_temperature: float = 0.07,
) -> torch.Tensor:
    """Supervised contrastive loss ``L_out`` (Khosla et al. 2020, SupContrast's ``SupConLoss``, one view).

    ``features`` ``(N, D)``: **the caller L2-normalises them** (as SupContrast's model does); nothing is
    normalised or checked here. ``labels`` ``(N,)``: any integer (or otherwise comparable) values; samples ``i != j``
    are positives iff ``labels[i] == labels[j]``. Requires ``N >= 2``. With ``s_ij = f_i . f_j / temperature``::

        loss_i = -(temperature / base_temperature) * (1 / max(|P(i)|, 1)) * sum_{p in P(i)}
                     [ s_ip - log( sum_{a != i} exp(s_ia) ) ]
        loss   = mean_i loss_i

    - ``P(i) = {p != i : labels[p] == labels[i]}``; self-contrast is excluded from numerator and denominator, and
      the denominator runs over all other samples (positives included).
    - An anchor with no positive has ``loss_i = 0`` but still counts in the mean over all ``N`` anchors.
    - For stability the row-wise max of ``s`` is subtracted, detached; any per-row constant cancels, so this does not
      change the value. The max is taken over the non-self entries (SupContrast includes the self-similarity),
      which keeps ``sum_{a != i} exp(.) >= 1``: with SupContrast's choice a tiny temperature in float32
      underflows the whole denominator and gives ``inf``.
    - ``temperature / base_temperature`` is 1 with the defaults (both 0.07, SupContrast's defaults).
    """
    if features.ndim != 2:
        raise ValueError(f"features must have shape (N, D), got {tuple(features.shape)}")
    n = features.shape[0]
    if labels.shape != (n,):
        raise ValueError(f"labels must have shape ({n},), got {tuple(labels.shape)}")
    if n < 2:
        raise ValueError(f"scl needs at least 2 samples, got {n}")
    if temperature <= 0 or base_temperature <= 0:
        raise ValueError(f"temperatures must be positive, got {temperature}, {base_temperature}")
    labels = labels.to(features.device)

    logits = features @ features.T / temperature  # (N, N)
    not_self = ~torch.eye(n, dtype=torch.bool, device=features.device)
    # Row-wise max over the non-self entries (detached): the denominator then holds an exp(0) term and cannot
    # underflow to 0 even when the self-similarity dominates at a tiny temperature.
    row_max = logits.masked_fill(~not_self, float("-inf")).max(dim=1, keepdim=True).values
    logits = logits - row_max.detach()
    positive = (labels[:, None] == labels[None, :]) & not_self

    exp_logits = torch.exp(logits.masked_fill(~not_self, float("-inf")))  # self term is exactly 0 (no inf * 0)
    log_prob = logits - torch.log(exp_logits.sum(dim=1, keepdim=True))
    n_pos = positive.sum(dim=1).to(features.dtype).clamp_min(1.0)
    mean_log_prob_pos = torch.where(positive, log_prob, torch.zeros_like(log_prob)).sum(dim=1) / n_pos
    return (-(temperature / base_temperature) * mean_log_prob_pos).mean()
