"""Interval rules of the elementary functions: roots, exponentials, logarithms, inverse and
hyperbolic functions, erf, hypot, powers and trigonometry.

Each library function is enclosed by its monotone pieces (or its extrema and poles), its
results widened by ``LIBM_ULPS`` ulps (:func:`certq.inclusion.interval.down_libm`); a box that
reaches outside a function's domain is clipped to it and marked ``undefined``, and so is one
on which the float function may be NaN (sin and cos of an infinite operand). hypot and pow
may turn a NaN operand into a number (hypot(inf, NaN) = inf, pow(NaN, 0) = pow(1, NaN) = 1):
their enclosures hold that number, and they mark ``jump`` where an operand may be NaN.
"""

from __future__ import annotations

import numpy as np

from certq.inclusion.arithmetic import fabs
from certq.inclusion.interval import (BIG_ANGLE, HALF_PI_HI, INF, LIBM_ULPS, PI_HI, SLACK, Array,
                                      Flags, Pair, broadcast, down, down_libm, up, up_libm,
                                      widen_down, widen_up)


def _domain(a: Pair, lo_lim: float, hi_lim: float, flags: Flags, open_lo: bool = False) -> Pair:
    """Clip an argument to an operation's domain and flag the boxes that leave it."""
    lo, hi = broadcast(*a)
    below = (lo <= lo_lim) if open_lo else (lo < lo_lim)
    flags.undefined = flags.undefined | (below | (hi > hi_lim))
    return np.clip(lo, lo_lim, hi_lim), np.clip(hi, lo_lim, hi_lim)


def _empty_to_whole(a: Pair, empty: Array) -> Pair:
    return np.where(empty, -INF, a[0]), np.where(empty, INF, a[1])


def sqrt(a: Pair, flags: Flags) -> Pair:
    empty = np.asarray(a[1]) < 0
    lo, hi = _domain(a, 0.0, INF, flags)
    r = np.maximum(down(np.sqrt(lo)), 0.0), up(np.sqrt(hi))
    return _empty_to_whole(r, empty)


