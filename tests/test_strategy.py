"""Strategy iteration (certq.solvers.strategy): value iteration's tables to within the
tolerance, its stopping rule and soundness, in fewer sweeps; and the residual progress."""

from __future__ import annotations

import dataclasses
import io
import math
import warnings

import numpy as np
import pytest

import certq
from certq import native
from certq._checks import ResidualProgress
from certq.model.catalog import load_model
from certq.solution import Backup
from certq.solvers import solve
from certq.ui.progress import ProgressBar, seconds_left

THREE = [[-1.0], [0.0], [1.0]]


@pytest.fixture(scope="module")
def vdp() -> certq.Abstraction:
    return certq.abstract(load_model("van_der_pol"), cells=[24, 24], input_values=THREE)


@pytest.fixture(scope="module")
def pendulum() -> certq.Abstraction:
    return certq.abstract(load_model("pendulum"), cells=[24, 20], input_values=THREE)


def _random(base: certq.Abstraction, seed: int) -> certq.Abstraction:
    """``base`` with random successors (near the cell, now and then OUTSIDE or GOAL), random
    rewards with undefined (infinite) bounds on a few pairs, and random avoid cells."""
    rng = np.random.default_rng(seed)
    n, k = base.n_cells, base.n_inputs
    counts = rng.integers(1, 5, n * k)
    indptr = np.zeros(n * k + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    cells = np.repeat(np.arange(n * k) // k, counts)
    succ = cells + rng.integers(-6, 7, cells.size)
    succ = np.where((succ < 0) | (succ >= n), n, succ)
    succ[rng.random(succ.size) < 0.01] = n + 1
    g_low = -rng.random((n, k)) * 3 - 0.1
    g_high = g_low + rng.random((n, k))
    g_low[rng.random((n, k)) < 0.02] = -np.inf
    g_high[rng.random((n, k)) < 0.02] = np.inf
    avoid = rng.random(n) < 0.03
    return dataclasses.replace(base, indptr=indptr, indices=succ.astype(np.int32),
                               g_low=g_low, g_high=g_high, avoid_meets=avoid,
                               avoid_inside=np.zeros(n, bool))


def _check_against_vi(abst: certq.Abstraction, gamma: float, tol: float) -> certq.Solution:
    """Strategy iteration meets tol by value iteration's rule, and agrees with value
    iteration to within 2 tol / (1 - gamma) (each is within tol / (1 - gamma) of the fixed
    point), on every pair; its residuals are one sweep's, and the shifted tables bound a much
    tighter solution."""
    fast = solve(abst, gamma, tol=tol, solver="strategy")
    vi = solve(abst, gamma, tol=tol, solver="vi")
    assert fast.solver == "strategy" and max(fast.residual_low, fast.residual_high) <= tol
    assert (fast.residual_low, fast.residual_high) == \
        fast.backup.residuals(fast.q_low, fast.q_high)
    bound = 2 * tol / (1 - gamma) * (1 + 1e-6)
    for a, b in ((fast.q_low, vi.q_low), (fast.q_high, vi.q_high)):
        finite = np.isfinite(a) | np.isfinite(b)
        assert np.array_equal(a[~finite], b[~finite])
        assert np.abs(a[finite] - b[finite]).max(initial=0) <= bound
    tight = solve(abst, gamma, tol=1e-13, solver="vi")
    assert np.all(fast.sound_low <= tight.q_low) and np.all(fast.sound_high >= tight.q_high)
    return fast


@pytest.mark.parametrize("gamma", [0.9, 0.99])
def test_the_tables_of_value_iteration_on_bundled_models(vdp, pendulum, gamma):
    for abst in (vdp, pendulum):
        fast = _check_against_vi(abst, gamma, 1e-9)
        assert fast.history["jumps"].size > 0  # the strategies were evaluated and taken


@pytest.mark.parametrize("seed", range(4))
def test_the_tables_of_value_iteration_on_random_relations(vdp, seed):
    """Undefined rewards, avoid cells, OUTSIDE and GOAL successors, and both the compiled
    and the numpy path (the same solution bit for bit)."""
    abst = _random(vdp, seed)
    fast = _check_against_vi(abst, 0.95, 1e-8)
    with native.disabled():
        slow = solve(abst, 0.95, tol=1e-8, solver="strategy")
    np.testing.assert_array_equal(fast.q_low, slow.q_low)
    np.testing.assert_array_equal(fast.q_high, slow.q_high)
    assert fast.iterations == slow.iterations


def test_fewer_sweeps_than_value_iteration(vdp):
    fast = solve(vdp, 0.99, tol=1e-9, solver="strategy")
    vi = solve(vdp, 0.99, tol=1e-9, solver="vi")
    assert fast.iterations < vi.iterations / 3


def test_auto_picks_strategy_iteration_for_rewards_and_vi_for_k_sweeps(vdp):
    assert solve(vdp, 0.9).solver == "strategy"
    assert solve(vdp, 0.9, iterations=3).solver == "vi"
    with pytest.raises(ValueError, match="iterations= needs"):
        solve(vdp, 0.9, solver="strategy", iterations=3)


def test_max_iterations_warns_and_stays_sound(vdp):
    with pytest.warns(RuntimeWarning, match="strategy iteration stopped at max_iterations=9"):
        sol = solve(vdp, 0.99, solver="strategy", max_iterations=9)
    assert sol.iterations <= 9 and max(sol.residual_low, sol.residual_high) > 1e-9
    exact = solve(vdp, 0.99, tol=1e-12)
    assert np.all(sol.sound_low <= exact.q_low) and np.all(sol.sound_high >= exact.q_high)


def test_solution_files_keep_the_solver(vdp, tmp_path):
    sol = solve(vdp, 0.9)
    sol.save(tmp_path / "t.npz")
    again = certq.Solution.load(tmp_path / "t.npz", vdp)
    assert again.solver == "strategy" and again.iterations == sol.iterations
    np.testing.assert_array_equal(again.history["jumps"], sol.history["jumps"])


# ------------------------------------------------------------------------------- progress
@pytest.mark.parametrize("solver", ["vi", "strategy"])
def test_progress_reports_the_residual_and_an_estimate(vdp, solver):
    """A callable that takes the keywords gets the residual and tol, and a total that
    estimates the sweeps (not max_iterations); a two-argument one still works."""
    calls, plain = [], []

    def record(done, total, *, residual=None, tol=None):
        calls.append((done, total, residual, tol))

    sol = solve(vdp, 0.99, tol=1e-9, solver=solver, progress=record)
    solve(vdp, 0.99, tol=1e-9, solver=solver, progress=lambda d, t: plain.append((d, t)))
    assert [c[:2] for c in calls] == plain
    done, total, residual, tol = zip(*calls)
    assert set(tol) == {1e-9} and all(t < 100_000 for t in total)
    assert list(done) == sorted(done) and done[-1] == total[-1]
    assert residual[-1] == max(sol.residual_low, sol.residual_high) <= 1e-9 < residual[0]
    history = np.maximum(sol.history["change_low"], sol.history["change_high"])
    assert list(residual[:-1]) == history[:len(residual) - 1].tolist()


def test_k_sweeps_report_k():
    calls = []
    report = ResidualProgress(lambda d, t, **info: calls.append((d, t, info)), None, 3)
    for k in (1, 2, 3):
        report.sweep(k, 10.0 ** -k)
    report.finish(3, 1e-3)
    assert [c[:2] for c in calls] == [(1, 3), (2, 3), (3, 3), (3, 3)]
    assert calls[0][2] == {"residual": 0.1, "tol": None}


def test_the_estimate_extrapolates_the_fall_of_the_residual():
    calls = []
    report = ResidualProgress(lambda d, t: calls.append((d, t)), 1e-9)
    for k, r in enumerate([1.0, 0.1, 0.01], 1):  # a decade per sweep: 7 more to 1e-9
        report.sweep(k, r)
    assert calls == [(1, 2), (2, 10), (3, 10)]


def test_the_bar_shows_residual_target_and_time_left():
    out = io.StringIO()
    bar = ProgressBar("solve", force=True, stream=out, interval=0.0)
    bar(1, 10, residual=1.0, tol=1e-9)
    bar(5, 10, residual=1e-3, tol=1e-9)
    bar(10, 10, residual=1e-10, tol=1e-9)
    text = out.getvalue()
    assert "residual 1.0e-03 -> 1e-09" in text and "s left" in text and text.endswith("\n")
    assert "residual 1.0e-10 -> 1e-09" in text
    old = io.StringIO()
    ProgressBar("abstract", force=True, stream=old)(3, 3)
    assert old.getvalue() == "\rabstract [" + "#" * 30 + "] 100% 3/3\n"


def test_seconds_left_at_the_rate_seen():
    # 1 s per decade so far (1e0 -> 1e-2 in 2 s): 7 decades to 1e-9.
    assert math.isclose(seconds_left((0.0, 1.0), 2.0, 1e-2, 1e-9), 7.0)
    assert seconds_left(None, 2.0, 1e-2, 1e-9) is None
    assert seconds_left((0.0, 1.0), 2.0, 2.0, 1e-9) is None  # not falling yet


def test_backup_users_unchanged(vdp):
    """The learning targets and the residual sweep read the same Backup as before: learning
    still runs and its tables still bound value iteration's fixed point."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        learned = certq.learn(vdp, 0.9, episodes=20, seed=1)
    exact = solve(vdp, 0.9, tol=1e-12)
    assert np.all(learned.sound_low <= exact.q_low) and np.all(learned.sound_high >= exact.q_high)
    assert Backup(vdp, 0.9).residuals(exact.q_low, exact.q_high) == \
        (exact.residual_low, exact.residual_high)
