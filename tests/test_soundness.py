"""Soundness of certq.abstract: every sampled true transition lies in its successor set.

This is the acceptance criterion of the project. For each model and method, states are drawn
in cells (uniform, on corners, on edges with exact edge floats, one ulp either side of an edge)
and inputs in input cells (the same) or from the input values. A point on an edge belongs to
every closed cell that holds it, so each such (cell, input cell) pair is checked. The successor
of a sample must be a stored successor of the pair: its cell inside the state box, OUTSIDE
beyond it or where it is NaN, GOAL or OUTSIDE beyond it inside the goal. The reward at the
sample must lie within the pair's bounds. Zero misses are allowed.
"""

from __future__ import annotations

import functools
import itertools
from typing import Callable

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import certq
from certq import Abstraction, Model

from certq.model import catalog

MODEL_NAMES = [name for name, _ in catalog.list_models()]

FAST_SAMPLES = 40_000  # per (model, method): 2e5 per model in the default run
SLOW_SAMPLES = 240_000  # per (model, method): 1.2e6 per model in the slow sweep
FAST_CELLS = (900, 3600)
SLOW_CELLS = (900, 6400, 25600)
VERTEX_SHARE = 0.25  # of each configuration's samples spent on exact grid vertices
PAPER_CONSTANTS = (1.0025, 0.001)  # (L_fx, L_fu) printed in the paper for the mountain car


@functools.cache
def load(name: str) -> Model:
    """A bundled model by name, built once."""
    return catalog.load_model(name)


