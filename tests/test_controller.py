"""Refinement (Solution.controller), the closed-loop simulator, and Solution.save / load."""

from __future__ import annotations

import dataclasses
import zipfile

import numpy as np
import pytest

import certq
from certq.model.catalog import load_model
from certq.solution.controllers import CERTIFIED_TOLERANCE, KINDS, Controller
from certq.solution.simulation import BatchTrajectory, Trajectory, simulate
from certq.solution.tables import Solution
from certq.solvers import solve

THREE = [[-1.0], [0.0], [1.0]]


@pytest.fixture(scope="module")
def model():
    return load_model("mountain_car_gym")


@pytest.fixture(scope="module")
def abst(model):
    return certq.abstract(model, cells=[60, 60], input_values=THREE)


@pytest.fixture(scope="module")
def sol(abst):
    return solve(abst, 0.95)


@pytest.fixture(scope="module")
def reaching(model):
    """Fine enough for the refined controller to reach the goal from the gym's starts."""
    return solve(certq.abstract(model, cells=[300, 300], input_values=THREE), 0.99)


def _with_tables(abst: certq.Abstraction, q_low: np.ndarray, q_high: np.ndarray) -> Solution:
    return Solution(abst, 0.9, q_low, q_high, "vi", 0, 0.0, 0.0)


# ----------------------------------------------------------------------------- refinement
def test_kinds_pick_the_argmax(sol):
    assert KINDS == ("low", "high", "certified", "safe")
    np.testing.assert_array_equal(sol.controller("low").policy, sol.q_low.argmax(axis=1))
    np.testing.assert_array_equal(sol.controller("high").policy, sol.q_high.argmax(axis=1))
    assert sol.controller().kind == "low"  # the controller the reach certificate speaks of
    cert = sol.controller("certified")
    assert cert.kind == "certified" and cert.abstraction is sol.abstraction
    chosen = sol.q_low[np.arange(sol.abstraction.n_cells), cert.policy]
    assert np.all(chosen >= sol.v_low - CERTIFIED_TOLERANCE * np.maximum(1, np.abs(sol.v_low)))
    # It differs from "low" exactly where the lower table ties and the upper one breaks it.
    differs = cert.policy != sol.controller("low").policy
    assert differs.any()
    rows = np.flatnonzero(differs)
    assert np.all(sol.q_high[rows, cert.policy[rows]] >
                  sol.q_high[rows, sol.controller("low").policy[rows]])


def test_certified_tie_rule(abst):
    q_low = np.full((abst.n_cells, 3), -5.0)
    q_high = np.zeros((abst.n_cells, 3))
    q_low[0], q_high[0] = [-1.0, -1.0 - 1e-12, -2.0], [0.0, 5.0, 10.0]  # near-tie, then q_high
    q_low[1], q_high[1] = [-1.0, -1.0, -1.0], [3.0, 3.0, 1.0]  # full tie: lowest id
    q_low[2], q_high[2] = [-1.0, -1.0 - 2e-9, -3.0], [0.0, 9.0, 9.0]  # beyond the tolerance
    q_low[3], q_high[3] = [-1e6, -1e6 - 1e-4, -1e6 - 1e-2], [0.0, 1.0, 2.0]  # relative to |best|
    q_low[4], q_high[4] = [-np.inf] * 3, [-np.inf] * 3
    q_low[5], q_high[5] = [-np.inf, -7.0, -7.0], [0.0, -np.inf, -np.inf]
    ctrl = _with_tables(abst, q_low, q_high).controller("certified")
    np.testing.assert_array_equal(ctrl.policy[:6], [1, 0, 0, 1, 0, 1])
    assert np.all(ctrl.policy[6:] == 0)
    np.testing.assert_array_equal(_with_tables(abst, q_low, q_high).controller("low").policy[:6],
                                  [0, 0, 0, 0, 0, 1])


