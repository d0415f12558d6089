"""The finite symbolic model Sigma_D: grid, successor sets, reward bounds, terminal cells.

``abstract(model, ...)`` bounds the image of every (cell, input cell) pair with one of the
over-approximations below, turns each bound into the set of partition cells it meets, and
stores the relation as an int32 CSR array. Two pseudo-successors are stored after the cells of
a pair: ``n_cells`` (OUTSIDE, the successor box leaves the state box or the map is undefined
somewhere on the pair) and ``n_cells + 1`` (GOAL, part of the successor box lies in the goal
beyond the state box). ``successors`` reports them as :data:`certq.OUTSIDE` and
:data:`certq.GOAL`. Treatments of goal, avoid and leaving are described in
docs/abstraction.md; they keep Theorem 3 true.

Methods (all sound; they differ in tightness):

* ``"jacobian"`` (default): per-dimension radii r_i = sum_j sup|df_i/dx_j| h_j
  + sum_k sup|df_i/du_k| w_k around an enclosure of f(centre, input centre);
* ``"interval"``: the natural interval image of the pair's box;
* ``"hybrid"``: the intersection of the two boxes above ("jacobian" takes this intersection
  too wherever the interval image is computed anyway, i.e. for tapes that may jump or be
  undefined);
* ``"lipschitz"``: the paper's ball f(s_c, a_c) + (L_fx eta + L_fu mu) B in the infinity
  norm, with global constants bounded over the whole domain (or given);
* ``"local-lipschitz"``: the same ball with the constants bounded cell by cell.

``"centre"`` is not an over-approximation: it is the paper's uniform-discretisation baseline
(Algorithm 2), one successor per pair, the cell holding f(centre, input centre), and the reward
at the centres. ``Abstraction.sound`` is False for it and no guarantee is derived from it.

Where a component of f may jump on a pair (an undecided comparison, if_else, floor, ...) the
mean-value bounds do not hold, and that component falls back to its interval image.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Callable

import casadi as ca
import numpy as np

from certq._executors import executor
from certq.abstraction.grid import GOAL, OUTSIDE, Grid, InputSet, box_inside, box_meets
from certq.abstraction.successors import index_ranges, write_ids
from certq.inclusion import (GridBounds, GridTape, bounds_of, differentiable_form, down,
                             grid_tape, may_be_undefined, may_jump, up)
from certq.model import Model

METHODS = ("jacobian", "interval", "hybrid", "lipschitz", "local-lipschitz")
BASELINE_METHODS = ("centre",)
_SLAB_PAIRS = 1 << 16  # pairs evaluated together: large enough for numpy, small for the cache

Progress = Callable[[int, int], None]


@dataclass(eq=False)
class Abstraction:
    """Sigma_D: cells, input cells, the transition relation and the reward bounds."""

    model: Model
    grid: Grid
    inputs: InputSet
    method: str
    indptr: np.ndarray  # (n_cells * n_inputs + 1,), pair p = cell * n_inputs + input
    indices: np.ndarray  # int32 successor ids; n_cells = OUTSIDE, n_cells + 1 = GOAL
    g_low: np.ndarray  # (n_cells, n_inputs)
    g_high: np.ndarray
    goal_inside: np.ndarray  # (n_cells,) cell lies in the goal box
    goal_meets: np.ndarray  # cell meets the goal box
    avoid_inside: np.ndarray  # cell lies in one avoid box
    avoid_meets: np.ndarray  # cell meets some avoid box
    lipschitz: tuple[float, float] | None = None  # (L_fx, L_fu) used by the ball methods
    build_seconds: float = 0.0
    info: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ sizes
    @property
    def sound(self) -> bool:
        """Whether the successor sets over-approximate the reachable sets (not the baseline)."""
        return self.method in METHODS

    @property
    def n_cells(self) -> int:
        return self.grid.size

    @property
    def n_inputs(self) -> int:
        return self.inputs.size

    @property
    def n_pairs(self) -> int:
        return self.n_cells * self.n_inputs

    @property
    def n_transitions(self) -> int:
        """Stored successor entries, pseudo-successors included."""
        return int(self.indices.size)

    @property
    def nbytes(self) -> int:
        """Memory of the stored relation (indptr and indices)."""
        return int(self.indptr.nbytes + self.indices.nbytes)

    @property
    def counts(self) -> np.ndarray:
        """Number of stored successors of each pair, (n_cells, n_inputs)."""
        return np.diff(self.indptr).reshape(self.n_cells, self.n_inputs)

    @property
    def terminal(self) -> np.ndarray:
        """Cells whose every point is terminal (inside the goal or an avoid box)."""
        return self.goal_inside | self.avoid_inside

    @property
    def enabled(self) -> np.ndarray:
        """(n_cells, n_inputs): pairs none of whose successors is OUTSIDE."""
        where = np.flatnonzero(self.indices == self.n_cells)
        pairs = np.searchsorted(self.indptr, where, side="right") - 1
        leaves = np.zeros(self.n_pairs, bool)
        leaves[pairs] = True
        return ~leaves.reshape(self.n_cells, self.n_inputs)

    # ----------------------------------------------------------------- lookup
    def cell_of(self, X: np.ndarray) -> np.ndarray:
        return self.grid.cell_of(X)

    def cell_bounds(self, S: object) -> tuple[np.ndarray, np.ndarray]:
        return self.grid.cell_bounds(S)

    def input_of(self, U: np.ndarray) -> np.ndarray:
        return self.inputs.input_of(U)

    def input_bounds(self, A: object) -> tuple[np.ndarray, np.ndarray]:
        return self.inputs.bounds(A)

    def successors(self, s: int, a: int) -> np.ndarray:
        """Successor cell ids of the pair (s, a); OUTSIDE and GOAL for the pseudo-successors."""
        s, a = int(s), int(a)
        if not (0 <= s < self.n_cells and 0 <= a < self.n_inputs):
            raise IndexError(f"pair ({s}, {a}) outside [0, {self.n_cells}) x [0, {self.n_inputs})")
        p = s * self.n_inputs + a
        out = self.indices[self.indptr[p]:self.indptr[p + 1]].astype(np.int64)
        out[out == self.n_cells] = OUTSIDE
        out[out == self.n_cells + 1] = GOAL
        return out

    @property
    def reward_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.g_low, self.g_high

    @cached_property
    def digest(self) -> str:
        """A hash of everything that defines the abstraction, for matching saved solutions."""
        h = hashlib.sha256()
        for arr in (self.indptr, self.indices, self.g_low, self.g_high, self.goal_inside,
                    self.goal_meets, self.avoid_inside, self.avoid_meets, self.inputs.lo,
                    self.inputs.hi, *self.grid.edges):
            h.update(np.ascontiguousarray(arr).tobytes())
        h.update(f"{self.model.name}|{self.method}".encode())
        return h.hexdigest()[:20]

    def __repr__(self) -> str:
        return (f"Abstraction({self.model.name!r}, cells={self.grid.shape}, "
                f"inputs={self.n_inputs}, method={self.method!r}, "
                f"transitions={self.n_transitions}, {self.nbytes / 2**20:.1f} MiB)")


def concat_ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The index ranges [starts[i], starts[i] + counts[i]) concatenated: the entries of a set
    of CSR rows, in one array operation."""
    first = np.cumsum(counts) - counts
    return np.repeat(starts - first, counts) + np.arange(int(np.sum(counts)))


