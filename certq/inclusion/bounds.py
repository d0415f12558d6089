"""Interval bounds of a matrix expression over every box of a product grid.

A grid is fed to the tape one array per axis, each long only in its own dimension, so every
node is evaluated over the distinct boxes of the axes it depends on and broadcast after:
:func:`grid_tape` reads (and compiles) the tape once, :func:`bounds_of` evaluates it over one
grid of boxes, :func:`bound_on_grid` does both.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import casadi as ca
import numpy as np

from certq.inclusion.evaluate import IntervalFunction
from certq.inclusion.interval import Pair


@dataclass
class GridBounds:
    """Interval bounds of the entries of a matrix expression over every box of a product grid.

    Each array broadcasts to the grid shape ``(K_0, ..., K_{d-1})``; an entry that depends on
    few axes is stored (and was computed) over those axes only.
    """

    lo: dict[tuple[int, int], np.ndarray]
    hi: dict[tuple[int, int], np.ndarray]
    jump: dict[tuple[int, int], np.ndarray]
    undefined: dict[tuple[int, int], np.ndarray]
    shape: tuple[int, int]
    grid_shape: tuple[int, ...]

    def entry(self, i: int, j: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of entry (i, j), broadcastable to the grid; structural zeros are 0."""
        if (i, j) not in self.lo:
            return np.zeros(()), np.zeros(())
        return self.lo[(i, j)], self.hi[(i, j)]

    def magnitude(self, i: int, j: int = 0) -> np.ndarray:
        """sup |entry (i, j)| over each box: max(|lo|, |hi|), infinite where unknown."""
        lo, hi = self.entry(i, j)
        with np.errstate(invalid="ignore"):
            mag = np.maximum(np.abs(lo), np.abs(hi))
        return np.where(np.isnan(mag), np.inf, mag)

    def flags(self, i: int, j: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(jump, undefined) of entry (i, j), broadcastable to the grid."""
        if (i, j) not in self.lo:
            return np.zeros((), bool), np.zeros((), bool)
        return self.jump[(i, j)], self.undefined[(i, j)]


@dataclass(frozen=True)
class GridTape:
    """The compiled interval tape of a matrix expression as a function of a grid's axes."""

    fn: IntervalFunction
    shape: tuple[int, int]


def grid_tape(expr: ca.SX, axes: Sequence[ca.SX], what: str = "expression",
              backend: str = "auto") -> GridTape:
    """The tape that :func:`bound_on_grid` evaluates; ``axes[k]`` is a column of symbols that
    vary together along grid axis k. Made (serialised, read and compiled) once per process for
    each tape, but the serialisation itself costs milliseconds: a caller bounding the same
    expression over many slabs keeps the GridTape. ``backend`` is the
    :class:`IntervalFunction` evaluator."""
    serialized = ca.Function("grid", [ca.vertcat(*axes)], [ca.vec(expr)]).serialize()
    return GridTape(_grid_function(serialized, what, backend), expr.shape)


def bound_on_grid(expr: ca.SX, axes: Sequence[ca.SX], boxes: Sequence[Pair],
                  what: str = "expression", backend: str = "auto") -> GridBounds:
    """Bound every entry of ``expr`` over the product grid of per-axis boxes.

    ``boxes[k] = (lo, hi)`` holds the intervals of ``axes[k]``, each of shape
    ``(K_k, len(axes[k]))``; see :func:`grid_tape` and :func:`bounds_of`. A one-off grid of
    tens of thousands of boxes is best bounded with ``backend="numpy"``: compiling a long tape
    takes seconds, evaluating it with numpy a fraction of one.
    """
    return bounds_of(grid_tape(expr, axes, what, backend), boxes)


def bounds_of(tape: GridTape, boxes: Sequence[Pair]) -> GridBounds:
    """Bound every entry of a tape over the product grid of per-axis boxes.

    Each axis is fed as an array that is long only in its own dimension, so every node of the
    tape is evaluated over the distinct boxes of the axes it depends on, then broadcast.
    """
    grid_shape = tuple(int(np.shape(b[0])[0]) for b in boxes)
    rows = tape.shape[0]
    out = GridBounds({}, {}, {}, {}, tape.shape, grid_shape)
    for (flat, _), b in zip(tape.fn.positions, tape.fn(grid_inputs(boxes))):
        key = (flat % rows, flat // rows)
        out.lo[key], out.hi[key] = b.lo, b.hi
        out.jump[key], out.undefined[key] = b.jump, b.undefined
    return out


def grid_inputs(boxes: Sequence[Pair]) -> list[Pair]:
    """The scalar inputs of a tape over the product grid of per-axis boxes: ``boxes[k] = (lo,
    hi)`` of shape (K_k, d_k) gives d_k pairs, each long only along grid axis k, so that a node
    is evaluated over the distinct boxes of the axes it depends on and broadcasts over the rest."""
    grid_shape = tuple(int(np.shape(b[0])[0]) for b in boxes)
    nd = len(boxes)
    inputs = []
    for k, (lo, hi) in enumerate(boxes):
        shape = tuple(grid_shape[k] if i == k else 1 for i in range(nd))
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        inputs += [(lo[:, j].reshape(shape), hi[:, j].reshape(shape)) for j in range(lo.shape[1])]
    return inputs


@lru_cache(maxsize=64)
def _grid_function(serialized: str, what: str, backend: str) -> IntervalFunction:
    """The IntervalFunction of a serialised tape, read (and compiled) once per process: an
    abstraction bounds the same expressions slab after slab."""
    return IntervalFunction(ca.Function.deserialize(serialized), what, backend)
