"""certq.solve: value iteration, fixed-k iterates, the two games, and argument checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import certq
from certq.native import disabled, enabled
from certq.solution.bellman import Backup
from certq.model.catalog import load_model
from certq.abstraction import Reverse
from certq.solvers import SOLVERS, game_cost, solve, steps_value
from certq.solvers import games as game_module

THREE = [[-1.0], [0.0], [1.0]]


@pytest.fixture(scope="module")
def gym_abst():
    return certq.abstract(load_model("mountain_car_gym"), cells=[40, 40], input_values=THREE)


@pytest.fixture(scope="module")
def paper_abst():
    return certq.abstract(load_model("mountain_car"), cells=[40, 40], input_values=THREE)


@pytest.fixture(scope="module")
def vdp_abst():
    return certq.abstract(load_model("van_der_pol"), cells=[20, 20], input_values=THREE)


def _avoid_model() -> certq.Model:
    """The paper's mountain car (OUTSIDE on the left) with an avoid box that cuts cells."""
    base = load_model("mountain_car")
    return certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                       reward=-1.0, goal=base.goal,
                       avoid=[([-0.93, -0.011], [-0.71, 0.023]), ([0.1, 0.05], [0.3, 0.07])],
                       name="mountain_car_avoid")


@pytest.fixture(scope="module")
def avoid_abst():
    return certq.abstract(_avoid_model(), cells=[37, 41], input_values=THREE)


@pytest.fixture(scope="module")
def goal_avoid_abst():
    """The gym car with avoid boxes inside and across the goal: cells in the goal that meet
    or lie in an avoid box, cells partly in both."""
    base = load_model("mountain_car_gym")
    model = certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                        reward=-1.0, goal=base.goal,
                        avoid=[([0.52, 0.003], [0.57, 0.02]), ([0.45, -0.01], [0.51, 0.004])],
                        name="mountain_car_gym_avoid")
    abst = certq.abstract(model, cells=[60, 50], input_values=THREE)
    assert np.any(abst.goal_inside & abst.avoid_meets & ~abst.avoid_inside)
    assert np.any(abst.goal_inside & abst.avoid_inside)
    assert np.any(abst.goal_meets & ~abst.goal_inside & abst.avoid_meets)
    return abst


def test_iterations_are_manual_sweeps(vdp_abst):
    backup = Backup(vdp_abst, 0.9)
    q_low, q_high = backup.initial(-0.5)
    for k in range(5):
        sol = solve(vdp_abst, 0.9, iterations=k, init=-0.5)
        assert sol.solver == "vi" and sol.iterations == k and sol.init == -0.5
        np.testing.assert_array_equal(sol.q_low, q_low)
        np.testing.assert_array_equal(sol.q_high, q_high)
        n_low, n_high = backup.sweep(q_low, q_high)
        assert (sol.residual_low, sol.residual_high) == backup.residuals(q_low, q_high)
        assert sol.history["change_low"].shape == (k,)
        q_low, q_high = n_low, n_high


def test_vi_converges_and_equals_its_fixed_k_iterate(vdp_abst):
    sol = solve(vdp_abst, 0.9, tol=1e-10, solver="vi")
    assert sol.solver == "vi" and sol.iterations > 10
    assert max(sol.residual_low, sol.residual_high) <= 1e-10
    assert (sol.residual_low, sol.residual_high) == sol.backup.residuals(sol.q_low, sol.q_high)
    change = np.maximum(sol.history["change_low"], sol.history["change_high"])
    assert change.shape == (sol.iterations,) and change[-1] > 1e-10
    again = solve(vdp_abst, 0.9, iterations=sol.iterations)
    np.testing.assert_array_equal(again.q_low, sol.q_low)
    np.testing.assert_array_equal(again.q_high, sol.q_high)
    assert np.all(sol.q_low <= sol.q_high)
    # The shifted tables bound the exact fixed point: compare with a much tighter solve.
    tight = solve(vdp_abst, 0.9, tol=1e-13)
    assert np.all(sol.sound_low <= tight.q_low) and np.all(sol.sound_high >= tight.q_high)


def test_max_iterations_warns_and_stays_sound(vdp_abst):
    with pytest.warns(RuntimeWarning, match="max_iterations=7"):
        sol = solve(vdp_abst, 0.9, max_iterations=7)
    assert sol.iterations == 7 and max(sol.residual_low, sol.residual_high) > 1e-9
    exact = solve(vdp_abst, 0.9, tol=1e-13)
    assert np.all(sol.sound_low <= exact.q_low) and np.all(sol.sound_high >= exact.q_high)


