"""The time-to-goal games: both fixed points exactly, in one pass each, without iterating.

When every live pair costs the same ``c < 0`` and leaving or entering an avoid box is worth
``c / (1 - gamma)`` (the default "as bad as anything"), a value is a function of a number of
steps, ``V(T) = c (1 - gamma^T) / (1 - gamma)``, and the two fixed points are time-to-goal
games (``solve(..., solver="game")``), solved as SCOTS does, without iterating to a tolerance:

* ``q_low``: min over inputs, max over successors (the worst case). A pair is resolved when its
  last successor is; per-pair counters of unresolved successors, one layer per step.
* ``q_high``: min over inputs and successors (the best case), a breadth-first search.

OUTSIDE never resolves, GOAL is resolved at step 0. Both run backwards over the relation read
backwards (the predecessor pairs of each successor), layer by layer: in C by
``solve_kernel.c`` where a compiler is found (:mod:`certq.native`), else vectorised per layer
in numpy. Both paths give identical tables; the tables and their cells' values come from the
steps in one pass (:func:`tables`), and their residuals, one sweep's
(:meth:`certq.solution.bellman.Backup.residuals`) or a bound above it, from the step counts
without the sweep (:func:`game_residuals`).
"""

from __future__ import annotations

import ctypes
import math
from typing import NamedTuple

import numpy as np

from certq._checks import Progress
from certq.abstraction import Abstraction, Reverse, concat_ranges, pair_ids
from certq.inclusion import down, up
from certq.solution import Backup, Solution, max_change, solve_kernel


def game_cost(backup: Backup) -> tuple[float | None, str]:
    """The constant cost c < 0 when the games solve the tables exactly, else (None, why not):
    the relation's condition (:attr:`Abstraction.constant_cost`), and the outside and avoid
    values c / (1 - gamma), "as bad as anything"."""
    abst = backup.abstraction
    c, why = abst.constant_cost
    if c is None:
        return None, why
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


