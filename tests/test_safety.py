"""The safety objective: the two games against a brute-force greatest fixed point and against
value iteration's fixed point, the "safe" controller on closed-loop runs of the true map,
Solution.winning for both objectives, its files, the certificate's statements, and the errors."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

import certq
from certq.abstraction import Abstraction
from certq.certificate.reach import reach_steps
from certq.solution.controllers import policy
from certq.solvers import solve

FAIL = -1.0
THREE = [[-1.0], [0.0], [1.0]]


def _linear_model(disturbance: float = 0.0, **values: object) -> certq.Model:
    """A contracting 2-D linear system on [-1, 1]^2 with an avoid box; |w_i| <= disturbance."""
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("w", 2)
    A = ca.DM([[0.9, 0.25], [-0.2, 0.85]])
    f = ca.mtimes(A, x) + ca.vertcat(0.0, 0.2) * u + w
    return certq.Model(x, u, f, ([-1, -1], [1, 1]), ([-1], [1]), reward=0.0,
                       avoid=[([0.3, 0.2], [0.55, 0.5])], w=w,
                       disturbance_bounds=([-disturbance] * 2, [disturbance] * 2),
                       name="contracting", **values)


@pytest.fixture(scope="module")
def linear():
    """The disturbed system (|w| <= 0.02), its abstraction and its safety tables."""
    model = _linear_model(0.02, outside_value=FAIL, avoid_value=FAIL)
    abst = certq.abstract(model, cells=[80, 80], input_values=THREE)
    return model, abst, solve(abst, 0.5, objective="safety")


# ------------------------------------------------------------ random relations
def _random_relation(base: Abstraction, seed: int, goal: bool) -> Abstraction:
    """``base`` with a random relation: successors near the cell (cell +- 4, OUTSIDE past the
    ends), now and then a far one or OUTSIDE (or GOAL, with ``goal``); random avoid cells (and
    goal cells, with ``goal``), whose rows are empty as the build leaves terminal rows."""
    rng = np.random.default_rng(seed)
    n, k = base.n_cells, base.n_inputs
    avoid_meets = rng.random(n) < 0.04
    avoid_inside = avoid_meets & (rng.random(n) < 0.5)
    goal_inside = (rng.random(n) < 0.03) & ~avoid_meets if goal else np.zeros(n, bool)
    rows = []
    for p in range(n * k):
        c = p // k
        if avoid_inside[c] or goal_inside[c]:
            rows.append(np.zeros(0, np.int32))
            continue
        near = c + rng.integers(-4, 5, rng.integers(1, 4))
        near = np.where((near < 0) | (near >= n), n, near)
        extra = [rng.integers(0, n)] if rng.random() < 0.05 else []
        pseudo = [n + goal * rng.integers(0, 2)] if rng.random() < 0.03 else []
        rows.append(np.unique(np.concatenate([near, extra, pseudo])).astype(np.int32))
    indptr = np.zeros(n * k + 1, np.int64)
    np.cumsum([r.size for r in rows], out=indptr[1:])
    return dataclasses.replace(base, indptr=indptr, indices=np.concatenate(rows),
                               goal_inside=goal_inside, goal_meets=goal_inside.copy(),
                               avoid_inside=avoid_inside, avoid_meets=avoid_meets)


def _brute_force(abst: Abstraction) -> tuple[np.ndarray, ...]:
    """Both greatest fixed points by iterating the definitions to a standstill, pair by pair:
    (winning, the pairs whose successors are all winning, hopeful, the pairs with a hopeful
    successor or of a hopeful goal cell)."""
    n, k = abst.n_cells, abst.n_inputs
    succ = [abst.indices[abst.indptr[p]:abst.indptr[p + 1]] for p in range(n * k)]
    win = ~abst.avoid_meets & ~abst.goal_inside
    while True:
        safe = np.array([s.size > 0 and all(t < n and win[t] for t in s) for s in succ])
        safe &= np.repeat(win, k)
        new = win & safe.reshape(n, k).any(axis=1)
        if np.array_equal(new, win):
            break
        win = new
    hope = ~abst.avoid_inside
    at_goal = np.repeat(abst.goal_inside & ~abst.avoid_inside, k)
    while True:
        kept = np.array([any(t < n and hope[t] for t in s) for s in succ]) | at_goal
        kept &= np.repeat(hope, k)
        new = hope & kept.reshape(n, k).any(axis=1)
        if np.array_equal(new, hope):
            break
        hope = new
    return win, safe.reshape(n, k), hope, kept.reshape(n, k)


@pytest.fixture(scope="module")
def line_base() -> Abstraction:
    """An abstraction of 300 cells x 3 inputs to carry random relations (reward 0, no goal,
    failure worth FAIL)."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = certq.Model(x, u, 0.5 * x + 0.1 * u, ([0], [1]), ([-1], [1]), reward=0.0,
                        outside_value=FAIL, avoid_value=FAIL, name="line")
    return certq.abstract(model, (300,), input_values=THREE)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("goal", [False, True])