@pytest.mark.parametrize("name", ["gym_abst", "paper_abst", "avoid_abst", "goal_avoid_abst"])
@pytest.mark.parametrize("gamma", [0.5, 0.95, 0.99])
def test_game_equals_vi(name, gamma, request):
    abst = request.getfixturevalue(name)
    game = solve(abst, gamma)
    # Within 1e-9 of the fixed point; starting from the worst value, pairs that never reach
    # the goal are at their fixed point from the start and the rest settle in finitely many
    # sweeps.
    vi = solve(abst, gamma, solver="vi", tol=1e-9 * (1 - gamma), init=-1 / (1 - gamma))
    assert game.solver == "game" and vi.solver == "vi"
    np.testing.assert_allclose(game.q_low, vi.q_low, rtol=0, atol=1e-8)
    np.testing.assert_allclose(game.q_high, vi.q_high, rtol=0, atol=1e-8)
    # One outward-rounded sweep moves the game's tables by a few ulps only.
    ulps = 8 * np.spacing(1.0 / (1 - gamma))
    assert 0 < game.residual_low <= ulps and 0 < game.residual_high <= ulps
    assert game.iterations == max(game.history["steps_low"].max(),
                                  game.history["steps_high"].max())


def test_game_steps_give_the_values(avoid_abst):
    sol = solve(avoid_abst, 0.97)
    backup = sol.backup
    for side, v in (("steps_low", sol.v_low), ("steps_high", sol.v_high)):
        steps = sol.history[side]
        assert steps.shape == (avoid_abst.n_cells,)
        finite = steps >= 0
        assert finite.any() and (~finite).any()
        np.testing.assert_array_equal(v[finite], steps_value(steps[finite], -1.0, 0.97))
        assert np.all(v[~finite] == backup.terminal.v_out)
    # Cells meeting an avoid box are never certified; cells meeting the goal are worth 0 above.
    assert np.all(sol.history["steps_low"][avoid_abst.avoid_meets] == -1)
    assert np.all(sol.q_high[avoid_abst.goal_meets & ~avoid_abst.avoid_inside] == 0)
    assert avoid_abst.avoid_meets.sum() > avoid_abst.avoid_inside.sum() > 0


@pytest.mark.parametrize("name", ["paper_abst", "goal_avoid_abst"])
def test_worst_case_steps_are_the_low_controllers_reach_times(name, request):
    """Cross-check with certq.certificate.reach, the worst-case layering on the closed loop of
    the "low" controller alone (one input per cell, not all of them): that controller attains
    the worst-case game's time in every cell."""
    from certq.certificate.reach import reach_steps

    abst = request.getfixturevalue(name)
    sol = solve(abst, 0.99)
    steps = sol.history["steps_low"]
    reach = reach_steps(abst, sol.controller("low").policy)
    np.testing.assert_array_equal(reach, np.where(steps >= 0, steps, np.inf))


@pytest.fixture
def native():
    """Skip where solve_kernel.c cannot be compiled: there is only the numpy path."""
    if game_module.kernel() is None:
        pytest.skip("no C compiler (or CERTQ_NATIVE=0): the numpy path is the only one")


def _numpy_path(monkeypatch, run):
    """``run()`` with the compiled kernels switched off."""
    with monkeypatch.context() as m:
        m.setenv("CERTQ_NATIVE", "0")
        assert game_module.kernel() is None
        return run()


@pytest.mark.parametrize("name", ["gym_abst", "paper_abst", "avoid_abst", "goal_avoid_abst"])
@pytest.mark.parametrize("gamma", [0.5, 0.99])
def test_native_and_numpy_games_are_identical(name, gamma, native, monkeypatch, request):
    abst = request.getfixturevalue(name)
    if name == "avoid_abst":  # the case of every kind of terminal successor
        assert np.any(abst.indices == abst.n_cells) and abst.avoid_meets.any()
    fast = solve(abst, gamma)
    slow = _numpy_path(monkeypatch, lambda: solve(abst, gamma))
    assert fast.solver == slow.solver == "game"
    np.testing.assert_array_equal(fast.q_low, slow.q_low)
    np.testing.assert_array_equal(fast.q_high, slow.q_high)
    assert (fast.iterations, fast.residual_low, fast.residual_high) == \
        (slow.iterations, slow.residual_low, slow.residual_high)
    assert fast.history.keys() == slow.history.keys()
    for key, steps in fast.history.items():
        assert steps.dtype == slow.history[key].dtype == np.int64
        np.testing.assert_array_equal(steps, slow.history[key])