def test_controller_shapes_and_outside(sol, abst):
    ctrl = sol.controller("low")
    cells = np.arange(0, abst.n_cells, 7)
    lo, hi = abst.cell_bounds(cells)
    X = (lo + hi) / 2
    U = ctrl(X)
    assert U.shape == (len(X), 1)
    np.testing.assert_array_equal(U[:, 0], abst.inputs.centres[ctrl.policy[cells], 0])
    np.testing.assert_array_equal(ctrl(X[3]), U[3])
    assert ctrl(X[3]).shape == (1,)
    bad = np.array([[0.0, 0.2], [-1.3, 0.0], [np.nan, 0.0], [0.0, 0.0]])
    out = ctrl(bad)
    assert np.all(np.isnan(out[:3])) and np.isfinite(out[3, 0])
    assert np.isnan(ctrl(np.array([0.7, 0.0]))).all()
    for shape in [(3,), (2, 3), (1, 1, 2)]:
        with pytest.raises(ValueError, match="states must have shape"):
            ctrl(np.zeros(shape))


def test_bad_kind_and_policy(sol, abst):
    with pytest.raises(ValueError, match="low, high, certified"):
        sol.controller("optimistic")
    with pytest.raises(ValueError, match="policy must be 3600 input ids in"):
        Controller(abst, np.zeros(3, int), "low")
    with pytest.raises(ValueError, match=r"input ids in \[0, 3\)"):
        Controller(abst, np.full(abst.n_cells, 3), "low")


# ----------------------------------------------------------------------------- simulation
def test_simulate_batch_and_single(model, reaching):
    rng = np.random.default_rng(0)
    X0 = np.stack([rng.uniform(-0.6, -0.4, 50), np.zeros(50)], axis=1)
    X0[0] = [0.55, 0.01]  # starts in the goal
    ctrl = reaching.controller("certified")
    batch = simulate(model, ctrl, X0, steps=200)
    assert isinstance(batch, BatchTrajectory) and len(batch) == 50
    assert batch.states.shape == (201, 50, 2) and batch.inputs.shape == (200, 50, 1)
    assert batch.lengths[0] == 0 and batch.reached_goal[0]
    assert batch.reached_goal.all() and not batch.left_box.any() and not batch.entered_avoid.any()
    np.testing.assert_array_equal(batch.steps_to_goal, batch.lengths)
    np.testing.assert_array_equal(batch.returns, -batch.lengths)
    one = simulate(model, ctrl, X0[7], steps=200)
    assert isinstance(one, Trajectory) and one.reached_goal
    assert one.steps_to_goal == batch.lengths[7]
    T = one.steps_to_goal
    assert one.states.shape == (T + 1, 2) and one.inputs.shape == (T, 1)
    assert one.rewards.shape == (T,)
    np.testing.assert_array_equal(one.states, batch.states[:T + 1, 7])
    assert np.isnan(batch.states[T + 1:, 7]).all()
    # Replaying the inputs through the true model gives the states back, step for step.
    np.testing.assert_array_equal(model.step(one.states[:-1], one.inputs), one.states[1:])
    assert model.in_goal(one.states[-1:])[0] and not model.in_goal(one.states[:-1]).any()


def test_simulate_stops_at_outside_avoid_and_limit():
    base = load_model("mountain_car")
    model = certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                        goal=base.goal, avoid=[([-0.3, -0.07], [-0.2, 0.07])], name="mc_avoid")
    left = lambda X: -np.ones((len(X), 1))  # noqa: E731
    X0 = np.array([[-1.15, -0.06], [-0.1, -0.03], [0.0, 0.0], [-0.25, 0.0], [0.65, 0.0]])
    run = simulate(model, left, X0, steps=3)
    assert run.left_box.tolist() == [True, False, False, False, False]
    assert run.entered_avoid.tolist() == [False, True, False, True, False]
    assert run.reached_goal.tolist() == [False, False, False, False, True]
    assert run.lengths.tolist() == [1, 3, 3, 0, 0]
    assert run.steps_to_goal.tolist() == [-1, -1, -1, -1, 0]
    assert simulate(model, left, X0[2], steps=3).steps_to_goal is None
    nan = lambda X: np.full((len(X), 1), np.nan)  # noqa: E731
    assert simulate(model, nan, X0[2], steps=3).left_box  # NaN is not a real point
    with pytest.raises(ValueError, match="x0 must have shape"):
        simulate(model, left, np.zeros(3))
    with pytest.raises(ValueError, match="steps"):
        simulate(model, left, X0, steps=-1)
    with pytest.raises(TypeError, match="Model"):
        simulate("mountain_car", left, X0)


