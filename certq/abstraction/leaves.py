"""Sigma_D over the leaves of a partition (:mod:`certq.abstraction.partition`): the successor
leaves of every (leaf, input) pair and the reward bounds, with the enclosures of the uniform
grid (:mod:`certq.abstraction.enclosures`) on slabs of leaves, and the leaves a box meets in
place of a grid's index ranges. On a partition that is its base grid it builds the grid's
abstraction, entry for entry (tests/test_leaves.py).
"""

from __future__ import annotations

import numpy as np

from certq.abstraction.csr import concat_ranges, index_type
from certq.abstraction.enclosures import METHODS, reward_bounds, successor_boxes
from certq.abstraction.grid import InputSet, box_inside, box_meets
from certq.abstraction.partition import Partition
from certq.abstraction.relation import Abstraction
from certq.abstraction.slab import Slab
from certq.abstraction.successors import overflow
from certq.model import Model

SLAB_LEAVES = 1 << 14
"""Leaves enclosed together: large enough for numpy, small for the cache."""


def abstract_leaves(model: Model, partition: Partition, inputs: InputSet,
                    enclosure: str = "jacobian") -> Abstraction:
    """Sigma_D over the partition's leaves, as :func:`certq.abstract` builds it over a grid;
    ``Abstraction.grid`` is the partition. The sound enclosures of ``METHODS`` but the global
    "lipschitz" one (its constants are bounded over a grid's slabs)."""
    if enclosure not in METHODS or enclosure == "lipschitz":
        raise ValueError(f"enclosure must be one of {[m for m in METHODS if m != 'lipschitz']}, "
                         f"got {enclosure!r}")
    goal_inside, goal_meets, avoid_inside, avoid_meets = _terminal_leaves(model, partition)
    terminal = goal_inside | avoid_inside
    lo, hi = partition.bounds(np.arange(partition.size))
    pieces = []
    for start in range(0, partition.size, SLAB_LEAVES):
        stop = min(start + SLAB_LEAVES, partition.size)
        rows = Slab.of_leaves(lo[start:stop], hi[start:stop], slice(start, stop))
        pieces.append(_slab(model, partition, inputs, enclosure, rows, terminal[start:stop]))
    counts = np.concatenate([c for c, _, _, _ in pieces])
    indptr = np.zeros(counts.size + 1, index_type(int(counts.sum())))
    np.cumsum(counts, out=indptr[1:])
    return Abstraction(model=model, grid=partition, inputs=inputs, method=enclosure,
                       indptr=indptr, indices=np.concatenate([i for _, i, _, _ in pieces]),
                       g_low=np.concatenate([g for _, _, g, _ in pieces]),
                       g_high=np.concatenate([g for _, _, _, g in pieces]),
                       goal_inside=goal_inside, goal_meets=goal_meets,
                       avoid_inside=avoid_inside, avoid_meets=avoid_meets)


def _terminal_leaves(model: Model, partition: Partition) -> tuple[np.ndarray, ...]:
    """Per leaf: inside/meets the goal, inside one/meets some avoid box, decided as
    ``build._terminal_cells`` decides them on cells (meeting an avoid box on the box that holds
    the exact leaf too)."""
    none = np.zeros(partition.size, bool)
    goal = model.goal
    goal_inside = partition.leaves_where(goal, box_inside) if goal is not None else none
    goal_meets = partition.leaves_where(goal, box_meets) if goal is not None else none
    avoid_inside, avoid_meets = none.copy(), none.copy()
    for b in model.avoid:
        avoid_inside |= partition.leaves_where(b, box_inside)
        avoid_meets |= partition.leaves_where(b, box_meets, exact=True)
    return goal_inside, goal_meets, avoid_inside, avoid_meets


def _slab(model: Model, partition: Partition, inputs: InputSet, enclosure: str, rows: Slab,
          terminal: np.ndarray) -> tuple[np.ndarray, ...]:
    """One slab's successor counts, successor ids (leaves, then OUTSIDE and GOAL per pair, as
    the grid's relation stores them) and reward bounds."""
    g_lo, g_hi = reward_bounds(model, rows, inputs)
    lo, hi, undefined = successor_boxes(model, rows, inputs, enclosure, None)
    m = undefined.size
    lo, hi = [a.reshape(m) for a in lo], [a.reshape(m) for a in hi]
    live = ~np.repeat(terminal, inputs.size)
    out, goal = overflow(lo, hi, model.state_bounds, model.goal)
    out = (out | undefined.reshape(m)) & live
    goal &= live
    blo, bhi = np.stack(lo, axis=1), np.stack(hi, axis=1)
    blo[~live] = np.nan  # a terminal pair has no successors
    found, ids = partition.meeting(blo, bhi)
    inner = np.diff(found)
    counts = inner + out + goal
    starts = np.cumsum(counts) - counts
    indices = np.empty(int(counts.sum()), np.int32)
    indices[concat_ranges(starts, inner)] = ids
    n = partition.size
    indices[(starts + inner)[out]] = n
    indices[(starts + inner + out)[goal]] = n + 1
    return counts, indices, g_lo, g_hi