def test_layers_of_a_hand_made_relation(monkeypatch):
    """Two cells, two inputs, OUTSIDE = 2, GOAL = 3; a repeated successor counts once. On both
    compiled layouts where a compiler is found, then by numpy."""
    indptr = np.array([0, 2, 3, 4, 6])
    indices = np.array([1, 1, 2, 3, 0, 3], np.int32)  # {1, 1}, {OUTSIDE}, {GOAL}, {0, GOAL}
    start, solvable = np.array([False, False]), np.array([True, True])

    def games(layout=None):
        rev = Reverse(indptr, indices, 2, 2, layout)
        return (game_module.layers(rev, start, solvable, last=True),
                game_module.layers(rev, start, solvable, last=False))

    runs = [_numpy_path(monkeypatch, games)]
    if game_module.kernel() is not None:
        runs += [games("entries"), games("records")]
    for got in runs:
        (low, low_cells), (high, high_cells) = got
        np.testing.assert_array_equal(low, [2, -1, 1, 3])  # (1, 1) waits for cell 0
        np.testing.assert_array_equal(high, [2, -1, 1, 1])
        np.testing.assert_array_equal(low_cells, [2, 1])
        np.testing.assert_array_equal(high_cells, [2, 1])


@pytest.mark.parametrize("name", ["gym_abst", "paper_abst", "avoid_abst", "goal_avoid_abst"])
def test_both_layouts_play_numpys_games(name, native, monkeypatch, request):
    """Both compiled layouts of the reverse relation give numpy's steps in both games."""
    abst = request.getfixturevalue(name)

    def games(layout=None):
        rev = Reverse(abst.indptr, abst.indices, abst.n_cells, abst.n_inputs, layout)
        return [*game_module.worst_case(abst, rev), *game_module._best_case(abst, rev)]

    expected = _numpy_path(monkeypatch, games)
    for layout in ("entries", "records"):
        for got, want in zip(games(layout), expected):
            np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("fan_out", [255, 256, 65_535, 65_536])
def test_a_pair_with_more_successors_than_uint16_counts(fan_out, monkeypatch):
    """Cell 0 lists the fan_out other cells, each of which lists GOAL: it waits for all of
    them. The compiled games count on uint8 up to 255 successors a pair, on uint16 up to
    65,535, on int32 above."""
    n_cells = fan_out + 1
    indptr = np.concatenate([[0], fan_out + np.arange(n_cells)])
    indices = np.concatenate([np.arange(1, n_cells), np.full(fan_out, n_cells + 1)])
    start, solvable = np.zeros(n_cells, bool), np.ones(n_cells, bool)

    def worst(layout=None):
        rev = Reverse(indptr, indices.astype(np.int32), n_cells, 1, layout)
        return game_module.layers(rev, start, solvable, last=True)[0]

    runs = [_numpy_path(monkeypatch, worst)]
    if game_module.kernel() is not None:
        runs += [worst("entries"), worst("records")]
    for steps in runs:
        assert steps[0] == 2 and np.all(steps[1:] == 1)


