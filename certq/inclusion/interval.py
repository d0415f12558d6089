"""Outward-rounded interval arithmetic on numpy arrays.

An interval is a pair ``(lo, hi)`` of float64 arrays (or scalars) that broadcast together;
every function here returns a pair that contains the exact real image of every point of its
arguments. Correctly rounded IEEE operations (+, -, *, /, sqrt) are widened by one ulp;
library functions (exp, sin, ...) by ``LIBM_ULPS`` ulps, which covers the documented error of
glibc and of numpy's SIMD kernels (at most 4 ulp) with room to spare.

Besides the enclosure, some operations report per-box facts through :class:`Flags`:
``jump`` marks boxes on which the operation may be discontinuous (an undecided comparison,
a floor that changes value, ...), ``undefined`` marks boxes that reach outside the operation's
domain (log of a non-positive number, ...), where the true function has no real value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Array = np.ndarray
Pair = tuple[Array, Array]

LIBM_ULPS = 8
INF = np.inf
_MAX = np.finfo(float).max
_PI_HI = np.nextafter(np.pi, INF)
_HALF_PI_HI = np.nextafter(np.pi / 2, INF)
_BIG_ANGLE = 1.0e6  # beyond this, trigonometric range reduction is not attempted
SLACK = 1e-9  # periods of slack in _holds_point


@dataclass
class Flags:
    """Per-box facts gathered while evaluating a tape: possible jumps and domain escapes.

    Both are boolean arrays that broadcast with the interval bounds (a plain False to start).
    """

    jump: Array | bool = False
    undefined: Array | bool = False


def down(x: Array) -> Array:
    """The next float below ``x``: one ulp of outward rounding for a lower bound."""
    with np.errstate(over="ignore"):  # below -MAX is -inf, the right lower bound
        return np.nextafter(x, -INF)


def up(x: Array) -> Array:
    """The next float above ``x``."""
    with np.errstate(over="ignore"):
        return np.nextafter(x, INF)


def _widen_down(x: Array, ulps: float) -> Array:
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
        top = _MAX - ulps * (_MAX - np.nextafter(_MAX, 0.0))
        r = np.where(odd, np.where(x >= _MAX, top, np.where(np.isnan(x), np.nan, -INF)), r)
    return r


def _widen_up(x: Array, ulps: float) -> Array:
    """``x`` raised by ``ulps`` ulps (the mirror image of :func:`_widen_down`)."""
    return -_widen_down(-np.asarray(x, float), ulps)


def _down_libm(x: Array) -> Array:
    return _widen_down(x, LIBM_ULPS)


def _up_libm(x: Array) -> Array:
    return _widen_up(x, LIBM_ULPS)


def _both(a: Array, b: Array) -> Pair:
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


# ----------------------------------------------------------------------------- arithmetic
def add(a: Pair, b: Pair) -> Pair:
    with np.errstate(invalid="ignore", over="ignore"):
        return down(a[0] + b[0]), up(a[1] + b[1])


def sub(a: Pair, b: Pair) -> Pair:
    with np.errstate(invalid="ignore", over="ignore"):
        return down(a[0] - b[1]), up(a[1] - b[0])


def neg(a: Pair) -> Pair:
    return -a[1], -a[0]


def twice(a: Pair) -> Pair:
    """2a is exact except on overflow, where the lower bound must stay finite (and vice versa)."""
    with np.errstate(over="ignore"):
        lo, hi = 2.0 * np.asarray(a[0], float), 2.0 * np.asarray(a[1], float)
    return np.where(np.isfinite(a[0]), np.clip(lo, -INF, _MAX), lo), \
        np.where(np.isfinite(a[1]), np.clip(hi, -_MAX, INF), hi)


def mul(a: Pair, b: Pair) -> Pair:
    """Corner products; 0 * inf counts as 0 (a real zero times any real is zero).

    Only a zero factor clears a NaN: a NaN bound stands for an unknown value and must survive.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        p = [np.where((x == 0) | (y == 0), 0.0, x * y) for x in a for y in b]
    lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
    hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
    return down(lo), up(hi)


