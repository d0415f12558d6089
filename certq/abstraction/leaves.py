"""Sigma_D over the leaves of a partition (:mod:`certq.abstraction.partition`): the successor
leaves of every (leaf, input) pair and the reward bounds, with the enclosures of the uniform
grid (:mod:`certq.abstraction.enclosures`) on slabs of leaves, and the leaves a box meets in
place of a grid's index ranges. On a partition that is its base grid it builds the grid's
abstraction, entry for entry (tests/test_leaves.py).
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from certq.abstraction.csr import concat_ranges, index_type, pair_ids
from certq.abstraction.enclosures import METHODS, reward_bounds, successor_boxes
from certq.abstraction.grid import MAX_CELLS, Grid, InputSet, box_inside, box_meets
from certq.abstraction.partition import Partition
from certq.abstraction.relation import Abstraction
from certq.abstraction.slab import Slab
from certq.abstraction.successors import overflow
from certq.model import Model

SLAB_LEAVES = 1 << 14
"""Leaves enclosed together: large enough for numpy, small for the cache."""
SLAB_PAIRS = 1 << 16
"""Pairs of a slab of grid rows, as certq.abstract's."""
CHUNK_LEAVES = 1 << 20
"""Leaves whose boxes are held at once (16 k n bytes each, k inputs, n states)."""
_DENSE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""Per model, per (enclosure, number of inputs): how many cells a grid row encloses in the
time a slab of leaves encloses one leaf (measured once, :func:`dense`)."""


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
    old_pairs = pair_ids(kept[copied], k)
    new_counts = np.zeros(new.size * k, np.int64)
    new_counts[pair_ids(copied, k)] = counts[old_pairs]
    new_counts[pair_ids(todo, k)] = built[0]
    indptr = np.zeros(new_counts.size + 1, index_type(int(new_counts.sum())))
    np.cumsum(new_counts, out=indptr[1:])
    indices = np.empty(int(indptr[-1]), np.int32)
    starts = indptr[:-1].astype(np.int64)
    source = concat_ranges(abst.indptr[old_pairs].astype(np.int64), counts[old_pairs])
    indices[concat_ranges(starts[pair_ids(copied, k)], counts[old_pairs])] = \
        renumber[abst.indices[source]]
    indices[concat_ranges(starts[pair_ids(todo, k)], built[0])] = built[1]
    g_low, g_high = np.empty((new.size, k)), np.empty((new.size, k))
    g_low[copied], g_high[copied] = abst.g_low[kept[copied]], abst.g_high[kept[copied]]
    g_low[todo], g_high[todo] = built[2], built[3]
    return Abstraction(model=abst.model, grid=new, inputs=abst.inputs, method=abst.method,
                       indptr=indptr, indices=indices, g_low=g_low, g_high=g_high,
                       **dict(zip(_FLAGS, flags)))


_FLAGS = ("goal_inside", "goal_meets", "avoid_inside", "avoid_meets")


def _leaves(model: Model, partition: Partition, inputs: InputSet, enclosure: str,
            leaves: np.ndarray, flags: list) -> tuple[np.ndarray, ...]:
    """Successor counts and ids of every pair of ``leaves`` (in their order) and their reward
    bounds, CHUNK_LEAVES at a time; ``flags`` are their terminal flags (``_FLAGS`` order)."""
    terminal = flags[0] | flags[2]
    pieces = [(np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros((0, inputs.size)),
               np.zeros((0, inputs.size)))]
    for start in range(0, leaves.size, CHUNK_LEAVES):
        at = slice(start, min(start + CHUNK_LEAVES, leaves.size))
        boxes = _boxes(model, partition, inputs, enclosure, leaves[at])
        for first in range(0, boxes.size, SLAB_LEAVES):
            part = slice(first, min(first + SLAB_LEAVES, boxes.size))
            pieces.append(_successors(model, partition, boxes, part, terminal[at][part]))
    return tuple(np.concatenate(parts) for parts in zip(*pieces))


@dataclass
class _Boxes:
    """The successor boxes (pair by pair, (N k, n)), where the map may be undefined, and the
    reward bounds ((N, k)) of N leaves, filled slab by slab."""

    lo: np.ndarray
    hi: np.ndarray
    undefined: np.ndarray
    g_lo: np.ndarray
    g_hi: np.ndarray

    @property
    def size(self) -> int:
        return len(self.g_lo)

    @classmethod
    def empty(cls, n: int, k: int, dim: int) -> _Boxes:
        return cls(np.empty((n * k, dim)), np.empty((n * k, dim)), np.zeros(n * k, bool),
                   np.empty((n, k)), np.empty((n, k)))

    def put(self, rows: Slab, model: Model, inputs: InputSet, enclosure: str,
            where: np.ndarray, cells: np.ndarray) -> None:
        """Enclose the slab and keep its cells ``cells`` (ids within the slab) as the leaves
        at positions ``where``."""
        g_lo, g_hi = reward_bounds(model, rows, inputs)
        lo, hi, undefined = successor_boxes(model, rows, inputs, enclosure, None)
        k = inputs.size
        pairs, into = pair_ids(cells, k), pair_ids(where, k)
        for axis, (a, b) in enumerate(zip(lo, hi)):
            self.lo[into, axis] = a.reshape(-1)[pairs]
            self.hi[into, axis] = b.reshape(-1)[pairs]
        self.undefined[into] = undefined.reshape(-1)[pairs]
        self.g_lo[where], self.g_hi[where] = g_lo[cells], g_hi[cells]


def _boxes(model: Model, partition: Partition, inputs: InputSet, enclosure: str,
           leaves: np.ndarray) -> _Boxes:
    """The boxes of ``leaves``: on the rows of the refined grids that hold enough of them
    (:func:`_grid_rows`), the others in slabs of leaves."""
    boxes = _Boxes.empty(leaves.size, inputs.size, partition.dim)
    done = np.zeros(leaves.size, bool)
    # "local-lipschitz" takes its radius from a slab's widest cell: leaves go in slabs alone.
    rate = 0.0 if enclosure == "local-lipschitz" else \
        dense(model, partition.base, inputs, enclosure)
    if rate >= 2:  # below it, not even a row of leaves only would pay for the copies
        for rows, where, cells in _grid_rows(partition, leaves, inputs.size, rate):
            boxes.put(rows, model, inputs, enclosure, where, cells)
            done[where] = True
    rest = np.flatnonzero(~done)
    lo, hi = partition.bounds(leaves[rest])
    for start in range(0, rest.size, SLAB_LEAVES):
        at = slice(start, min(start + SLAB_LEAVES, rest.size))
        boxes.put(Slab.of_leaves(lo[at], hi[at], at), model, inputs, enclosure, rest[at],
                  np.arange(at.stop - at.start))
    return boxes


def dense(model: Model, base: Grid, inputs: InputSet, enclosure: str) -> float:
    """How many cells of grid rows cost one leaf of a slab of leaves, for this model and
    enclosure: timed once, on the base grid's first rows enclosed both ways (the same boxes,
    tests/test_leaves.py), so that the rows are used where they pay."""
    kept = _DENSE.setdefault(model, {})
    key = (enclosure, inputs.size)
    if key not in kept:
        row = base.size // base.shape[0]
        rows = Slab.of(base, 0, max(1, min(base.shape[0], SLAB_PAIRS // (row * inputs.size))))
        cells = np.arange(rows.cells.stop)
        seconds = []
        for slab in (rows, Slab.of_leaves(*base.cell_bounds(cells), slice(0, cells.size))):
            t0 = time.process_time()
            reward_bounds(model, slab, inputs)
            successor_boxes(model, slab, inputs, enclosure, None)
            seconds.append(time.process_time() - t0)
        kept[key] = seconds[1] / max(seconds[0], 1e-9)
    return kept[key]


def _grid_rows(partition: Partition, leaves: np.ndarray, k: int,
               rate: float) -> Iterator[tuple[Slab, np.ndarray, np.ndarray]]:
    """Slabs of whole rows (along axis 0) of the refined grids whose cells cost less than
    enclosing the ``leaves`` they hold one by one (``rate`` cells a leaf), with the positions
    of those leaves in ``leaves`` and their cell ids within the slab. A leaf of levels l is a
    cell of the grid of K 2^l cells (the same float edges), whose slabs share every term of
    the tapes that depends on only some axes."""
    nodes = partition.leaf_nodes[leaves]
    levels, index = partition.levels[nodes].astype(np.int64), partition.index[nodes]
    kinds, kind = np.unique(levels, axis=0, return_inverse=True)
    base = partition.base
    for j, level in enumerate(kinds):
        counts = [int(c) << int(lv) for c, lv in zip(base.shape, level)]
        if math.prod(counts) > MAX_CELLS:  # a grid of no use, and refused: leaves alone
            continue
        at = np.flatnonzero(kind.reshape(-1) == j)
        grid = Grid(base.lo, base.hi, counts)
        row = grid.size // grid.shape[0]
        rows, held = np.unique(index[at, 0], return_counts=True)
        dense = rows[held * rate >= 2 * row]  # twice as cheap, for the copies
        if not dense.size:
            continue
        flat = np.ravel_multi_index(tuple(index[at].T), grid.shape)
        per_slab = max(1, SLAB_PAIRS // (row * k))
        # Runs of consecutive dense rows, cut into slabs of at most per_slab rows.
        breaks = np.flatnonzero((np.diff(dense) != 1) | (np.arange(1, dense.size) % per_slab
                                                          == 0)) + 1
        for run in np.split(dense, breaks):
            start, stop = int(run[0]), int(run[-1]) + 1
            inside = (flat >= start * row) & (flat < stop * row)
            yield Slab.of(grid, start, stop), at[inside], flat[inside] - start * row


def _successors(model: Model, partition: Partition, boxes: _Boxes, part: slice,
                terminal: np.ndarray) -> tuple[np.ndarray, ...]:
    """The successor counts, successor ids (leaves, then OUTSIDE and GOAL per pair, as the
    grid's relation stores them) and reward bounds of the leaves ``part`` of ``boxes``."""
    k = boxes.g_lo.shape[1]
    pairs = slice(part.start * k, part.stop * k)
    blo, bhi = boxes.lo[pairs].copy(), boxes.hi[pairs]
    live = ~np.repeat(terminal, k)
    out, goal = overflow(list(blo.T), list(bhi.T), model.state_bounds, model.goal)
    out = (out | boxes.undefined[pairs]) & live
    goal &= live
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
    return counts, indices, boxes.g_lo[part], boxes.g_hi[part]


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
