"""solve_kernel.c's Bellman sweep, targets and strategy evaluation against their numpy twins,
bit for bit (Backup.step, Backup.targets, bellman._greedy, strategy.evaluate)."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

import certq
from certq import native
from certq.model.catalog import load_model
from certq.solution import Backup
from certq.solvers.strategy import evaluate

pytestmark = pytest.mark.skipif(native.compiler() is None, reason="no C compiler")

THREE = [[-1.0], [0.0], [1.0]]


def _bits(a: np.ndarray) -> np.ndarray:
    """The bit patterns of a float array, NaNs made one pattern (their payloads may differ)."""
    a = np.where(np.isnan(a), np.nan, np.asarray(a, float))
    return a.view(np.int64)


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind == "f":
        return a.shape == b.shape and np.array_equal(_bits(a), _bits(b))
    return np.array_equal(a, b)


@pytest.fixture(scope="module")
def vdp() -> certq.Abstraction:
    return certq.abstract(load_model("van_der_pol"), cells=[14, 12], input_values=THREE)


def _edited(abst: certq.Abstraction, seed: int) -> certq.Abstraction:
    """Rewards with infinities (undefined somewhere), avoid cells, goal cells that only meet
    the goal, and a few live pairs without successors: every branch of the backup."""
    rng = np.random.default_rng(seed)
    g_low, g_high = abst.g_low.copy(), abst.g_high.copy()
    g_low[rng.random(g_low.shape) < 0.05] = -np.inf
    g_high[rng.random(g_high.shape) < 0.05] = np.inf
    avoid = rng.random(abst.n_cells) < 0.05
    counts = np.diff(abst.indptr)
    counts[rng.random(counts.size) < 0.02] = 0  # drop the rows of a few pairs
    keep = np.repeat(counts > 0, np.diff(abst.indptr))
    indptr = np.zeros_like(abst.indptr)
    np.cumsum(np.where(counts > 0, np.diff(abst.indptr), 0), out=indptr[1:])
    return dataclasses.replace(abst, g_low=g_low, g_high=g_high, indptr=indptr,
                               indices=abst.indices[keep], avoid_meets=abst.avoid_meets | avoid,
                               goal_meets=abst.goal_meets | (rng.random(abst.n_cells) < 0.03))


def _values(backup: Backup, rng: np.random.Generator, special: bool):
    """Successor values and tables near the first iterates, with -inf, +inf and NaN entries
    where ``special``."""
    q = backup.initial(-3.0)
    for _ in range(2):
        q = backup.sweep(*q)
    q = tuple(t + rng.normal(size=t.shape) for t in q)
    if special:
        for t in q:
            t[rng.random(t.shape) < 0.03] = -np.inf
            t[rng.random(t.shape) < 0.01] = np.inf
            t[rng.random(t.shape) < 0.01] = np.nan
    return backup.values(*q), q


@pytest.mark.parametrize("seed, special, wide", [(0, False, True), (1, True, True),
                                                 (2, True, False)])
def test_compiled_sweep_is_the_numpy_sweep(vdp, seed, special, wide):
    """Every output of Backup.step (tables, change, values, greedy strategies) in every
    combination, and Backup.targets, compiled and in numpy; int64 and int32 row pointers."""
    abst = _edited(vdp, seed)
    if not wide:
        abst = dataclasses.replace(abst, indptr=abst.indptr.astype(np.int32))
    backup = Backup(abst, 0.95)
    rng = np.random.default_rng(seed)
    (v_low, v_high), (q_low, q_high) = _values(backup, rng, special)
    pairs = rng.integers(0, abst.n_pairs, 200)
    for tables, change, values, greedy in itertools.product((False, True), repeat=4):
        given = (q_low, q_high) if change else ()
        options = {"tables": tables, "values": values, "greedy": greedy}
        fast = backup.step(v_low, v_high, *given, **options)
        with native.disabled():
            slow = backup.step(v_low, v_high, *given, **options)
        for name in ("q_low", "q_high", "v_low", "v_high"):
            assert _same(getattr(fast, name), getattr(slow, name)), (name, options)
        assert (fast.change is None) == (slow.change is None) == (not change)
        if change:
            assert np.array_equal(fast.change, slow.change, equal_nan=True)
        assert (fast.strategy is None) == (slow.strategy is None) == (not greedy)
        if greedy:
            assert all(_same(a, b) for a, b in zip(fast.strategy, slow.strategy))
    fast = backup.targets(pairs, v_low, v_high)
    with native.disabled():
        slow = backup.targets(pairs, v_low, v_high)
    assert _same(fast[0], slow[0]) and _same(fast[1], slow[1])


def test_sweep_writes_into_the_buffers_given(vdp):
    backup = Backup(vdp, 0.9)
    q = backup.initial(0.0)
    out = (np.full_like(q[0], 7.0), np.full_like(q[1], 7.0))
    done = backup.step(*backup.values(*q), out=out)
    assert done.q_low is out[0] and done.q_high is out[1]
    np.testing.assert_array_equal(out[0], backup.sweep(*q)[0])


def test_greedy_strategy_is_what_it_says(vdp):
    """For each cell: the first input of greatest backed-up value and the first successor of
    least (greatest) value, or the terminal value with no successor."""
    backup = Backup(_edited(vdp, 3), 0.9)
    v, _ = _values(backup, np.random.default_rng(3), False)
    done = backup.step(*v, values=True, greedy=True)
    abst, n = backup.abstraction, backup.abstraction.n_cells
    for table, value, nxt, v_side, g, pick in (
            (done.q_low, done.strategy.value_low, done.strategy.next_low, v[0],
             backup._g_low, np.argmin),
            (done.q_high, done.strategy.value_high, done.strategy.next_high, v[1],
             backup._g_high, np.argmax)):
        assert (nxt[n:] == -1).all()
        for s in range(n):
            a = int(np.argmax(table[s]))
            p = s * abst.n_inputs + a
            succ = abst.indices[abst.indptr[p]:abst.indptr[p + 1]]
            if nxt[s] < 0:
                assert value[s] == table[s, a]
            else:
                assert nxt[s] == succ[pick(v_side[succ])] and value[s] == g[p]


def _functional_graph(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Values and successors of n nodes: sinks, chains into them and cycles."""
    value = rng.normal(size=n) * 3
    nxt = rng.integers(0, n, n).astype(np.int32)
    nxt[rng.random(n) < 0.1] = -1
    cycle = rng.permutation(n)[: n // 4]
    nxt[cycle] = np.roll(cycle, 1)
    return value, nxt


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.999])
def test_evaluate_is_the_strategy_value(gamma):
    """Pointer doubling against the linear system v = value + gamma P v, compiled and numpy
    bit for bit."""
    rng = np.random.default_rng(int(gamma * 1000))
    value, nxt = _functional_graph(rng, 400)
    fast = evaluate(value, nxt, gamma)
    with native.disabled():
        slow = evaluate(value, nxt, gamma)
    assert _same(fast, slow)
    P = np.zeros((400, 400))
    P[np.flatnonzero(nxt >= 0), nxt[nxt >= 0]] = gamma
    exact = np.linalg.solve(np.eye(400) - P, value)
    np.testing.assert_allclose(fast, exact, rtol=1e-10, atol=1e-10 / (1 - gamma))


