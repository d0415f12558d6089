"""FloatErrorBound against a referee: |CasADi's float evaluation - the exact value| <= E.

The referee walks CasADi's own instruction list (not certq's tape reader) with exact real
semantics in mpmath at 60 digits; the float value is CasADi's numeric evaluation. Seeded
random expressions rooted at every registered operation are checked over random boxes (point,
a few ulps, small, wide, touching 0, large magnitudes) at corners, one ulp inside, -0.0, 0
and interior points. Unit tests per rule family with adversarial values and a mutation check
on a pendulum's RK4 step follow.
"""

from __future__ import annotations

import dataclasses
import itertools
from fractions import Fraction
from typing import Callable

import casadi as ca
import mpmath as mp
import numpy as np
import pytest

from certq.inclusion import FloatErrorBound
from certq.inclusion.interval import LIBM_ULPS
from certq.inclusion.ops import OPERATIONS, Operation
from certq.inclusion.tape import Tape

mp.mp.dps = 60
INF = float("inf")
X, Y = ca.SX.sym("x"), ca.SX.sym("y")


# ------------------------------------------------------------------- exact semantics
def _where(ok: bool, value: Callable[[], mp.mpf]) -> mp.mpf | None:
    return value() if ok else None


HUGE = 10_000  # e**HUGE is far beyond the floats, and mpmath would take ages on e**1e300
UNKNOWN = "unknown"  # an exact value the referee cannot tell (inf - inf of two huge values)


def _exp_of(t: mp.mpf, value: Callable[[], mp.mpf], tiny: float = 0.0,
            huge: mp.mpf = mp.inf) -> mp.mpf:
    """value() of an exponential e**t, ``huge`` (an infinity, beyond every float) above HUGE
    and ``tiny`` below -HUGE (off by less than e**-HUGE = 1e-4342)."""
    if t > HUGE:
        return huge
    return mp.mpf(tiny) if t < -HUGE else value()


def _pow(x: mp.mpf, y: mp.mpf) -> mp.mpf | None:
    """Real x**y: any exponent for x > 0, integers for x < 0, non-negative ones at 0."""
    if x == 0:
        return None if y < 0 else mp.mpf(1 if y == 0 else 0)
    if x < 0 and y != mp.floor(y):
        return None
    sign = -1 if x < 0 and int(y) % 2 else 1
    return _exp_of(y * mp.log(abs(x)), lambda: sign * mp.power(abs(x), y), huge=sign * mp.inf)


def _truth(b: bool) -> mp.mpf:
    return mp.mpf(1 if b else 0)


EXACT: dict[int, Callable[..., mp.mpf | None]] = {
    ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b, ca.OP_MUL: lambda a, b: a * b,
    ca.OP_DIV: lambda a, b: _where(b != 0, lambda: a / b), ca.OP_NEG: lambda a: -a,
    ca.OP_TWICE: lambda a: 2 * a, ca.OP_INV: lambda a: _where(a != 0, lambda: 1 / a),
    ca.OP_SQ: lambda a: a * a, ca.OP_FABS: abs, ca.OP_FMIN: min, ca.OP_FMAX: max,
    ca.OP_SQRT: lambda a: _where(a >= 0, lambda: mp.sqrt(a)),
    ca.OP_EXP: lambda a: _exp_of(a, lambda: mp.exp(a)),
    ca.OP_EXPM1: lambda a: _exp_of(a, lambda: mp.expm1(a), -1.0),
    ca.OP_LOG: lambda a: _where(a > 0, lambda: mp.log(a)),
    ca.OP_LOG1P: lambda a: _where(a > -1, lambda: mp.log1p(a)),
    ca.OP_ASIN: lambda a: _where(abs(a) <= 1, lambda: mp.asin(a)),
    ca.OP_ACOS: lambda a: _where(abs(a) <= 1, lambda: mp.acos(a)), ca.OP_ATAN: mp.atan,
    ca.OP_SINH: lambda a: _exp_of(abs(a), lambda: mp.sinh(a), huge=mp.sign(a) * mp.inf),
    ca.OP_COSH: lambda a: _exp_of(abs(a), lambda: mp.cosh(a)), ca.OP_TANH: mp.tanh,
    ca.OP_ASINH: mp.asinh,
    ca.OP_ACOSH: lambda a: _where(a >= 1, lambda: mp.acosh(a)),
    ca.OP_ATANH: lambda a: _where(abs(a) < 1, lambda: mp.atanh(a)), ca.OP_ERF: mp.erf,
    ca.OP_HYPOT: mp.hypot, ca.OP_POW: _pow, ca.OP_CONSTPOW: _pow, ca.OP_SIN: mp.sin,
    ca.OP_COS: mp.cos, ca.OP_TAN: mp.tan,
    ca.OP_ATAN2: lambda y, x: mp.mpf(0) if x == 0 and y == 0 else mp.atan2(y, x),
    ca.OP_FLOOR: mp.floor, ca.OP_CEIL: mp.ceil, ca.OP_SIGN: mp.sign,
    ca.OP_LT: lambda a, b: _truth(a < b), ca.OP_LE: lambda a, b: _truth(a <= b),
    ca.OP_EQ: lambda a, b: _truth(a == b), ca.OP_NE: lambda a, b: _truth(a != b),
    ca.OP_NOT: lambda a: _truth(a == 0), ca.OP_AND: lambda a, b: _truth(a != 0 and b != 0),
    ca.OP_OR: lambda a, b: _truth(a != 0 or b != 0),
    ca.OP_IF_ELSE_ZERO: lambda c, a: mp.mpf(0) if c == 0 else a,  # a may be None (undefined)
}


