"""The threshold a paired t-statistic must reach for the same false-pass rate whatever the number of units.

``calibrate.min_score_t`` is read as a one-sided tail probability of the normal distribution: ``p = P(Z > min_t)``
(3: 0.135 %). A paired t over ``n`` units has Student's t distribution with ``n - 1`` degrees of freedom when there
is no gain, whose tails are much heavier at small ``n``: t >= 3 happens by chance one time in 34 with 4 units (3
degrees of freedom) and one time in ten with 2 units. :func:`t_threshold` is the t with the same tail probability ``p``
at ``n - 1`` degrees of freedom, so that 4 image strips of one view need t >= 9.0 and 12 views t >= 3.9 where 3 was
asked for; it approaches ``min_t`` as ``n`` grows.

The t distribution's two-sided probability ``A(t | v) = P(|T| < t)`` for integer ``v`` is Abramowitz & Stegun 26.7.3
and 26.7.4 (a finite series in ``theta = atan(t / sqrt(v))``); the threshold is found by bisection.
"""

from __future__ import annotations

import math

__all__ = ["t_tail", "t_threshold"]


def t_tail(t: float, dof: int) -> float:
    """``P(T > t)`` for Student's t with ``dof`` (>= 1) degrees of freedom, ``t >= 0``."""
    if dof < 1:
        raise ValueError(f"t_tail: dof must be at least 1, got {dof}")
    theta = math.atan(t / math.sqrt(dof))
    c, s = math.cos(theta), math.sin(theta)
    if dof % 2:  # odd: (2 / pi) (theta + sin cos (1 + 2/3 cos^2 + 2*4/(3*5) cos^4 + ...)), up to cos^(dof - 2)
        term, total = c, c if dof > 1 else 0.0
        for k in range(1, (dof - 1) // 2):
            term *= c * c * (2 * k) / (2 * k + 1)
            total += term
        inside = 2.0 / math.pi * (theta + s * total)
    else:  # even: sin (1 + 1/2 cos^2 + 1*3/(2*4) cos^4 + ...), up to cos^(dof - 2)
        term, total = 1.0, 1.0
        for k in range(1, dof // 2):
            term *= c * c * (2 * k - 1) / (2 * k)
            total += term
        inside = s * total
    return max(0.0, (1.0 - inside) / 2.0)


def t_threshold(min_t: float, units: int) -> float:
    """The paired t over ``units`` (>= 2) that a gain must reach: the t with ``units - 1`` degrees of freedom whose
    one-sided tail equals the normal's beyond ``min_t`` (the module docstring)."""
    if units < 2:
        return math.inf
    p = 0.5 * math.erfc(min_t / math.sqrt(2.0))
    low, high = 0.0, max(1.0, min_t)
    while t_tail(high, units - 1) > p:
        high *= 2.0
    for _ in range(200):
        middle = (low + high) / 2.0
        low, high = (middle, high) if t_tail(middle, units - 1) > p else (low, middle)
    return high
