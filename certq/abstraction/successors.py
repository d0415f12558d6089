"""From successor boxes to CSR entries: the cells a box meets, leaving, and the goal beyond.

For each pair of a slab, :func:`index_ranges` turns the successor box into the range of grid
cells it meets along every axis (the partition is half-open, cells are closed: see
``Grid.index_range``) and two markers: OUTSIDE, part of the box leaves the state box outside
the goal (or the map is undefined somewhere on the pair), and GOAL, part of it meets the goal
beyond the state box. :func:`write_ids` writes the ids of those cells, then the markers, into
the CSR ``indices`` array: compiled (``certq/native/successors.c``) when a C compiler is
available, else by numpy, one broadcast per span shape. Both write the same entries in the same
order; the cells along each axis are found by the same kernel file, or by ``Grid.index_range``.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field

import numpy as np

from certq import native
from certq.abstraction.grid import Grid

_CHUNK_TRANSITIONS = 1 << 22  # entries the numpy expansion writes at once


@dataclass(frozen=True)
class Ranges:
    """Per pair of a slab: first cell and span per axis, cells met, and the two markers."""

    first: list[np.ndarray]
    span: list[np.ndarray]
    n_in: np.ndarray
    outside: np.ndarray
    goal: np.ndarray
    # first and span as (dim, m) int64 arrays whose rows they are, where the compiled search
    # made them so: write_ids passes them on without stacking a copy of each slab
    packed: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False,
                                                         compare=False)

    @property
    def counts(self) -> np.ndarray:
        """Stored successors per pair, markers included."""
        return self.n_in + self.outside + self.goal


def overflow(lo: list[np.ndarray], hi: list[np.ndarray], state: tuple, goal: tuple | None):
    """Whether part of a successor box leaves the state box outside the goal, or meets the goal."""
    n = len(lo)
    s_lo, s_hi = state
    leaves = np.zeros(lo[0].shape, bool)
    reaches_goal = np.zeros(lo[0].shape, bool)
    for k in range(n):
        for side in (0, 1):
            over = lo[k] < s_lo[k] if side == 0 else hi[k] > s_hi[k]
            if not over.any():
                continue
            if goal is None:
                leaves |= over
                continue
            g_lo, g_hi = goal
            # The slab of the box beyond the state box in dimension k, on this side.
            k_lo = lo[k] if side == 0 else np.maximum(lo[k], s_hi[k])
            k_hi = np.minimum(hi[k], s_lo[k]) if side == 0 else hi[k]
            inside = (k_lo >= g_lo[k]) & (k_hi <= g_hi[k])
            # The real overflow is open at the face of the state box: the goal must reach past it.
            beyond = (g_lo[k] < s_lo[k]) if side == 0 else (g_hi[k] > s_hi[k])
            meets = (k_lo <= g_hi[k]) & (k_hi >= g_lo[k]) & beyond
            for i in range(n):
                if i != k:
                    inside &= (lo[i] >= g_lo[i]) & (hi[i] <= g_hi[i])
                    meets &= (lo[i] <= g_hi[i]) & (hi[i] >= g_lo[i])
            leaves |= over & ~inside
            reaches_goal |= over & meets
    return leaves, reaches_goal


def index_ranges(grid: Grid, state: tuple, goal: tuple | None, lo: list[np.ndarray],
                 hi: list[np.ndarray], undefined: np.ndarray, live: np.ndarray) -> Ranges:
    """The ranges of the pairs of a slab from their successor boxes (flat arrays); pairs not
    ``live`` (terminal sources) get no successors. Compiled in one pass by ``ranges`` of
    ``certq/native/successors.c`` where a C compiler is found (the same ranges)."""
    lib = _kernel()
    if lib is not None and grid.dim <= 16:
        return _compiled_ranges(lib, grid, state, goal, lo, hi, undefined, live)
    s_lo, s_hi = state
    leaves, reaches_goal = overflow(lo, hi, state, goal)
    leaves |= undefined
    empty = np.zeros(live.shape, bool)
    first, span = [], []
    for k in range(grid.dim):
        c_lo = np.maximum(lo[k], s_lo[k])
        c_hi = np.minimum(hi[k], s_hi[k])
        empty |= c_lo > c_hi
        f, last = grid.index_range(c_lo, c_hi, k)
        first.append(f)
        span.append(last - f + 1)
    n_in = np.ones(live.shape, np.int64)
    for sp in span:
        n_in *= sp
    n_in[empty | ~live] = 0
    return Ranges(first, span, n_in, leaves & live, reaches_goal & live)


def _compiled_ranges(lib: ctypes.CDLL, grid: Grid, state: tuple, goal: tuple | None,
                     lo: list[np.ndarray], hi: list[np.ndarray], undefined: np.ndarray,
                     live: np.ndarray) -> Ranges:
    """:func:`index_ranges` by ``successors.c``."""
    m, dim = live.size, grid.dim
    first, span = np.empty((dim, m), np.int64), np.empty((dim, m), np.int64)
    n_in = np.empty(m, np.int64)
    out, reach = np.empty(m, np.uint8), np.empty(m, np.uint8)
    g_lo, g_hi = goal if goal is not None else (np.zeros(dim), np.zeros(dim))
    boxes = [[np.ascontiguousarray(a, float) for a in side] for side in (lo, hi)]
    arrays = [np.ascontiguousarray(undefined, np.uint8), np.ascontiguousarray(live, np.uint8),
              *(np.ascontiguousarray(b, float) for b in (*state, g_lo, g_hi)),
              np.ascontiguousarray(np.concatenate(grid.edges), float),
              np.array([e.size for e in grid.edges], np.int64)]
    pointers = [(ctypes.c_void_p * dim)(*(a.ctypes.data for a in side)) for side in boxes]
    c = [a.ctypes for a in arrays]
    lib.ranges(m, dim, *pointers, *c[:4], int(goal is not None), *c[4:], first.ctypes,
               span.ctypes, n_in.ctypes, out.ctypes, reach.ctypes)
    return Ranges(list(first), list(span), n_in, out.view(bool), reach.view(bool),
                  (first, span))


def write_ids(grid: Grid, ranges: Ranges, starts: np.ndarray, indices: np.ndarray) -> None:
    """Write the successor ids of each pair of ``ranges`` at ``indices[starts[p]:]``."""
    lib = _kernel()
    if lib is None or grid.dim > 16:
        _write_numpy(grid, ranges, starts, indices)
        return
    first, span = ranges.packed or (
        np.ascontiguousarray(np.stack(rows).astype(np.int64, copy=False))
        for rows in (ranges.first, ranges.span))
    n_in = np.ascontiguousarray(ranges.n_in, np.int64)
    out = np.ascontiguousarray(ranges.outside, np.uint8)
    goal = np.ascontiguousarray(ranges.goal, np.uint8)
    starts = np.ascontiguousarray(starts, np.int64)
    shape = np.array(grid.shape, np.int64)
    if indices.dtype != np.int32 or not indices.flags.c_contiguous:
        raise TypeError("indices must be a contiguous int32 array")
    lib.expand(n_in.size, grid.dim, shape.ctypes.data, first.ctypes.data, span.ctypes.data,
               n_in.ctypes.data, out.ctypes.data, goal.ctypes.data, starts.ctypes.data,
               indices.ctypes.data, grid.size)


def _kernel() -> ctypes.CDLL | None:
    """The compiled ``successors.c`` with its signatures declared, or None when compiled
    kernels are off or unavailable."""
    lib = native.kernel("successors.c")
    if lib is not None and lib.expand.argtypes is None:  # the library is loaded once
        lib.expand.argtypes = [ctypes.c_int64, ctypes.c_int64] + [ctypes.c_void_p] * 8 + \
            [ctypes.c_int64]
        lib.expand.restype = None
        lib.ranges.argtypes = [ctypes.c_int64] * 2 + [ctypes.c_void_p] * 6 + [ctypes.c_int64] + \
            [ctypes.c_void_p] * 9
        lib.ranges.restype = None
    return lib


def _write_numpy(grid: Grid, ranges: Ranges, starts: np.ndarray, indices: np.ndarray) -> None:
    """The numpy expansion, in pieces of about ``_CHUNK_TRANSITIONS`` entries."""
    cum = np.cumsum(ranges.n_in)
    cuts = np.searchsorted(cum, np.arange(_CHUNK_TRANSITIONS, int(cum[-1]) if cum.size else 0,
                                          _CHUNK_TRANSITIONS), side="left")
    size = ranges.n_in.size
    bounds = np.unique(np.concatenate([[0], cuts + 1, [size]]).clip(0, size))
    for a, b in zip(bounds[:-1], bounds[1:]):
        sl = slice(int(a), int(b))
        piece = Ranges([f[sl] for f in ranges.first], [s[sl] for s in ranges.span],
                       ranges.n_in[sl], ranges.outside[sl], ranges.goal[sl])
        _write_piece(grid, piece, starts[sl].astype(np.int64), indices)


def _write_piece(grid: Grid, r: Ranges, starts: np.ndarray, indices: np.ndarray) -> None:
    """Pairs with the same span shape share one table of flat offsets: one broadcast each."""
    strides = np.cumprod((grid.shape[1:] + (1,))[::-1])[::-1]
    base = sum(f.astype(np.int64) * int(st) for f, st in zip(r.first, strides))
    key = np.zeros(r.n_in.size, np.int64)
    for sp in r.span:
        key = key * (int(sp.max(initial=1)) + 1) + sp
    key[r.n_in == 0] = -1
    order = np.argsort(key, kind="stable")
    cuts = np.flatnonzero(np.diff(key[order])) + 1
    for group in np.split(order, cuts):
        p = group[0]
        if r.n_in[p] == 0:
            continue
        shape = tuple(int(sp[p]) for sp in r.span)
        offsets = np.ravel_multi_index(np.indices(shape).reshape(len(shape), -1), grid.shape)
        pos = starts[group][:, None] + np.arange(offsets.size)
        indices[pos] = base[group][:, None] + offsets
    indices[(starts + r.n_in)[r.outside]] = grid.size
    indices[(starts + r.n_in + r.outside)[r.goal]] = grid.size + 1
