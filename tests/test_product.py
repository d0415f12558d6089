"""Co-safe tasks: automata over labelled regions, cell labels, and the product games, against
brute force written here and against the true map in closed loop."""

from __future__ import annotations

import dataclasses
import itertools
import math

import casadi as ca
import numpy as np
import pytest

import certq
from certq import native
from certq.abstraction import Abstraction
from certq.abstraction.grid import box_meets
from certq.abstraction.labels import CellLabels, label_cells, valuation_of
from certq.model.automaton import Automaton
from certq.solution import controller_c_code, controller_function
from certq.solvers.product import (Parts, compiled_policy, compiled_search, product_game,
                                   product_policy, product_steps, reach_stay,
                                   reach_stay_steps, search)
from certq.solvers.recurrence import recurrence, recurrence_steps

THREE = [[-1.0], [0.0], [1.0]]


# ------------------------------------------------------------------ automata
def test_sequence_counts_targets_in_order_and_fails_on_avoid() -> None:
    a = Automaton.sequence(["A", "B"], avoid=["C"])
    assert a.labels == ("A", "B", "C") and a.states == ("0", "1", "2", "failed")
    bit = {name: 1 << j for j, name in enumerate(a.labels)}
    assert a.step(0, bit["B"]) == 0 and a.step(0, bit["A"]) == 1
    assert a.step(1, bit["A"]) == 1 and a.step(1, bit["A"] | bit["B"]) == 2
    assert a.step(1, bit["B"] | bit["C"]) == 3 and a.step(2, bit["C"]) == 2
    assert list(a.accepting) == [False, False, True, False]


def test_a_target_may_repeat_and_reach_any_takes_either() -> None:
    a = Automaton.sequence(["A", "B", "A"])
    assert a.labels == ("A", "B") and len(a.states) == 5
    assert [int(a.step(q, 1)) for q in range(4)] == [1, 1, 3, 3]
    r = Automaton.reach_any(["A", "B"], avoid=["C"])
    assert [int(r.step(0, v)) for v in range(8)] == [0, 1, 1, 1, 2, 2, 2, 2]


def test_guards_parse_with_precedence() -> None:
    a = Automaton(["p", "q"], "p", ["q"],
                  [("p", "A | B & !C", "q"), ("p", "!(A | B & !C)", "p"), ("q", "true", "q")],
                  labels=["A", "B", "C"])
    for v in range(8):
        A, B, C = (bool(v >> j & 1) for j in range(3))
        assert a.step(0, v) == (1 if A or (B and not C) else 0)


