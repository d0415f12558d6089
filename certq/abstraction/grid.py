"""Uniform grids of state cells and finite sets of input cells.

Cells are closed boxes between consecutive edges. For the lookup of the cell that holds a
point they act as a partition: every cell is half-open ``[e_k, e_{k+1})`` except the last in
each dimension, which is closed. Both readings are used consistently (see docs/abstraction.md):
bounds over a cell are taken over its closed box, and successor cells are the partition cells
that meet a successor box, which is all that the cell lookup can return.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from certq.inclusion import down, up

OUTSIDE = -1
"""Successor id and cell id for 'outside the state box' (and for points that are not real)."""
GOAL = -2
"""Successor id for 'in the goal, beyond the state box'."""


MAX_CELLS = 1 << 40
"""More cells than any machine can hold (10^12): a grid beyond it is refused by name."""


def _counts(lo: np.ndarray, hi: np.ndarray, counts: object, widths: object, what: str,
            count_name: str, width_name: str) -> np.ndarray:
    if (counts is None) == (widths is None):
        raise ValueError(f"give exactly one of {count_name}= and {width_name}= for the {what}")
    dim = lo.size
    if counts is not None:
        c = np.atleast_1d(np.asarray(counts))
        if c.size == 1 and dim > 1:
            c = np.full(dim, c.item())
        if c.shape != (dim,) or c.dtype.kind not in "iu" or np.any(c < 1):
            raise ValueError(f"{count_name} must be {dim} positive integers, got {counts!r}")
        return _at_most_max(c.tolist(), what, count_name, counts)
    w = np.atleast_1d(np.asarray(widths, dtype=float))
    if w.size == 1 and dim > 1:
        w = np.full(dim, w.item())
    if w.shape != (dim,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ValueError(f"{width_name} must be {dim} positive finite widths, got {widths!r}")
    # The widest cells that fit a whole number of times and are no wider than asked.
    wanted = [max(1.0, float((h - l) / x)) for l, h, x in zip(lo, hi, w)]
    if math.prod(wanted) > MAX_CELLS:
        return _at_most_max([math.inf], what, width_name, widths)
    return _at_most_max([max(1, math.ceil(c - 1e-9)) for c in wanted], what, width_name, widths)


def _at_most_max(counts: list, what: str, name: str, given: object) -> np.ndarray:
    """The counts as int64, refused when their product exceeds MAX_CELLS."""
    if math.prod(counts) > MAX_CELLS:
        raise ValueError(f"{name}={given!r} asks for more than {MAX_CELLS:.3g} cells in the "
                         f"{what}; no machine holds that many")
    return np.array(counts, dtype=np.int64)


def _edges(lo: float, hi: float, count: int) -> np.ndarray:
    e = lo + (hi - lo) * (np.arange(count + 1) / count)
    e[0], e[-1] = lo, hi
    return e


def exact_edges(lo: float, hi: float, count: object, i: np.ndarray,
                edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Enclosures (low, high) of the exact edges lo + (hi - lo) i / count (count <= 2^40 cells
    along the axis), joined with their float ``edges``: :meth:`Grid.exact_axis_boxes` proves
    them."""
    steps = i / count  # i / K to nearest, in [0, 1]
    span = hi - lo  # hi - lo > 0
    low = np.minimum(down(lo + down(down(span) * steps)), edges)
    high = np.maximum(up(lo + up(up(span) * steps)), edges)
    return low, high