def layers(rev: Reverse, start: np.ndarray, solvable: np.ndarray,
           last: bool) -> tuple[np.ndarray, np.ndarray]:
    """Steps to the goal of every pair (int32) and cell (int64) in one game (-1: never).

    ``start`` (n_cells,) marks the cells resolved at step 0 (GOAL is too), ``solvable``
    the cells whose pairs may resolve: when their last successor is (``last``, the worst
    case) or their first (the best case). A cell is resolved with its first pair.
    """
    n_in = rev.n_in
    steps = np.full(rev.n_pairs, -1, np.int32)
    cell_steps = np.full(rev.n_cells, -1, np.int64)
    cell_steps[start] = 0
    frontier = np.append(np.flatnonzero(start), rev.n_cells + 1)
    if rev.compiled:
        layer = np.empty(rev.n_cells + 2, np.int64)
        layer[:frontier.size] = frontier
        on_records = rev.pairs is None
        width = rev.counter_width if last else 1  # the best case counts 1 a pair
        wait = np.empty(rev.n_pairs if last or not on_records else 0,
                        {1: np.uint8, 2: np.uint16, 4: np.int32}[width])
        kernel().layers(
            _i64(rev.n_pairs), _i64(n_in), _data(rev.ptr), _data_or_null(rev.pairs),
            _data_or_null(rev.blocks), _data_or_null(rev.masks),
            _data(np.ascontiguousarray(solvable).view(np.uint8)), _data(rev.pending),
            _i64(last), _data(wait), _i64(width),
            _data(np.empty(-(-rev.n_pairs // 64) if on_records else 0, np.uint64)),
            _data(steps), _data(cell_steps), _data(layer), _i64(frontier.size),
            _data(np.empty_like(layer)))
        return steps, cell_steps
    solvable = np.repeat(solvable, n_in)
    pending = rev.pending.copy() if last else None
    t = 0
    while frontier.size:
        preds = rev.of(frontier)
        preds = preds[solvable[preds]]
        if pending is not None:
            np.subtract.at(pending, preds, 1)
            pairs = preds[pending[preds] == 0]  # with repeats: the writes are idempotent
        else:
            pairs = preds[steps[preds] < 0]
        t += 1
        frontier = _resolve(pairs, t, n_in, steps, cell_steps)
    return steps, cell_steps


def _resolve(pairs: np.ndarray, t: int, n_in: int, steps: np.ndarray,
             cell_steps: np.ndarray) -> np.ndarray:
    """Mark pairs resolved at step t; their cells not resolved before form the next frontier."""
    steps[pairs] = t
    cells = pairs // n_in
    frontier = np.unique(cells[cell_steps[cells] < 0])
    cell_steps[frontier] = t
    return frontier


def worst_case(abst: Abstraction, rev: Reverse) -> tuple[np.ndarray, np.ndarray]:
    """Steps to the goal each pair of ``rev``, and each cell, guarantees whatever the
    successors (-1: never)."""
    return layers(rev, abst.goal_inside & ~abst.avoid_meets, ~abst.terminal & ~abst.avoid_meets,
                  last=True)


def policy_steps(abst: Abstraction, policy: np.ndarray) -> np.ndarray:
    """Steps to the goal each cell guarantees under one input per cell, (n_cells,) int64
    (-1: never): :func:`worst_case` on the closed loop's relation (certq.certificate.reach
    says why it bounds the true steps). ``policy`` holds valid input ids."""
    n = abst.n_cells
    pairs = np.arange(n, dtype=np.int64) * abst.n_inputs + policy
    start = abst.indptr[pairs].astype(np.int64)
    count = abst.indptr[pairs + 1].astype(np.int64) - start
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(count, out=indptr[1:])
    closed_loop = Reverse(indptr, abst.indices[concat_ranges(start, count)], n, 1)
    return worst_case(abst, closed_loop)[1]


def _best_case(abst: Abstraction, rev: Reverse) -> tuple[np.ndarray, np.ndarray]:
    """Steps to the goal each pair, and each cell, allows with the luckiest successors
    (-1: never)."""
    at_goal = abst.goal_meets & ~abst.avoid_inside  # worth 0 in q_high: hi_term = 0
    return layers(rev, at_goal, ~at_goal & ~abst.avoid_inside, last=False)


def _residuals(backup: Backup, q_low: np.ndarray, q_high: np.ndarray,
               values: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[float, float]:
    """Backup.residuals: one sweep (compiled where the kernel is) from the tables' values,
    given (as :func:`tables` returns them) or computed."""
    v_low, v_high = backup.values(q_low, q_high) if values is None else values
    return backup.step(v_low, v_high, q_low, q_high, tables=False).change


class Tables(NamedTuple):
    """The games' tables, their values (:meth:`Backup.values`), and which value indices (the
    step counts, then never) the pairs of each class of :func:`cell_classes` take, a row per
    class (:func:`tables`)."""

    q_low: np.ndarray
    q_high: np.ndarray
    v_low: np.ndarray
    v_high: np.ndarray
    seen_low: np.ndarray  # (2, n_value) bool
    seen_high: np.ndarray  # (3, n_value) bool


def cell_classes(abst: Abstraction) -> tuple[np.ndarray, np.ndarray]:
    """Each cell's class for :func:`game_residuals`, (low, high), uint8 (n_cells,).

    Low: 1 for the cells the worst-case game solves (neither terminal nor meeting an avoid
    box), whose terminal value (+inf, or 0 where they meet the goal) lies above any backup,
    else 0. High: 1 for the non-terminal cells the best-case game solves with no terminal value
    (-inf), 2 for those that meet an avoid box (``v_avoid``, which is ``never``), else 0.
    """
    live = ~abst.terminal
    low = (live & ~abst.avoid_meets).view(np.uint8)
    solved = live & ~abst.goal_meets  # at the goal in q_high: goal_meets & ~avoid_inside
    high = solved.view(np.uint8) + (solved & abst.avoid_meets).view(np.uint8)
    return low, high


def tables(backup: Backup, low_steps: np.ndarray, high_steps: np.ndarray,
           value: np.ndarray) -> Tables:
    """The games' tables from their pairs' steps (``value[t]`` for t steps, its last entry for
    -1: never; 0 at the goal), and their values as :meth:`Backup.values` gives them (OUTSIDE
    worth ``v_out``, GOAL 0): in one pass by ``game_tables`` of the compiled kernel, else in
    numpy (the same arrays)."""
    abst = backup.abstraction
    shape = (abst.n_cells, abst.n_inputs)
    at_low = abst.goal_inside & ~abst.avoid_meets
    at_high = abst.goal_meets & ~abst.avoid_inside
    classes = cell_classes(abst)
    seen = (np.zeros((2, value.size), bool), np.zeros((3, value.size), bool))
    lib = kernel()
    if lib is None:
        q_low = value[low_steps].reshape(shape)
        q_low[at_low] = 0.0
        q_high = value[high_steps].reshape(shape)
        q_high[at_high] = 0.0
        for mark, cls, steps in zip(seen, classes, (low_steps, high_steps)):
            mark[np.repeat(cls, abst.n_inputs), steps] = True  # -1: the last index, never
        return Tables(q_low, q_high, *backup.values(q_low, q_high), *seen)
    q_low, q_high = np.empty(shape), np.empty(shape)
    v_low, v_high = np.empty(abst.n_cells + 2), np.empty(abst.n_cells + 2)
    lib.game_tables(_i64(abst.n_cells), _i64(abst.n_inputs), _data(low_steps),
                    _data(high_steps), _data(np.ascontiguousarray(value, float)),
                    _i64(value.size), _data(at_low.view(np.uint8)),
                    _data(at_high.view(np.uint8)), *map(_data, classes),
                    _data(np.array([backup.terminal.v_out, 0.0])), _data(q_low), _data(q_high),
                    _data(v_low), _data(v_high), *(_data(m.view(np.uint8)) for m in seen))
    return Tables(q_low, q_high, v_low, v_high, *seen)


def game_residuals(backup: Backup, cost: float, value: np.ndarray,
                   solved: Tables) -> tuple[float, float]:
    """The residuals of the games' tables, as one sweep (:func:`_residuals`) gives them or
    above, without the sweep over every transition.

    In the games' fixed points, a pair the worst-case game solves in t >= 1 steps has
    successors that take at most t - 1 steps, one of them exactly t - 1, and one it never
    solves has a successor worth ``never``; in the best case, at least t - 1 with one exactly,
    and only successors worth ``never``. Where ``w`` (0 at step 0, then ``value``) decreases
    with the steps and stays above ``never``, the least (greatest) successor value of such a
    pair is ``w[t - 1]`` (``never``), and its backup is ``cost + gamma w[t - 1]`` rounded down
    (up), combined with its cell's terminal value (:func:`cell_classes`): one number per step
    count and class, the sweep's. The worst-case game's unsolved non-terminal cells that meet
    an avoid box hold ``never``, their terminal value, whose combination with any backup lies
    in [min(never, b), never], b the backup of ``never``: their term is bounded by that of
    ``never``. The best-case game's cells at the goal hold 0, their terminal value, above any
    backup, which is negative for a cost at most -1e-300. Terminal cells are backed up one by
    one (:meth:`Backup.targets`). Where ``w`` does not decrease, or the cost is nearer 0, the
    sweep runs. tests/test_game_tables.py checks the result against the sweep's."""
    q_low, q_high, v_low, v_high, seen_low, seen_high = solved
    never = value[-1]
    w = value.copy()
    w[0] = 0.0  # the goal's cells and GOAL
    gamma = np.float64(backup.gamma)
    # A cost this far from 0 keeps the backup of 0, c + gamma 0 rounded up twice, below 0.
    if not (np.all(w[1:-1] <= w[:-2]) and np.all(w[:-1] >= never) and cost <= -1e-300):
        return _residuals(backup, q_low, q_high, (v_low, v_high))
    before = np.append(np.append(np.nan, w[:-2]), never)  # the successor value at index t
    with np.errstate(invalid="ignore"):
        low_t = down(cost + down(gamma * before))
        high_t = up(cost + up(gamma * before))
    abst = backup.abstraction
    cells = np.flatnonzero(abst.terminal)
    pairs = pair_ids(cells, abst.n_inputs)
    low, high = backup.targets(pairs, v_low, v_high)
    ring = bool((abst.avoid_meets & ~abst.terminal).any())
    low_got = [low, low_t[seen_low[1]], np.minimum(never, low_t[-1:]) if ring else []]
    low_want = [q_low.reshape(-1)[pairs], value[seen_low[1]], [never] if ring else []]
    high_got = [high, high_t[seen_high[1]], np.maximum(never, high_t[seen_high[2]])]
    high_want = [q_high.reshape(-1)[pairs], value[seen_high[1]], value[seen_high[2]]]
    # A 0 term on both sides: with no term at all (every live cell at the goal) the result is
    # still 0 rounded up, as the sweep's is.
    return (max_change(np.concatenate(low_got + [[0.0]]), np.concatenate(low_want + [[0.0]])),
            max_change(np.concatenate(high_got + [[0.0]]), np.concatenate(high_want + [[0.0]])))


kernel = solve_kernel
"""The compiled ``solve_kernel.c``, or None (no C compiler, or ``CERTQ_NATIVE=0``)."""


def _data(a: np.ndarray) -> object:
    """A C pointer to a contiguous array; it holds the array, so a temporary stays alive
    through the call."""
    return a.ctypes


def _data_or_null(a: np.ndarray | None) -> object:
    """:func:`_data`, or a NULL pointer for None."""
    return ctypes.c_void_p() if a is None else _data(a)


def _i64(n: int) -> ctypes.c_int64:
    return ctypes.c_int64(n)


def solve_game(backup: Backup, cost: float, init: float, progress: Progress | None) -> Solution:
    """Both fixed points from the two games, and their residuals from one sweep."""
    abst, gamma = backup.abstraction, backup.gamma
    rev = abst.reverse()
    low_steps, low_cells = worst_case(abst, rev)
    high_steps, high_cells = _best_case(abst, rev)
    # V of each step count that occurs (the elementwise operations of steps_value on all
    # pairs, on fewer of them), and the worst value last, where step -1 reads it.
    top = int(max(low_steps.max(), high_steps.max(), 0))
    value = np.append(steps_value(np.arange(top + 1), cost, gamma), backup.terminal.v_out)
    solved = tables(backup, low_steps, high_steps, value)
    res_low, res_high = game_residuals(backup, cost, value, solved)
    q_low, q_high = solved.q_low, solved.q_high
    if progress is not None:
        progress(1, 1)
    longest = int(max(low_cells.max(), high_cells.max(), 0))
    return Solution(abst, gamma, q_low, q_high, "game", longest, res_low, res_high, init,
                    {"steps_low": low_cells, "steps_high": high_cells})
