"""Q-learning on an abstraction: the paper's Algorithm 3 (two tables) and Algorithm 2 (one).

Algorithm 3 as printed has two typos (PAPER-NOTES.md): the update misses "- Q", and the upper
table is backed up with g_low. certq uses the standard rule with g_high for the upper table::

    q_low(s, a)  <- q_low(s, a)  + alpha (target_low(s, a)  - q_low(s, a))
    q_high(s, a) <- q_high(s, a) + alpha (target_high(s, a) - q_high(s, a))

where the targets are the Bellman backups of :meth:`certq.bellman.Backup.targets`: every
successor of the pair is observed, the lower table takes the least successor value and g_low,
the upper table the greatest and g_high, and terminal values are mixed in as in value iteration.
The targets are deterministic (no sampling noise), so a constant ``alpha`` converges to the
fixed points of :func:`certq.solve` as long as every pair keeps being visited.

``batch`` episodes advance together as arrays. In one step every target reads the tables as
they were before the step (a Jacobi step over the batch); a pair that several episodes visit in
the same step is updated once, with its one target, so the result does not depend on the order
of the episodes. A slot whose episode ends starts the next episode at once, until ``episodes``
have been started.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Callable

import numpy as np

from certq.abstraction import METHODS, Abstraction, abstract
from certq.bellman import Backup, check_gamma
from certq.interval import down, up
from certq.model import Model
from certq.solution import Solution

Progress = Callable[[int, int], None]
BEHAVIOURS = ("low", "high")


def learn(abst: Abstraction, gamma: float, *, alpha: float = 0.4, exploration: float = 0.4,
          episodes: int = 2000, max_steps: int = 500, seed: int = 0, batch: int = 256,
          init: float = 0.0, behaviour: str = "low", reference: Solution | None = None,
          record_every: int | None = None, progress: Progress | None = None) -> Solution:
    """Learn q_low and q_high on a sound abstraction by the corrected Algorithm 3.

    Episodes start in uniformly drawn non-terminal cells. At each step the input is
    epsilon-greedy on the ``behaviour`` table (``"low"``: argmax_a q_low(s, a), the input the
    certified lower controller would take; ties go to the first input), uniform with probability
    ``exploration``. Both tables are updated, rounded outward (down for q_low, up for q_high).
    The next cell is drawn uniformly among the pair's successors that are cells; the episode
    ends when there is none (only OUTSIDE or GOAL), at a terminal cell, or after ``max_steps``.

    Theorem 3 bounds the true Q-values by the exact fixed points. Learned tables are not exact
    fixed points, so they bound the true values only through the residual shift:
    ``Solution.sound_low`` / ``sound_high`` move them outward by residual / (1 - gamma), with
    the residuals of the final tables, and are bounds whatever the learning reached.

    Args:
        alpha: learning rate in (0, 1].
        exploration: probability in [0, 1] of a uniformly random input.
        episodes, max_steps, batch: episodes in all, steps per episode at most, and how many
            episodes run together.
        init: the initial Bellman part of every non-terminal pair (``Backup.initial``).
        reference: a :func:`certq.solve` solution of the same abstraction and gamma; the
            history then records the distance of each table to it.
        record_every: episodes between history records (default: about 100 records).
        progress: called as ``progress(episodes_done, episodes)``.

    ``Solution.history`` holds ``episodes``, ``updates`` (pair updates so far), ``gap``
    (max q_high - q_low over pairs with successors) and, with a reference, ``error_low`` and
    ``error_high`` (max |q - q_reference| of each table). ``iterations`` counts pair updates.
    """
    if not isinstance(abst, Abstraction):
        raise TypeError(f"abst must be a certq.Abstraction, got {type(abst).__name__}")
    if not abst.sound:
        raise ValueError(f"the abstraction was built with method={abst.method!r}, Algorithm 2's "
                         f"uniform baseline; learn it with certq.learn_uniform, or build a sound "
                         f"one (method in {', '.join(METHODS)})")
    settings = _Settings.checked(gamma, alpha, exploration, episodes, max_steps, seed, batch,
                                 init, behaviour, record_every)
    _check_reference(reference, abst, settings.gamma)
    return _learn(abst, settings, reference, progress, two_tables=True)


def learn_uniform(model: Model, *, cells: object = None, eta: object = None,
                  inputs: object = None, mu: object = None, input_values: object = None,
                  gamma: float, alpha: float = 0.4, exploration: float = 0.4,
                  episodes: int = 2000, max_steps: int = 500, seed: int = 0, batch: int = 256,
                  init: float = 0.0, record_every: int | None = None,
                  progress: Progress | None = None) -> Solution:
    """The paper's Algorithm 2 baseline: Q-learning on the uniform discretisation.

    Builds ``abstract(model, ..., method="centre")`` (one successor per pair, the cell of
    f(centre, input centre), the reward at the centres) and learns one table with the corrected
    rule Q <- Q + alpha (g + gamma max_a' Q(s', a') - Q), episodes as in :func:`learn`. It is
    returned as both ``q_low`` and ``q_high`` (equal arrays), ``solver="uniform"``. The model is
    not sound (``Solution.abstraction.sound`` is False): these values bound nothing about the
    true system.

    The table follows the lower operator of the centre model. Both operators agree there except
    at cells that meet the goal or an avoid box only in part, where the lower one takes the
    worse terminal value; ``residual_high`` measures that difference.
    """
    if not isinstance(model, Model):
        raise TypeError(f"model must be a certq.Model, got {type(model).__name__}")
    settings = _Settings.checked(gamma, alpha, exploration, episodes, max_steps, seed, batch,
                                 init, "low", record_every)
    abst = abstract(model, cells, eta=eta, inputs=inputs, mu=mu, input_values=input_values,
                    method="centre")
    return _learn(abst, settings, None, progress, two_tables=False)


def _check_int(value: object, name: str, least: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
        raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    return int(value)


def _check_real(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class _Settings:
    """Checked learning parameters."""

    gamma: float
    alpha: float
    exploration: float
    episodes: int
    max_steps: int
    seed: int
    batch: int
    init: float
    behaviour: str
    record_every: int

    @classmethod
    def checked(cls, gamma: object, alpha: object, exploration: object, episodes: object,
                max_steps: object, seed: object, batch: object, init: object,
                behaviour: object, record_every: object) -> _Settings:
        alpha_ = _check_real(alpha, "alpha")
        if not 0.0 < alpha_ <= 1.0:
            raise ValueError(f"alpha must lie in (0, 1], got {alpha!r}")
        exploration_ = _check_real(exploration, "exploration")
        if not 0.0 <= exploration_ <= 1.0:
            raise ValueError(f"exploration must lie in [0, 1], got {exploration!r}")
        episodes_ = _check_int(episodes, "episodes", 1)
        init_ = _check_real(init, "init")
        if not np.isfinite(init_):
            raise ValueError(f"init must be finite, got {init!r}")
        if behaviour not in BEHAVIOURS:
            raise ValueError(f"behaviour must be one of {', '.join(BEHAVIOURS)}, "
                             f"got {behaviour!r}")
        every = max(1, episodes_ // 100) if record_every is None else \
            _check_int(record_every, "record_every", 1)
        return cls(check_gamma(gamma), alpha_, exploration_, episodes_,
                   _check_int(max_steps, "max_steps", 1), _check_int(seed, "seed", 0),
                   _check_int(batch, "batch", 1), init_, str(behaviour), every)


def _check_reference(reference: object, abst: Abstraction, gamma: float) -> None:
    """A reference must be a Solution of the same abstraction and discount."""
    if reference is None:
        return
    if not isinstance(reference, Solution):
        raise TypeError(f"reference must be a certq Solution, got {type(reference).__name__}")
    ref = reference.abstraction
    if ref is not abst and (ref.method != abst.method or ref.digest != abst.digest):
        raise ValueError(f"reference was solved on another abstraction ({ref!r}) than the one "
                         f"learned ({abst!r})")
    if reference.gamma != gamma:
        raise ValueError(f"reference was solved with gamma={reference.gamma}, learning uses "
                         f"gamma={gamma}")


def _max_abs(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b|; equal entries (infinities included) count as 0."""
    with np.errstate(invalid="ignore"):
        d = np.where(a == b, 0.0, np.abs(a - b))
    return float(np.max(d)) if d.size else 0.0


def _max_gap(q_low: np.ndarray, q_high: np.ndarray, live: np.ndarray) -> float:
    """max q_high - q_low over the given flat pairs; equal entries count as 0."""
    lo, hi = q_low.reshape(-1)[live], q_high.reshape(-1)[live]
    with np.errstate(invalid="ignore"):
        d = np.where(lo == hi, 0.0, hi - lo)
    return float(np.max(d)) if d.size else 0.0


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


def _learn(abst: Abstraction, settings: _Settings, reference: Solution | None,
           progress: Progress | None, *, two_tables: bool) -> Solution:
    """The batched episode loop shared by both algorithms (one table when not ``two_tables``)."""
    gamma, alpha, exploration = settings.gamma, settings.alpha, settings.exploration
    episodes, max_steps, batch = settings.episodes, settings.max_steps, settings.batch
    record_every = settings.record_every
    starts = np.flatnonzero(~abst.terminal)
    if starts.size == 0:
        raise ValueError("every cell of the abstraction is terminal: there is nothing to learn")
    backup = Backup(abst, gamma)
    q_low, q_high = backup.initial(settings.init)
    by_high = two_tables and settings.behaviour == "high"
    pseudo_values = backup.values(q_low[:0], q_high[:0])[0]  # the OUTSIDE and GOAL values
    low = _Table(q_low, greedy=not by_high, pseudo=pseudo_values)
    high = _Table(q_high, greedy=by_high, pseudo=pseudo_values) if two_tables else low
    greedy = (high if by_high else low).argmax
    n_in, n_cells = abst.n_inputs, abst.n_cells
    indptr, indices = abst.indptr, abst.indices
    counts = np.diff(indptr)
    live = np.flatnonzero(counts > 0)
    # Pseudo-successors are stored after the cells of a pair: its first n_real entries are cells.
    pseudo = np.concatenate([[0], np.cumsum(indices >= n_cells)])
    n_real = counts - (pseudo[indptr[1:]] - pseudo[indptr[:-1]])
    last_entry = max(indices.size - 1, 0)
    terminal = abst.terminal
    mark = np.empty(abst.n_pairs, np.int64)
    rng = np.random.default_rng(settings.seed)

    history: dict[str, list] = {"episodes": [], "updates": []}
    if two_tables:
        history["gap"] = []
    if reference is not None:
        history["error_low"], history["error_high"] = [], []

    def record(done: int, updates: int) -> None:
        history["episodes"].append(done)
        history["updates"].append(updates)
        if two_tables:
            history["gap"].append(_max_gap(low.q, high.q, live))
        if reference is not None:
            history["error_low"].append(_max_abs(low.q, reference.q_low))
            history["error_high"].append(_max_abs(high.q, reference.q_high))

    cells = np.empty(0, np.int64)
    steps = np.empty(0, np.int64)
    started = done = updates = 0
    next_record = record_every
    record(0, 0)
    while True:
        fresh = min(batch - cells.size, episodes - started)
        if fresh > 0:
            cells = np.concatenate([cells, starts[rng.integers(0, starts.size, fresh)]])
            steps = np.concatenate([steps, np.zeros(fresh, np.int64)])
            started += fresh
        n = cells.size
        if n == 0:
            break
        draw = rng.random((3, n))
        random_input = np.minimum((draw[1] * n_in).astype(np.int64), n_in - 1)
        pairs = cells * n_in + np.where(draw[0] < exploration, random_input, greedy[cells])
        order = np.arange(n)
        mark[pairs] = order
        first = mark[pairs] == order  # one occurrence of each pair
        unique, touched = pairs[first], cells[first]
        t_low, t_high = backup.targets(unique, low.extended, high.extended)
        low.set(unique, touched, _relax_low(low.flat[unique], t_low, alpha))
        if two_tables:
            high.set(unique, touched, _relax_high(high.flat[unique], t_high, alpha))
        updates += unique.size
        k = n_real[pairs]
        pick = np.minimum((draw[2] * k).astype(np.int64), np.maximum(k - 1, 0))
        nxt = indices[np.minimum(indptr[pairs] + pick, last_entry)].astype(np.int64)
        steps += 1
        alive = k > 0
        alive[alive] = ~terminal[nxt[alive]]
        alive &= steps < max_steps
        done += n - int(alive.sum())
        cells, steps = nxt[alive], steps[alive]
        if done >= next_record:
            record(done, updates)
            next_record = (done // record_every + 1) * record_every
            if progress is not None:
                progress(done, episodes)
    if history["episodes"][-1] != done:
        record(done, updates)
        if progress is not None:
            progress(done, episodes)
    res_low, res_high = backup.residuals(low.q, high.q)
    return Solution(abstraction=abst, gamma=gamma, q_low=low.q,
                    q_high=high.q if two_tables else low.q.copy(),
                    solver="q-learning" if two_tables else "uniform", iterations=updates,
                    residual_low=res_low, residual_high=res_high, init=settings.init,
                    history={key: np.asarray(v) for key, v in history.items()})
