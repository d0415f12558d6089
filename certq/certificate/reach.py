"""Reach certificates: for every cell, the most steps the refined controller needs to the goal.

Fix the policy pi (one input cell per state cell, e.g. argmax_a q_low, the ``"low"``
controller). The abstraction's closed loop under pi is a graph: cell s has the successors
Delta(s, pi(s)). T(s) is its longest path to the goal:

* T(s) = 0 for cells inside the goal (and in no avoid box);
* T(s) = inf for cells that meet an avoid box, and whenever Delta(s, pi(s)) holds OUTSIDE, an
  avoid cell, a cell of infinite T, or lies on a cycle;
* otherwise T(s) = 1 + max over the successors (the GOAL pseudo-successor counts 0).

Soundness: let x be a state whose cell is s, the partition cell that ``cell_of`` returns and
the controller looks up (a point on an edge shared by two cells belongs to one of them only).
If x is not in the goal, the controller applies the input of pi(s), so the true successor lies
in a cell of Delta(s, pi(s)), or in the goal beyond the box (GOAL); by induction on T, x
reaches the goal within T(s) steps, never leaving the box or entering an avoid box on the way.
Cells partly in the goal get the T of their other points (the goal points need 0). The bound
is a property of the graph and the policy only: it holds whatever the reward, the solver or the
tables were; the reward decides only whether the policy tries to reach the goal.

T is the worst-case game of certq.solvers (``worst_case``) on this graph, one input per cell,
by its backward layering: a cell is resolved at layer t when the last successor of its chosen
pair was resolved at layer t - 1; cells never resolved keep inf. The layers are the longest
paths, so no cell is visited more than once.
"""

from __future__ import annotations

import numpy as np

from certq._checks import check_instance
from certq.abstraction import Abstraction
from certq.abstraction.grid import region_box
from certq.solvers import policy_steps


def reach_steps(abst: Abstraction, policy: np.ndarray) -> np.ndarray:
    """T(s) for every cell, (n_cells,) float, inf where the goal is not certified."""
    check_instance(abst, Abstraction, "abst")
    policy = np.asarray(policy)
    if policy.shape != (abst.n_cells,) or policy.dtype.kind not in "iu" \
            or np.any((policy < 0) | (policy >= abst.n_inputs)):
        raise ValueError(f"policy must be {abst.n_cells} input ids in [0, {abst.n_inputs})")
    if not abst.sound:
        raise ValueError(f"the abstraction (method {abst.method!r}) does not over-approximate "
                         f"the transitions: it certifies no reach time")
    steps = policy_steps(abst, policy)
    return np.where(steps >= 0, steps, np.inf)


def region_cells(abst: Abstraction, lo: object, hi: object) -> np.ndarray:
    """Ids of the cells that hold a point of the closed box [lo, hi] (it may be flat, e.g.
    v = 0): the cells ``cell_of`` returns for its points, the ones the controller looks up.
    A bound over them holds for every state of the box, since a state's certificate is that
    of the cell holding it (a state on an edge shared by two cells is in the upper one only)."""
    lo, hi = region_box(lo, hi, abst.grid.lo, abst.grid.hi)
    return abst.grid.cells_holding(lo, hi)


def region_steps(abst: Abstraction, steps: np.ndarray, lo: object, hi: object) -> float:
    """The most certified steps over the cells holding a point of [lo, hi]: a bound for all
    its states."""
    return float(np.max(np.asarray(steps)[region_cells(abst, lo, hi)]))
