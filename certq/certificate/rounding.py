"""Upper bounds of products, sums and quotients of nonnegative constants, for the bounds that
must hold.

The a-priori bounds and the Lipschitz recursion's matrix, iterates and limit are computed in
floats, but they speak of the exact quantities: every result here is an upper bound of the
exact one of its (float) operands, the float result itself when that is exact (so exact inputs
give exact results), else the next float above it. Lipschitz constants may be ``math.inf``; a
term that is exactly zero drops out (``0 * inf = 0``), so an infinite constant never turns into
nan, and an overflow is inf, the upper bound, without a warning.
"""

from __future__ import annotations

import math


def _up_to(x: float, num: int, den: int) -> float:
    """x, the float nearest num / den (den > 0), if x >= num / den, else the next float above
    it (certq.inclusion.up, for one Python float). Compared in integers: no rounding."""
    if math.isinf(x):
        return x
    xn, xd = x.as_integer_ratio()
    return x if xn * den >= num * xd else math.nextafter(x, math.inf)


def mul_up(a: float, b: float) -> float:
    """a * b rounded up, for nonnegative a, b, with 0 * inf = 0."""
    if a == 0.0 or b == 0.0:
        return 0.0
    a, b = float(a), float(b)
    if math.isinf(a) or math.isinf(b):
        return math.inf
    (an, ad), (bn, bd) = a.as_integer_ratio(), b.as_integer_ratio()
    return _up_to(a * b, an * bn, ad * bd)  # Python floats: an overflow is inf, no warning


def add_up(*terms: float) -> float:
    """The sum rounded up at every addition (a zero term drops out)."""
    total = 0.0
    for t in terms:
        if t == 0.0:
            continue
        if total == 0.0:
            total = float(t)
            continue
        t = float(t)
        if math.isinf(total) or math.isinf(t):
            return math.inf
        (an, ad), (bn, bd) = total.as_integer_ratio(), t.as_integer_ratio()
        total = _up_to(total + t, an * bd + bn * ad, ad * bd)
    return total


def div_up(a: float, b: float) -> float:
    """a / b rounded up, for a >= 0 and b > 0, with 0 / b = 0 and inf / b = inf."""
    a, b = float(a), float(b)
    if a == 0.0 or math.isinf(a):
        return a
    if math.isinf(b):
        return 0.0
    (an, ad), (bn, bd) = a.as_integer_ratio(), b.as_integer_ratio()
    return _up_to(a / b, an * bd, ad * bn)
