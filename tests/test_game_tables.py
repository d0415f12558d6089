"""The games' tables from their steps: ``game_tables`` of solve_kernel.c against its numpy twin,
bit for bit, and the residuals the games derive (games.game_residuals) against those of a sweep
(Backup.residuals), on bundled models with avoid boxes and on random relations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import casadi as ca
from test_safety import _random_relation

import certq
from certq.model.catalog import load_model
from certq.solution.bellman import Backup
from certq.abstraction import Reverse
from certq.solvers import games, solve, steps_value

THREE = [[-1.0], [0.0], [1.0]]


@pytest.fixture(scope="module")
def avoid_abst():
    """The gym car with avoid boxes inside and across the goal (cells of every kind)."""
    base = load_model("mountain_car_gym")
    model = certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                        reward=-1.0, goal=base.goal,
                        avoid=[([0.52, 0.003], [0.57, 0.02]), ([-0.9, -0.01], [-0.7, 0.02])],
                        name="mountain_car_gym_avoid")
    return certq.abstract(model, cells=[45, 40], input_values=THREE)


def _steps(abst, rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    """The pairs' steps of both games, or random steps (-1 included) when rng is given."""
    if rng is not None:
        return tuple(rng.integers(-1, 40, abst.n_pairs).astype(np.int32) for _ in range(2))
    rev = Reverse(abst.indptr, abst.indices, abst.n_cells, abst.n_inputs)
    return games.worst_case(abst, rev)[0], games._best_case(abst, rev)[0]


@pytest.mark.parametrize("random", [False, True])
def test_compiled_tables_are_numpys_bit_for_bit(avoid_abst, random, monkeypatch):
    if games.kernel() is None:
        pytest.skip("no C compiler (or CERTQ_NATIVE=0): the numpy path is the only one")
    abst = avoid_abst
    assert abst.goal_inside.any() and abst.avoid_meets.any()
    backup = Backup(abst, 0.95)
    low, high = _steps(abst, np.random.default_rng(3) if random else None)
    assert (low < 0).any() and (high >= 0).any()
    top = int(max(low.max(), high.max()))
    value = np.append(steps_value(np.arange(top + 1), -1.0, 0.95), backup.terminal.v_out)
    compiled = games.tables(backup, low, high, value)
    with monkeypatch.context() as m:
        m.setenv("CERTQ_NATIVE", "0")
        assert games.kernel() is None
        by_numpy = games.tables(backup, low, high, value)
    for got, want in zip(compiled, by_numpy):
        assert got.dtype == want.dtype and got.shape == want.shape
        assert got.tobytes() == want.tobytes()  # zeros' signs too
    q_low, q_high, v_low, v_high = compiled[:4]
    assert compiled.seen_low[1, -1] and compiled.seen_low[1, 1:-1].any()
    assert compiled.seen_high[1].any() and compiled.seen_high[2].any()
    assert np.array_equal(v_low, backup.values(q_low, q_high)[0])
    assert np.array_equal(v_high, backup.values(q_low, q_high)[1])
    assert games._residuals(backup, q_low, q_high, (v_low, v_high)) == \
        backup.residuals(q_low, q_high)


def _swept_residuals_are_reported(abst, gamma: float, monkeypatch) -> None:
    """The games' derived residuals equal one sweep's, on the compiled path and on numpy's."""
    paths = [False] + ([True] if games.kernel() is not None else [])
    for native in paths:
        with monkeypatch.context() as m:
            if not native:
                m.setenv("CERTQ_NATIVE", "0")
            sol = solve(abst, gamma)
            assert sol.solver == "game"
            got = (sol.residual_low, sol.residual_high)
            assert got == Backup(abst, gamma).residuals(sol.q_low, sol.q_high)
            assert 0 < min(got)


@pytest.mark.parametrize("gamma", [0.5, 0.99, 0.9999])
def test_the_games_report_a_sweeps_residuals(avoid_abst, gamma, monkeypatch):
    assert (avoid_abst.avoid_meets & ~avoid_abst.terminal).any()
    _swept_residuals_are_reported(avoid_abst, gamma, monkeypatch)


