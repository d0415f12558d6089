"""Disturbances (issue 14): every method's successor sets and reward bounds hold for every w of
the disturbance box, for ``Model.step`` and for the exact map; the tables bound the robust
values (q_low the worst case over w, q_high the best case); reach certificates hold whatever
w does; the model API checks w as it checks x and u.

States and inputs are sampled as in tests/test_soundness.py (interiors, corners, edges, one
ulp off them), disturbances the same way in the disturbance box: at corners, on faces, one ulp
inside a face, in the interior; a point-box component stays exact. A point one ulp beyond the
state, input or disturbance box is no point the model admits, and is moved back onto the face;
half the zeros are -0.0. The exact map is the tape in mpmath at 50 digits (``ExactTape``).
"""

from __future__ import annotations

import functools
import itertools
import math
import warnings

import casadi as ca
import mpmath as mp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_soundness import (TERMS, VERTEX_SHARE, _term, check, configurations, holders, join,
                            points_in_boxes, vertices)  # pytest puts tests/ on sys.path

import certq
from certq import Abstraction, Model
from certq.certificate.reach import reach_steps
from certq.solution.controllers import policy

FAST_SAMPLES = 16_000  # per (model, method)
SLOW_SAMPLES = 240_000  # per (model, method): 1.2e6 per model
FAST_EXACT = {"pendulum": 300, "nonlinear": 300, "parameters": 300, "irregular": 300,
              "vehicle": 60}
SLOW_EXACT = {"pendulum": 1500, "nonlinear": 1500, "parameters": 1500, "irregular": 1500,
              "vehicle": 400}
FAST_TOTALS = {"pendulum": (300,), "nonlinear": (300, 1200), "parameters": (300, 1200),
               "irregular": (300, 1200), "vehicle": (600,)}
SLOW_TOTALS = {"pendulum": (900, 6400), "nonlinear": (900, 6400, 25600),
               "parameters": (900, 6400, 25600), "irregular": (900, 6400, 25600),
               "vehicle": (1000, 8000)}


# ------------------------------------------------------------------------------ the models
def pendulum_rhs(x, u, w, sin) -> list:
    """The damped pendulum's dx/dt: an additive torque w0 and a damping uncertainty w1 that
    multiplies the speed. Written once for SX (the model) and numpy (the reference RK4)."""
    return [x[1], -9.81 * sin(x[0]) - (0.4 + w[1]) * x[1] + u[0] + w[0]]


def pendulum() -> Model:
    """Continuous time: RK4 over dt = 0.1 in 3 substeps, u and w held over the period; an
    asymmetric torque box and a goal around the origin."""
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("w", 2)
    return Model(x, u, ca.vertcat(*pendulum_rhs(x, u, w, ca.sin)), ([-3.0, -3.0], [3.0, 3.0]),
                 ([-1.0], [1.0]), reward=-(x[0] ** 2 + 0.1 * x[1] ** 2 + 0.01 * u ** 2)
                 - 0.5 * w[0] * x[1], goal=([-0.15, -0.2], [0.15, 0.2]), dt=0.1, substeps=3,
                 name="pendulum", w=w, disturbance_bounds=([-0.2, -0.05], [0.3, 0.05]))


def nonlinear() -> Model:
    """Discrete time, w entering nonlinearly: w0 sin(3 x0), x1 exp(0.3 w1), w0 in a denominator
    (1.2 + w0 in [0.7, 1.7]), w0 w1 and exp(w1) in the reward; the goal reaches beyond the
    box, so GOAL successors occur."""
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("w", 2)
    f = ca.vertcat(x[0] + 0.2 * x[1] + 0.1 * w[0] * ca.sin(3 * x[0]),
                   0.8 * x[1] * ca.exp(0.3 * w[1]) + 0.2 * u / (1.2 + w[0]) - 0.1 * ca.sin(x[0]))
    g = -x[0] ** 2 + 0.2 * w[0] * ca.cos(x[1]) - 0.1 * u ** 2 * ca.exp(w[1]) + 0.05 * w[0] * w[1]
    return Model(x, u, f, ([-2.0, -1.5], [2.0, 1.5]), ([-1.0], [1.0]), reward=g,
                 goal=([1.5, -3.0], [3.0, 3.0]), name="nonlinear", w=w,
                 disturbance_bounds=([-0.5, -1.0], [0.5, 0.6]))


def parameters() -> Model:
    """Known parameters as point boxes (stiffness k = 2, damping c = 0.3) beside a varying
    force d in [-0.1, 0.1]; an avoid box makes some cells terminal."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    k, c, d = ca.SX.sym("k"), ca.SX.sym("c"), ca.SX.sym("d")
    f = ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * (-k * ca.sin(x[0]) - c * x[1] + u + d))
    return Model(x, u, f, ([-1.0, -1.0], [1.0, 1.0]), ([-1.0], [1.0]),
                 reward=-k * x[0] ** 2 - x[1] ** 2 + d * u, avoid=[([0.5, -1.0], [0.7, -0.5])],
                 name="parameters", w=ca.vertcat(k, c, d),
                 disturbance_bounds=([2.0, 0.3, -0.1], [2.0, 0.3, 0.1]))


def irregular() -> Model:
    """w where the map jumps or is undefined: floor(2 (x1 + w0)), if_else(w1 > 0.2, ...),
    fmax(w1, x0), sqrt(x1 + 0.95 + w0) (undefined for some x1 and w0: OUTSIDE is owed),
    log(x0 + 1.02 + w0) and |w1 - x1| in the reward."""
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("w", 2)
    f = ca.vertcat(x[0] + 0.1 * ca.floor(2 * (x[1] + w[0]))
                   + ca.if_else(w[1] > 0.2, 0.1, -0.1) * u,
                   ca.sqrt(x[1] + 0.95 + w[0]) - 0.8 + 0.1 * ca.fmax(w[1], x[0]))
    g = ca.log(x[0] + 1.02 + w[0]) + ca.fabs(w[1] - x[1])
    return Model(x, u, f, ([-1.0, -1.0], [1.0, 1.0]), ([-1.0], [1.0]), reward=g,
                 name="irregular", w=w, disturbance_bounds=([-0.1, 0.0], [0.1, 0.5]))


def vehicle() -> Model:
    """SCOTS's vehicle with |w_i| <= 0.05 added to the three derivatives (RK4, 10 substeps)."""
    return certq.load_model("scots_vehicle", disturbance=0.05)


