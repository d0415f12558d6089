"""Soundness of certq.inclusion against mpmath at 60 digits, and against CasADi's float
evaluation of the same tape.

Every supported CasADi operation is put on a tape and evaluated over hypothesis boxes (tiny,
degenerate, at rounding edges and domain edges); points inside each box are evaluated exactly
and must lie in the enclosure, points outside an operation's domain must raise ``undefined``
and discontinuities inside a box must raise ``jump``. The float value of the tape at each
point (its ends -0.0 and +-inf included) must lie in the enclosure too, or be NaN where
``undefined`` is raised. Random expression trees, partial operations feeding every other one,
the if_else fusion, grid evaluation and the differentiable form (with mpmath derivatives)
follow.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import casadi as ca
import mpmath as mp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from certq import native
from certq.inclusion import (SUPPORTED_OPS, Bound, IntervalFunction, UnsupportedOperation,
                             bound_on_grid, check_supported, differentiable_form,
                             may_be_undefined, may_jump, op_name, tape_ops)
from certq.inclusion import codegen as compiled
from certq.inclusion.ops import OPERATIONS, STRUCTURAL_OPS, code

mp.mp.dps = 60
MAX = float(np.finfo(float).max)
INF = float("inf")
Box = tuple[float, float]
Exact = Callable[..., "mp.mpf | None"]
Pred = Callable[..., bool]


def sweep(n: int):
    """Hypothesis settings of a sweep: reproducible (CI) and without a deadline."""
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


FAST, SLOW = 200, 2000


# ------------------------------------------------------------------- exact semantics
def steps(x: float, n: int) -> float:
    """The float n steps above x (below for negative n)."""
    with np.errstate(over="ignore"):
        for _ in range(abs(n)):
            x = float(np.nextafter(x, INF if n > 0 else -INF))
    return x


def _is_int(v: mp.mpf) -> bool:
    return mp.isfinite(v) and v == mp.floor(v)


def _pow(x: mp.mpf, y: mp.mpf) -> mp.mpf | None:
    """Real x**y: defined for x > 0, for x = 0 with y >= 0 (0**0 = 1), x < 0 with integer y."""
    if x > 0:
        return mp.power(x, y)
    if x == 0:
        return None if y < 0 else (mp.mpf(1) if y == 0 else mp.mpf(0))
    if not _is_int(y):
        return None
    return (-1 if int(y) % 2 else 1) * mp.power(-x, y)


def _where(ok: bool, value: Callable[[], mp.mpf]) -> mp.mpf | None:
    return value() if ok else None


def _tan(x: mp.mpf) -> mp.mpf:
    return mp.tan(x)


def _atan2(y: mp.mpf, x: mp.mpf) -> mp.mpf:
    return mp.mpf(0) if x == 0 and y == 0 else mp.atan2(y, x)


def _truth(b: bool) -> mp.mpf:
    return mp.mpf(1) if b else mp.mpf(0)


# -------------------------------------------------------------- flags of exact boxes
def _has_zero(b: Box) -> bool:
    return b[0] <= 0 <= b[1]


def _may_be_zero(b: Box) -> bool:
    return b[0] <= 0 <= b[1]


def _may_be_nonzero(b: Box) -> bool:
    return not (b[0] == 0 and b[1] == 0)


def _undecided(can_true: bool, can_false: bool) -> bool:
    return can_true and can_false


def _lt_jump(a: Box, b: Box) -> bool:
    return _undecided(a[0] < b[1], a[1] >= b[0])


def _le_jump(a: Box, b: Box) -> bool:
    return _undecided(a[0] <= b[1], a[1] > b[0])


def _eq_jump(a: Box, b: Box) -> bool:
    meet = a[0] <= b[1] and b[0] <= a[1]
    single = a[0] == a[1] == b[0] == b[1]
    return meet and not single


def _cond_jump(c: Box, *_: Box) -> bool:
    return _undecided(_may_be_nonzero(c), _may_be_zero(c))


def _step_jump(fn: Callable[[float], float]) -> Pred:
    return lambda a: fn(a[0]) != fn(a[1])


def _atan2_jump(y: Box, x: Box) -> bool:
    """The cut holds y = 0 (a float y = -0.0 there has angle -pi), and every angle meets at the
    origin."""
    cut = x[0] < 0 and y[0] <= 0 <= y[1]
    return cut or (_has_zero(x) and _has_zero(y))


# ------------------------------------------- where the float operation may be NaN
def _infinite(b: Box) -> bool:
    return b[0] == -INF or b[1] == INF


def _sum_nan(a: Box, b: Box) -> bool:
    """inf + -inf."""
    return (a[1] == INF and b[0] == -INF) or (a[0] == -INF and b[1] == INF)


def _difference_nan(a: Box, b: Box) -> bool:
    """inf - inf."""
    return (a[1] == INF and b[1] == INF) or (a[0] == -INF and b[0] == -INF)


def _product_nan(a: Box, b: Box) -> bool:
    """0 * inf."""
    return (_has_zero(a) and _infinite(b)) or (_has_zero(b) and _infinite(a))


def _holds_pole(a: Box) -> bool:
    """Whether [lo, hi] holds pi/2 + k pi (exactly, by mpmath)."""
    if not (np.isfinite(a[0]) and np.isfinite(a[1])):
        return True
    k = mp.ceil((mp.mpf(a[0]) - mp.pi / 2) / mp.pi)
    return mp.pi / 2 + k * mp.pi <= mp.mpf(a[1])


def _pow_escapes(x: Box, y: Box) -> bool:
    integer_y = y[0] == y[1] and np.isfinite(y[0]) and float(y[0]).is_integer()
    return (x[0] < 0 and not integer_y) or (_has_zero(x) and y[0] < 0)


# ------------------------------------------------------------------ operation table
@dataclass(frozen=True)
class Op:
    """One tape operation: how to build it, its exact value and where it jumps or escapes.

    ``exact`` returns None outside the domain; ``escapes(*boxes)`` tells exactly whether a box
    leaves the domain and ``jumps(*boxes)`` whether it holds a discontinuity. ``tight_flags``
    says that ``undefined`` is raised on exactly the escaping boxes and those on which
    ``float_nan`` says the float operation may be NaN (not only on a superset). ``operation``
    is the registered operation that ``build`` puts on the tape.
    """

    name: str
    arity: int
    build: Callable[..., ca.SX]
    exact: Exact
    operation: str
    centres: tuple[st.SearchStrategy, ...]
    scale: tuple[float, ...]
    escapes: Pred | None = None
    jumps: Pred | None = None
    float_nan: Pred | None = None
    tight_flags: bool = True
    unbounded: bool = False
    related: bool = False

    @property
    def opcode(self) -> int:
        return code(self.operation)


def special(*values: float) -> st.SearchStrategy:
    return st.sampled_from(values)


def multiples(step: mp.mpf, kmax: int) -> st.SearchStrategy:
    """Floats nearest to k * step: rounding edges of periodic functions (extrema, poles)."""
    return st.integers(-kmax, kmax).map(lambda k: float(k * step))


_ZERO = special(0.0, -0.0, 1.0, -1.0)
_TRIG = st.one_of(multiples(mp.pi / 2, 636_000), multiples(mp.pi / 2, 8), special(0.0, 1e6))
_INTS = st.one_of(st.integers(-10, 10).map(float), st.integers(-10**6, 10**6).map(float),
                  special(0.5, -0.5, 2.0**52))


def _op(name, arity, build, exact, centres, scale, operation=None, **kw) -> Op:
    if not isinstance(centres, tuple):
        centres = (centres,) * arity
    if not isinstance(scale, tuple):
        scale = (scale,) * arity
    return Op(name, arity, build, exact, operation or name, centres, scale, **kw)


def _constpow(c: float) -> Op:
    return _op(f"constpow_{c}", 1, lambda x: x**c, lambda x: _pow(x, mp.mpf(c)),
               special(0.0, 1.0, 1e-300), 1e3, operation="constpow",
               escapes=(lambda a: a[0] < 0) if c > 0 else (lambda a: a[0] <= 0))


OPS: dict[str, Op] = {o.name: o for o in [
    _op("add", 2, lambda x, y: x + y, lambda x, y: x + y,
        special(0.0, MAX, -MAX, 1.0), MAX, unbounded=True, related=True, float_nan=_sum_nan),
    _op("sub", 2, lambda x, y: x - y, lambda x, y: x - y,
        special(0.0, MAX, -MAX, 1.0), MAX, unbounded=True, related=True,
        float_nan=_difference_nan),
    _op("mul", 2, lambda x, y: x * y, lambda x, y: x * y,
        special(0.0, -0.0, 1e154, -1e154, 1e-160, MAX), 1e200, unbounded=True,
        float_nan=_product_nan),
    _op("div", 2, lambda x, y: x / y, lambda x, y: _where(y != 0, lambda: x / y),
        (special(0.0, 1.0, 1e300), special(0.0, -0.0, 1e-300, 1e300)), (1e300, 10.0),
        escapes=lambda x, y: _has_zero(y), unbounded=True, related=True,
        float_nan=lambda x, y: _infinite(x) and _infinite(y)),
    _op("neg", 1, lambda x: -x, lambda x: -x, _ZERO, MAX, unbounded=True),
    _op("sq", 1, lambda x: x**2, lambda x: x * x,
        special(0.0, 1e154, -1e154, 1e-162, -1e-162), 1e200, unbounded=True),
    _op("twice", 1, lambda x: 2 * x, lambda x: 2 * x,
        special(0.0, MAX, -MAX, 1e308), MAX, unbounded=True),
    _op("sqrt", 1, ca.sqrt, lambda x: _where(x >= 0, lambda: mp.sqrt(x)),
        special(0.0, -0.0, 5e-324, 1e-310, 1.0), 1e300, escapes=lambda a: a[0] < 0),
    _op("inv", 1, lambda x: 1 / x, lambda x: _where(x != 0, lambda: 1 / x),
        special(0.0, -0.0, 1e-308, -1e-308, 1e308, 1.0), 1e300, escapes=_has_zero),
    _op("pow", 2, lambda x, y: x**y, _pow,
        (special(0.0, 1.0, -1.0, -2.0, 0.5, -0.5),
         st.one_of(st.integers(-6, 6).map(float), special(0.5, 2.5, -1.5, 64.0, -64.0))),
        (10.0, 8.0), escapes=_pow_escapes, tight_flags=False),
    _constpow(2.5), _constpow(-1.5), _constpow(0.3),
    _op("exp", 1, ca.exp, mp.exp,
        special(0.0, 709.78, 709.79, -745.0, -708.4, 1e-300), 800.0, unbounded=True),
    _op("expm1", 1, ca.expm1, mp.expm1,
        special(0.0, 709.78, -40.0, 1e-300), 800.0),
    _op("log", 1, ca.log, lambda x: _where(x > 0, lambda: mp.log(x)),
        special(0.0, 1.0, 5e-324, 2.2e-308, MAX), MAX, escapes=lambda a: a[0] <= 0),
    _op("log1p", 1, ca.log1p, lambda x: _where(x > -1, lambda: mp.log1p(x)),
        special(-1.0, 0.0, 1e-300, -0.5), 1e300, escapes=lambda a: a[0] <= -1),
    _op("sin", 1, ca.sin, mp.sin, _TRIG, 1e6, float_nan=_infinite),
    _op("cos", 1, ca.cos, mp.cos, _TRIG, 1e6, float_nan=_infinite),
    _op("tan", 1, ca.tan, _tan, _TRIG, 1e6, escapes=_holds_pole, tight_flags=False),
    _op("asin", 1, ca.asin, lambda x: _where(abs(x) <= 1, lambda: mp.asin(x)),
        special(1.0, -1.0, 0.0), 2.0, escapes=lambda a: a[0] < -1 or a[1] > 1),
    _op("acos", 1, ca.acos, lambda x: _where(abs(x) <= 1, lambda: mp.acos(x)),
        special(1.0, -1.0, 0.0), 2.0, escapes=lambda a: a[0] < -1 or a[1] > 1),
    _op("atan", 1, ca.atan, mp.atan, special(0.0, 1.0, 1e300, -1e300), MAX,
        unbounded=True),
    _op("atan2", 2, lambda y, x: ca.atan2(y, x), _atan2,
        (special(0.0, -0.0, 1.0, -1e-300), special(0.0, -0.0, -1.0, 1.0)), (10.0, 10.0),
        jumps=_atan2_jump),
    _op("sinh", 1, ca.sinh, mp.sinh, special(0.0, 710.0, -710.0, 1e-300), 720.0),
    _op("cosh", 1, ca.cosh, mp.cosh, special(0.0, -0.0, 710.0, -710.0), 720.0),
    _op("tanh", 1, ca.tanh, mp.tanh, special(0.0, 20.0, -20.0, 1e-300), 40.0),
    _op("asinh", 1, ca.asinh, mp.asinh, special(0.0, 1e300, -1e300), MAX),
    _op("acosh", 1, ca.acosh, lambda x: _where(x >= 1, lambda: mp.acosh(x)),
        special(1.0, MAX, 0.0), 1e300, escapes=lambda a: a[0] < 1),
    _op("atanh", 1, ca.atanh, lambda x: _where(abs(x) < 1, lambda: mp.atanh(x)),
        special(1.0, -1.0, 0.0), 2.0, escapes=lambda a: a[0] <= -1 or a[1] >= 1),
    _op("erf", 1, ca.erf, mp.erf, special(0.0, 6.0, -6.0, 1e-300), 30.0),
    _op("fabs", 1, ca.fabs, abs, _ZERO, MAX, unbounded=True),
    _op("fmin", 2, ca.fmin, min, _ZERO, 1e3, unbounded=True, related=True),
    _op("fmax", 2, ca.fmax, max, _ZERO, 1e3, unbounded=True, related=True),
    _op("hypot", 2, ca.hypot, mp.hypot, special(0.0, 1e300, 1e-300, -1e300), MAX),
    _op("floor", 1, ca.floor, mp.floor, _INTS, 1e6,
        jumps=_step_jump(np.floor), unbounded=True),
    _op("ceil", 1, ca.ceil, mp.ceil, _INTS, 1e6,
        jumps=_step_jump(np.ceil), unbounded=True),
    _op("sign", 1, ca.sign, mp.sign, _ZERO, 1e3,
        jumps=_step_jump(np.sign), unbounded=True),
    _op("lt", 2, lambda x, y: x < y, lambda x, y: _truth(x < y), _ZERO, 1e3,
        jumps=_lt_jump, unbounded=True, related=True),
    _op("le", 2, lambda x, y: x <= y, lambda x, y: _truth(x <= y), _ZERO, 1e3,
        jumps=_le_jump, unbounded=True, related=True),
    _op("eq", 2, lambda x, y: x == y, lambda x, y: _truth(x == y), _ZERO, 1e3,
        jumps=_eq_jump, unbounded=True, related=True),
    _op("ne", 2, lambda x, y: x != y, lambda x, y: _truth(x != y), _ZERO, 1e3,
        jumps=_eq_jump, unbounded=True, related=True),
    _op("not", 1, ca.logic_not, lambda x: _truth(x == 0), _ZERO, 1e3,
        jumps=_cond_jump, unbounded=True),
    _op("and", 2, ca.logic_and, lambda x, y: _truth(x != 0 and y != 0), _ZERO, 1e3,
        jumps=lambda a, b: _undecided(_may_be_nonzero(a) and _may_be_nonzero(b),
                                      _may_be_zero(a) or _may_be_zero(b)), unbounded=True),
    _op("or", 2, ca.logic_or, lambda x, y: _truth(x != 0 or y != 0), _ZERO, 1e3,
        jumps=lambda a, b: _undecided(_may_be_nonzero(a) or _may_be_nonzero(b),
                                      _may_be_zero(a) and _may_be_zero(b)), unbounded=True),
    _op("if_else", 3, ca.if_else, lambda c, a, b: a if c != 0 else b, _ZERO, 1e3,
        operation="if_else_zero", jumps=_cond_jump, unbounded=True),
    _op("if_else_zero", 2, lambda c, a: ca.if_else(c, a, 0), lambda c, a: a if c != 0 else 0,
        _ZERO, 1e3, jumps=_cond_jump, unbounded=True),
]}


def _function(op: Op, backend: str) -> IntervalFunction:
    syms = [ca.SX.sym(f"v{i}") for i in range(op.arity)]
    return IntervalFunction(ca.Function("f", syms, [op.build(*syms)]), op.name, backend)


# Both evaluators are checked against the same exact values; "c" is the tape compiled to C.
BACKENDS = ["numpy", pytest.param("c", marks=pytest.mark.skipif(
    not compiled.available(), reason="no C compiler for compiled tapes"))]
_FUNCTIONS = {(b, name): _function(op, b) for name, op in OPS.items() for b in ("numpy", "c")}


# ------------------------------------------------------------------- boxes and points
def _finite(v: float) -> float:
    return float(np.clip(v, -MAX, MAX))


_HOW = st.sampled_from(("special", "special", "float", "log"))
_WIDTH = st.sampled_from(("point", "ulps", "ulps", "relative", "absolute"))
_SIDE = st.sampled_from(("none",) * 6 + ("lo", "hi", "both"))
_SIGN, _NUDGE, _ULPS = st.sampled_from((-1.0, 1.0)), st.integers(-3, 3), st.integers(0, 10)
_DIGITS, _UNIT = st.integers(1, 15), st.floats(0, 1)


@lru_cache(maxsize=None)
def _scaled(scale: float) -> tuple[st.SearchStrategy, ...]:
    return (st.floats(-scale, scale, allow_nan=False, allow_infinity=False),
            st.floats(-300, float(np.log10(scale)), allow_nan=False),
            st.floats(0, scale, allow_nan=False))


@st.composite
def _box(draw, centre: st.SearchStrategy, scale: float, unbounded: bool) -> Box:
    anywhere, exponent, width_up_to = _scaled(scale)
    how = draw(_HOW)
    if how == "special":
        c = draw(centre)
    elif how == "float":
        c = draw(anywhere)
    else:
        with np.errstate(over="ignore"):
            c = draw(_SIGN) * float(min(np.power(10.0, draw(exponent)), MAX))
    c = _finite(steps(c, draw(_NUDGE)))
    width = draw(_WIDTH)
    if width == "point":
        lo = hi = c
    elif width == "ulps":
        lo, hi = _finite(steps(c, -draw(_ULPS))), _finite(steps(c, draw(_ULPS)))
    else:
        w = abs(c) * 10.0 ** -draw(_DIGITS) if width == "relative" else draw(width_up_to)
        with np.errstate(over="ignore"):
            lo = float(np.clip(c - w * draw(_UNIT), -MAX, MAX))
            hi = float(np.clip(c + w * draw(_UNIT), -MAX, MAX))
    if unbounded:
        side = draw(_SIDE)
        lo = -INF if side in ("lo", "both") else lo
        hi = INF if side in ("hi", "both") else hi
    return (lo, hi) if lo <= hi else (hi, lo)


@lru_cache(maxsize=None)
def boxes(centre: st.SearchStrategy, scale: float, unbounded: bool = False) -> st.SearchStrategy:
    """Boxes around a special or random point: a point, a few ulps, relative or wide."""
    return _box(centre, scale, unbounded)


def box_points(box: Box, rng: np.random.Generator) -> list[float]:
    """The ends, their inner neighbours, the middle and two random interior points."""
    lo, hi = _finite(box[0]), _finite(box[1])
    mid = float(np.clip(lo / 2 + hi / 2, lo, hi))  # lo / 2 underflows for subnormals
    pts = {lo, hi, float(np.nextafter(lo, hi)), float(np.nextafter(hi, lo)), mid}
    for u in rng.uniform(0, 1, 2):
        pts.add(float(np.clip(lo * (1 - u) + hi * u, lo, hi)))
    return sorted(pts)


def combos(per_var: list[list[float]], rng: np.random.Generator, extra: int) -> list[tuple]:
    """All corners of the point grid plus ``extra`` random picks, one point per variable."""
    corners = [()]
    for pts in per_var:
        corners = [c + (p,) for c in corners for p in (pts[0], pts[-1])]
    picks = [tuple(pts[rng.integers(len(pts))] for pts in per_var) for _ in range(extra)]
    return list(dict.fromkeys(corners + picks))


def float_points(box: Box, rng: np.random.Generator) -> list[float]:
    """:func:`box_points` and, for the float evaluation, the ends as they are (+-inf) and both
    zeros where an end is zero (a zero bound admits -0.0 and +0.0)."""
    pts = box_points(box, rng) + [box[0], box[1]]
    if 0.0 in (box[0], box[1]):
        pts += [0.0, -0.0]
    return pts


def check_float(fn: IntervalFunction, b: Bound, per_var: list[list[float]],
                rng: np.random.Generator, extra: int, where: object) -> None:
    """CasADi's float evaluation of the tape at the points: in [lo, hi], or NaN where
    ``undefined`` is raised (b holds one box)."""
    lo, hi, undefined = float(b.lo), float(b.hi), bool(b.undefined)
    for p in combos(per_var, rng, extra):
        v = float(fn.function(*p))
        if np.isnan(v):
            assert undefined, (where, "float NaN at", p)
        else:
            assert lo <= v <= hi, (where, "float value", v, "at", p, lo, hi)


def _related(draw, first: Box, own: st.SearchStrategy) -> Box:
    """A second box equal to, touching or inside the first one (comparisons decide there)."""
    how = draw(st.sampled_from(("own", "own", "same", "at_lo", "at_hi", "touch")))
    if how == "same":
        return first
    lo, hi = _finite(first[0]), _finite(first[1])
    if how == "at_lo":
        return (lo, lo)
    if how == "at_hi":
        return (hi, hi)
    if how == "touch":
        return (hi, max(hi, draw(own)[1]))
    return draw(own)


def _mp(v: float) -> mp.mpf:
    return mp.mpf(v)


def check_box(op: Op, box_list: list[Box], rng: np.random.Generator,
              backend: str = "numpy") -> None:
    """Evaluate op over the boxes; check enclosure, undefined and jump against exact values,
    and the enclosure of the float evaluation."""
    args = [(np.float64(lo), np.float64(hi)) for lo, hi in box_list]
    fn = _FUNCTIONS[(backend, op.name)]
    (b,) = fn(args)
    lo, hi, jump, undefined = float(b.lo), float(b.hi), bool(b.jump), bool(b.undefined)
    where = f"{op.name} on {box_list}: [{lo!r}, {hi!r}] jump={jump} undefined={undefined}"
    pts = combos([box_points(bx, rng) for bx in box_list], rng, 3 * op.arity)
    for p in pts:
        exact = op.exact(*map(_mp, p))
        if exact is None:
            assert undefined, f"{where}: {p} is outside the domain"
        else:
            assert mp.mpf(lo) <= exact <= mp.mpf(hi), f"{where}: misses {p} -> {exact}"
    check_float(fn, b, [float_points(bx, rng) for bx in box_list], rng, 3 * op.arity, where)
    escapes = op.escapes(*box_list) if op.escapes else False
    if escapes:
        assert undefined, f"{where}: the box leaves the domain"
    elif op.float_nan and op.float_nan(*box_list):
        assert undefined, f"{where}: the float operation may be NaN"
    elif op.tight_flags:
        assert not undefined, f"{where}: the box lies in the domain"
    assert jump == (op.jumps(*box_list) if op.jumps else False), where


def _draw_boxes(data, op: Op) -> list[Box]:
    out: list[Box] = []
    for i in range(op.arity):
        own = boxes(op.centres[i], op.scale[i], op.unbounded)
        out.append(_related(data.draw, out[0], own) if i and op.related else data.draw(own))
    return out


def _run_op(name: str, data, backend: str) -> None:
    op = OPS[name]
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    check_box(op, _draw_boxes(data, op), rng, backend)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", sorted(OPS))
@sweep(FAST)
@given(data=st.data())
def test_operation_sound(name: str, backend: str, data) -> None:
    _run_op(name, data, backend)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", sorted(OPS))
@sweep(SLOW)
@given(data=st.data())
def test_operation_sound_slow(name: str, backend: str, data) -> None:
    _run_op(name, data, backend)


# Boxes at known rounding and domain edges, checked on every run.
_EDGE = [
    ("sin", [(steps(float(mp.pi / 2), -1), steps(float(mp.pi / 2), 1))]),
    ("cos", [(steps(float(mp.pi / 2), -1), steps(float(mp.pi / 2), 1))]),
    ("tan", [(steps(float(mp.pi / 2), -1), steps(float(mp.pi / 2), 1))]),
    ("tan", [(float(np.nextafter(np.pi / 2, 0)), float(np.nextafter(np.pi / 2, 0)))]),
    ("cos", [(steps(float(mp.pi), -1), steps(float(mp.pi), 1))]),
    ("sin", [(steps(float(mp.pi * 2 * 159154 + mp.pi / 2), -1),
              steps(float(mp.pi * 2 * 159154 + mp.pi / 2), 1))]),
    ("cos", [(steps(float(mp.pi * 318309), -1), steps(float(mp.pi * 318309), 1))]),
    ("sin", [(-1e6, 1e6)]), ("sin", [(1e6, 1e6)]), ("cos", [(-INF, 0.0)]),
    ("log", [(0.0, 1.0)]), ("log", [(-0.0, 5e-324)]), ("log", [(5e-324, 5e-324)]),
    ("sqrt", [(-5e-324, 4.0)]), ("sqrt", [(-1.0, -5e-324)]), ("inv", [(0.0, 1.0)]),
    ("inv", [(-1.0, -0.0)]), ("inv", [(-1.0, 1.0)]), ("div", [(0.0, 1.0), (0.0, 2.0)]),
    ("div", [(1.0, 2.0), (-0.0, 0.0)]), ("asin", [(steps(1.0, -1), 1.0)]),
    ("acos", [(steps(1.0, -1), 1.0)]), ("acos", [(-1.0, steps(-1.0, 1))]),
    ("acos", [(1.0, steps(1.0, 1))]), ("atanh", [(steps(1.0, -1), steps(1.0, -1))]),
    ("atanh", [(-1.0, 0.0)]), ("acosh", [(1.0, 1.0)]), ("log1p", [(-1.0, 0.0)]),
    ("exp", [(709.0, 800.0)]), ("exp", [(-INF, INF)]), ("cosh", [(-800.0, 1.0)]),
    ("sinh", [(710.0, 711.0)]), ("mul", [(0.0, 0.0), (-INF, INF)]),
    ("mul", [(-INF, -1.0), (-INF, 0.0)]), ("mul", [(1e200, 1e200), (1e200, 1e200)]),
    ("twice", [(1e308, 1e308)]), ("sq", [(-2.0, 1.0)]), ("fabs", [(-2.0, 1.0)]),
    ("pow", [(-2.0, -1.0), (3.0, 3.0)]), ("pow", [(-2.0, 1.0), (2.0, 2.0)]),
    ("pow", [(-2.0, 1.0), (-2.0, -2.0)]), ("pow", [(0.0, 4.0), (0.5, 0.5)]),
    ("pow", [(0.0, 4.0), (-0.5, -0.5)]), ("pow", [(0.0, 1.0), (0.0, 0.0)]),
    ("constpow_2.5", [(-5e-324, 1.0)]), ("constpow_-1.5", [(0.0, 1.0)]),
    ("atan2", [(-0.0, 1.0), (-2.0, -1.0)]), ("atan2", [(-1.0, -0.0), (-2.0, -1.0)]),
    ("atan2", [(-0.0, -0.0), (-2.0, -1.0)]), ("atan2", [(-1.0, 1.0), (-0.0, 1.0)]),
    ("atan2", [(-1.0, 1.0), (1.0, 2.0)]), ("atan2", [(0.0, 0.0), (0.0, 0.0)]),
    ("floor", [(steps(1.0, -1), 1.0)]), ("floor", [(1.0, 1.5)]), ("ceil", [(0.5, 1.0)]),
    ("ceil", [(1.0, steps(1.0, 1))]), ("sign", [(-0.0, 0.0)]), ("sign", [(-5e-324, 0.0)]),
    ("lt", [(0.0, 1.0), (1.0, 1.0)]), ("le", [(0.0, 1.0), (1.0, 1.0)]),
    ("eq", [(1.0, 1.0), (1.0, 1.0)]), ("eq", [(-0.0, -0.0), (0.0, 0.0)]),
    ("ne", [(0.0, 1.0), (1.0, 1.0)]), ("not", [(-0.0, 0.0)]), ("not", [(0.0, 1.0)]),
    ("and", [(1.0, 2.0), (-1.0, 0.0)]), ("or", [(0.0, 0.0), (-1.0, 0.0)]),
    ("if_else", [(0.0, 1.0), (0.0, 1.0), (10.0, 11.0)]),
    ("if_else", [(-0.0, -0.0), (-INF, INF), (2.0, 3.0)]),
    ("if_else_zero", [(-1.0, 0.0), (5.0, 6.0)]),
]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name, box_list", _EDGE)
def test_edge_box(name: str, box_list: list[Box], backend: str) -> None:
    check_box(OPS[name], box_list, np.random.default_rng(0), backend)


def test_table_covers_every_registered_operation() -> None:
    """Every operation of the registry has an exact entry here, and every entry is registered
    (``opcode`` looks the entry's operation up in the registry)."""
    registered = {o.opcode for o in OPERATIONS.values() if not (o.structural or o.fused)}
    assert {op.opcode for op in OPS.values()} == registered == set(SUPPORTED_OPS) - STRUCTURAL_OPS


def test_every_rule_is_checked_on_both_evaluators() -> None:
    """The tapes of the table apply every registered rule on their input boxes (not only on
    folded constants), the fused selection included, so the enclosure and edge-box tests,
    parametrised over both evaluators, check each numpy rule and each C rule against mpmath."""
    applied = {node.op for f in _FUNCTIONS.values() for k, node in enumerate(f.tape.nodes)
               if f.tape.live[k] and not f.tape.constant[k]}
    assert {o.opcode for o in OPERATIONS.values() if not o.structural} <= applied


def test_every_c_rule_is_defined() -> None:
    """Each registered C rule is defined in certq/native/interval.c (directly or by one of its
    rule-making macros)."""
    source = native.read_source("interval.c")
    for o in OPERATIONS.values():
        if not o.structural:
            assert re.search(rf"(\bvoid {o.c_rule}\(|^RULE {o.c_rule}\(|^[A-Z_]+\({o.c_rule},)",
                             source, re.M), (o.name, o.c_rule)


def test_a_record_without_its_rules_is_refused() -> None:
    """A registered operation must bring a numpy rule of its arity and a C rule; one whose
    float evaluation makes or drops NaN marks it, so its rule takes flags."""
    fmin, neg = OPERATIONS[code("fmin")], OPERATIONS[code("neg")]
    with pytest.raises(TypeError, match="without a C rule"):
        dataclasses.replace(fmin, c_rule=None)
    with pytest.raises(TypeError, match="without a numpy rule"):
        dataclasses.replace(fmin, rule=None)
    with pytest.raises(TypeError, match="takes 1 arguments, not 1 operands and flags"):
        dataclasses.replace(neg, flagged=True)
    for fact in ("nan_at_inf", "drops_nan"):
        with pytest.raises(TypeError, match="marks float NaNs takes flags"):
            dataclasses.replace(neg, **{fact: True})


_FLOAT_SPECIALS = (-INF, -2.5, -1.0, -0.5, -0.0, 0.0, 0.5, 1.0, 2.5, INF)


@pytest.mark.parametrize("name", sorted(OPS))
def test_the_registry_knows_where_floats_make_or_drop_nan(name: str) -> None:
    """CasADi's float evaluation of each tape at every combination of special operands (NaN
    among them): a NaN from numbers needs an operation that is partial or NaN at infinity, a
    number from a NaN one that drops NaN (whose rule then reads Flags.nan)."""
    fn = _FUNCTIONS[("numpy", name)]
    ops = [OPERATIONS[n.op] for k, n in enumerate(fn.tape.nodes)
           if fn.tape.live[k] and not OPERATIONS[n.op].structural]
    points = np.array(list(itertools.product(_FLOAT_SPECIALS + (np.nan,),
                                             repeat=OPS[name].arity))).T
    values = np.asarray(fn.function(*points), float).reshape(-1)
    fed_nan = np.isnan(points).any(axis=0)
    if (fed_nan & ~np.isnan(values)).any():
        assert any(o.drops_nan for o in ops), points[:, fed_nan & ~np.isnan(values)].T[:3]
    if (~fed_nan & np.isnan(values)).any():
        assert any(o.partial or o.nan_at_inf for o in ops), \
            points[:, ~fed_nan & np.isnan(values)].T[:3]


@pytest.mark.parametrize("name", sorted(OPS))
def test_tape_holds_the_operation(name: str) -> None:
    op = OPS[name]
    syms = ca.vertcat(*[ca.SX.sym(f"v{i}") for i in range(op.arity)])
    assert op.opcode in tape_ops(op.build(*ca.vertsplit(syms)), syms), op_name(op.opcode)


@pytest.mark.parametrize("backend", BACKENDS)
def test_if_else_is_one_selection(backend: str) -> None:
    """An undecided if_else costs the hull of its branches, not the sum of both halves."""
    (b,) = _FUNCTIONS[(backend, "if_else")]([(0.0, 1.0), (0.0, 1.0), (10.0, 11.0)])
    assert b.lo <= 0.0 and 11.0 <= b.hi < 11.5 and b.jump


def test_exact_results() -> None:
    """Regression values: each was wrong before (NaN lower bounds, overflow, losses)."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = IntervalFunction(ca.Function("f", [x], [3 * ca.log(x)]))
    (b,) = f([(0.0, 1.0)])
    assert b.lo == -INF and b.undefined          # the defined part reaches -inf
    (b,) = _FUNCTIONS[("numpy", "exp")]([(800.0, 801.0)])
    assert b.lo > 1e308 and b.hi == INF and not b.undefined
    g = IntervalFunction(ca.Function("g", [x, y], [x**y]))
    (b,) = g([(2.0, 2.0), (2.0, np.array([2.0, 3.0]))])
    assert b.lo.shape == (2,) and b.hi[1] >= 8.0 and not b.undefined.any()


# --------------------------------------------------------------- if_else fusion zoo
def _zoo() -> list[tuple[str, Callable, Callable]]:
    """Sums of if_else_zero halves; only a genuine pair may be fused into one selection."""
    iez = lambda c, a: ca.if_else(c, a, 0)  # noqa: E731
    m_iez = lambda c, a: a if c != 0 else 0  # noqa: E731
    return [
        ("pair", lambda c, d, a, b: ca.if_else(c, a, b), lambda c, d, a, b: a if c != 0 else b),
        ("unrelated", lambda c, d, a, b: iez(c, a) + iez(d, b),
         lambda c, d, a, b: m_iez(c, a) + m_iez(d, b)),
        ("not_other", lambda c, d, a, b: iez(c, a) + iez(ca.logic_not(d), b),
         lambda c, d, a, b: m_iez(c, a) + m_iez(d == 0, b)),
        ("same_cond", lambda c, d, a, b: iez(c, a) + iez(c, b),
         lambda c, d, a, b: m_iez(c, a) + m_iez(c, b)),
        ("swapped", lambda c, d, a, b: iez(ca.logic_not(c), a) + iez(c, b),
         lambda c, d, a, b: m_iez(c == 0, a) + m_iez(c, b)),
        ("difference", lambda c, d, a, b: iez(c, a) - iez(ca.logic_not(c), b),
         lambda c, d, a, b: m_iez(c, a) - m_iez(c == 0, b)),
        ("product", lambda c, d, a, b: iez(c, a) * iez(ca.logic_not(c), b),
         lambda c, d, a, b: m_iez(c, a) * m_iez(c == 0, b)),
        ("double_not", lambda c, d, a, b: ca.if_else(ca.logic_not(c), a, b),
         lambda c, d, a, b: a if c == 0 else b),
        ("numeric_cond", lambda c, d, a, b: ca.if_else(c - d, a, b),
         lambda c, d, a, b: a if c - d != 0 else b),
        ("nested", lambda c, d, a, b: ca.if_else(c, ca.if_else(d, a, b), a - b),
         lambda c, d, a, b: (a if d != 0 else b) if c != 0 else a - b),
        ("shared_half", lambda c, d, a, b: ca.if_else(c, a, b) + iez(c, a),
         lambda c, d, a, b: (a if c != 0 else b) + m_iez(c, a)),
        ("cond_in_branch", lambda c, d, a, b: ca.if_else(c < d, c, d) * b,
         lambda c, d, a, b: (c if c < d else d) * b),
    ]


def _zoo_function(name: str, build: Callable) -> IntervalFunction:
    s = ca.SX.sym("s", 4)
    return IntervalFunction(ca.Function(name, [s], [build(*ca.vertsplit(s))]))


_ZOO = {name: (_zoo_function(name, build), exact) for name, build, exact in _zoo()}
_FLAG = st.sampled_from([(0.0, 0.0), (1.0, 1.0), (0.0, 1.0), (-1.0, 0.0), (-0.0, -0.0),
                         (1.0, 2.0)])


def _run_zoo(name: str, data) -> None:
    fn, exact = _ZOO[name]
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    box_list = [data.draw(_FLAG), data.draw(_FLAG),
                data.draw(boxes(_ZERO, 100.0)), data.draw(boxes(_ZERO, 100.0))]
    (b,) = fn([(np.float64(lo), np.float64(hi)) for lo, hi in box_list])
    for p in combos([box_points(bx, rng) for bx in box_list], rng, 6):
        v = exact(*map(_mp, p))
        assert mp.mpf(float(b.lo)) <= v <= mp.mpf(float(b.hi)), (name, box_list, p, b)


@pytest.mark.parametrize("name", sorted(_ZOO))
@sweep(FAST // 3)
@given(data=st.data())
def test_if_else_patterns(name: str, data) -> None:
    _run_zoo(name, data)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(_ZOO))
@sweep(SLOW // 3)
@given(data=st.data())
def test_if_else_patterns_slow(name: str, data) -> None:
    _run_zoo(name, data)


def test_untaken_branch_flags_do_not_count() -> None:
    """if_else(x > 0, log(x), 0) is defined everywhere; a branch that cannot be taken on a
    box contributes neither its domain escapes nor its jumps."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = IntervalFunction(ca.Function("f", [x], [ca.if_else(x > 0, ca.log(x), 0)]))
    assert not f([(-2.0, -1.0)])[0].undefined
    assert not f([(1.0, 2.0)])[0].undefined
    b = f([(-1.0, 1.0)])[0]
    assert b.undefined and b.jump
    g = IntervalFunction(ca.Function("g", [x, y], [ca.if_else(x > 5, ca.floor(y), ca.sqrt(x))]))
    b = g([(1.0, 2.0), (0.5, 1.5)])[0]
    assert not b.jump and not b.undefined
    b = g([(6.0, 7.0), (0.5, 1.5)])[0]
    assert b.jump and not b.undefined


# ------------------------------------------- a partial operation feeding any other one
_PARTIAL = {"log": (0.0,), "log1p": (-1.0,), "sqrt": (0.0,), "asin": (-1.0, 1.0),
            "acos": (-1.0, 1.0), "acosh": (1.0,), "atanh": (-1.0, 1.0), "inv": (0.0,),
            "constpow_2.5": (0.0,), "constpow_-1.5": (0.0,)}  # edges of their domains
_CONSUMERS = sorted(OPS)  # every operation, fed at each of its operands


@st.composite
def edge_boxes(draw, edges: tuple[float, ...]) -> Box:
    """A box that touches or straddles a domain edge."""
    e = draw(st.sampled_from(edges))
    reach = st.one_of(st.just(0.0), st.just(5e-324), st.floats(0, 2, allow_nan=False))
    return (e - draw(reach), e + draw(reach))


@lru_cache(maxsize=None)
def _feed_function(inner: str, outer: str, at: int) -> tuple[IntervalFunction, bool]:
    """outer with inner(x) as operand ``at`` and y as the others (outer(inner(x), y),
    outer(y, inner(x)), ...), and whether the tape holds both operations: CasADi may simplify
    (y / (1 / x) is x * y), and flags are only checked on a literal tape."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    operands = [y] * OPS[outer].arity
    operands[at] = OPS[inner].build(x)
    expr = OPS[outer].build(*operands)
    literal = {OPS[inner].opcode, OPS[outer].opcode} <= tape_ops(expr, ca.vertcat(x, y))
    return IntervalFunction(ca.Function("feed", [x, y], [expr])), literal


def _run_feed(outer_name: str, data) -> None:
    """outer(inner(x), y) with x at inner's domain edge: the defined part of inner (which may
    reach +-inf) must survive outer, whatever NaN or infinite bounds inner produced; and where
    inner's float value is NaN, outer's float value (which may drop the NaN: C's fmin, a
    comparison, a NaN condition) must lie in the enclosure or be NaN on an undefined box."""
    name = data.draw(st.sampled_from(sorted(_PARTIAL)))
    inner, outer = OPS[name], OPS[outer_name]
    at = data.draw(st.integers(0, outer.arity - 1))
    fn, literal = _feed_function(name, outer_name, at)
    bx, by = data.draw(edge_boxes(_PARTIAL[name])), data.draw(boxes(_ZERO, 4.0, unbounded=True))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    (b,) = fn([(np.float64(bx[0]), np.float64(bx[1])), (np.float64(by[0]), np.float64(by[1]))])
    where = (name, outer_name, at, bx, by, b)
    # a branch of if_else(y, a, b) counts only where y lets it be taken
    used = at == 0 or not outer_name.startswith("if_else") or \
        (_may_be_nonzero(by) if at == 1 else _may_be_zero(by))
    if inner.escapes(bx) and literal and used:
        assert b.undefined, where
    for px, py in combos([box_points(bx, rng), box_points(by, rng)], rng, 6):
        u = inner.exact(_mp(px))
        if u is None:
            continue
        operands = [_mp(py)] * outer.arity
        operands[at] = u
        v = outer.exact(*operands)
        if v is None:
            assert b.undefined or not literal, (where, px, py)
        else:
            assert mp.mpf(float(b.lo)) <= v <= mp.mpf(float(b.hi)), (where, px, py, v)
    check_float(fn, b, [float_points(bx, rng), float_points(by, rng)], rng, 6, where)


@pytest.mark.parametrize("outer", _CONSUMERS)
@sweep(FAST // 4)
@given(data=st.data())
def test_partial_operation_feeding_another(outer: str, data) -> None:
    _run_feed(outer, data)


@pytest.mark.slow
@pytest.mark.parametrize("outer", _CONSUMERS)
@sweep(SLOW // 4)
@given(data=st.data())
def test_partial_operation_feeding_another_slow(outer: str, data) -> None:
    _run_feed(outer, data)


# ------------------------------------------------------------- random compositions
class _Skip(Exception):
    """A point where a sub-expression is undefined or beyond the float range."""


_TREE_OPS = [n for n, o in OPS.items() if o.arity <= 2 and n not in ("if_else_zero",)]
_CONSTS = st.one_of(st.sampled_from([0.0, 1.0, -1.0, 2.0, 0.5, -2.5, 3.0, float(np.pi)]),
                    st.floats(-10, 10, allow_nan=False))


def _has_var(t) -> bool:
    return t[0] == "var" or (t[0] != "const" and any(_has_var(c) for c in t[2:]))


@st.composite
def trees(draw, depth: int, n_vars: int):
    """An expression tree; every operation node depends on a variable (no constant folding)."""
    leaf = st.one_of(st.integers(0, n_vars - 1).map(lambda i: ("var", i)),
                     _CONSTS.map(lambda c: ("const", c)))
    if depth == 0 or draw(st.integers(0, 4)) == 0:
        return draw(leaf)
    kind = draw(st.sampled_from(("op",) * 6 + ("if",)))
    var = ("var", draw(st.integers(0, n_vars - 1)))
    if kind == "if":
        cond = draw(trees(depth - 1, n_vars))
        cond = cond if _has_var(cond) else var
        return ("if", "", cond, draw(trees(depth - 1, n_vars)), draw(trees(depth - 1, n_vars)))
    name = draw(st.sampled_from(_TREE_OPS))
    kids = [draw(trees(depth - 1, n_vars)) for _ in range(OPS[name].arity)]
    if not any(_has_var(k) for k in kids):
        kids[0] = var
    return ("op", name, *kids)


def _tree_constants(t) -> set[float]:
    if t[0] == "const":
        return {abs(t[1])}
    return set().union(*(_tree_constants(k) for k in t[2:])) if t[0] != "var" else set()


def reassociated(t, fn: ca.Function) -> bool:
    """Whether CasADi folded constants of the tree into new ones (c1 * (y * c2) is stored as
    fl(c1 * c2) * y): the tape then differs from the tree by roundings of its own."""
    consts = _tree_constants(t) | {0.0, 1.0}
    return any(abs(fn.instruction_constant(k)) not in consts for k in range(fn.n_instructions())
               if fn.instruction_id(k) == ca.OP_CONST)


def to_sx(t, syms: list[ca.SX], folded: list[ca.SX] | None = None) -> ca.SX:
    """The CasADi expression of a tree; operation nodes that CasADi folds to a constant (it
    simplifies x / x to 1, then rounds exp(1)) are collected in ``folded``."""
    if t[0] == "var":
        return syms[t[1]]
    if t[0] == "const":
        return ca.SX(t[1])
    kids = [to_sx(k, syms, folded) for k in t[2:]]
    r = ca.if_else(*kids) if t[0] == "if" else OPS[t[1]].build(*kids)
    if folded is not None and r.is_constant():
        folded.append(r)
    return r


def to_mp(t, point: tuple[mp.mpf, ...]) -> mp.mpf:
    """Exact value of a tree; raises _Skip where a sub-expression is undefined or huge."""
    if t[0] == "var":
        return point[t[1]]
    if t[0] == "const":
        return mp.mpf(t[1])
    if t[0] == "if":
        return to_mp(t[3] if to_mp(t[2], point) != 0 else t[4], point)
    kids = [to_mp(k, point) for k in t[2:]]
    if t[1] in ("sin", "cos", "tan") and abs(kids[0]) > 1e6:
        raise _Skip
    v = OPS[t[1]].exact(*kids)
    if v is None or not mp.isfinite(v) or abs(v) > 1e300:
        raise _Skip
    return v


_TREE_CENTRES = st.sampled_from([0.0, 1.0, -1.0, 0.5, float(np.pi / 2)])


def tree_box() -> st.SearchStrategy:
    return boxes(_TREE_CENTRES, 4.0)


def _run_tree(data, n_vars: int) -> None:
    t = data.draw(trees(data.draw(st.integers(1, 5)), n_vars))
    syms, folded = [ca.SX.sym(f"x{i}") for i in range(n_vars)], []
    tape = ca.Function("tree", syms, [to_sx(t, syms, folded)])
    assume(not folded and not reassociated(t, tape))
    fn = IntervalFunction(tape)
    box_list = [data.draw(tree_box()) for _ in range(n_vars)]
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    (b,) = fn([(np.float64(lo), np.float64(hi)) for lo, hi in box_list])
    for p in combos([box_points(bx, rng) for bx in box_list], rng, 6):
        try:
            v = to_mp(t, tuple(map(_mp, p)))
        except _Skip:
            continue
        assert mp.mpf(float(b.lo)) <= v <= mp.mpf(float(b.hi)), (t, box_list, p, v, b)
    check_float(fn, b, [float_points(bx, rng) for bx in box_list], rng, 6, (t, box_list))


@pytest.mark.parametrize("n_vars", [2, 3])
@sweep(FAST)
@given(data=st.data())
def test_random_composition_sound(n_vars: int, data) -> None:
    _run_tree(data, n_vars)


@pytest.mark.slow
@pytest.mark.parametrize("n_vars", [2, 3])
@sweep(SLOW)
@given(data=st.data())
def test_random_composition_sound_slow(n_vars: int, data) -> None:
    _run_tree(data, n_vars)


# ------------------------------------------------------------------ grid evaluation
def _grid_expr():
    x0, x1, u = ca.SX.sym("x0"), ca.SX.sym("x1"), ca.SX.sym("u")
    e = ca.SX(2, 2)
    e[0, 0] = ca.sin(x0) * x1 + ca.fmax(x0, x1)
    e[1, 0] = ca.if_else(u > 0, ca.log(u), ca.floor(x0) * u)
    e[1, 1] = ca.exp(x1) / (1 + u**2)
    exact = {(0, 0): lambda x0, x1, u: mp.sin(x0) * x1 + max(x0, x1),
             (1, 0): lambda x0, x1, u: mp.log(u) if u > 0 else mp.floor(x0) * u,
             (1, 1): lambda x0, x1, u: mp.exp(x1) / (1 + u * u)}
    return e, [ca.vertcat(x0, x1), u], exact


@st.composite
def axis_boxes(draw, k_max: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    k = draw(st.integers(1, k_max))
    b = [[draw(boxes(_ZERO, 3.0)) for _ in range(width)] for _ in range(k)]
    return np.array(b)[..., 0], np.array(b)[..., 1]


def _run_grid(data) -> None:
    expr, axes, exact = _grid_expr()
    ax0, ax1 = data.draw(axis_boxes(4, 2)), data.draw(axis_boxes(5, 1))
    g = bound_on_grid(expr, axes, [ax0, ax1])
    grid = (ax0[0].shape[0], ax1[0].shape[0])
    assert g.shape == (2, 2) and g.grid_shape == grid
    assert set(g.lo) == {(0, 0), (1, 0), (1, 1)}
    assert g.entry(0, 1) == (0.0, 0.0) and not any(g.flags(0, 1))
    assert np.shape(g.lo[(0, 0)]) == (grid[0], 1)  # depends on axis 0 only
    per_box = IntervalFunction(ca.Function("f", [ca.vertcat(*axes)], [ca.vec(expr)]))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    for i in range(grid[0]):
        for j in range(grid[1]):
            cell = [(ax0[0][i, 0], ax0[1][i, 0]), (ax0[0][i, 1], ax0[1][i, 1]),
                    (ax1[0][j, 0], ax1[1][j, 0])]
            singles = per_box([(np.float64(lo), np.float64(hi)) for lo, hi in cell])
            for (flat, _), b in zip(per_box.positions, singles):
                key = (flat % 2, flat // 2)
                got = [np.broadcast_to(a, grid)[i, j] for a in
                       (g.lo[key], g.hi[key], g.jump[key], g.undefined[key])]
                assert got == [b.lo, b.hi, b.jump, b.undefined], (key, cell)
                for p in combos([box_points(c, rng) for c in cell], rng, 3):
                    v = exact[key](*map(_mp, p))
                    assert mp.mpf(float(got[0])) <= v <= mp.mpf(float(got[1])), (key, cell, p)


@sweep(FAST // 5)
@given(data=st.data())
def test_grid_matches_per_box(data) -> None:
    _run_grid(data)


@pytest.mark.slow
@sweep(SLOW // 5)
@given(data=st.data())
def test_grid_matches_per_box_slow(data) -> None:
    _run_grid(data)


def test_broadcast_shapes() -> None:
    """Each output keeps the shape of the inputs it depends on; the rest broadcasts."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = IntervalFunction(ca.Function("f", [x, y], [ca.vertcat(ca.sin(x), x * y, 2.0)]))
    lo0, lo1 = np.zeros((3, 1)), np.zeros((1, 4))
    b = f([(lo0, lo0 + 1), (lo1, lo1 + 2)])
    assert [np.shape(v.lo) for v in b] == [(3, 1), (3, 4), ()]
    assert f.positions == [(0, 0), (1, 0), (2, 0)] and f.n_inputs == 2
    with pytest.raises(ValueError):
        f([(0.0, 1.0)])
    with pytest.raises(ValueError):
        IntervalFunction(ca.Function("two", [x], [x, x]))