def _offsets(fn: ca.Function) -> np.ndarray:
    """Where each input's nonzeros start among the scalar inputs."""
    return np.cumsum([0] + [fn.nnz_in(i) for i in range(fn.n_in())])


def _exact_op(op: int, args: list) -> object:
    """One operation in exact arithmetic: None if an operand is undefined (a condition, for
    if_else_zero, whose untaken branch does not count), UNKNOWN if one is, or for NaN."""
    known = args[:1] if op == ca.OP_IF_ELSE_ZERO else args
    if any(a is None for a in known):
        return None
    if any(a is UNKNOWN for a in known):
        return UNKNOWN
    r = EXACT[op](*args)
    return UNKNOWN if isinstance(r, mp.mpf) and mp.isnan(r) else r


def exact_values(fn: ca.Function, point: tuple[float, ...]) -> list:
    """The outputs of fn's instruction list at ``point`` in exact arithmetic: a number (an
    infinity beyond every float), None where undefined, or UNKNOWN."""
    offsets = _offsets(fn)
    work: dict[int, object] = {}
    out: dict[int, object] = {}
    for k in range(fn.n_instructions()):
        op, ins = fn.instruction_id(k), fn.instruction_input(k)
        res = fn.instruction_output(k)
        if op == ca.OP_CONST:
            c = fn.instruction_constant(k)  # CasADi folds log(-0.7) into a NaN constant
            work[res[0]] = mp.mpf(c) if np.isfinite(c) else None
        elif op == ca.OP_INPUT:
            work[res[0]] = mp.mpf(point[offsets[ins[0]] + ins[1]])
        elif op == ca.OP_OUTPUT:
            out[res[1]] = work[ins[0]]
        elif op == ca.OP_ASSIGN:
            work[res[0]] = work[ins[0]]
        else:
            work[res[0]] = _exact_op(op, [work[i] for i in ins])
    return [out[t] for t in range(fn.nnz_out(0))]


# ------------------------------------------------------------------------ the referee
def samples(lo: float, hi: float, rng: np.random.Generator) -> list[float]:
    """Ends, one ulp inside them, the midpoint, two interior points, and -0.0 / 0.0 if held."""
    pts = {lo, hi, float(np.nextafter(lo, INF)), float(np.nextafter(hi, -INF)),
           lo + (hi - lo) / 2, *rng.uniform(lo, hi, 2)}
    out = sorted(p for p in pts if lo <= p <= hi)
    return out + ([-0.0, 0.0] if lo <= 0 <= hi else [])


def _show(fn: ca.Function, p: tuple, f: float, v: object, e: float) -> str:
    return f"{fn.call(fn.sx_in())[0]} at {p}: float {f!r}, exact {v}, E {e!r}"


