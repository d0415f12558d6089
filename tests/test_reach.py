"""Tests of certq.certificate.reach: hand-checked steps, a reference fixed point, and closed-loop runs of the
true models that must reach the goal within the certified number of steps."""

from __future__ import annotations

import importlib
import math

import casadi as ca
import numpy as np
import pytest

import certq
from certq.solution.controllers import policy
from certq.certificate.reach import reach_steps, region_cells, region_steps
from certq.solution.simulation import simulate
from certq.solvers import solve

GAMMA = 0.99
START = ([-0.6, 0.0], [-0.4, 0.0])  # gymnasium's start states
solve_module = importlib.import_module("certq.solvers.games")  # the games and their kernel


def _shift_model(shift: float, goal=([-1.0], [0.1]), avoid=()) -> certq.Model:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return certq.Model(x, u, x - shift + 0 * u, ([0], [1]), ([0], [0]), goal=goal, avoid=avoid)


def _one_input(abst) -> np.ndarray:
    return np.zeros(abst.n_cells, np.int64)


def test_hand_checked_steps_of_a_shift() -> None:
    """x' = x - 0.25 on [0, 1], 10 cells, goal x <= 0.1: cell k needs ceil(k / 2) steps."""
    abst = certq.abstract(_shift_model(0.25), (10,), input_values=[[0.0]])
    T = reach_steps(abst, _one_input(abst))
    np.testing.assert_array_equal(T, [0, 1, 1, 2, 2, 3, 3, 4, 4, 5])


def test_cycles_outside_and_avoid_are_not_certified() -> None:
    still = certq.abstract(_shift_model(0.0), (10,), input_values=[[0.0]])
    assert np.all(np.isinf(reach_steps(still, _one_input(still))[1:]))  # self-loops
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    away = certq.Model(x, u, x + 0.3 + 0 * u, ([0], [1]), ([0], [0]), goal=([-1.0], [0.1]))
    abst = certq.abstract(away, (10,), input_values=[[0.0]])
    T = reach_steps(abst, _one_input(abst))
    assert T[0] == 0 and np.all(np.isinf(T[1:]))  # leaving the box is never certified
    danger = certq.abstract(_shift_model(0.25, avoid=[([0.42], [0.48])]), (10,),
                            input_values=[[0.0]])
    T = reach_steps(danger, _one_input(danger))
    # Cell 4 meets the avoid box; cell 5 steps over it onto cells 2, 3; cells 6 and 7 may
    # step into it, and 8, 9 onto cells 5 to 7.
    inf = np.inf
    np.testing.assert_array_equal(T, [0, 1, 1, 2, inf, 3, inf, inf, inf, inf])


def _reference_steps(abst, pi: np.ndarray) -> np.ndarray:
    """T as the limit of T_{j+1}(s) = 1 + max T_j(successors), from inf: a different algorithm."""
    n = abst.n_cells
    pairs = np.arange(n) * abst.n_inputs + pi
    goal = abst.goal_inside & ~abst.avoid_meets
    T = np.where(goal, 0.0, np.inf)
    for _ in range(n + 1):
        ext = np.concatenate([np.where(abst.avoid_meets, np.inf, T), [np.inf, 0.0]])
        new = T.copy()
        for s in np.flatnonzero(~goal & ~abst.avoid_meets):
            succ = abst.indices[abst.indptr[pairs[s]]:abst.indptr[pairs[s] + 1]]
            new[s] = 1 + ext[succ].max() if succ.size else np.inf
        if np.array_equal(new, T):
            return T
        T = new
    raise AssertionError("no fixed point")


@pytest.mark.parametrize("path", ["native", "numpy"])
@pytest.mark.parametrize("name", ["mountain_car", "mountain_car_gym"])
def test_layering_matches_the_reference_fixed_point(name: str, path: str, monkeypatch) -> None:
    """Both paths of certq.solve's layering (compiled, numpy) against the reference."""
    if path == "numpy":
        monkeypatch.setenv("CERTQ_NATIVE", "0")
    elif solve_module.kernel() is None:
        pytest.skip("no C compiler: the numpy path is the only one")
    abst = certq.abstract(certq.load_model(name), (30, 30), input_values=[-1, 0, 1])
    sol = solve(abst, GAMMA)
    for kind in ("low", "high", "certified"):
        pi = policy(sol.q_low, sol.q_high, kind)
        np.testing.assert_array_equal(reach_steps(abst, pi), _reference_steps(abst, pi))


@pytest.fixture(scope="module", params=["mountain_car_gym", "mountain_car"])
def solved(request):
    model = certq.load_model(request.param)
    abst = certq.abstract(model, (400, 400), input_values=[-1, 0, 1])
    sol = solve(abst, GAMMA)
    return model, abst, sol, reach_steps(abst, policy(sol.q_low, sol.q_high, "low"))


