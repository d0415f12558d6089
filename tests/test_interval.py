"""The interval rules of certq.inclusion (interval, arithmetic, elementary, steps) against
mpmath at 60 digits: the libm error budget, special-value tables (infinite ends, signed zeros,
zero divisors), rounding edges of the trigonometric functions, integer powers, atan2 and its
cut, selections, broadcasting and tightness."""

from __future__ import annotations

from functools import lru_cache
from typing import Callable

import mpmath as mp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.special import erf as scipy_erf

from certq.inclusion import arithmetic as ar, elementary as el, interval as iv, steps as sp
from certq.inclusion.ops import OPERATIONS, code

mp.mp.dps = 60
MAX = float(np.finfo(float).max)
INF = float("inf")
BEYOND = mp.mpf(2) ** 1025  # a real number past the float range: stands for an infinite end
FAST, SLOW = 300, 3000


def sweep(n: int):
    """Hypothesis settings of a sweep: reproducible (CI) and without a deadline."""
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def ulp(v: mp.mpf) -> mp.mpf:
    """The float spacing at an exact value (the smallest subnormal at 0)."""
    f = abs(float(v)) if abs(v) <= MAX else MAX
    return mp.mpf(float(np.spacing(f))) if f > 0 else mp.mpf(5e-324)


def contains(lo: float, hi: float, v: mp.mpf) -> bool:
    return mp.mpf(float(lo)) <= v <= mp.mpf(float(hi))


