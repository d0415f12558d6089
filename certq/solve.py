"""Exact solution of the two tables: value iteration, or two graph games in one pass each.

``solve(abst, gamma)`` iterates the outward-rounded operators of :mod:`certq.bellman` until the
tables stop moving (``"vi"``), or runs ``iterations=k`` sweeps exactly: Theorem 3 holds for
every iterate. When every live pair costs the same ``c < 0`` and leaving or entering an avoid
box is worth ``c / (1 - gamma)`` (the default "as bad as anything"), a value is a function of a
number of steps, ``V(T) = c (1 - gamma^T) / (1 - gamma)``, and the two fixed points are
time-to-goal games (``"game"``), solved as SCOTS does, without iterating to a tolerance:

* ``q_low``: min over inputs, max over successors (the worst case). A pair is resolved when its
  last successor is; per-pair counters of unresolved successors, one layer per step.
* ``q_high``: min over inputs and successors (the best case), a breadth-first search.

OUTSIDE never resolves, GOAL is resolved at step 0. Both run backwards over a reverse CSR of
the relation (predecessor pairs of each successor), vectorised per layer.
"""

from __future__ import annotations

import math
import numbers
import warnings
from typing import Callable

import numpy as np

from certq.abstraction import Abstraction, concat_ranges
from certq.bellman import Backup, check_gamma, max_change
from certq.solution import Solution

Progress = Callable[[int, int], None]
SOLVERS = ("auto", "vi", "game")


def solve(abst: Abstraction, gamma: float, *, tol: float = 1e-9, iterations: int | None = None,
          init: float = 0.0, max_iterations: int = 100_000, method: str = "auto",
          progress: Progress | None = None) -> Solution:
    """q_low and q_high of an abstraction, with their residuals max |q - T q|.

    Args:
        gamma: discount in (0, 1).
        tol: stop value iteration when neither table moves by more than this in a sweep.
        iterations: run exactly this many sweeps from ``Backup.initial(init)`` instead: the
            k-th iterates of Theorem 3 (the residuals cost one more sweep).
        init: the Bellman part of the 0-th iterates.
        max_iterations: sweeps at most; reaching it warns (the tables are still sound through
            ``Solution.sound_low`` / ``sound_high``).
        method: ``"game"`` (constant negative cost, default terminal values; refused
            otherwise), ``"vi"``, or ``"auto"``: the game where it applies and ``iterations``
            is not given.
        progress: called as ``progress(sweeps_done, total)`` after each sweep, ``total`` being
            ``iterations`` or ``max_iterations``, and once at the end as ``(done, done)``.

    Value iteration returns the last iterate ``q^(k)`` whose change ``|T q^(k) - q^(k)|`` was
    within ``tol``: that change is its residual, and ``iterations = k``, so the result equals
    ``solve(..., iterations=k)``. The game returns its fixed point, its residuals from one
    outward-rounded sweep (a few ulps) and, as ``iterations``, the longest finite time to the
    goal in either game. Its history holds ``steps_low`` and ``steps_high``, (n_cells,): the
    steps to the goal that ``v_low`` guarantees from every point of a cell and that ``v_high``
    allows at best (-1: never). Value iteration records each sweep's ``change_low`` and
    ``change_high``.
    """
    if not isinstance(abst, Abstraction):
        raise TypeError(f"abst must be a certq.Abstraction, got {type(abst).__name__}")
    gamma = check_gamma(gamma)
    if isinstance(tol, bool) or not isinstance(tol, numbers.Real) or not 0 < tol < math.inf:
        raise ValueError(f"tol must be a positive finite number, got {tol!r}")
    if iterations is not None:
        iterations = _count(iterations, "iterations", 0)
    max_iterations = _count(max_iterations, "max_iterations", 1)
    if isinstance(init, bool) or not isinstance(init, numbers.Real) or not math.isfinite(init):
        raise ValueError(f"init must be a finite number, got {init!r}")
    init = float(init)
    if method not in SOLVERS:
        raise ValueError(f"method must be one of {', '.join(SOLVERS)}, got {method!r}")
    backup = Backup(abst, gamma)
    if method == "game" and iterations is not None:
        raise ValueError("method='game' computes the fixed point; iterations= needs method='vi' "
                         "or 'auto'")
    if method != "vi" and iterations is None:
        cost, reason = game_cost(backup)
        if cost is not None:
            return _solve_game(backup, cost, init, progress)
        if method == "game":
            raise ValueError(f"method='game' does not apply: {reason}")
    if iterations is not None:
        return _value_iteration(backup, init, -math.inf, iterations, progress)
    sol = _value_iteration(backup, init, float(tol), max_iterations, progress)
    if max(sol.residual_low, sol.residual_high) > tol:
        warnings.warn(f"value iteration stopped at max_iterations={max_iterations} with "
                      f"residuals {sol.residual_low:.3g} (low) and {sol.residual_high:.3g} "
                      f"(high), above tol={tol:g}; use sound_low / sound_high, or raise "
                      f"max_iterations", RuntimeWarning, stacklevel=2)
    return sol


