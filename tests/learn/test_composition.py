"""Tests for pipeline.learn.composition: the b^3 batch composition of the paper's Table 1."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.core import geometry
from pipeline.learn.composition import (
    compose,
    compose_perturbations,
    euler_xyz_to_matrix,
    expand_per_pair,
    sample_rotations,
    sample_translations,
)
from pipeline.learn.losses import scl

F64 = torch.float64


def test_table1_b2_literal():
    # Table 1 written out for b = 2 (1-based, as in the paper): Image, PC, RO, TR | RO label, TR label
    table = [
        ("I1", "P1", "R1", "T1", 1, 1),
        ("I1", "P1", "R1", "T2", 1, 2),
        ("I1", "P1", "R2", "T1", 2, 1),  # row b + 1
        ("I1", "P1", "R2", "T2", 2, 2),
        ("I2", "P2", "R1", "T1", 1, 1),  # row b*b + 1
        ("I2", "P2", "R1", "T2", 1, 2),
        ("I2", "P2", "R2", "T1", 2, 1),
        ("I2", "P2", "R2", "T2", 2, 2),  # row b*b*b
    ]
    c = compose(2)
    assert c.size == 8
    got = [
        (f"I{p + 1}", f"P{p + 1}", f"R{r + 1}", f"T{t + 1}", rl + 1, tl + 1)
        for p, r, t, rl, tl in zip(
            c.pair.tolist(), c.rotation.tolist(), c.translation.tolist(),
            c.rotation_labels.tolist(), c.translation_labels.tolist(),
        )
    ]
    assert got == table
    for name in ("pair", "rotation", "translation"):
        assert getattr(c, name).dtype == torch.int64 and getattr(c, name).shape == (8,)


@pytest.mark.parametrize("b", [1, 2, 3, 4, 5])
def test_table1_named_rows(b):
    c = compose(b)

    def row(n: int) -> tuple[int, int, int]:  # 1-based row
        return c.pair[n - 1].item(), c.rotation[n - 1].item(), c.translation[n - 1].item()

    assert row(1) == (0, 0, 0)  # I_1 P_1 R_1 T_1
    if b > 1:
        assert row(2) == (0, 0, 1)  # I_1 P_1 R_1 T_2
        assert row(b + 1) == (0, 1, 0)  # I_1 P_1 R_2 T_1
        assert row(b * b + 1) == (1, 0, 0)  # I_2 P_2 R_1 T_1
    assert row(b**3) == (b - 1, b - 1, b - 1)  # I_b P_b R_b T_b
    n = torch.arange(b**3)
    assert torch.equal(c.pair * b * b + c.rotation * b + c.translation, n)


def test_b3_counts_and_pairing():
    b = 3
    c = compose(b)
    assert c.size == 27
    for idx in (c.rotation_labels, c.translation_labels, c.pair):
        assert torch.equal(torch.bincount(idx, minlength=b), torch.full((b,), b * b))
    triples = set(zip(c.pair.tolist(), c.rotation.tolist(), c.translation.tolist()))
    assert len(triples) == b**3  # every combination exactly once
    # each pair sees every (rotation, translation) once
    for i in range(b):
        sel = c.pair == i
        assert len(set(zip(c.rotation[sel].tolist(), c.translation[sel].tolist()))) == b * b
    # image i always travels with cloud i
    images = torch.tensor([10, 11, 12])
    clouds = torch.tensor([20, 21, 22])
    assert torch.equal(expand_per_pair(images, c) - 10, expand_per_pair(clouds, c) - 20)
    # labels: same label iff same sampled parameters
    same_r = c.rotation_labels[:, None] == c.rotation_labels[None, :]
    assert torch.equal(same_r, c.rotation[:, None] == c.rotation[None, :])


def test_compose_perturbations_matches_geometry():
    rng = np.random.default_rng(7)
    b = 3
    angles = rng.uniform(-0.35, 0.35, size=(b, 3))
    offsets = rng.uniform(-1.5, 1.5, size=(b, 3))
    R_np = np.stack([geometry.euler_xyz_to_matrix(*a) for a in angles])
    R = euler_xyz_to_matrix(torch.tensor(angles, dtype=F64))
    np.testing.assert_allclose(R.numpy(), R_np, atol=1e-12, rtol=0)
    H = compose_perturbations(R, torch.tensor(offsets, dtype=F64))
    assert H.shape == (b**3, 4, 4) and H.dtype == F64
    c = compose(b)
    for n in range(b**3):
        j, k = c.rotation[n].item(), c.translation[n].item()
        expected = geometry.make_transform(R_np[j], offsets[k])
        np.testing.assert_allclose(H[n].numpy(), expected, atol=1e-12, rtol=0)
        trans = geometry.make_transform(np.eye(3), offsets[k])
        rot = geometry.make_transform(R_np[j], np.zeros(3))
        np.testing.assert_allclose(H[n].numpy(), trans @ rot, atol=1e-12, rtol=0)  # H = Trans(T_k) @ R_j
    # the diagonal (i, i, i) rows are the original 4-tuples' perturbations
    for i in range(b):
        n = i * b * b + i * b + i
        np.testing.assert_allclose(H[n].numpy(), geometry.make_transform(R_np[i], offsets[i]), atol=1e-12)


def test_euler_matches_geometry_on_random_angles():
    rng = np.random.default_rng(3)
    angles = rng.uniform(-math.pi, math.pi, size=(50, 3))
    R = euler_xyz_to_matrix(torch.tensor(angles, dtype=F64)).numpy()
    for i in range(50):
        np.testing.assert_allclose(R[i], geometry.euler_xyz_to_matrix(*angles[i]), atol=1e-12, rtol=0)


def test_sample_rotations_and_translations():
    max_r, max_t = math.radians(20.0), 1.5
    g = torch.Generator().manual_seed(5)
    R = sample_rotations(64, max_r, g, dtype=F64)
    t = sample_translations(64, max_t, g, dtype=F64)
    assert R.shape == (64, 3, 3) and t.shape == (64, 3) and R.dtype == t.dtype == F64
    np.testing.assert_allclose((R @ R.transpose(1, 2)).numpy(), np.broadcast_to(np.eye(3), (64, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(torch.linalg.det(R).numpy(), 1.0, atol=1e-12)
    angles = np.stack([geometry.matrix_to_euler_xyz(r) for r in R.numpy()])
    assert np.all(np.abs(angles) <= max_r + 1e-12)
    assert np.all(np.abs(angles) > 0)  # not degenerate
    for i in range(64):
        np.testing.assert_allclose(R[i].numpy(), geometry.euler_xyz_to_matrix(*angles[i]), atol=1e-12)
    assert torch.all(t.abs() <= max_t)
    # every axis is used across the whole range (uniform per axis)
    assert angles.min(axis=0).max() < -0.5 * max_r and angles.max(axis=0).min() > 0.5 * max_r
    assert t.min(dim=0).values.max() < -0.5 * max_t and t.max(dim=0).values.min() > 0.5 * max_t
    # reproducible with the same seed
    g2 = torch.Generator().manual_seed(5)
    assert torch.equal(sample_rotations(64, max_r, g2, dtype=F64), R)
    assert torch.equal(sample_translations(64, max_t, g2, dtype=F64), t)
    # default dtype
    assert sample_rotations(2, max_r).dtype == torch.get_default_dtype()


def test_sample_translations_leaves_the_unlisted_axes_at_zero_and_the_others_as_drawn():
    full = sample_translations(32, 1.5, torch.Generator().manual_seed(9), dtype=F64)
    xz = sample_translations(32, 1.5, torch.Generator().manual_seed(9), axes=("x", "z"), dtype=F64)
    assert torch.all(xz[:, 1] == 0)
    assert torch.equal(xz[:, [0, 2]], full[:, [0, 2]])
    with pytest.raises(ValueError, match="unknown axes"):
        sample_translations(2, 1.0, axes=("up",))


def test_expand_per_pair_shapes_and_gradient():
    b = 3
    c = compose(b)
    features = torch.randn(b, 5, 2, 2, requires_grad=True)
    expanded = expand_per_pair(features, c)
    assert expanded.shape == (b**3, 5, 2, 2)
    for n in range(b**3):
        assert torch.equal(expanded[n], features[c.pair[n]])
    expanded.sum().backward()
    assert torch.equal(features.grad, torch.full_like(features, float(b * b)))  # each image reused b^2 times


def test_mismatched_b_raises():
    c = compose(2)
    with pytest.raises(ValueError, match="tensor has 3 entries along dim 0 but the composition has 2 pairs"):
        expand_per_pair(torch.zeros(3, 4), c)
    with pytest.raises(ValueError, match="rotations has 3 entries along dim 0 but the composition has 2 rotations"):
        compose_perturbations(torch.eye(3).repeat(3, 1, 1), torch.zeros(2, 3), c)
    with pytest.raises(ValueError, match="translations has 3 entries along dim 0 but the composition has 2 pairs"):
        compose_perturbations(torch.eye(3).repeat(2, 1, 1), torch.zeros(3, 3), c)
    with pytest.raises(ValueError, match="b must be a positive integer, got 0"):
        compose(0)
    with pytest.raises(ValueError, match="rotations must be a positive integer, got 0"):
        compose(2, rotations=0)
    with pytest.raises(ValueError, match="groups must be a positive integer, got 0"):
        compose(2, groups=0)


def test_groups_stack_independent_compositions_with_global_labels():
    b, r, g = 2, 2, 3
    c = compose(b, rotations=r, groups=g)
    one = compose(b, rotations=r)
    assert c.size == g * b * r * b == 24 and c.pairs == 6 and c.rotation_count == 6
    block = one.size
    for q in range(g):
        rows = slice(q * block, (q + 1) * block)
        assert torch.equal(c.pair[rows], one.pair + q * b)
        assert torch.equal(c.rotation_labels[rows], one.rotation_labels + q * r)
        assert torch.equal(c.translation_labels[rows], one.translation_labels + q * b)
    # no label is shared across groups
    group_of = torch.arange(c.size) // block
    for labels in (c.rotation_labels, c.translation_labels):
        same = labels[:, None] == labels[None, :]
        assert not (same & (group_of[:, None] != group_of[None, :])).any()
    # perturbations: sample n gets rotation c.rotation[n] and translation c.translation[n] of the stacked draws
    R = torch.stack([torch.eye(3, dtype=torch.float64) * (k + 1) for k in range(g * r)])
    T = torch.arange(g * b * 3, dtype=torch.float64).reshape(g * b, 3)
    H = compose_perturbations(R, T, c)
    for n in range(c.size):
        assert torch.equal(H[n, :3, :3], R[c.rotation[n]]) and torch.equal(H[n, :3, 3], T[c.translation[n]])
    assert expand_per_pair(torch.arange(g * b), c).tolist() == c.pair.tolist()


def test_one_rotation_composes_every_pair_with_every_translation():
    # an offsets pretraining phase: b pairs x 1 rotation x b translations, n = i * b + k
    c = compose(3, rotations=1)
    assert c.size == 9 and c.rotations == 1
    assert c.pair.tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert c.rotation.tolist() == [0] * 9
    assert c.translation.tolist() == [0, 1, 2] * 3
    T = torch.tensor([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.3]], dtype=F64)
    H = compose_perturbations(torch.eye(3, dtype=F64)[None], T)  # the default composition: compose(3, rotations=1)
    assert H.shape == (9, 4, 4)
    assert torch.equal(H[:, :3, :3], torch.eye(3, dtype=F64).expand(9, 3, 3))
    assert torch.equal(H[:, :3, 3], T[c.translation])
    features = torch.randn(3, 2, requires_grad=True)
    expand_per_pair(features, c).sum().backward()
    assert torch.equal(features.grad, torch.full_like(features, 3.0))  # each image reused b times


def test_rotation_count_sets_the_row_order():
    c = compose(2, rotations=3)  # n = i * 3 * 2 + j * 2 + k
    assert c.size == 12
    assert torch.equal(c.pair * 6 + c.rotation * 2 + c.translation, torch.arange(12))
    assert torch.equal(torch.bincount(c.rotation), torch.full((3,), 4))


def test_composed_labels_drive_scl():
    # features that encode only the rotation index are perfectly clustered for the rotation labels (low loss)
    # and carry no translation information (high loss for the translation labels).
    b = 3
    c = compose(b)
    centres = torch.eye(b, 4, dtype=F64)
    features = centres[c.rotation]
    loss_r = scl(features, c.rotation_labels, temperature=0.1, base_temperature=0.1)
    loss_t = scl(features, c.translation_labels, temperature=0.1, base_temperature=0.1)
    assert loss_r.item() < loss_t.item()
    # each anchor has b^2 - 1 rotation positives
    pos = (c.rotation_labels[:, None] == c.rotation_labels[None, :]).sum(1) - 1
    assert torch.all(pos == b * b - 1)