def _increasing(fn, a: Pair, lo_lim: float = -INF, hi_lim: float = INF) -> Pair:
    """Enclosure of a monotonically increasing library function, clamped to its range."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        lo = np.clip(down_libm(fn(a[0])), lo_lim, hi_lim)
        hi = np.clip(up_libm(fn(a[1])), lo_lim, hi_lim)
    return lo, hi


def exp(a: Pair) -> Pair:
    return _increasing(np.exp, a, 0.0)


def expm1(a: Pair) -> Pair:
    return _increasing(np.expm1, a, -1.0)


def _increasing_on(fn, a: Pair, lo_lim: float, hi_lim: float, flags: Flags,
                   open_lo: bool = False, range_lo: float = -INF, range_hi: float = INF) -> Pair:
    """An increasing function defined on [lo_lim, hi_lim] (open at lo_lim if asked)."""
    lo, hi = np.asarray(a[0], float), np.asarray(a[1], float)
    empty = (hi <= lo_lim) if open_lo else (hi < lo_lim)
    empty = empty | (lo > hi_lim)
    c = _domain(a, lo_lim, hi_lim, flags, open_lo)
    return _empty_to_whole(_increasing(fn, c, range_lo, range_hi), empty)


def log(a: Pair, flags: Flags) -> Pair:
    return _increasing_on(np.log, a, 0.0, INF, flags, open_lo=True)


def log1p(a: Pair, flags: Flags) -> Pair:
    return _increasing_on(np.log1p, a, -1.0, INF, flags, open_lo=True)


def asin(a: Pair, flags: Flags) -> Pair:
    return _increasing_on(np.arcsin, a, -1.0, 1.0, flags, range_lo=-HALF_PI_HI,
                          range_hi=HALF_PI_HI)


def acos(a: Pair, flags: Flags) -> Pair:
    """acos is decreasing on [-1, 1]; evaluated directly, as pi/2 - asin loses all relative
    accuracy near x = 1, where acos is tiny."""
    lo, hi = np.asarray(a[0], float), np.asarray(a[1], float)
    empty = (hi < -1.0) | (lo > 1.0)
    c_lo, c_hi = _domain(a, -1.0, 1.0, flags)
    r_lo = np.clip(down_libm(np.arccos(c_hi)), 0.0, PI_HI)
    r_hi = np.clip(up_libm(np.arccos(c_lo)), 0.0, PI_HI)
    return _empty_to_whole((r_lo, r_hi), empty)


def atan(a: Pair) -> Pair:
    return _increasing(np.arctan, a, -HALF_PI_HI, HALF_PI_HI)


def sinh(a: Pair) -> Pair:
    return _increasing(np.sinh, a)


def tanh(a: Pair) -> Pair:
    return _increasing(np.tanh, a, -1.0, 1.0)


def asinh(a: Pair) -> Pair:
    return _increasing(np.arcsinh, a)


def acosh(a: Pair, flags: Flags) -> Pair:
    return _increasing_on(np.arccosh, a, 1.0, INF, flags, range_lo=0.0)


def atanh(a: Pair, flags: Flags) -> Pair:
    lo, hi = np.asarray(a[0], float), np.asarray(a[1], float)
    flags.undefined = flags.undefined | ((lo <= -1.0) | (hi >= 1.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = _increasing(np.arctanh, (np.maximum(lo, -1.0), np.minimum(hi, 1.0)))
    return _empty_to_whole(r, (hi <= -1.0) | (lo >= 1.0))


def erf(a: Pair) -> Pair:
    from scipy.special import erf as _erf

    return _increasing(_erf, a, -1.0, 1.0)


def _even_min_at_zero(fn, a: Pair, floor_value: float) -> Pair:
    """An even function increasing in |x| (cosh): minimum at 0 when the interval holds 0."""
    lo, hi = broadcast(*a)
    with np.errstate(over="ignore"):
        fl, fh = fn(lo), fn(hi)
    straddle = (lo <= 0) & (hi >= 0)
    small = np.where(straddle, floor_value, np.maximum(down_libm(np.minimum(fl, fh)), floor_value))
    return small, up_libm(np.maximum(fl, fh))


def cosh(a: Pair) -> Pair:
    return _even_min_at_zero(np.cosh, a, 1.0)


def _may_drop_nan(flags: Flags) -> None:
    """Mark a jump where an operand may be NaN, for an operation that may make it a number."""
    for nan in flags.nan:
        flags.jump = flags.jump | nan


def hypot(a: Pair, b: Pair, flags: Flags | None = None) -> Pair:
    """The upper end is inf wherever b may be infinite, which holds hypot(NaN, inf) = inf."""
    _may_drop_nan(Flags.of(flags))
    x, y = fabs(a), fabs(b)
    with np.errstate(over="ignore"):
        return np.maximum(down_libm(np.hypot(x[0], y[0])), 0.0), up_libm(np.hypot(x[1], y[1]))


# ------------------------------------------------------------------------------ powers
def _int_power(a: Pair, n: int, flags: Flags) -> Pair:
    """x**n for an integer n, by monotonicity: x**n is monotone on any interval that does not
    hold 0, and an even power straddling 0 has its minimum 0 there. A negative power is
    evaluated directly (not as 1 / x**-n, whose denominator may underflow to 0) and is
    undefined where the interval holds 0."""
    if n == 0:
        one = np.ones_like(np.asarray(a[0], float))
        return one, one
    lo, hi = broadcast(*a)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        pl, ph = lo**n, hi**n  # libm pow: < 1 ulp; the widening leaves room to spare
    k = float(2 * abs(n) + LIBM_ULPS)
    r_lo = widen_down(np.minimum(pl, ph), k)
    r_hi = widen_up(np.maximum(pl, ph), k)
    if n % 2 == 0:
        r_lo = np.where((lo < 0) & (hi > 0), 0.0, np.maximum(r_lo, 0.0))
    if n > 0:
        return r_lo, r_hi
    has_zero = (lo <= 0) & (hi >= 0)
    flags.undefined = flags.undefined | has_zero
    return np.where(has_zero, -INF, r_lo), np.where(has_zero, INF, r_hi)


def pow_(a: Pair, b: Pair, flags: Flags) -> Pair:
    """a**b: integer exponents exactly by case; otherwise a > 0 by the four corners.

    pow(NaN, 0) = pow(1, NaN) = 1 lies in the enclosure wherever the exponent may be 0 or the
    base 1 (the corners bracket 1 there)."""
    _may_drop_nan(flags)
    blo, bhi = np.asarray(b[0], float), np.asarray(b[1], float)
    if blo.ndim == 0 and bhi.ndim == 0 and blo == bhi and float(blo).is_integer() \
            and abs(float(blo)) <= 64:
        return _int_power(a, int(blo), flags)
    lo, hi = broadcast(*a)
    positive_exp = np.asarray(blo > 0)
    base_ok = (lo > 0) | ((lo >= 0) & positive_exp)
    flags.undefined = flags.undefined | (~base_ok)
    base = (np.maximum(lo, 0.0), hi)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        c = [base[i] ** b[j] for i in (0, 1) for j in (0, 1)]
    lo_r = np.minimum(np.minimum(c[0], c[1]), np.minimum(c[2], c[3]))
    hi_r = np.maximum(np.maximum(c[0], c[1]), np.maximum(c[2], c[3]))
    bad = ~base_ok | np.isnan(lo_r) | np.isnan(hi_r)
    return np.where(bad, -INF, np.maximum(down_libm(lo_r), 0.0)), np.where(bad, INF, up_libm(hi_r))


# ------------------------------------------------------------------------ trigonometry
def _holds_point(lo: Array, hi: Array, phase: float, period: float) -> Array:
    """Whether [lo, hi] may hold phase + k * period for an integer k (erring towards yes).

    For |lo|, |hi| <= BIG_ANGLE the rounding in t (and in the float phase and period) stays
    below 1e-10 periods, so the slack of 1e-9 periods never misses a real extremum or pole.
    """
    t_lo = (lo - phase) / period
    t_hi = (hi - phase) / period
    return np.floor(t_hi + SLACK) >= np.ceil(t_lo - SLACK)


def _periodic(fn, a: Pair, max_phase: float, min_phase: float, flags: Flags) -> Pair:
    """sin or cos: monotone between extrema; an extremum inside the interval sets the bound.
    Of an infinite operand the float function is NaN."""
    lo, hi = broadcast(*a)
    flags.undefined = flags.undefined | ~np.isfinite(lo) | ~np.isfinite(hi)
    wide = ~np.isfinite(lo) | ~np.isfinite(hi) | (hi - lo >= 2 * np.pi) | \
        (np.abs(lo) > BIG_ANGLE) | (np.abs(hi) > BIG_ANGLE)
    safe_lo, safe_hi = np.where(wide, 0.0, lo), np.where(wide, 0.0, hi)
    fl, fh = fn(safe_lo), fn(safe_hi)
    has_max = wide | _holds_point(safe_lo, safe_hi, max_phase, 2 * np.pi)
    has_min = wide | _holds_point(safe_lo, safe_hi, min_phase, 2 * np.pi)
    r_hi = np.where(has_max, 1.0, np.minimum(up_libm(np.maximum(fl, fh)), 1.0))
    r_lo = np.where(has_min, -1.0, np.maximum(down_libm(np.minimum(fl, fh)), -1.0))
    return r_lo, r_hi


def sin(a: Pair, flags: Flags | None = None) -> Pair:
    return _periodic(np.sin, a, np.pi / 2, -np.pi / 2, Flags.of(flags))


def cos(a: Pair, flags: Flags | None = None) -> Pair:
    return _periodic(np.cos, a, 0.0, np.pi, Flags.of(flags))


def tan(a: Pair, flags: Flags) -> Pair:
    """tan is increasing between its poles; a pole inside the interval makes it unbounded."""
    lo, hi = broadcast(*a)
    wide = ~np.isfinite(lo) | ~np.isfinite(hi) | (hi - lo >= np.pi) | \
        (np.abs(lo) > BIG_ANGLE) | (np.abs(hi) > BIG_ANGLE)
    safe_lo, safe_hi = np.where(wide, 0.0, lo), np.where(wide, 0.0, hi)
    pole = wide | _holds_point(safe_lo, safe_hi, np.pi / 2, np.pi)
    flags.undefined = flags.undefined | (pole)
    r_lo, r_hi = down_libm(np.tan(safe_lo)), up_libm(np.tan(safe_hi))
    return np.where(pole, -INF, r_lo), np.where(pole, INF, r_hi)


def atan2(y: Pair, x: Pair, flags: Flags | None = None) -> Pair:
    """Angle of (x, y): corner angles unless the box meets the origin or the cut.

    The angle jumps from -pi to pi where y reaches 0 from below with x < 0, and every angle
    meets at the origin; such boxes are marked in ``flags.jump`` (a mean-value bound from the
    bounded derivative would miss the jump). The cut includes y = 0 itself: the real angle
    there is pi, but the float y may be -0.0 (a zero bound admits both signs), whose angle is
    -pi.
    """
    ylo, yhi, xlo, xhi = np.broadcast_arrays(*broadcast(*y), *broadcast(*x))
    cut = (xlo < 0) & (ylo <= 0) & (yhi >= 0)
    origin = (xlo <= 0) & (xhi >= 0) & (ylo <= 0) & (yhi >= 0)
    ends = (xlo, xhi, ylo, yhi)
    if flags is not None:
        flags.jump = flags.jump | cut | origin | np.any([np.isnan(e) for e in ends], axis=0)
    whole = cut | origin | ~np.all([np.isfinite(e) for e in ends], axis=0)
    c = [np.arctan2(yy, xx) for yy in (ylo, yhi) for xx in (xlo, xhi)]
    lo = np.maximum(down_libm(np.minimum(np.minimum(c[0], c[1]), np.minimum(c[2], c[3]))), -PI_HI)
    hi = np.minimum(up_libm(np.maximum(np.maximum(c[0], c[1]), np.maximum(c[2], c[3]))), PI_HI)
    return np.where(whole, -PI_HI, lo), np.where(whole, PI_HI, hi)