def test_the_layout_follows_the_entries_per_record(native):
    """Records where the 64 pairs of a block share their 8 successors (64 entries a record),
    entries where each pair has a successor of its own (1)."""
    n = 256
    indptr_shared = np.arange(n + 1) * 8
    shared = (np.arange(n)[:, None] // 64 * 8 + np.arange(8)).ravel().astype(np.int32)
    assert Reverse(indptr_shared, shared, n, 1).pairs is None
    own = Reverse(np.arange(n + 1), np.arange(n, dtype=np.int32), n, 1)
    assert own.blocks is None and own.pairs is not None


def _doubled(abst):
    """abst's relation (indptr, indices) with the first successor of every seventh pair listed
    twice, as a hand-made relation may have it."""
    counts = abst.counts.ravel()
    twice = (np.arange(abst.n_pairs) % 7 == 3) & (counts > 0)
    first = abst.indptr[:-1][twice]
    indices = np.insert(abst.indices, first, abst.indices[first])
    return np.concatenate([[0], np.cumsum(counts + twice)]), indices


@pytest.mark.parametrize("name", ["gym_abst", "avoid_abst"])
def test_entries_are_the_relation_read_backwards(name, native, monkeypatch, request):
    """The compiled counting sort and numpy's sort give the same CSR: each entry (successor,
    pair) once, a node's pairs in increasing order, and pending the entries of each pair."""
    abst = request.getfixturevalue(name)
    indptr, indices = _doubled(abst)
    compiled = Reverse(indptr, indices, abst.n_cells, abst.n_inputs, "entries")
    by_numpy = _numpy_path(monkeypatch, lambda: Reverse(indptr, indices, abst.n_cells,
                                                          abst.n_inputs))
    owner = np.repeat(np.arange(abst.n_pairs), np.diff(indptr))
    order = np.lexsort((owner, indices))  # by successor, then pair
    for rev in (compiled, by_numpy):
        nodes = np.repeat(np.arange(rev.ptr.size - 1), np.diff(rev.ptr))
        np.testing.assert_array_equal(nodes, indices[order])
        np.testing.assert_array_equal(rev.pairs, owner[order])
        np.testing.assert_array_equal(rev.pending, np.diff(indptr))


@pytest.mark.parametrize("name", ["gym_abst", "avoid_abst"])
def test_records_are_the_relation_read_backwards(name, native, request):
    """The compiled records hold each distinct (successor, pair) once, a node's in block
    order, and pending counts each pair's distinct successors. avoid_abst has 4,551 pairs:
    its last block of 64 is partial."""
    abst = request.getfixturevalue(name)
    indptr, indices = _doubled(abst)
    rev = Reverse(indptr, indices, abst.n_cells, abst.n_inputs, "records")
    nodes = np.repeat(np.arange(rev.ptr.size - 1), np.diff(rev.ptr))
    bits = np.unpackbits(rev.masks.view(np.uint8).reshape(-1, 8), axis=1,
                         bitorder="little").astype(bool)  # little-endian words: bit i at i
    row, offset = np.nonzero(bits)
    pairs = rev.blocks[row].astype(np.int64) * 64 + offset
    forward = np.unique(indices.astype(np.int64) * abst.n_pairs
                        + np.repeat(np.arange(abst.n_pairs), np.diff(indptr)))
    np.testing.assert_array_equal(nodes[row] * abst.n_pairs + pairs, forward)  # sorted
    np.testing.assert_array_equal(rev.pending, np.bincount(forward % abst.n_pairs,
                                                           minlength=abst.n_pairs))


def _edited(abst, kind: str):
    """``abst`` with special cases of a sweep: pairs of non-terminal cells without successors
    (NaN Bellman parts, ``"dead"``); no reward, GOAL for OUTSIDE and goal cells for avoid cells,
    so that from zero tables every change is a rounding at 0 (``"zero"``); infinite reward bounds
    on the cells meeting the goal (+inf above) and an avoid box (-inf below, ``"infinite"``)."""
    edits = {"g_low": abst.g_low.copy(), "g_high": abst.g_high.copy()}
    if kind == "dead":
        live = np.flatnonzero(np.repeat(~abst.terminal, abst.n_inputs))
        dead = np.zeros(abst.n_pairs, bool)
        dead[np.random.default_rng(5).choice(live, 30, replace=False)] = True
        counts = np.diff(abst.indptr)
        edits["indices"] = abst.indices[np.repeat(~dead, counts)]
        edits["indptr"] = np.concatenate([[0], np.cumsum(np.where(dead, 0, counts))])
    elif kind == "zero":
        edits["g_low"][:] = edits["g_high"][:] = 0.0
        edits["indices"] = np.where(abst.indices == abst.n_cells, abst.n_cells + 1,
                                    abst.indices).astype(np.int32)
        edits["avoid_meets"] = edits["avoid_inside"] = np.zeros(abst.n_cells, bool)
        edits["goal_meets"] = abst.goal_meets | abst.avoid_meets  # worth 0, as the goal
        edits["goal_inside"] = abst.goal_inside | abst.avoid_inside
    else:
        edits["g_high"][abst.goal_meets & ~abst.terminal] = np.inf
        edits["g_low"][abst.avoid_meets & ~abst.avoid_inside] = -np.inf
    return dataclasses.replace(abst, **edits)


@pytest.mark.parametrize("kind", ["dead", "zero", "infinite"])
def test_native_residuals_are_backup_residuals(kind, avoid_abst, native, monkeypatch):
    """The games' residuals by the compiled sweep against Backup.residuals by numpy on the
    first iterates of value iteration, and on tables with a NaN entry (the games' tables:
    above)."""
    backup = Backup(_edited(avoid_abst, kind), 0.9)
    tables = [backup.initial(0.0 if kind == "zero" else -2.0)]
    for _ in range(3):
        tables.append(backup.sweep(*tables[-1]))
    nan_low, nan_high = (q.copy() for q in tables[-1])
    nan_low[3, 1] = nan_high[4, 2] = np.nan
    for q_low, q_high in [*tables, (nan_low, nan_high)]:
        np.testing.assert_array_equal(
            game_module._residuals(backup, q_low, q_high),
            _numpy_path(monkeypatch, lambda: backup.residuals(q_low, q_high)))


def test_game_without_a_goal():
    base = load_model("mountain_car")
    model = certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                        name="mc_no_goal")
    abst = certq.abstract(model, cells=[15, 15], input_values=THREE)
    sol = solve(abst, 0.8)
    assert sol.solver == "game" and sol.iterations == 0
    worst = sol.backup.terminal.v_out
    assert worst == -1 / (1 - 0.8) and np.all(sol.q_low == worst) and np.all(sol.q_high == worst)
    assert np.all(sol.history["steps_low"] == -1)
    vi = solve(abst, 0.8, solver="vi", tol=1e-12)
    np.testing.assert_allclose(vi.q_low, sol.q_low, rtol=0, atol=1e-10)


