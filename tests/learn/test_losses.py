"""Tests for pipeline.learn.losses: quaternions, LCCNet's calibration / cloud distance losses and the SupCon loss."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.core import geometry
from pipeline.learn.losses import (
    calibration_loss,
    cloud_distance_loss,
    correction_targets,
    matrix_to_quaternion_xyzw,
    quaternion_geodesic,
    quaternion_multiply_xyzw,
    quaternion_xyzw_to_matrix,
    scl,
    total_loss,
)

F64 = torch.float64


def _t(a, dtype=F64) -> torch.Tensor:
    return torch.tensor(np.asarray(a), dtype=dtype)


def _random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    return q


def _axis_angle_q(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([np.sin(angle / 2) * axis, [np.cos(angle / 2)]])


def _random_H(rng: np.random.Generator, n: int, max_r: float = 0.35, max_t: float = 1.5) -> np.ndarray:
    return np.stack([geometry.sample_perturbation(rng, max_r, max_t)[0] for _ in range(n)])


# --------------------------------------------------------------------------------------------------
# Quaternions


def test_quaternion_to_matrix_agrees_with_geometry(rng):
    q = _random_quaternions(rng, 50)
    q_scaled = q * rng.uniform(0.2, 5.0, size=(50, 1))  # normalised inside, as the numpy version
    R = quaternion_xyzw_to_matrix(_t(q_scaled)).numpy()
    for i in range(50):
        np.testing.assert_allclose(R[i], geometry.quaternion_xyzw_to_matrix(q[i]), atol=1e-12)
    np.testing.assert_allclose(quaternion_xyzw_to_matrix(_t(-q)).numpy(), R, atol=1e-12)


def _rotations_covering_every_branch(rng: np.random.Generator) -> np.ndarray:
    """Random rotations plus near-half-turns about x, y and z (the x/y/z pivots) and the identity (w pivot)."""
    qs = list(_random_quaternions(rng, 40))
    for axis in np.eye(3):
        for angle in (math.pi - 1e-3, math.pi - 0.3, 2.9):
            qs.append(_axis_angle_q(axis + 0.05 * rng.normal(size=3), angle))
    qs.append(np.array([0.0, 0.0, 0.0, 1.0]))
    return np.stack([geometry.quaternion_xyzw_to_matrix(q) for q in qs])


def test_matrix_to_quaternion_agrees_with_geometry_on_every_branch(rng):
    R = _rotations_covering_every_branch(rng)
    q = matrix_to_quaternion_xyzw(_t(R)).numpy()
    for i in range(len(R)):
        np.testing.assert_allclose(q[i], geometry.matrix_to_quaternion_xyzw(R[i]), atol=1e-12)
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-14)


def test_quaternion_round_trips(rng):
    q = _random_quaternions(rng, 100)
    back = matrix_to_quaternion_xyzw(quaternion_xyzw_to_matrix(_t(q))).numpy()
    np.testing.assert_allclose(back, q, atol=1e-12)
    R = _rotations_covering_every_branch(rng)
    R_back = quaternion_xyzw_to_matrix(matrix_to_quaternion_xyzw(_t(R))).numpy()
    np.testing.assert_allclose(R_back, R, atol=1e-12)


def test_matrix_to_quaternion_batched_shape_and_float32(rng):
    R = _t(_rotations_covering_every_branch(rng)[:12]).reshape(3, 4, 3, 3)
    q = matrix_to_quaternion_xyzw(R)
    assert q.shape == (3, 4, 4)
    q32 = matrix_to_quaternion_xyzw(R.float())
    assert q32.dtype == torch.float32
    np.testing.assert_allclose(q32.numpy(), q.numpy(), atol=1e-6)


def test_matrix_to_quaternion_gradient_finite(rng):
    R = _t(_rotations_covering_every_branch(rng)).requires_grad_(True)
    matrix_to_quaternion_xyzw(R).sum().backward()
    assert torch.isfinite(R.grad).all()


def test_quaternion_product_matches_matrix_product(rng):
    q1, q2 = _t(_random_quaternions(rng, 20)), _t(_random_quaternions(rng, 20))
    lhs = quaternion_xyzw_to_matrix(quaternion_multiply_xyzw(q1, q2))
    rhs = quaternion_xyzw_to_matrix(q1) @ quaternion_xyzw_to_matrix(q2)
    np.testing.assert_allclose(lhs.numpy(), rhs.numpy(), atol=1e-12)


def test_geodesic_sign_and_norm_invariant_and_equals_rotation_angle(rng):
    q1, q2 = _random_quaternions(rng, 30), _random_quaternions(rng, 30)
    d = quaternion_geodesic(_t(q1), _t(q2)).numpy()
    for i in range(30):
        R = geometry.quaternion_xyzw_to_matrix(q1[i]) @ geometry.quaternion_xyzw_to_matrix(q2[i]).T
        assert d[i] == pytest.approx(geometry.rotation_angle(R), abs=1e-7)  # arccos is ill-conditioned near 0/pi
    np.testing.assert_allclose(quaternion_geodesic(_t(-q1), _t(q2)).numpy(), d, atol=1e-12)
    np.testing.assert_allclose(quaternion_geodesic(_t(3 * q1), _t(-0.5 * q2)).numpy(), d, atol=1e-12)
    # q and -q: the same rotation.
    np.testing.assert_allclose(quaternion_geodesic(_t(q1), _t(-q1)).numpy(), 0.0, atol=1e-12)
    np.testing.assert_allclose(quaternion_geodesic(_t(q1), _t(q1)).numpy(), 0.0, atol=1e-12)


def test_geodesic_known_angle():
    q = _t([_axis_angle_q([0, 0, 1], 0.3), _axis_angle_q([1, 2, 3], 2.5)])
    ident = _t([[0, 0, 0, 1.0], [0, 0, 0, 1.0]])
    np.testing.assert_allclose(quaternion_geodesic(q, ident).numpy(), [0.3, 2.5], atol=1e-12)


# --------------------------------------------------------------------------------------------------
# Targets and the calibration loss


def test_correction_targets_are_the_inverse(rng):
    H = _random_H(rng, 8)
    t, q = correction_targets(_t(H))
    assert t.shape == (8, 3) and q.shape == (8, 4)
    for i in range(8):
        C = geometry.make_transform(geometry.quaternion_xyzw_to_matrix(q[i].numpy()), t[i].numpy())
        np.testing.assert_allclose(C, geometry.invert_transform(H[i]), atol=1e-12)
        np.testing.assert_allclose(C @ H[i], np.eye(4), atol=1e-12)
    assert torch.all(q[:, 3] >= 0)


def test_calibration_loss_zero_at_target_with_finite_gradient(rng):
    t, q = correction_targets(_t(_random_H(rng, 5)))
    pred_t, pred_q = t.clone().requires_grad_(True), q.clone().requires_grad_(True)
    loss = calibration_loss(pred_t, pred_q, t, q)
    assert loss.item() == pytest.approx(0.0, abs=1e-12)
    loss.backward()
    assert torch.isfinite(pred_t.grad).all() and torch.isfinite(pred_q.grad).all()
    # the sign of the quaternion does not matter
    assert calibration_loss(t, -q, t, q).item() == pytest.approx(0.0, abs=1e-12)


def test_calibration_loss_hand_value():
    target_t = _t([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]])
    target_q = _t([[0, 0, 0, 1.0], _axis_angle_q([1, 0, 0], 0.2)])
    # sample 0: translation errors (0.5, 2, 0) -> SmoothL1 0.5*0.5^2 + (2 - 0.5) + 0 = 1.625; rotation 0.3 about z
    # sample 1: translation error (0, 0, -1) -> 0.5 (the quadratic/linear joint); rotation error 0
    pred_t = target_t + _t([[0.5, 2.0, 0.0], [0.0, 0.0, -1.0]])
    pred_q = torch.stack([_t(_axis_angle_q([0, 0, 1], 0.3)), target_q[1]])
    l_t = (1.625 + 0.5) / 2
    l_r = (0.3 + 0.0) / 2
    got = calibration_loss(pred_t, pred_q, target_t, target_q)
    assert got.item() == pytest.approx(2.0 * l_t + 1.0 * l_r, abs=1e-12)
    got = calibration_loss(pred_t, pred_q, target_t, target_q, weight_translation=0.5, weight_rotation=3.0)
    assert got.item() == pytest.approx(0.5 * l_t + 3.0 * l_r, abs=1e-12)


# --------------------------------------------------------------------------------------------------
# Cloud distance loss


def _ragged_clouds(rng: np.random.Generator, counts: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
    points = rng.uniform(-20, 20, size=(sum(counts), 3))
    batch_index = np.repeat(np.arange(len(counts)), counts)
    order = rng.permutation(len(points))  # interleave the samples: the loss must not assume contiguity
    return _t(points[order]), torch.tensor(batch_index[order])


def test_cloud_distance_zero_for_exact_prediction(rng):
    H = _t(_random_H(rng, 3))
    points, batch_index = _ragged_clouds(rng, [50, 7, 120])
    t, q = correction_targets(H)
    pred_t, pred_q = t.clone().requires_grad_(True), q.clone().requires_grad_(True)
    loss = cloud_distance_loss(pred_t, pred_q, H, points, batch_index)
    assert loss.item() == pytest.approx(0.0, abs=1e-12)
    loss.backward()
    assert torch.isfinite(pred_t.grad).all() and torch.isfinite(pred_q.grad).all()


def test_cloud_distance_pure_translation_error(rng):
    H = _t(_random_H(rng, 2))
    points, batch_index = _ragged_clouds(rng, [30, 11])
    t, q = correction_targets(H)
    delta = _t([[0.3, -0.4, 0.0], [0.0, 0.0, 2.0]])
    # C_pred = Trans(delta) @ H^-1, so C_pred @ H @ p - p = delta for every point: distances 0.5 and 2.0
    loss = cloud_distance_loss(t + delta, q, H, points, batch_index)
    assert loss.item() == pytest.approx((0.5 + 2.0) / 2, abs=1e-12)


def test_cloud_distance_pure_rotation_error_hand_value():
    # H = I; the prediction rotates by 90 degrees about z: p = (x, y, z) moves by sqrt(2) * sqrt(x^2 + y^2).
    H = torch.eye(4, dtype=F64)[None]
    points = _t([[3.0, 4.0, 7.0], [0.0, 0.0, 5.0], [1.0, 0.0, -2.0]])
    batch_index = torch.zeros(3, dtype=torch.long)
    pred_q = _t([_axis_angle_q([0, 0, 1], math.pi / 2)])
    expected = (math.sqrt(2) * 5.0 + 0.0 + math.sqrt(2) * 1.0) / 3
    loss = cloud_distance_loss(torch.zeros(1, 3, dtype=F64), pred_q, H, points, batch_index)
    assert loss.item() == pytest.approx(expected, abs=1e-12)


def test_cloud_distance_ragged_equals_per_sample(rng):
    counts = [40, 3, 17, 90]
    H = _t(_random_H(rng, 4))
    points, batch_index = _ragged_clouds(rng, counts)
    pred_t = _t(rng.normal(scale=0.3, size=(4, 3)))
    pred_q = _t(_random_quaternions(rng, 4))
    batched = cloud_distance_loss(pred_t, pred_q, H, points, batch_index)
    singles = []
    for b in range(4):
        sel = batch_index == b
        p = points[sel]
        singles.append(cloud_distance_loss(pred_t[b : b + 1], pred_q[b : b + 1], H[b : b + 1], p, batch_index[sel] * 0))
        # and the definition, in numpy
        C = geometry.make_transform(geometry.quaternion_xyzw_to_matrix(pred_q[b].numpy()), pred_t[b].numpy())
        moved = geometry.transform_points(C @ H[b].numpy(), p.numpy())
        assert singles[-1].item() == pytest.approx(np.linalg.norm(moved - p.numpy(), axis=1).mean(), abs=1e-12)
    assert batched.item() == pytest.approx(torch.stack(singles).mean().item(), abs=1e-12)


def test_cloud_distance_sample_without_points_is_left_out(rng):
    H = _t(_random_H(rng, 3))
    points, batch_index = _ragged_clouds(rng, [10, 0, 20])
    t, q = correction_targets(H)
    delta = _t([[1.0, 0, 0], [5.0, 0, 0], [0, 3.0, 0]])
    assert cloud_distance_loss(t + delta, q, H, points, batch_index).item() == pytest.approx(2.0, abs=1e-12)


def test_cloud_distance_float32_large_coordinates(rng):
    H = _t(_random_H(rng, 2))
    points, batch_index = _ragged_clouds(rng, [200, 200])
    points = points * 5.0  # up to 100 m
    t, q = correction_targets(H)
    loss32 = cloud_distance_loss(t.float(), q.float(), H.float(), points.float(), batch_index)
    assert loss32.dtype == torch.float32
    assert abs(loss32.item()) < 1e-4  # no catastrophic cancellation of p against M @ p


def test_total_loss_combines_like_lccnet(rng):
    H = _t(_random_H(rng, 3))
    points, batch_index = _ragged_clouds(rng, [20, 30, 40])
    pred_t = _t(rng.normal(scale=0.3, size=(3, 3)))
    pred_q = _t(_random_quaternions(rng, 3))
    parts = total_loss(pred_t, pred_q, H, points, batch_index)
    target_t, target_q = correction_targets(H)
    cal = calibration_loss(pred_t, pred_q, target_t, target_q)
    pc = cloud_distance_loss(pred_t, pred_q, H, points, batch_index)
    assert parts["calibration"].item() == pytest.approx(cal.item(), abs=1e-12)
    assert parts["cloud_distance"].item() == pytest.approx(pc.item(), abs=1e-12)
    assert parts["calibration"].item() == pytest.approx(
        2.0 * parts["translation"].item() + 1.0 * parts["rotation"].item(), abs=1e-12
    )
    assert parts["total"].item() == pytest.approx(0.5 * cal.item() + 0.5 * pc.item(), abs=1e-12)
    other = total_loss(pred_t, pred_q, H, points, batch_index, 1.0, 4.0, 0.25)
    assert other["total"].item() == pytest.approx(
        0.75 * (parts["translation"].item() + 4.0 * parts["rotation"].item()) + 0.25 * pc.item(), abs=1e-12
    )


def test_the_range_loss_is_l1_offsets_and_every_term_in_units_of_the_range(rng):
    H = _t(_random_H(rng, 3))
    points, batch_index = _ragged_clouds(rng, [20, 30, 40])
    target_t, target_q = correction_targets(H)
    error = _t(np.array([[0.02, 0.0, -0.01], [0.0, 0.0, 0.0], [-0.03, 0.01, 0.0]]))
    pred_q = _t(_random_quaternions(rng, 3))
    plain = total_loss(target_t + error, pred_q, H, points, batch_index)
    scaled = total_loss(target_t + error, pred_q, H, points, batch_index, range_scale=(0.2, np.deg2rad(2.0)))
    assert scaled["translation"].item() == pytest.approx((0.03 + 0.0 + 0.04) / 3 / 0.2, abs=1e-12)  # L1, not SmoothL1
    assert plain["translation"].item() < scaled["translation"].item() * 0.2 / 10  # SmoothL1 of cm errors is tiny
    assert scaled["rotation"].item() == pytest.approx(plain["rotation"].item() / np.deg2rad(2.0), rel=1e-12)
    assert scaled["cloud_distance"].item() == pytest.approx(plain["cloud_distance"].item() / 0.2, rel=1e-12)
    assert scaled["total"].item() == pytest.approx(
        0.5 * (2.0 * scaled["translation"].item() + scaled["rotation"].item()) + 0.5 * scaled["cloud_distance"].item(),
        rel=1e-12)
    phase = total_loss(target_t + error, pred_q, H, points, batch_index, range_scale=(0.2, 0.0))  # offsets only
    assert phase["rotation"].item() == pytest.approx(plain["rotation"].item(), rel=1e-12)
    with pytest.raises(ValueError, match="range_scale: the range's translation must be positive, got 0.0"):
        total_loss(target_t, pred_q, H, points, batch_index, range_scale=(0.0, 0.1))


# --------------------------------------------------------------------------------------------------
# Supervised contrastive loss

# Four unit 2-D features (3-4-5 triangles, so every dot product is exact in decimal):
#   f0 = (1, 0), f1 = (0.6, 0.8), f2 = (0, 1), f3 = (-0.8, 0.6)
# Gram: f0.f1 = 0.6, f0.f2 = 0, f0.f3 = -0.8, f1.f2 = 0.8, f1.f3 = 0, f2.f3 = 0.6.
HAND_FEATURES = [[1.0, 0.0], [0.6, 0.8], [0.0, 1.0], [-0.8, 0.6]]


def _hand_terms(tau: float) -> tuple[float, float, float, float]:
    """Per-anchor loss -log( exp(s_ip) / sum_{a != i} exp(s_ia) ) for labels [0, 0, 1, 1], s = dot / tau.

    Each anchor has exactly one positive: 0<->1 (dot 0.6) and 2<->3 (dot 0.6)."""
    e = np.exp
    l0 = -(0.6 / tau - np.log(e(0.6 / tau) + e(0.0 / tau) + e(-0.8 / tau)))  # a in {1, 2, 3}
    l1 = -(0.6 / tau - np.log(e(0.6 / tau) + e(0.8 / tau) + e(0.0 / tau)))  # a in {0, 2, 3}
    l2 = -(0.6 / tau - np.log(e(0.0 / tau) + e(0.8 / tau) + e(0.6 / tau)))  # a in {0, 1, 3}; positive 3
    l3 = -(0.6 / tau - np.log(e(-0.8 / tau) + e(0.0 / tau) + e(0.6 / tau)))  # a in {0, 1, 2}; positive 2
    return l0, l1, l2, l3


def test_scl_hand_computed_example():
    # tau = 0.5: s01 = s23 = 1.2, s12 = 1.6, s02 = s13 = 0, s03 = -1.6
    #   l0 = l3 = -1.2 + log(e^1.2 + 1 + e^-1.6) = 0.3089573461...
    #   l1 = l2 = -1.2 + log(e^1.2 + e^1.6 + 1) = 1.0271230572...
    #   loss = (l0 + l1 + l2 + l3) / 4 = 0.6680402017136013
    l0, l1, l2, l3 = _hand_terms(0.5)
    expected = (l0 + l1 + l2 + l3) / 4
    assert expected == pytest.approx(0.6680402017136013, abs=1e-15)
    got = scl(_t(HAND_FEATURES), torch.tensor([0, 0, 1, 1]), temperature=0.5, base_temperature=0.5)
    assert got.item() == pytest.approx(expected, abs=1e-12)
    # temperature / base_temperature scales the loss
    got = scl(_t(HAND_FEATURES), torch.tensor([0, 0, 1, 1]), temperature=0.5, base_temperature=0.07)
    assert got.item() == pytest.approx(expected * 0.5 / 0.07, abs=1e-12)


def test_scl_hand_example_with_anchors_without_positive():
    # labels [0, 0, 1, 2]: anchors 0 and 1 are as above (their denominators are unchanged: all non-self samples);
    # anchors 2 and 3 have no positive, contribute 0 and still count in the mean over 4 anchors.
    l0, l1, _, _ = _hand_terms(0.5)
    got = scl(_t(HAND_FEATURES), torch.tensor([0, 0, 1, 2]), temperature=0.5, base_temperature=0.5)
    assert got.item() == pytest.approx((l0 + l1 + 0.0 + 0.0) / 4, abs=1e-12)


def test_scl_default_temperature_hand_value():
    # tau = base = 0.07 (defaults): the factor is 1; same hand terms, numbers are large (s up to 11.4)
    l0, l1, l2, l3 = _hand_terms(0.07)
    got = scl(_t(HAND_FEATURES), torch.tensor([0, 0, 1, 1]))
    assert got.item() == pytest.approx((l0 + l1 + l2 + l3) / 4, abs=1e-12)


def test_scl_two_positives_per_anchor():
    # labels [0, 0, 0, 1] at tau = 1: anchor 0 has positives 1, 2 -> mean of the two log-probs, etc.
    e, log = np.exp, np.log
    d0 = e(0.6) + e(0.0) + e(-0.8)
    d1 = e(0.6) + e(0.8) + e(0.0)
    d2 = e(0.0) + e(0.8) + e(0.6)
    l0 = -((0.6 - log(d0)) + (0.0 - log(d0))) / 2
    l1 = -((0.6 - log(d1)) + (0.8 - log(d1))) / 2
    l2 = -((0.0 - log(d2)) + (0.8 - log(d2))) / 2
    got = scl(_t(HAND_FEATURES), torch.tensor([0, 0, 0, 1]), temperature=1.0, base_temperature=1.0)
    assert got.item() == pytest.approx((l0 + l1 + l2 + 0.0) / 4, abs=1e-12)


def _unit(x: torch.Tensor) -> torch.Tensor:
    return x / x.norm(dim=1, keepdim=True)


def test_scl_permutation_invariant():
    g = torch.Generator().manual_seed(0)
    features = _unit(torch.randn(24, 16, generator=g, dtype=F64))
    labels = torch.randint(0, 5, (24,), generator=g)
    perm = torch.randperm(24, generator=g)
    a = scl(features, labels)
    b = scl(features[perm], labels[perm])
    assert a.item() == pytest.approx(b.item(), abs=1e-12)
    # relabelling the classes changes nothing either
    assert scl(features, labels * 7 + 3).item() == pytest.approx(a.item(), abs=1e-12)


def test_scl_all_distinct_labels_is_zero():
    g = torch.Generator().manual_seed(1)
    features = _unit(torch.randn(10, 8, generator=g, dtype=F64)).requires_grad_(True)
    loss = scl(features, torch.arange(10))
    assert loss.item() == 0.0
    loss.backward()
    assert torch.isfinite(features.grad).all()


def test_scl_clustered_features_lower_than_random():
    g = torch.Generator().manual_seed(2)
    labels = torch.arange(4).repeat_interleave(6)  # 4 classes x 6 samples
    centres = _unit(torch.randn(4, 32, generator=g, dtype=F64))
    clustered = _unit(centres[labels] + 0.01 * torch.randn(24, 32, generator=g, dtype=F64))
    random = _unit(torch.randn(24, 32, generator=g, dtype=F64))
    assert scl(clustered, labels).item() < scl(random, labels).item()


def test_scl_gradient_finite_with_anchor_without_positive():
    g = torch.Generator().manual_seed(3)
    features = _unit(torch.randn(5, 4, generator=g)).requires_grad_(True)
    loss = scl(features, torch.tensor([0, 0, 1, 1, 2]))  # anchor 4 has no positive
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(features.grad).all()
    assert features.grad.abs().sum() > 0


def test_scl_stable_at_tiny_temperature_float32():
    g = torch.Generator().manual_seed(4)
    features = _unit(torch.randn(12, 8, generator=g, dtype=F64))
    labels = torch.tensor([0, 1, 2] * 4)
    ref = scl(features, labels, temperature=1e-3, base_temperature=1e-3)
    got = scl(features.float(), labels, temperature=1e-3, base_temperature=1e-3)  # logits up to 1000
    assert torch.isfinite(got)
    assert got.item() == pytest.approx(ref.item(), rel=1e-4)
    f32 = features.float().requires_grad_(True)
    scl(f32, labels, temperature=1e-3, base_temperature=1e-3).backward()
    assert torch.isfinite(f32.grad).all()


def test_scl_gradcheck():
    g = torch.Generator().manual_seed(5)
    features = _unit(torch.randn(7, 3, generator=g, dtype=F64)).requires_grad_(True)
    labels = torch.tensor([0, 0, 1, 1, 1, 2, 3])
    assert torch.autograd.gradcheck(lambda f: scl(f, labels, temperature=0.5), (features,))


def test_cloud_distance_gradcheck(rng):
    H = _t(_random_H(rng, 2))
    points, batch_index = _ragged_clouds(rng, [5, 4])
    pred_t = _t(rng.normal(scale=0.3, size=(2, 3))).requires_grad_(True)
    pred_q = _t(_random_quaternions(rng, 2)).requires_grad_(True)
    assert torch.autograd.gradcheck(
        lambda t, q: cloud_distance_loss(t, q, H, points, batch_index), (pred_t, pred_q)
    )


def test_scl_rejects_bad_shapes():
    with pytest.raises(ValueError):
        scl(torch.ones(1, 3), torch.zeros(1, dtype=torch.long))
    with pytest.raises(ValueError):
        scl(torch.ones(4, 3), torch.zeros(3, dtype=torch.long))
    with pytest.raises(ValueError):
        scl(torch.ones(4), torch.zeros(4, dtype=torch.long))