class Grid:
    """A uniform grid of ``prod(counts)`` closed cells over the box [lo, hi], C-order ids."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, counts: object = None,
                 widths: object = None,
                 names: tuple[str, str, str] = ("state grid", "cells", "widths")) -> None:
        """``counts`` cells per dimension, or cells no wider than ``widths``; ``names`` (what
        the grid is, and the caller's names of the two) are for the messages."""
        self.lo = np.asarray(lo, float)
        self.hi = np.asarray(hi, float)
        self.counts = _counts(self.lo, self.hi, counts, widths, *names)
        self.shape = tuple(int(c) for c in self.counts)
        self.size = int(np.prod(self.counts))
        self.dim = self.lo.size
        self.edges = [_edges(l, h, c) for l, h, c in zip(self.lo, self.hi, self.shape)]
        self.centres = [(e[:-1] + e[1:]) / 2 for e in self.edges]
        # Rounded up so that every point of a cell is within half_widths of its centre.
        self.half_widths = [up(np.maximum(c - e[:-1], e[1:] - c)) for c, e in
                            zip(self.centres, self.edges)]
        self.widths = (self.hi - self.lo) / self.counts

    def describe(self) -> str:
        """How a report names the grid: "400 x 400 cells"."""
        return " x ".join(map(str, self.shape)) + " cells"

    def share(self, mask: np.ndarray) -> float:
        """The share of the state box's volume in the cells of ``mask`` (n_cells,) bool."""
        return float(np.mean(mask)) if np.size(mask) else 0.0

    def layout(self) -> list[int]:
        """The grid as saved files record it: its cells per dimension."""
        return list(self.shape)

    def identity(self) -> list[np.ndarray]:
        """The arrays that define the grid (an abstraction's digest hashes them)."""
        return list(self.edges)

    def axis_boxes(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the cells along axis k, each of shape (K_k, 1)."""
        e = self.edges[k]
        return e[:-1, None], e[1:, None]

    def exact_axis_boxes(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`axis_boxes` widened to hold the exact cells too, each (K_k, 1).

        The exact edges are lo + (hi - lo) i / K in real arithmetic, of the grid's float bounds;
        each is enclosed by rounding every operation outward, and the enclosure is joined with
        the float edge, so each returned cell holds the float cell and the exact one.

        i / K is left rounded to nearest: the two outward roundings of (hi - lo) i / K cover
        it. With u = 2^-53 and v = u / (1 + u), a positive real x rounded to nearest and then
        one step outward moves at least v x / 2 outward, and fl(i / K) is within u / (1 + 1/K)
        of i / K relatively (i / K is a power of two, or at least 1/K of one above it), so the
        rounded product is at most (1 - v/2)^2 (1 + v) < 1 times the exact one, and at least
        (1 + v/2)^2 (1 - u / (1 + 1/K)) > 1 times it for K <= 2^40 (MAX_CELLS). ``down(span)``
        also keeps a width that overflows finite."""
        count = self.shape[k]
        low, high = exact_edges(self.lo[k], self.hi[k], count, np.arange(count + 1),
                                self.edges[k])
        return low[:-1, None], high[1:, None]

    def locate(self, X: np.ndarray) -> np.ndarray:
        """Per-axis cell indices (N, dim) of the partition cell holding each point; -1 outside."""
        X = np.atleast_2d(np.asarray(X, float))
        if X.shape[1] != self.dim:
            raise ValueError(f"points must have {self.dim} coordinates, got shape {X.shape}")
        idx = np.empty(X.shape, np.int64)
        for k, e in enumerate(self.edges):
            i = np.searchsorted(e, X[:, k], side="right") - 1
            i[X[:, k] == e[-1]] = self.shape[k] - 1
            bad = (X[:, k] < e[0]) | (X[:, k] > e[-1]) | np.isnan(X[:, k])
            i[bad] = -1
            idx[:, k] = i
        return idx

    def cell_of(self, X: np.ndarray) -> np.ndarray:
        """Flat ids (N,) of the cells holding the points; OUTSIDE where not in the box."""
        idx = self.locate(X)
        out = np.full(len(idx), OUTSIDE, np.int64)
        ok = np.all(idx >= 0, axis=1)
        if ok.any():
            out[ok] = np.ravel_multi_index(tuple(idx[ok].T), self.shape)
        return out

    def cell_bounds(self, S: object) -> tuple[np.ndarray, np.ndarray]:
        """Closed boxes (lo, hi) of cells: shape (dim,) for an int, (N, dim) for an array."""
        s = _ids(S, self.size, "cell")
        idx = np.unravel_index(s.reshape(-1), self.shape)
        lo = np.stack([e[i] for e, i in zip(self.edges, idx)], axis=-1)
        hi = np.stack([e[i + 1] for e, i in zip(self.edges, idx)], axis=-1)
        if s.ndim == 0:
            return lo[0], hi[0]
        return lo, hi

    def cells_where(self, box: Sequence[np.ndarray], test: Callable, exact: bool = False
                    ) -> np.ndarray:
        """Per cell, (size,) bool: ``test(lo, hi, box)`` (:func:`box_meets`, :func:`box_inside`)
        of its closed box, decided axis by axis, as both tests are; on the float cell, or with
        ``exact`` on the box that holds the exact cell too (:meth:`exact_axis_boxes`)."""
        out = np.ones(self.shape, bool)
        for k in range(self.dim):
            lo, hi = self.exact_axis_boxes(k) if exact else self.axis_boxes(k)
            shape = [1] * self.dim
            shape[k] = self.shape[k]
            out &= test(lo, hi, (box[0][k:k + 1], box[1][k:k + 1])).reshape(shape)
        return out.reshape(-1)

    def cells_holding(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Ids of the cells that hold a point of the closed box [lo, hi] (meeting the state
        box) under the half-open rule: the cells ``cell_of`` returns for its points, sorted."""
        lo, hi = np.maximum(lo, self.lo), np.minimum(hi, self.hi)
        ranges = [np.arange(f, l + 1) for f, l in
                  (self.index_range(lo[k], hi[k], k) for k in range(self.dim))]
        mesh = np.meshgrid(*ranges, indexing="ij")
        return np.ravel_multi_index(tuple(m.reshape(-1) for m in mesh), self.shape)

    def index_range(self, blo: np.ndarray, bhi: np.ndarray,
                    k: int) -> tuple[np.ndarray, np.ndarray]:
        """First and last partition cell along axis k meeting [blo, bhi] (already in the box)."""
        e = self.edges[k]
        first = np.searchsorted(e, blo, side="right") - 1
        last = np.searchsorted(e, bhi, side="right") - 1
        top = self.shape[k] - 1
        return np.clip(first, 0, top), np.clip(last, 0, top)


class InputSet:
    """The finite input alphabet: a grid of input cells, or a list of input values."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, counts: object = None,
                 widths: object = None, values: object = None,
                 width_name: str = "input_widths") -> None:
        """``counts`` input cells per dimension, cells no wider than ``widths``, or the input
        ``values``; ``width_name`` is the caller's name of ``widths``, for the messages."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        self.dim = lo.size
        given = sum(v is not None for v in (counts, widths, values))
        if given != 1:
            raise ValueError(f"give exactly one of inputs=, {width_name}= and input_values=")
        if values is not None:
            try:
                v = np.asarray(values, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"input_values must be numbers, got {values!r}") from None
            if v.ndim == 1 and self.dim == 1:
                v = v[:, None]
            if v.ndim != 2 or v.shape[1] != self.dim or len(v) == 0:
                raise ValueError(f"input_values must have shape (k, {self.dim}), got {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ValueError("input_values must be finite")
            outside = np.any((v < lo) | (v > hi), axis=1)
            if outside.any():
                raise ValueError(f"input_values {v[outside].tolist()} lie outside the input box "
                                 f"[{lo.tolist()}, {hi.tolist()}]")
            if len(np.unique(v, axis=0)) != len(v):
                raise ValueError("input_values must be distinct")
            self.grid = None
            self.lo = self.hi = self.centres = v
            self.half_widths = np.zeros_like(v)
        else:
            if np.any(lo == hi):
                raise ValueError("an input box with lo == hi needs input_values=, not a grid")
            g = Grid(lo, hi, counts, widths, ("input grid", "inputs", width_name))
            self.grid = g
            ids = np.arange(g.size)
            self.lo, self.hi = g.cell_bounds(ids)
            idx = np.unravel_index(ids, g.shape)
            self.centres = np.stack([c[i] for c, i in zip(g.centres, idx)], axis=-1)
            self.half_widths = np.stack([h[i] for h, i in zip(g.half_widths, idx)], axis=-1)
        self.size = len(self.lo)

    @property
    def is_finite_set(self) -> bool:
        """True when the inputs are single values rather than cells."""
        return self.grid is None

    def input_of(self, U: np.ndarray) -> np.ndarray:
        """Input ids (N,) of input points; OUTSIDE where none matches."""
        U = np.atleast_2d(np.asarray(U, float))
        if U.shape[1] != self.dim:
            raise ValueError(f"inputs must have {self.dim} coordinates, got shape {U.shape}")
        if self.grid is not None:
            return self.grid.cell_of(U)
        match = np.all(U[:, None, :] == self.centres[None, :, :], axis=2)
        found = match.any(axis=1)
        return np.where(found, match.argmax(axis=1), OUTSIDE)

    def bounds(self, A: object) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of input cells; lo == hi for input values."""
        a = _ids(A, self.size, "input")
        return self.lo[a], self.hi[a]


def _ids(ids: object, size: int, what: str) -> np.ndarray:
    """Integer ids in [0, size), as an array; TypeError or IndexError naming what is wrong."""
    arr = np.asarray(ids)
    if arr.dtype.kind not in "iu":
        raise TypeError(f"{what} ids must be integers, got {arr.dtype}")
    if np.any((arr < 0) | (arr >= size)):
        raise IndexError(f"{what} ids must lie in [0, {size}), got {ids!r}")
    return arr


def region_box(lo: object, hi: object, box_lo: np.ndarray,
               box_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A region (lo, hi) of states as two float arrays, refused unless it is a box of the
    state box's dimension (finite, lo <= hi, it may be flat) that meets [box_lo, box_hi]."""
    dim = np.size(box_lo)
    lo = np.asarray(lo, float).reshape(-1)
    hi = np.asarray(hi, float).reshape(-1)
    if lo.shape != (dim,) or hi.shape != (dim,) or np.any(lo > hi) \
            or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"a region is a box (lo, hi) of {dim} finite numbers each, "
                         f"with lo <= hi; got {lo.tolist()}, {hi.tolist()}")
    if np.any(hi < box_lo) or np.any(lo > box_hi):
        raise ValueError(f"the region [{lo.tolist()}, {hi.tolist()}] does not meet the state box")
    return lo, hi


def box_meets(lo: np.ndarray, hi: np.ndarray, box: Sequence[np.ndarray]) -> np.ndarray:
    """Which closed boxes [lo, hi] (N, d) meet the closed box ``box``."""
    return np.all((lo <= box[1]) & (hi >= box[0]), axis=-1)


def box_inside(lo: np.ndarray, hi: np.ndarray, box: Sequence[np.ndarray]) -> np.ndarray:
    """Which closed boxes [lo, hi] (N, d) lie inside the closed box ``box``."""
    return np.all((lo >= box[0]) & (hi <= box[1]), axis=-1)