# --------------------------------------------------------------- differentiable form
_SMOOTH = ["add", "sub", "mul", "neg", "sq", "twice", "sin", "cos", "atan", "tanh", "exp",
           "fmin", "fmax", "hypot", "fabs"]


@st.composite
def smooth_trees(draw, depth: int):
    if depth == 0 or draw(st.integers(0, 3)) == 0:
        return draw(st.one_of(st.integers(0, 1).map(lambda i: ("var", i)),
                              _CONSTS.map(lambda c: ("const", c))))
    name = draw(st.sampled_from(_SMOOTH))
    kids = [draw(smooth_trees(depth - 1)) for _ in range(OPS[name].arity)]
    if not any(_has_var(k) for k in kids):
        kids[0] = ("var", draw(st.integers(0, 1)))
    return ("op", name, *kids)


_DUAL: dict[str, Callable] = {  # (value, derivative) of each smooth operation
    "add": lambda a, b: (a[0] + b[0], a[1] + b[1]),
    "sub": lambda a, b: (a[0] - b[0], a[1] - b[1]),
    "mul": lambda a, b: (a[0] * b[0], a[0] * b[1] + a[1] * b[0]),
    "neg": lambda a: (-a[0], -a[1]), "sq": lambda a: (a[0] ** 2, 2 * a[0] * a[1]),
    "twice": lambda a: (2 * a[0], 2 * a[1]),
    "sin": lambda a: (mp.sin(a[0]), mp.cos(a[0]) * a[1]),
    "cos": lambda a: (mp.cos(a[0]), -mp.sin(a[0]) * a[1]),
    "atan": lambda a: (mp.atan(a[0]), a[1] / (1 + a[0] ** 2)),
    "tanh": lambda a: (mp.tanh(a[0]), (1 - mp.tanh(a[0]) ** 2) * a[1]),
    "exp": lambda a: (mp.exp(a[0]), mp.exp(a[0]) * a[1]),
    "fmin": lambda a, b: a if a[0] < b[0] else b, "fmax": lambda a, b: a if a[0] > b[0] else b,
    "hypot": lambda a, b: (mp.hypot(a[0], b[0]),
                           (a[0] * a[1] + b[0] * b[1]) / mp.hypot(a[0], b[0])),
    "fabs": lambda a: (abs(a[0]), mp.sign(a[0]) * a[1]),
}
_NOISE = mp.mpf(10) ** -45  # far below float resolution, far above 60-digit rounding