def worst_gap(fn: ca.Function, boxes: list[tuple[float, float]], rng: np.random.Generator,
              max_points: int = 48) -> tuple[list[float], list[mp.mpf], list[tuple]]:
    """E per output over the box, the largest |float - exact| seen per output, and the
    witnesses; asserts every sample against E (inf owed where the exact value is undefined,
    or beyond the floats, or the float not finite)."""
    bound = FloatErrorBound(fn)
    e = [float(v) for v in bound(boxes)]
    grid = list(itertools.product(*(samples(lo, hi, rng) for lo, hi in boxes)))
    if len(grid) > max_points:
        keep = rng.choice(len(grid), max_points, replace=False)
        grid = [grid[i] for i in sorted(keep)]
    points = np.array(grid).T  # one row per scalar input
    offsets = _offsets(fn)
    floats = np.array(fn(*(points[offsets[i]:offsets[i + 1]] for i in range(fn.n_in()))))
    floats = floats.reshape(fn.nnz_out(0), len(grid))
    worst = [mp.mpf(0)] * len(e)
    witness: list[tuple] = [()] * len(e)
    for q, p in enumerate(grid):
        for i, v in enumerate(exact_values(fn, p)):
            f = float(floats[i, q])
            if v is UNKNOWN:
                continue
            if v is None or not np.isfinite(f):
                assert e[i] == INF, _show(fn, p, f, v, e[i])
                continue
            gap = abs(mp.mpf(f) - v)
            assert gap <= mp.mpf(e[i]), _show(fn, p, f, v, e[i])
            if gap > worst[i]:
                worst[i], witness[i] = gap, p
    return e, worst, witness


# ------------------------------------------------------------------ random expressions
_EXPONENTS = itertools.cycle((2.5, -1.5, 0.7, 1.3, -0.5))  # of constpow (integers are rewritten)
BUILDERS: dict[str, tuple[int, Callable[..., ca.SX]]] = {
    "add": (2, lambda a, b: a + b), "sub": (2, lambda a, b: a - b),
    "mul": (2, lambda a, b: a * b), "div": (2, lambda a, b: a / b), "neg": (1, lambda a: -a),
    "twice": (1, lambda a: a + a), "inv": (1, lambda a: 1 / a), "sq": (1, lambda a: a * a),
    "fabs": (1, ca.fabs), "fmin": (2, ca.fmin), "fmax": (2, ca.fmax), "sqrt": (1, ca.sqrt),
    "exp": (1, ca.exp), "expm1": (1, ca.expm1), "log": (1, ca.log), "log1p": (1, ca.log1p),
    "asin": (1, ca.asin), "acos": (1, ca.acos), "atan": (1, ca.atan), "sinh": (1, ca.sinh),
    "cosh": (1, ca.cosh), "tanh": (1, ca.tanh), "asinh": (1, ca.asinh),
    "acosh": (1, ca.acosh), "atanh": (1, ca.atanh), "erf": (1, ca.erf),
    "hypot": (2, ca.hypot), "pow": (2, lambda a, b: a**b),
    "constpow": (1, lambda a: ca.constpow(a, ca.SX(next(_EXPONENTS)))),
    "sin": (1, ca.sin), "cos": (1, ca.cos), "tan": (1, ca.tan), "atan2": (2, ca.atan2),
    "floor": (1, ca.floor), "ceil": (1, ca.ceil), "sign": (1, ca.sign),
    "lt": (2, lambda a, b: a < b), "le": (2, lambda a, b: a <= b),
    "eq": (2, lambda a, b: a == b), "ne": (2, lambda a, b: a != b),
    "not": (1, ca.logic_not), "and": (2, ca.logic_and), "or": (2, ca.logic_or),
    "if_else_zero": (2, lambda c, a: ca.if_else(c, a, 0)),
    "select": (3, lambda c, a, b: ca.if_else(c, a, b)),
}
_LEAVES = (X, Y, X, Y, ca.SX(0.1), ca.SX(3.0), ca.SX(-0.7), ca.SX(1e-3),
           ca.ceil(Y - 0.5), ca.exp(ca.exp(X)))  # -0.0 for y in (-0.5, 0.5]; inf for x > 6.6
