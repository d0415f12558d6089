"""Interval rules of the operations that may jump: steps, comparisons, logic and selections.

Each marks in ``flags.jump`` the boxes on which its result may change value (an undecided
comparison, a floor that changes value, a condition that holds on part of the box). They use
IEEE operations only, so their C twins agree with them bit for bit.

Comparisons, logic and selections read which operands may be NaN (``flags.nan``): in floats a
comparison with NaN is false (``!=`` true), and NaN as a condition or a logic operand is true
(C's ``x ? a : b``, ``!x``, ``x && y``), so a NaN operand gives a number that its bounds alone
would not: each rule counts that outcome as possible too.
"""

from __future__ import annotations

import numpy as np

from certq.inclusion.interval import INF, Array, Flags, Pair, falsy, nonzero


def _step(values_lo: Array, values_hi: Array, flags: Flags) -> Pair:
    flags.jump = flags.jump | (values_lo != values_hi)
    return values_lo, values_hi


def floor(a: Pair, flags: Flags) -> Pair:
    return _step(np.floor(a[0]), np.floor(a[1]), flags)


def ceil(a: Pair, flags: Flags) -> Pair:
    return _step(np.ceil(a[0]), np.ceil(a[1]), flags)


def sign(a: Pair, flags: Flags) -> Pair:
    return _step(np.sign(a[0]), np.sign(a[1]), flags)


def _truth(always: Array, never: Array, flags: Flags) -> Pair:
    """A 0/1 interval from where a predicate surely holds and surely fails."""
    always, never = np.broadcast_arrays(np.asarray(always), np.asarray(never))
    flags.jump = flags.jump | (~always & ~never)
    return np.where(always, 1.0, 0.0), np.where(never, 0.0, 1.0)


def _ordered(holds: Array, flags: Flags) -> Array:
    """Where a comparison surely holds: by the bounds, and no operand may be NaN (with a NaN
    operand, <, <= and == are false)."""
    return holds & ~np.asarray(flags.operand_nan(0) | flags.operand_nan(1), bool)


def lt(a: Pair, b: Pair, flags: Flags) -> Pair:
    return _truth(_ordered(a[1] < b[0], flags), a[0] >= b[1], flags)


def le(a: Pair, b: Pair, flags: Flags) -> Pair:
    return _truth(_ordered(a[1] <= b[0], flags), a[0] > b[1], flags)


def eq(a: Pair, b: Pair, flags: Flags) -> Pair:
    point = (a[0] == a[1]) & (b[0] == b[1]) & (a[0] == b[0])
    return _truth(_ordered(point, flags), (a[1] < b[0]) | (a[0] > b[1]), flags)


def ne(a: Pair, b: Pair, flags: Flags) -> Pair:
    """1 - (a == b), in floats too (NaN != x is 1)."""
    lo, hi = eq(a, b, flags)
    return 1.0 - hi, 1.0 - lo


def not_(a: Pair, flags: Flags) -> Pair:
    return _truth(falsy(a, flags.operand_nan(0)), nonzero(a), flags)


def and_(a: Pair, b: Pair, flags: Flags) -> Pair:
    never = falsy(a, flags.operand_nan(0)) | falsy(b, flags.operand_nan(1))
    return _truth(nonzero(a) & nonzero(b), never, flags)


def or_(a: Pair, b: Pair, flags: Flags) -> Pair:
    never = falsy(a, flags.operand_nan(0)) & falsy(b, flags.operand_nan(1))
    return _truth(nonzero(a) | nonzero(b), never, flags)


def select(c: Pair, a: Pair, b: Pair, flags: Flags) -> Pair:
    """if_else(c, a, b) as one operation: the taken branch, or the hull of both if undecided
    (a condition that may be NaN may take a)."""
    yes, no = nonzero(c), falsy(c, flags.operand_nan(0))
    if np.all(yes):
        return a
    if np.all(no):
        return b
    flags.jump = flags.jump | (~yes & ~no)
    # A branch that cannot be taken is masked out of the hull by an infinite bound.
    lo = np.minimum(np.where(no, INF, a[0]), np.where(yes, INF, b[0]))
    hi = np.maximum(np.where(no, -INF, a[1]), np.where(yes, -INF, b[1]))
    return lo, hi


def if_else_zero(c: Pair, a: Pair, flags: Flags) -> Pair:
    """c ? a : 0, CasADi's half of an if_else."""
    zero_pair = (np.zeros_like(np.asarray(a[0], float)), np.zeros_like(np.asarray(a[1], float)))
    return select(c, a, zero_pair, flags)