BUILDERS = {"pendulum": pendulum, "nonlinear": nonlinear, "parameters": parameters,
            "irregular": irregular, "vehicle": vehicle}


@functools.cache
def load(name: str) -> Model:
    return BUILDERS[name]()


# ------------------------------------------------------------------------------ sampling
def disturbances(model: Model, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` disturbances of the box, (count, p): corners, faces, one ulp inside a face,
    interiors."""
    lo, hi = (np.broadcast_to(b, (count, model.p)) for b in model.disturbance_bounds)
    return np.clip(points_in_boxes(lo, hi, rng), lo, hi)


def corners(box: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The distinct corners of one box (a point-box component has one value)."""
    return vertices(box[0][None], box[1][None])


def samples(model: Model, abst: Abstraction, n: int,
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n samples (X, U, W): a share with x, u and w all on vertices (of the state grid where a
    non-terminal cell holds them, of the input cells or the input values, of the disturbance
    box), the rest in random non-terminal pairs; one-ulp points beyond the state or input box
    are moved back onto its face. Half the zero coordinates are -0.0: a float of every box
    that holds 0.0, which atan2 and division tell apart."""
    Xv = vertices(*abst.cell_bounds(np.arange(abst.n_cells)))
    rows, held = holders(Xv, abst.cell_of, abst.cell_bounds)
    Xv = Xv[np.unique(rows[~abst.terminal[held]])]
    in_lo, in_hi = abst.input_bounds(np.arange(abst.n_inputs))
    Uv = np.unique(np.concatenate([corners((l, h)) for l, h in zip(in_lo, in_hi)]), axis=0)
    Wv = corners(model.disturbance_bounds)
    sizes = (len(Xv), len(Uv), len(Wv))
    n_vertex = min(int(n * VERTEX_SHARE), math.prod(sizes))
    ix, iu, iw = np.unravel_index(rng.choice(math.prod(sizes), n_vertex, replace=False), sizes)
    cells = rng.choice(np.flatnonzero(~abst.terminal), n - n_vertex)
    inputs = rng.integers(abst.n_inputs, size=n - n_vertex)
    X = np.clip(points_in_boxes(*abst.cell_bounds(cells), rng), *model.state_bounds)
    U = np.clip(points_in_boxes(*abst.input_bounds(inputs), rng), *model.input_bounds)
    drawn = (np.concatenate([Xv[ix], X]), np.concatenate([Uv[iu], U]),
             np.concatenate([Wv[iw], disturbances(model, n - n_vertex, rng)]))
    return tuple(np.where((A == 0) & (rng.random(A.shape) < 0.5), -0.0, A) for A in drawn)


# ---------------------------------------------------------------------- the exact map
EXACT = {
    ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b, ca.OP_MUL: lambda a, b: a * b,
    ca.OP_DIV: lambda a, b: a / b if b != 0 else None, ca.OP_NEG: lambda a: -a,
    ca.OP_SQ: lambda a: a * a, ca.OP_TWICE: lambda a: 2 * a,
    ca.OP_INV: lambda a: 1 / a if a != 0 else None, ca.OP_SIN: mp.sin, ca.OP_COS: mp.cos,
    ca.OP_TAN: lambda a: mp.tan(a) if mp.cos(a) != 0 else None, ca.OP_ATAN: mp.atan,
    ca.OP_EXP: mp.exp, ca.OP_TANH: mp.tanh,
    ca.OP_SQRT: lambda a: mp.sqrt(a) if a >= 0 else None,
    ca.OP_LOG: lambda a: mp.log(a) if a > 0 else None,
    ca.OP_FLOOR: mp.floor, ca.OP_FABS: abs, ca.OP_FMAX: max, ca.OP_LT: lambda a, b: mp.mpf(a < b),
    ca.OP_NOT: lambda a: mp.mpf(a == 0),
    ca.OP_IF_ELSE_ZERO: lambda c, a: a if c != 0 else mp.mpf(0),
}
"""The real semantics of the operations the models above use; None where undefined."""


class ExactTape:
    """A CasADi SX function evaluated in exact arithmetic (mpmath at 50 digits): the real map
    of its tape, with the tape's own float constants. An operation without an EXACT entry is
    an error, not a silent skip."""

    def __init__(self, fn: ca.Function) -> None:
        self.n_out = fn.nnz_out(0)
        self.program = []
        for k in range(fn.n_instructions()):
            op = fn.instruction_id(k)
            extra = fn.instruction_constant(k) if op == ca.OP_CONST else None
            if op not in EXACT and op not in (ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT,
                                              ca.OP_ASSIGN):
                raise KeyError(f"no exact semantics for CasADi op {op}")
            self.program.append((op, fn.instruction_input(k), fn.instruction_output(k), extra))

    def __call__(self, *args: np.ndarray) -> list:
        """The outputs at one point (one 1-D array per input), mpf or None where undefined."""
        work: dict = {}
        out: list = [None] * self.n_out
        with mp.workdps(50):
            for op, ins, outs, const in self.program:
                if op == ca.OP_CONST:
                    work[outs[0]] = mp.mpf(const)
                elif op == ca.OP_INPUT:
                    work[outs[0]] = mp.mpf(float(args[ins[0]][ins[1]]))
                elif op == ca.OP_OUTPUT:
                    out[outs[1]] = work[ins[0]]
                elif op == ca.OP_ASSIGN:
                    work[outs[0]] = work[ins[0]]
                else:
                    operands = [work[i] for i in ins]
                    work[outs[0]] = None if any(v is None for v in operands) \
                        else EXACT[op](*operands)
        return out


def enclosing_floats(values: list) -> tuple[np.ndarray, np.ndarray]:
    """The floats just below and above each exact value (equal when it is a float); NaN for
    an undefined one. Then lo <= v iff lo <= below, v <= hi iff above <= hi, for floats lo, hi."""
    below, above = np.full(len(values), np.nan), np.full(len(values), np.nan)
    for i, v in enumerate(values):
        if v is None:
            continue
        f = float(v)
        below[i] = f if mp.mpf(f) <= v else np.nextafter(f, -np.inf)
        above[i] = f if mp.mpf(f) >= v else np.nextafter(f, np.inf)
    return below, above


def _exact_points(model: Model, X: np.ndarray, U: np.ndarray, W: np.ndarray) -> tuple:
    """f and g of every sample, exactly: (below, above) float enclosures of each."""
    f_tape, g_tape = ExactTape(model.dynamics_function), ExactTape(model.reward_function)
    ys = [f_tape(X[r], U[r], W[r]) for r in range(len(X))]
    y = [enclosing_floats([row[i] for row in ys]) for i in range(model.n)]
    y_below, y_above = np.stack([b for b, _ in y], 1), np.stack([a for _, a in y], 1)
    g = enclosing_floats([g_tape(X[r], U[r], W[r])[0] for r in range(len(X))])
    return y_below, y_above, g


def _in_closed(below: np.ndarray, above: np.ndarray, lo: np.ndarray,
               hi: np.ndarray) -> np.ndarray:
    """Whether exact points (given by their enclosing floats) lie in closed boxes (NaN: no)."""
    return np.all((lo <= below) & (above <= hi), axis=-1)


def exact_misses(model: Model, abst: Abstraction, X: np.ndarray, U: np.ndarray,
                 W: np.ndarray) -> tuple[int, list[str]]:
    """How many samples some non-terminal pair holds, and those whose exact successor lies in
    no closed stored successor cell (nor beyond the box with OUTSIDE stored, nor in the goal
    beyond it with GOAL stored) of some pair holding them, or whose exact reward escapes the
    pair's bounds."""
    rs, s = holders(X, abst.cell_of, abst.cell_bounds)
    rs, s = rs[~abst.terminal[s]], s[~abst.terminal[s]]
    ru, a = holders(U, abst.input_of, abst.input_bounds)
    rows, s, a = join(rs, s, ru, a, len(X))
    y_below, y_above, (g_below, g_above) = _exact_points(model, X, U, W)
    in_box = _in_closed(y_below, y_above, *model.state_bounds)
    in_goal = _in_closed(y_below, y_above, *model.goal) if model.goal is not None \
        else np.zeros(len(X), bool)
    misses = []
    for r, cell, inp in zip(rows, s, a):
        succ = abst.successors(cell, inp)
        cells = succ[succ >= 0]
        if np.isnan(y_below[r]).any():
            ok = certq.OUTSIDE in succ
        elif in_box[r]:
            ok = bool(np.any(_in_closed(y_below[r], y_above[r], *abst.cell_bounds(cells))))
        else:
            ok = certq.OUTSIDE in succ or (in_goal[r] and certq.GOAL in succ)
        lo, hi = abst.g_low[cell, inp], abst.g_high[cell, inp]
        g_ok = (lo == -np.inf and hi == np.inf) if np.isnan(g_below[r]) else \
            lo <= g_below[r] and g_above[r] <= hi
        if not (ok and g_ok):
            misses.append(f"x={X[r].tolist()} u={U[r].tolist()} w={W[r].tolist()} "
                          f"cell={cell} input={inp} f in [{y_below[r].tolist()}, "
                          f"{y_above[r].tolist()}] g in [{g_below[r]}, {g_above[r]}] vs "
                          f"[{lo}, {hi}] ({abst!r})")
    return int(np.unique(rows).size), misses


# ------------------------------------------------------------------- 1, 2: soundness
def run(name: str, method: str, totals: tuple[int, ...], budget: int, exact: int,
        seed: int) -> None:
    """``budget`` float samples and ``exact`` exact ones over the configurations: zero misses,
    and the budget nearly reached."""
    model = load(name)
    rng = np.random.default_rng(seed)
    absts = configurations(model, method, totals)
    checked, checked_exactly, failures = 0, 0, []
    for abst in absts:
        X, U, W = samples(model, abst, budget // len(absts), rng)
        k, msg = check(model, abst, X, U, W)
        checked += k
        failures += [msg] if msg else []
        pick = rng.choice(len(X), exact // len(absts), replace=False)
        k, misses = exact_misses(model, abst, X[pick], U[pick], W[pick])
        checked_exactly += k
        failures += misses[:5]
    assert not failures, "\n".join(failures)
    assert checked >= 0.99 * budget, f"only {checked} of {budget} samples were checked"
    assert checked_exactly >= 0.99 * exact, f"only {checked_exactly} of {exact} exact checks"


@pytest.mark.parametrize("method", certq.METHODS)
@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_every_disturbance_is_enclosed(name: str, method: str) -> None:
    run(name, method, FAST_TOTALS[name], FAST_SAMPLES, FAST_EXACT[name], seed=11)


@pytest.mark.slow
@pytest.mark.parametrize("method", certq.METHODS)
@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_every_disturbance_is_enclosed_full_sweep(name: str, method: str) -> None:
    run(name, method, SLOW_TOTALS[name], SLOW_SAMPLES, SLOW_EXACT[name], seed=12)


@pytest.mark.parametrize("method", certq.METHODS)
@pytest.mark.parametrize("alphabet", [{"input_values": [[0.0]]}, {"inputs": (1,)}])
def test_no_method_ignores_w(method: str, alphabet: dict) -> None:
    """x' = x + w, w in [-0.25, 0.35], 20 cells on [-1, 1]: every cell meeting the image
    [-0.25, 0.45] of the cell [0, 0.1] is a successor, for input values and input cells."""
    x, u, w = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("w")
    model = Model(x, u, x + w + 0 * u, ([-1.0], [1.0]), ([-1.0], [1.0]), w=w,
                  disturbance_bounds=([-0.25], [0.35]))
    abst = certq.abstract(model, (20,), enclosure=method, **alphabet)
    s = int(abst.cell_of(np.array([[0.05]]))[0])
    needed = set(range(7, 15))  # cells [-0.3, -0.2] ... [0.4, 0.5]
    assert needed <= set(abst.successors(s, 0).tolist()), abst.successors(s, 0)


@st.composite
def random_disturbed_models(draw: st.DrawFn) -> tuple[Model, dict, str]:
    """A small random model whose disturbances enter test_soundness's nonlinear terms in the
    place of states or inputs (so w meets jumps, undefined points, large arguments), with
    point-box components at random; a grid, an alphabet and a method."""
    n, p = draw(st.integers(1, 2)), draw(st.integers(1, 2))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    x, u, w = ca.SX.sym("x", n), ca.SX.sym("u"), ca.SX.sym("w", p)
    xs, ws = [x[i] for i in range(n)], [w[k] for k in range(p)]
    f = []
    for i in range(n):
        terms = rng.uniform(-1, 1) + sum(rng.uniform(-1.2, 1.2) * v for v in xs + ws) + \
            rng.uniform(-1, 1) * u
        for kind in draw(st.lists(st.sampled_from(TERMS), max_size=3)):
            operands = [v for v in rng.permutation(np.array(xs + ws, dtype=object))]
            where_u = [u] if rng.random() < 0.5 else [ws[int(rng.integers(p))]]
            terms = terms + _term(kind, operands, where_u, rng.uniform(-2, 2, 3))
        f.append(terms)
    w_lo = rng.uniform(-1.5, 0.5, p)
    w_hi = np.where(rng.random(p) < 0.3, w_lo, w_lo + rng.uniform(0.01, 1.5, p))
    rewards = [-1.0, ws[0] * xs[-1] - u ** 2, ca.sqrt(ws[-1] - w_lo[-1] + xs[0]) + ws[0]]
    s_lo = rng.uniform(-2, 0, n)
    reward = rewards[draw(st.integers(0, len(rewards) - 1))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # a w may cancel out of a random model
        model = Model(x, u, ca.vertcat(*f), (s_lo, s_lo + rng.uniform(0.2, 3, n)),
                      ([-1.0], [1.0]), reward=reward, w=w, disturbance_bounds=(w_lo, w_hi),
                      name="random disturbed")
    cells = tuple(draw(st.lists(st.integers(1, 10), min_size=n, max_size=n)))
    alphabet = draw(st.sampled_from([{"inputs": (2,)}, {"input_values": [[-1.0], [0.5]]}]))
    return model, {"cells": cells, **alphabet}, draw(st.sampled_from(certq.METHODS))


def _random_disturbed_model_is_sound(case: tuple[Model, dict, str], seed: int,
                                     n: int) -> None:
    model, grid, method = case
    abst = certq.abstract(model, enclosure=method, **grid)
    _, msg = check(model, abst, *samples(model, abst, n, np.random.default_rng(seed)))
    assert not msg, msg


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=random_disturbed_models(), seed=st.integers(0, 2**16))
def test_random_disturbed_models_are_sound(case: tuple[Model, dict, str], seed: int) -> None:
    _random_disturbed_model_is_sound(case, seed, 3000)


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=random_disturbed_models(), seed=st.integers(0, 2**16))
def test_random_disturbed_models_are_sound_full_sweep(case: tuple[Model, dict, str],
                                                      seed: int) -> None:
    _random_disturbed_model_is_sound(case, seed, 5000)


# --------------------------------------------------------- 3: robust tables and reach
VALUES = np.array([[-0.3], [0.0], [0.3]])
W_GRID = np.array([[-0.15], [0.0], [0.15]])  # the adversary's choices: corners and centre
DEPTH = 3


def tiny(bounds: tuple = ([-0.15], [0.15])) -> Model:
    """1-D: x' = 0.6 x + u + w (1 + 0.5 x), w in the reward too; it may leave [-1, 1]."""
    x, u, w = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("w")
    return Model(x, u, 0.6 * x + u + w * (1 + 0.5 * x), ([-1.0], [1.0]), ([-0.3], [0.3]),
                 reward=-x ** 2 - 0.5 * u ** 2 + 0.3 * w, name="tiny", w=w,
                 disturbance_bounds=bounds)


class RobustLookahead:
    """Every input sequence of length DEPTH from a batch of states, with the adversary picking
    w from W_GRID after seeing the state and the input, as arrays level by level."""

    def __init__(self, model: Model, X: np.ndarray) -> None:
        self.model = model
        self.levels, self.rewards = [X], []
        k, r = len(VALUES), len(W_GRID)
        for _ in range(DEPTH):
            prev = len(self.levels[-1])
            Xd = np.repeat(self.levels[-1], k * r, axis=0)
            U = np.tile(np.repeat(VALUES, r, axis=0), (prev, 1))
            W = np.tile(W_GRID, (prev * k, 1))
            self.rewards.append(model.reward_at(Xd, U, W).reshape(prev, k, r))
            self.levels.append(model.step(Xd, U, W))

    def q(self, depth: int, gamma: float, init: float, v_out: float, worst: bool) -> np.ndarray:
        """q^(depth)(x, v) of every state of level 0, (N, |U|): the adversary minimises
        (``worst``) or maximises over w at every step, the controller maximises over v."""
        pick = np.min if worst else np.max
        lo, hi = self.model.state_bounds

        def value(level: int, q: np.ndarray) -> np.ndarray:
            X = self.levels[level]
            inside = np.all((X >= lo) & (X <= hi), axis=1)
            return np.where(inside, q.max(axis=1), v_out)

        v = value(depth, np.full((len(self.levels[depth]), len(VALUES)), init))
        for d in range(depth - 1, -1, -1):
            q = pick(self.rewards[d] + gamma * v.reshape(self.rewards[d].shape), axis=2)
            v = value(d, q)
        return q if depth else np.full((len(self.levels[0]), len(VALUES)), init)


def _sampled_cells(abst: Abstraction, count: int,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Cells and points of them: lower edge, upper edge (a quarter each) or interior."""
    cells = rng.integers(0, abst.n_cells, count)
    lo, hi = abst.cell_bounds(cells)
    mode = rng.random(lo.shape)
    return cells, np.where(mode < 0.25, lo, np.where(mode < 0.5, hi, rng.uniform(lo, hi)))


@pytest.fixture(scope="module")
def robust_case():
    model = tiny()
    absts = {m: certq.abstract(model, (16,), input_values=VALUES, enclosure=m)
             for m in certq.METHODS}
    np.testing.assert_array_equal(absts["jacobian"].inputs.centres, VALUES)  # the tree's order
    cells, X = _sampled_cells(absts["jacobian"], 400, np.random.default_rng(5))
    return model, absts, cells, RobustLookahead(model, X)


def _outside_value(abst: Abstraction, gamma: float) -> float:
    return certq.solve(abst, gamma, iterations=0).backup.terminal.v_out


@pytest.mark.parametrize("gamma, init", [(0.9, 0.0), (0.6, -2.0)])
def test_tables_bound_the_robust_values(robust_case, gamma: float, init: float) -> None:
    """Theorem 3 with disturbances, iterate by iterate: q_low^(k) is at most the worst case over
    w of the true k-step value and q_high^(k) at least the best case. The adversary of the
    lookahead picks from a grid of the box only, so its worst case is above the true one:
    these are consequences of the theorem, each able to fail."""
    _, absts, cells, tree = robust_case
    for method, abst in absts.items():
        v_out = _outside_value(abst, gamma)
        for k in range(DEPTH + 1):
            worst = tree.q(k, gamma, init, v_out, worst=True)
            best = tree.q(k, gamma, init, v_out, worst=False)
            sol = certq.solve(abst, gamma, iterations=k, init=init)
            low, high = sol.q_low[cells], sol.q_high[cells]
            assert np.all(low <= worst), f"{method} k={k}: {np.sum(low > worst)} over worst"
            assert np.all(best <= high), f"{method} k={k}: {np.sum(best > high)} over q_high"


def test_the_nominal_tables_do_not_bound_the_robust_values(robust_case) -> None:
    """The lookahead can tell: the tables of the nominal plant (w = 0 as a point box) are
    above the worst case on some sampled pairs already at k = 1 (the reward's 0.3 w)."""
    _, _, cells, tree = robust_case
    nominal = certq.abstract(tiny(([0.0], [0.0])), (16,), input_values=VALUES)
    sol = certq.solve(nominal, 0.9, iterations=1)
    worst = tree.q(1, 0.9, 0.0, _outside_value(nominal, 0.9), worst=True)
    assert np.any(sol.q_low[cells] > worst)


def test_fixed_points_bound_the_robust_values(robust_case) -> None:
    """sound_low and sound_high, solved and learned, against the depth-DEPTH lookahead, within
    the contraction's slack gamma^DEPTH max |init - q*| (q* between the lowest and highest
    possible values)."""
    gamma = 0.3
    _, absts, cells, tree = robust_case
    solutions = [(method, certq.solve(abst, gamma)) for method, abst in absts.items()]
    learned = certq.learn(absts["jacobian"], gamma, episodes=300, seed=1)
    for method, sol in solutions + [("jacobian, learned", learned)]:
        abst = sol.abstraction
        v_out = sol.backup.terminal.v_out
        lowest = min(abst.g_low.min() / (1 - gamma), v_out)
        highest = max(abst.g_high.max() / (1 - gamma), v_out)
        slack = gamma ** DEPTH * max(-lowest, highest) * (1 + 1e-12)
        assert slack < 0.1 * (highest - lowest)
        worst = tree.q(DEPTH, gamma, 0.0, v_out, worst=True)
        best = tree.q(DEPTH, gamma, 0.0, v_out, worst=False)
        assert np.all(sol.sound_low[cells] - slack <= worst), method
        assert np.all(best <= sol.sound_high[cells] + slack), method


def drift() -> Model:
    """x' = x + 0.25 u + a disturbance of up to 0.06 per axis (w0 scaled by cos x1, w1 by
    1 + 0.2 sin x0), nine input values, a goal at the origin and an avoid box beside it."""
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u", 2), ca.SX.sym("w", 2)
    f = ca.vertcat(x[0] + 0.25 * u[0] + 0.06 * w[0] * ca.cos(x[1]),
                   x[1] + 0.25 * u[1] + 0.05 * w[1] * (1 + 0.2 * ca.sin(x[0])))
    return Model(x, u, f, ([-2.0, -2.0], [2.0, 2.0]), ([-1.0, -1.0], [1.0, 1.0]),
                 goal=([-0.3, -0.3], [0.3, 0.3]), avoid=[([0.8, -0.4], [1.2, 0.4])],
                 name="drift", w=w, disturbance_bounds=([-1.0, -1.0], [1.0, 1.0]))


def _corner_strategies(model: Model) -> dict:
    """Adversaries that pick corners of the box: fixed ones, the corner that pushes each
    coordinate away from the goal's centre (or toward it), and a seeded random corner."""
    lo, hi = model.disturbance_bounds
    rng = np.random.default_rng(7)

    def away(t: int, x: np.ndarray) -> np.ndarray:  # w0 moves x0 by cos(x1) times w0
        return np.where(x * np.column_stack([np.cos(x[:, 1]), np.ones(len(x))]) > 0, hi, lo)

    return {"lo": lambda t, x: np.broadcast_to(lo, x.shape),
            "hi": lambda t, x: np.broadcast_to(hi, x.shape),
            "mixed": lambda t, x: np.broadcast_to(np.array([lo[0], hi[1]]), x.shape),
            "away": away, "toward": lambda t, x: lo + hi - away(t, x),
            "random corner": lambda t, x: np.where(rng.random(x.shape) < 0.5, lo, hi)}


@pytest.fixture(scope="module")
def reach_case():
    model = drift()
    values = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=2)))
    abst = certq.abstract(model, (40, 40), input_values=values)
    sol = certq.solve(abst, 0.95)
    return model, abst, sol, reach_steps(abst, policy(sol.q_low, sol.q_high, "low"))


@pytest.mark.parametrize("adversary", ["seed 0", "seed 1", "seed 2", "lo", "hi", "mixed",
                                       "away", "toward", "random corner"])
def test_reach_certificates_hold_whatever_w_does(reach_case, adversary: str) -> None:
    """States of certified cells (interiors, edges, corners) reach the goal within the
    certified steps under the "low" controller, never leaving the box or entering the avoid
    box, with w drawn at random (three seeds) or picked among the box's corners."""
    model, abst, sol, T = reach_case
    certified = np.flatnonzero(np.isfinite(T) & (T > 0))
    assert certified.size > 0.5 * abst.n_cells
    _, X = _sampled_cells(abst, 3000, np.random.default_rng(9))
    bound = T[abst.cell_of(X)]  # the partition cell the controller reads
    X, bound = X[np.isfinite(bound)], bound[np.isfinite(bound)]
    assert len(X) > 1500
    if adversary.startswith("seed "):
        nature = {"disturbance": "random", "seed": int(adversary[-1])}
    else:
        nature = {"disturbance": _corner_strategies(model)[adversary]}
    runs = certq.simulate(model, sol.controller("low"), X, steps=int(bound.max()) + 1, **nature)
    assert runs.reached_goal.all() and not runs.left_box.any() and not runs.entered_avoid.any()
    late = runs.steps_to_goal > bound
    assert not late.any(), (X[late][:5], runs.steps_to_goal[late][:5], bound[late][:5])
    w = runs.disturbances[~np.isnan(runs.disturbances[..., 0])]
    lo, hi = model.disturbance_bounds
    assert w.size and np.all((w >= lo) & (w <= hi))


def test_nominal_reach_certificates_fail_under_the_adversaries(reach_case) -> None:
    """The adversaries can tell: certified with w = 0 (a point box), some runs under the
    corner strategies arrive late or enter the avoid box."""
    model, robust, _, _ = reach_case
    centre = (np.zeros(2), np.zeros(2))
    nominal = Model(model.x, model.u, model.next_state, model.state_bounds, model.input_bounds,
                    goal=model.goal, avoid=model.avoid, w=model.w, disturbance_bounds=centre)
    abst = certq.abstract(nominal, (40, 40), input_values=robust.inputs.centres)
    sol = certq.solve(abst, 0.95)
    T = reach_steps(abst, policy(sol.q_low, sol.q_high, "low"))
    _, X = _sampled_cells(abst, 3000, np.random.default_rng(9))
    bound = T[abst.cell_of(X)]
    X, bound = X[np.isfinite(bound)], bound[np.isfinite(bound)]
    broken = 0
    for strategy in _corner_strategies(model).values():
        runs = certq.simulate(model, sol.controller("low"), X, steps=int(bound.max()) + 1,
                              disturbance=strategy)
        broken += np.sum(~runs.reached_goal | runs.entered_avoid | (runs.steps_to_goal > bound))
    assert broken > 0


def test_certificate_says_what_disturbances_mean() -> None:
    cert = certq.certify(drift(), cells=(12, 12), input_values=[[0.0, 0.0], [1.0, -1.0]],
                         gamma=0.9)
    said = [c for c in cert.conditions if c.startswith("Disturbances:")]
    assert len(said) == 1 and "worst case" in said[0] and "every disturbance sequence" in said[0]
    assert "[[-1.0, -1.0], [1.0, 1.0]]" in said[0]


# ------------------------------------------------------------------- 4: the API for w
X1, U1, W1 = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("w")


def _model(**changes: object) -> Model:
    """x' = x + u + w on [-1, 1] with w in [-0.1, 0.1], with arguments changed."""
    args = {"x": X1, "u": U1, "dynamics": X1 + U1 + W1, "state_bounds": ([-1.0], [1.0]),
            "input_bounds": ([-1.0], [1.0]), "w": W1, "disturbance_bounds": ([-0.1], [0.1])}
    args.update(changes)
    return Model(**args)


@pytest.mark.parametrize("changes, error, match", [
    ({"w": W1 + 1}, ValueError, "w must hold only plain symbols"),
    ({"w": ca.MX.sym("w")}, TypeError, "w must be a casadi.SX"),
    ({"w": [W1]}, TypeError, "w must be a casadi.SX"),
    ({"w": ca.SX.sym("w", 1, 2), "disturbance_bounds": ([0, 0], [1, 1])}, ValueError,
     "w must be a non-empty column"),
    ({"w": ca.vertcat(W1, W1), "disturbance_bounds": ([0, 0], [1, 1])}, ValueError,
     "w holds the same symbol more than once"),
    ({"w": X1, "dynamics": X1 + U1}, ValueError, "x and w share symbols: x"),
    ({"w": ca.vertcat(W1, U1), "disturbance_bounds": ([0, 0], [1, 1])}, ValueError,
     "u and w share symbols: u"),
    ({"dynamics": X1 + U1 + W1 + ca.SX.sym("a")}, ValueError,
     "dynamics uses symbols that are neither states, inputs nor disturbances: a"),
    ({"reward": W1 * ca.SX.sym("b")}, ValueError,
     "reward uses symbols that are neither states, inputs nor disturbances: b"),
    ({"disturbance_bounds": None}, ValueError, "w needs disturbance_bounds"),
    ({"w": None, "dynamics": X1 + U1}, ValueError, "disturbance_bounds needs w"),
    ({"disturbance_bounds": ([-1, 0], [1, 0])}, ValueError,
     "disturbance_bounds: lo and hi must each have 1 entries"),
    ({"disturbance_bounds": [0.1]}, ValueError, r"disturbance_bounds must be a pair"),
    ({"disturbance_bounds": (["a"], ["b"])}, ValueError, "disturbance_bounds: lo and hi must be"),
    ({"disturbance_bounds": ([0.2], [0.1])}, ValueError, "disturbance_bounds: need lo <= hi"),
    ({"disturbance_bounds": ([np.nan], [0.1])}, ValueError, "disturbance_bounds must be finite"),
    ({"disturbance_bounds": ([-np.inf], [0.1])}, ValueError, "disturbance_bounds must be finite"),
    ({"disturbance_bounds": ([-1e308], [1e308])}, ValueError,
     "disturbance_bounds: the width hi - lo overflows"),
    ({"dynamics": ca.Function("f", [X1, U1], [X1 + U1])}, ValueError,
     r"dynamics: a casadi.Function must map \(x, u, w\)"),
    ({"dynamics": ca.Function("f", [X1, U1, W1], [X1 + W1]), "w": None,
      "disturbance_bounds": None}, ValueError, r"dynamics: a casadi.Function must map \(x, u\)"),
    ({"reward": ca.Function("g", [X1, U1], [X1])}, ValueError,
     r"reward: a casadi.Function must map \(x, u, w\)"),
    ({"dynamics": ca.Function("f", [X1, U1, ca.SX.sym("v", 2)], [X1])}, ValueError,
     r"dynamics: the casadi.Function takes inputs of shapes"),
    ({"disturbance_names": ["a", "b"]}, ValueError, "disturbance_names must be 1 non-empty"),
])
def test_bad_disturbance_arguments_are_refused(changes: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        _model(**changes)


def test_functions_of_x_u_w_are_accepted() -> None:
    f = ca.Function("f", [X1, U1, W1], [X1 + U1 * W1])
    g = ca.Function("g", [X1, U1, W1], [-X1 ** 2 + W1])
    for dt in (None, 0.1):
        model = _model(dynamics=f, reward=g, dt=dt)
        y = model.step([[0.5]], [[1.0]], [[0.1]])  # dx/dt = x + 0.1: 0.6 e^t - 0.1
        assert y[0, 0] == pytest.approx(0.6 if dt is None else 0.6 * math.exp(0.1) - 0.1,
                                        rel=1e-9)
        assert model.reward_at([[0.5]], [[1.0]], [[0.1]])[0] == pytest.approx(-0.15)
    point = _model(disturbance_bounds=([0.05], [0.05]))  # a known parameter
    assert point.disturbance_half_widths.tolist() == [0.0]


def test_unused_disturbances_warn() -> None:
    with pytest.warns(UserWarning, match="w: the disturbances w appear in neither"):
        _model(dynamics=X1 + U1)
    w = ca.SX.sym("w", 2)
    with pytest.warns(UserWarning, match="the disturbances w_1 appear"):
        _model(w=w, dynamics=X1 + U1 + w[0], disturbance_bounds=([0, 0], [1, 1]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _model(dynamics=X1 + U1, reward=W1)  # used by the reward only: no warning


@pytest.mark.parametrize("W", [np.zeros((1, 1)), np.zeros(3), np.zeros((3, 2)), np.zeros(()),
                               np.zeros((1, 3))])
def test_step_refuses_disturbances_of_the_wrong_shape(W: np.ndarray) -> None:
    model = _model()
    X, U = np.zeros((3, 1)), np.zeros((3, 1))
    with pytest.raises(ValueError, match=r"step needs W of shape \(1,\) or \(3, 1\)"):
        model.step(X, U, W)
    with pytest.raises(ValueError, match=r"reward_at needs W of shape"):
        model.reward_at(X, U, W)


def test_step_takes_the_centre_by_default() -> None:
    model = _model(disturbance_bounds=([-0.1], [0.3]))
    X, U = np.array([[0.2], [0.4]]), np.array([[0.0], [0.5]])
    np.testing.assert_array_equal(model.step(X, U), model.step(X, U, [0.1]))
    np.testing.assert_array_equal(model.step(X, U, [[0.3], [-0.1]]), [[0.5], [0.8]])
    undisturbed = _model(w=None, disturbance_bounds=None, dynamics=X1 + U1)
    with pytest.raises(ValueError, match="step: the model has no disturbances, but W"):
        undisturbed.step(X, U, [0.1])


def _hold(x: np.ndarray) -> np.ndarray:
    return np.zeros((len(x), 1))


@pytest.mark.parametrize("disturbance, match", [
    (np.full((4, 1), 0.2), r"disturbance: \[0.2\] lies outside the disturbance box"),
    (np.full((4, 1), np.nan), "lies outside the disturbance box"),
    (np.zeros((3, 1)), r"disturbance must have shape \(4, 1\) or \(4, 2, 1\)"),
    (np.zeros((4, 2)), r"disturbance must have shape"),
    (lambda t, x: np.full((len(x), 1), -0.5), r"disturbance\(t=0, states\): \[-0.5\] lies"),
    ("worst", "disturbance must be None, 'random', an array or a function"),
])
def test_simulate_refuses_bad_disturbances(disturbance: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        certq.simulate(_model(), _hold, np.zeros((2, 1)), steps=4, disturbance=disturbance)


@pytest.mark.parametrize("returned", [np.zeros((3, 1)), np.zeros((1, 2)), np.zeros(1)])
def test_simulate_refuses_a_strategy_of_the_wrong_shape(returned: np.ndarray) -> None:
    """A strategy must return (len(states), p): a (1, 2) for two states and p = 1 is not
    reshaped into a column (it would scramble the runs' disturbances), and a wrong size is
    refused naming the argument, not by numpy's reshape."""
    with pytest.raises(ValueError, match=r"disturbance\(t=0, states\)"):
        certq.simulate(_model(), _hold, np.zeros((2, 1)), steps=4,
                       disturbance=lambda t, x: returned)


def test_simulate_records_the_disturbances() -> None:
    model = _model(dynamics=0.5 * X1 + U1 + W1, disturbance_bounds=([-0.1], [0.3]))
    runs = certq.simulate(model, _hold, np.full((2, 1), 0.5), steps=3)
    np.testing.assert_array_equal(runs.disturbances, np.full((3, 2, 1), 0.1))
    first = certq.simulate(model, _hold, np.full((2, 1), 0.5), steps=3, disturbance="random",
                           seed=4)
    again = certq.simulate(model, _hold, np.full((2, 1), 0.5), steps=3, disturbance="random",
                           seed=4)
    np.testing.assert_array_equal(first.disturbances, again.disturbances)
    assert np.all((first.disturbances >= -0.1) & (first.disturbances <= 0.3))
    np.testing.assert_array_equal(first.states[1], 0.25 + first.disturbances[0])
    one = certq.simulate(model, _hold, np.array([0.5]), steps=2, disturbance=[[0.3], [-0.1]])
    np.testing.assert_array_equal(one.disturbances, [[0.3], [-0.1]])
    np.testing.assert_allclose(one.states[:, 0], [0.5, 0.55, 0.175], rtol=1e-15)
    undisturbed = _model(w=None, disturbance_bounds=None, dynamics=X1 + U1)
    for disturbance in ("random", np.zeros((3, 0))):
        with pytest.raises(ValueError, match="disturbance: the model has no disturbances"):
            certq.simulate(undisturbed, _hold, np.zeros(1), steps=3, disturbance=disturbance)


def test_lipschitz_argument_of_a_disturbed_model_is_a_triple() -> None:
    with pytest.raises(ValueError, match=r"lipschitz must be a triple of numbers \(L_fx, L_fu, "
                                         r"L_fw\)"):
        certq.abstract(_model(), (4,), input_values=[[0.0]], enclosure="lipschitz",
                       lipschitz=(1.0, 1.0))
    abst = certq.abstract(_model(), (4,), input_values=[[0.0]], enclosure="lipschitz",
                          lipschitz=(1.0, 1.0, 1.0))
    assert abst.lipschitz == (1.0, 1.0, 1.0)


# ---------------------------------------------------------------- 5: continuous time
def test_continuous_time_holds_w_over_the_period() -> None:
    """Model.step of the pendulum equals RK4 written here in numpy (3 substeps of dt / 3, u
    and w held), to 1e-12; a w held over the period differs from the centre's step."""
    model = load("pendulum")
    rng = np.random.default_rng(0)
    X = rng.uniform(*model.state_bounds, size=(500, 2))
    U = rng.uniform(*model.input_bounds, size=(500, 1))
    W = disturbances(model, 500, rng)
    rhs = lambda z: np.array(pendulum_rhs(z, U.T, W.T, np.sin))
    z, h = X.T.copy(), 0.1 / 3
    for _ in range(3):
        k1 = rhs(z)
        k2 = rhs(z + h / 2 * k1)
        k3 = rhs(z + h / 2 * k2)
        k4 = rhs(z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(model.step(X, U, W), z.T, rtol=1e-12, atol=1e-12)
    moved = np.abs(model.step(X, U, W) - model.step(X, U)).max(axis=1)
    assert np.median(moved) > 1e-4


# ------------------------------------------------------------ 6: lipschitz_constants
def _constants(dynamics: object, reward: object, bounds: tuple, w: ca.SX = W1) -> dict:
    return certq.lipschitz_constants(_model(dynamics=dynamics, reward=reward, w=w,
                                            disturbance_bounds=bounds), boxes=4096)


def _exact_or_one_ulp_above(value: float, exact: float) -> bool:
    """The constant of a derivative that is a float c: c, or one ulp above it (the product
    c * 1 of the differentiable form, rounded outward)."""
    return value in (exact, np.nextafter(exact, np.inf))


def test_lipschitz_constants_in_w() -> None:
    dt = 0.1
    c = _constants(X1 + dt * (ca.sin(X1) + U1 + W1), -X1 ** 2 + W1 ** 2, ([-0.5], [0.5]))
    assert _exact_or_one_ulp_above(c["L_fw"], dt)  # |df/dw| = dt
    assert c["L_gw"] == 1.0  # sup |2 w| = 1, exactly
    asymmetric = _constants(X1 + dt * W1, 3 * W1 + X1, ([-0.5], [0.25]))
    assert _exact_or_one_ulp_above(asymmetric["L_fw"], dt)
    assert _exact_or_one_ulp_above(asymmetric["L_gw"], 3.0)
    w = ca.SX.sym("w", 2)
    two = _constants(X1 + dt * (w[0] + w[1]), -X1 ** 2, ([0, 0], [1, 1]), w=w)
    assert 2 * dt <= two["L_fw"] <= 2 * dt * (1 + 2 ** -50) and two["L_gw"] == 0.0
    scaled = _constants(X1 * ca.exp(W1) + U1, X1 * W1, ([0.0], [0.5]))
    e = math.exp(0.5)  # sup over x in [-1, 1], w in [0, 0.5] of |x e^w| and e^w
    for key, exact in (("L_fx", e), ("L_fw", e), ("L_gx", 0.5), ("L_gw", 1.0)):
        assert exact * (1 - 1e-15) <= scaled[key] <= exact * (1 + 1e-12), (key, scaled[key])
    none = certq.lipschitz_constants(_model(w=None, disturbance_bounds=None, dynamics=X1 + U1))
    assert none["L_fw"] == 0.0 and none["L_gw"] == 0.0


def test_lipschitz_constant_in_w_of_continuous_time() -> None:
    """dx/dt = -x + u + w held over dt = 0.1 (1 RK4 step): df/dw = h - h^2/2 + h^3/6 - h^4/24."""
    h = 0.1
    c = certq.lipschitz_constants(_model(dynamics=-X1 + U1 + W1, dt=h, substeps=1))
    exact = h - h ** 2 / 2 + h ** 3 / 6 - h ** 4 / 24
    assert exact * (1 - 1e-14) <= c["L_fw"] <= exact * (1 + 1e-12)
    assert c["L_fu"] == pytest.approx(exact, rel=1e-14)


def test_apriori_bounds_hold_with_disturbances() -> None:
    """A contraction of [-1.5, 1.5]^2 with w in [-0.5, 0.5]^2 in the dynamics and the reward:
    the measured gap is within the corrected bound, which is within the bound from the
    constants alone (with omega); the constants-only bound grows with omega."""
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("w", 2)
    f = ca.vertcat(0.5 * x[0] + 0.2 * ca.sin(x[1]) + 0.1 * u + 0.2 * w[0] * ca.cos(x[0]),
                   0.4 * x[1] + 0.1 * ca.tanh(x[0]) + 0.3 * w[1] + 0.1 * w[0] * x[1])
    g = -x[0] ** 2 - ca.sin(x[1]) + 0.5 * w[0] * x[0] + w[1] ** 2 - 0.1 * u ** 2
    model = Model(x, u, f, ([-1.5, -1.5], [1.5, 1.5]), ([-1.0], [1.0]), reward=g, w=w,
                  disturbance_bounds=([-0.5, -0.5], [0.5, 0.5]))
    values = [[-1.0], [0.0], [1.0]]
    cert = certq.certify(model, cells=(10, 10), input_values=values, gamma=0.7)
    L = certq.lipschitz_constants(model, input_values=values)
    eta = 0.15  # half of 3 / 10
    apriori = [certq.eps_apriori(L, 0.7, None, eta, 0.0, omega=om) for om in (0.25, 0.5)]
    assert cert.epsilon <= cert.epsilon_apriori <= apriori[1]
    assert apriori[0] < apriori[1]
    with pytest.raises(ValueError, match="omega > 0 needs L_fw and L_gw"):
        certq.eps_apriori({k: L[k] for k in ("L_fx", "L_fu", "L_gx", "L_gu")}, 0.7, None, eta,
                          0.0, omega=0.5)


def test_disturbed_vehicle_from_the_catalog() -> None:
    model = load("vehicle")
    assert model.p == 3 and model.disturbance_names[0] == "w_x [m/s]"
    np.testing.assert_array_equal(model.disturbance_bounds, [[-0.05] * 3, [0.05] * 3])
    plain = certq.load_model("scots_vehicle")
    assert plain.p == 0 and certq.load_model("scots_vehicle", disturbance=0.0).p == 0
    rng = np.random.default_rng(1)
    X = rng.uniform(*plain.state_bounds, size=(50, 3))
    U = rng.uniform(*plain.input_bounds, size=(50, 2))
    np.testing.assert_array_equal(model.step(X, U), plain.step(X, U))  # the centre is w = 0
    turned = model.step(X, U, [0.05, -0.05, 0.05])[:, 2] - plain.step(X, U)[:, 2]
    np.testing.assert_allclose(turned, 0.3 * 0.05, rtol=1e-9)  # dt w_heading, held over dt
    with pytest.raises(ValueError, match="disturbance must be a finite number >= 0"):
        certq.load_model("scots_vehicle", disturbance=-0.1)