def test_games_are_the_brute_force_fixed_points(line_base, seed, goal):
    abst = _random_relation(line_base, seed, goal)
    win, safe, hope, kept = _brute_force(abst)
    sol = solve(abst, 0.9, objective="safety")
    assert 0 < win.sum() < abst.n_cells  # neither trivial
    assert np.array_equal(sol.winning, win)
    assert np.array_equal(sol.history["hopeful"], hope)
    assert np.array_equal(sol.q_low, np.where(safe, 0.0, FAIL))
    assert np.array_equal(sol.q_high, np.where(kept, 0.0, FAIL))
    assert sol.solver == "safety" and sol.objective == "safety"
    assert sol.residual_low == sol.residual_high == 0.0
    assert np.all(sol.sound_low <= sol.q_low) and np.all(sol.q_high <= sol.sound_high)


def _zero_set(q: np.ndarray) -> np.ndarray:
    """The pairs value iteration holds at 0: outward rounding leaves a few denormals below it,
    a failure t steps away is worth about gamma^t FAIL, far from them for t <= 1000."""
    return q > -1e-250


@pytest.mark.parametrize("seed", range(3))
def test_vi_fixed_point_has_the_same_safe_set(line_base, seed):
    """Reward 0 and a finite failure value: value iteration's tables are 0 exactly where the
    safety tables are (tol 1e-300: it cannot stop before the longest failure shows)."""
    abst = _random_relation(line_base, seed, goal=False)
    vi = solve(abst, 0.5, solver="vi", tol=1e-300)
    sol = solve(abst, 0.5, objective="safety")
    assert np.array_equal(_zero_set(vi.q_low), sol.q_low == 0)
    assert np.array_equal(_zero_set(vi.q_high), sol.q_high == 0)


def test_vi_fixed_point_on_a_built_abstraction(linear):
    _, abst, sol = linear
    vi = solve(abst, 0.5, solver="vi", tol=1e-300)
    assert 0 < sol.winning.sum() < abst.n_cells
    assert np.array_equal(_zero_set(vi.q_low), sol.q_low == 0)
    assert np.array_equal(_zero_set(vi.q_high), sol.q_high == 0)
    assert np.array_equal(_zero_set(vi.v_low), sol.winning)
    # Theorem 3's order between the tables.
    assert np.all(sol.q_low <= sol.q_high) and np.all(sol.winning <= sol.history["hopeful"])


# ----------------------------------------------------- closed loops, true map
def _runs_stay_winning(model, abst, sol, n_runs: int, steps: int, seed: int) -> None:
    """Sampled runs from the winning cells under the "safe" controller, disturbances drawn
    from the box's corners and interior, all stay in winning cells at every step."""
    rng = np.random.default_rng(seed)
    winning, ctrl = sol.winning, sol.controller("safe")
    cells = rng.choice(np.flatnonzero(winning), n_runs)
    lo, hi = abst.cell_bounds(cells)
    X = lo + rng.random(lo.shape) * (hi - lo)
    w_lo, w_hi = model.disturbance_bounds
    for _ in range(steps):
        corner = rng.random((n_runs, model.p)) < 0.5
        W = np.where(rng.random((n_runs, 1)) < 0.5, np.where(corner, w_lo, w_hi),
                     w_lo + rng.random((n_runs, model.p)) * (w_hi - w_lo))
        X = model.step(X, ctrl(X), W)
        here = abst.cell_of(X)
        assert np.all(here >= 0), "a run left the state box"
        assert np.all(winning[here]), "a run left the winning set"
        assert not model.in_avoid(X).any()


