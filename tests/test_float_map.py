"""The abstraction encloses the float map: CasADi's own evaluation of the tape (``Model.step``,
``Model.reward_at``), NaN, infinities and signed zeros included.

A float step that is NaN, infinite or beyond the state box must find OUTSIDE among the stored
successors of its pair, a finite one inside the box its cell; a float reward must lie within
the pair's reward bounds, and a NaN reward needs bounds of -inf and +inf. A point on a cell
edge belongs to every closed cell that holds it, and -0.0 to a cell whose edge is 0.

First the red-team cases, each a model with a witness point, checked through the abstraction
and through both interval evaluators; then a seeded fuzzer of random compositions of every
registered operation, with subexpressions that make NaN, infinities and -0.0, for every method.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import casadi as ca
import numpy as np
import pytest

import certq
from certq.inclusion import IntervalFunction
from certq.inclusion import codegen as compiled
from certq.inclusion.ops import OPERATIONS, SELECT

NAN, INF = float("nan"), float("inf")
EVALUATORS = ["numpy", pytest.param("c", marks=pytest.mark.skipif(
    not compiled.available(), reason="no C compiler for compiled tapes"))]


# ------------------------------------------------------------------ checking float points
def _holding(lo: np.ndarray, hi: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The ids of the closed boxes (rows of lo, hi) that hold the point p."""
    return np.flatnonzero(np.all((lo <= p) & (p <= hi), axis=1))


def float_misses(model: certq.Model, abst: certq.Abstraction, X: np.ndarray,
                 U: np.ndarray) -> list[tuple]:
    """Every (point, pair) at which the float step is not a stored successor or the float
    reward not within the reward bounds, for every pair whose closed cell holds the point."""
    nxt, reward = model.step(X, U), model.reward_at(X, U)
    leaves = ~np.all(np.isfinite(nxt), axis=1) | ~model.in_domain(np.nan_to_num(nxt))
    want = np.where(leaves, certq.OUTSIDE, abst.cell_of(np.nan_to_num(nxt)))
    cell_lo, cell_hi = abst.cell_bounds(np.arange(abst.n_cells))
    in_lo, in_hi = abst.input_bounds(np.arange(abst.n_inputs))
    g_lo, g_hi = abst.reward_bounds
    out = []
    for k in range(len(X)):
        for s in _holding(cell_lo, cell_hi, X[k]):
            for a in _holding(in_lo, in_hi, U[k]):
                where = (X[k].tolist(), U[k].tolist(), int(s), int(a))
                if want[k] not in abst.successors(s, a):
                    out.append((*where, "step", nxt[k].tolist()))
                r, lo, hi = reward[k], g_lo[s, a], g_hi[s, a]
                if not (lo == -INF and hi == INF if math.isnan(r) else lo <= r <= hi):
                    out.append((*where, "reward", float(r), float(lo), float(hi)))
    return out


def evaluator_misses(fn: ca.Function, box: list[tuple[float, float]], points: list[list[float]],
                     backend: str) -> tuple[list[tuple], bool]:
    """The float values of ``fn`` (of x and u) at ``points`` against its interval bound over
    ``box`` (one interval per scalar of x, then of u): in [lo, hi], or NaN on an undefined box.
    Returns the misses and whether the box is undefined."""
    (b,) = IntervalFunction(fn, backend=backend)([(np.float64(lo), np.float64(hi))
                                                  for lo, hi in box])
    n = fn.nnz_in(0)
    misses = []
    for p in points:
        v = float(fn(p[:n], p[n:]))
        if not (bool(b.undefined) if math.isnan(v) else bool(b.lo <= v <= b.hi)):
            misses.append((p, v, float(b.lo), float(b.hi), bool(b.undefined)))
    return misses, bool(b.undefined)


# ------------------------------------------------------------------------ the red team
@dataclasses.dataclass(frozen=True)
class Case:
    """A model x0' = e(x, u), x1' = 0.5 with reward e, a grid along x0 and witnesses.

    ``box`` is the closed cell and input of one witness, for the evaluators; ``undefined``
    says that the real map is undefined there as well (a NaN in the tape), so OUTSIDE and
    infinite reward bounds are owed whatever the float value.
    """

    build: Callable[[ca.SX, ca.SX], ca.SX]
    x0: tuple[float, float]
    cells: int
    inputs: tuple[float, ...]
    witnesses: tuple[tuple[float, float], ...]  # (x0, u)
    box: tuple[tuple[float, float], float]  # (x0 cell, u)
    undefined: bool = False


