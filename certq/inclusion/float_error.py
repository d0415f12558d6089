"""Error rules: how far one operation's float result may lie from its real result.

For a tape node r = op(a, b) the walker (:mod:`certq.inclusion.float_bound`) knows, over a
box, intervals V that hold both the real and the float value of every operand and of r, and
bounds e on |a~ - a| and |b~ - b| (a~ the float value, a the real one). A rule returns
e_r >= |r~ - r|: the operands' errors carried through the operation (by a bound of its
derivative over V, a Lipschitz constant or a Hoelder bound) plus the error of the float
operation itself, which is half an ulp of the result for the correctly rounded IEEE
operations (+ - * / sqrt) and ``LIBM_ULPS`` ulps for library functions, the assumption the
interval rules make (:mod:`certq.inclusion.interval`). Every sum and product is rounded up.

A rule is called with ``(v, e, out)``: the operands' intervals, their errors, the result's
interval. It may return inf where it has no bound (a step, a comparison, an undecided
selection): where the operands' bounds are finite the walker caps every bound by the width of
V_r, which bounds |r~ - r| for every operation since both values lie in V_r. An operand bound
of inf means the operand may be inf or NaN in floats.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from certq.inclusion.interval import (INF, LIBM_ULPS, MAX, PI_HI, Array, Pair, down, nonzero,
                                      up, zero)

ErrorRule = Callable[[Sequence[Pair], Sequence[Array], Pair], Array]
"""(operand intervals, operand errors, result interval) -> bound on the result's error."""

TINY = 5e-324  # the smallest subnormal: no rounding error of an IEEE operation exceeds it
_BELOW_MAX = np.nextafter(MAX, 0.0)  # same spacing as MAX, whose next float is inf
_ERF_SLOPE = 1.13  # above sup |erf'| = 2 / sqrt(pi) = 1.1283...


# ------------------------------------------------------------------------------ helpers
def magnitude(v: Pair) -> Array:
    """The largest |value| of an interval."""
    return np.maximum(np.abs(v[0]), np.abs(v[1]))


def least_magnitude(v: Pair) -> Array:
    """The smallest |value| of an interval (0 if it holds 0)."""
    lo, hi = v
    return np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))


def _ulp(out: Pair) -> Array:
    """The float spacing at the largest magnitude of ``out``: no float of the interval has a
    larger gap to its neighbours."""
    return np.spacing(np.minimum(magnitude(out), _BELOW_MAX))


def rounded(out: Pair) -> Array:
    """The error of one correctly rounded operation whose float result lies in ``out``: half
    an ulp, and at least the smallest subnormal (half of it is not a float)."""
    return np.maximum(0.5 * _ulp(out), TINY)


def library(out: Pair) -> Array:
    """The error of a library function whose float result lies in ``out``: LIBM_ULPS ulps.

    Exact without rounding: LIBM_ULPS is 8 and a spacing a power of two, at most 2^971."""
    return LIBM_ULPS * _ulp(out)


def total(*terms: Array) -> Array:
    """The sum of non-negative terms, rounded up."""
    s = terms[0]
    for t in terms[1:]:
        s = up(s + t)
    return s


def times(m: Array, e: Array) -> Array:
    """m * e rounded up for m, e >= 0: 0 where e is 0, or m is 0 and e finite; inf where e is
    (an operand without a finite bound may be inf or NaN in floats, and 0 * inf is NaN)."""
    return np.where(np.isinf(e), INF, np.where((m == 0) | (e == 0), 0.0, up(m * e)))


def _over(num: Array, den: Array) -> Array:
    """num / den rounded up for num >= 0, den a lower bound; inf where den is not positive."""
    return np.where(den > 0, up(num / np.where(den > 0, den, 1.0)), INF)


def _sqrt_down(x: Array) -> Array:
    return np.maximum(down(np.sqrt(np.maximum(x, 0.0))), 0.0)


def _sqrt_up(x: Array) -> Array:
    return up(np.sqrt(x))


