"""The games' tables from their steps: ``game_tables`` of solve_kernel.c against its numpy twin,
bit for bit, and the residuals the games report against Backup.residuals."""

from __future__ import annotations

import numpy as np
import pytest

import certq
from certq.model.catalog import load_model
from certq.solution.bellman import Backup
from certq.solvers import Reverse, games, solve, steps_value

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
        assert np.array_equal(got.view(np.int64), want.view(np.int64))  # zeros' signs too
    q_low, q_high, v_low, v_high = compiled
    assert np.array_equal(v_low, backup.values(q_low, q_high)[0])
    assert np.array_equal(v_high, backup.values(q_low, q_high)[1])
    assert games._residuals(backup, q_low, q_high, (v_low, v_high)) == \
        backup.residuals(q_low, q_high)


def test_the_games_report_backups_residuals(avoid_abst):
    sol = solve(avoid_abst, 0.99)
    assert sol.solver == "game"
    backup = Backup(avoid_abst, 0.99)
    assert (sol.residual_low, sol.residual_high) == backup.residuals(sol.q_low, sol.q_high)