def _overflow(x: ca.SX) -> ca.SX:
    """exp(exp(x)): a real number, but inf in floats from x = 6.57 on."""
    return ca.exp(ca.exp(x))


CASES = {
    # IEEE: atan2(-0.0, x < 0) = -pi, and ceil(-0.5) = -0.0
    "atan2 of ceil(-0.5)": Case(lambda x, u: ca.atan2(ca.ceil(x[0]), -1) / 4, (-1.0, 1.0), 4,
                                (0.0,), ((-0.5, 0.0), (-0.25, 0.0)), ((-0.5, 0.0), 0.0)),
    "atan2 of neg(+0.0)": Case(lambda x, u: ca.atan2(-x[0], -1) / 4, (-1.0, 1.0), 4, (0.0,),
                               ((0.0, 0.0),), ((-0.5, 0.0), 0.0)),
    "atan2 at -0.0 in the cell [0, h]": Case(lambda x, u: ca.atan2(x[0], -1) / 4, (-1.0, 1.0),
                                             4, (0.0,), ((-0.0, 0.0), (-0.0, -0.0)),
                                             ((0.0, 0.5), 0.0)),
    # exp(exp(7)) overflows: 0 * inf is NaN in floats
    "0 * inf": Case(lambda x, u: u * _overflow(x[0]) + 6.5, (6.0, 8.0), 4, (0.0, 1.0),
                    ((7.0, 0.0), (7.5, 0.0), (7.2, -0.0)), ((6.5, 7.0), 0.0)),
    "inf - inf": Case(lambda x, u: ca.atan(_overflow(x[0]) - _overflow(x[0] + 0.1)),
                      (6.0, 8.0), 4, (0.0,), ((7.0, 0.0),), ((6.5, 7.0), 0.0)),
    "inf / inf": Case(lambda x, u: ca.atan(_overflow(x[0]) / _overflow(x[0] + 0.1)),
                      (6.0, 8.0), 4, (0.0,), ((7.0, 0.0),), ((6.5, 7.0), 0.0)),
    "sin(inf)": Case(lambda x, u: 0.5 * ca.sin(_overflow(x[0])), (6.0, 8.0), 4, (0.0,),
                     ((7.0, 0.0),), ((6.5, 7.0), 0.0)),
    # C's fmax(NaN, -0.5) = -0.5
    "fmax drops a NaN": Case(lambda x, u: ca.fmax(ca.sqrt(x[0]), -0.5), (-1.0, 1.0), 5, (0.0,),
                             ((-0.2, 0.0), (-0.1, 0.0)), ((-0.2, 0.2), 0.0)),
    # atanh(1.2) is NaN, and NaN > 0 is false
    "a comparison drops a NaN": Case(lambda x, u: 0.5 * (ca.atanh(x[0]) > 0), (-2.0, 2.0), 5,
                                     (0.0,), ((1.2, 0.0), (1.1, 0.0)), ((0.4, 1.2), 0.0)),
    # !NaN is 0: floor(sqrt(x)) has the bounds [0, 0] on the cell, NaN at x < 0
    "not drops a NaN": Case(lambda x, u: 0.5 * ca.logic_not(ca.floor(ca.sqrt(x[0]))),
                            (-1.0, 1.0), 5, (0.0,), ((-0.1, 0.0),), ((-0.2, 0.2), 0.0)),
    # a NaN condition takes the first branch
    "if_else on a NaN": Case(lambda x, u: ca.if_else(ca.floor(ca.sqrt(x[0])), 0.5, -0.5),
                             (-1.0, 1.0), 5, (0.0,), ((-0.1, 0.0),), ((-0.2, 0.2), 0.0)),
    # a NaN constant is no real number: x0 || nan is 1 in floats, undefined in the reals
    "a NaN constant": Case(lambda x, u: 0.5 * ca.logic_or(x[0], NAN), (-1.0, 1.0), 4, (0.0,),
                           ((0.75, 0.0), (0.0, 0.0)), ((0.5, 1.0), 0.0), undefined=True),
}


