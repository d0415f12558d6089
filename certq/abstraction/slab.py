"""The slab: the cells that one build step covers, as the per-axis arrays the enclosures and the
reward bounds broadcast over (K_0, ..., K_{n-1}, n_inputs)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from certq.abstraction.grid import Grid
from certq.inclusion import up


def broadcast_shape(k: int, ndim: int, size: int) -> tuple[int, ...]:
    """The shape of axis ``k``'s ``size`` values among ``ndim`` axes: ``size`` there, 1
    elsewhere."""
    return tuple(size if i == k else 1 for i in range(ndim))


@dataclass(frozen=True)
class Slab:
    """The cells of a slab, what one build step covers: rows [start, stop) along axis 0, or
    within one row the columns [first, last) along axis 1. Either way its cells are one
    contiguous range of cell ids (C order).

    A slab of a partition's leaves (:meth:`of_leaves`) has one axis that holds every state
    variable: its boxes, centres and half-widths are (N, n) arrays, and the enclosures' tapes
    take the layout from :attr:`widths`."""

    boxes: list  # per axis, (lo, hi) of shape (K_k, d_k): d_k state variables an axis
    centres: list  # per axis, (K_k,) or (K_k, d_k)
    half_widths: list  # per axis, as centres
    cells: slice  # the slab's cell (or leaf) ids

    @classmethod
    def of_leaves(cls, lo: np.ndarray, hi: np.ndarray, leaves: slice) -> "Slab":
        """The leaves ``leaves`` of a partition, their closed boxes (lo, hi) (N, n), on one
        axis; half-widths rounded up as :class:`Grid`'s, so that every point of a leaf is
        within them of its centre."""
        centre = (lo + hi) / 2
        half = up(np.maximum(centre - lo, hi - centre))
        return cls([(lo, hi)], [centre], [half], leaves)

    @property
    def leafwise(self) -> bool:
        """Whether the slab holds a partition's leaves (one axis of (N, n) arrays)."""
        return np.ndim(self.half_widths[0]) == 2

    @property
    def widths(self) -> tuple[int, ...]:
        """State variables per axis: (1, ..., 1) for a grid slab, (n,) for leaves."""
        return tuple(int(np.prod(np.shape(c)[1:], dtype=np.int64)) for c in self.centres)

    @classmethod
    def of(cls, grid: Grid, start: int, stop: int, columns: slice = slice(None)) -> "Slab":
        sl = [slice(start, stop)] + [columns] + [slice(None)] * (grid.dim - 2)
        boxes = [(lo[s], hi[s]) for s, (lo, hi) in
                 zip(sl, (grid.axis_boxes(k) for k in range(grid.dim)))]
        row = grid.size // grid.shape[0]
        col = row // grid.shape[1] if grid.dim > 1 else row
        a, b, _ = columns.indices(grid.shape[1] if grid.dim > 1 else 1)
        cells = slice(start * row + a * col, start * row + b * col) if stop == start + 1 \
            else slice(start * row, stop * row)
        return cls(boxes, [c[s] for s, c in zip(sl, grid.centres)],
                   [h[s] for s, h in zip(sl, grid.half_widths)], cells)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(c) for c in self.centres)