@pytest.mark.parametrize("rows, pattern", [
    ({("p", "A"): "q", ("p", "A | B"): "p", ("q", "true"): "q"}, "not deterministic"),
    ({("p", "A"): "q", ("q", "true"): "q"}, "not complete: from 'p'"),
    ({("p", "A &"): "p", ("q", "true"): "q"}, "ends too early"),
    ({("p", "(A"): "p", ("q", "true"): "q"}, "ends too early"),
    ({("p", "A ) "): "p", ("q", "true"): "q"}, "unexpected"),
    ({("p", "A + B"): "p", ("q", "true"): "q"}, "unexpected '\\+'"),
    ({("r", "true"): "p", ("q", "true"): "q"}, "'r' is not a state"),
])
def test_bad_automata_are_refused_with_the_reason(rows: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        Automaton(["p", "q"], "p", ["q"], rows)


def test_bad_names_are_refused() -> None:
    with pytest.raises(TypeError, match="states must be a sequence"):
        Automaton("pq", "p", [], {})
    with pytest.raises(ValueError, match="distinct"):
        Automaton(["p", "p"], "p", [], {})
    with pytest.raises(ValueError, match="not in labels"):
        Automaton(["p"], "p", [], {("p", "A | !A"): "p"}, labels=["B"])
    with pytest.raises(ValueError, match="both a target and avoided"):
        Automaton.sequence(["A"], avoid=["A"])


# ------------------------------------------------------------------ cell labels
def _grid(shape=(12, 9)):
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    model = certq.Model(x, u, 0.5 * x + 0.1 * u, ([0.0, -1.0], [1.2, 0.8]), ([-1], [1]),
                        reward=0.0, name="plane")
    return certq.abstract(model, shape, input_values=THREE).grid


REGIONS = {"A": ([0.3, -0.4], [0.7, 0.2]),
           "B": [([0.0, -1.0], [0.1, 0.8]), ([0.65, 0.0], [1.2, 0.8])]}


def test_the_true_valuation_of_a_point_is_one_its_cell_may_read() -> None:
    grid = _grid()
    labels = label_cells(grid, REGIONS)
    ptr, values = labels.valuations()
    rng = np.random.default_rng(3)
    edges = [np.concatenate([e, np.nextafter(e, -np.inf), np.nextafter(e, np.inf)])
             for e in grid.edges]
    boxes = [REGIONS["A"], *REGIONS["B"]]
    faces = [np.array([b[i][k] for b in boxes for i in (0, 1)]) for k in range(2)]
    picks = [np.concatenate([rng.choice(np.concatenate([e, f, np.nextafter(f, -1),
                                                        np.nextafter(f, 2)]), 4000),
                             rng.uniform(e[0], e[-1], 4000)])
             for e, f in zip(edges, faces)]
    X = np.stack([rng.permutation(p) for p in picks], axis=1)
    X = X[np.all((X >= grid.lo) & (X <= grid.hi), axis=1)]
    cells, truth = grid.cell_of(X), valuation_of(REGIONS, labels.names, X)
    for c, v in zip(cells, truth):
        assert v in values[ptr[c]:ptr[c + 1]]


def test_valuations_are_every_completion_of_the_undecided_labels() -> None:
    rng = np.random.default_rng(0)
    maybe = rng.random((50, 3)) < 0.6
    surely = maybe & (rng.random((50, 3)) < 0.5)
    ptr, values = CellLabels(("A", "B", "C"), surely, maybe).valuations()
    for c in range(50):
        want = sorted(sum(1 << j for j in range(3) if bits[j])
                      for bits in itertools.product([False, True], repeat=3)
                      if all(bits[j] == surely[c, j] for j in range(3)
                             if surely[c, j] or not maybe[c, j]))
        assert list(values[ptr[c]:ptr[c + 1]]) == want


def test_bad_regions_are_refused() -> None:
    grid = _grid()
    with pytest.raises(ValueError, match="a box is \\(lo, hi\\) of 2 numbers"):
        label_cells(grid, {"A": ([0.0], [1.0])})
    with pytest.raises(ValueError, match="lo <= hi"):
        label_cells(grid, {"A": ([0.5, 0.0], [0.4, 0.1])})
    with pytest.raises(ValueError, match="no region is given for the labels \\['C'\\]"):
        label_cells(grid, REGIONS, names=["A", "C"])


# ------------------------------------------------------------------ product games
@pytest.fixture(scope="module")
def line_base() -> Abstraction:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = certq.Model(x, u, 0.5 * x + 0.1 * u, ([0], [1]), ([-1], [1]), reward=0.0,
                        name="line")
    return certq.abstract(model, (120,), input_values=THREE)


def _random_case(base: Abstraction, seed: int) -> tuple[Abstraction, Automaton, CellLabels]:
    """A random relation (near successors, now and then a far one or OUTSIDE), random avoid
    cells, random labels (sure, undecided, absent) and a random complete automaton."""
    rng = np.random.default_rng(seed)
    n, k = base.n_cells, base.n_inputs
    avoid_meets = rng.random(n) < 0.05
    avoid_inside = avoid_meets & (rng.random(n) < 0.5)
    rows = []
    for p in range(n * k):
        c = p // k
        if avoid_inside[c]:
            rows.append(np.zeros(0, np.int64))
            continue
        near = c + rng.integers(-3, 4, rng.integers(1, 4))
        near = np.where((near < 0) | (near >= n), n, near)
        extra = [rng.integers(0, n)] if rng.random() < 0.05 else []
        rows.append(np.unique(np.concatenate([near, extra])).astype(np.int64))
    indptr = np.zeros(n * k + 1, np.int64)
    np.cumsum([r.size for r in rows], out=indptr[1:])
    abst = dataclasses.replace(base, indptr=indptr, indices=np.concatenate(rows).astype(np.int32),
                               avoid_inside=avoid_inside, avoid_meets=avoid_meets)
    n_labels, n_q = int(rng.integers(1, 3)), int(rng.integers(2, 5))
    names = tuple("ABC"[:n_labels])
    maybe = rng.random((n, n_labels)) < 0.3
    surely = maybe & (rng.random((n, n_labels)) < 0.6)
    states = [f"q{i}" for i in range(n_q)]
    rows = [(states[q], " & ".join(("" if v >> j & 1 else "!") + names[j]
                                    for j in range(n_labels)), states[rng.integers(n_q)])
            for q in range(n_q) for v in range(1 << n_labels)]
    accepting = [s for s in states[1:] if rng.random() < 0.5] or [states[-1]]
    return abst, Automaton(states, "q0", accepting, rows, labels=names), \
        CellLabels(names, surely, maybe)


def _brute_product(abst: Abstraction, aut: Automaton, labels: CellLabels):
    """product(s, q, a): the product successors of (s, q) under a, by definition, None for a
    successor beyond the state box."""
    n, k = abst.n_cells, abst.n_inputs
    ptr, values = labels.valuations()
    reads = [[{int(aut.delta[q, v]) for v in values[ptr[s]:ptr[s + 1]]} for s in range(n)]
             for q in range(len(aut.states))]
    succ = [abst.indices[abst.indptr[p]:abst.indptr[p + 1]] for p in range(n * k)]

    def product(s: int, q: int, a: int) -> list:
        return [(t, r) if t < n else None for t in succ[s * k + a]
                for r in (reads[q][t] if t < n else [0])]

    return product


def _brute_attractor(abst: Abstraction, n_q: int, product, targets: set, barred: np.ndarray,
                     every: bool) -> dict:
    """Steps to ``targets`` (0 on them, inf where never), 1 + min over inputs of the worst
    (``every``) or best product successor, iterated to a standstill, state by state."""
    n, k = abst.n_cells, abst.n_inputs
    steps = {(s, q): 0.0 if (s, q) in targets else math.inf for s in range(n) for q in range(n_q)}
    while True:
        new = dict(steps)
        for s, q in steps:
            if steps[s, q] == 0 or barred[s]:
                continue
            options = [[math.inf if x is None else steps[x] for x in product(s, q, a)]
                       for a in range(k)]
            options = [max(v) if every else min(v) for v in options if v]
            new[s, q] = 1 + min(options) if options else math.inf
        if new == steps:
            return steps
        steps = new


def _as_array(steps: dict, n: int, n_q: int) -> np.ndarray:
    return np.array([[steps[s, q] for q in range(n_q)] for s in range(n)])


def _brute_force(abst: Abstraction, aut: Automaton, labels: CellLabels) -> list:
    """Both co-safe games by their definitions: steps to an accepting state."""
    n, n_q = abst.n_cells, len(aut.states)
    product = _brute_product(abst, aut, labels)
    out = []
    for barred, every in ((abst.avoid_meets, True), (abst.avoid_inside, False)):
        targets = {(s, q) for s in range(n) for q in range(n_q)
                   if aut.accepting[q] and not barred[s]}
        out.append(_as_array(_brute_attractor(abst, n_q, product, targets, barred, every), n,
                             n_q))
    return out


def _same_steps(got: tuple, want: tuple) -> None:
    """The games' steps (-1 for never) equal the brute force's (inf for never)."""
    for g, w in zip(got, want):
        assert np.array_equal(np.where(g < 0, np.inf, g), w)


@pytest.mark.parametrize("seed", range(8))
def test_product_games_are_the_brute_force_fixed_points(line_base, seed) -> None:
    abst, aut, labels = _random_case(line_base, seed)
    want_low, want_high = _brute_force(abst, aut, labels)
    low, high, _ = product_steps(abst, aut, labels)
    _same_steps((low, high), (want_low, want_high))
    won = low >= 0
    assert np.all(high[won] >= 0) and np.all(high[won] <= low[won])


@pytest.mark.parametrize("seed", range(8))
def test_the_policy_wins_every_state_it_plays_in_fewer_steps(line_base, seed) -> None:
    abst, aut, labels = _random_case(line_base, seed)
    low, _, policy = product_steps(abst, aut, labels)
    parts = Parts.of(abst, aut, labels)
    n = abst.n_cells
    for s, q in zip(*np.nonzero(low > 0)):
        p = s * abst.n_inputs + policy[s, q]
        for t in abst.indices[abst.indptr[p]:abst.indptr[p + 1]]:
            assert t < n
            for r in np.flatnonzero(parts.reads[q, t]):
                assert 0 <= low[t, r] < low[s, q]
    assert np.all((policy >= 0) == (low > 0))


@pytest.mark.parametrize("seed", range(8))
def test_compiled_and_numpy_searches_agree_bit_for_bit(line_base, seed) -> None:
    if not native.enabled():
        pytest.skip("no C compiler")
    abst, aut, labels = _random_case(line_base, seed)
    lib = native.kernel("product_kernel.c")
    parts, twin = Parts.of(abst, aut, labels, lib), Parts.of(abst, aut, labels)
    for name in ("rev_ptr", "rev_pairs", "pending"):
        a, b = getattr(parts, name), getattr(twin, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    for pessimistic in (True, False):
        steps = search(parts, pessimistic)
        assert np.array_equal(compiled_search(lib, parts, pessimistic), steps)
    assert np.array_equal(compiled_policy(lib, parts, steps), product_policy(parts, steps))
    low = search(parts, True)
    assert np.array_equal(compiled_policy(lib, parts, low), product_policy(parts, low))


def test_a_model_with_a_goal_or_other_labels_is_refused(line_base) -> None:
    abst, aut, labels = _random_case(line_base, 0)
    with pytest.raises(ValueError, match="not the automaton's"):
        product_steps(abst, aut, CellLabels(("Z",), labels.surely[:, :1], labels.maybe[:, :1]))
    with pytest.raises(ValueError, match="no region is given for the labels"):
        product_game(abst, aut, {"Z": ([0.0], [0.5])})
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    goal = certq.abstract(certq.Model(x, u, 0.5 * x + u, ([0], [1]), ([-1], [1]),
                                      goal=([0.4], [0.6])), (10,), input_values=THREE)
    with pytest.raises(ValueError, match="a task replaces the model.s goal"):
        product_steps(goal, aut, CellLabels(labels.names, labels.surely[:10],
                                            labels.maybe[:10]))


# ------------------------------------------------------------------ reach and stay
def _brute_reach_stay(abst: Abstraction, inside: np.ndarray, meets: np.ndarray) -> tuple:
    """W (kept surely inside forever), H (may stay inside forever), and the steps to each, by
    iterating the definitions to a standstill."""
    n, k = abst.n_cells, abst.n_inputs
    succ = [abst.indices[abst.indptr[p]:abst.indptr[p + 1]] for p in range(n * k)]
    out = []
    for keep, barred, every in ((inside & ~abst.avoid_meets, abst.avoid_meets, True),
                                (meets & ~abst.avoid_inside, abst.avoid_inside, False)):
        kept = keep.copy()
        while True:
            ok = [(all if every else any)(t < n and kept[t] for t in succ[s * k + a])
                  and succ[s * k + a].size > 0 for s in range(n) for a in range(k)]
            new = kept & np.array(ok).reshape(n, k).any(axis=1)
            if np.array_equal(new, kept):
                break
            kept = new
        steps = np.where(kept, 0.0, np.inf)
        while True:
            new = steps.copy()
            for s in np.flatnonzero(~kept & ~barred):
                vals = [[np.inf if t >= n else steps[t] for t in succ[s * k + a]]
                        for a in range(k) if succ[s * k + a].size]
                vals = [max(v) if every else min(v) for v in vals if v]
                new[s] = 1 + min(vals) if vals else np.inf
            if np.array_equal(new, steps):
                break
            steps = new
        out += [kept, steps]
    return out


@pytest.mark.parametrize("seed", range(6))
def test_reach_stay_is_the_brute_force_fixed_points(line_base, seed) -> None:
    abst, _, labels = _random_case(line_base, seed)
    every_third = (np.arange(abst.n_cells) % 3 == 0)[:, None]  # a region with many cells
    one = CellLabels(labels.names[:1], labels.surely[:, :1] | every_third,
                     labels.maybe[:, :1] | every_third)
    kept, low_want, hope, high_want = _brute_reach_stay(abst, one.surely[:, 0], one.maybe[:, 0])
    low, high, policy = reach_stay_steps(abst, one)
    _same_steps((low[:, 0], high[:, 0]), (low_want, high_want))
    assert np.array_equal(low[:, 0] == 0, kept) and np.array_equal(high[:, 0] == 0, hope)
    for s in np.flatnonzero(low[:, 0] >= 0):  # the policy keeps W, and gets nearer to it
        p = s * abst.n_inputs + policy[s, 0]
        succ = abst.indices[abst.indptr[p]:abst.indptr[p + 1]]
        assert np.all(succ < abst.n_cells)
        nearer = (low[succ, 0] >= 0) & (low[succ, 0] < low[s, 0])
        assert np.all(kept[succ]) if kept[s] else np.all(nearer)


def test_a_true_pendulum_reaches_rest_and_stays_there() -> None:
    """2,000 runs of the true map from cells certified to reach and stay: each is in the
    invariant set within its certified steps and in the region for 300 steps more."""
    model = certq.load_model("pendulum", goal=False)
    abst = certq.abstract(model, (300, 300), input_values=THREE_TORQUES)
    rest = ([-0.3, -1.0], [0.3, 1.0])
    task = reach_stay(abst, rest)
    worst, _ = task.from_start(np.arange(abst.n_cells))
    won = np.flatnonzero(np.isfinite(worst) & (worst > 0))
    assert won.size > 0.5 * abst.n_cells and np.any(worst == 0)
    rng = np.random.default_rng(9)
    cells = rng.choice(won, 2000)
    lo, hi = abst.grid.cell_bounds(cells)
    X = lo + rng.random(lo.shape) * (hi - lo)
    ctrl, q = task.controller(), np.zeros(len(X), np.int64)
    invariant = task.low[:, 0] == 0
    entered = np.full(len(X), -1)
    for t in range(int(worst[cells].max()) + 300):
        in_w = invariant[abst.grid.cell_of(X)]
        entered[(entered < 0) & in_w] = t
        assert not np.any((entered < 0) & (t >= worst[cells])), "reached the set late"
        settled = entered >= 0
        assert np.all(np.all((X[settled] >= rest[0]) & (X[settled] <= rest[1]), axis=1))
        U, q = ctrl(X, q)
        assert not np.isnan(U).any()
        X = model.step(X, U)
    assert np.all(entered >= 0)


THREE_TORQUES = [[-2.0], [0.0], [2.0]]


# ------------------------------------------------------------------ recurrence
def _brute_recurrence(abst: Abstraction, aut: Automaton, labels: CellLabels) -> list:
    """Both Buechi games by their nested fixed points, iterated state by state: per game the
    steps to the next accepting visit (inf outside the winning states)."""
    n, k, n_q = abst.n_cells, abst.n_inputs, len(aut.states)
    product = _brute_product(abst, aut, labels)
    out = []
    for barred, every in ((abst.avoid_meets, True), (abst.avoid_inside, False)):
        def pre(target: dict, s: int, q: int) -> bool:
            nxt = [product(s, q, a) for a in range(k)]
            held = [[x is not None and target[x] for x in v] for v in nxt if v]
            return not barred[s] and any(all(h) if every else any(h) for h in held)

        alive = {(s, q): not barred[s] for s in range(n) for q in range(n_q)}
        while True:
            targets = {x for x in alive if aut.accepting[x[1]] and pre(alive, *x)}
            steps = _brute_attractor(abst, n_q, product, targets, barred, every)
            won = {x: steps[x] < math.inf for x in steps}
            if won == alive:
                break
            alive = won
        out.append(_as_array(steps, n, n_q))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_recurrence_is_the_brute_force_nested_fixed_point(line_base, seed) -> None:
    abst, aut, labels = _random_case(line_base, seed)
    want_low, want_high = _brute_recurrence(abst, aut, labels)
    low, high, policy = recurrence_steps(abst, aut, labels)
    _same_steps((low, high), (want_low, want_high))
    parts = Parts.of(abst, aut, labels)
    for s, q in zip(*np.nonzero(low >= 0)):  # the policy stays won, and nears a visit
        p = s * abst.n_inputs + policy[s, q]
        for t in abst.indices[abst.indptr[p]:abst.indptr[p + 1]]:
            assert t < abst.n_cells
            for r in np.flatnonzero(parts.reads[q, t]):
                assert low[t, r] >= 0 and (low[s, q] == 0 or low[t, r] < low[s, q])


def test_patrol_visits_its_targets_again_and_again(glider) -> None:
    """10^4 true runs of the glider patrolling A and B from won cells: 'lap' comes back
    within 1 + max(low) transitions, again and again, for 400 transitions."""
    model, coarse = glider
    task = recurrence(coarse.abstraction, Automaton.patrol(["A", "B"], avoid=["C"]), REGIONS_2)
    abst, aut = task.abstraction, task.automaton
    worst, _ = task.from_start(np.arange(abst.n_cells))
    won = np.flatnonzero(np.isfinite(worst))
    assert won.size > 0.2 * abst.n_cells and task.objective == "recurrence"
    period = 1 + int(task.low.max())
    rng = np.random.default_rng(4)
    cells = rng.choice(won, 10_000)
    lo, hi = abst.grid.cell_bounds(cells)
    X = lo + rng.random(lo.shape) * (hi - lo)
    ctrl = task.controller()
    U, q = ctrl(X, np.full(len(X), aut.initial))
    last, laps = np.full(len(X), 0), np.zeros(len(X), int)
    for t in range(1, 400):
        assert not np.isnan(U).any() and not np.any(q == aut.states.index("failed"))
        X = model.step(X, U)
        U, q = ctrl(X, q)
        lap = q == aut.states.index("lap")
        last[lap] = t
        laps += lap
        bound = np.where(laps > 0, period, worst[cells])  # the first lap: from the start cell
        assert np.all(t - last <= bound), "a lap took longer than certified"
    assert laps.min() >= 2


# ------------------------------------------------------------------ closed loop
REGIONS_2 = {"A": ([1.0, -1.5], [1.8, 1.5]), "B": ([-1.8, -1.5], [-1.0, 1.5]),
             "C": ([-0.2, 0.8], [0.2, 1.5])}


@pytest.fixture(scope="module")
def glider():
    """A planar double integrator with damping, to visit A, then B, never C."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.vertcat(x[0] + 0.2 * x[1], 0.8 * x[1] + 0.3 * u)
    model = certq.Model(x, u, f, ([-2.0, -1.5], [2.0, 1.5]), ([-1.0], [1.0]), reward=0.0,
                        name="glider")
    abst = certq.abstract(model, (80, 60), input_values=[[-1.0], [-0.5], [0.0], [0.5], [1.0]])
    return model, product_game(abst, Automaton.sequence(["A", "B"], avoid=["C"]), REGIONS_2)


def test_true_runs_visit_the_targets_in_order_within_the_certified_steps(glider) -> None:
    """10^4 runs of the true map from certified cells, the controller reading the true
    states' labels: each visits A, then B, never C, within its cell's certified steps."""
    model, task = glider
    abst, aut = task.abstraction, task.automaton
    worst, _ = task.from_start(np.arange(abst.n_cells))
    certified = np.flatnonzero(np.isfinite(worst) & (worst > 0))
    assert certified.size > 0.2 * abst.n_cells
    assert np.array_equal(task.winning, np.isfinite(worst))
    rng = np.random.default_rng(5)
    cells = rng.choice(certified, 10_000)
    lo, hi = abst.grid.cell_bounds(cells)
    X = lo + rng.random(lo.shape) * (hi - lo)
    ctrl = task.controller()
    q = np.full(len(X), aut.initial)
    U, q = ctrl(X, q)
    for t in range(int(worst[cells].max()) + 1):
        done = aut.accepting[q]
        assert not np.any(q == aut.states.index("failed"))
        assert not np.any(~done & (t >= worst[cells])), "a run took longer than certified"
        if done.all():
            break
        assert np.all(abst.grid.cell_of(X[~done]) >= 0) and not np.isnan(U[~done]).any()
        X[~done] = model.step(X[~done], U[~done])
        U[~done], q[~done] = ctrl(X[~done], q[~done])
    assert aut.accepting[q].all()


def test_the_exported_task_controller_is_the_controller(glider, tmp_path) -> None:
    """On 10^5 (state, automaton state) pairs, cell edges and region faces among them, the
    casadi.Function gives the same input and automaton state as the controller."""
    _, task = glider
    abst = task.abstraction
    rng = np.random.default_rng(2)
    faces = [np.array([b[i][k] for boxes in task.regions.values() for b in boxes
                       for i in (0, 1)]) for k in range(2)]
    special = [np.concatenate([e, f, np.nextafter(f, -9), np.nextafter(f, 9)])
               for e, f in zip(abst.grid.edges, faces)]
    N = 100_000
    X = np.stack([np.where(rng.random(N) < 0.3, rng.choice(s, N), rng.uniform(-2.2, 2.2, N))
                  for s in special], axis=1)
    X[:50, 0] = np.nan
    q = rng.integers(0, len(task.automaton.states), N)
    U, q_next = task.controller()(X, q)
    fn = controller_function(task.controller(), "glider_task")
    got_u, got_q = (np.asarray(v) for v in fn.map(N)(X.T, q[None, :].astype(float)))
    assert np.array_equal(got_q.ravel(), q_next.astype(float))
    assert np.array_equal(got_u.ravel(), U.ravel(), equal_nan=True)
    assert not np.isnan(U).all() and np.isnan(U).any()
    assert (controller_c_code(task.controller(), tmp_path, "glider_task")).is_file()


def test_the_summary_states_what_the_games_certify(glider) -> None:
    _, task = glider
    worst, best = task.from_start(np.arange(task.abstraction.n_cells))
    text = " ".join(task.summary(start=([-0.1, -0.1], [0.1, 0.1])).split())
    won = np.isfinite(worst)
    assert f"({won.mean():.1%} of the cells)" in text
    assert f"at most {worst[won].max():.0f}." in text
    assert "In automaton state '2': accepting" in text
    cells = np.flatnonzero(task.abstraction.grid.cells_where(
        (np.array([-0.1, -0.1]), np.array([0.1, 0.1])), box_meets))
    w, b = task.from_start(cells)
    assert f"at most {w.max():.0f} transitions; no controller needs fewer than {b.min():.0f}" \
        in text
    patrol = recurrence(task.abstraction, Automaton.patrol(["A", "B"]), REGIONS_2)
    assert f"the next comes within {1 + patrol.low.max()} transitions" in patrol.summary()


def test_the_gym_policy_keeps_the_automaton_state_between_steps(glider) -> None:
    from certq.ui.gym import GymPolicy

    model, task = glider
    ctrl = task.controller()
    policy = GymPolicy(ctrl, action_of=lambda u: u, state_of=lambda obs, env: obs)
    worst, _ = task.from_start(np.arange(task.abstraction.n_cells))
    start = task.abstraction.grid.cell_bounds(int(np.argmax(np.where(np.isfinite(worst),
                                                                     worst, -1))))[0]
    for _ in range(2):  # a second episode starts from the initial automaton state again
        policy.reset()
        x, q = start.copy(), task.automaton.initial
        while True:
            u, q = ctrl(x, q)
            if task.automaton.accepting[q]:  # done: no input any more
                with pytest.raises(ValueError, match="a task done"):
                    policy(x)
                break
            assert np.array_equal(policy(x), u) and policy.memory == q
            x = model.step(x[None], u[None])[0]


def test_simulate_runs_a_task_controller_with_its_memory(glider) -> None:
    """certq.simulate reads each state into the automaton: a co-safe run stops when it
    accepts, within its certified steps; a patrol runs on, lapping; memory is recorded."""
    model, task = glider
    worst, _ = task.from_start(np.arange(task.abstraction.n_cells))
    cells = np.flatnonzero(np.isfinite(worst) & (worst > 0))[::50]
    lo, hi = task.abstraction.grid.cell_bounds(cells)
    X = (lo + hi) / 2
    runs = certq.simulate(model, task.controller(), X, steps=int(worst[cells].max()))
    assert runs.reached_goal.all() and np.all(runs.lengths <= worst[cells])
    last = runs.memory[runs.lengths, np.arange(len(X))]
    assert np.all(task.automaton.accepting[last])
    one = runs[0]
    assert one.memory.shape == (one.inputs.shape[0] + 1,) and one.reached_goal
    patrol = recurrence(task.abstraction, Automaton.patrol(["A", "B"]), REGIONS_2)
    won = np.flatnonzero(patrol.winning)[:20]
    lo, hi = patrol.abstraction.grid.cell_bounds(won)
    laps = certq.simulate(model, patrol.controller(), (lo + hi) / 2, steps=300)
    assert np.all(laps.lengths == 300) and not laps.reached_goal.any()
    assert np.all((laps.memory == patrol.automaton.states.index("lap")).sum(axis=0) >= 2)


@pytest.mark.parametrize("bad", [0.5, -1, 4, float("nan"), "a"])
def test_the_controller_refuses_an_automaton_state_that_is_not_an_id(glider, bad) -> None:
    _, task = glider
    with pytest.raises((ValueError, TypeError)):
        task.controller()(np.zeros(2), bad)
    u, q = task.controller()(np.zeros(2), 1.0)  # an integer-valued float is an id
    assert q == task.controller()(np.zeros(2), 1)[1]
