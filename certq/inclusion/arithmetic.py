"""Interval rules of arithmetic: + - * /, negation, squares, |x|, min and max.

These rules use IEEE operations only (no library function), each rounded outward by one ulp
where it is inexact, so their C twins in certq/native/interval.c agree with them bit for bit.
Where the float operation may be NaN though no operand is (inf - inf, 0 * inf, inf / inf) they
mark ``undefined``; fmin and fmax, whose C versions drop a NaN operand, cover the other one.
"""

from __future__ import annotations

import numpy as np

from certq.inclusion.interval import (INF, MAX, Array, Flags, Pair, broadcast, down,
                                      holds_zero, infinite, up)


def add(a: Pair, b: Pair, flags: Flags | None = None) -> Pair:
    """a + b; inf + -inf is NaN in floats."""
    flags = Flags.of(flags)
    flags.undefined = flags.undefined | ((a[1] == INF) & (b[0] == -INF)) | \
        ((a[0] == -INF) & (b[1] == INF))
    with np.errstate(invalid="ignore", over="ignore"):
        return down(a[0] + b[0]), up(a[1] + b[1])


def sub(a: Pair, b: Pair, flags: Flags | None = None) -> Pair:
    """a - b; inf - inf is NaN in floats."""
    flags = Flags.of(flags)
    flags.undefined = flags.undefined | ((a[1] == INF) & (b[1] == INF)) | \
        ((a[0] == -INF) & (b[0] == -INF))
    with np.errstate(invalid="ignore", over="ignore"):
        return down(a[0] - b[1]), up(a[1] - b[0])


def neg(a: Pair) -> Pair:
    return -a[1], -a[0]


def twice(a: Pair) -> Pair:
    """2a is exact except on overflow, where the lower bound must stay finite (and vice versa)."""
    with np.errstate(over="ignore"):
        lo, hi = 2.0 * np.asarray(a[0], float), 2.0 * np.asarray(a[1], float)
    return np.where(np.isfinite(a[0]), np.clip(lo, -INF, MAX), lo), \
        np.where(np.isfinite(a[1]), np.clip(hi, -MAX, INF), hi)


def mul(a: Pair, b: Pair, flags: Flags | None = None) -> Pair:
    """Corner products; 0 * inf counts as 0 (a real zero times any real is zero), and where a
    factor may be 0 and the other infinite the float product may be NaN: ``undefined``.

    Only a zero factor clears a NaN: a NaN bound stands for an unknown value and must survive.
    """
    flags = Flags.of(flags)
    flags.undefined = flags.undefined | (holds_zero(a) & infinite(b)) | \
        (holds_zero(b) & infinite(a))
    with np.errstate(invalid="ignore", over="ignore"):
        p = [np.where((x == 0) | (y == 0), 0.0, x * y) for x in a for y in b]
    lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
    hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
    return down(lo), up(hi)


def div(a: Pair, b: Pair, flags: Flags) -> Pair:
    """a / b; unbounded (and undefined at 0) where b holds zero, and where a corner is NaN
    (inf / inf, which floats make NaN)."""
    has_zero = holds_zero(b)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        q = [a[0] / b[0], a[0] / b[1], a[1] / b[0], a[1] / b[1]]
    lo = np.minimum(np.minimum(q[0], q[1]), np.minimum(q[2], q[3]))
    hi = np.maximum(np.maximum(q[0], q[1]), np.maximum(q[2], q[3]))
    bad = has_zero | np.isnan(lo) | np.isnan(hi)
    flags.undefined = flags.undefined | bad
    return np.where(bad, -INF, down(lo)), np.where(bad, INF, up(hi))


def inv(a: Pair, flags: Flags) -> Pair:
    one = np.ones_like(np.asarray(a[0], float))
    return div((one, one), a, flags)


def sq(a: Pair) -> Pair:
    lo, hi = broadcast(*a)
    with np.errstate(over="ignore"):
        l2, h2 = lo * lo, hi * hi
    straddle = (lo < 0) & (hi > 0)
    small = np.where(straddle, 0.0, np.maximum(down(np.minimum(l2, h2)), 0.0))
    return small, up(np.maximum(l2, h2))


def fabs(a: Pair) -> Pair:
    lo, hi = broadcast(*a)
    straddle = (lo < 0) & (hi > 0)
    small = np.where(straddle, 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return small, np.maximum(np.abs(lo), np.abs(hi))


def _dropped_nan(r: Array, a: Array, b: Array, flags: Flags, widen) -> Array:
    """One end of C's fmin or fmax, which returns the other operand where one is NaN: where
    an operand may be NaN, the end is widened (by ``widen``, np.minimum or np.maximum) to the
    other operand's, and the result may jump there."""
    nan_a, nan_b = flags.operand_nan(0), flags.operand_nan(1)
    flags.jump = flags.jump | nan_a | nan_b
    if np.any(nan_a):
        r = np.where(nan_a, widen(r, b), r)
    if np.any(nan_b):
        r = np.where(nan_b, widen(r, a), r)
    return r


def fmin(a: Pair, b: Pair, flags: Flags | None = None) -> Pair:
    hi = _dropped_nan(np.minimum(a[1], b[1]), a[1], b[1], Flags.of(flags), np.maximum)
    return np.minimum(a[0], b[0]), hi


def fmax(a: Pair, b: Pair, flags: Flags | None = None) -> Pair:
    lo = _dropped_nan(np.maximum(a[0], b[0]), a[0], b[0], Flags.of(flags), np.minimum)
    return lo, np.maximum(a[1], b[1])