def _case_model(case: Case) -> tuple[certq.Model, ca.SX, ca.SX, ca.SX]:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    e = case.build(x, u)
    model = certq.Model(x, u, ca.vertcat(e, 0.5), ([case.x0[0], 0.0], [case.x0[1], 1.0]),
                        ([min(case.inputs)], [max(case.inputs)]), reward=e, name="red_team")
    return model, e, x, u


@pytest.mark.parametrize("name", sorted(CASES))
def test_red_team_case_through_the_abstraction(name: str) -> None:
    """The witness's float step is a stored successor and its float reward within the bounds,
    for the "interval" method (the one proven to enclose the float map)."""
    case = CASES[name]
    model, _, _, _ = _case_model(case)
    abst = certq.abstract(model, cells=(case.cells, 1), enclosure="interval",
                          input_values=[[v] for v in case.inputs])
    X = np.array([[x0, 0.5] for x0, _ in case.witnesses])
    U = np.array([[v] for _, v in case.witnesses])
    assert float_misses(model, abst, X, U) == []
    if case.undefined:
        s = abst.cell_of(X)
        a = abst.input_of(U)
        assert all(certq.OUTSIDE in abst.successors(*p) for p in zip(s, a))
        assert np.all(abst.reward_bounds[0][s, a] == -INF)
        assert np.all(abst.reward_bounds[1][s, a] == INF)


@pytest.mark.parametrize("method", certq.METHODS)
def test_every_method_stores_outside_where_the_float_step_is_nan(method: str) -> None:
    """u * exp(exp(x0)) + 6.5 on the cell [6, 7] at u = 0 is 6.5 at the cell's centre and in
    the reals, but NaN in floats from x0 = 6.57 on (0 * inf): OUTSIDE is owed. A method that
    looks for undefined points at the centre only, or takes the interval image only for tapes
    with a partial or jumping operation, misses it."""
    case = dataclasses.replace(CASES["0 * inf"], cells=2)
    model, _, _, _ = _case_model(case)
    abst = certq.abstract(model, cells=(case.cells, 1), enclosure=method,
                          input_values=[[v] for v in case.inputs])
    X, U = np.array([[7.0, 0.5], [6.9, 0.5]]), np.array([[0.0], [0.0]])
    assert float_misses(model, abst, X, U) == []


@pytest.mark.parametrize("backend", EVALUATORS)
@pytest.mark.parametrize("name", sorted(CASES))
def test_red_team_case_through_the_evaluators(name: str, backend: str) -> None:
    """The same witnesses against the interval bound of e over the witness's cell."""
    case = CASES[name]
    _, e, x, u = _case_model(case)
    (x0_cell, u_value) = case.box
    inside = [[x0, 0.5, v] for x0, v in case.witnesses
              if x0_cell[0] <= x0 <= x0_cell[1] and v == u_value]
    assert inside
    box = [x0_cell, (0.0, 1.0), (u_value, u_value)]
    misses, undefined = evaluator_misses(ca.Function("e", [x, u], [e]), box, inside, backend)
    assert misses == []
    assert undefined or not case.undefined


# ---------------------------------------------------------------------------- the fuzzer
_EXPONENTS = (2.0, 3.0, -1.0, -2.0, 0.5, 2.5, -1.5)
_CONSTANTS = (0.0, -0.0, 0.5, -1.0, 2.0, 3.0)
_ODD_CONSTANTS = (NAN, INF, -INF)
_REGISTERED = sorted((o for o in OPERATIONS.values() if not o.structural), key=lambda o: o.name)


def _operation(op, operands: list[ca.SX], rng: np.random.Generator) -> ca.SX:
    """The registered operation ``op`` on SX operands, by its own CasADi code."""
    if op.opcode == SELECT:
        return ca.if_else(*operands)
    if op.opcode == ca.OP_CONSTPOW:
        return ca.SX.binary(op.opcode, operands[0], ca.SX(float(rng.choice(_EXPONENTS))))
    if op.arity == 1:
        return ca.SX.unary(op.opcode, operands[0])
    if op.arity == 2:
        return ca.SX.binary(op.opcode, *operands)
    raise NotImplementedError(f"the fuzzer cannot build {op.name!r}: teach _operation")