def _count(value: object, name: str, least: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
        raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    return int(value)


def _value_iteration(backup: Backup, init: float, tol: float, limit: int,
                     progress: Progress | None) -> Solution:
    """Sweeps from the initial tables until one changes neither table by more than tol, or
    ``limit`` sweeps; the last iterate is returned with that change, its residual."""
    q_low, q_high = backup.initial(init)
    changes = np.empty((2, limit + 1))
    k = 0
    while True:
        n_low, n_high = backup.sweep(q_low, q_high)
        changes[:, k] = max_change(n_low, q_low), max_change(n_high, q_high)
        if changes[:, k].max() <= tol or k == limit:
            break
        q_low, q_high = n_low, n_high
        k += 1
        if progress is not None:
            progress(k, limit)
    if progress is not None:
        progress(k, k)
    return Solution(backup.abstraction, backup.gamma, q_low, q_high, "vi", k,
                    float(changes[0, k]), float(changes[1, k]), init,
                    {"change_low": changes[0, :k].copy(), "change_high": changes[1, :k].copy()})


# ----------------------------------------------------------------------------- the games
def game_cost(backup: Backup) -> tuple[float | None, str]:
    """The constant cost c < 0 when the games solve the tables exactly, else (None, why not)."""
    abst = backup.abstraction
    live = ~abst.terminal
    if not live.any():
        return None, "every cell is terminal"
    g_low, g_high = abst.g_low[live], abst.g_high[live]
    c = float(g_low.flat[0])
    if not (c < 0 and np.all(g_low == c) and np.all(g_high == c)):
        return None, ("the reward bounds are not one negative constant on every non-terminal "
                      "pair")
    if np.any(abst.counts[live] == 0):
        return None, "some non-terminal pair has no successors"
    worst = c / (1.0 - backup.gamma)
    term = backup.terminal
    if term.v_out != worst:
        return None, f"the outside value {term.v_out!r} is not c / (1 - gamma) = {worst!r}"
    if abst.avoid_meets.any() and term.v_avoid != worst:
        return None, f"the avoid value {term.v_avoid!r} is not c / (1 - gamma) = {worst!r}"
    return c, ""


def steps_value(steps: np.ndarray, cost: float, gamma: float) -> np.ndarray:
    """V(T) = c (1 - gamma^T) / (1 - gamma), to a few ulps; T = inf gives c / (1 - gamma).

    ``1 - gamma^T`` is ``-expm1(T log gamma)``, which keeps its relative accuracy for small T.
    """
    return cost * -np.expm1(np.asarray(steps, float) * math.log(gamma)) / (1.0 - gamma)


class _Predecessors:
    """Reverse CSR of the relation: the pairs that list each successor id (cells, then
    OUTSIDE and GOAL)."""

    def __init__(self, abst: Abstraction) -> None:
        succ = abst.indices
        order = np.argsort(succ)
        pair_of_entry = np.repeat(np.arange(abst.n_pairs, dtype=np.int64), np.diff(abst.indptr))
        self.pairs = pair_of_entry[order]
        self.ptr = np.zeros(abst.n_cells + 3, np.int64)
        np.cumsum(np.bincount(succ, minlength=abst.n_cells + 2), out=self.ptr[1:])

    def of(self, nodes: np.ndarray) -> np.ndarray:
        """Predecessor pairs of a set of nodes, concatenated (with repeats)."""
        lo = self.ptr[nodes]
        return self.pairs[concat_ranges(lo, self.ptr[nodes + 1] - lo)]


def _resolve(pairs: np.ndarray, t: int, n_in: int, steps: np.ndarray,
             cell_steps: np.ndarray) -> np.ndarray:
    """Mark pairs resolved at step t; their cells not resolved before form the next frontier."""
    steps[pairs] = t
    cells = pairs // n_in
    frontier = np.unique(cells[cell_steps[cells] < 0])
    cell_steps[frontier] = t
    return frontier


def _worst_case(abst: Abstraction, pred: _Predecessors) -> tuple[np.ndarray, np.ndarray]:
    """Steps to the goal each pair, and each cell, guarantees whatever the successors
    (-1: never)."""
    n_in = abst.n_inputs
    solvable = np.repeat(~abst.terminal & ~abst.avoid_meets, n_in)
    pending = np.diff(abst.indptr).astype(np.int64)
    steps = np.full(abst.n_pairs, -1, np.int64)
    cell_steps = np.full(abst.n_cells, -1, np.int64)
    start = np.flatnonzero(abst.goal_inside & ~abst.avoid_meets)
    cell_steps[start] = 0
    frontier = np.append(start, abst.n_cells + 1)
    t = 0
    while frontier.size:
        preds = pred.of(frontier)
        preds = preds[solvable[preds]]
        np.subtract.at(pending, preds, 1)
        pairs = preds[pending[preds] == 0]  # with repeats: assignments below are idempotent
        t += 1
        frontier = _resolve(pairs, t, n_in, steps, cell_steps)
    return steps, cell_steps


def _best_case(abst: Abstraction, pred: _Predecessors) -> tuple[np.ndarray, np.ndarray]:
    """Steps to the goal each pair, and each cell, allows with the luckiest successors
    (-1: never)."""
    n_in = abst.n_inputs
    at_goal = abst.goal_meets & ~abst.avoid_inside  # worth 0 in q_high: hi_term = 0
    solvable = np.repeat(~at_goal & ~abst.avoid_inside, n_in)
    steps = np.full(abst.n_pairs, -1, np.int64)
    cell_steps = np.where(at_goal, 0, -1)
    frontier = np.append(np.flatnonzero(at_goal), abst.n_cells + 1)
    t = 0
    while frontier.size:
        preds = pred.of(frontier)
        pairs = preds[solvable[preds] & (steps[preds] < 0)]
        t += 1
        frontier = _resolve(pairs, t, n_in, steps, cell_steps)
    return steps, cell_steps


def _solve_game(backup: Backup, cost: float, init: float, progress: Progress | None) -> Solution:
    """Both fixed points from the two games, and their residuals from one sweep."""
    abst, gamma = backup.abstraction, backup.gamma
    shape = (abst.n_cells, abst.n_inputs)
    pred = _Predecessors(abst)
    worst = backup.terminal.v_out
    low_steps, low_cells = _worst_case(abst, pred)
    high_steps, high_cells = _best_case(abst, pred)
    q_low = np.where(low_steps >= 0, steps_value(low_steps, cost, gamma), worst).reshape(shape)
    q_low[abst.goal_inside & ~abst.avoid_meets] = 0.0
    q_high = np.where(high_steps >= 0, steps_value(high_steps, cost, gamma), worst).reshape(shape)
    q_high[abst.goal_meets & ~abst.avoid_inside] = 0.0
    n_low, n_high = backup.sweep(q_low, q_high)
    if progress is not None:
        progress(1, 1)
    longest = int(max(low_cells.max(), high_cells.max(), 0))
    return Solution(abst, gamma, q_low, q_high, "game", longest,
                    max_change(n_low, q_low), max_change(n_high, q_high), init,
                    {"steps_low": low_cells, "steps_high": high_cells})
