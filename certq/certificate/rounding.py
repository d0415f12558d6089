"""Upper bounds of products and sums of nonnegative constants, for the bounds that must hold.

The a-priori bounds and the Lipschitz recursion's matrix and limit are computed in floats, but
they speak of the exact quantities: every product and sum here is an upper bound of the exact
one of its (float) operands. Lipschitz constants may be ``math.inf``; a term that is exactly
zero drops out (``0 * inf = 0``), so an infinite constant never turns into nan.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from certq.inclusion import up


def mul_up(a: float, b: float) -> float:
    """a * b rounded up, for nonnegative a, b, with 0 * inf = 0: the float product when it is
    exact (so exact inputs give exact entries), else the next float above it."""
    if a == 0.0 or b == 0.0:
        return 0.0
    a, b = float(a), float(b)
    product = a * b  # Python floats: an overflow is inf, without a warning
    if math.isinf(product) or Fraction(product) >= Fraction(a) * Fraction(b):
        return product
    return float(up(np.float64(product)))


def add_up(*terms: float) -> float:
    """The sum rounded up at every addition."""
    total = 0.0
    for t in terms:
        total = t if total == 0.0 else (total if t == 0.0 else float(up(np.float64(total) + t)))
    return total


def div_up(a: float, b: float) -> float:
    """a / b rounded up, for a >= 0 and b > 0."""
    return 0.0 if a == 0.0 else float(up(np.float64(a) / np.float64(b)))
