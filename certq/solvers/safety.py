"""The safety (invariance) game: stay in the state box and out of the avoid boxes forever.

``solve(abst, gamma, objective="safety")`` computes two greatest fixed points of the relation,
without iterating to a tolerance, by eliminating cells backwards as SCOTS does:

* ``winning`` (the pessimistic game, nature plays against us): the cells that meet no avoid
  box and have an input all of whose successors are winning cells. A pair dies at its first
  successor known to lose (OUTSIDE, GOAL, a losing cell); a cell loses when all its pairs
  are dead.
* ``hopeful`` (the optimistic game, nature cooperates): the cells that do not lie inside an
  avoid box and have an input some successor of which is hopeful. A pair dies when its last
  successor cell loses; a cell loses when all its pairs are dead.

Each cell joins the frontier once and each entry of the relation is read once, from the
relation read backwards: time linear in the transitions. ``certq/native/safety_kernel.c``
reads it backwards and runs both games in one call where a C compiler is found; the numpy
twin (:class:`certq.abstraction.Reverse`, vectorised per round of the elimination) gives the
same sets and the same rounds.

The goal plays no role: GOAL (the successor box meets the goal beyond the state box) has left
the box, a failure. Cells inside the goal are terminal for reaching it, so the abstraction
holds no transitions for them: they are never winning, and always hopeful (their pairs are
worth 0 in ``q_high``), which keeps both tables sound. Leave the goal out of a safety model.

The tables hold two values, 0 and the failure value F (:func:`failure_value`): ``q_low`` is 0
exactly on the pairs of winning cells whose successors are all winning, ``q_high`` exactly on
the pairs of hopeful cells with a hopeful successor (every pair of a hopeful cell inside the
goal). They bound the true safety value (docs/abstraction.md, "Safety"); they are exact fixed
points of the safety operators, so both residuals are 0, and they do not depend on gamma.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np

from certq import native
from certq._checks import Progress
from certq.abstraction import Abstraction, Reverse
from certq.solution import Solution


def failure_value(abst: Abstraction) -> float:
    """F, the value of a state that no controller keeps safe (leaving the box and entering an
    avoid box alike): the model's ``outside_value`` (negative or -inf), -inf when it has none."""
    value = abst.model.outside_value
    if value is None:
        return -math.inf
    if not value < 0:
        raise ValueError(f"objective='safety' needs a negative outside_value (the value of "
                         f"failing; 0 is the value of staying safe), got {value!r}")
    return float(value)


def solve_safety(abst: Abstraction, gamma: float, progress: Progress | None) -> Solution:
    """Both tables of the safety objective from the two games (module docstring)."""
    fail = failure_value(abst)
    winning, safe_pairs, rounds_low, hopeful, hopeful_pairs, rounds_high = games(abst)
    shape = (abst.n_cells, abst.n_inputs)
    q_low = np.where(safe_pairs, 0.0, fail).reshape(shape)
    q_high = np.where(hopeful_pairs, 0.0, fail).reshape(shape)
    if progress is not None:
        progress(1, 1)
    return Solution(abst, gamma, q_low, q_high, "safety", max(rounds_low, rounds_high), 0.0, 0.0,
                    0.0, {"winning": winning, "hopeful": hopeful})


def games(abst: Abstraction) -> tuple[np.ndarray, np.ndarray, int, np.ndarray, np.ndarray,
                                       int]:
    """:func:`safe_set` and :func:`hopeful_set`: compiled in one call where a C compiler is
    found, else by numpy on the relation read backwards."""
    lib = native.kernel("safety_kernel.c")
    if lib is not None and abst.n_pairs <= np.iinfo(np.int32).max:
        return _compiled_games(lib, abst)
    rev = Reverse(abst.indptr, abst.indices, abst.n_cells, abst.n_inputs, layout="entries")
    return (*safe_set(abst, rev), *hopeful_set(abst, rev))


