"""An adaptive partition of the state box: a uniform base grid whose cells are split in halves,
one axis at a time, where a finer abstraction pays.

Every leaf is a cell of the base grid refined 2^l_k times along each axis k (the leaf's levels):
a cell of the uniform :class:`Grid` with K_k 2^l_k cells along axis k, whose edges are
fl(lo + (hi - lo) (i / K')). Leaves of different sizes share their common edges as the same
floats (i 2^l / (K 2^l) is i / K exactly, and every operation rounds monotonically), so the
leaves tile the box in floats as they do in reals. A point lies in the leaf whose half-open box
holds it, as :meth:`Grid.cell_of` places points: an interior edge belongs to the cell above it,
the top of the box to the last cell. :meth:`Partition.meeting` lists the leaves that hold some
point of a closed box under that rule, the successor sets of an abstraction over the leaves.

The splits form a binary tree over each base cell (its root): node arrays ``axis`` (the axis a
node is split along, -1 for a leaf), ``levels`` and ``index`` (per axis, the node's level and
its index in the grid refined to that level) and ``child`` (the lower half; the upper one is
``child + 1``). A partition is not changed in place: :meth:`Partition.split` returns a new one.
"""

from __future__ import annotations

import ctypes
from functools import cached_property

import numpy as np

from certq import native
from certq.abstraction.csr import concat_ranges
from certq.abstraction.grid import MAX_CELLS, OUTSIDE, Grid, exact_edges
from certq.abstraction.slab import Slab

MAX_LEVEL = 40
"""Splits of one base cell along one axis at most; the refined grids stop at MAX_CELLS cells an
axis too, where the exact edges' enclosures hold (:func:`exact_edges`)."""


KERNEL_MAX_DIM = 16
"""The most state dimensions ``partition_kernel.c`` holds (its MAX_DIM); numpy beyond."""