def test_steps_value():
    gamma = 0.99
    t = np.array([0, 1, 2, 50, np.inf])
    exact = -(1 - gamma ** t) / (1 - gamma)
    np.testing.assert_allclose(steps_value(t, -1.0, gamma), exact, rtol=1e-14)
    assert steps_value(np.inf, -1.0, gamma) == -1.0 / (1 - gamma)
    assert steps_value(1, -2.5, gamma) == -2.5


def test_auto_picks_the_game_only_where_it_applies(gym_abst, vdp_abst):
    assert solve(gym_abst, 0.9).solver == "game"
    assert solve(gym_abst, 0.9, iterations=3).solver == "vi"
    assert solve(vdp_abst, 0.9).solver == "strategy"
    assert game_cost(Backup(gym_abst, 0.9)) == (-1.0, "")
    cost, why = game_cost(Backup(vdp_abst, 0.9))
    assert cost is None and "constant" in why
    with pytest.raises(ValueError, match="does not apply: the reward"):
        solve(vdp_abst, 0.9, solver="game")


def test_the_game_needs_successors_only_on_live_pairs(avoid_abst):
    """Pairs of terminal cells may list no successors; a live pair without any refuses the
    game (its Bellman part is undefined)."""
    assert avoid_abst.terminal.any()
    counts = np.diff(avoid_abst.indptr)
    live = ~np.repeat(avoid_abst.terminal, avoid_abst.n_inputs)
    bare = dataclasses.replace(
        avoid_abst, indices=avoid_abst.indices[np.repeat(live, counts)],
        indptr=np.concatenate([[0], np.cumsum(np.where(live, counts, 0))]))
    assert game_cost(Backup(bare, 0.9))[0] == game_cost(Backup(avoid_abst, 0.9))[0] == -1.0
    cost, why = game_cost(Backup(_edited(avoid_abst, "dead"), 0.9))
    assert cost is None and why == "some non-terminal pair has no successors"


def test_game_refused_for_other_terminal_values():
    base = load_model("mountain_car")
    model = certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                        goal=base.goal, outside_value=-5.0, name="mc_out5")
    abst = certq.abstract(model, cells=[20, 20], input_values=THREE)
    with pytest.raises(ValueError, match="outside value -5.0"):
        solve(abst, 0.9, solver="game")
    assert solve(abst, 0.9).solver == "strategy"
    avoid = _avoid_model()
    model = certq.Model(avoid.x, avoid.u, avoid.next_state, avoid.state_bounds,
                        avoid.input_bounds, goal=avoid.goal, avoid=avoid.avoid, avoid_value=-3.0,
                        name="mc_avoid3")
    abst = certq.abstract(model, cells=[20, 20], input_values=THREE)
    with pytest.raises(ValueError, match="avoid value -3.0"):
        solve(abst, 0.9, solver="game")


