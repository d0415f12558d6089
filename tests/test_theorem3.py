"""Acceptance: Theorem 3 against the true system, by exhaustive lookahead over input sequences.

With a finite input set U, the exact k-step value of the true model is
``q^(k)(xi, v) = g(xi, v) + gamma max_v' q^(k-1)(f(xi, v), v')`` from ``q^(0) = init``, with
the terminal values of docs/abstraction.md wherever a state is terminal. The models: both
mountain cars (the paper's reaches its goal beyond the box and can leave it), Van der Pol
(non-constant reward, a goal box), and the paper's car with avoid boxes. For a batch of states
the whole tree of |U|^k input sequences is expanded as arrays, ``Model.step`` is applied level
by level, and the values are backed up from the leaves. Every k-th iterate of every sound
method must then satisfy ``q_low^(k)(s, a) <= q^(k)(xi, v) <= q_high^(k)(s, a)`` for the cell
``s`` that ``xi`` was drawn in (inside, on an edge or on a corner of the closed cell).

The fixed points are checked through the contraction: ``|q^(k) - q*| <= gamma^k sup |q^(0) -
q*|`` and ``q*`` lies in ``[L, H]``, L and H the least and greatest of ``min g / (1 - gamma)``,
``max g / (1 - gamma)`` and the terminal values, so with gamma = 0.5 and k = 6
``sound_low - slack <= q^(6) <= sound_high + slack`` with ``slack = 0.5^6 max(|init - L|,
|init - H|)``.
"""

from __future__ import annotations

import numpy as np
import pytest

import certq
from certq.model.catalog import load_model
from certq.solvers import solve

VALUES = np.array([[-1.0], [0.0], [1.0]])
DEPTH = 6
STATES = 3400  # x 3 inputs: over 10^4 sampled pairs (xi, v) per model
CASES = {  # model name: cells of the coarse grid
    "mountain_car_gym": [18, 14],
    "mountain_car": [18, 14],
    "van_der_pol": [16, 12],
    "mountain_car_avoid": [18, 14],
}


def _model(name: str) -> certq.Model:
    """A bundled model, or the paper's car with avoid boxes (one across the goal's edge)."""
    if name != "mountain_car_avoid":
        return load_model(name)
    base = load_model("mountain_car")
    return certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                       goal=base.goal, name=name,
                       avoid=[([-0.93, -0.011], [-0.71, 0.023]), ([0.5, 0.02], [0.8, 0.05])])