# --------------------------------------------------------------------------- arithmetic
def add(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """a +- b: the errors add, plus one rounding."""
    return total(e[0], e[1], rounded(out))


def mul(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """a~ b~ - a b = a~ (b~ - b) + b (a~ - a): |a~| e_b + |b| e_a, plus one rounding."""
    return total(times(magnitude(v[0]), e[1]), times(magnitude(v[1]), e[0]), rounded(out))


def div(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """a~/b~ - a/b = (a~ - a)/b~ + (a/b)(b - b~)/b~: (e_a + |a/b| e_b) / min|b|, plus one
    rounding; no bound where the divisor's interval holds 0."""
    carried = total(e[0], times(magnitude(out), e[1]))
    return total(_over(carried, least_magnitude(v[1])), rounded(out))


def inv(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """1/b: div with an exact numerator."""
    return div(((1.0, 1.0), v[0]), (np.zeros(()), e[0]), out)


def exact(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """-a, |a|: exact float operations that are 1-Lipschitz."""
    return e[0]


def twice(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """2a: exact in floats (an overflow leaves V unbounded, where the walker gives inf)."""
    return 2.0 * e[0]


def sq(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """a~ a~ - a a = (a~ - a)(a~ + a): 2 max|a| e_a, plus one rounding (CasADi computes x*x)."""
    return total(times(2.0 * magnitude(v[0]), e[0]), rounded(out))


def lipschitz_max(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """fmin, fmax: exact in floats, 1-Lipschitz in the largest of the operands' changes."""
    return np.maximum(e[0], e[1])


# ----------------------------------------------------------------- elementary functions
def _smooth(slope: Callable[[Pair, Pair], Array],
            holder: Callable[[Array], Array] | None = None,
            own: Callable[[Pair], Array] = library) -> ErrorRule:
    """The rule of a function f of one operand: sup|f'| over V_a times e_a (or a Hoelder bound
    of f, where smaller), plus the function's own error ``own`` (libm's by default)."""

    def rule(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
        carried = times(slope(v[0], out), e[0])
        if holder is not None:
            carried = np.minimum(carried, holder(e[0]))
        return total(carried, own(out))

    rule.__doc__ = slope.__doc__
    return rule


def _slope_one(a: Pair, out: Pair) -> Array:
    """atan, asinh: |f'| <= 1."""
    return np.ones(())


def _slope_exp(a: Pair, out: Pair) -> Array:
    """exp: f' = f <= max of the result."""
    return magnitude(out)


def _slope_expm1(a: Pair, out: Pair) -> Array:
    """expm1: f' = f + 1."""
    return up(out[1] + 1.0)


def _slope_sinh(a: Pair, out: Pair) -> Array:
    """sinh: f' = cosh = sqrt(1 + sinh^2) <= 1 + |sinh|."""
    return up(magnitude(out) + 1.0)


def _slope_cosh(a: Pair, out: Pair) -> Array:
    """cosh: |f'| = |sinh| <= cosh."""
    return magnitude(out)


def _slope_trig(a: Pair, out: Pair) -> Array:
    """sin, cos: |f'| = sqrt(1 - f^2) <= sqrt(1 - min|f|^2).

    d = down(m m) <= m^2 needs no rounding in 1 - d: it is exact for d >= 1/2 (Sterbenz), and
    for d < 1/2 its nearest rounding is at most 2^-54 below, which moves the root, at least
    sqrt(1/2), by at most 0.71 * 2^-54; _sqrt_up puts its result at least half an ulp
    (2^-54) above the root of what it is given."""
    m = np.minimum(least_magnitude(out), 1.0)
    return np.minimum(_sqrt_up(1.0 - down(m * m)), 1.0)


def _slope_tanh(a: Pair, out: Pair) -> Array:
    """tanh: f' = 1 - f^2 <= 1 - min|f|^2."""
    m = np.minimum(least_magnitude(out), 1.0)
    return np.minimum(up(1.0 - down(m * m)), 1.0)


def _slope_tan(a: Pair, out: Pair) -> Array:
    """tan: f' = 1 + f^2, rounded up by one up(): for floats a >= 0 and a real p >= 0,
    up(a + fl(p)) >= a + p, as fl(p) is at most half an ulp of fl(p) below p, the sum's
    rounding at most half an ulp of the sum, and up() adds a whole one."""
    m = magnitude(out)
    return up(1.0 + m * m)


def _slope_log(a: Pair, out: Pair) -> Array:
    """log: f' = 1/x <= 1/min x."""
    return _over(np.ones(()), a[0])


def _slope_log1p(a: Pair, out: Pair) -> Array:
    """log1p: f' = 1/(1 + x)."""
    return _over(np.ones(()), down(1.0 + a[0]))


def _slope_asin(a: Pair, out: Pair) -> Array:
    """asin, acos: |f'| = 1/sqrt(1 - x^2) <= 1/sqrt(1 - max|x|^2).

    The denominator needs no rounding of 1 - up(m m), as in :func:`_slope_trig` mirrored:
    exact from 1/2 on, at most 2^-54 above below it, which _sqrt_down's half ulp covers."""
    m = magnitude(a)
    return _over(np.ones(()), _sqrt_down(1.0 - up(m * m)))


def _slope_acosh(a: Pair, out: Pair) -> Array:
    """acosh: f' = 1/sqrt(x^2 - 1) <= 1/sqrt((min x - 1)(min x + 1))."""
    return _over(np.ones(()), _sqrt_down(_square_minus_one_down(a[0])))


def _square_minus_one_down(x: Array) -> Array:
    """A lower bound of max(x^2 - 1, 0), as (x - 1)(x + 1).

    x - 1 needs no rounding: it is exact for x < 2^53 (x and 1 are multiples of x's spacing,
    as is the result), and beyond it rounds to x at most while down(x + 1) <= x - 2."""
    return down(np.maximum(x - 1.0, 0.0) * down(x + 1.0))


def _slope_atanh(a: Pair, out: Pair) -> Array:
    """atanh: f' = 1/(1 - x^2) <= 1/(1 - max|x|^2).

    1 - up(m m) needs no rounding: exact from 1/2 on; below, it rounds up by at most 2^-54,
    of which up(m m) >= m^2 + 2^-55 returns half where the quotient nears 2, and the
    quotient's up() (2^-52 on [1, 2)) covers the rest."""
    m = magnitude(a)
    return _over(np.ones(()), 1.0 - up(m * m))


def _slope_erf(a: Pair, out: Pair) -> Array:
    """erf: f' = 2/sqrt(pi) exp(-x^2) <= 2/sqrt(pi)."""
    return np.full((), _ERF_SLOPE)


def _slope_sqrt(a: Pair, out: Pair) -> Array:
    """sqrt: f' = 1/(2 sqrt x) (sqrt itself is correctly rounded)."""
    return _over(np.full((), 0.5), _sqrt_down(a[0]))


def _holder_sqrt(e: Array) -> Array:
    """|sqrt x - sqrt y| <= sqrt|x - y|."""
    return _sqrt_up(e)


def _holder_asin(e: Array) -> Array:
    """|asin x - asin y| <= acos(1 - |x - y|) = 2 asin(sqrt(|x - y|/2)) <= pi sqrt(|x - y|/2):
    the integral of 1/sqrt(1 - t^2), even and growing in |t|, over an interval of fixed length
    is largest at an end of [-1, 1], and asin z <= pi z / 2 on [0, 1] (asin is convex there).

    The product needs no up(): up(0.5 e) and _sqrt_up put the root a relative ulp above
    sqrt(e/2), at least what the product's rounding takes, and PI_HI is above pi."""
    return PI_HI * _sqrt_up(up(0.5 * e))


def _holder_acosh(e: Array) -> Array:
    """|acosh x - acosh y| <= acosh(1 + |x - y|) <= sqrt(2 |x - y|): acosh' decreases, and
    d = cosh y - 1 = 2 sinh(y/2)^2 gives sqrt(2d) = 2 sinh(y/2) >= y = acosh(1 + d)."""
    return _sqrt_up(2.0 * e)


exp = _smooth(_slope_exp)
expm1 = _smooth(_slope_expm1)
log = _smooth(_slope_log)
log1p = _smooth(_slope_log1p)
sin_cos = _smooth(_slope_trig)
tan = _smooth(_slope_tan)
asin_acos = _smooth(_slope_asin, _holder_asin)
atan_asinh = _smooth(_slope_one)
sinh = _smooth(_slope_sinh)
cosh = _smooth(_slope_cosh)
tanh = _smooth(_slope_tanh)
acosh = _smooth(_slope_acosh, _holder_acosh)
atanh = _smooth(_slope_atanh)
erf = _smooth(_slope_erf)
sqrt = _smooth(_slope_sqrt, _holder_sqrt, own=rounded)


def hypot(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """| |p~| - |p| | <= |p~ - p| <= e_a + e_b (the triangle inequality), plus libm's error."""
    return total(e[0], e[1], library(out))


def atan2(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """The angle's gradient has norm 1/|p|: (e_y + e_x) / min|p| on a box that misses the
    origin and the cut (y = 0, x <= 0), where the angle is smooth; no bound elsewhere."""
    (ylo, yhi), (xlo, _) = v
    smooth = (xlo > 0) | (ylo > 0) | (yhi < 0)
    radius = _sqrt_down(_sum_of_squares_down(least_magnitude(v[1]), least_magnitude(v[0])))
    carried = _over(total(e[0], e[1]), radius)
    return np.where(smooth, total(carried, library(out)), INF)


def _sum_of_squares_down(x: Array, y: Array) -> Array:
    """A lower bound of x^2 + y^2 (inf rounds to MAX): for floats a >= 0 and a real p >= 0,
    down(a + fl(p)) <= a + p (:func:`_slope_tan`'s argument mirrored), so y^2 needs no down."""
    return down(down(x * x) + y * y)


# ------------------------------------------------------------------------------ powers
def _integer_exponent(b: Pair) -> int | None:
    """The exponent when it is one small integer for every box (then the interval rule and
    this one take x**n by cases, negative bases included)."""
    lo, hi = np.asarray(b[0], float), np.asarray(b[1], float)
    if lo.ndim == 0 and hi.ndim == 0 and lo == hi and float(lo).is_integer() \
            and abs(float(lo)) <= 64:
        return int(lo)
    return None


def _power_bound(x: Array, k: int, step: Callable[[Array], Array]) -> Array:
    """x**k for x >= 0 and an integer k >= 0 by squaring, each product rounded by ``step``."""
    result, base = np.ones_like(np.asarray(x, float)), x
    while k:
        if k & 1:
            result = step(result * base)
        k >>= 1
        if k:
            base = step(base * base)
    return result


def _down_positive(x: Array) -> Array:
    return np.maximum(down(x), 0.0)


def _integer_slope(a: Pair, n: int) -> Array:
    """sup |n x^(n-1)| over the interval a."""
    if n == 0:
        return np.zeros(())
    if n > 0:  # n P needs no up(): P's first product is up(b) > b (1 + 2^-53) of a float b
        return n * _power_bound(magnitude(a), n - 1, up)  # and fl(n P) >= n P / (1 + 2^-53)
    return _over(np.full((), float(-n)), _power_bound(least_magnitude(a), 1 - n, _down_positive))


def power(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """a**b (CasADi calls std::pow for pow and constpow): the mean value theorem on the box,
    with |d/da| = |b| a**b / a and |d/db| = a**b |log a|, |log a| <= max(a - 1, 1/a - 1); for
    an integer exponent |n x^(n-1)|; plus libm's error. No bound where a base of 0 meets a
    non-integer exponent (the interval rule has marked a negative base undefined)."""
    a, b = v
    n = _integer_exponent(b)
    if n is not None:
        return total(times(_integer_slope(a, n), e[0]), library(out))
    f, lo = magnitude(out), a[0]
    d_base = _scaled_ratio(magnitude(b), f, lo)
    d_exponent = times(f, _log_bound(lo, a[1]))
    carried = total(times(d_base, e[0]), times(d_exponent, e[1]))
    return np.where(lo > 0, total(carried, library(out)), INF)


def _scaled_ratio(s: Array, f: Array, lo: Array) -> Array:
    """s f / lo rounded up, for s, f >= 0 (inf where lo is not positive)."""
    return up(s * _over(f, lo))


def _log_bound(lo: Array, hi: Array) -> Array:
    """max(hi - 1, 1/lo - 1, 0) rounded up, which is >= |log a| on [lo, hi].

    t - 1 needs no rounding for t = _over(1, lo): t lies at least half the spacing below t
    above 1/lo, and t - 1 < t rounds by at most that much (where t < 1 the term is negative,
    as 1/lo - 1 is, and the bound takes another)."""
    return np.maximum(np.maximum(up(hi - 1.0), _over(np.ones(()), lo) - 1.0), 0.0)


# ------------------------------------------------------------------ jumps and selections
def width_only(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """Steps, comparisons and logic: no bound but the width of the result (which is 0 where
    the result is one value, e.g. a decided comparison or a floor that does not change)."""
    return np.full((), INF)


def select(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """c ? a : b: the taken branch's error where the condition is decided (CasADi adds the
    untaken half, an exact 0), no bound where it is not."""
    c = v[0]
    return np.where(nonzero(c), e[1], np.where(zero(c), e[2], INF))


def if_else_zero(v: Sequence[Pair], e: Sequence[Array], out: Pair) -> Array:
    """c ? a : 0."""
    return select((v[0], v[1], (0.0, 0.0)), (np.zeros(()), e[1], np.zeros(())), out)
