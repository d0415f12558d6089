"""The two Bellman operators of Sigma_D (Eq. 18-19), rounded outward, over all pairs or a batch.

``q_low`` is backed up with ``g_low`` and the least successor value, ``q_high`` with ``g_high``
and the greatest; terminal cells contribute their terminal values (docs/abstraction.md). Every
product and sum is rounded down for ``q_low`` and up for ``q_high``, so the computed iterates
never cross the exact ones. Solvers (exact iteration, the worst-case game, Q-learning) share
this module so that they agree on what the tables mean.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from certq._checks import check_gamma
from certq.abstraction import Abstraction, concat_ranges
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


class Backup:
    """Outward-rounded Bellman backups of both tables for one abstraction and discount."""

    def __init__(self, abst: Abstraction, gamma: float) -> None:
        self.abstraction = abst
        self.gamma = check_gamma(gamma)
        self.terminal = terminal_values(abst, self.gamma)
        self._g_low = abst.g_low.reshape(-1)
        self._g_high = abst.g_high.reshape(-1)
        self._pseudo = np.array([self.terminal.v_out, 0.0])  # OUTSIDE, GOAL

    # Per-pair arrays of the numpy sweep, made on first use: the games and the compiled
    # residuals never need them, and at 1e7 pairs they keep 320 MB.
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
        abst = self.abstraction
        v_low, v_high = self.values(q_low, q_high)
        low = np.full(abst.n_pairs, np.nan)
        high = np.full(abst.n_pairs, np.nan)
        if self._live.size:
            worst = np.minimum.reduceat(v_low[abst.indices], self._starts)
            best = np.maximum.reduceat(v_high[abst.indices], self._starts)
            low[self._live] = self._bellman_low(worst, self._live)
            high[self._live] = self._bellman_high(best, self._live)
        return self._combine(low, high, None)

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
        last), so that each transition costs one gather.
        """
        abst = self.abstraction
        pairs = np.asarray(pairs, np.int64)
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

    def residuals(self, q_low: np.ndarray, q_high: np.ndarray) -> tuple[float, float]:
        """max |q - T q| of each table: the distance to its fixed point is at most
        this / (1 - gamma)."""
        nl, nh = self.sweep(q_low, q_high)
        return max_change(nl, q_low), max_change(nh, q_high)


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