def test_evaluate_keeps_infinities_and_sinks():
    value = np.array([-np.inf, 1.0, 2.0, np.inf, 5.0])
    nxt = np.array([-1, 0, 1, -1, 3], np.int32)
    for off in (False, True):
        with native.disabled(off):
            out = evaluate(value, nxt, 0.5)
        assert out.tolist() == [-np.inf, -np.inf, -np.inf, np.inf, np.inf]
    assert nxt.tolist() == [-1, 0, 1, -1, 3]  # the inputs are left as they were


@pytest.mark.parametrize("sides", [(True, False), (False, True)])
def test_one_table_alone(vdp, sides):
    """``sides``: the compiled sweep backs up one table alone, as both backed up together
    give it (and as numpy does); the other's fields are None and its changes 0."""
    backup = Backup(_edited(vdp, 4), 0.95)
    (v_low, v_high), q = _values(backup, np.random.default_rng(4), False)
    options = {"values": True, "greedy": True}
    both = backup.step(v_low, v_high, *q, **options)
    alone = backup.step(v_low, v_high, *q, sides=sides, **options)
    with native.disabled():
        slow = backup.step(v_low, v_high, *q, sides=sides, **options)
    t = sides.index(True)
    for a, b, c in zip(alone, slow, both):
        if isinstance(a, tuple) and not hasattr(a, "_fields"):  # change, moved
            assert a[t] == b[t] == c[t] and a[1 - t] == b[1 - t] == 0.0
    for name in ("q_low", "q_high", "v_low", "v_high"):
        on = name.endswith("low") == sides[0]
        a, b, c = (getattr(x, name) for x in (alone, slow, both))
        assert (_same(a, c) and _same(b, c)) if on else (a is None and b is None)
    for i in range(4):
        on = (i < 2) == sides[0]
        a, b, c = alone.strategy[i], slow.strategy[i], both.strategy[i]
        assert (_same(a, c) and _same(b, c)) if on else (a is None and b is None)