def to_dual(t, point: tuple[mp.mpf, ...], j: int, kinks: list[mp.mpf]) -> tuple[mp.mpf, mp.mpf]:
    """Exact value and derivative in variable j of a smooth tree (forward mode, 60 digits);
    records in ``kinks`` how close each fmin/fmax/fabs/hypot comes to its kink, and raises
    _Skip at a kink (the derivative is then the hull of both sides, not one value)."""
    if t[0] == "var":
        return point[t[1]], mp.mpf(int(t[1] == j))
    if t[0] == "const":
        return mp.mpf(t[1]), mp.mpf(0)
    kids = [to_dual(k, point, j, kinks) for k in t[2:]]
    v = [k[0] for k in kids]
    if t[1] in ("fmin", "fmax"):
        kinks.append(abs(v[0] - v[1]) / (1 + abs(v[0]) + abs(v[1])))
    elif t[1] in ("fabs", "hypot"):
        kinks.append(max(abs(x) for x in v))
    if kinks and kinks[-1] < _NOISE:
        raise _Skip
    out = _DUAL[t[1]](*kids)
    if not mp.isfinite(out[0]) or abs(out[0]) > 1e300 or abs(out[1]) > 1e300:
        raise _Skip
    return out


def _run_diff(data) -> None:
    t = data.draw(smooth_trees(4))
    t = t if _has_var(t) else ("var", 0)
    if "fm" not in repr(t):
        t = ("op", data.draw(st.sampled_from(("fmin", "fmax"))), t, data.draw(smooth_trees(2)))
    z, folded = ca.SX.sym("z", 2), []
    expr = to_sx(t, ca.vertsplit(z), folded)
    assume(not folded)
    form = differentiable_form(expr, z)
    assert not tape_ops(form, z) & {ca.OP_FMIN, ca.OP_FMAX}
    f0, f1 = ca.Function("f0", [z], [expr]), ca.Function("f1", [z], [form])
    assume(not reassociated(t, f0))  # the oracle differentiates the tree, which is the tape
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    for p in rng.uniform(-3, 3, (4, 2)):
        v0, v1 = float(f0(p)), float(f1(p))
        assert v0 == v1 or not (np.isfinite(v0) and np.isfinite(v1)), (t, p)
    jac = IntervalFunction(ca.Function("J", [z], [ca.jacobian(form, z)]))
    box_list = [data.draw(tree_box()) for _ in range(2)]
    bounds = dict(zip(jac.positions, jac([(np.float64(a), np.float64(b)) for a, b in box_list])))
    for p in combos([box_points(bx, rng) for bx in box_list], rng, 4):
        point = tuple(map(_mp, p))
        for j in range(2):
            kinks: list[mp.mpf] = []
            try:
                _, d = to_dual(t, point, j, kinks)
            except _Skip:
                continue
            b = bounds.get((0, j))
            if b is None:
                assert d == 0, (t, j, p, d)
            else:
                assert mp.mpf(float(b.lo)) <= d <= mp.mpf(float(b.hi)), (t, j, box_list, p, d, b)
            if all(x == 0 or 1e-3 <= abs(x) <= 1e3 for x in point) and min(kinks) > 1e-20:
                # the forward-mode oracle agrees with mpmath's numerical differentiation
                order = (1, 0) if j == 0 else (0, 1)
                numeric = mp.diff(lambda a, b: to_mp(t, (a, b)), point, order)
                assert abs(numeric - d) <= mp.mpf(10) ** -30 * (1 + abs(d)), (t, j, p, d, numeric)