def test_true_runs_reach_the_goal_within_the_certified_steps(solved) -> None:
    """Acceptance: 20,000 random states of certified cells, the true model, the low controller."""
    model, abst, sol, T = solved
    certified = np.flatnonzero(np.isfinite(T))
    assert certified.size > 0.5 * abst.n_cells
    rng = np.random.default_rng(1)
    cells = rng.choice(certified, 20_000)
    lo, hi = abst.cell_bounds(cells)
    X = lo + rng.random(lo.shape) * (hi - lo)
    X[:500] = lo[:500]  # corners and edges too
    X[500:1000] = hi[500:1000]
    # The bound is that of the partition cell holding the state, the cell the controller reads:
    # a state on an upper edge belongs to the neighbouring cell, which may not be certified.
    bound = T[abst.cell_of(X)]
    claimed = np.isfinite(bound)
    assert claimed.sum() >= 19_000
    runs = simulate(model, sol.controller("low"), X[claimed], steps=int(T[certified].max()) + 1)
    assert runs.reached_goal.all()
    assert not runs.left_box.any()
    late = runs.steps_to_goal > bound[claimed]
    assert not late.any(), (X[claimed][late][:5], runs.steps_to_goal[late][:5])
    assert (runs.steps_to_goal == bound[claimed]).any()  # the bound is attained: it is tight


def test_steps_agree_with_the_lower_table(solved) -> None:
    """Reward -1: v_low = -(1 - gamma^T) / (1 - gamma), so T <= log(1 + (1 - gamma) v_low) /
    log(gamma), with equality where the game's worst case is the longest path."""
    _, abst, sol, T = solved
    live = ~abst.terminal
    with np.errstate(divide="ignore"):
        from_value = np.log1p((1 - GAMMA) * sol.v_low) / math.log(GAMMA)
    assert np.all(T[live] <= from_value[live] + 1e-6)
    finite = live & np.isfinite(T)
    np.testing.assert_allclose(T[finite], from_value[finite], atol=1e-6)
    assert np.array_equal(np.isfinite(T[live]), np.isfinite(from_value[live]))


def test_start_set_is_certified(solved) -> None:
    """Gymnasium's start states (used for both cars) are certified within its time limit."""
    model, abst, sol, T = solved
    steps = region_steps(abst, T, *START)
    assert math.isfinite(steps) and steps < 200  # within gymnasium's time limit
    X = np.column_stack([np.linspace(-0.6, -0.4, 2001), np.zeros(2001)])
    runs = simulate(model, sol.controller("low"), X, steps=int(steps) + 1)
    assert runs.reached_goal.all() and runs.steps_to_goal.max() <= steps


def test_region_cells_are_the_cells_holding_its_points() -> None:
    abst = certq.abstract(certq.load_model("mountain_car_gym"), (10, 10),
                          input_values=[-1, 0, 1])
    ids = region_cells(abst, *START)
    idx = np.array(np.unravel_index(ids, (10, 10)))
    assert set(idx[1]) == {5}  # v = 0 is the lower edge of velocity row 5, which holds it
    assert set(idx[0]) == {3, 4}  # [-0.6, -0.4] meets [-0.66, -0.48) and [-0.48, -0.3)
    rng = np.random.default_rng(0)
    for lo, hi in [START, ([-0.66, -0.014], [-0.48, 0.014]), ([-1.2, -0.07], [0.6, 0.07]),
                   ([0.6, 0.07], [0.6, 0.07])]:
        lo, hi = np.array(lo), np.array(hi)
        X = np.concatenate([lo + rng.random((4000, 2)) * (hi - lo), [lo, hi],
                            [[lo[0], hi[1]], [hi[0], lo[1]]]])
        held = set(abst.cell_of(X).tolist())
        cells = set(region_cells(abst, lo, hi).tolist())
        assert held <= cells  # every state's cell is among them
        # Brute force: the half-open cell [c_lo, c_hi) (closed at the box's top) meets it.
        c_lo, c_hi = abst.cell_bounds(np.arange(abst.n_cells))
        meets = (c_lo <= hi) & ((lo < c_hi) | (c_hi == abst.grid.hi))
        assert cells == set(np.flatnonzero(meets.all(axis=1)).tolist())
    with pytest.raises(ValueError, match="does not meet"):
        region_cells(abst, [1.0, 0.0], [2.0, 0.0])
    with pytest.raises(ValueError, match="lo <= hi"):
        region_cells(abst, [0.0, 0.0], [-1.0, 0.0])


def test_bad_arguments() -> None:
    abst = certq.abstract(_shift_model(0.25), (10,), input_values=[[0.0]])
    with pytest.raises(ValueError, match="policy"):
        reach_steps(abst, np.zeros(3, np.int64))
    with pytest.raises(ValueError, match="policy"):
        reach_steps(abst, np.ones(10, np.int64))
    with pytest.raises(TypeError, match="Abstraction"):
        reach_steps("abst", np.zeros(10, np.int64))
    centre = certq.abstract(_shift_model(0.25), (10,), input_values=[[0.0]], enclosure="centre")
    with pytest.raises(ValueError, match="over-approximate"):
        reach_steps(centre, _one_input(centre))