def _sample(abst: certq.Abstraction, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Cells drawn uniformly and a point of each closed cell: per coordinate the lower edge,
    the upper edge (a quarter each) or a uniform value, so interiors, edges and corners."""
    cells = rng.integers(0, abst.n_cells, STATES)
    lo, hi = abst.cell_bounds(cells)
    mode = rng.random(lo.shape)
    X = np.where(mode < 0.25, lo, np.where(mode < 0.5, hi, rng.uniform(lo, hi)))
    return cells, X


class Lookahead:
    """The tree of all input sequences of length DEPTH from a batch of states."""

    def __init__(self, model: certq.Model, X: np.ndarray) -> None:
        self.model = model
        self.levels = [X]  # level d: (N |U|^d, n) states
        self.rewards = []  # level d: (N |U|^d, |U|) rewards of each input
        k = len(VALUES)
        for _ in range(DEPTH):
            Xd = np.repeat(self.levels[-1], k, axis=0)
            U = np.tile(VALUES, (len(self.levels[-1]), 1))
            self.rewards.append(model.reward_at(Xd, U).reshape(-1, k))
            self.levels.append(model.step(Xd, U))

    def terminal(self, X: np.ndarray, v_out: float, v_avoid: float) -> np.ndarray:
        """The terminal value of each state, in the order of docs/abstraction.md; NaN if none."""
        m = self.model
        lo, hi = m.state_bounds
        in_box = np.all((X >= lo) & (X <= hi), axis=1)  # NaN compares False: outside
        avoid = np.zeros(len(X), bool)
        for a_lo, a_hi in m.avoid:
            avoid |= in_box & np.all((X >= a_lo) & (X <= a_hi), axis=1)
        goal = ~avoid & (np.all((X >= m.goal[0]) & (X <= m.goal[1]), axis=1)
                         if m.goal is not None else False)
        out = ~avoid & ~goal & ~in_box
        return np.where(avoid, v_avoid, np.where(goal, 0.0, np.where(out, v_out, np.nan)))

    def q(self, k: int, gamma: float, init: float, v_out: float, v_avoid: float) -> np.ndarray:
        """q^(k)(xi, v) for every state of level 0 and every input, (N, |U|)."""
        n_in = len(VALUES)
        term = self.terminal(self.levels[k], v_out, v_avoid)
        q = np.where(np.isnan(term), init, term)[:, None].repeat(n_in, axis=1)  # q^(0)
        for d in range(k - 1, -1, -1):
            value = np.where(np.isnan(term), q.max(axis=1), term)  # at level d + 1
            term = self.terminal(self.levels[d], v_out, v_avoid)
            q = np.where(np.isnan(term)[:, None],
                         self.rewards[d] + gamma * value.reshape(-1, n_in), term[:, None])
        return q


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    model = _model(request.param)
    rng = np.random.default_rng(3)
    absts = {m: certq.abstract(model, cells=CASES[request.param], input_values=VALUES, enclosure=m)
             for m in certq.METHODS}
    cells, X = _sample(absts["jacobian"], rng)
    return model, absts, cells, Lookahead(model, X)


@pytest.mark.parametrize("gamma, init", [(0.9, 0.0), (0.7, -1.3)])
def test_every_iterate_sandwiches_the_true_k_step_value(case, gamma, init):
    model, absts, cells, tree = case
    # The terminal values are the same for every method: the lowest reward bound decides
    # the default, and each method bounds the same reward over the same cells.
    terms = {(sol.backup.terminal.v_out, sol.backup.terminal.v_avoid)
             for sol in (solve(a, gamma, iterations=0) for a in absts.values())}
    assert len(terms) == 1
    v_out, v_avoid = terms.pop()
    for k in range(DEPTH + 1):
        exact = tree.q(k, gamma, init, v_out, v_avoid)
        assert exact.size >= 10_000 and np.all(np.isfinite(exact))
        for method, abst in absts.items():
            sol = solve(abst, gamma, iterations=k, init=init)
            low, high = sol.q_low[cells], sol.q_high[cells]
            below, above = np.sum(low > exact), np.sum(exact > high)
            assert below == 0 and above == 0, (
                f"{model.name} {method} k={k}: {below} pairs under q_low, {above} over q_high")


def test_fixed_points_sandwich_the_true_value(case):
    gamma, init = 0.5, 0.0
    model, absts, cells, tree = case
    for method, abst in absts.items():
        sol = solve(abst, gamma)
        term = sol.backup.terminal
        exact = tree.q(DEPTH, gamma, init, term.v_out, term.v_avoid)
        live = ~abst.terminal
        ends = [term.v_out] + ([term.v_avoid] if model.avoid else []) + \
            ([0.0] if model.goal is not None else [])
        lowest = min(abst.g_low[live].min() / (1 - gamma), *ends)
        highest = max(abst.g_high[live].max() / (1 - gamma), *ends)
        slack = gamma ** DEPTH * max(init - lowest, highest - init) * (1 + 1e-12)
        assert slack < 0.5 * (highest - lowest)
        low, high = sol.sound_low[cells], sol.sound_high[cells]
        assert np.all(low - slack <= exact), f"{model.name} {method}: under sound_low"
        assert np.all(exact <= high + slack), f"{model.name} {method}: over sound_high"
        # The bound is not vacuous: the tables are informative somewhere.
        assert np.median(high - low) < highest - lowest
