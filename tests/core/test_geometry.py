"""``pipeline.core.geometry.keep_axes``: restricting a correction to some of its six axes."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.geometry import euler_xyz_to_matrix, keep_axes, make_transform, matrix_to_euler_xyz, transform_error

ANGLES = np.array([0.03, -0.05, 0.07])
OFFSETS = np.array([0.2, -0.1, 0.4])
T = make_transform(euler_xyz_to_matrix(*ANGLES), OFFSETS)


def test_keeping_every_axis_changes_nothing_and_keeping_none_gives_the_identity():
    np.testing.assert_array_equal(keep_axes(T, [True] * 6), T)
    np.testing.assert_array_equal(keep_axes(T, [False] * 6), np.eye(4))


def test_dropped_axes_read_zero_and_kept_ones_keep_their_value():
    kept = keep_axes(T, [True, False, True, False, True, False])
    reading = transform_error(kept)
    np.testing.assert_allclose(reading["translation_m"], [0.2, 0.0, 0.4], atol=1e-15)
    np.testing.assert_allclose(reading["rpy_rad"], [0.0, -0.05, 0.0], atol=1e-15)
    np.testing.assert_allclose(matrix_to_euler_xyz(keep_axes(T, [False] * 5 + [True])[:3, :3]), [0, 0, 0.07],
                               atol=1e-15)


def test_a_batch_is_restricted_transform_by_transform():
    batch = np.stack([T, np.linalg.inv(T), np.eye(4)])
    mask = [False, True, False, True, False, True]
    out = keep_axes(batch, mask)
    assert out.shape == (3, 4, 4)
    for single, restricted in zip(batch, out):
        np.testing.assert_array_equal(restricted, keep_axes(single, mask))
    assert keep_axes(np.zeros((0, 4, 4)), mask).shape == (0, 4, 4)


def test_a_mask_that_is_not_six_booleans_is_refused():
    with pytest.raises(ValueError, match=r"keep must be 6 booleans \(x, y, z, roll, pitch, yaw\), got shape \(3,\)"):
        keep_axes(T, [True, True, True])
