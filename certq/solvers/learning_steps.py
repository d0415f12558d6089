"""The two implementations of one learning step, and the episode slots they share.

:class:`NumpyStep` is the reference; :class:`NativeStep` runs the same step by
``learn_kernel.c`` (compiled by :mod:`certq.native`) on its own layout of the same data. Both
draw on the same uniform numbers and perform the same floating-point operations with the same
outward rounding, so they return bit-identical tables: :func:`episode_step` takes the compiled
one wherever it is available.
"""

from __future__ import annotations

import ctypes

import numpy as np

from certq import native
from certq.abstraction import Abstraction
from certq.inclusion import down, up
from certq.solution import Backup

# learn_kernel.c's pair_t: what a target needs of a pair, 32 bytes, two to a cache line.
PAIR = np.dtype([("lo", np.int32), ("count", np.int32), ("n_real", np.int32), ("mark", np.int32),
                 ("g_low", float), ("g_high", float)])
# The array fields of learn_kernel.c's learn_ctx, in order.
POINTERS = ("pair", "indices", "terminal", "q", "value", "greedy", "cells", "steps", "draw",
            "pairs", "unique", "new_low", "new_high")


def _relax_low(q: np.ndarray, target: np.ndarray, alpha: float) -> np.ndarray:
    """q + alpha (target - q), every operation rounded down; exact where target == q."""
    with np.errstate(invalid="ignore"):
        return np.where(target == q, q, down(q + down(alpha * down(target - q))))


def _relax_high(q: np.ndarray, target: np.ndarray, alpha: float) -> np.ndarray:
    """q + alpha (target - q), every operation rounded up; exact where target == q."""
    with np.errstate(invalid="ignore"):
        return np.where(target == q, q, up(q + up(alpha * up(target - q))))