@sweep(FAST // 2)
@given(data=st.data())
def test_differentiable_form(data) -> None:
    _run_diff(data)


@pytest.mark.slow
@sweep(SLOW // 2)
@given(data=st.data())
def test_differentiable_form_slow(data) -> None:
    _run_diff(data)


_FOLDING: list[tuple[Callable, Callable]] = [  # (f(c1, c2, y), exact df/dy)
    (lambda c1, c2, y: c1 * y + c2 * y, lambda c1, c2, y: c1 + c2),
    (lambda c1, c2, y: c1 * y - c2 * y, lambda c1, c2, y: c1 - c2),
    (lambda c1, c2, y: y / c1 + c2 * y, lambda c1, c2, y: 1 / c1 + c2),
    (lambda c1, c2, y: (c1 * y) ** 2, lambda c1, c2, y: 2 * c1 * c1 * y),
    (lambda c1, c2, y: c1 * ca.exp(c2 * y), lambda c1, c2, y: c1 * c2 * mp.exp(c2 * y)),
    (lambda c1, c2, y: ca.fmax(c1 * y + c2 * y, 0.5 * y),
     lambda c1, c2, y: c1 + c2 if (c1 + c2) * y > y / 2 else mp.mpf(0.5)),
]


def _run_folding(data) -> None:
    """Differentiation must not round constant arithmetic (CasADi folds d/dy of 0.1*y + 0.7*y
    to the float 0.8 unless differentiable_form keeps the constants opaque)."""
    f, df = data.draw(st.sampled_from(_FOLDING))
    c1, c2 = (data.draw(st.floats(-1e3, 1e3, allow_nan=False).filter(lambda c: abs(c) > 1e-3))
              for _ in range(2))
    y0 = data.draw(st.floats(-10, 10, allow_nan=False))
    y = ca.SX.sym("y")
    expr = ca.jacobian(differentiable_form(f(c1, c2, y), y), y)
    d = df(mp.mpf(c1), mp.mpf(c2), mp.mpf(y0))
    if expr.nnz() == 0:  # CasADi simplified c * y - c * y to 0
        assert d == 0
        return
    (b,) = IntervalFunction(ca.Function("J", [y], [expr]))([(np.float64(y0), np.float64(y0))])
    assert mp.mpf(float(b.lo)) <= d <= mp.mpf(float(b.hi)), (c1, c2, y0, d, b)


@sweep(FAST)
@given(data=st.data())
def test_jacobian_constants_are_not_rounded(data) -> None:
    _run_folding(data)


@pytest.mark.slow
@sweep(SLOW)
@given(data=st.data())
def test_jacobian_constants_are_not_rounded_slow(data) -> None:
    _run_folding(data)


def test_opaque_constants_keep_shapes() -> None:
    """The exact ones of differentiable_form are scalars: a Jacobian entry is still computed
    over the axes it depends on only, and sign(x**2 + c) is 1 only when c > 0."""
    x, y, u = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("u")
    z = ca.vertcat(x, y, u)
    f = ca.vertcat(x + 0.1 * y, y + 0.05 * ca.sin(x) + 0.7 * u * u)
    jac = ca.jacobian(differentiable_form(f, z), z)
    boxes = [(np.linspace(0, 1, k)[:, None],) * 2 for k in (3, 4, 5)]
    g = bound_on_grid(jac, [x, y, u], boxes)
    assert np.shape(g.entry(1, 2)[0]) == (1, 1, 5) and np.shape(g.entry(0, 1)[0]) == ()
    assert np.shape(g.entry(1, 0)[0]) == (3, 1, 1)
    f = IntervalFunction(ca.Function("s", [x], [ca.vertcat(ca.sign(x**2 + 0.5),
                                                           ca.sign(x**2 - 0.5))]))
    one, other = f([(np.zeros(4), np.ones(4))])
    assert (one.lo, one.hi) == (1.0, 1.0) and np.shape(one.lo) == ()
    assert other.jump.all() and list(other.lo) == [-1.0] * 4


# ------------------------------------------------------------------ tape inspection
def test_tape_queries() -> None:
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    z = ca.vertcat(x, y)
    assert may_jump(ca.atan2(y, x), z) and may_jump(ca.floor(x) + y, z)
    assert not may_jump(ca.sin(x) * ca.fmax(x, y), z)
    assert may_be_undefined(ca.log(x), z) and not may_be_undefined(ca.atan2(y, x), z)
    assert op_name(ca.OP_SIN) == "sin" and op_name(ca.OP_IF_ELSE_ZERO) == "if_else_zero"
    check_supported(ca.Function("ok", [z], [ca.erf(x) + ca.hypot(x, y)]), "ok")
    with pytest.raises(UnsupportedOperation, match="fmod"):
        check_supported(ca.Function("bad", [z], [ca.fmod(x, y)]), "bad")
    with pytest.raises(UnsupportedOperation):
        IntervalFunction(ca.Function("bad", [z], [ca.fmod(x, y)]))


# ---------------------------------------------------------------------- compiled tapes
# Entries whose tapes apply only rules registered as IEEE-exact (no libm call): the C rules
# must agree with numpy's bit for bit on them, flags included. The others are checked for
# enclosure above.
_IEEE_OPS = sorted(name for name in OPS if all(OPERATIONS[node.op].ieee
                                               for node in _FUNCTIONS[("numpy", name)].tape.nodes))
needs_c = pytest.mark.skipif(not compiled.available(), reason="no C compiler for compiled tapes")


def _same(a: Bound, b: Bound, shape: tuple[int, ...]) -> bool:
    return all(np.array_equal(np.broadcast_to(getattr(a, f), shape),
                              np.broadcast_to(getattr(b, f), shape), equal_nan=f in ("lo", "hi"))
               for f in ("lo", "hi", "jump", "undefined"))


def _edge_boxes(name: str, arity: int) -> list[list[Box]]:
    return [bl for n, bl in _EDGE if n == name and len(bl) == arity]


@needs_c
@pytest.mark.parametrize("name", _IEEE_OPS)
@sweep(10)
@given(data=st.data())
def test_compiled_agrees_bit_for_bit(name: str, data) -> None:
    """Many boxes at once (drawn as in the enclosure test, plus the edge boxes): the same
    lo, hi, jump and undefined from both evaluators."""
    op = OPS[name]
    box_lists = [_draw_boxes(data, op) for _ in range(60)] + _edge_boxes(name, op.arity)
    args = [(np.array([bl[i][0] for bl in box_lists]), np.array([bl[i][1] for bl in box_lists]))
            for i in range(op.arity)]
    (c,) = _FUNCTIONS[("c", name)](args)
    (n,) = _FUNCTIONS[("numpy", name)](args)
    assert _same(c, n, (len(box_lists),)), name


_ENDS = np.array([-INF, -MAX, -2.0, -1.0, -0.5, -5e-324, -0.0, 0.0, 5e-324, 0.5, 1.0, 2.0, MAX,
                  INF])


def _floor_sqrt(x: ca.SX) -> ca.SX:
    return ca.floor(ca.sqrt(x))


def _end_boxes(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n boxes with ends at zeros of both signs, infinities and small numbers."""
    ends = np.sort(rng.choice(_ENDS, (2, n)), axis=0)
    return ends[0], ends[1]


@needs_c
@pytest.mark.parametrize("name", _IEEE_OPS)
def test_compiled_agrees_with_operands_that_may_be_nan(name: str) -> None:
    """Each operand in turn may be NaN (undefined), the others are y: sqrt(x), or floor(sqrt(x))
    whose bounds may be exactly [0, 0]. The compiled rules read which operands may be NaN as
    numpy's do (Flags.nan), bit for bit."""
    rng = np.random.default_rng(5)
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    for at, source in itertools.product(range(OPS[name].arity), (ca.sqrt, _floor_sqrt)):
        operands = [y] * OPS[name].arity
        operands[at] = source(x)
        tape = ca.Function("fed", [x, y], [OPS[name].build(*operands)])
        args = [_end_boxes(rng, 300), _end_boxes(rng, 300)]
        (c,) = IntervalFunction(tape, backend="c")(args)
        (n,) = IntervalFunction(tape, backend="numpy")(args)
        assert _same(c, n, (300,)), (name, at)


def _run_tree_batch(data, n_vars: int) -> None:
    """A random tree over 40 boxes per variable at once, compiled: enclosure of the exact and
    the float values at sampled points of each box, and bit-for-bit agreement with numpy when
    the tree calls no libm function."""
    t = data.draw(trees(data.draw(st.integers(1, 5)), n_vars))
    syms, folded = [ca.SX.sym(f"x{i}") for i in range(n_vars)], []
    tape = ca.Function("tree", syms, [to_sx(t, syms, folded)])
    assume(not folded and not reassociated(t, tape))
    box_lists = [[data.draw(tree_box()) for _ in range(n_vars)] for _ in range(40)]
    args = [(np.array([bl[i][0] for bl in box_lists]), np.array([bl[i][1] for bl in box_lists]))
            for i in range(n_vars)]
    compiled_fn = IntervalFunction(tape, backend="c")
    (c,) = compiled_fn(args)
    (n,) = IntervalFunction(tape, backend="numpy")(args)
    if not (_tree_ops(t) - set(_IEEE_OPS)):
        assert _same(c, n, (len(box_lists),)), t
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    ends = [np.broadcast_to(getattr(c, f), (40,)) for f in ("lo", "hi", "jump", "undefined")]
    for k, bl in enumerate(box_lists):
        lo, hi = ends[0][k], ends[1][k]
        for p in combos([box_points(bx, rng) for bx in bl], rng, 2):
            try:
                v = to_mp(t, tuple(map(_mp, p)))
            except _Skip:
                continue
            assert mp.mpf(float(lo)) <= v <= mp.mpf(float(hi)), (t, bl, p, v)
        check_float(compiled_fn, Bound(*(e[k] for e in ends)),
                    [float_points(bx, rng) for bx in bl], rng, 2, (t, bl))


def _tree_ops(t) -> set[str]:
    if t[0] in ("var", "const"):
        return set()
    own = {"if_else"} if t[0] == "if" else {t[1]}
    return own.union(*(_tree_ops(k) for k in t[2:]))


@needs_c
@pytest.mark.parametrize("n_vars", [2, 3])
@sweep(12)
@given(data=st.data())
def test_compiled_random_composition(n_vars: int, data) -> None:
    _run_tree_batch(data, n_vars)


@pytest.mark.slow
@needs_c
@pytest.mark.parametrize("n_vars", [2, 3])
@sweep(120)
@given(data=st.data())
def test_compiled_random_composition_slow(n_vars: int, data) -> None:
    _run_tree_batch(data, n_vars)


def _slab_expr():
    """A tape with parts over one, two and three axes, a jump and a domain edge."""
    x, y, u = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("u")
    inner = ca.sqrt(u * u + y) * (u - 0.25)
    e = ca.vertcat(x + inner, ca.if_else(y > u, x * y, inner / y), u * u - 1.0)
    return ca.Function("slab", [x, y, u], [e])


@needs_c
def test_compiled_grid_matches_numpy_slab_by_slab() -> None:
    """Slab after slab of rows, cells and centres alternating, as an abstraction calls it: the
    compiled tape reuses what does not depend on the slab's axis and stays equal to numpy."""
    rng = np.random.default_rng(7)
    fc = IntervalFunction(_slab_expr(), backend="c")
    fn = IntervalFunction(_slab_expr(), "f", "numpy")
    y = np.sort(rng.uniform(-1, 2, (2, 1, 30, 1)), axis=0)
    u = np.sort(rng.uniform(-1, 1, (2, 1, 1, 20)), axis=0)
    centres = [(y.mean(0), y.mean(0)), (u.mean(0), u.mean(0))]
    for start in range(0, 12, 3):
        for rows in ((1,), (3,)):
            x = np.sort(rng.uniform(-2, 2, (2, rows[0], 1, 1)), axis=0) + start
            for boxes_ in ([(x[0], x[1]), (y[0], y[1]), (u[0], u[1])],
                           [(x.mean(0), x.mean(0))] + centres):
                shape = (rows[0], 30, 20)
                for a, b in zip(fc(boxes_), fn(boxes_)):
                    assert _same(a, b, shape)


@needs_c
def test_compiled_results_are_read_only() -> None:
    """Arrays a kernel may hand to a later call cannot be changed by the caller."""
    f = IntervalFunction(_slab_expr(), backend="c")
    b = f([(np.zeros((5, 1, 1)), np.ones((5, 1, 1))), (np.ones((1, 4, 1)), np.ones((1, 4, 1))),
           (np.zeros((1, 1, 3)), np.ones((1, 1, 3)))])[0]
    with pytest.raises(ValueError):
        b.lo[...] = 0.0


def test_backend_is_checked(monkeypatch) -> None:
    x = ca.SX.sym("x")
    with pytest.raises(ValueError, match="backend"):
        IntervalFunction(ca.Function("f", [x], [x]), backend="fortran")
    monkeypatch.setenv("CERTQ_NATIVE", "0")
    assert not compiled.available()
    with pytest.raises(RuntimeError, match="C compiler"):
        IntervalFunction(ca.Function("g", [x], [x * 3.0]), backend="c")([(0.0, 1.0)])
    # "auto" falls back to numpy when compiled tapes are switched off
    big = np.arange(10_000.0)
    (b,) = IntervalFunction(ca.Function("h", [x], [x * 3.0]))([(big, big)])
    assert np.all(b.lo <= 3 * big) and np.all(b.hi >= 3 * big)