# ---------------------------------------------------------------------------- building
def _axes(model: Model) -> list[ca.SX]:
    return [model.x[k] for k in range(model.n)] + [model.u]


def _broadcast_shape(k: int, ndim: int, size: int) -> tuple[int, ...]:
    return tuple(size if i == k else 1 for i in range(ndim))


def _scaled_sum(terms: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """sum of magnitude * width, rounded up; a zero width contributes zero even next to inf."""
    total = np.zeros(())
    for mag, width in terms:
        with np.errstate(invalid="ignore", over="ignore"):
            total = up(total + np.where(width == 0, 0.0, up(mag * width)))
    return total


@dataclass(frozen=True)
class _Rows:
    """The cells of a slab, what one build step covers: rows [start, stop) along axis 0, or
    within one row the columns [first, last) along axis 1. Either way its cells are one
    contiguous range of cell ids (C order)."""

    boxes: list  # per state axis, (lo, hi) of shape (K_k, 1)
    centres: list  # per state axis, (K_k,)
    half_widths: list  # per state axis, (K_k,)
    cells: slice  # the slab's cell ids

    @classmethod
    def of(cls, grid: Grid, start: int, stop: int, columns: slice = slice(None)) -> "_Rows":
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


def _half_widths(rows: _Rows, inputs: InputSet) -> list[np.ndarray]:
    """Per variable, its half-widths shaped to broadcast over (K_0, ..., K_{n-1}, n_inputs)."""
    nd = len(rows.centres) + 1
    out = [h.reshape(_broadcast_shape(k, nd, h.size)) for k, h in enumerate(rows.half_widths)]
    for j in range(inputs.dim):
        out.append(inputs.half_widths[:, j].reshape(
            _broadcast_shape(nd - 1, nd, inputs.size)))
    return out


def _jacobian(model: Model, inputs_too: bool = True) -> ca.SX:
    """df/d(x, u), or df/dx alone when the input cells are single values (zero widths); its
    tape is made once per model by :func:`_tape`."""
    z = ca.vertcat(model.x, model.u)
    return ca.jacobian(differentiable_form(model.next_state, z), z if inputs_too else model.x)


@lru_cache(maxsize=64)
def _tape(model: Model, kind: str) -> GridTape:
    """The grid tape of the model's ``"dynamics"``, ``"reward"``, ``"jacobian"`` (in x and u)
    or ``"jacobian x"``, once per model: making one costs milliseconds, 4 of them a slab."""
    if kind == "dynamics":
        return grid_tape(model.next_state, _axes(model), "dynamics")
    if kind == "reward":
        return grid_tape(model.reward, _axes(model), "reward")
    return grid_tape(_jacobian(model, kind == "jacobian"), _axes(model), "dynamics Jacobian")


@lru_cache(maxsize=16)
def _may_jump_or_be_undefined(model: Model) -> bool:
    """Whether the dynamics' tape has an operation that may jump or leave its domain; once per
    model (a walk over the tape)."""
    z = ca.vertcat(model.x, model.u)
    return may_jump(model.next_state, z) or may_be_undefined(model.next_state, z)


def _ball_constants(builder: "Builder"):
    """Global L_fx, L_fu (infinity norm) over the whole domain: the max of per-cell bounds."""
    model, grid, inputs = builder.model, builder.grid, builder.inputs
    lfx = lfu = np.float64(0.0)
    for rows in builder.slabs(0, grid.shape[0]):
        jac = bounds_of(_tape(model, "jacobian"), rows.boxes + [(inputs.lo, inputs.hi)])
        lfx = max(lfx, np.max(_row_sum_max(jac, model.n, range(model.n))))
        lfu = max(lfu, np.max(_row_sum_max(jac, model.n, range(model.n, model.n + model.m))))
    return float(lfx), float(lfu)


def _successor_boxes(model: Model, rows: _Rows, inputs: InputSet, method: str,
                     ball: tuple[float, float, float, float] | None):
    """Per state dimension, (lo, hi) arrays over the slab's pairs, and the undefined mask.

    ``ball`` is (L_fx, L_fu, eta, mu) for the global "lipschitz" method.
    """
    boxes = rows.boxes + [(inputs.lo, inputs.hi)]
    centre_boxes = [(c[:, None], c[:, None]) for c in rows.centres] + \
        [(inputs.centres, inputs.centres)]
    full = rows.shape + (inputs.size,)
    n = model.n
    need_image = method in ("interval", "hybrid") or _may_jump_or_be_undefined(model)
    image = bounds_of(_tape(model, "dynamics"), boxes) if need_image else None
    undefined = np.zeros(full, bool)
    if image is not None:
        for i in range(n):
            undefined |= image.flags(i)[1]
    if method == "interval":
        lo_out = [image.entry(i)[0] for i in range(n)]
        hi_out = [image.entry(i)[1] for i in range(n)]
    else:
        centre = bounds_of(_tape(model, "dynamics"), centre_boxes)
        if method == "lipschitz":
            lfx, lfu, eta, mu = ball
            r = _scaled_sum([(np.float64(lfx), np.float64(eta)), (np.float64(lfu), np.float64(mu))])
            radii = [r] * n
        else:
            # Input values have zero widths: their columns would only ever be multiplied by 0.
            columns = n if inputs.is_finite_set else n + model.m
            jac = bounds_of(_tape(model, "jacobian" if columns > n else "jacobian x"), boxes)
            widths = _half_widths(rows, inputs)
            if method in ("jacobian", "hybrid"):
                radii = [_scaled_sum([(jac.magnitude(i, j), widths[j])
                                      for j in range(columns)]) for i in range(n)]
            else:  # local-lipschitz: the ball with per-cell constants
                eta = np.float64(max(np.max(h) for h in rows.half_widths))
                mu = np.float64(np.max(inputs.half_widths)) if inputs.half_widths.size else 0.0
                r = _scaled_sum([(_row_sum_max(jac, n, range(n)), eta),
                                 (_row_sum_max(jac, n, range(n, columns)), np.float64(mu))])
                radii = [r] * n
        lo_out, hi_out = [], []
        for i in range(n):
            c_lo, c_hi = centre.entry(i)
            with np.errstate(invalid="ignore"):
                lo_out.append(down(c_lo - radii[i]))
                hi_out.append(up(c_hi + radii[i]))
            undefined |= centre.flags(i)[1]
        if image is not None:
            for i in range(n):
                i_lo, i_hi = image.entry(i)
                lo, hi = lo_out[i], hi_out[i]
                if method in ("jacobian", "hybrid"):
                    # Both boxes hold the image: where the interval image is at hand anyway,
                    # the intersection is free. The ball methods stay the paper's ball.
                    lo, hi = np.maximum(lo, i_lo), np.minimum(hi, i_hi)
                # Where the component may jump, mean-value bounds fail: use its interval image.
                jump = image.flags(i)[0]
                lo_out[i] = np.where(jump, i_lo, lo)
                hi_out[i] = np.where(jump, i_hi, hi)
    lo_out = [np.nan_to_num(np.broadcast_to(a, full), nan=-np.inf) for a in lo_out]
    hi_out = [np.nan_to_num(np.broadcast_to(a, full), nan=np.inf) for a in hi_out]
    return lo_out, hi_out, undefined


def _row_sum_max(jac: GridBounds, n: int, cols: range) -> np.ndarray:
    """Per pair, the infinity norm bound max_i sum_j sup|J_ij| over the given columns."""
    best = np.zeros(())
    for i in range(n):
        row = np.zeros(())
        for j in cols:
            row = up(row + jac.magnitude(i, j))
        best = np.maximum(best, row)
    return best


def _terminal_cells(model: Model, grid: Grid):
    """Per cell: inside/meets the goal, inside one/meets some avoid box."""
    def per_axis(box, test):
        out = np.ones(grid.shape, bool)
        for k in range(grid.dim):
            lo, hi = grid.axis_boxes(k)
            t = test(lo, hi, (box[0][k:k + 1], box[1][k:k + 1]))
            out &= t.reshape(_broadcast_shape(k, grid.dim, grid.shape[k]))
        return out.reshape(-1)

    none = np.zeros(grid.size, bool)
    goal_inside = per_axis(model.goal, box_inside) if model.goal is not None else none
    goal_meets = per_axis(model.goal, box_meets) if model.goal is not None else none
    avoid_inside, avoid_meets = none.copy(), none.copy()
    for b in model.avoid:
        avoid_inside |= per_axis(b, box_inside)
        avoid_meets |= per_axis(b, box_meets)
    return goal_inside, goal_meets, avoid_inside, avoid_meets


def abstract(model: Model, cells: object = None, *, eta: object = None, inputs: object = None,
             mu: object = None, input_values: object = None, method: str = "jacobian",
             lipschitz: tuple[float, float] | None = None,
             memory_limit: int | None = None, progress: Progress | None = None,
             backend: str = "numpy", client: object = None) -> Abstraction:
    """Build Sigma_D for a model.

    Args:
        cells / eta: cells per state dimension, or the largest cell widths.
        inputs / mu / input_values: input cells per input dimension, their largest widths,
            or a finite list of input values (shape (k, m)).
        method: one of ``METHODS`` (see the module docstring).
        lipschitz: ``(L_fx, L_fu)`` for ``method="lipschitz"``, trusted as given; by default
            they are bounded from interval Jacobians over the whole domain.
        memory_limit: bytes the stored relation may take; by default half the machine's
            memory. A larger relation is refused with the estimate, before it is allocated.
        progress: called as ``progress(done, total)`` with pair counts while building.
        backend: ``"numpy"`` builds in this process; ``"dask"`` builds chunks of rows on the
            workers of ``client`` (a ``distributed.Client``; by default a local cluster of two
            worker processes, closed afterwards), with the same code and the same result
            (:mod:`certq.backends.dask`).
    """
    if not isinstance(model, Model):
        raise TypeError(f"model must be a certq.Model, got {type(model).__name__}")
    if method not in METHODS + BASELINE_METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS + BASELINE_METHODS)}, "
                         f"got {method!r}")
    elsewhere = executor(backend, client)
    if elsewhere is not None and method == "centre":
        raise ValueError("method='centre' is built in memory only: use backend='numpy'")
    if lipschitz is not None:
        if method != "lipschitz":
            raise ValueError("lipschitz= is only used by method='lipschitz'")
        try:
            lipschitz = tuple(float(v) for v in lipschitz)
        except (TypeError, ValueError):
            raise TypeError(f"lipschitz must be a pair of numbers (L_fx, L_fu), "
                            f"got {lipschitz!r}") from None
        if len(lipschitz) != 2 or not all(np.isfinite(v) and v >= 0 for v in lipschitz):
            raise ValueError(f"lipschitz must be two finite non-negative numbers, got {lipschitz!r}")
    t0 = time.perf_counter()
    grid = Grid(*model.state_bounds, cells, eta)
    inp = InputSet(*model.input_bounds, inputs, mu, input_values)
    goal_inside, goal_meets, avoid_inside, avoid_meets = _terminal_cells(model, grid)
    if method == "centre":
        return _centre_abstraction(model, grid, inp, t0)
    info: dict = {}
    ball = None
    if method in ("lipschitz", "local-lipschitz"):
        info["eta"] = float(max(np.max(h) for h in grid.half_widths))
        info["mu"] = float(np.max(inp.half_widths)) if inp.half_widths.size else 0.0
    if method == "lipschitz":
        consts = lipschitz if lipschitz is not None else \
            _ball_constants(Builder(model, grid, inp, method, None))
        info["lipschitz"] = (float(consts[0]), float(consts[1]))
        ball = (*info["lipschitz"], info["eta"], info["mu"])
    builder = Builder(model, grid, inp, method, ball)
    terminal = goal_inside | avoid_inside
    limit = memory_limit if memory_limit is not None else _default_memory_limit()
    if elsewhere is not None:
        piece = elsewhere.build(builder, terminal, limit, client, progress)
    else:
        piece = builder.rows(0, grid.shape[0], terminal, limit, progress)
    return Abstraction(model=model, grid=grid, inputs=inp, method=method, indptr=piece.indptr,
                       indices=piece.indices, g_low=piece.g_low, g_high=piece.g_high,
                       goal_inside=goal_inside, goal_meets=goal_meets,
                       avoid_inside=avoid_inside, avoid_meets=avoid_meets,
                       lipschitz=info.get("lipschitz"),
                       build_seconds=time.perf_counter() - t0, info=info)