def _best(flat: np.ndarray, cells: np.ndarray, n_in: int,
          arg: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """max_a q(s, a) and, if ``arg``, its argmax (the first input on ties) for cells of a flat
    table, one input at a time: numpy reduces a short last axis slowly."""
    base = cells * n_in
    best = flat[base]
    where = np.zeros(cells.size, np.int64) if arg else None
    for j in range(1, n_in):
        q = flat[base + j]
        if where is not None:
            where[q > best] = j
        np.maximum(best, q, out=best)
    return best, where


class _Table:
    """A Q-table, flat over pairs, with v(s) = max_a q(s, a) kept up to date and, for the
    table that drives the behaviour, its argmax (the greedy inputs)."""

    def __init__(self, q: np.ndarray, greedy: bool, pseudo: np.ndarray) -> None:
        self.q = q
        self.flat = q.reshape(-1)
        self.n_in = q.shape[1]
        values, self.argmax = _best(self.flat, np.arange(q.shape[0]), self.n_in, greedy)
        # The successor values Backup.targets reads: v(s) for every cell, then OUTSIDE, GOAL.
        self.extended = np.concatenate([values, pseudo])
        self.values = self.extended[:q.shape[0]]

    def set(self, pairs: np.ndarray, cells: np.ndarray, new: np.ndarray) -> None:
        """q(pairs) <- new, for the pairs of the given cells."""
        self.flat[pairs] = new
        self.values[cells], arg = _best(self.flat, cells, self.n_in, self.argmax is not None)
        if arg is not None:
            self.argmax[cells] = arg


class Walk:
    """What a step of the episodes needs besides the tables: the relation, the parameters and
    the slots of the running episodes (their cells and step counts in the first n slots, and
    the step's uniform draws, 3 per episode, in the first 3 n entries of ``draw``)."""

    def __init__(self, abst: Abstraction, exploration: float, alpha: float, max_steps: int,
                 batch: int) -> None:
        self.n_in, self.n_cells = abst.n_inputs, abst.n_cells
        self.exploration, self.alpha = exploration, alpha
        self.max_steps = max_steps
        self.indptr, self.indices, self.terminal = abst.indptr, abst.indices, abst.terminal
        counts = np.diff(self.indptr)
        # Pseudo-successors are stored after the cells of a pair: its first n_real are cells.
        pseudo = np.concatenate([[0], np.cumsum(self.indices >= self.n_cells)])
        self.n_real = counts - (pseudo[self.indptr[1:]] - pseudo[self.indptr[:-1]])
        self.cells = np.empty(batch, np.int64)
        self.steps = np.empty(batch, np.int64)
        self.draw = np.empty(3 * batch)


class NumpyStep:
    """One Jacobi step of the running episodes with numpy (the reference implementation).

    ``q_low`` and ``q_high`` are the tables being learned (the same array for one table)."""

    def __init__(self, walk: Walk, backup: Backup, q_low: np.ndarray, q_high: np.ndarray,
                 pseudo: np.ndarray, two_tables: bool, by_high: bool) -> None:
        self.walk, self.backup, self.two_tables = walk, backup, two_tables
        self.low = _Table(q_low, greedy=not by_high, pseudo=pseudo)
        self.high = _Table(q_high, greedy=by_high, pseudo=pseudo) if two_tables else self.low
        self.greedy = (self.high if by_high else self.low).argmax
        self.q_low, self.q_high = self.low.q, self.high.q
        self.mark = np.empty(walk.n_cells * walk.n_in, np.int64)
        self.last_entry = max(walk.indices.size - 1, 0)

    def __call__(self, n: int) -> tuple[int, int]:
        """Advance the first n episodes; returns (episodes still running, pairs updated)."""
        w, low, high = self.walk, self.low, self.high
        cells, steps = w.cells[:n], w.steps[:n]
        draw = w.draw[:3 * n].reshape(3, n)
        random_input = np.minimum((draw[1] * w.n_in).astype(np.int64), w.n_in - 1)
        pairs = cells * w.n_in + np.where(draw[0] < w.exploration, random_input,
                                          self.greedy[cells])
        order = np.arange(n)
        self.mark[pairs] = order
        first = self.mark[pairs] == order  # one occurrence of each pair
        unique, touched = pairs[first], cells[first]
        t_low, t_high = self.backup.targets(unique, low.extended, high.extended)
        low.set(unique, touched, _relax_low(low.flat[unique], t_low, w.alpha))
        if self.two_tables:
            high.set(unique, touched, _relax_high(high.flat[unique], t_high, w.alpha))
        k = w.n_real[pairs]
        pick = np.minimum((draw[2] * k).astype(np.int64), np.maximum(k - 1, 0))
        nxt = w.indices[np.minimum(w.indptr[pairs] + pick, self.last_entry)].astype(np.int64)
        steps += 1
        alive = k > 0
        alive[alive] = ~w.terminal[nxt[alive]]
        alive &= steps < w.max_steps
        kept = nxt[alive]
        w.steps[:kept.size] = steps[alive]
        w.cells[:kept.size] = kept
        return kept.size, unique.size


class Context(ctypes.Structure):
    """learn_ctx of learn_kernel.c, field for field."""

    _fields_ = ([(name, ctypes.c_int64) for name in ("n_in", "width", "max_steps", "two",
                                                     "by_high")]
                + [(name, ctypes.c_double) for name in ("exploration", "alpha", "gamma")]
                + [(name, ctypes.c_void_p) for name in POINTERS]
                + [("updates", ctypes.c_int64)])


class NativeStep:
    """The same step as :class:`NumpyStep` by the compiled kernel, on its own layout of the
    same data: the relation packed per pair, the rows of both tables of a cell side by side
    (``q_low`` and ``q_high`` are views of them), max_a q(s, a) and the greedy inputs. It
    shares the episode slots."""

    def __init__(self, kernel: ctypes.CDLL, walk: Walk, backup: Backup, q_low: np.ndarray,
                 q_high: np.ndarray, pseudo: np.ndarray, two_tables: bool,
                 by_high: bool) -> None:
        abst, term, n_in = backup.abstraction, backup.terminal, walk.n_in
        pair = _aligned(abst.n_pairs, PAIR)
        pair["lo"] = walk.indptr[:-1]
        pair["count"] = np.diff(walk.indptr)
        pair["n_real"] = walk.n_real
        pair["g_low"], pair["g_high"] = abst.g_low.reshape(-1), abst.g_high.reshape(-1)
        width = _row_width(n_in)
        rows = _aligned(walk.n_cells * width, np.dtype(float)).reshape(walk.n_cells, width)
        rows[:, :n_in], rows[:, n_in:2 * n_in] = q_low, q_high
        rows[:, 2 * n_in], rows[:, 2 * n_in + 1] = term.lo_term, term.hi_term
        self.q_low = rows[:, :n_in]
        self.q_high = rows[:, n_in:2 * n_in] if two_tables else self.q_low
        every = np.arange(walk.n_cells)
        v_low, arg_low = _best(q_low.reshape(-1), every, n_in, not by_high)
        v_high, arg_high = _best(q_high.reshape(-1), every, n_in, by_high)
        batch = walk.cells.size
        arrays = dict(
            pair=pair, indices=np.ascontiguousarray(walk.indices, np.int32),
            terminal=np.ascontiguousarray(walk.terminal, np.bool_).view(np.uint8), q=rows,
            value=np.stack([np.concatenate([v_low, pseudo]), np.concatenate([v_high, pseudo])],
                           axis=1),
            greedy=(arg_high if by_high else arg_low).astype(np.int32), cells=walk.cells,
            steps=walk.steps, draw=walk.draw, pairs=np.empty(batch, np.int64),
            unique=np.empty(batch, np.int64), new_low=np.empty(batch), new_high=np.empty(batch))
        self._arrays = arrays  # the context points into them: keep them alive
        self._context = Context(n_in, width, walk.max_steps, int(two_tables), int(by_high),
                                walk.exploration, walk.alpha, backup.gamma,
                                *(arrays[name].ctypes.data for name in POINTERS), 0)
        self._ref = ctypes.byref(self._context)
        self._step = kernel.learn_step
        self._step.argtypes = [ctypes.c_void_p, ctypes.c_int64]
        self._step.restype = ctypes.c_int64

    def __call__(self, n: int) -> tuple[int, int]:
        """Advance the first n episodes; returns (episodes still running, pairs updated)."""
        alive = self._step(self._ref, n)
        return alive, self._context.updates


def _row_width(n_in: int) -> int:
    """Doubles per row of the kernel's q: both tables and the two terminal values, 2 n_in + 2,
    rounded up so that, 64-byte aligned, a row never straddles a cache line it need not (a
    power of two up to 8, then a multiple of 8)."""
    need = 2 * n_in + 2
    return 1 << (need - 1).bit_length() if need <= 8 else -(-need // 8) * 8


def _aligned(n: int, dtype: np.dtype, align: int = 64) -> np.ndarray:
    """A zeroed array of n records starting at a multiple of ``align`` bytes."""
    raw = np.zeros(n * dtype.itemsize + align, np.uint8)
    start = -raw.ctypes.data % align
    return raw[start:start + n * dtype.itemsize].view(dtype)


def kernel() -> ctypes.CDLL | None:
    """The compiled learning step, or None (no compiler, or CERTQ_NATIVE=0)."""
    return native.kernel("learn_kernel.c")


def episode_step(walk: Walk, backup: Backup, q_low: np.ndarray, q_high: np.ndarray,
                 pseudo: np.ndarray, two_tables: bool, by_high: bool) -> NumpyStep | NativeStep:
    """The compiled step where it is available, else numpy's: the same step either way."""
    # The kernel holds successor offsets and slot numbers in int32.
    lib = kernel() if max(backup.abstraction.n_transitions, walk.cells.size) < 2**31 else None
    return NumpyStep(walk, backup, q_low, q_high, pseudo, two_tables, by_high) if lib is None \
        else NativeStep(lib, walk, backup, q_low, q_high, pseudo, two_tables, by_high)