def _producers(u: ca.SX) -> list[tuple[int, Callable[..., ca.SX]]]:
    """(arity, maker) of subexpressions whose float values are NaN, infinite or -0.0 somewhere
    on [-1, 1]."""
    return [(1, lambda a: -a),  # -0.0 from +0.0
            (1, lambda a: ca.ceil(a * 0.5 - 0.25)),  # -0.0 on (-1.5, 0.5]
            (1, lambda a: ca.exp(ca.exp(7 * a))),  # inf from a = 0.94 on
            (1, ca.sqrt), (1, ca.log),  # NaN below 0
            (2, lambda a, b: a / b),  # a division by a possible zero
            (1, lambda a: u * a),  # 0 * inf at the input 0
            (2, lambda a, b: a > b)]


def random_expression(rng: np.random.Generator, depth: int, leaves: list[ca.SX],
                      root=None) -> ca.SX:
    """A random composition of registered operations and NaN, inf and -0.0 producers over the
    leaves (the input u last), with the registered operation ``root`` on top if given."""
    if root is not None:
        operands = [random_expression(rng, depth - 1, leaves) for _ in range(root.arity)]
        return _operation(root, operands, rng)
    if depth == 0 or rng.random() < 0.15:
        r = rng.random()
        if r < 0.7:
            return leaves[rng.integers(len(leaves))]
        pool = _ODD_CONSTANTS if r > 0.97 else _CONSTANTS
        return ca.SX(float(pool[rng.integers(len(pool))]))
    if rng.random() < 0.3:
        producers = _producers(leaves[-1])
        arity, make = producers[rng.integers(len(producers))]
    else:
        op = _REGISTERED[rng.integers(len(_REGISTERED))]
        arity, make = op.arity, (lambda *a: _operation(op, list(a), rng))
    return make(*(random_expression(rng, depth - 1, leaves) for _ in range(arity)))


FUZZ_MODELS = 32  # per method
FUZZ_CELLS = (4, 3)
FUZZ_INPUTS = ((0.0,), (1.0,), (-0.5,))


def _varying(rng: np.random.Generator, leaves: list[ca.SX], root=None) -> ca.SX:
    """A random expression of depth 1 to 5 (``root`` on top) that depends on some leaf."""
    while True:
        e = random_expression(rng, int(rng.integers(1, 6)), leaves, root)
        if not e.is_constant():
            return e


_INTO_THE_BOX: list[Callable[[ca.SX], ca.SX]] = [  # outer layers that keep many values in [-1, 1]
    lambda e: e, lambda e: 0.9 * ca.tanh(e), lambda e: 0.9 * ca.sin(e),
    lambda e: ca.fmax(ca.fmin(e, 0.9), -0.9), lambda e: 0.5 * (e > 0.25),
    lambda e: ca.if_else(e, 0.5, -0.5), lambda e: ca.atan2(e, -1) / 4,
    lambda e: 0.25 * ca.floor(e)]


def _in_the_box(rng: np.random.Generator, leaves: list[ca.SX], root) -> ca.SX:
    """A random expression under a random outer layer that maps many values into [-1, 1]."""
    return _INTO_THE_BOX[rng.integers(len(_INTO_THE_BOX))](_varying(rng, leaves, root))


def fuzz_model(seed: int) -> certq.Model:
    """A model on [-1, 1]^2 x [-1, 1] whose two dynamics components and reward are random,
    each with a registered operation on top, the next three of the registry in turn (so that
    15 models apply every one)."""
    rng = np.random.default_rng(seed)
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    leaves = [x[0], x[1], u]
    roots = [_REGISTERED[(3 * seed + i) % len(_REGISTERED)] for i in range(3)]
    dynamics = ca.vertcat(_in_the_box(rng, leaves, roots[0]), _in_the_box(rng, leaves, roots[1]))
    return certq.Model(x, u, dynamics, ([-1.0, -1.0], [1.0, 1.0]), ([-1.0], [1.0]),
                       reward=_varying(rng, leaves, roots[2]), name=f"fuzz_{seed}")