_SAFE = ("add", "sub", "mul", "sin", "exp", "sq", "neg", "fabs", "atan", "tanh")
_CENTRES = (0.0, 0.1, 0.3, 0.5, 0.9, 1.0, 1.5, 3.0, -0.2, -0.9, -2.5, 1e-200, 1e5, -1e8, 700.0)


def registered() -> list[Operation]:
    return [o for o in OPERATIONS.values() if not o.structural]


def random_expr(rng: np.random.Generator, depth: int, root: str | None = None) -> ca.SX:
    """A random expression over x and y; ``root`` fixes the top operation."""
    if root is None:
        if depth == 0 or rng.random() < 0.35:
            return _LEAVES[rng.integers(len(_LEAVES))]
        root = _SAFE[rng.integers(len(_SAFE))] if rng.random() < 0.6 else \
            registered()[rng.integers(len(registered()))].name
    arity, build = BUILDERS[root]
    return build(*(random_expr(rng, depth - 1) for _ in range(arity)))


def random_box(rng: np.random.Generator) -> tuple[float, float]:
    c = float(rng.choice(_CENTRES)) * (1 + 0.05 * rng.standard_normal())
    kind = rng.integers(6)
    w = float(rng.choice([1e-3, 0.3, 2.0]))
    if kind == 0:
        return c, c
    if kind == 1:
        return c, c + int(rng.integers(1, 5)) * abs(float(np.spacing(c)))
    if kind == 2:
        return c, c + 1e-3 * max(1.0, abs(c))
    if kind == 3:
        return c - w, c + w
    return (0.0, w) if kind == 4 else (-w, 0.0)


def test_every_registered_operation_has_a_builder_and_exact_semantics():
    for o in registered():
        assert o.name in BUILDERS, f"no builder for {o.name!r}: add one to BUILDERS"
        assert o.fused or o.opcode in EXACT, f"no exact semantics for {o.name!r}"
        assert o.error is not None


def test_referee_random_expressions_over_every_operation():
    """Every registered operation at the root of seeded random expressions, every sample of
    every box within E; each operation gets finite bounds on some boxes (not vacuous)."""
    rng = np.random.default_rng(14)
    finite = {o.name: 0 for o in registered()}
    seen: set[int] = set()
    for o in registered():
        for _ in range(6):
            expr = random_expr(rng, 3, root=o.name)
            fn = ca.Function("f", [X, Y], [expr])
            tape = Tape(fn)
            seen |= {tape.nodes[k].op for k in range(len(tape.nodes)) if tape.live[k]}
            for _ in range(3):
                e, _, _ = worst_gap(fn, [random_box(rng), random_box(rng)], rng)
                finite[o.name] += np.isfinite(e[0])
    assert {o.opcode for o in registered()} <= seen
    assert all(finite.values()), {k: v for k, v in finite.items() if not v}


# -------------------------------------------------------------------- rule families
def bound(expr: ca.SX, *boxes: tuple[float, float]) -> float:
    return float(FloatErrorBound(ca.Function("f", [X, Y], [expr]))(
        list(boxes) + [(0.0, 0.0)] * (2 - len(boxes)))[0])


def checked(expr: ca.SX, *boxes: tuple[float, float], seed: int = 0) -> tuple[float, mp.mpf]:
    """E over the boxes and the largest gap met, every sample checked."""
    fn = ca.Function("f", [X, Y], [expr])
    boxes = list(boxes) + [(0.0, 0.0)] * (2 - len(boxes))
    e, worst, _ = worst_gap(fn, boxes, np.random.default_rng(seed), max_points=81)
    return e[0], worst[0]


@pytest.mark.parametrize("expr, x, y, exact", [
    (X + Y, 0.1, 0.2, Fraction(0.1) + Fraction(0.2)),
    (X - Y, 0.7, 0.1, Fraction(0.7) - Fraction(0.1)),
    (X * Y, 0.1, 3.0, Fraction(0.1) * 3),
    (X / Y, 1.0, 3.0, Fraction(1, 3)),
    (1 / X, 0.1, 0.0, 1 / Fraction(0.1)),
    (X * X, 0.1, 0.0, Fraction(0.1) ** 2),
    (ca.sqrt(X), 2.0, 0.0, None),
])
def test_one_rounding_costs_half_an_ulp(expr, x, y, exact):
    """A correctly rounded operation on exact operands: the float misses the exact value (the
    cases are inexact), and E holds it with at most one ulp."""
    f = float(ca.Function("f", [X, Y], [expr])(x, y))
    e = bound(expr, (x, x), (y, y))
    gap = abs(Fraction(f) - exact) if exact is not None else abs(mp.mpf(f) - mp.sqrt(x))
    assert 0 < gap <= e <= np.spacing(abs(f))


