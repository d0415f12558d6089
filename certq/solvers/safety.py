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
relation read backwards (:class:`certq.solvers.games.Reverse`): time linear in the
transitions, vectorised per round of the elimination in numpy.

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

import math

import numpy as np

from certq._checks import Progress
from certq.abstraction import Abstraction
from certq.solution import Solution
from certq.solvers.games import Reverse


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
    rev = Reverse(abst.indptr, abst.indices, abst.n_cells, abst.n_inputs, layout="entries")
    winning, safe_pairs, rounds_low = safe_set(abst, rev)
    hopeful, hopeful_pairs, rounds_high = hopeful_set(abst, rev)
    del rev
    shape = (abst.n_cells, abst.n_inputs)
    q_low = np.where(safe_pairs, 0.0, fail).reshape(shape)
    q_high = np.where(hopeful_pairs, 0.0, fail).reshape(shape)
    if progress is not None:
        progress(1, 1)
    return Solution(abst, gamma, q_low, q_high, "safety", max(rounds_low, rounds_high), 0.0, 0.0,
                    0.0, {"winning": winning, "hopeful": hopeful})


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