class Partition:
    """Leaves of dyadic splits of a uniform base grid's cells (see the module docstring)."""

    def __init__(self, base: Grid, axis: np.ndarray, levels: np.ndarray, index: np.ndarray,
                 child: np.ndarray) -> None:
        self.base = base
        self.axis, self.levels, self.index, self.child = axis, levels, index, child
        self.leaf_nodes = np.flatnonzero(axis < 0)
        self.leaf_id = np.full(axis.size, -1, np.int64)
        self.leaf_id[self.leaf_nodes] = np.arange(self.leaf_nodes.size)
        # The edge between the halves of each internal node (NaN at the leaves): the lookups
        # compare with it, they do not recompute it.
        self.middle = np.full(axis.size, np.nan)
        inner = np.flatnonzero(axis >= 0)
        self.middle[inner] = self._middle(inner)

    @classmethod
    def uniform(cls, base: Grid) -> Partition:
        """The base grid itself: one leaf per base cell, leaf i the base cell i."""
        n = base.size
        index = np.stack(np.unravel_index(np.arange(n), base.shape), axis=1).astype(np.int64)
        return cls(base, np.full(n, -1, np.int8), np.zeros((n, base.dim), np.uint8), index,
                   np.full(n, -1, np.int64))

    @property
    def size(self) -> int:
        """The number of leaves."""
        return int(self.leaf_nodes.size)

    @property
    def dim(self) -> int:
        return self.base.dim

    @property
    def lo(self) -> np.ndarray:
        return self.base.lo

    @property
    def hi(self) -> np.ndarray:
        return self.base.hi

    @cached_property
    def depths(self) -> np.ndarray:
        """Per leaf, the splits of its base cell on the way to it (the sum of its levels)."""
        return self.levels[self.leaf_nodes].sum(axis=1, dtype=np.int64)

    @property
    def depth(self) -> int:
        """The most splits of one base cell on the way to a leaf (0 for the base grid)."""
        return int(self.depths.max(initial=0))

    def describe(self) -> str:
        """How a report names the partition: its leaves and its base grid."""
        return f"{self.size:,} leaves over {' x '.join(map(str, self.base.shape))}"

    def share(self, mask: np.ndarray) -> float:
        """The share of the state box's volume in the leaves of ``mask`` (size,) bool: a leaf
        of levels l is 2^-(sum l) of its base cell."""
        depth = self.depths[np.asarray(mask, bool)]
        return float(np.sum(np.exp2(-depth.astype(float)))) / self.base.size

    def layout(self) -> dict:
        """The partition as saved files record it: its base grid and its number of leaves
        (the digest of an abstraction over it covers the split tree)."""
        return {"base": list(self.base.shape), "leaves": self.size}

    def identity(self) -> list[np.ndarray]:
        """The arrays that define the partition (an abstraction's digest hashes them)."""
        return [*self.base.edges, self.axis, self.levels, self.index, self.child]

    def arrays(self) -> dict[str, np.ndarray]:
        """The split tree, for :meth:`from_arrays` (the base grid is saved apart)."""
        return {"axis": self.axis, "levels": self.levels, "index": self.index,
                "child": self.child}

    @classmethod
    def from_arrays(cls, base: Grid, arrays: dict) -> Partition:
        """The partition of :meth:`arrays` over ``base``; ValueError where they do not form a
        split tree of it (:func:`_is_split_tree`)."""
        axis, levels, index, child = (np.asarray(arrays[k]) for k in
                                      ("axis", "levels", "index", "child"))
        if not _is_split_tree(base, axis, levels, index, child):
            raise ValueError("the arrays are not a split tree of the base grid")
        return cls(base, axis.astype(np.int8), levels.astype(np.uint8),
                   index.astype(np.int64), child.astype(np.int64))

    # ------------------------------------------------------------------ geometry
    def edge(self, k: int, level: np.ndarray, i: np.ndarray) -> np.ndarray:
        """Edge i of axis k in the base grid refined 2^level times along it: the float edge
        :class:`Grid` computes for K_k 2^level cells (its first and last are the box's)."""
        lo, hi = self.base.lo[k], self.base.hi[k]
        count = np.float64(self.base.shape[k]) * np.exp2(np.asarray(level, np.float64))
        i = np.asarray(i, np.float64)
        e = lo + (hi - lo) * (i / count)
        return np.where(i == 0, lo, np.where(i == count, hi, e))

    def bounds(self, leaves: object) -> tuple[np.ndarray, np.ndarray]:
        """Closed boxes (lo, hi) of leaves, each (N, dim): the cells of the refined grids."""
        nodes = self.leaf_nodes[_ids(leaves, self.size)]
        lo = np.empty((nodes.size, self.dim))
        hi = np.empty((nodes.size, self.dim))
        for k in range(self.dim):
            level, i = self.levels[nodes, k], self.index[nodes, k]
            lo[:, k], hi[:, k] = self.edge(k, level, i), self.edge(k, level, i + 1)
        return lo, hi

    def exact_bounds(self, leaves: object) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`bounds` widened to hold the exact leaves too (the refined grids' exact cells,
        :meth:`Grid.exact_axis_boxes`), each (N, dim)."""
        nodes = self.leaf_nodes[_ids(leaves, self.size)]
        lo, hi = self.bounds(leaves)
        for k in range(self.dim):
            count = np.float64(self.base.shape[k]) * np.exp2(self.levels[nodes, k].astype(float))
            i = self.index[nodes, k].astype(float)
            lo[:, k] = exact_edges(self.base.lo[k], self.base.hi[k], count, i, lo[:, k])[0]
            hi[:, k] = exact_edges(self.base.lo[k], self.base.hi[k], count, i + 1, hi[:, k])[1]
        return lo, hi

    def cell_bounds(self, S: object) -> tuple[np.ndarray, np.ndarray]:
        """Closed boxes (lo, hi) of leaves: shape (dim,) for an int, (N, dim) for an array, as
        :meth:`Grid.cell_bounds`."""
        lo, hi = self.bounds(S)
        return (lo[0], hi[0]) if np.ndim(S) == 0 else (lo, hi)

    @cached_property
    def half_widths(self) -> list[np.ndarray]:
        """Per axis, each leaf's half-width about its centre, rounded up (as
        :attr:`Grid.half_widths`: every point of a leaf is within it of the centre)."""
        lo, hi = self.bounds(np.arange(self.size))
        return list(Slab.of_leaves(lo, hi, slice(0, self.size)).half_widths[0].T)

    def cells_where(self, box: tuple, test, exact: bool = False,
                    leaves: np.ndarray | None = None) -> np.ndarray:
        """Per leaf (of ``leaves``, by default all), bool: ``test(lo, hi, box)`` (``box_meets``,
        ``box_inside`` of certq.abstraction.grid) of its closed box, float or with ``exact``
        the box that holds the exact leaf too, as :meth:`Grid.cells_where`."""
        leaves = np.arange(self.size) if leaves is None else leaves
        lo, hi = self.exact_bounds(leaves) if exact else self.bounds(leaves)
        return test(lo, hi, box)

    def _middle(self, nodes: np.ndarray) -> np.ndarray:
        """The edge between the halves of internal nodes, along their split axes."""
        k = self.axis[nodes].astype(np.int64)
        level = self.levels[nodes, k].astype(np.int64) + 1
        middle = np.empty(nodes.size)
        for axis in np.unique(k):
            at = k == axis
            middle[at] = self.edge(int(axis), level[at], 2 * self.index[nodes[at], axis] + 1)
        return middle

    # -------------------------------------------------------------------- lookup
    def cell_of(self, X: np.ndarray) -> np.ndarray:
        """Leaf ids (N,) of the leaves holding the points; OUTSIDE where not in the box."""
        X = np.atleast_2d(np.asarray(X, float))
        node = self.base.cell_of(X)
        inside = np.flatnonzero(node != OUTSIDE)
        at = node[inside]
        while True:
            deeper = self.axis[at] >= 0
            if not deeper.any():
                break
            rows, nodes = inside[deeper], at[deeper]
            at[deeper] = self.child[nodes] + (X[rows, self.axis[nodes]] >= self.middle[nodes])
        out = np.full(len(X), OUTSIDE, np.int64)
        out[inside] = self.leaf_id[at]
        return out

    def cells_holding(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Ids of the leaves that hold a point of the closed box [lo, hi] under the half-open
        rule (the leaves ``cell_of`` returns for its points), sorted, as
        :meth:`Grid.cells_holding`."""
        return self.meeting(np.asarray(lo, float)[None], np.asarray(hi, float)[None])[1]

    def meeting(self, blo: np.ndarray, bhi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The leaves that hold a point of each closed box [blo[j], bhi[j]] (M, dim), as a CSR
        (indptr (M + 1,), leaf ids in increasing order per box); none for a box that misses the
        state box or has a NaN bound. Compiled by ``partition_kernel.c`` where
        :mod:`certq.native` finds a compiler, else in numpy: the same arrays."""
        blo = np.ascontiguousarray(np.atleast_2d(blo), float)
        bhi = np.ascontiguousarray(np.atleast_2d(bhi), float)
        first, span = self._base_ranges(blo, bhi)
        lib = native.kernel("partition_kernel.c") if self.dim <= KERNEL_MAX_DIM else None
        if lib is None:
            return self._meeting_numpy(blo, bhi, first, span)
        g = self.base
        strides = np.array([np.prod(g.shape[k + 1:], dtype=np.int64) for k in range(g.dim)])
        args = [_i64(len(blo)), _i64(g.dim), *map(_data, (
            blo, bhi, first, span, strides, self.axis, self.middle, self.child, self.leaf_id))]
        count = np.zeros(len(blo), np.int64)
        lib.meeting(*args, _data(count), None, None)
        indptr = np.zeros(len(blo) + 1, np.int64)
        np.cumsum(count, out=indptr[1:])
        ids = np.empty(int(indptr[-1]), np.int64)
        lib.meeting(*args, _data(count), _data(indptr), _data(ids))
        return indptr, ids

    def _base_ranges(self, blo: np.ndarray, bhi: np.ndarray) -> tuple[np.ndarray, ...]:
        """Per box and axis, the first base cell holding a point of the box clipped to the
        state box and their number (Grid.index_range), (M, dim) each; 0 cells for a box that
        misses the state box or has a NaN bound."""
        g = self.base
        c_lo, c_hi = np.maximum(blo, g.lo), np.minimum(bhi, g.hi)
        ok = np.all(c_lo <= c_hi, axis=1)  # False where a bound is NaN
        first = np.zeros(blo.shape, np.int64)
        span = np.zeros(blo.shape, np.int64)
        for k in range(g.dim):
            f, last = g.index_range(c_lo[ok, k], c_hi[ok, k], k)
            first[ok, k], span[ok, k] = f, last - f + 1
        return first, span

    def _meeting_numpy(self, blo: np.ndarray, bhi: np.ndarray, first: np.ndarray,
                       span: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`meeting` in numpy: the (box, base cell) pairs, then the trees walked down
        level by level for all of them at once."""
        box, node = self._base_cells(first, span)
        leaves_box, leaves = [], []
        while box.size:
            leaf = self.axis[node] < 0
            leaves_box.append(box[leaf])
            leaves.append(self.leaf_id[node[leaf]])
            box, node = box[~leaf], node[~leaf]
            k, middle = self.axis[node], self.middle[node]
            lower = blo[box, k] < middle
            upper = bhi[box, k] >= middle
            box = np.concatenate([box[lower], box[upper]])
            node = np.concatenate([self.child[node[lower]], self.child[node[upper]] + 1])
        box = np.concatenate(leaves_box) if leaves_box else np.zeros(0, np.int64)
        leaf = np.concatenate(leaves) if leaves else np.zeros(0, np.int64)
        order = np.lexsort((leaf, box))
        indptr = np.zeros(len(blo) + 1, np.int64)
        np.cumsum(np.bincount(box, minlength=len(blo)), out=indptr[1:])
        return indptr, leaf[order]

    def _base_cells(self, first: np.ndarray, span: np.ndarray) -> tuple[np.ndarray, ...]:
        """(box, base cell) for every base cell of each box's ranges, C-order ids."""
        g = self.base
        box = np.arange(len(first))
        cell = np.zeros(box.size, np.int64)
        for k in range(g.dim):
            n = span[box, k]
            offsets = concat_ranges(np.zeros(box.size, np.int64), n)
            rows = np.repeat(np.arange(box.size), n)
            stride = int(np.prod(g.shape[k + 1:], dtype=np.int64))
            cell = cell[rows] + (first[box[rows], k] + offsets) * stride
            box = box[rows]
        return box, cell

    # ---------------------------------------------------------------- refinement
    def can_split(self, leaves: np.ndarray, axes: np.ndarray) -> np.ndarray:
        """Per leaf, whether its halves along its axis stay within MAX_LEVEL splits and
        MAX_CELLS cells an axis (axes in [0, dim))."""
        level = self.levels[self.leaf_nodes[leaves], axes].astype(np.int64)
        counts = np.asarray(self.base.shape, np.int64)[axes]
        return (level < MAX_LEVEL) & (counts << (level + 1) <= MAX_CELLS)

    def split(self, leaves: object, axes: object) -> Partition:
        """A new partition with each listed leaf split in halves along its axis (``axes``: one
        per leaf, or one for all). Leaves are numbered in the order of their nodes: the leaves
        not split keep their order, then come the halves, lower before upper, in the order of
        ``leaves``."""
        leaves = _ids(leaves, self.size)
        if np.unique(leaves).size != leaves.size:
            raise ValueError("a leaf is listed twice")
        axes = np.broadcast_to(np.asarray(axes, np.int64), leaves.shape)
        if np.any((axes < 0) | (axes >= self.dim)):
            raise ValueError(f"split axes must be in [0, {self.dim}), got {np.unique(axes)}")
        nodes = self.leaf_nodes[leaves]
        if not np.all(self.can_split(leaves, axes)):
            raise ValueError(f"a leaf would be split more than MAX_LEVEL={MAX_LEVEL} times "
                             f"along one axis, or finer than {MAX_CELLS} cells along it")
        n, m = self.axis.size, nodes.size
        axis = np.concatenate([self.axis, np.full(2 * m, -1, np.int8)])
        child = np.concatenate([self.child, np.full(2 * m, -1, np.int64)])
        axis[nodes] = axes
        child[nodes] = n + 2 * np.arange(m)
        levels = np.concatenate([self.levels, np.repeat(self.levels[nodes], 2, axis=0)])
        index = np.concatenate([self.index, np.repeat(self.index[nodes], 2, axis=0)])
        halves = n + np.arange(2 * m)
        k = np.repeat(axes, 2)
        levels[halves, k] += 1
        index[halves, k] = 2 * index[halves, k] + np.tile([0, 1], m)
        return Partition(self.base, axis, levels, index, child)


def _is_split_tree(base: Grid, axis: np.ndarray, levels: np.ndarray, index: np.ndarray,
                   child: np.ndarray) -> bool:
    """Whether the node arrays are a split tree of ``base``: its cells first, as
    :meth:`Partition.uniform` makes them; every other node the half of exactly one split node,
    one level finer along that node's axis; the levels within MAX_LEVEL and MAX_CELLS, the
    limits :meth:`Partition.split` keeps."""
    n, d = base.size, base.dim
    root = Partition.uniform(base)
    if not (axis.ndim == 1 and axis.size >= n and levels.shape == (axis.size, d)
            and index.shape == (axis.size, d) and child.shape == axis.shape
            and np.all(axis < d) and np.array_equal(levels[:n], root.levels)
            and np.array_equal(index[:n], root.index)):
        return False
    finest = levels.astype(np.int64).max(axis=0, initial=0)
    if np.any(finest > MAX_LEVEL) or np.any(np.asarray(base.shape, np.int64) << finest
                                            > MAX_CELLS):
        return False
    inner = np.flatnonzero(axis >= 0)
    c = child[inner].astype(np.int64)
    if not (np.all((c >= n) & (c + 1 < axis.size)) and np.array_equal(
            np.sort(np.concatenate([c, c + 1])), np.arange(n, axis.size))):
        return False
    step = np.zeros((inner.size, d), np.int64)
    step[np.arange(inner.size), axis[inner].astype(np.int64)] = 1
    return all(np.array_equal(levels[c + half], levels[inner].astype(np.int64) + step) and
               np.array_equal(index[c + half], index[inner].astype(np.int64) * (1 + step)
                              + half * step) for half in (0, 1))


def _ids(ids: object, n: int) -> np.ndarray:
    """Leaf ids as int64, refused where not in [0, n)."""
    ids = np.asarray(ids)
    if ids.dtype.kind not in "iu" or np.any((ids < 0) | (ids >= n)):
        raise IndexError(f"leaf ids must be integers in [0, {n})")
    return ids.astype(np.int64).reshape(-1)


def _data(a: np.ndarray) -> object:
    """A C pointer to a contiguous array (it holds the array through the call)."""
    return np.ascontiguousarray(a).ctypes


def _i64(n: int) -> ctypes.c_int64:
    return ctypes.c_int64(n)