def div(a: Pair, b: Pair, flags: Flags) -> Pair:
    """a / b; unbounded (and undefined at 0) where b holds zero."""
    has_zero = (b[0] <= 0) & (b[1] >= 0)
    flags.undefined = flags.undefined | (has_zero)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        q = [a[0] / b[0], a[0] / b[1], a[1] / b[0], a[1] / b[1]]
    lo = np.minimum(np.minimum(q[0], q[1]), np.minimum(q[2], q[3]))
    hi = np.maximum(np.maximum(q[0], q[1]), np.maximum(q[2], q[3]))
    bad = has_zero | np.isnan(lo) | np.isnan(hi)
    return np.where(bad, -INF, down(lo)), np.where(bad, INF, up(hi))


def inv(a: Pair, flags: Flags) -> Pair:
    one = np.ones_like(np.asarray(a[0], float))
    return div((one, one), a, flags)


def sq(a: Pair) -> Pair:
    lo, hi = _both(*a)
    with np.errstate(over="ignore"):
        l2, h2 = lo * lo, hi * hi
    straddle = (lo < 0) & (hi > 0)
    small = np.where(straddle, 0.0, np.maximum(down(np.minimum(l2, h2)), 0.0))
    return small, up(np.maximum(l2, h2))


def _domain(a: Pair, lo_lim: float, hi_lim: float, flags: Flags, open_lo: bool = False) -> Pair:
    """Clip an argument to an operation's domain and flag the boxes that leave it."""
    lo, hi = _both(*a)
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
        lo = np.clip(_down_libm(fn(a[0])), lo_lim, hi_lim)
        hi = np.clip(_up_libm(fn(a[1])), lo_lim, hi_lim)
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
    return _increasing_on(np.arcsin, a, -1.0, 1.0, flags, range_lo=-_HALF_PI_HI, range_hi=_HALF_PI_HI)


def acos(a: Pair, flags: Flags) -> Pair:
    """acos is decreasing on [-1, 1]; evaluated directly, as pi/2 - asin loses all relative
    accuracy near x = 1, where acos is tiny."""
    lo, hi = np.asarray(a[0], float), np.asarray(a[1], float)
    empty = (hi < -1.0) | (lo > 1.0)
    c_lo, c_hi = _domain(a, -1.0, 1.0, flags)
    r_lo = np.clip(_down_libm(np.arccos(c_hi)), 0.0, _PI_HI)
    r_hi = np.clip(_up_libm(np.arccos(c_lo)), 0.0, _PI_HI)
    return _empty_to_whole((r_lo, r_hi), empty)


def atan(a: Pair) -> Pair:
    return _increasing(np.arctan, a, -_HALF_PI_HI, _HALF_PI_HI)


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
    lo, hi = _both(*a)
    with np.errstate(over="ignore"):
        fl, fh = fn(lo), fn(hi)
    straddle = (lo <= 0) & (hi >= 0)
    small = np.where(straddle, floor_value, np.maximum(_down_libm(np.minimum(fl, fh)), floor_value))
    return small, _up_libm(np.maximum(fl, fh))


def cosh(a: Pair) -> Pair:
    return _even_min_at_zero(np.cosh, a, 1.0)