def test_unsound_baseline_is_solved_and_recorded():
    abst = certq.abstract(load_model("mountain_car_gym"), cells=[30, 30], input_values=THREE,
                          enclosure="centre")
    sol = solve(abst, 0.9)
    assert not sol.sound and sol.abstraction.method == "centre" and sol.solver == "game"
    vi = solve(abst, 0.9, solver="vi", tol=1e-12)
    np.testing.assert_allclose(sol.q_low, vi.q_low, rtol=0, atol=1e-8)


def test_progress(vdp_abst):
    calls = []
    solve(vdp_abst, 0.9, iterations=3, progress=lambda d, t: calls.append((d, t)))
    assert calls == [(1, 3), (2, 3), (3, 3), (3, 3)]
    calls.clear()
    sol = solve(vdp_abst, 0.5, solver="vi", progress=lambda d, t: calls.append((d, t)))
    assert calls[0][0] == 1 and calls[0][1] < 100_000  # an estimate, not max_iterations
    assert calls[-1] == (sol.iterations, sol.iterations)
    calls.clear()
    abst = certq.abstract(load_model("mountain_car_gym"), cells=[10, 10], input_values=THREE)
    solve(abst, 0.9, progress=lambda d, t: calls.append((d, t)))
    assert calls == [(1, 1)]


@pytest.mark.parametrize("kwargs, match", [
    ({"gamma": 0.0}, "gamma"), ({"gamma": 1.0}, "gamma"), ({"gamma": -0.5}, "gamma"),
    ({"gamma": 1.5}, "gamma"), ({"gamma": "0.9"}, "gamma"), ({"gamma": True}, "gamma"),
    ({"tol": 0.0}, "tol"), ({"tol": -1e-9}, "tol"), ({"tol": float("nan")}, "tol"),
    ({"tol": float("inf")}, "tol"), ({"tol": "1e-9"}, "tol"),
    ({"iterations": -1}, "iterations"), ({"iterations": 2.0}, "iterations"),
    ({"iterations": True}, "iterations"), ({"max_iterations": 0}, "max_iterations"),
    ({"init": float("nan")}, "init"), ({"init": float("-inf")}, "init"), ({"init": "0"}, "init"),
    ({"solver": "dijkstra"}, "auto, vi, game, strategy"),
    ({"solver": "game", "iterations": 2}, "iterations= needs"),
])
def test_bad_arguments(gym_abst, kwargs, match):
    args = {"gamma": 0.9, **kwargs}
    gamma = args.pop("gamma")
    with pytest.raises(ValueError, match=match):
        solve(gym_abst, gamma, **args)


def test_not_an_abstraction():
    with pytest.raises(TypeError, match="Abstraction"):
        solve("mountain_car", 0.9)
    assert SOLVERS == ("auto", "vi", "game", "strategy")


def test_method_is_the_deprecated_name_of_solver(vdp_abst):
    with pytest.warns(DeprecationWarning, match="method= is deprecated, use solver="):
        old = solve(vdp_abst, 0.9, method="vi", iterations=3)
    new = solve(vdp_abst, 0.9, solver="vi", iterations=3)
    assert old.solver == new.solver == "vi"
    np.testing.assert_array_equal(old.q_low, new.q_low)
    np.testing.assert_array_equal(old.q_high, new.q_high)
    with pytest.raises(TypeError, match="give solver= only"):
        solve(vdp_abst, 0.9, solver="vi", method="vi")


def test_the_build_reads_the_relation_backwards_where_the_games_apply(vdp_abst):
    """abstract() builds the reverse relation with the relation when the reward is one
    negative constant (the games' condition), solve reuses it, and each native setting gets
    its own (a compiled one holds int32 counts that numpy's games do not read)."""
    abst = certq.abstract(load_model("mountain_car_gym"), cells=[30, 20], input_values=THREE)
    assert list(abst.__dict__["_reverse"]) == [enabled()]
    assert "_reverse" not in vdp_abst.__dict__ and vdp_abst.constant_cost[0] is None
    rev = abst.reverse()
    assert solve(abst, 0.9).solver == "game" and abst.reverse() is rev
    with disabled():
        twin = abst.reverse()
        assert not twin.compiled and twin is not rev
        assert solve(abst, 0.9).solver == "game"