# ------------------------------------------------------------------------------ sampling
def points_in_boxes(lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One point per box (rows of lo, hi): uniform, a corner, on edges, or one ulp off edges.

    Edge points use the exact edge floats; the one-ulp points fall on either side, so some lie
    in the neighbouring box. Degenerate coordinates (lo == hi, input values) stay exact.
    """
    n, d = lo.shape
    kind = rng.integers(4, size=(n, 1))
    bound = np.where(rng.random((n, d)) < 0.5, hi, lo)
    toward = np.where(rng.random((n, d)) < 0.5, np.inf, -np.inf)
    near = np.where(hi > lo, np.nextafter(bound, toward), bound)
    uniform = np.minimum(lo + rng.random((n, d)) * (hi - lo), hi)
    some = rng.random((n, d)) < 0.5
    some[np.arange(n), rng.integers(d, size=n)] = True
    return np.select([kind == 1, (kind == 2) & some, (kind == 3) & some],
                     [bound, bound, near], uniform)


def vertices(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Every corner of a grid of boxes: the product of the distinct edges along each axis."""
    edges = [np.unique(np.concatenate([lo[:, k], hi[:, k]])) for k in range(lo.shape[1])]
    return np.stack(np.meshgrid(*edges, indexing="ij"), axis=-1).reshape(-1, len(edges))


def holders(P: np.ndarray, lookup: Callable, bounds: Callable) -> tuple[np.ndarray, np.ndarray]:
    """All (row, id) such that the closed box ``bounds(id)`` holds ``P[row]``.

    A point on an edge lies in the partition cell above it (``lookup``) and in the closed
    cells below, which the lookup of the point moved down by one ulp along each subset of
    its axes finds.
    """
    n, d = P.shape
    masks = np.array(list(itertools.product((False, True), repeat=d)))
    moved = np.where(masks[:, None, :], np.nextafter(P, -np.inf)[None], P[None])
    ids = lookup(moved.reshape(-1, d)).reshape(len(masks), n)
    rows = np.broadcast_to(np.arange(n), ids.shape)
    ok = ids >= 0
    width = int(ids.max(initial=0)) + 1
    rows, ids = np.divmod(np.unique(rows[ok] * width + ids[ok]), width)
    lo, hi = bounds(ids)
    inside = np.all((lo <= P[rows]) & (P[rows] <= hi), axis=1)
    return rows[inside], ids[inside]


def join(rs: np.ndarray, s: np.ndarray, ru: np.ndarray, a: np.ndarray,
         n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (row, cell, input) with (row, cell) in (rs, s) and (row, input) in (ru, a)."""
    order = np.argsort(ru, kind="stable")
    ru, a = ru[order], a[order]
    cu = np.bincount(ru, minlength=n)
    start = np.cumsum(cu) - cu
    rep = cu[rs]
    rows = np.repeat(rs, rep)
    offset = np.arange(rows.size) - np.repeat(np.cumsum(rep) - rep, rep)
    return rows, np.repeat(s, rep), a[start[rows] + offset]


def relation_keys(abst: Abstraction) -> np.ndarray:
    """Sorted keys pair * (n_cells + 2) + stored index, for membership by binary search."""
    pair = np.repeat(np.arange(abst.n_pairs, dtype=np.int64), np.diff(abst.indptr))
    return np.sort(pair * (abst.n_cells + 2) + abst.indices)


def stored(keys: np.ndarray, width: int, pair: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Whether ``index`` (a cell, n_cells for OUTSIDE, n_cells + 1 for GOAL) is stored for
    each pair, given the relation's keys and width = n_cells + 2."""
    q = pair * width + index
    i = np.minimum(np.searchsorted(keys, q), max(keys.size - 1, 0))
    return keys[i] == q if keys.size else np.zeros(q.shape, bool)


def check(model: Model, abst: Abstraction, X: np.ndarray, U: np.ndarray,
          W: np.ndarray | None = None) -> tuple[int, str]:
    """Check the samples (X, U), with the disturbances W of a disturbed model (None: the
    box's centre), against every pair holding them.

    Returns the number of samples held by some non-terminal pair, and a description of the
    first misses ('' if none).
    """
    terminal = abst.goal_inside | abst.avoid_inside
    rs, s = holders(X, abst.cell_of, abst.cell_bounds)
    s_lo, s_hi = model.state_bounds
    unheld = np.all((X >= s_lo) & (X <= s_hi), axis=1)
    unheld[rs] = False
    if unheld.any():
        return 0, f"points of the state box in no cell: {X[unheld][:5].tolist()}"
    rs, s = rs[~terminal[s]], s[~terminal[s]]
    ru, a = holders(U, abst.input_of, abst.input_bounds)
    rows, s, a = join(rs, s, ru, a, len(X))
    Y = model.step(X, U, W)
    in_box = np.all((Y >= s_lo) & (Y <= s_hi), axis=1)
    target = np.where(in_box, abst.cell_of(Y), abst.n_cells)[rows]
    beyond_in_goal = (~in_box & model.in_goal(Y))[rows]
    pair = s * abst.n_inputs + a
    keys, width = relation_keys(abst), abst.n_cells + 2
    ok = stored(keys, width, pair, target) | \
        (beyond_in_goal & stored(keys, width, pair, abst.n_cells + 1))
    g = model.reward_at(X, U, W)[rows]
    g_lo, g_hi = abst.g_low[s, a], abst.g_high[s, a]
    g_ok = np.where(np.isnan(g), (g_lo == -np.inf) & (g_hi == np.inf), (g_lo <= g) & (g <= g_hi))
    bad = np.flatnonzero(~ok | ~g_ok)
    lines = [f"{bad.size} misses of {rows.size} checks ({abst!r}); first ones:"] if bad.size else []
    for k in bad[:5]:
        r = rows[k]
        w = "" if W is None else f" w={W[r].tolist()}"
        lines.append(f"  xi={X[r].tolist()} v={U[r].tolist()}{w} f={Y[r].tolist()} "
                     f"g={g[k]!r} in [{g_lo[k]!r}, {g_hi[k]!r}] cell={s[k]} "
                     f"{[b.tolist() for b in abst.cell_bounds(s[k])]} input={a[k]} "
                     f"successors={abst.successors(s[k], a[k]).tolist()[:24]}")
    return int(np.unique(rows).size), "\n".join(lines)


def sweep(model: Model, abst: Abstraction, n: int, rng: np.random.Generator) -> tuple[int, str]:
    """Check n samples of :func:`sample_states`."""
    return check(model, abst, *sample_states(abst, n, rng))


def sample_states(abst: Abstraction, n: int, rng: np.random.Generator
                  ) -> tuple[np.ndarray, np.ndarray]:
    """n (state, input) samples: a share on exact vertices of the grids, the rest in random
    pairs of live cells (only vertices where no cell is live)."""
    all_lo, all_hi = abst.cell_bounds(np.arange(abst.n_cells))
    in_lo, in_hi = abst.input_bounds(np.arange(abst.n_inputs))
    Xv, Uv = vertices(all_lo, all_hi), vertices(in_lo, in_hi)
    n_vertex = min(int(n * VERTEX_SHARE), len(Xv) * len(Uv))
    pick = rng.choice(len(Xv) * len(Uv), size=n_vertex, replace=False)
    live = np.flatnonzero(~(abst.goal_inside | abst.avoid_inside))
    if live.size == 0:
        return Xv[pick // len(Uv)], Uv[pick % len(Uv)]
    cells = rng.choice(live, size=n - n_vertex)
    inputs = rng.integers(abst.n_inputs, size=n - n_vertex)
    X = np.concatenate([Xv[pick // len(Uv)], points_in_boxes(*abst.cell_bounds(cells), rng)])
    U = np.concatenate([Uv[pick % len(Uv)], points_in_boxes(*abst.input_bounds(inputs), rng)])
    return X, U


# -------------------------------------------------------------------------- configurations
def grid_counts(n: int, total: int) -> tuple[int, ...]:
    """Cells per dimension, about ``total`` in all, different along each axis."""
    base = total ** (1.0 / n)
    return tuple(max(2, round(base * (1.0 + 0.2 * k) / (1.0 + 0.1 * (n - 1)))) for k in range(n))


def alphabets(model: Model) -> list[dict]:
    """The input box's corners and centre as values, and 3 input cells per input dimension."""
    lo, hi = model.input_bounds
    corners = np.array(list(itertools.product(*zip(lo, hi))))
    values = np.unique(np.vstack([corners, (lo + hi) / 2]), axis=0)
    out = [{"input_values": values}]
    if np.all(hi > lo):
        out.append({"inputs": (3,) * model.m})
    return out


def configurations(model: Model, method: str, totals: tuple[int, ...]) -> list[Abstraction]:
    """Abstractions over the grids and alphabets; beyond the coarsest grid, a relation larger
    than 1 GiB (a ball method on a fine grid) is left out."""
    out = []
    for i, total in enumerate(totals):
        for alphabet in alphabets(model):
            try:
                out.append(certq.abstract(model, cells=grid_counts(model.n, total),
                                          enclosure=method, memory_limit=2**30, **alphabet))
            except MemoryError:
                if i == 0:
                    raise
    return out


def run(name: str, method: str, totals: tuple[int, ...], budget: int, seed: int) -> None:
    """Spread ``budget`` samples over the configurations; zero misses, budget nearly reached."""
    model = load(name)
    rng = np.random.default_rng(seed)
    absts = configurations(model, method, totals)
    checked, failures = 0, []
    for abst in absts:
        k, msg = sweep(model, abst, budget // len(absts), rng)
        checked += k
        failures += [msg] if msg else []
    assert not failures, "\n".join(failures)
    # A few one-ulp samples step out of the state box; all others must have been checked.
    assert checked >= 0.9 * budget, f"only {checked} of {budget} samples were checked"


@pytest.mark.parametrize("method", certq.METHODS)
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_sampled_transitions_are_successors(name: str, method: str) -> None:
    run(name, method, FAST_CELLS, FAST_SAMPLES, seed=1)


@pytest.mark.slow
@pytest.mark.parametrize("method", certq.METHODS)
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_sampled_transitions_are_successors_full_sweep(name: str, method: str) -> None:
    run(name, method, SLOW_CELLS, SLOW_SAMPLES, seed=2)


# ------------------------------------------------------------------------- paper erratum
VALUES = [[-1.0], [0.0], [1.0]]


@pytest.mark.parametrize("cells", [40, 80, 160])
def test_paper_lipschitz_constants_miss_transitions(cells: int) -> None:
    """The paper's L_fx = 1.0025 is below ||df/dx||_inf = 2 (row x1' = x1 + x2): its ball
    misses real transitions. The constants certq bounds itself miss none."""
    model = load("mountain_car")
    rng = np.random.default_rng(cells)
    paper = certq.abstract(model, cells=(cells, cells), input_values=VALUES, enclosure="lipschitz",
                           lipschitz=PAPER_CONSTANTS)
    _, msg = sweep(model, paper, 50_000, rng)
    assert " misses of " in msg, "the paper's constants were expected to miss transitions"
    computed = certq.abstract(model, cells=(cells, cells), input_values=VALUES,
                              enclosure="lipschitz")
    assert computed.lipschitz[0] >= 2.0
    _, msg = sweep(model, computed, 50_000, rng)
    assert not msg, msg


def test_paper_lipschitz_constants_witness() -> None:
    """One missed transition at 40 x 40: from the lower-left corner of cell (13, 7), pushing
    left, the car reaches x1' = -0.6605, in position row 11; the paper's ball around the centre
    image -0.63625 has radius 1.0025 * 0.0225 and reaches down to row 12 only."""
    model = load("mountain_car")
    paper = certq.abstract(model, cells=(40, 40), input_values=VALUES, enclosure="lipschitz",
                           lipschitz=PAPER_CONSTANTS)
    xi, v = np.array([[-1.2 + 13 * 0.045, -0.07 + 7 * 0.0035]]), np.array([[-1.0]])
    s, a = paper.cell_of(xi)[0], paper.input_of(v)[0]
    lo, _ = paper.cell_bounds(s)
    np.testing.assert_allclose(lo, xi[0], rtol=0, atol=1e-15)
    target = paper.cell_of(model.step(xi, v))[0]
    assert (target // 40, s // 40) == (11, 13)
    assert target not in paper.successors(s, a)
    sound = certq.abstract(model, cells=(40, 40), input_values=VALUES, enclosure="lipschitz")
    assert target in sound.successors(s, a)


def test_centre_baseline_is_not_sound() -> None:
    """The paper's uniform discretisation (successor of the centre only) misses transitions,
    which is why ``sound`` is False for it."""
    model = load("mountain_car")
    centre = certq.abstract(model, cells=(40, 40), input_values=VALUES, enclosure="centre")
    _, msg = sweep(model, centre, 20_000, np.random.default_rng(3))
    assert not centre.sound and " misses of " in msg


# ------------------------------------------------------------------------- random models
def _term(kind: str, x: list, u: list, c: np.ndarray) -> ca.SX:
    """One nonlinear term of a random model, on two state and one input variable. Some jump
    (if_else, floor) and some are undefined or unbounded on part of the box (sqrt, log, /)."""
    xa, xb, ua = x[0], x[-1], u[0]
    return {
        "sin": c[0] * ca.sin(c[1] * xa + c[2]),
        "cos": c[0] * ca.cos(c[1] * xb * ua),
        "tanh": c[0] * ca.tanh(c[1] * xa + c[2] * ua),
        "fmin": c[0] * ca.fmin(xa, c[1] * xb + c[2]),
        "fmax": c[0] * ca.fmax(xb + ua, c[2]),
        "prod": c[0] * xa * xb,
        "abs": c[0] * ca.fabs(xa - c[1] * ua),
        "if_else": ca.if_else(xa > c[1], c[0] * xb, c[2] * ua),
        "floor": 0.3 * c[0] * ca.floor(xa + c[1]),
        "sqrt": c[0] * ca.sqrt(xa - c[1]),
        "log": 0.5 * c[0] * ca.log(xb * xb + ua - c[1]),
        "div": 0.2 * c[0] / (xa - c[1]),
        "exp": 0.1 * c[0] * ca.exp(c[1] * xb),
    }[kind]


TERMS = ("sin", "cos", "tanh", "fmin", "fmax", "prod", "abs", "if_else", "floor", "sqrt", "log",
         "div", "exp")


@st.composite
def random_models(draw: st.DrawFn) -> tuple[Model, dict, str]:
    """A small random model (affine plus nonlinear terms), a grid, an alphabet and a method."""
    n, m = draw(st.integers(1, 3)), draw(st.integers(1, 2))
    kinds = draw(st.lists(st.lists(st.sampled_from(TERMS), max_size=3), min_size=n, max_size=n))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    scale = np.array([1.0, draw(st.sampled_from([1.0, 40.0])), 1.0])  # large trig arguments
    x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)
    xs, us = [x[i] for i in range(n)], [u[j] for j in range(m)]
    A, B, b = rng.uniform(-1.5, 1.5, (n, n)), rng.uniform(-1, 1, (n, m)), rng.uniform(-1, 1, n)
    f = []
    for i in range(n):
        order = rng.permutation(n).tolist()
        f.append(b[i] + sum(A[i, j] * xs[j] for j in range(n)) +
                 sum(B[i, j] * us[j] for j in range(m)) +
                 sum(_term(k, [xs[j] for j in order], us, scale * rng.uniform(-2, 2, 3))
                     for k in kinds[i]))
    s_lo = rng.uniform(-3, 1, n)
    s_hi = s_lo + rng.uniform(0.1, 4, n)
    u_lo = rng.uniform(-2, 0, m)
    u_hi = u_lo + rng.uniform(0.1, 2, m)
    goal = None
    if draw(st.booleans()):  # a random goal meeting the state box, possibly reaching beyond
        g_lo = rng.uniform(s_lo - 1, s_hi)
        goal = (g_lo, np.maximum(g_lo + rng.uniform(0.1, 3, n), s_lo))
    rewards = [-1.0, -ca.sumsqr(x) + ca.sin(u[0]),
               ca.sqrt(x[0] - s_lo[0] - 0.3 * (s_hi[0] - s_lo[0])) * u[0]]  # NaN on a third
    reward = rewards[draw(st.integers(0, len(rewards) - 1))]
    model = Model(x, u, dynamics=ca.vertcat(*f), state_bounds=(s_lo, s_hi),
                  input_bounds=(u_lo, u_hi), reward=reward, goal=goal, name="random")
    cells = tuple(draw(st.lists(st.integers(1, 12), min_size=n, max_size=n)))
    if draw(st.booleans()):
        alphabet = {"inputs": tuple(draw(st.lists(st.integers(1, 3), min_size=m, max_size=m)))}
    else:
        alphabet = {"input_values": rng.uniform(u_lo, u_hi, (draw(st.integers(1, 4)), m))}
    return model, {"cells": cells, **alphabet}, draw(st.sampled_from(certq.METHODS))


def _random_model_is_sound(case: tuple[Model, dict, str], seed: int, samples: int) -> None:
    model, grid, method = case
    abst = certq.abstract(model, enclosure=method, **grid)
    _, msg = sweep(model, abst, samples, np.random.default_rng(seed))
    assert not msg, msg


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=random_models(), seed=st.integers(0, 2**16))
def test_random_models_are_sound(case: tuple[Model, dict, str], seed: int) -> None:
    _random_model_is_sound(case, seed, 3000)


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=random_models(), seed=st.integers(0, 2**16))
def test_random_models_are_sound_full_sweep(case: tuple[Model, dict, str], seed: int) -> None:
    _random_model_is_sound(case, seed, 5000)


# ------------------------------------------------------------------- adaptive partitions
LEAF_METHODS = [m for m in certq.METHODS if m != "lipschitz"]  # bounded per leaf
FAST_LEAVES = 4_000
SLOW_LEAVES = 60_000


def refined_abstraction(model: Model, method: str, leaves: int, alphabet: dict,
                        rng: np.random.Generator) -> Abstraction:
    """Sigma_D over a partition grown by random splits of random leaves along random axes from
    a coarse base, until about ``leaves`` leaves: leaves of every depth from 0 to about 8."""
    inputs = certq.abstraction.InputSet(*model.input_bounds, counts=alphabet.get("inputs"),
                                        values=alphabet.get("input_values"))
    base = certq.abstraction.Grid(*model.state_bounds, grid_counts(model.n, leaves // 16))
    part = certq.abstraction.Partition.uniform(base)
    while part.size < leaves:
        chosen = rng.choice(part.size, max(1, part.size // 3), replace=False)
        part = part.split(chosen, rng.integers(0, model.n, chosen.size))
    return certq.abstract_leaves(model, part, inputs, method)


def sample_leaves(abst: Abstraction, n: int, rng: np.random.Generator
                  ) -> tuple[np.ndarray, np.ndarray]:
    """n (state, input) samples: a share on the leaves' own corners (the vertices a partition
    has), the rest in leaves drawn depth by depth, so that every depth is sampled alike."""
    part = abst.grid
    lo, hi = part.bounds(np.arange(part.size))
    corners = np.array(list(itertools.product((0, 1), repeat=part.dim)), bool)
    Xv = np.unique(np.where(corners[None], hi[:, None], lo[:, None]).reshape(-1, part.dim),
                   axis=0)
    n_vertex = int(n * VERTEX_SHARE)
    depth = part.depths
    live = ~abst.terminal
    by_depth = [np.flatnonzero(live & (depth == d)) for d in np.unique(depth[live])]
    drawn = np.concatenate([rng.choice(ids, (n - n_vertex) // len(by_depth))
                            for ids in by_depth])
    in_lo, in_hi = abst.input_bounds(np.arange(abst.n_inputs))
    U_all = np.concatenate([vertices(in_lo, in_hi)[rng.integers(len(vertices(in_lo, in_hi)),
                                                                size=n_vertex)],
                            points_in_boxes(*abst.input_bounds(
                                rng.integers(abst.n_inputs, size=drawn.size)), rng)])
    X = np.concatenate([Xv[rng.integers(len(Xv), size=n_vertex)],
                        points_in_boxes(*part.bounds(drawn), rng)])
    return X, U_all


def run_leaves(name: str, method: str, leaves: int, budget: int, seed: int) -> None:
    """``budget`` samples over refined partitions of the model (both alphabets): zero misses."""
    model = load(name)
    rng = np.random.default_rng(seed)
    failures, checked = [], 0
    for alphabet in alphabets(model):
        abst = refined_abstraction(model, method, leaves, alphabet, rng)
        k, msg = check(model, abst, *sample_leaves(abst, budget // 2, rng))
        checked += k
        failures += [msg] if msg else []
    assert not failures, "\n".join(failures)
    assert checked >= 0.9 * budget, f"only {checked} of {budget} samples were checked"


@pytest.mark.parametrize("method", ["jacobian", "interval"])
@pytest.mark.parametrize("name", ["mountain_car_gym", "van_der_pol", "mountain_car"])
def test_sampled_transitions_are_successors_on_partitions(name: str, method: str) -> None:
    """Three cheap models (a cold kernel cache compiles the vehicle's leaf tapes for over a
    minute); the slow sweep below runs every bundled model."""
    run_leaves(name, method, FAST_LEAVES, FAST_SAMPLES // 4, seed=3)


@pytest.mark.slow
@pytest.mark.parametrize("method", LEAF_METHODS)
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_sampled_transitions_are_successors_on_partitions_full_sweep(name: str,
                                                                     method: str) -> None:
    run_leaves(name, method, SLOW_LEAVES, SLOW_SAMPLES, seed=4)