# -------------------------------------------------------------- the libm error budget
def _hard_points(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Points where float64 libraries are least accurate: near multiples of pi/2 (argument
    reduction), near overflow and underflow, near 1 for log, near +-1 for the inverses."""
    k = rng.integers(1, 636_000, 400)
    trig = np.concatenate([[float(j * mp.pi / 2) for j in k], [float(j * mp.pi / 4) for j in k],
                           rng.uniform(-1e6, 1e6, 400), 10.0 ** rng.uniform(-300, 0, 100)])
    one = 1 + np.arange(-60, 61) * 2.0**-53
    tiny = np.concatenate([10.0 ** rng.uniform(-308, -1, 200), [5e-324, 1e-310, 2.2e-308]])
    near1 = np.concatenate([1 - np.arange(1, 60) * 2.0**-53, 1 - 10.0 ** rng.uniform(-15, 0, 100)])
    return {
        "sin": trig, "cos": trig, "tan": trig,
        "exp": np.concatenate([rng.uniform(-745, 709.78, 400), -708.4 - rng.uniform(0, 37, 50),
                               709.78 - 10.0 ** -rng.uniform(0, 12, 50), tiny]),
        "expm1": np.concatenate([rng.uniform(-40, 709.7, 300), tiny, -tiny]),
        "log": np.concatenate([one, 10.0 ** rng.uniform(-308, 308, 300), tiny]),
        "log1p": np.concatenate([tiny, -tiny, -near1, 10.0 ** rng.uniform(-5, 300, 200)]),
        "arctan": np.concatenate([rng.normal(0, 3, 300), 10.0 ** rng.uniform(-300, 300, 200)]),
        "arcsin": np.concatenate([near1, -near1, tiny, rng.uniform(-1, 1, 200)]),
        "arccos": np.concatenate([near1, -near1, tiny, rng.uniform(-1, 1, 200)]),
        "sinh": np.concatenate([rng.uniform(-710, 710, 300), tiny, rng.uniform(-2, 2, 100)]),
        "cosh": np.concatenate([rng.uniform(-710, 710, 300), rng.uniform(-2, 2, 100)]),
        "tanh": np.concatenate([rng.uniform(-20, 20, 300), tiny, -tiny]),
        "arcsinh": np.concatenate([10.0 ** rng.uniform(-300, 300, 300), rng.uniform(-2, 2, 100)]),
        "arccosh": np.concatenate([2 - near1, 10.0 ** rng.uniform(0, 300, 200)]),
        "arctanh": np.concatenate([near1, -near1, tiny, rng.uniform(-1, 1, 100)]),
        "erf": np.concatenate([rng.uniform(-6, 6, 300), tiny, -tiny, rng.uniform(-1, 1, 100)]),
    }


_LIBM: dict[str, tuple[Callable, Callable]] = {
    "sin": (np.sin, mp.sin), "cos": (np.cos, mp.cos), "tan": (np.tan, mp.tan),
    "exp": (np.exp, mp.exp), "expm1": (np.expm1, mp.expm1), "log": (np.log, mp.log),
    "log1p": (np.log1p, mp.log1p), "arctan": (np.arctan, mp.atan),
    "arcsin": (np.arcsin, mp.asin), "arccos": (np.arccos, mp.acos), "sinh": (np.sinh, mp.sinh),
    "cosh": (np.cosh, mp.cosh), "tanh": (np.tanh, mp.tanh), "arcsinh": (np.arcsinh, mp.asinh),
    "arccosh": (np.arccosh, mp.acosh), "arctanh": (np.arctanh, mp.atanh),
    "erf": (scipy_erf, mp.erf),
}


def _max_ulp_error(values: np.ndarray, exact: list[mp.mpf]) -> float:
    worst = 0.0
    for y, e in zip(values, exact):
        if abs(e) > MAX:  # overflow to inf is the right answer
            assert y == np.sign(float(mp.sign(e))) * INF
            continue
        worst = max(worst, float(abs(mp.mpf(float(y)) - e) / ulp(e)))
    return worst


@pytest.mark.parametrize("name", sorted(_LIBM))
def test_libm_within_budget(name: str) -> None:
    """The widening by LIBM_ULPS assumes library errors of at most LIBM_ULPS / 2 ulp (the
    other half covers the spacing changing between the result and the exact value); check it
    on this machine, through numpy's contiguous (SIMD) and strided loops."""
    fn, exact_fn = _LIBM[name]
    x = _hard_points(np.random.default_rng(1))[name]
    exact = [exact_fn(mp.mpf(float(v))) for v in x]
    with np.errstate(over="ignore"):
        contiguous = fn(x)
        strided = fn(np.repeat(x, 2)[::2])
    for values in (contiguous, strided):
        assert _max_ulp_error(values, exact) <= iv.LIBM_ULPS / 2


def test_libm_budget_binary() -> None:
    rng = np.random.default_rng(2)
    a = rng.normal(size=600) * 10.0 ** rng.uniform(-150, 150, 600)
    b = rng.normal(size=600) * 10.0 ** rng.uniform(-150, 150, 600)
    hyp = [mp.hypot(mp.mpf(float(u)), mp.mpf(float(v))) for u, v in zip(a, b)]
    ang = [mp.atan2(mp.mpf(float(u)), mp.mpf(float(v))) for u, v in zip(a, b)]
    assert _max_ulp_error(np.hypot(a, b), hyp) <= iv.LIBM_ULPS / 2
    assert _max_ulp_error(np.arctan2(a, b), ang) <= iv.LIBM_ULPS / 2
    base, expo = 10.0 ** rng.uniform(-5, 5, 600), rng.uniform(-60, 60, 600)
    pw = [mp.power(mp.mpf(float(u)), mp.mpf(float(v))) for u, v in zip(base, expo)]
    with np.errstate(over="ignore", under="ignore"):
        assert _max_ulp_error(np.power(base, expo), pw) <= iv.LIBM_ULPS / 2


# ----------------------------------------------------- special-value tables (exact)
_ENDS = [-INF, -MAX, -1e300, -2.5, -1.0, -5e-324, -0.0, 0.0, 5e-324, 1.0, 2.5, 1e300, MAX, INF]
_PAIR_ENDS = [-INF, -MAX, -2.5, -5e-324, -0.0, 0.0, 1.0, MAX, INF]


def _boxes(ends: list[float]) -> list[tuple[float, float]]:
    return [(a, b) for i, a in enumerate(ends) for b in ends[i:] if not (a == b and abs(a) == INF)]


_BOXES, _PAIR_BOXES = _boxes(_ENDS), _boxes(_PAIR_ENDS)


def _real(v: float) -> mp.mpf:
    return BEYOND * int(np.sign(v)) if abs(v) == INF else mp.mpf(v)


def _inside(box: tuple[float, float]) -> list[mp.mpf]:
    """Real points of a box: its ends (infinite ones past the float range) and a middle."""
    lo, hi = _real(box[0]), _real(box[1])
    if abs(box[0]) == INF or abs(box[1]) == INF:
        mid = mp.mpf(0) if box[0] == -box[1] else (hi - 1 if box[0] == -INF else lo + 1)
    else:
        mid = (lo + hi) / 2
    return [lo, mid, hi]


def _defined(ok: bool, value: Callable[[], mp.mpf]) -> mp.mpf | None:
    return value() if ok else None


def _truth(b: bool) -> mp.mpf:
    return mp.mpf(int(b))


# The exact referee of each operation; its interval rule (and whether that takes Flags) is the
# one the operation registry gives the evaluators.
_UNARY_EXACT: dict[str, Callable] = {
    "neg": lambda x: -x, "twice": lambda x: 2 * x, "sq": lambda x: x * x, "fabs": abs,
    "exp": mp.exp, "expm1": mp.expm1, "atan": mp.atan, "sinh": mp.sinh, "cosh": mp.cosh,
    "tanh": mp.tanh, "asinh": mp.asinh, "erf": mp.erf, "sin": mp.sin, "cos": mp.cos,
    "sqrt": lambda x: _defined(x >= 0, lambda: mp.sqrt(x)),
    "inv": lambda x: _defined(x != 0, lambda: 1 / x),
    "log": lambda x: _defined(x > 0, lambda: mp.log(x)),
    "log1p": lambda x: _defined(x > -1, lambda: mp.log1p(x)),
    "asin": lambda x: _defined(abs(x) <= 1, lambda: mp.asin(x)),
    "acos": lambda x: _defined(abs(x) <= 1, lambda: mp.acos(x)),
    "acosh": lambda x: _defined(x >= 1, lambda: mp.acosh(x)),
    "atanh": lambda x: _defined(abs(x) < 1, lambda: mp.atanh(x)),
    "tan": mp.tan, "floor": mp.floor, "ceil": mp.ceil, "sign": mp.sign,
    "not": lambda x: _truth(x == 0),
}
_BINARY_EXACT: dict[str, Callable] = {
    "add": lambda x, y: x + y, "sub": lambda x, y: x - y, "mul": lambda x, y: x * y,
    "fmin": min, "fmax": max, "div": lambda x, y: _defined(y != 0, lambda: x / y),
    "hypot": mp.hypot, "atan2": lambda y, x: mp.mpf(0) if x == y == 0 else mp.atan2(y, x),
    "lt": lambda x, y: _truth(x < y), "le": lambda x, y: _truth(x <= y),
    "eq": lambda x, y: _truth(x == y), "ne": lambda x, y: _truth(x != y),
    "and": lambda x, y: _truth(x != 0 and y != 0),
    "or": lambda x, y: _truth(x != 0 or y != 0),
}


def _call(name: str, args: list, flags: iv.Flags):
    """The registered numpy rule of the operation ``name`` on ``args``."""
    op = OPERATIONS[code(name)]
    with np.errstate(all="ignore"):  # the table is full of 0 * inf and inf - inf
        return op.rule(*args, flags) if op.flagged else op.rule(*args)


@lru_cache(maxsize=None)
def _exact_cached(name: str, point: tuple) -> mp.mpf | None:
    table = _UNARY_EXACT if len(point) == 1 else _BINARY_EXACT
    return table[name](*point)


@pytest.mark.parametrize("name", sorted(_UNARY_EXACT))
def test_unary_special_values(name: str) -> None:
    """Every box between special ends (infinite, huge, signed zeros, subnormals)."""
    lo = np.array([b[0] for b in _BOXES])
    hi = np.array([b[1] for b in _BOXES])
    flags = iv.Flags()
    r_lo, r_hi = np.broadcast_arrays(*_call(name, [(lo, hi)], flags))
    undefined = np.broadcast_to(flags.undefined, lo.shape)
    for k, box in enumerate(_BOXES):
        for x in _inside(box):
            v = _exact_cached(name, (x,))
            if v is None:
                assert undefined[k], (name, box, x)
            else:
                assert contains(r_lo[k], r_hi[k], v), (name, box, x, v, r_lo[k], r_hi[k])


@pytest.mark.parametrize("name", sorted(_BINARY_EXACT))
def test_binary_special_values(name: str) -> None:
    """Every pair of boxes between special ends: 0 * inf, inf - inf, 0 in divisors, ..."""
    a = np.array([b for b in _PAIR_BOXES for _ in _PAIR_BOXES])
    b = np.array([c for _ in _PAIR_BOXES for c in _PAIR_BOXES])
    flags = iv.Flags()
    r = _call(name, [(a[:, 0], a[:, 1]), (b[:, 0], b[:, 1])], flags)
    r_lo, r_hi = np.broadcast_arrays(*r)
    undefined = np.broadcast_to(flags.undefined, r_lo.shape)
    for k in range(len(a)):
        for x in _inside(tuple(a[k])):
            for y in _inside(tuple(b[k])):
                v = _exact_cached(name, (x, y))
                if v is None:
                    assert undefined[k], (name, a[k], b[k], x, y)
                else:
                    assert contains(r_lo[k], r_hi[k], v), (name, a[k], b[k], x, y, v, r_lo[k])


def test_nan_survives_multiplication() -> None:
    """A NaN bound is an unknown value: only a zero factor may clear it (0 * inf = 0)."""
    lo, hi = ar.mul((np.nan, 1.0), (2.0, 3.0))
    assert np.isnan(lo)
    lo, hi = ar.mul((0.0, 0.0), (-INF, INF))
    assert lo <= 0 <= hi and -1e-300 < lo and hi < 1e-300
    lo, hi = ar.mul((0.0, 0.0), (np.nan, np.nan))
    assert lo <= 0 <= hi


def test_overflow_keeps_finite_bounds() -> None:
    """Results past the float range: a lower bound never becomes +inf or NaN (and mirrored)."""
    f = iv.Flags()
    assert el.exp((800.0, 801.0))[0] == pytest.approx(MAX, rel=1e-14)
    assert ar.twice((1e308, 1e308)) == (MAX, INF)
    assert ar.twice((-1e308, -1e308)) == (-INF, -MAX)
    assert el.sinh((-801.0, -800.0))[1] == pytest.approx(-MAX, rel=1e-14)
    assert el.cosh((-801.0, 800.0)) == (1.0, INF)
    assert el.pow_((-INF, -2.0), (3.0, 3.0), f)[1] < -7.99
    assert el.log((0.0, 1.0), f)[0] == -INF and f.undefined
    assert not np.isnan(el.atanh((-1.0, 1.0), iv.Flags())).any()
    assert not np.isnan(el.pow_((0.0, 1.0), (-1.5, -1.5), iv.Flags())).any()


# ---------------------------------------------------------- trigonometric rounding edges
def _multiples(count: int, seed: int) -> tuple[np.ndarray, list[mp.mpf]]:
    """m * pi / 2 for random m with |m pi / 2| < 1e6, exactly and rounded."""
    m = np.random.default_rng(seed).integers(-636_000, 636_000, count)
    exact = [j * mp.pi / 2 for j in m]
    return m, exact


def test_trig_extrema_and_poles_at_large_arguments() -> None:
    """1-ulp boxes around every kind of extremum and pole up to 1e6, and boxes just beside."""
    m, exact = _multiples(1500, 3)
    near = np.array([float(e) for e in exact])
    holding = (np.nextafter(near, -INF), np.nextafter(near, INF))
    beside = [(near, near), (np.nextafter(near, INF), np.nextafter(np.nextafter(near, INF), INF)),
              (np.nextafter(np.nextafter(near, -INF), -INF), np.nextafter(near, -INF))]
    s_box, c_box = el.sin(holding), el.cos(holding)
    t_flags = iv.Flags()
    el.tan(holding, t_flags)
    for k, (j, e) in enumerate(zip(m, exact)):
        assert contains(s_box[0][k], s_box[1][k], mp.sin(e)), (j, "sin")
        assert contains(c_box[0][k], c_box[1][k], mp.cos(e)), (j, "cos")
        assert t_flags.undefined[k] or j % 2 == 0, (j, "tan pole")
    for box in beside:
        s, c = el.sin(box), el.cos(box)
        t_flags = iv.Flags()
        t = el.tan(box, t_flags)
        for k in range(len(m)):
            for x in (mp.mpf(float(box[0][k])), mp.mpf(float(box[1][k]))):
                assert contains(s[0][k], s[1][k], mp.sin(x))
                assert contains(c[0][k], c[1][k], mp.cos(x))
                assert t_flags.undefined[k] or contains(t[0][k], t[1][k], mp.tan(x))


def test_trig_box_near_half_pi() -> None:
    box = (np.nextafter(np.pi / 2, 0), np.nextafter(np.pi / 2, INF))  # holds the real pi / 2
    assert el.sin(box)[1] == 1.0 and el.cos(box)[0] < 0 < el.cos(box)[1]
    flags = iv.Flags()
    assert el.tan(box, flags) == (-INF, INF) and flags.undefined
    wide = (-1e7, -1e7)
    assert el.sin(wide) == (-1.0, 1.0)


# ------------------------------------------------------------------- integer powers
@st.composite
def _power_case(draw) -> tuple[int, float, float]:
    n = draw(st.integers(-64, 64))
    centre = draw(st.one_of(st.sampled_from([0.0, -0.0, 1.0, -1.0, -2.0]),
                            st.floats(-30, 30, allow_nan=False)))
    a = draw(st.floats(0, 3, allow_nan=False)) * draw(st.sampled_from([0.0, 1e-15, 1e-3, 1.0]))
    b = draw(st.floats(0, 3, allow_nan=False)) * draw(st.sampled_from([0.0, 1e-15, 1e-3, 1.0]))
    return n, centre - a, centre + b


def _check_power(case: tuple[int, float, float]) -> None:
    n, lo, hi = case
    flags = iv.Flags()
    with np.errstate(over="ignore", divide="ignore", under="ignore"):
        r = el.pow_((lo, hi), (float(n), float(n)), flags)
    for x in {lo, hi, lo / 2 + hi / 2, float(np.nextafter(lo, hi)), float(np.nextafter(hi, lo))}:
        x = min(max(x, lo), hi)
        if x == 0 and n < 0:
            assert flags.undefined
            continue
        v = mp.mpf(x) ** n
        assert contains(r[0], r[1], v), (n, lo, hi, x, v, r)
    assert bool(flags.undefined) == (n < 0 and lo <= 0 <= hi)


@sweep(FAST)
@given(_power_case())
def test_integer_power(case: tuple[int, float, float]) -> None:
    _check_power(case)


@pytest.mark.slow
@sweep(SLOW)
@given(_power_case())
def test_integer_power_slow(case: tuple[int, float, float]) -> None:
    _check_power(case)


def test_power_cases() -> None:
    """Base intervals holding 0 or negative numbers, fractional and integer exponents."""
    def pw(a, b):
        f = iv.Flags()
        with np.errstate(divide="ignore"):
            r = el.pow_(a, b, f)
        return (float(r[0]), float(r[1])), bool(f.undefined)

    (lo, hi), und = pw((0.0, 4.0), (0.5, 0.5))
    assert lo == 0.0 and 2.0 <= hi < 2.0 + 1e-14 and not und
    assert pw((0.0, 4.0), (-0.5, -0.5))[1]                  # 0 ** -0.5 is undefined
    (lo, hi), und = pw((-1.0, 4.0), (0.5, 0.5))
    assert und and lo <= 0.0 and hi >= 2.0                  # defined part [0, 4] ** 0.5
    (lo, hi), und = pw((-2.0, -1.0), (3.0, 3.0))
    assert lo <= -8.0 and -1.0 <= hi < -1.0 + 1e-14 and not und
    (lo, hi), und = pw((-2.0, 1.0), (2.0, 2.0))
    assert lo == 0.0 and 4.0 <= hi < 4.0 + 1e-13 and not und
    (lo, hi), und = pw((6.5e-60, 6.5e-60), (-6.0, -6.0))    # x**6 underflows, x**-6 does not
    assert 1e354 > lo > 1e308 and hi == INF and not und
    assert pw((-2.0, 1.0), (-2.0, -2.0))[1]
    (lo, hi), und = pw((0.5, 2.0), (-1.0, 2.0))             # corners of a 2-d box
    assert lo <= 0.25 and hi >= 4.0 and not und
    # an exponent array that is constant is not mistaken for a scalar (used to raise)
    r = el.pow_((2.0, 2.0), (2.0, np.array([2.0, 3.0])), iv.Flags())
    assert np.shape(r[1]) == (2,) and r[1][1] >= 8.0


# ----------------------------------------------------------------------- atan2
def test_atan2_cut_and_signed_zeros() -> None:
    """A y whose bounds hold 0 is in the cut on the negative x axis: a float zero may be -0.0
    (a cell edge at 0 holds both), and atan2(-0.0, x < 0) is -pi in IEEE arithmetic; the angle
    also jumps at the origin, and nowhere else."""
    def at(y, x):
        f = iv.Flags()
        lo, hi = el.atan2(y, x, f)
        return float(lo), float(hi), bool(f.jump)

    assert np.arctan2(-0.0, -1.5) == -np.pi
    for y in ((-0.0, 1.0), (0.0, 1.0), (0.0, 0.0)):
        lo, hi, jump = at(y, (-2.0, -1.0))
        assert jump and lo <= -3.14159 and hi >= float(mp.pi)
    lo, hi, jump = at((1e-300, 1.0), (-2.0, -1.0))
    assert not jump and lo <= float(mp.atan2(1, -1)) and hi >= float(mp.pi) > lo > 2.3
    lo, hi, jump = at((-1.0, -0.0), (-2.0, -1.0))
    assert jump and lo <= -3.14159 and hi >= float(mp.pi)
    assert at((-1.0, 1.0), (-2.0, -1.0))[2]
    assert at((-1.0, 1.0), (-0.0, 1.0))[2]                  # holds the origin
    assert at((0.0, 0.0), (0.0, 0.0))[2]
    lo, hi, jump = at((-1.0, 1.0), (1.0, 2.0))
    assert not jump and lo < -0.78 and hi > 0.78 and hi < 0.8
    assert el.atan2((1.0, 2.0), (1.0, 2.0)) == el.atan2((1.0, 2.0), (1.0, 2.0), iv.Flags())


# --------------------------------------------------------------- selections and logic
def test_select() -> None:
    """The taken branch where the condition is decided, the hull where it is not; a branch
    that cannot be taken does not widen the result, even if its bounds are NaN."""
    c = (np.array([1.0, 0.0, 0.0, -1.0]), np.array([2.0, 0.0, 1.0, 1.0]))
    a = (np.array([0.0, np.nan, 0.0, 5.0]), np.array([1.0, np.nan, 1.0, 6.0]))
    b = (np.array([np.nan, 3.0, 10.0, 7.0]), np.array([np.nan, 4.0, 11.0, 8.0]))
    f = iv.Flags()
    lo, hi = sp.select(c, a, b, f)
    assert lo.tolist() == [0.0, 3.0, 0.0, 5.0] and hi.tolist() == [1.0, 4.0, 11.0, 8.0]
    assert f.jump.tolist() == [False, False, True, True]
    f = iv.Flags()
    assert sp.select((1.0, 1.0), (2.0, 3.0), (np.nan, np.nan), f) == (2.0, 3.0) and not f.jump
    lo, hi = sp.if_else_zero((0.0, 1.0), (5.0, 6.0), iv.Flags())
    assert (lo, hi) == (0.0, 6.0)


def test_steps_and_truth_flags() -> None:
    f = iv.Flags()
    lo, hi = sp.floor((np.array([0.5, 1.0, -0.5]), np.array([1.0, 1.5, -0.0])), f)
    assert lo.tolist() == [0.0, 1.0, -1.0] and f.jump.tolist() == [True, False, True]
    f = iv.Flags()
    sp.sign((np.array([-0.0, -1.0, 1.0]), np.array([0.0, 0.0, 2.0])), f)
    assert f.jump.tolist() == [False, True, False]
    f = iv.Flags()
    assert sp.le((0.0, 1.0), (1.0, 2.0), f) == (1.0, 1.0) and not f.jump
    f = iv.Flags()
    assert sp.lt((0.0, 1.0), (1.0, 2.0), f) == (0.0, 1.0) and f.jump
    assert iv.hull((0.0, 1.0), (-1.0, 0.5)) == (-1.0, 1.0)
    assert iv.nonzero((np.array([1.0, -1.0, 0.0]), np.array([2.0, 1.0, 0.0]))).tolist() == \
        [True, False, False]
    assert iv.zero((-0.0, 0.0))


# ------------------------------------------------------------------- broadcasting
@pytest.mark.parametrize("name", sorted({*_UNARY_EXACT, *_BINARY_EXACT, "pow"}))
def test_broadcasting(name: str) -> None:
    """Arguments of shapes (3, 1) and (1, 4) give results and flags that broadcast to (3, 4)."""
    rng = np.random.default_rng(4)
    a_lo = rng.uniform(0.1, 0.4, (3, 1))
    b_lo = rng.uniform(0.1, 0.4, (1, 4))
    args = [(a_lo, a_lo + 0.3), (b_lo, b_lo + 0.3)][:1 if name in _UNARY_EXACT else 2]
    flags = iv.Flags()
    out = _call(name, args, flags)
    shape = (3, 1) if len(args) == 1 else (3, 4)
    assert np.broadcast_shapes(np.shape(out[0]), np.shape(out[1]), shape) == shape
    assert np.broadcast_shapes(np.shape(flags.jump), np.shape(flags.undefined), shape) == shape
    assert np.all(np.asarray(out[0]) <= np.asarray(out[1]))


# ---------------------------------------------------------------------- tightness
_MONOTONE: dict[str, tuple[Callable, float, float, bool]] = {
    # name: (exact, domain lo, domain hi, increasing)
    "exp": (mp.exp, -745.0, 709.0, True), "log": (mp.log, 5e-324, MAX, True),
    "atan": (mp.atan, -MAX, MAX, True), "expm1": (mp.expm1, -50.0, 709.0, True),
    "log1p": (mp.log1p, np.nextafter(-1.0, 0), MAX, True),
    "sqrt": (mp.sqrt, 0.0, MAX, True), "sinh": (mp.sinh, -709.0, 709.0, True),
    "tanh": (mp.tanh, -30.0, 30.0, True), "asinh": (mp.asinh, -MAX, MAX, True),
    "acosh": (mp.acosh, 1.0, MAX, True), "erf": (mp.erf, -8.0, 8.0, True),
    "asin": (mp.asin, -1.0, 1.0, True), "acos": (mp.acos, -1.0, 1.0, False),
    "atanh": (mp.atanh, np.nextafter(-1.0, 0), np.nextafter(1.0, 0), True),
}


@st.composite
def _monotone_box(draw, lo_lim: float, hi_lim: float) -> tuple[float, float]:
    edge = st.sampled_from([lo_lim, hi_lim, 0.0, 1.0, -1.0, 0.5])
    point = st.one_of(edge, st.floats(lo_lim, hi_lim, allow_nan=False))
    a = float(np.clip(draw(point), lo_lim, hi_lim))
    how = draw(st.sampled_from(("point", "ulps", "any")))
    if how == "point":
        b = a
    elif how == "ulps":
        b = a
        for _ in range(draw(st.integers(1, 10))):
            b = min(float(np.nextafter(b, hi_lim)), hi_lim)
    else:
        b = float(np.clip(draw(point), lo_lim, hi_lim))
    return (min(a, b), max(a, b))


def _check_tight(name: str, box: tuple[float, float]) -> None:
    """The enclosure holds the exact range and is at most 64 ulps wider than it."""
    exact, _, _, increasing = _MONOTONE[name]
    lo, hi = (float(v) for v in _call(name, [box], iv.Flags()))
    e_lo, e_hi = exact(mp.mpf(box[0])), exact(mp.mpf(box[1]))
    e_lo, e_hi = (e_lo, e_hi) if increasing else (e_hi, e_lo)
    assert contains(lo, hi, e_lo) and contains(lo, hi, e_hi), (name, box, lo, hi)
    if abs(e_hi) <= MAX and abs(e_lo) <= MAX:
        slack = 64 * max(ulp(e_lo), ulp(e_hi))
        assert mp.mpf(hi) - mp.mpf(lo) <= (e_hi - e_lo) + slack, (name, box, lo, hi, e_lo, e_hi)


@pytest.mark.parametrize("name", sorted(_MONOTONE))
@sweep(FAST // 2)
@given(data=st.data())
def test_monotone_tight(name: str, data) -> None:
    _check_tight(name, data.draw(_monotone_box(*_MONOTONE[name][1:3])))


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(_MONOTONE))
@sweep(SLOW // 2)
@given(data=st.data())
def test_monotone_tight_slow(name: str, data) -> None:
    _check_tight(name, data.draw(_monotone_box(*_MONOTONE[name][1:3])))