@dataclass(frozen=True)
class Piece:
    """The CSR relation (``indptr`` from 0) and reward bounds of the pairs of a range of rows."""

    indptr: np.ndarray
    indices: np.ndarray
    g_low: np.ndarray  # (cells of the rows, n_inputs)
    g_high: np.ndarray


def index_type(total: int) -> type:
    """The dtype of ``indptr`` for a relation of ``total`` stored transitions."""
    return np.int32 if total < 2**31 - 1 else np.int64


@dataclass(frozen=True)
class Builder:
    """Everything that building a range of rows (along axis 0) needs. Both backends build
    with :meth:`rows`: in memory all rows at once, on a cluster chunks of whole slabs, so that
    every number is computed from the same arrays."""

    model: Model
    grid: Grid
    inputs: InputSet
    method: str
    ball: tuple[float, float, float, float] | None  # (L_fx, L_fu, eta, mu) for "lipschitz"

    @property
    def row_cells(self) -> int:
        """Cells per row along axis 0."""
        return self.grid.size // self.grid.shape[0]

    @property
    def rows_per_slab(self) -> int:
        """Rows evaluated together: large enough for numpy, small for the cache."""
        return max(1, _SLAB_PAIRS // (self.row_cells * self.inputs.size))

    def slabs(self, start: int, stop: int):
        """The slabs of rows [start, stop), in order: ``rows_per_slab`` rows at a time, or,
        where one row holds more than twice ``_SLAB_PAIRS`` pairs, pieces of a row along axis
        1, so that a slab's temporaries stay small next to the result in 4-D and beyond."""
        grid = self.grid
        per_row = self.row_cells * self.inputs.size
        if per_row <= 2 * _SLAB_PAIRS or grid.dim == 1:
            for first in range(start, stop, self.rows_per_slab):
                yield _Rows.of(grid, first, min(first + self.rows_per_slab, stop))
            return
        step = max(1, _SLAB_PAIRS // (per_row // grid.shape[1]))
        for row in range(start, stop):
            for col in range(0, grid.shape[1], step):
                yield _Rows.of(grid, row, row + 1, slice(col, min(col + step, grid.shape[1])))

    def check_memory(self, total: int, limit: int, complete: bool = True) -> None:
        """Refuse, with the estimate, a relation of ``total`` transitions (``complete`` False:
        at least that many, the rest not built yet) that would take over ``limit`` bytes."""
        n_pairs = self.grid.size * self.inputs.size
        need = total * 4 + (n_pairs + 1) * np.dtype(index_type(total)).itemsize
        if need > limit:
            raise MemoryError(
                f"the {self.method!r} abstraction of {self.model.name!r} on {self.grid.shape} "
                f"cells x {self.inputs.size} inputs would store {'' if complete else 'at least '}"
                f"{total:,} transitions ({need / 2**30:.2f} GiB), over the limit of "
                f"{limit / 2**30:.2f} GiB; use fewer cells or a tighter method")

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
            g_lo[cells_in], g_hi[cells_in] = _reward_bounds(self.model, rows, inp)
            lo, hi, undefined = _successor_boxes(self.model, rows, inp, self.method, self.ball)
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


def _reward_bounds(model: Model, rows: _Rows, inputs: InputSet):
    """g_low, g_high over a slab's pairs, (cells, inputs); infinite where g may be undefined."""
    reward = bounds_of(_tape(model, "reward"), rows.boxes + [(inputs.lo, inputs.hi)])
    full = rows.shape + (inputs.size,)
    cells = int(np.prod(rows.shape))
    lo, hi = (np.broadcast_to(a, full).reshape(cells, inputs.size).copy()
              for a in reward.entry(0))
    bad = np.broadcast_to(reward.flags(0)[1], full).reshape(cells, inputs.size)
    lo[bad], hi[bad] = -np.inf, np.inf
    return lo, hi


def _centre_abstraction(model: Model, grid: Grid, inp: InputSet, t0: float) -> Abstraction:
    """Algorithm 2's model: everything decided at the centres (a baseline, not sound).

    A cell is a goal or avoid cell when its centre is, so both tables coincide.
    """
    idx = np.unravel_index(np.arange(grid.size), grid.shape)
    centres = np.stack([c[i] for c, i in zip(grid.centres, idx)], axis=-1)
    goal_inside = goal_meets = model.in_goal(centres)
    avoid_inside = avoid_meets = model.in_avoid(centres)
    X = np.repeat(centres, inp.size, axis=0)
    U = np.tile(inp.centres, (grid.size, 1))
    Y = model.step(X, U)
    succ = grid.cell_of(Y)
    beyond = succ == OUTSIDE
    succ[beyond] = np.where(model.in_goal(Y[beyond]), grid.size + 1, grid.size)
    live = ~np.repeat(goal_inside | avoid_inside, inp.size)
    indptr = np.zeros(succ.size + 1, np.int32 if succ.size < 2**31 - 1 else np.int64)
    np.cumsum(live, out=indptr[1:])
    g = model.reward_at(X, U).reshape(grid.size, inp.size)
    return Abstraction(model=model, grid=grid, inputs=inp, method="centre", indptr=indptr,
                       indices=succ[live].astype(np.int32), g_low=g, g_high=g.copy(),
                       goal_inside=goal_inside, goal_meets=goal_meets,
                       avoid_inside=avoid_inside, avoid_meets=avoid_meets,
                       build_seconds=time.perf_counter() - t0)


def _default_memory_limit() -> int:
    """Half of the machine's physical memory."""
    import os

    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (ValueError, OSError, AttributeError):
        return 4 * 2**30
