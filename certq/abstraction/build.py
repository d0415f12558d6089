"""Building Sigma_D: :func:`abstract` and the :class:`Builder` that both backends run.

``abstract(model, ...)`` checks its arguments, makes the grid and the input set, marks the
terminal cells and builds the relation slab by slab: each slab's pairs get their reward bounds
and successor boxes (:mod:`certq.abstraction.enclosures`), each box the cells it meets
(:mod:`certq.abstraction.successors`), written into one CSR array
(:mod:`certq.abstraction.relation`) whose size is held to a memory limit as it grows. The
``"centre"`` baseline is built apart (:mod:`certq.abstraction.baseline`).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, replace
from typing import Iterator

import numpy as np

from certq._checks import Progress, check_choice, check_instance, check_lipschitz, renamed
from certq._executors import Executor, executor
from certq.abstraction.affine import AffineForm, affine_boxes, affine_form
from certq.abstraction.baseline import BASELINE_METHODS, centre_abstraction
from certq.abstraction.enclosures import (METHODS, Ball, ball_constants, reward_bounds,
                                          successor_boxes)
from certq.abstraction.grid import Grid, InputSet, box_inside, box_meets
from certq.abstraction.csr import index_type
from certq.abstraction.relation import Abstraction, Piece
from certq.abstraction.slab import Slab
from certq.abstraction.successors import index_ranges, write_ids
from certq.model import Model

_SLAB_PAIRS = 1 << 16  # pairs evaluated together: large enough for numpy, small for the cache


def abstract(model: Model, cells: object = None, *, widths: object = None,
             inputs: object = None, input_widths: object = None, input_values: object = None,
             enclosure: str | None = None, lipschitz: tuple[float, ...] | None = None,
             memory_limit: int | None = None, progress: Progress | None = None,
             backend: str = "numpy", client: object = None, eta: object = None,
             mu: object = None, method: str | None = None) -> Abstraction:
    """Build Sigma_D for a model.

    Args:
        cells / widths: cells per state dimension, or the largest cell widths (whole widths:
            the abstraction's ``info["eta"]`` and a certificate's ``eta`` are half-widths).
        inputs / input_widths / input_values: input cells per input dimension, their largest
            widths, or a finite list of input values (shape (k, m)).
        enclosure: one of ``METHODS`` (default ``"jacobian"``; see
            :mod:`certq.abstraction.enclosures`), or the unsound baseline ``"centre"``
            (:mod:`certq.abstraction.baseline`). ``Abstraction.method`` records it.
        lipschitz: ``(L_fx, L_fu)`` for ``enclosure="lipschitz"`` (``(L_fx, L_fu, L_fw)``
            for a model with disturbances), trusted as given; by default they are bounded from
            interval Jacobians over the whole domain.
        memory_limit: bytes the stored relation may take; by default half the machine's
            memory. A larger relation is refused with the estimate, before it is allocated.
            Where the reward is one negative constant, the relation read backwards for the
            games (:meth:`Abstraction.reverse`) is built too and comes on top: about as much
            again (4 bytes an entry, or 12 a record of 64 pairs where a sample shows more
            than 6 entries a record), plus a count per pair.
        progress: called as ``progress(done, total)`` with pair counts while building.
        backend: ``"numpy"`` builds in this process; ``"dask"`` builds chunks of rows on the
            workers of ``client`` (a ``distributed.Client``; by default a local cluster of two
            worker processes, closed afterwards), with the same code and the same result
            (:mod:`certq.backends.dask`).
        eta / mu / method: the deprecated names of ``widths``, ``input_widths`` and
            ``enclosure`` (the same values), kept for one release.
    """
    names = (_written(eta, "eta", "widths"), _written(mu, "mu", "input_widths"),
             _written(method, "method", "enclosure"))
    widths = renamed(widths, eta, "widths", "eta", None)
    input_widths = renamed(input_widths, mu, "input_widths", "mu", None)
    enclosure = renamed(enclosure, method, "enclosure", "method", "jacobian")
    elsewhere, lipschitz = _checked(model, enclosure, names[2], lipschitz, backend, client)
    t0 = time.perf_counter()
    grid = Grid(*model.state_bounds, cells, widths, ("state grid", "cells", names[0]))
    inp = InputSet(*model.input_bounds, inputs, input_widths, input_values, names[1])
    if enclosure == "centre":
        return centre_abstraction(model, grid, inp, t0)
    goal_inside, goal_meets, avoid_inside, avoid_meets = _terminal_cells(model, grid)
    builder, info = _builder(model, grid, inp, enclosure, lipschitz)
    piece = _run(builder, goal_inside | avoid_inside, memory_limit, elsewhere, client, progress)
    abst = Abstraction(model=model, grid=grid, inputs=inp, method=enclosure, indptr=piece.indptr,
                       indices=piece.indices, g_low=piece.g_low, g_high=piece.g_high,
                       goal_inside=goal_inside, goal_meets=goal_meets,
                       avoid_inside=avoid_inside, avoid_meets=avoid_meets,
                       lipschitz=info.get("lipschitz"), info=info)
    if abst.constant_cost[0] is not None:  # the games will read the relation backwards
        abst.reverse()
    abst.build_seconds = time.perf_counter() - t0
    return abst


def _written(old_value: object, old: str, new: str) -> str:
    """The name a renamed keyword was given by: the messages name what the caller wrote."""
    return new if old_value is None else old


def _checked(model: object, enclosure: object, name: str, lipschitz: object, backend: object,
             client: object) -> tuple[Executor | None, tuple[float, ...] | None]:
    """The backend's executor (None: this process) and the given Lipschitz constants, once
    the arguments are checked; ``name`` is what the caller called the enclosure."""
    check_instance(model, Model, "model")
    check_choice(enclosure, name, METHODS + BASELINE_METHODS)
    elsewhere = executor(backend, client)
    if elsewhere is not None and enclosure == "centre":
        raise ValueError(f"{name}='centre' is built in memory only: use backend='numpy'")
    if lipschitz is None:
        return elsewhere, None
    if enclosure != "lipschitz":
        raise ValueError(f"lipschitz= is only used by {name}='lipschitz'")
    return elsewhere, _lipschitz_constants(lipschitz, model.p > 0)


def _lipschitz_constants(lipschitz: object, disturbed: bool) -> tuple[float, ...]:
    """``lipschitz=`` as (L_fx, L_fu), or (L_fx, L_fu, L_fw) for a disturbed model, each
    checked as every Lipschitz constant of certq."""
    names = ("L_fx", "L_fu", "L_fw") if disturbed else ("L_fx", "L_fu")
    what = f"{'a triple' if disturbed else 'a pair'} of numbers ({', '.join(names)})"
    try:
        given = tuple(lipschitz)
    except TypeError:
        raise TypeError(f"lipschitz must be {what}, got {lipschitz!r}") from None
    if len(given) != len(names):
        raise ValueError(f"lipschitz must be {what}, got {lipschitz!r}")
    constants = check_lipschitz(**{f"lipschitz's {k}": v for k, v in zip(names, given)})
    return tuple(constants[f"lipschitz's {k}"] for k in names)


def _terminal_cells(model: Model, grid: Grid) -> tuple[np.ndarray, ...]:
    """Per cell: inside/meets the goal, inside one/meets some avoid box.

    "Meets an avoid box" is decided on a box that holds both the float cell and the exact one
    (:meth:`Grid.exact_axis_boxes`), so that an obstacle touching a cell in exact arithmetic is
    honoured although the float edge falls an ulp short of it; "inside" stays on the float
    cell, which holds every point ``cell_of`` assigns to it."""
    none = np.zeros(grid.size, bool)
    goal = model.goal
    goal_inside = grid.cells_where(goal, box_inside) if goal is not None else none
    goal_meets = grid.cells_where(goal, box_meets) if goal is not None else none
    avoid_inside, avoid_meets = none.copy(), none.copy()
    for b in model.avoid:
        avoid_inside |= grid.cells_where(b, box_inside)
        avoid_meets |= grid.cells_where(b, box_meets, exact=True)
    return goal_inside, goal_meets, avoid_inside, avoid_meets


def _builder(model: Model, grid: Grid, inp: InputSet, enclosure: str,
             lipschitz: tuple[float, ...] | None) -> tuple[Builder, dict]:
    """The builder of the enclosure, and what the abstraction records of it: for the balls the
    largest half-widths eta, mu (the paper's) and omega (of the disturbance box), and for
    "lipschitz" the constants used: (L_fx, L_fu), with L_fw for a disturbed model."""
    info: dict = {}
    builder = Builder(model, grid, inp, enclosure, None)
    if enclosure == "jacobian":  # an affine map's boxes need no tape per cell
        builder = replace(builder, affine=affine_form(model, inp))
        info["affine"] = builder.affine is not None
    if enclosure in ("lipschitz", "local-lipschitz"):
        info["eta"] = float(max(np.max(h) for h in grid.half_widths))
        info["mu"] = float(np.max(inp.half_widths)) if inp.half_widths.size else 0.0
        info["omega"] = model.disturbance_radius
    if enclosure == "lipschitz":
        consts = lipschitz if lipschitz is not None else \
            ball_constants(model, inp, builder.slabs(0, grid.shape[0]))
        info["lipschitz"] = tuple(float(c) for c in consts[:3 if model.p else 2])
        lfw = info["lipschitz"][2] if model.p else 0.0
        builder = replace(builder, ball=(*info["lipschitz"][:2], lfw, info["eta"], info["mu"],
                                         info["omega"]))
    return builder, info


def _run(builder: Builder, terminal: np.ndarray, memory_limit: int | None,
         elsewhere: Executor | None, client: object, progress: Progress | None) -> Piece:
    """The piece of all rows, built in this process or on the backend's executor."""
    limit = memory_limit if memory_limit is not None else _default_memory_limit()
    if elsewhere is not None:
        return elsewhere.build(builder, terminal, limit, client, progress)
    return builder.rows(0, builder.grid.shape[0], terminal, limit, progress)


@dataclass(frozen=True)
class Builder:
    """Everything that building a range of rows (along axis 0) needs. Both backends build
    with :meth:`rows`: in memory all rows at once, on a cluster chunks of whole slabs, so that
    every number is computed from the same arrays."""

    model: Model
    grid: Grid
    inputs: InputSet
    enclosure: str
    ball: Ball | None  # (L_fx, L_fu, L_fw, eta, mu, omega) for "lipschitz"
    affine: AffineForm | None = None  # "jacobian" of an affine map: certq.abstraction.affine

    @property
    def row_cells(self) -> int:
        """Cells per row along axis 0."""
        return self.grid.size // self.grid.shape[0]

    @property
    def rows_per_slab(self) -> int:
        """Rows evaluated together: large enough for numpy, small for the cache."""
        return max(1, _SLAB_PAIRS // (self.row_cells * self.inputs.size))

    def slabs(self, start: int, stop: int) -> Iterator[Slab]:
        """The slabs of rows [start, stop), in order: ``rows_per_slab`` rows at a time, or,
        where one row holds more than twice ``_SLAB_PAIRS`` pairs, pieces of a row along axis
        1, so that a slab's temporaries stay small next to the result in 4-D and beyond."""
        grid = self.grid
        per_row = self.row_cells * self.inputs.size
        if per_row <= 2 * _SLAB_PAIRS or grid.dim == 1:
            for first in range(start, stop, self.rows_per_slab):
                yield Slab.of(grid, first, min(first + self.rows_per_slab, stop))
            return
        step = max(1, _SLAB_PAIRS // (per_row // grid.shape[1]))
        for row in range(start, stop):
            for col in range(0, grid.shape[1], step):
                yield Slab.of(grid, row, row + 1, slice(col, min(col + step, grid.shape[1])))

    def check_memory(self, total: int, limit: int, complete: bool = True) -> None:
        """Refuse, with the estimate, a relation of ``total`` transitions (``complete`` False:
        at least that many, the rest not built yet) that would take over ``limit`` bytes."""
        n_pairs = self.grid.size * self.inputs.size
        need = total * 4 + (n_pairs + 1) * np.dtype(index_type(total)).itemsize
        if need > limit:
            raise MemoryError(
                f"the {self.enclosure!r} abstraction of {self.model.name!r} on {self.grid.shape} "
                f"cells x {self.inputs.size} inputs would store {'' if complete else 'at least '}"
                f"{total:,} transitions ({need / 2**30:.2f} GiB), over the limit of "
                f"{limit / 2**30:.2f} GiB; use fewer cells or a tighter enclosure")

    def rows(self, start: int, stop: int, terminal: np.ndarray, limit: int | None = None,
             progress: Progress | None = None) -> Piece:
        """The piece of rows [start, stop), slab by slab: reward bounds, successor boxes, their
        index ranges, and at once the successor ids, so that only one slab's ranges exist at a
        time and peak memory stays near the size of the result. ``indices`` is reserved for
        the total extrapolated from the first slab (pages are touched only where written) and
        grows in place beyond it (``ndarray.resize``: a realloc, which the system does by
        remapping the pages of a large block, not by copying).
        ``terminal`` holds the rows' cells; ``limit`` (bytes of the whole relation) is checked
        after every slab, before the ids grow past it."""
        grid, inp = self.grid, self.inputs
        n_cells = (stop - start) * self.row_cells
        n_pairs = n_cells * inp.size
        g_lo = np.empty((n_cells, inp.size))
        g_hi = np.empty((n_cells, inp.size))
        counts = np.zeros(n_pairs + 1, np.int32)  # counts[1 + p], summed in place at the end
        indices = np.empty(0, np.int32)
        total = 0
        for rows in self.slabs(start, stop):
            cells_in = slice(rows.cells.start - start * self.row_cells,
                             rows.cells.stop - start * self.row_cells)
            g_lo[cells_in], g_hi[cells_in] = reward_bounds(self.model, rows, inp)
            lo, hi, undefined = successor_boxes(self.model, rows, inp, self.enclosure,
                                              self.ball) if self.affine is None \
                else affine_boxes(self.affine, rows)
            m = undefined.size
            ranges = index_ranges(grid, self.model.state_bounds, self.model.goal,
                                  [a.reshape(m) for a in lo], [a.reshape(m) for a in hi],
                                  undefined.reshape(m), ~np.repeat(terminal[cells_in], inp.size))
            slab = ranges.counts
            starts = total + np.cumsum(slab) - slab
            total += int(slab.sum())
            if limit is not None:
                self.check_memory(total, limit, complete=cells_in.stop == n_cells)
            if indices.size == 0:  # room for the extrapolated total: np.empty touches no page
                need = total * n_cells // cells_in.stop
                room = (limit if limit is not None else _default_memory_limit()) // 4
                indices = np.empty(max(total, min(need + need // 8, room)), np.int32)
            elif total > indices.size:  # exactly what is written next: resize zero-fills
                indices.resize(total, refcheck=False)
            write_ids(grid, ranges, starts, indices)
            counts[1 + cells_in.start * inp.size:1 + cells_in.stop * inp.size] = slab
            if progress is not None:
                progress(cells_in.stop * inp.size, n_pairs)
        indices.resize(total, refcheck=False)
        indptr = counts if index_type(total) == np.int32 else counts.astype(np.int64)
        np.cumsum(indptr, out=indptr, dtype=indptr.dtype)  # in place, no wider temporary
        return Piece(indptr, indices, g_lo, g_hi)


def _default_memory_limit() -> int:
    """Half of the machine's physical memory."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (ValueError, OSError, AttributeError):
        return 4 * 2**30
