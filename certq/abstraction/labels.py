"""Labelled regions of the state space, decided on the cells of a grid.

A label names a region: a box ``(lo, hi)`` or a list of boxes, their union. A state of a cell
is in the region or not; what the abstraction knows of the cell is, per label, whether *every*
state the cell stands for is in the region (``surely``), and whether *some* state may be
(``maybe``). The valuations a cell may read are then the label sets that hold every sure label
and any of the undecided ones, and a game over them lets nature choose among those: the true
state's valuation is always one of them.

``surely`` is decided on the float cell, which holds every point ``cell_of`` assigns to the
cell, and needs the cell inside one box of the region (a cell covered only by two boxes
together is undecided: sound, and rare at the boundaries of unions). ``maybe`` is decided on
the box that holds both the float cell and the exact one, as "meets an avoid box" is, so that a
region that touches a cell in exact arithmetic is honoured.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from certq.abstraction.grid import Grid, box_inside, box_meets


@dataclass(frozen=True)
class CellLabels:
    """Per cell and label (n_cells, n_labels): ``surely`` every state of the cell is in the
    region, ``maybe`` some state may be; ``names`` the labels, in valuation bit order."""

    names: tuple[str, ...]
    surely: np.ndarray
    maybe: np.ndarray

    def valuations(self) -> tuple[np.ndarray, np.ndarray]:
        """The valuations each cell may read, as CSR: ``ptr`` (n_cells + 1,) and ``values``
        (bit j of a valuation: label j holds), each cell's in increasing order."""
        weights = np.int64(1) << np.arange(len(self.names), dtype=np.int64)
        base = (self.surely.astype(np.int64) * weights).sum(axis=1)
        free = ((self.maybe & ~self.surely).astype(np.int64) * weights).sum(axis=1)
        count = np.int64(1) << (self.maybe & ~self.surely).sum(axis=1)
        ptr = np.concatenate([[0], np.cumsum(count)])
        cell = np.repeat(np.arange(base.size), count)
        rank = np.arange(ptr[-1]) - ptr[cell]  # which subset of the free labels, in binary
        values = base[cell].copy()
        for j in range(len(self.names)):  # deposit the bits of rank on the free positions
            here = (free[cell] >> j) & 1 == 1
            values[here] |= (rank[here] & 1) << j
            rank[here] >>= 1
        return ptr, values


def label_cells(grid: Grid, labels: Mapping[str, object],
                names: Sequence[str] | None = None) -> CellLabels:
    """The labels of every cell of ``grid``; ``names`` orders them (default: as given)."""
    regions = regions_of(labels, grid.dim)
    order = tuple(regions) if names is None else tuple(names)
    missing = set(order) - set(regions)
    if missing:
        raise ValueError(f"no region is given for the labels {sorted(missing)}")
    surely = np.zeros((grid.size, len(order)), bool)
    maybe = np.zeros((grid.size, len(order)), bool)
    for j, name in enumerate(order):
        for box in regions[name]:
            surely[:, j] |= grid.cells_where(box, box_inside)
            maybe[:, j] |= grid.cells_where(box, box_meets, exact=True)
    return CellLabels(order, surely, maybe)


def valuation_of(labels: Mapping[str, object], names: Sequence[str],
                 X: np.ndarray) -> np.ndarray:
    """The valuation of each point of ``X`` (N, n): bit j set where ``names[j]``'s region
    (closed boxes) holds the point."""
    X = np.atleast_2d(np.asarray(X, float))
    regions = regions_of(labels, X.shape[1])
    out = np.zeros(len(X), np.int64)
    for j, name in enumerate(names):
        inside = np.zeros(len(X), bool)
        for lo, hi in regions[name]:
            inside |= np.all((X >= lo) & (X <= hi), axis=1)
        out |= inside.astype(np.int64) << j
    return out


def regions_of(labels: Mapping[str, object], dim: int) -> dict[str, list[tuple]]:
    """Each label's region as a list of checked boxes (lo, hi), arrays of shape (dim,)."""
    if not isinstance(labels, Mapping) or not labels:
        raise TypeError(f"labels must be a non-empty dict of name -> box or list of boxes, "
                        f"got {labels!r}")
    out = {}
    for name, value in labels.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"a label's name must be an identifier, got {name!r}")
        arr = np.asarray(value, float)
        boxes = arr[None] if arr.ndim == 2 else arr
        if boxes.ndim != 3 or boxes.shape[1:] != (2, dim):
            raise ValueError(f"label {name!r}: a box is (lo, hi) of {dim} numbers each, or a "
                             f"list of such boxes; got shape {arr.shape}")
        if not np.all(np.isfinite(boxes)) or np.any(boxes[:, 0] > boxes[:, 1]):
            raise ValueError(f"label {name!r}: boxes need finite bounds with lo <= hi")
        out[name] = [(b[0], b[1]) for b in boxes]
    return out