@pytest.mark.parametrize("expr, boxes, ulps", [
    ((X * 0.1) * 3.0 * Y, [(1.0, 1.5), (-2.0, -1.0)], 4),
    (X * 0.1 + Y * 0.7 - 0.3, [(0.2, 0.3), (1.0, 1.1)], 4),
    ((X * 0.1) / (Y * 0.3), [(1.0, 2.0), (0.5, 0.7)], 8),
    (1 / (X * 0.3 + 0.1), [(0.1, 0.2), (0.0, 0.0)], 8),
    (ca.fmin(X * 0.1, Y * 0.3) + ca.fabs(-X * 0.7), [(-1.0, 1.0), (-1.0, 1.0)], 4),
    (ca.exp(X * 0.1) * ca.sin(Y), [(1.0, 1.1), (0.2, 0.3)], 4 * LIBM_ULPS),
    (ca.log(X * 3.0) + ca.atan(Y * 0.1), [(0.5, 0.6), (-3.0, 3.0)], 4 * LIBM_ULPS),
    (ca.tanh(X) * ca.cosh(Y) - ca.sinh(Y * 0.3), [(-1.0, 1.0), (0.1, 0.2)], 4 * LIBM_ULPS),
    (ca.hypot(X * 0.1, Y) + ca.erf(X), [(0.3, 0.4), (2.0, 2.1)], 4 * LIBM_ULPS),
    (ca.constpow(X * 0.3, ca.SX(2.5)), [(1.0, 2.0), (0.0, 0.0)], 4 * LIBM_ULPS),
    (ca.power(X * 0.3, Y * 0.1), [(1.0, 2.0), (-10.0, 10.0)], 8 * LIBM_ULPS),
    (ca.atan2(Y * 0.1, X * 0.3), [(1.0, 2.0), (-1.0, 1.0)], 4 * LIBM_ULPS),
    (ca.tan(X * 0.1) + ca.asinh(Y) * ca.expm1(Y * 0.1), [(1.0, 2.0), (-1.0, 1.0)],
     4 * LIBM_ULPS),
])
def test_rule_families_hold_and_stay_within_a_few_ulps(expr, boxes, ulps):
    e, worst = checked(expr, *boxes)
    fn = ca.Function("f", [X, Y], [expr])
    top = max(abs(float(fn(lo, hi))) for lo in boxes[0] for hi in boxes[1])
    assert worst > 0 and e <= ulps * np.spacing(2 * top)


@pytest.mark.parametrize("expr, boxes, most", [
    (ca.sqrt(ca.fabs(X * 0.1)), [(-1e-300, 1e-300)], 1e-150),  # sqrt' is unbounded at 0
    (ca.asin(ca.sin(X)), [(1.5, 1.6)], 1e-6),  # asin' is unbounded at sin(pi/2) = 1
    (ca.acos(ca.cos(X)), [(-0.1, 0.1)], 1e-6),
    (ca.acosh(ca.cosh(X)), [(-0.1, 0.1)], 1e-6),  # acosh' is unbounded at cosh(0) = 1
])
def test_hoelder_bounds_at_a_singular_derivative(expr, boxes, most):
    e, _ = checked(expr, *boxes)
    assert e <= most


@pytest.mark.parametrize("expr, boxes, expected", [
    (ca.floor(X * 0.1), [(2.0, 3.0)], 0.0),  # the step does not change on the box
    (ca.floor(X * 0.1), [(9.0, 11.0)], 1.0),  # it does: both values lie in [0, 1]
    (X * 0.1 < Y, [(0.0, 1.0), (2.0, 3.0)], 0.0),
    (X * 0.1 < Y, [(0.0, 1.0), (0.0, 3.0)], 1.0),
    (ca.if_else(X > 0, Y * 0.1, ca.log(-X)), [(1.0, 2.0), (1.0, 1.0)],
     np.spacing(0.1) / 2),  # a decided condition: the taken branch's error
])
def test_jumps_take_the_width_and_decided_selections_the_branch(expr, boxes, expected):
    e, _ = checked(expr, *boxes)
    assert e == pytest.approx(expected, rel=1e-9, abs=1e-300)


