"""Student's t tail and the threshold of equal false-pass rate (pipeline.core.t_test), against exact values."""

from __future__ import annotations

import math

import pytest

from pipeline.core.t_test import t_tail, t_threshold


@pytest.mark.parametrize(("t", "dof", "tail"), [
    (2.353363, 3, 0.05), (3.182446, 3, 0.025), (6.313752, 1, 0.05), (2.919986, 2, 0.05), (2.015048, 5, 0.05),
    (1.812461, 10, 0.05), (2.048407, 28, 0.025),
])
def test_the_tail_matches_the_t_table(t, dof, tail):
    assert t_tail(t, dof) == pytest.approx(tail, abs=2e-7)


def test_the_tail_is_half_at_zero_and_tends_to_the_normal():
    assert t_tail(0.0, 1) == pytest.approx(0.5) and t_tail(0.0, 6) == pytest.approx(0.5)
    assert t_tail(3.0, 10_000) == pytest.approx(0.5 * math.erfc(3.0 / math.sqrt(2.0)), rel=5e-3)
    with pytest.raises(ValueError, match="dof must be at least 1"):
        t_tail(1.0, 0)


def test_the_threshold_keeps_the_normal_tail_of_min_t():
    p = 0.5 * math.erfc(3.0 / math.sqrt(2.0))
    # one degree of freedom is Cauchy: P(T > t) = 1/2 - atan(t) / pi
    assert t_threshold(3.0, 2) == pytest.approx(math.tan(math.pi * (0.5 - p)), rel=1e-9)
    for units in (3, 4, 6, 12, 50):
        assert t_tail(t_threshold(3.0, units), units - 1) == pytest.approx(p, rel=1e-9)
    assert t_threshold(3.0, 4) == pytest.approx(9.219, abs=1e-3)
    assert 3.0 < t_threshold(3.0, 1000) < 3.01 and t_threshold(3.0, 1) == math.inf
