"""The two Bellman operators of Sigma_D (Eq. 18-19), rounded outward, over all pairs or a batch.

``q_low`` is backed up with ``g_low`` and the least successor value, ``q_high`` with ``g_high``
and the greatest; terminal cells contribute their terminal values (docs/abstraction.md). Every
product and sum is rounded down for ``q_low`` and up for ``q_high``, so the computed iterates
never cross the exact ones. Solvers (exact iteration, the worst-case game, Q-learning) share
this module so that they agree on what the tables mean.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from certq import native
from certq._checks import check_gamma
from certq.abstraction import Abstraction, c_relation, concat_ranges
from certq.inclusion import down, up


@dataclass(frozen=True)
class Terminal:
    """Terminal values of an abstraction for one discount factor."""

    v_out: float  # value of leaving the state box
    v_avoid: float  # value of entering an avoid box
    lo_term: np.ndarray  # (n_cells,) least terminal value a cell may hold, +inf if none
    hi_term: np.ndarray  # (n_cells,) greatest, -inf if none
    fully: np.ndarray  # (n_cells,) every point of the cell is terminal


def terminal_values(abst: Abstraction, gamma: float) -> Terminal:
    """Terminal values of Model(outside_value, avoid_value); ``None`` means min g / (1 - gamma).

    min g is ``Model.reward_floor``, a bound over the whole domain, so the default belongs to
    the model, not to a grid. It is a definition of the true problem, not an estimate, so it
    needs no rounding: the true system and both tables use the same float.
    """
    gamma = check_gamma(gamma)
    default = abst.model.reward_floor / (1.0 - gamma)
    model = abst.model
    v_out = default if model.outside_value is None else model.outside_value
    v_avoid = default if model.avoid_value is None else model.avoid_value
    lo_term = np.full(abst.n_cells, np.inf)
    hi_term = np.full(abst.n_cells, -np.inf)
    lo_term[abst.avoid_meets] = v_avoid
    hi_term[abst.avoid_meets] = v_avoid
    goal = abst.goal_meets & ~abst.avoid_inside
    lo_term[goal] = np.minimum(lo_term[goal], 0.0)
    hi_term[goal] = np.maximum(hi_term[goal], 0.0)
    return Terminal(float(v_out), float(v_avoid), lo_term, hi_term, abst.terminal.copy())


class Strategy(NamedTuple):
    """A greedy strategy of both tables, as one successor per node: node i (a cell, then
    OUTSIDE and GOAL) is worth ``value[i] + gamma * (worth of next[i])``, or ``value[i]`` where
    ``next[i] < 0`` (a terminal value, and the two pseudo-successors)."""

    value_low: np.ndarray  # (n_cells + 2,) float
    next_low: np.ndarray  # (n_cells + 2,) int32
    value_high: np.ndarray
    next_high: np.ndarray


class Sweep(NamedTuple):
    """What one Bellman sweep gives (:meth:`Backup.step`); None where not asked for."""

    q_low: np.ndarray | None  # (n_cells, n_inputs), the backed-up tables
    q_high: np.ndarray | None
    change: tuple[float, float] | None  # max |T q - q| of the tables q given, rounded up
    v_low: np.ndarray | None  # Backup.values of the backed-up tables
    v_high: np.ndarray | None
    strategy: Strategy | None  # the greedy strategies of the backed-up tables
    moved: tuple[float, float] | None = None  # max |v' - v| over the cells, rounded up


class Backup:
    """Outward-rounded Bellman backups of both tables for one abstraction and discount.

    Each sweep runs in ``solve_kernel.c`` where :mod:`certq.native` compiles it, else in
    numpy; both give the same tables bit for bit (zeros aside: numpy's np.fmin and np.fmax
    return either zero of a tie, and the sign of a zero never reaches a backup)."""

    def __init__(self, abst: Abstraction, gamma: float) -> None:
        self.abstraction = abst
        self.gamma = check_gamma(gamma)
        self.terminal = terminal_values(abst, self.gamma)
        self._g_low = np.ascontiguousarray(abst.g_low, float).reshape(-1)
        self._g_high = np.ascontiguousarray(abst.g_high, float).reshape(-1)
        self._pseudo = np.array([self.terminal.v_out, 0.0])  # OUTSIDE, GOAL

    # Per-pair arrays of the numpy sweep, made on first use: the games and the compiled
    # sweeps never need them, and at 1e7 pairs they keep 320 MB.
    @cached_property
    def _live(self) -> np.ndarray:
        """Pairs with successors."""
        return np.flatnonzero(self.abstraction.counts > 0)

    @cached_property
    def _starts(self) -> np.ndarray:
        """Where the successors of each pair of ``_live`` start in ``indices``."""
        return self.abstraction.indptr[:-1][self._live].astype(np.int64)

    @cached_property
    def _lo_term(self) -> np.ndarray:
        """Each cell's lower terminal value, once per pair."""
        return np.repeat(self.terminal.lo_term, self.abstraction.n_inputs)

    @cached_property
    def _hi_term(self) -> np.ndarray:
        """Each cell's upper terminal value, once per pair."""
        return np.repeat(self.terminal.hi_term, self.abstraction.n_inputs)

    def _scratch(self, n_values: int) -> np.ndarray:
        """Room for the compiled sweep's successor values, both tables interleaved; kept for
        the next sweep of as many values."""
        if getattr(self, "_interleaved", np.empty(0)).size != 2 * n_values:
            self._interleaved = np.empty(2 * n_values)
        return self._interleaved

    def initial(self, init: float) -> tuple[np.ndarray, np.ndarray]:
        """The 0-th iterates: ``init`` as the Bellman part, terminal values mixed in."""
        abst = self.abstraction
        bellman = np.where(np.repeat(self.terminal.fully, abst.n_inputs), np.nan, float(init))
        return self._combine(bellman, bellman, None)

    def _combine(self, low: np.ndarray, high: np.ndarray, pairs: np.ndarray | None):
        """Mix Bellman parts (NaN where dropped) with the terminal values of their cells.

        ``pairs`` None means all pairs, returned as (n_cells, n_inputs) tables.
        """
        if pairs is None:
            shape = (self.abstraction.n_cells, self.abstraction.n_inputs)
            return (np.fmin(self._lo_term, low).reshape(shape),
                    np.fmax(self._hi_term, high).reshape(shape))
        return np.fmin(self._lo_term[pairs], low), np.fmax(self._hi_term[pairs], high)

    def values(self, q_low: np.ndarray, q_high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Successor values v(s') = max_a q(s', a), with OUTSIDE and GOAL appended."""
        return (np.concatenate([_row_max(q_low), self._pseudo]),
                np.concatenate([_row_max(q_high), self._pseudo]))

    def sweep(self, q_low: np.ndarray, q_high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One synchronous backup of every pair of both tables."""
        done = self.step(*self.values(q_low, q_high))
        return done.q_low, done.q_high

    def residuals(self, q_low: np.ndarray, q_high: np.ndarray) -> tuple[float, float]:
        """max |q - T q| of each table: the distance to its fixed point is at most
        this / (1 - gamma)."""
        return self.step(*self.values(q_low, q_high), q_low, q_high, tables=False).change

    def step(self, v_low: np.ndarray, v_high: np.ndarray, q_low: np.ndarray | None = None,
             q_high: np.ndarray | None = None, *, tables: bool = True, values: bool = False,
             greedy: bool = False, out: tuple[np.ndarray, np.ndarray] | None = None,
             sides: tuple[bool, bool] = (True, True)) -> Sweep:
        """One sweep from successor values (as :meth:`values` returns them), with what the
        solvers read of it: the backed-up tables (``tables``), their change from the tables
        ``q_low``, ``q_high`` whose values these are (if given), the values of the backed-up
        tables (``values``, with ``moved``: how far they are from ``v_low``, ``v_high``) and
        their greedy strategies (``greedy``: per cell the first input
        of greatest backed-up value and, for that pair, the first successor attaining the least
        (``q_low``) or greatest (``q_high``) value, or the terminal value where it is the
        entry). ``out``: two (n_cells, n_inputs) float arrays to write the tables into (a
        solver's buffers, reused from sweep to sweep: fresh pages cost more than the sweep).
        ``sides``: which of the two tables to back up (the compiled sweep skips the other; its
        fields are None and its changes 0)."""
        shape = (self.abstraction.n_cells, self.abstraction.n_inputs)
        if out is None and tables:
            out = (np.empty(shape), np.empty(shape))
        lib = solve_kernel()
        if lib is None:
            done = self._numpy_step(v_low, v_high, q_low, q_high, out, values, greedy)
        else:
            done = self._compiled_step(lib, v_low, v_high, q_low, q_high, out, values, greedy,
                                       1 * sides[0] + 2 * sides[1])
        return done if all(sides) else _one_side(done, sides)

    def _numpy_step(self, v_low, v_high, q_low, q_high, out, values, greedy) -> Sweep:
        """:meth:`step` in numpy, the compiled kernel's twin."""
        bell_low, bell_high = self._bellman(v_low, v_high)
        new_low, new_high = self._combine(bell_low, bell_high, None)
        if out is not None:
            np.copyto(out[0], new_low)
            np.copyto(out[1], new_high)
        change = None if q_low is None else (max_change(new_low, q_low),
                                             max_change(new_high, q_high))
        best, moved = (None, None), None
        if values:
            best, n = self.values(new_low, new_high), self.abstraction.n_cells
            moved = (max_change(best[0][:n], v_low[:n]), max_change(best[1][:n], v_high[:n]))
        strategy = _greedy(self, v_low, v_high, new_low, new_high, bell_low, bell_high) \
            if greedy else None
        return Sweep(*(out or (None, None)), change, *best, strategy, moved)

    def _compiled_step(self, lib, v_low, v_high, q_low, q_high, out, values, greedy,
                       sides) -> Sweep:
        """:meth:`step` by ``solve_kernel.c``'s ``sweep``: one pass over the relation."""
        abst, term = self.abstraction, self.terminal
        n = abst.n_cells
        new = out or (None, None)
        best = (np.empty(n + 2), np.empty(n + 2)) if values else (None, None)
        strategy = Strategy(np.empty(n + 2), np.empty(n + 2, np.int32), np.empty(n + 2),
                            np.empty(n + 2, np.int32)) if greedy else None
        change = np.empty(4)
        given = (None, None) if q_low is None else (_contiguous(q_low), _contiguous(q_high))
        lib.sweep(_i64(n), _i64(abst.n_inputs), *c_relation(abst.indptr, abst.indices),
                  *map(_pointer, (_contiguous(v_low), _contiguous(v_high), self._g_low,
                                  self._g_high, term.lo_term, term.hi_term)),
                  ctypes.c_double(self.gamma), *map(_pointer, given), _pointer(change),
                  *map(_pointer, new), *map(_pointer, best),
                  *map(_pointer, strategy or (None,) * 4), _i64(sides), _i64(v_low.size),
                  _pointer(self._scratch(v_low.size)))
        for v in (*best, *(strategy or ())[::2]):
            if v is not None:
                v[n:] = self._pseudo
        if strategy is not None:
            strategy.next_low[n:] = strategy.next_high[n:] = -1
        return Sweep(*new, None if q_low is None else (float(change[0]), float(change[1])),
                     *best, strategy, (float(change[2]), float(change[3])) if values else None)

    def _bellman(self, v_low: np.ndarray, v_high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Bellman parts of every pair (flat), NaN where a pair has no successors."""
        abst = self.abstraction
        low = np.full(abst.n_pairs, np.nan)
        high = np.full(abst.n_pairs, np.nan)
        if self._live.size:
            worst = np.minimum.reduceat(v_low[abst.indices], self._starts)
            best = np.maximum.reduceat(v_high[abst.indices], self._starts)
            low[self._live] = self._bellman_low(worst, self._live)
            high[self._live] = self._bellman_high(best, self._live)
        return low, high

    def _bellman_low(self, worst: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return down(self._g_low[pairs] + down(self.gamma * worst))

    def _bellman_high(self, best: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        # g_high = +inf (reward undefined) with best = -inf (every successor worth -inf) gives
        # NaN, which _combine drops in favour of hi_term: the pair is then worth -inf or its
        # terminal value, as it must be when no successor can be reached.
        with np.errstate(invalid="ignore"):
            return up(self._g_high[pairs] + up(self.gamma * best))

    def targets(self, pairs: np.ndarray, v_low: np.ndarray,
                v_high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Backed-up values of a batch of pairs (flat ids), reading only their successors.

        This is the target of Algorithm 3: every successor is observed, the lower table takes
        the least successor value and the upper table the greatest. ``v_low`` and ``v_high``
        are successor values as :meth:`values` returns them (n_cells + 2: OUTSIDE and GOAL
        last), so that each transition costs one gather. Compiled where the kernel is.
        """
        abst = self.abstraction
        pairs = np.ascontiguousarray(pairs, np.int64)
        lib = solve_kernel()
        if lib is not None:
            low, high = np.empty(pairs.size), np.empty(pairs.size)
            term = self.terminal
            lib.targets(_i64(pairs.size), _pointer(pairs), _i64(abst.n_inputs),
                        *c_relation(abst.indptr, abst.indices),
                        *map(_pointer, (_contiguous(v_low), _contiguous(v_high), self._g_low,
                                        self._g_high, term.lo_term, term.hi_term)),
                        ctypes.c_double(self.gamma), _pointer(low), _pointer(high))
            return low, high
        lo = abst.indptr[pairs].astype(np.int64)
        n = abst.indptr[pairs + 1].astype(np.int64) - lo
        low = np.full(pairs.size, np.nan)
        high = np.full(pairs.size, np.nan)
        has = n > 0
        if has.any():
            lo_h, n_h = lo[has], n[has]
            seg = np.cumsum(n_h) - n_h
            succ = abst.indices[concat_ranges(lo_h, n_h)]
            low[has] = self._bellman_low(np.minimum.reduceat(v_low[succ], seg), pairs[has])
            high[has] = self._bellman_high(np.maximum.reduceat(v_high[succ], seg), pairs[has])
        return self._combine(low, high, pairs)


def _one_side(done: Sweep, sides: tuple[bool, bool]) -> Sweep:
    """``done`` with the fields of the table not in ``sides`` None and its changes 0."""
    low, high = sides

    def pick(keep: bool, a):
        return a if keep else None

    def changes(c):
        return None if c is None else (c[0] if low else 0.0, c[1] if high else 0.0)

    strategy = None if done.strategy is None else Strategy(
        *(pick(low, a) for a in done.strategy[:2]), *(pick(high, a) for a in done.strategy[2:]))
    return Sweep(pick(low, done.q_low), pick(high, done.q_high), changes(done.change),
                 pick(low, done.v_low), pick(high, done.v_high), strategy, changes(done.moved))


def _greedy(backup: Backup, v_low: np.ndarray, v_high: np.ndarray, q_low: np.ndarray,
            q_high: np.ndarray, bell_low: np.ndarray, bell_high: np.ndarray) -> Strategy:
    """The greedy strategies of backed-up tables (:meth:`Backup.step`), in numpy."""
    abst, term = backup.abstraction, backup.terminal
    pseudo, stop = backup._pseudo, np.full(2, -1, np.int32)
    sides = []
    for q, bell, v, g, cell_term, reduce in (
            (q_low, bell_low, v_low, backup._g_low, term.lo_term, np.minimum),
            (q_high, bell_high, v_high, backup._g_high, term.hi_term, np.maximum)):
        pairs = np.arange(abst.n_cells) * abst.n_inputs + _first_argmax(q)
        b = bell[pairs]
        with np.errstate(invalid="ignore"):
            kept = ~np.isnan(b) & ~(cell_term < b if reduce is np.minimum else cell_term > b)
        nodes = np.full(abst.n_cells, -1, np.int32)
        nodes[kept] = _first_extreme(abst, pairs[kept], v, reduce)
        sides += [np.concatenate([np.where(kept, g[pairs], q.reshape(-1)[pairs]), pseudo]),
                  np.concatenate([nodes, stop])]
    return Strategy(*sides)


def _first_argmax(q: np.ndarray) -> np.ndarray:
    """The first input of greatest value in each row (rows without NaN)."""
    best, arg = q[:, 0].copy(), np.zeros(q.shape[0], np.int64)
    for j in range(1, q.shape[1]):
        better = q[:, j] > best
        arg[better] = j
        best[better] = q[better, j]
    return arg


def _first_extreme(abst: Abstraction, pairs: np.ndarray, v: np.ndarray, reduce) -> np.ndarray:
    """The first successor of each pair (each with successors) whose value is the least
    (``np.minimum``) or greatest (``np.maximum``) of its successors' values."""
    lo = abst.indptr[pairs].astype(np.int64)
    n = abst.indptr[pairs + 1].astype(np.int64) - lo
    entries = concat_ranges(lo, n)
    vals = v[abst.indices[entries]]
    seg = np.cumsum(n) - n
    hit = vals == np.repeat(reduce.reduceat(vals, seg), n)
    first = np.minimum.reduceat(np.where(hit, np.arange(entries.size), entries.size), seg)
    return abst.indices[entries[first]]


def solve_kernel() -> ctypes.CDLL | None:
    """The compiled ``solve_kernel.c``, or None (no C compiler, or ``CERTQ_NATIVE=0``)."""
    return native.kernel("solve_kernel.c")


def _contiguous(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, float)


def _pointer(a: np.ndarray | None) -> object:
    """A C pointer to a contiguous array (it holds the array, so a temporary stays alive
    through the call), or NULL for None."""
    return ctypes.c_void_p() if a is None else a.ctypes


def _i64(n: int) -> ctypes.c_int64:
    return ctypes.c_int64(n)


def _row_max(q: np.ndarray) -> np.ndarray:
    """max over inputs: column by column for few inputs, where it is several times faster than
    q.max(axis=1), which is faster for many (SCOTS's vehicle: 49). Both return NaN for a row
    with a NaN."""
    if q.shape[1] > 8:
        return q.max(axis=1)
    out = q[:, 0].copy()
    for j in range(1, q.shape[1]):
        np.maximum(out, q[:, j], out=out)
    return out


def max_change(a: np.ndarray, b: np.ndarray) -> float:
    """Largest |a - b|, rounded up; equal infinities count as 0."""
    with np.errstate(invalid="ignore"):
        d = np.abs(a - b)
    d[(a == b)] = 0.0
    return float(up(np.max(d))) if d.size else 0.0


def sound_shift(q: np.ndarray, residual: float, gamma: float, side: str) -> np.ndarray:
    """A table moved outward by residual / (1 - gamma): a bound on the exact fixed point.

    For a gamma-contraction T with fixed point q*, |q - q*| <= |q - T q| / (1 - gamma).
    """
    margin = up(np.float64(residual) / down(np.float64(1.0 - gamma)))
    return down(q - margin) if side == "low" else up(q + margin)