def test_safe_controller_keeps_true_runs_winning(linear):
    model, abst, sol = linear
    _runs_stay_winning(model, abst, sol, 10_000, 200, seed=1)


@pytest.mark.slow
def test_safe_controller_keeps_many_long_true_runs_winning(linear):
    model, abst, sol = linear
    _runs_stay_winning(model, abst, sol, 100_000, 1_000, seed=2)


def test_cells_beyond_hope_fail_on_the_true_map(linear):
    """q_high = F claims no controller keeps the state safe: from sampled points of the cells
    that are not hopeful, every input sequence of ``iterations + 1`` steps (the rounds bound
    the steps to a forced failure), under random disturbances, leaves the box or enters an
    avoid box."""
    model, abst, sol = linear
    rng = np.random.default_rng(3)
    hopeless = np.flatnonzero(~sol.history["hopeful"])
    assert hopeless.size and sol.iterations >= 1
    lo, hi = abst.cell_bounds(rng.choice(hopeless, 300))
    X = lo + rng.random(lo.shape) * (hi - lo)
    steps = sol.iterations + 1
    inputs = abst.inputs.centres
    sequences = np.stack(np.meshgrid(*[np.arange(len(inputs))] * steps, indexing="ij"),
                         -1).reshape(-1, steps)
    X = np.repeat(X, len(sequences), axis=0)
    sequences = np.tile(sequences, (len(X) // len(sequences), 1))
    failed = ~model.in_domain(X) | model.in_avoid(X)
    w_lo, w_hi = model.disturbance_bounds
    for t in range(steps):
        W = w_lo + rng.random((len(X), model.p)) * (w_hi - w_lo)
        X = model.step(X, inputs[sequences[:, t]], W)
        failed |= ~model.in_domain(X) | model.in_avoid(X)
    assert failed.all()


def test_safe_policy_is_the_first_input_of_a_safe_pair(linear):
    _, abst, sol = linear
    pi = policy(sol.q_low, sol.q_high, "safe")
    safe = sol.q_low == 0
    rows = np.flatnonzero(sol.winning)
    assert np.all(safe[rows, pi[rows]])
    assert np.all(~safe[rows[:, None], np.arange(abst.n_inputs)] |
                  (np.arange(abst.n_inputs) >= pi[rows][:, None]))
    assert np.array_equal(pi[~sol.winning], np.argmax(sol.q_low[~sol.winning], axis=1))


# -------------------------------------------------------------- winning, files
def _car(reward: object = -1.0) -> Abstraction:
    from certq.model.catalog import load_model
    base = load_model("mountain_car")
    model = certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                        reward=reward, goal=base.goal, name="car")
    return certq.abstract(model, cells=[30, 30], input_values=THREE)


@pytest.mark.parametrize("solver", ["game", "vi"])
def test_reach_winning_is_where_the_reach_steps_are_finite(solver):
    abst = _car()
    sol = solve(abst, 0.95, solver=solver, tol=1e-6)
    steps = reach_steps(abst, policy(sol.q_low, sol.q_high, "low"))
    assert sol.objective == "reach" and 0 < sol.winning.sum() < abst.n_cells
    assert np.array_equal(sol.winning, np.isfinite(steps))
    assert np.array_equal(solve(abst, 0.95, objective="reach", solver=solver, tol=1e-6).winning,
                          sol.winning)


def test_files_keep_winning(linear, tmp_path):
    _, abst, sol = linear
    sol.save(tmp_path / "safety.npz")
    back = certq.Solution.load(tmp_path / "safety.npz", abst)
    assert back.objective == "safety" and back.winning.dtype == bool
    assert np.array_equal(back.winning, sol.winning)
    assert np.array_equal(back.controller("safe").policy, sol.controller("safe").policy)
    car = _car()
    vi = solve(car, 0.95, solver="vi", tol=1e-6)
    vi.save(tmp_path / "vi.npz")
    assert np.array_equal(certq.Solution.load(tmp_path / "vi.npz", car).winning, vi.winning)


def test_old_files_stay_loadable(tmp_path):
    """A value-iteration file without ``winning`` (as certq wrote before) loads; its winning
    cells are refused by name, a game's come from its steps."""
    car = _car()
    vi = solve(car, 0.95, solver="vi", tol=1e-6)
    del vi.history["winning"]
    vi.save(tmp_path / "old.npz")
    old = certq.Solution.load(tmp_path / "old.npz", car)
    assert np.array_equal(old.q_low, vi.q_low)
    with pytest.raises(ValueError, match="no winning cells: solver 'vi' did not record it"):
        old.winning
    game = solve(car, 0.95, solver="game")
    assert "winning" not in game.history
    assert np.array_equal(game.winning, game.history["steps_low"] >= 0)


# ---------------------------------------------------------------- certificates
def test_certificate_states_safety_not_reach(linear):
    model, abst, sol = linear
    cert = certq.certify(model, cells=[80, 80], input_values=THREE, objective="safety",
                         start=([-0.1, -0.1], [0.1, 0.1]))
    assert np.array_equal(cert.solution.winning, sol.winning)
    assert cert.reach_steps is None
    assert cert.winning_share == pytest.approx(sol.winning.mean())
    text = " ".join(cert.conditions)
    assert f"every state of the {int(sol.winning.sum()):,} winning cells" in text
    assert "whatever the disturbances do" in text and "kept safe forever" in text
    assert "Reach" not in text and "steps to the goal" not in text
    assert any("a-priori bound does not apply: the objective is safety" in n
               for n in cert.notes)


def test_reach_certificate_is_unchanged_by_default():
    from certq.model.catalog import load_model
    model = load_model("mountain_car")
    a = certq.certify(model, cells=[20, 20], input_values=THREE)
    b = certq.certify(model, cells=[20, 20], input_values=THREE, objective="reach")
    assert a.conditions == b.conditions and a.notes == b.notes
    assert any(t.startswith("Reach") for t in a.conditions + a.notes)
    assert np.array_equal(a.solution.q_low, b.solution.q_low)


# ---------------------------------------------------------------------- errors
def test_bad_objectives(linear):
    model, abst, sol = linear
    with pytest.raises(ValueError, match="objective must be one of reach, safety, got 'live'"):
        solve(abst, 0.5, objective="live")
    with pytest.raises(ValueError, match="objective='reach' needs a goal"):
        solve(abst, 0.5, objective="reach")
    with pytest.raises(ValueError, match="objective='safety' is solved by its game"):
        solve(abst, 0.5, objective="safety", solver="vi")
    with pytest.raises(ValueError, match="objective='safety' is solved by its game"):
        solve(abst, 0.5, objective="safety", iterations=3)
    with pytest.raises(ValueError, match="objective must be one of reach, safety"):
        certq.certify(model, cells=[4, 4], objective="live")
    with pytest.raises(ValueError, match="objective='reach' needs a goal"):
        certq.certify(model, cells=[4, 4], objective="reach")
    with pytest.raises(ValueError, match="needs solver='vi' and no horizon"):
        certq.certify(model, cells=[4, 4], objective="safety", solver="q-learning")
    with pytest.raises(ValueError, match="needs solver='vi' and no horizon"):
        certq.certify(model, cells=[4, 4], objective="safety", horizon=3)
    positive = certq.abstract(_linear_model(outside_value=0.0), cells=[4, 4], input_values=THREE)
    with pytest.raises(ValueError, match="needs a negative outside_value"):
        solve(positive, 0.5, objective="safety")
    with pytest.raises(ValueError, match="no winning cells: the model has no goal"):
        solve(abst, 0.5).winning
    with pytest.raises(ValueError, match="'safe' controller needs the tables of objective"):
        solve(_car(), 0.9).controller("safe")


def test_default_failure_value_is_minus_infinity():
    abst = certq.abstract(_linear_model(), cells=[20, 20], input_values=THREE)
    sol = solve(abst, 0.9, objective="safety")
    assert set(np.unique(sol.q_low)) <= {0.0, -np.inf} and sol.winning.any()