@pytest.fixture(scope="module")
def line_walk():
    """300 cells x 3 inputs with reward -1 (the default outside and avoid values: the games
    apply), to carry random relations."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = certq.Model(x, u, 0.5 * x + 0.1 * u, ([0], [1]), ([-1], [1]), reward=-1.0,
                        name="line_walk")
    return certq.abstract(model, (300,), input_values=THREE)


@pytest.mark.parametrize("seed", range(6))
def test_the_games_report_a_sweeps_residuals_on_random_relations(line_walk, seed, monkeypatch):
    """Random relations with goal and avoid cells, and cells that meet the goal without being
    terminal."""
    abst = _random_relation(line_walk, seed, goal=True)
    border = ~abst.terminal & (np.random.default_rng(100 + seed).random(abst.n_cells) < 0.05)
    abst = dataclasses.replace(abst, goal_meets=abst.goal_meets | border)
    for gamma in (0.3, 0.95):
        _swept_residuals_are_reported(abst, gamma, monkeypatch)


def test_a_value_table_that_does_not_decrease_falls_back_to_the_sweep(avoid_abst):
    """game_residuals reads w[t - 1] as a pair's extreme successor value only where the values
    decrease with the steps: else it sweeps."""
    backup = Backup(avoid_abst, 0.9)
    rev = Reverse(avoid_abst.indptr, avoid_abst.indices, avoid_abst.n_cells,
                  avoid_abst.n_inputs)
    low, high = games.worst_case(avoid_abst, rev)[0], games._best_case(avoid_abst, rev)[0]
    top = int(max(low.max(), high.max()))
    value = np.append(steps_value(np.arange(top + 1), -1.0, 0.9), backup.terminal.v_out)
    value[2], value[3] = value[3], value[2]
    solved = games.tables(backup, low, high, value)
    assert games.game_residuals(backup, -1.0, value, solved) == \
        backup.residuals(solved.q_low, solved.q_high)


def test_an_avoid_border_bounds_the_residual_where_every_other_pair_reaches_the_goal(
        line_walk, monkeypatch):
    """Every pair of a plain cell steps into the goal cell 0, so the only never-worth pairs
    are those of the avoid border cell 150, which lead OUTSIDE: the low residual is theirs,
    |never - (c + gamma never rounded down)|, an ulp of never, above the other pairs' terms."""
    n, k = line_walk.n_cells, line_walk.n_inputs
    goal, avoid = np.arange(n) == 0, np.arange(n) == 150
    succ = np.repeat(np.where(avoid, n, 0), k).astype(np.int32)
    succ[np.repeat(goal, k)] = -1
    abst = dataclasses.replace(
        line_walk, indptr=np.append(0, np.cumsum(succ >= 0)), indices=succ[succ >= 0],
        goal_inside=goal, goal_meets=goal.copy(), avoid_inside=np.zeros(n, bool),
        avoid_meets=avoid)
    _swept_residuals_are_reported(abst, 0.9, monkeypatch)
    sol = solve(abst, 0.9)
    never = sol.backup.terminal.v_out
    assert sol.q_low[150, 0] == never and (sol.q_low[1:150] == -1.0).all()
    assert sol.residual_low >= abs(never - np.nextafter(never, 0))


def test_no_term_at_all_still_rounds_0_up_as_the_sweep_does(monkeypatch):
    """One cell that meets the goal without lying in it: the best case's table has no term
    (its only live cell holds 0), and the derived residual is 0 rounded up, the sweep's (a
    red-team finding: it was 0.0, one subnormal below)."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = certq.Model(x, u, 0.5 * x + 0.1 * u, ([0], [1]), ([-1], [1]), reward=-1.0,
                        goal=([0.4], [0.6]), name="one_cell")
    abst = certq.abstract(model, (1,), input_values=THREE)
    assert abst.goal_meets[0] and not abst.goal_inside[0]
    _swept_residuals_are_reported(abst, 0.9, monkeypatch)
    assert solve(abst, 0.9).residual_high == np.nextafter(0.0, 1.0)