# ----------------------------------------------------------------------------- files
def test_save_load_round_trip(sol, abst, tmp_path):
    for s in (sol, solve(abst, 0.9, iterations=4, init=-2.0)):
        path = tmp_path / f"{s.solver}.npz"
        s.save(path)
        back = Solution.load(path, abst)
        for f in dataclasses.fields(Solution):
            a, b = getattr(s, f.name), getattr(back, f.name)
            if isinstance(a, np.ndarray):
                np.testing.assert_array_equal(a, b)
            elif isinstance(a, dict):
                assert a.keys() == b.keys() and a
                for k in a:
                    np.testing.assert_array_equal(a[k], b[k])
            elif f.name == "abstraction":
                assert b is abst
            else:
                assert a == b and type(a) is type(b), f.name
        np.testing.assert_array_equal(back.controller().policy, s.controller().policy)
        meta = _meta(path)
        assert meta["certq_version"] == certq.__version__ and meta["digest"] == abst.digest
        assert meta["cells"] == [60, 60] and meta["model"] == "mountain_car_gym"


def _meta(path) -> dict:
    import json

    with np.load(path) as data:
        return json.loads(str(data["meta"]))


def test_load_refuses_another_abstraction(sol, model, tmp_path):
    path = tmp_path / "sol.npz"
    sol.save(path)
    cases = [
        (certq.abstract(load_model("mountain_car"), cells=[60, 60], input_values=THREE),
         "its model is 'mountain_car_gym'"),
        (certq.abstract(model, cells=[60, 61], input_values=THREE), "grid"),
        (certq.abstract(model, cells=[60, 60], input_values=[[-1.0], [1.0]]), "input set"),
        (certq.abstract(model, cells=[60, 60], input_values=THREE, enclosure="interval"),
         "abstraction method"),
    ]
    slower = load_model("mountain_car_gym")
    other = certq.Model(slower.x, slower.u, slower.next_state * 1.0001, slower.state_bounds,
                        slower.input_bounds, goal=slower.goal, name="mountain_car_gym")
    cases.append((certq.abstract(other, cells=[60, 60], input_values=THREE), "digest"))
    for abst, match in cases:
        with pytest.raises(ValueError, match=f"does not belong to this abstraction: .*{match}"):
            Solution.load(path, abst)


def test_load_refuses_damaged_files(sol, abst, tmp_path):
    path = tmp_path / "sol.npz"
    sol.save(path)
    data = path.read_bytes()
    truncated = tmp_path / "truncated.npz"
    for size in (len(data) // 2, len(data) - 10, 30):
        truncated.write_bytes(data[:size])
        with pytest.raises(ValueError, match="damaged or not a certq solution"):
            Solution.load(truncated, abst)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(ValueError, match="damaged or not a certq solution"):
        Solution.load(garbage, abst)
    plain = tmp_path / "plain.npy"
    np.save(plain, np.zeros(3))
    with pytest.raises(ValueError, match="not an .npz archive"):
        Solution.load(plain, abst)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, q_low=sol.q_low, q_high=sol.q_high)
    with pytest.raises(ValueError, match="is not a certq solution file"):
        Solution.load(foreign, abst)
    # A certq archive with a table removed.
    stripped = tmp_path / "stripped.npz"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(stripped, "w") as dst:
        for item in src.infolist():
            if item.filename != "history_steps_low.npy":
                dst.writestr(item, src.read(item.filename))
    with pytest.raises(ValueError, match="damaged: missing history_steps_low"):
        Solution.load(stripped, abst)
    with pytest.raises(FileNotFoundError):
        Solution.load(tmp_path / "absent.npz", abst)
    with pytest.raises(TypeError, match="Abstraction"):
        Solution.load(path, "mountain_car_gym")
