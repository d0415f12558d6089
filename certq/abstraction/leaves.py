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
    flags = _terminal_leaves(model, partition, np.arange(partition.size))
    counts, indices, g_low, g_high = _leaves(model, partition, inputs, enclosure,
                                             np.arange(partition.size), flags)
    indptr = np.zeros(counts.size + 1, index_type(int(counts.sum())))
    np.cumsum(counts, out=indptr[1:])
    return Abstraction(model=model, grid=partition, inputs=inputs, method=enclosure,
                       indptr=indptr, indices=indices, g_low=g_low, g_high=g_high,
                       **dict(zip(_FLAGS, flags)))


def split_abstraction(abst: Abstraction, leaves: object, axes: object) -> Abstraction:
    """``abstract_leaves`` over ``abst.grid.split(leaves, axes)``, rebuilding only what the
    split changes: the halves, and the leaves with a pair whose successors meet a split leaf
    (its successor box is the same, the leaves it meets are not). Every other pair keeps its
    successors, renumbered, and every kept leaf its reward bounds and terminal flags. The
    result equals a build from scratch entry for entry (tests/test_leaves.py)."""
    old = abst.grid
    if not isinstance(old, Partition):
        raise ValueError("split_abstraction needs an abstraction over a Partition "
                         "(abstract_leaves)")
    new = old.split(leaves, axes)
    n, k = old.size, abst.n_inputs
    split = np.zeros(n + 2, bool)
    split[np.asarray(leaves, np.int64).reshape(-1)] = True
    kept = np.flatnonzero(~split[:n])
    renumber = np.full(n + 2, -1, np.int64)
    renumber[kept] = np.arange(kept.size)
    renumber[n:] = (new.size, new.size + 1)
    counts = np.diff(abst.indptr).astype(np.int64)
    meets = np.repeat(np.arange(abst.n_pairs), counts)[split[abst.indices]] // k
    again = np.zeros(n, bool)
    again[meets] = True
    again = again[kept]  # per kept leaf, in its new numbering
    todo = np.concatenate([np.flatnonzero(again), np.arange(kept.size, new.size)])
    flags = [np.concatenate([getattr(abst, f)[kept], t[kept.size:]]) for f, t in zip(
        _FLAGS, _terminal_leaves(abst.model, new, np.arange(kept.size, new.size), kept.size))]
    built = _leaves(abst.model, new, abst.inputs, abst.method, todo,
                    [f[todo] for f in flags])
    copied = np.flatnonzero(~again)
    old_pairs = _pairs(kept[copied], k)
    new_counts = np.zeros(new.size * k, np.int64)
    new_counts[_pairs(copied, k)] = counts[old_pairs]
    new_counts[_pairs(todo, k)] = built[0]
    indptr = np.zeros(new_counts.size + 1, index_type(int(new_counts.sum())))
    np.cumsum(new_counts, out=indptr[1:])
    indices = np.empty(int(indptr[-1]), np.int32)
    starts = indptr[:-1].astype(np.int64)
    source = concat_ranges(abst.indptr[old_pairs].astype(np.int64), counts[old_pairs])
    indices[concat_ranges(starts[_pairs(copied, k)], counts[old_pairs])] = \
        renumber[abst.indices[source]]
    indices[concat_ranges(starts[_pairs(todo, k)], built[0])] = built[1]
    g_low, g_high = np.empty((new.size, k)), np.empty((new.size, k))
    g_low[copied], g_high[copied] = abst.g_low[kept[copied]], abst.g_high[kept[copied]]
    g_low[todo], g_high[todo] = built[2], built[3]
    return Abstraction(model=abst.model, grid=new, inputs=abst.inputs, method=abst.method,
                       indptr=indptr, indices=indices, g_low=g_low, g_high=g_high,
                       **dict(zip(_FLAGS, flags)))


_FLAGS = ("goal_inside", "goal_meets", "avoid_inside", "avoid_meets")


def _pairs(leaves: np.ndarray, k: int) -> np.ndarray:
    """The pair ids of leaves, k inputs each, leaf by leaf."""
    return (leaves[:, None] * k + np.arange(k)).reshape(-1)


def _leaves(model: Model, partition: Partition, inputs: InputSet, enclosure: str,
            leaves: np.ndarray, flags: list) -> tuple[np.ndarray, ...]:
    """Successor counts and ids of every pair of ``leaves`` (in their order) and their reward
    bounds, slab by slab; ``flags`` are their terminal flags (``_FLAGS`` order)."""
    terminal = flags[0] | flags[2]
    lo, hi = partition.bounds(leaves)
    pieces = [(np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros((0, inputs.size)),
               np.zeros((0, inputs.size)))]
    for start in range(0, leaves.size, SLAB_LEAVES):
        at = slice(start, min(start + SLAB_LEAVES, leaves.size))
        rows = Slab.of_leaves(lo[at], hi[at], at)
        pieces.append(_slab(model, partition, inputs, enclosure, rows, terminal[at]))
    return tuple(np.concatenate(parts) for parts in zip(*pieces))


def _terminal_leaves(model: Model, partition: Partition, leaves: np.ndarray,
                     offset: int = 0) -> list[np.ndarray]:
    """Per leaf of ``leaves``: inside/meets the goal, inside one/meets some avoid box, decided
    as ``build._terminal_cells`` decides them on cells (meeting an avoid box on the box that
    holds the exact leaf too); ``offset`` zeros in front of each (the leaves before them)."""
    none = np.zeros(offset + leaves.size, bool)
    goal = model.goal

    def where(box: tuple, test, exact: bool = False) -> np.ndarray:
        return np.concatenate([none[:offset], partition.cells_where(box, test, exact, leaves)])

    goal_inside = where(goal, box_inside) if goal is not None else none
    goal_meets = where(goal, box_meets) if goal is not None else none
    avoid_inside, avoid_meets = none.copy(), none.copy()
    for b in model.avoid:
        avoid_inside |= where(b, box_inside)
        avoid_meets |= where(b, box_meets, exact=True)
    return [goal_inside, goal_meets, avoid_inside, avoid_meets]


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
