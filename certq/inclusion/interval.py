"""Outward-rounded interval arithmetic on numpy arrays: the rounding every rule shares.

An interval is a pair ``(lo, hi)`` of float64 arrays (or scalars) that broadcast together;
every rule (:mod:`~certq.inclusion.arithmetic`, :mod:`~certq.inclusion.elementary`,
:mod:`~certq.inclusion.steps`) returns a pair that contains the exact real image of every point
of its arguments. Correctly rounded IEEE operations (+, -, *, /, sqrt) are widened by one ulp;
library functions (exp, sin, ...) by ``LIBM_ULPS`` ulps, which covers the error of the library
that computes the bound plus that of the one CasADi's float evaluation calls (at most 4 ulp
each, the documented error of glibc and of numpy's SIMD kernels).

Every pair also encloses the operation evaluated in floating point on any floats of its
arguments, as CasADi evaluates a tape: a NaN result apart, which ``undefined`` announces (see
below). A bound of +-inf means the float value may be infinite, and a bound that is zero
admits both -0.0 and +0.0.

Besides the enclosure, some operations report per-box facts through :class:`Flags`:
``jump`` marks boxes on which the operation may be discontinuous (an undecided comparison,
a floor that changes value, a NaN operand that the float operation turns into a number, ...),
``undefined`` marks boxes that reach outside the operation's domain (log of a non-positive
number, ...), where the true function has no real value, and boxes on which its float value
may be NaN (inf - inf, 0 * inf, sin(inf)). An operand's ``undefined`` is what a rule reads as
"this operand's float value may be NaN" (``Flags.nan``).

The constants below are also written into the C rules (certq/native/interval.c) by
:mod:`certq.inclusion.codegen`, so that both evaluators use the same floats.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Array = np.ndarray
Pair = tuple[Array, Array]

LIBM_ULPS = 8
INF = np.inf
MAX = np.finfo(float).max
PI_HI = np.nextafter(np.pi, INF)
HALF_PI_HI = np.nextafter(np.pi / 2, INF)
BIG_ANGLE = 1.0e6  # beyond this, trigonometric range reduction is not attempted
SLACK = 1e-9  # periods of slack in elementary._holds_point


@dataclass
class Flags:
    """Per-box facts gathered while evaluating a tape: possible jumps and domain escapes.

    Both are boolean arrays that broadcast with the interval bounds (a plain False to start).
    ``nan`` holds, per operand, where its float value may be NaN (its ``undefined``), for the
    rules whose float operation may turn a NaN into a number.
    """

    jump: Array | bool = False
    undefined: Array | bool = False
    nan: tuple[Array | bool, ...] = ()

    @classmethod
    def of(cls, flags: Flags | None) -> Flags:
        """``flags``, or fresh ones for a rule called without any (its marks are dropped)."""
        return cls() if flags is None else flags

    def operand_nan(self, i: int) -> Array | bool:
        """Where operand i's float value may be NaN: nowhere if the caller did not say."""
        return self.nan[i] if i < len(self.nan) else False


def down(x: Array) -> Array:
    """The next float below ``x``: one ulp of outward rounding for a lower bound."""
    return _next(x, -1)


def up(x: Array) -> Array:
    """The next float above ``x``."""
    return _next(x, 1)


_TINY = np.nextafter(0.0, 1.0)  # the least subnormal


def _next(x: Array, toward: int) -> Array:
    """``np.nextafter(x, toward * inf)``, bit for bit, as one step of the bit pattern: several
    times faster than numpy's loop, which calls the C library once per element (the build's
    roundings spent more time there than in the rest of the rounding). As integers, the
    patterns of the positive floats increase with them and those of the negative ones
    decrease, so the step is +1 or -1 by sign and direction; beyond -MAX (MAX) it gives -inf
    (inf), the right bound. Zeros go to the least subnormal of the direction's sign; the
    infinity of the direction and NaN stay. Other dtypes go to np.nextafter."""
    x = np.asarray(x)
    if x.dtype != np.float64:
        with np.errstate(over="ignore"):
            return np.nextafter(x, toward * INF)
    flat = x.reshape(-1)  # arrays even for a 0-d x: numpy scalars would warn on wrapping
    bits = flat.view(np.int64)
    step = bits >> 63  # 0 for a clear sign bit, -1 for a set one
    step *= 2 * toward
    step += toward  # +-1: away from zero or towards it
    step += bits  # -0.0 wraps here, and is set right below
    out = step.view(np.float64)
    odd = ~(flat < INF) if toward > 0 else ~(flat > -INF)  # NaN, or the infinity itself
    odd |= flat == 0
    if odd.any():
        out = np.where(flat == 0, toward * _TINY, np.where(odd, flat, out))
    out = out.reshape(x.shape)
    return out[()] if out.ndim == 0 else out


def widen_down(x: Array, ulps: float) -> Array:
    """``x`` lowered by ``ulps`` ulps; a result that overflowed to +inf becomes a finite bound.

    A library result of +inf (or the largest float) stands for a true value near or beyond
    the largest float, so the largest float, lowered, bounds it from below; -inf stays -inf
    and NaN stays NaN.
    """
    x = np.asarray(x, float)
    with np.errstate(invalid="ignore", over="ignore"):
        r = x - ulps * np.abs(np.spacing(x))
    odd = ~np.isfinite(r)  # x infinite or NaN, or the spacing of +-MAX overflowed
    if odd.any():
        top = MAX - ulps * (MAX - np.nextafter(MAX, 0.0))
        r = np.where(odd, np.where(x >= MAX, top, np.where(np.isnan(x), np.nan, -INF)), r)
    return r


def widen_up(x: Array, ulps: float) -> Array:
    """``x`` raised by ``ulps`` ulps (the mirror image of :func:`widen_down`)."""
    return -widen_down(-np.asarray(x, float), ulps)


def down_libm(x: Array) -> Array:
    """A library function's result lowered by its error budget, ``LIBM_ULPS`` ulps."""
    return widen_down(x, LIBM_ULPS)


def up_libm(x: Array) -> Array:
    """A library function's result raised by its error budget, ``LIBM_ULPS`` ulps."""
    return widen_up(x, LIBM_ULPS)


def broadcast(a: Array, b: Array) -> Pair:
    """Both ends as float arrays of their common shape."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    return a, b


def hull(a: Pair, b: Pair) -> Pair:
    """The smallest interval holding both arguments."""
    return np.minimum(a[0], b[0]), np.maximum(a[1], b[1])


def nonzero(a: Pair) -> Array:
    """True where every point of the interval is nonzero."""
    return (a[0] > 0) | (a[1] < 0)


def zero(a: Pair) -> Array:
    """True where the interval is exactly {0}."""
    return (a[0] == 0) & (a[1] == 0)


def falsy(a: Pair, nan: Array | bool) -> Array:
    """True where every float value is false as a condition: the interval is {0} and cannot be
    NaN (C takes a NaN condition as true)."""
    return zero(a) & ~np.asarray(nan, bool)


def infinite(a: Pair) -> Array:
    """True where the float value may be infinite (a bound is)."""
    return (a[0] == -INF) | (a[1] == INF)


def holds_zero(a: Pair) -> Array:
    """True where the interval holds 0."""
    return (a[0] <= 0) & (a[1] >= 0)
