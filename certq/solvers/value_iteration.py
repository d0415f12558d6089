"""Exact solution of the two tables: the entry point, and value iteration.

``solve(abst, gamma)`` iterates the outward-rounded operators of :mod:`certq.solution.bellman`
until the tables stop moving: by value iteration (``"vi"``), or by value iteration that jumps
to the values of evaluated greedy strategies (``"strategy"``, :mod:`certq.solvers.strategy`,
the same stopping rule in far fewer sweeps); or it runs ``iterations=k`` sweeps exactly:
Theorem 3 holds for every iterate. Where every live pair costs the same ``c < 0`` and the
terminal values are the defaults, the fixed points are time-to-goal games instead (``"game"``,
:mod:`certq.solvers.games`), solved in one pass each. ``objective="safety"`` solves the safety
game instead of the reward's tables (:mod:`certq.solvers.safety`).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from certq._checks import (Progress, ResidualProgress, check_choice, check_count, check_gamma,
                           check_instance, check_real, renamed)
from certq._executors import executor
from certq.abstraction import Abstraction
from certq.solution import Backup, Solution, policy
from certq.solvers.games import game_cost, policy_steps, solve_game
from certq.solvers.names import OBJECTIVES, SOLVERS
from certq.solvers.safety import solve_safety
from certq.solvers.strategy import solve_strategy


def solve(abst: Abstraction, gamma: float, *, tol: float = 1e-9, iterations: int | None = None,
          init: float = 0.0, max_iterations: int = 100_000, solver: str | None = None,
          progress: Progress | None = None, backend: str = "numpy", client: object = None,
          method: str | None = None, objective: str | None = None) -> Solution:
    """q_low and q_high of an abstraction, with their residuals max |q - T q|.

    Args:
        gamma: discount in (0, 1).
        objective: one of ``OBJECTIVES``: ``"reach"`` the tables of the model's reward (it
            needs a goal: ``Solution.winning`` holds the cells the ``"low"`` controller wins);
            ``"safety"`` the safety games of :mod:`certq.solvers.safety`, in this process,
            with ``solver`` "auto" or "game" and no ``iterations``. None (default): "reach" if
            the model has a goal, else the tables of its reward.
        tol: the residual at which value or strategy iteration stops.
        iterations: run exactly this many sweeps from ``Backup.initial(init)`` instead: the
            k-th iterates of Theorem 3. init: the Bellman part of the 0-th iterates.
        max_iterations: sweeps at most; reaching it warns (the tables are still sound through
            ``Solution.sound_low`` / ``sound_high``).
        solver: one of ``SOLVERS`` (default ``"auto"``): ``"game"`` (constant negative cost,
            default terminal values), ``"strategy"`` (:mod:`certq.solvers.strategy`), ``"vi"``,
            or ``"auto"``: ``iterations`` sweeps of value iteration if given, else the games
            where they apply, else strategy iteration (``backend="dask"``: value iteration).
        progress: ``progress(sweeps_done, total, residual=..., tol=...)`` after each sweep,
            ``total`` the sweeps estimated to reach ``tol`` (:class:`ResidualProgress`).
        backend / client: ``"dask"`` runs the value iteration (``"auto"`` or ``"vi"``) over
            blocks of rows on the workers of ``client`` (:mod:`certq.backends.dask`).
        method: the deprecated name of ``solver``.

    Value iteration returns the last iterate ``q^(k)`` whose change ``|T q^(k) - q^(k)|`` was
    within ``tol``: that change is its residual, and ``iterations = k``, so the result equals
    ``solve(..., iterations=k)``. Strategy iteration returns tables whose residual, from one
    outward-rounded sweep, is within ``tol``: as sound, and within ``2 tol / (1 - gamma)`` of
    value iteration's; ``iterations`` counts its sweeps. The game returns its fixed point, its
    residuals from one outward-rounded sweep (a few ulps) and, as ``iterations``, the longest
    finite time to the goal in either game. Its history holds ``steps_low`` and
    ``steps_high``, (n_cells,): the steps to the goal that ``v_low`` guarantees from every
    point of a cell and that ``v_high`` allows at best (-1: never). Value and strategy
    iteration record each sweep's ``change_low`` and ``change_high`` (strategy iteration: of
    the values, and its ``jumps``), and for ``"reach"`` ``winning``.
    """
    solver = renamed(solver, method, "solver", "method", "auto")
    check_instance(abst, Abstraction, "abst")
    gamma = check_gamma(gamma)
    tol = check_real(tol, "tol", finite=True, positive=True)
    iterations = None if iterations is None else check_count(iterations, "iterations", 0)
    max_iterations = check_count(max_iterations, "max_iterations", 1)
    init = check_real(init, "init", finite=True)
    check_choice(solver, "solver", SOLVERS)
    objective = _objective(abst, objective, solver, iterations)
    elsewhere = executor(backend, client)
    if objective == "safety":
        return solve_safety(abst, gamma, progress)
    if elsewhere is not None:
        sol = elsewhere.solve(abst, gamma, tol=tol, iterations=iterations, init=init,
                              max_iterations=max_iterations, solver=solver, progress=progress,
                              client=client)
    else:
        sol = _solve_here(Backup(abst, gamma), solver, tol, iterations, init, max_iterations,
                          progress)
    return _finish(sol, objective, tol, iterations, max_iterations)


def _finish(sol: Solution, objective: str | None, tol: float, iterations: int | None,
            max_iterations: int) -> Solution:
    """Warn (for :func:`solve`'s caller) when ``max_iterations`` stopped value iteration short
    of ``tol``; for ``"reach"``, record the cells the ``"low"`` controller wins where the game's
    steps do not already say (``Solution.winning``)."""
    if iterations is None and sol.solver in ("vi", "strategy") and \
            max(sol.residual_low, sol.residual_high) > tol:
        warnings.warn(f"{sol.solver} iteration stopped at max_iterations={max_iterations} with "
                      f"residuals {sol.residual_low:.3g} (low) and {sol.residual_high:.3g} "
                      f"(high), above tol={tol:g}; use sound_low / sound_high, or raise "
                      f"max_iterations", RuntimeWarning, stacklevel=3)
    if objective == "reach" and "steps_low" not in sol.history:
        low = policy(sol.q_low, sol.q_high, "low")
        sol.history["winning"] = policy_steps(sol.abstraction, low) >= 0
    return sol


def _objective(abst: Abstraction, objective: str | None, solver: str,
               iterations: int | None) -> str | None:
    """The objective :func:`solve` solves, its arguments checked against it."""
    if objective is None:
        return "reach" if abst.model.goal is not None else None
    check_choice(objective, "objective", OBJECTIVES)
    if objective == "reach" and abst.model.goal is None:
        raise ValueError(f"objective='reach' needs a goal; the model {abst.model.name!r} has "
                         f"none")
    if objective == "safety" and (solver == "vi" or iterations is not None):
        raise ValueError("objective='safety' is solved by its game: solver='vi' and "
                         "iterations= do not apply")
    return objective


def _solve_here(backup: Backup, solver: str, tol: float, iterations: int | None, init: float,
                max_iterations: int, progress: Progress | None) -> Solution:
    """:func:`solve` in this process, its arguments checked: exactly ``iterations`` sweeps of
    value iteration if given; else the games where they apply and are asked for, else value
    iteration (``"vi"``) or strategy iteration to ``tol`` (:func:`solve` warns, for every
    backend, when ``max_iterations`` stopped it short)."""
    if solver in ("game", "strategy") and iterations is not None:
        raise ValueError(f"solver={solver!r} computes the fixed point; iterations= needs "
                         f"solver='vi' or 'auto'")
    if iterations is not None:
        return _value_iteration(backup, init, -math.inf, iterations, progress)
    if solver in ("auto", "game"):
        cost, reason = game_cost(backup)
        if cost is not None:
            return solve_game(backup, cost, init, progress)
        if solver == "game":
            raise ValueError(f"solver='game' does not apply: {reason}")
    if solver == "vi":
        return _value_iteration(backup, init, tol, max_iterations, progress)
    return solve_strategy(backup, init, tol, max_iterations, progress)


def _value_iteration(backup: Backup, init: float, tol: float, limit: int,
                     progress: Progress | None) -> Solution:
    """Sweeps from the initial tables until one changes neither table by more than tol, or
    ``limit`` sweeps; the last iterate is returned with that change, its residual. Each sweep
    writes into the tables the sweep before last wrote (fresh pages cost more than a sweep)."""
    report = ResidualProgress(progress, tol, None) if tol > -math.inf else \
        ResidualProgress(progress, None, limit)
    q_low, q_high = backup.initial(init)
    v = backup.values(q_low, q_high)
    spare = (np.empty_like(q_low), np.empty_like(q_high))
    changes = np.empty((2, limit + 1))
    k = 0
    while True:
        done = backup.step(*v, q_low, q_high, values=True, out=spare)
        changes[:, k] = done.change
        if changes[:, k].max() <= tol or k == limit:
            break
        spare, q_low, q_high = (q_low, q_high), done.q_low, done.q_high
        v = done.v_low, done.v_high
        k += 1
        report.sweep(k, float(changes[:, k - 1].max()))
    report.finish(k, float(changes[:, k].max()))
    return Solution(backup.abstraction, backup.gamma, q_low, q_high, "vi", k,
                    float(changes[0, k]), float(changes[1, k]), init,
                    {"change_low": changes[0, :k].copy(), "change_high": changes[1, :k].copy()})