@pytest.mark.parametrize("expr, boxes", [
    (ca.log(X), [(-1.0, 1.0)]),  # undefined on part of the box
    (X / Y, [(1.0, 2.0), (-1.0, 1.0)]),
    (ca.if_else(X > 0, Y * 0.1, ca.log(-X)), [(-1.0, 1.0), (1.0, 1.0)]),
    (Y * ca.exp(ca.exp(X)) + 6.5, [(7.0, 7.0), (0.0, 0.0)]),  # NaN in floats (0 * inf)
    (ca.exp(X), [(709.0, 710.0)]),  # overflows
    (ca.fmin(X, ca.log(Y)), [(0.0, 1.0), (-1.0, -0.5)]),  # fmin drops the NaN
])
def test_undefined_or_not_finite_gives_no_bound(expr, boxes):
    assert checked(expr, *boxes)[0] == INF


def test_the_width_bounds_an_angle_on_the_cut():
    """atan2 on a box that holds y = 0 with x < 0: y may be -0.0 in floats (angle -pi) and
    +0 in the reals (angle pi); the -0.0 samples are checked."""
    _, worst = checked(ca.atan2(Y, X * 0.3), (-2.0, -1.0), (0.0, 1.0))
    assert worst > 6


def test_grids_broadcast_like_the_interval_evaluator():
    fn = ca.Function("f", [X, Y], [ca.sin(X) * Y + 0.1])
    lo = np.linspace(0.0, 1.0, 5)
    grid = FloatErrorBound(fn)([(lo[:, None], lo[:, None] + 0.1), (lo[None, :3], lo[None, :3])])
    assert grid[0].shape == (5, 3)
    for i, j in itertools.product(range(5), range(3)):
        one = FloatErrorBound(fn)([(lo[i], lo[i] + 0.1), (lo[j], lo[j])])[0]
        assert grid[0][i, j] == one


def test_a_record_without_an_error_rule_is_refused():
    with pytest.raises(TypeError, match="an error rule"):
        dataclasses.replace(OPERATIONS[ca.OP_ADD], error=None)


# ---------------------------------------------------------------- not vacuous: a mutation
def pendulum_step(dt: float = 0.05, substeps: int = 2) -> ca.Function:
    """A damped pendulum's RK4 step, (theta, omega), u -> next (theta, omega)."""
    s0, u = ca.SX.sym("s", 2), ca.SX.sym("u")

    def rhs(s: ca.SX) -> ca.SX:
        return ca.vertcat(s[1], -9.81 * ca.sin(s[0]) - 0.1 * s[1] + u)

    h, s = dt / substeps, s0
    for _ in range(substeps):
        k1 = rhs(s)
        k2 = rhs(s + h / 2 * k1)
        k3 = rhs(s + h / 2 * k2)
        k4 = rhs(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("pendulum", [s0, u], [s])


PENDULUM_BOX = [(0.5, 0.5 + 2**-10), (-0.25, -0.25 + 2**-10), (0.3, 0.3)]
WITNESS = (0.5002333434684485, -0.24964388961377143, 0.3)  # found by sampling 3000 points


def test_the_bound_is_a_few_ulps_and_half_of_it_is_refuted():
    """On a pendulum's RK4 step over a small box E is a few ulps of the outputs (every sample
    checked), and E / 2 for the angle is refuted by a pinned witness: the bound is not
    vacuous, and it cannot be halved."""
    fn = pendulum_step()
    e, _, _ = worst_gap(fn, PENDULUM_BOX, np.random.default_rng(3), max_points=24)
    centre = np.array(fn([0.5, -0.25], 0.3)).ravel()
    assert all(0 < ei <= 8 * np.spacing(abs(c)) for ei, c in zip(e, centre))
    floats = np.array(fn(WITNESS[:2], WITNESS[2])).ravel()
    gap = abs(mp.mpf(float(floats[0])) - exact_values(fn, WITNESS)[0])
    assert e[0] / 2 < gap <= e[0]