def _axis_samples(edges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Along one axis: the edges, -0.0 for an edge at 0, one ulp either side of each edge,
    the midpoints and two random points, all within the axis."""
    inner = np.concatenate([np.nextafter(edges, -INF), np.nextafter(edges, INF)])
    pts = np.concatenate([edges, (edges[1:] + edges[:-1]) / 2, inner,
                          rng.uniform(edges[0], edges[-1], 2), [-0.0] if 0.0 in edges else []])
    return pts[(pts >= edges[0]) & (pts <= edges[-1])]


def fuzz_points(abst: certq.Abstraction,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Every combination of the axis samples with every input value (and -0.0 for 0)."""
    lo, hi = abst.cell_bounds(np.arange(abst.n_cells))
    axes = [_axis_samples(np.unique(np.concatenate([lo[:, k], hi[:, k]])), rng)
            for k in range(lo.shape[1])]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))
    values = [v for (v,) in FUZZ_INPUTS] + ([-0.0] if (0.0,) in FUZZ_INPUTS else [])
    U = np.repeat(np.array(values)[:, None], len(X), axis=0)
    return np.tile(X, (len(values), 1)), U


@pytest.mark.parametrize("method", certq.METHODS)
def test_random_compositions_enclose_the_float_map(method: str) -> None:
    """Random models over every registered operation: the float step and reward at edges,
    corners, one ulp off, -0.0 and interiors land in the stored successors and bounds."""
    misses = []
    for seed in range(FUZZ_MODELS):
        model = fuzz_model(seed)
        abst = certq.abstract(model, cells=FUZZ_CELLS, enclosure=method,
                              input_values=[list(v) for v in FUZZ_INPUTS])
        X, U = fuzz_points(abst, np.random.default_rng(seed))
        misses += [(seed, *m) for m in float_misses(model, abst, X, U)]
    assert misses == [], f"{len(misses)} misses, the first: {misses[:3]}"


def test_the_fuzzer_applies_every_registered_operation() -> None:
    """The fuzzed tapes hold every registered operation (the fused selection included), so a
    new operation is fuzzed as soon as it is registered."""
    applied = set()
    for seed in range(FUZZ_MODELS):
        model = fuzz_model(seed)
        for fn in (model.dynamics_function, model.reward_function):
            tape = IntervalFunction(fn).tape
            applied |= {n.op for k, n in enumerate(tape.nodes) if tape.live[k]}
    missing = {o.name for o in _REGISTERED} - {OPERATIONS[op].name for op in applied}
    assert not missing, missing


def _holding_cells(edges: np.ndarray, p: float) -> np.ndarray:
    return np.flatnonzero((edges[:-1] <= p) & (p <= edges[1:]))


@pytest.mark.parametrize("backend", EVALUATORS)
def test_random_compositions_through_both_evaluators(backend: str) -> None:
    """Many random compositions on one tape, bounded over a grid of cells by one evaluator:
    the float value at every sample of a closed cell lies in that cell's bound, or is NaN on
    an undefined cell."""
    rng = np.random.default_rng(2024)
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    exprs = [_varying(rng, [x[0], x[1], u]) for _ in range(80)]
    fn = ca.Function("many", [x, u], [ca.vertcat(*exprs)])
    edges = [np.linspace(-1.0, 1.0, 5), np.linspace(-1.0, 1.0, 4)]
    values = np.array([v for (v,) in FUZZ_INPUTS])
    shapes = [(4, 1, 1), (1, 3, 1)]
    boxes = [(e[:-1].reshape(s), e[1:].reshape(s)) for e, s in zip(edges, shapes)]
    boxes.append((values.reshape(1, 1, -1), values.reshape(1, 1, -1)))
    bounds = IntervalFunction(fn, backend=backend)(boxes)
    full = (4, 3, len(values))
    lo, hi, undefined = (np.stack([np.broadcast_to(getattr(b, f), full) for b in bounds])
                         for f in ("lo", "hi", "undefined"))
    samples = [_axis_samples(e, rng) for e in edges]
    misses = []
    for a, value in enumerate(values):
        for value_sample in ((value, -0.0) if value == 0 else (value,)):
            P = np.array([(p0, p1, value_sample) for p0 in samples[0] for p1 in samples[1]])
            F = np.asarray(fn(P[:, :2].T, P[:, 2:].T), float)
            for k, (p0, p1, _) in enumerate(P):
                for i in _holding_cells(edges[0], p0):
                    for j in _holding_cells(edges[1], p1):
                        f, b = F[:, k], (slice(None), i, j, a)
                        ok = np.where(np.isnan(f), undefined[b], (lo[b] <= f) & (f <= hi[b]))
                        misses += [(str(exprs[e]), P[k].tolist(), f[e], lo[b][e], hi[b][e])
                                   for e in np.flatnonzero(~ok)]
    assert misses == [], f"{len(misses)} misses, the first: {misses[:3]}"