def _compiled_games(lib: ctypes.CDLL, abst: Abstraction) -> tuple:
    """Both games by ``safety_kernel.c``: the same sets and rounds as the numpy twin."""
    n, n_pairs = abst.n_cells, abst.n_pairs
    indptr = abst.indptr if abst.indptr.dtype == np.int32 else abst.indptr.astype(np.int64)
    indptr = np.ascontiguousarray(indptr)
    indices = np.ascontiguousarray(abst.indices, np.int32)
    lost_low = (abst.avoid_meets | abst.goal_inside).astype(np.uint8)
    lost_high = abst.avoid_inside.astype(np.uint8)
    at_goal = (abst.goal_inside & ~abst.avoid_inside).astype(np.uint8)
    live_low, live_high = np.empty(n_pairs, np.uint8), np.empty(n_pairs, np.uint8)
    rounds = np.zeros(2, np.int64)
    scratch = (np.empty(n + 1, np.int64), np.empty(n, np.int64),
               np.empty(indices.size, np.int32), np.empty(n_pairs, np.int32),
               *(np.empty(n, np.int32) for _ in range(3)))
    lib.safety_games(ctypes.c_int64(n), ctypes.c_int64(abst.n_inputs), indptr.ctypes,
                     ctypes.c_int64(indptr.dtype == np.int64), indices.ctypes, lost_low.ctypes,
                     lost_high.ctypes, at_goal.ctypes, live_low.ctypes, live_high.ctypes,
                     rounds.ctypes, *(a.ctypes for a in scratch))
    return (lost_low == 0, live_low.view(bool), int(rounds[0]), lost_high == 0,
            live_high.view(bool), int(rounds[1]))


def _leaving(abst: Abstraction, rev: Reverse) -> np.ndarray:
    """Pair ids (with repeats) of the entries OUTSIDE and GOAL: successors beyond the box."""
    return rev.of(np.array([abst.n_cells, abst.n_cells + 1]))


def safe_set(abst: Abstraction, rev: Reverse) -> tuple[np.ndarray, np.ndarray, int]:
    """The winning cells (n_cells,), the pairs all of whose successors are winning cells
    (n_pairs,), and the rounds of the elimination."""
    pending = (np.diff(abst.indptr) > 0).astype(np.int64)
    pending[_leaving(abst, rev)] = 0
    lost = abst.avoid_meets | abst.goal_inside
    return _eliminate(rev, pending, lost, np.ones(abst.n_cells, bool))


def hopeful_set(abst: Abstraction, rev: Reverse) -> tuple[np.ndarray, np.ndarray, int]:
    """The hopeful cells (n_cells,), the pairs with a hopeful successor or of a hopeful cell
    inside the goal (n_pairs,), and the rounds of the elimination."""
    pending = np.diff(abst.indptr).astype(np.int64)
    np.subtract.at(pending, _leaving(abst, rev), 1)
    at_goal = abst.goal_inside & ~abst.avoid_inside
    hopeful, pairs, rounds = _eliminate(rev, pending, abst.avoid_inside.copy(), ~at_goal)
    pairs |= np.repeat(at_goal, abst.n_inputs)
    return hopeful, pairs, rounds


def _eliminate(rev: Reverse, pending: np.ndarray, lost: np.ndarray,
               mortal: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """The greatest set of cells that keeps, for each ``mortal`` cell, a live pair.

    A pair is live while ``pending`` (int64, updated in place) is positive; each entry of a
    pair on a lost cell takes one from it. ``lost`` (updated in place) marks the cells lost
    from the start; a mortal cell is lost when its last pair dies. Returns the cells kept,
    their live pairs and the number of rounds.
    """
    n_in = rev.n_in
    live = np.count_nonzero((pending > 0).reshape(-1, n_in), axis=1)
    lost |= mortal & (live == 0)
    frontier = np.flatnonzero(lost)
    rounds = 0
    while frontier.size:
        preds = rev.of(frontier)
        preds = preds[pending[preds] > 0]
        np.subtract.at(pending, preds, 1)
        cells = np.unique(preds[pending[preds] <= 0]) // n_in
        np.subtract.at(live, cells, 1)
        frontier = np.unique(cells[(live[cells] == 0) & mortal[cells] & ~lost[cells]])
        lost[frontier] = True
        rounds += 1
    return ~lost, (pending > 0) & np.repeat(~lost, n_in), rounds