def fabs(a: Pair) -> Pair:
    lo, hi = _both(*a)
    straddle = (lo < 0) & (hi > 0)
    small = np.where(straddle, 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return small, np.maximum(np.abs(lo), np.abs(hi))


def hypot(a: Pair, b: Pair) -> Pair:
    x, y = fabs(a), fabs(b)
    with np.errstate(over="ignore"):
        return np.maximum(_down_libm(np.hypot(x[0], y[0])), 0.0), _up_libm(np.hypot(x[1], y[1]))


def fmin(a: Pair, b: Pair) -> Pair:
    return np.minimum(a[0], b[0]), np.minimum(a[1], b[1])


def fmax(a: Pair, b: Pair) -> Pair:
    return np.maximum(a[0], b[0]), np.maximum(a[1], b[1])


# ------------------------------------------------------------------------------ powers
def _int_power(a: Pair, n: int, flags: Flags) -> Pair:
    """x**n for an integer n, by monotonicity: x**n is monotone on any interval that does not
    hold 0, and an even power straddling 0 has its minimum 0 there. A negative power is
    evaluated directly (not as 1 / x**-n, whose denominator may underflow to 0) and is
    undefined where the interval holds 0."""
    if n == 0:
        one = np.ones_like(np.asarray(a[0], float))
        return one, one
    lo, hi = _both(*a)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        pl, ph = lo**n, hi**n  # libm pow: < 1 ulp; the widening leaves room to spare
    k = float(2 * abs(n) + LIBM_ULPS)
    r_lo = _widen_down(np.minimum(pl, ph), k)
    r_hi = _widen_up(np.maximum(pl, ph), k)
    if n % 2 == 0:
        r_lo = np.where((lo < 0) & (hi > 0), 0.0, np.maximum(r_lo, 0.0))
    if n > 0:
        return r_lo, r_hi
    has_zero = (lo <= 0) & (hi >= 0)
    flags.undefined = flags.undefined | has_zero
    return np.where(has_zero, -INF, r_lo), np.where(has_zero, INF, r_hi)


def pow_(a: Pair, b: Pair, flags: Flags) -> Pair:
    """a**b: integer exponents exactly by case; otherwise a > 0 by the four corners."""
    blo, bhi = np.asarray(b[0], float), np.asarray(b[1], float)
    if blo.ndim == 0 and bhi.ndim == 0 and blo == bhi and float(blo).is_integer() \
            and abs(float(blo)) <= 64:
        return _int_power(a, int(blo), flags)
    lo, hi = _both(*a)
    positive_exp = np.asarray(blo > 0)
    base_ok = (lo > 0) | ((lo >= 0) & positive_exp)
    flags.undefined = flags.undefined | (~base_ok)
    base = (np.maximum(lo, 0.0), hi)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        c = [base[i] ** b[j] for i in (0, 1) for j in (0, 1)]
    lo_r = np.minimum(np.minimum(c[0], c[1]), np.minimum(c[2], c[3]))
    hi_r = np.maximum(np.maximum(c[0], c[1]), np.maximum(c[2], c[3]))
    bad = ~base_ok | np.isnan(lo_r) | np.isnan(hi_r)
    return np.where(bad, -INF, np.maximum(_down_libm(lo_r), 0.0)), np.where(bad, INF, _up_libm(hi_r))


# ------------------------------------------------------------------------ trigonometry
def _holds_point(lo: Array, hi: Array, phase: float, period: float) -> Array:
    """Whether [lo, hi] may hold phase + k * period for an integer k (erring towards yes).

    For |lo|, |hi| <= _BIG_ANGLE the rounding in t (and in the float phase and period) stays
    below 1e-10 periods, so the slack of 1e-9 periods never misses a real extremum or pole.
    """
    t_lo = (lo - phase) / period
    t_hi = (hi - phase) / period
    return np.floor(t_hi + SLACK) >= np.ceil(t_lo - SLACK)


def _periodic(fn, a: Pair, max_phase: float, min_phase: float) -> Pair:
    """sin or cos: monotone between extrema; an extremum inside the interval sets the bound."""
    lo, hi = _both(*a)
    wide = ~np.isfinite(lo) | ~np.isfinite(hi) | (hi - lo >= 2 * np.pi) | \
        (np.abs(lo) > _BIG_ANGLE) | (np.abs(hi) > _BIG_ANGLE)
    safe_lo, safe_hi = np.where(wide, 0.0, lo), np.where(wide, 0.0, hi)
    fl, fh = fn(safe_lo), fn(safe_hi)
    has_max = wide | _holds_point(safe_lo, safe_hi, max_phase, 2 * np.pi)
    has_min = wide | _holds_point(safe_lo, safe_hi, min_phase, 2 * np.pi)
    r_hi = np.where(has_max, 1.0, np.minimum(_up_libm(np.maximum(fl, fh)), 1.0))
    r_lo = np.where(has_min, -1.0, np.maximum(_down_libm(np.minimum(fl, fh)), -1.0))
    return r_lo, r_hi


def sin(a: Pair) -> Pair:
    return _periodic(np.sin, a, np.pi / 2, -np.pi / 2)


def cos(a: Pair) -> Pair:
    return _periodic(np.cos, a, 0.0, np.pi)


def tan(a: Pair, flags: Flags) -> Pair:
    """tan is increasing between its poles; a pole inside the interval makes it unbounded."""
    lo, hi = _both(*a)
    wide = ~np.isfinite(lo) | ~np.isfinite(hi) | (hi - lo >= np.pi) | \
        (np.abs(lo) > _BIG_ANGLE) | (np.abs(hi) > _BIG_ANGLE)
    safe_lo, safe_hi = np.where(wide, 0.0, lo), np.where(wide, 0.0, hi)
    pole = wide | _holds_point(safe_lo, safe_hi, np.pi / 2, np.pi)
    flags.undefined = flags.undefined | (pole)
    r_lo, r_hi = _down_libm(np.tan(safe_lo)), _up_libm(np.tan(safe_hi))
    return np.where(pole, -INF, r_lo), np.where(pole, INF, r_hi)


def atan2(y: Pair, x: Pair, flags: Flags | None = None) -> Pair:
    """Angle of (x, y): corner angles unless the box meets the origin or crosses the cut.

    The angle jumps from -pi to pi where y reaches 0 from below with x < 0, and every angle
    meets at the origin; such boxes are marked in ``flags.jump`` (a mean-value bound from the
    bounded derivative would miss the jump). y = 0 itself has angle pi (0 is +0 in the reals).
    """
    ylo, yhi = _both(*y)
    xlo, xhi = _both(*x)
    ylo, xlo = np.broadcast_arrays(ylo + 0.0, xlo + 0.0)  # + 0.0 turns -0.0 into +0.0
    yhi, xhi = np.broadcast_arrays(yhi + 0.0, xhi + 0.0)
    cut = (xlo < 0) & (ylo < 0) & (yhi >= 0)
    origin = (xlo <= 0) & (xhi >= 0) & (ylo <= 0) & (yhi >= 0)
    ends = (xlo, xhi, ylo, yhi)
    if flags is not None:
        flags.jump = flags.jump | cut | origin | np.any([np.isnan(e) for e in ends], axis=0)
    whole = cut | origin | ~np.all([np.isfinite(e) for e in ends], axis=0)
    c = [np.arctan2(yy, xx) for yy in (ylo, yhi) for xx in (xlo, xhi)]
    lo = np.maximum(_down_libm(np.minimum(np.minimum(c[0], c[1]), np.minimum(c[2], c[3]))), -_PI_HI)
    hi = np.minimum(_up_libm(np.maximum(np.maximum(c[0], c[1]), np.maximum(c[2], c[3]))), _PI_HI)
    return np.where(whole, -_PI_HI, lo), np.where(whole, _PI_HI, hi)


# ------------------------------------------------------------------- steps and logic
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


def lt(a: Pair, b: Pair, flags: Flags) -> Pair:
    return _truth(a[1] < b[0], a[0] >= b[1], flags)


def le(a: Pair, b: Pair, flags: Flags) -> Pair:
    return _truth(a[1] <= b[0], a[0] > b[1], flags)


def eq(a: Pair, b: Pair, flags: Flags) -> Pair:
    point = (a[0] == a[1]) & (b[0] == b[1]) & (a[0] == b[0])
    return _truth(point, (a[1] < b[0]) | (a[0] > b[1]), flags)


def ne(a: Pair, b: Pair, flags: Flags) -> Pair:
    lo, hi = eq(a, b, flags)
    return 1.0 - hi, 1.0 - lo


def not_(a: Pair, flags: Flags) -> Pair:
    return _truth(zero(a), nonzero(a), flags)


def and_(a: Pair, b: Pair, flags: Flags) -> Pair:
    return _truth(nonzero(a) & nonzero(b), zero(a) | zero(b), flags)


def or_(a: Pair, b: Pair, flags: Flags) -> Pair:
    return _truth(nonzero(a) | nonzero(b), zero(a) & zero(b), flags)


def select(c: Pair, a: Pair, b: Pair, flags: Flags) -> Pair:
    """if_else(c, a, b) as one operation: the taken branch, or the hull of both if undecided."""
    yes, no = nonzero(c), zero(c)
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
