"""Q-learning on an abstraction: the paper's Algorithm 3 (two tables) and Algorithm 2 (one).

Algorithm 3 as printed has two typos (PAPER-NOTES.md): the update misses "- Q", and the upper
table is backed up with g_low. certq uses the standard rule with g_high for the upper table::

    q_low(s, a)  <- q_low(s, a)  + alpha (target_low(s, a)  - q_low(s, a))
    q_high(s, a) <- q_high(s, a) + alpha (target_high(s, a) - q_high(s, a))

where the targets are the Bellman backups of :meth:`certq.solution.bellman.Backup.targets`: every
successor of the pair is observed, the lower table takes the least successor value and g_low,
the upper table the greatest and g_high, and terminal values are mixed in as in value iteration.
The targets are deterministic (no sampling noise), so a constant ``alpha`` converges to the
fixed points of :func:`certq.solve` as long as every pair keeps being visited.

``batch`` episodes advance together as arrays. In one step every target reads the tables as
they were before the step (a Jacobi step over the batch); a pair that several episodes visit in
the same step is updated once, with its one target, so the result does not depend on the order
of the episodes. A slot whose episode ends starts the next episode at once, until ``episodes``
have been started.

The steps run in C (certq/learn_kernel.c, compiled once by :mod:`certq.native`) when a C
compiler is available, and in numpy otherwise or with ``CERTQ_NATIVE=0``. Both draw the same
random numbers from the same numpy Generator and perform the same floating-point operations
with the same outward rounding (one ulp, nextafter, down for q_low and up for q_high), so they
return bit-identical tables and histories for a seed; the C step is three to five times
faster (docs/benchmarks.md, docs/learning.md).
"""

from __future__ import annotations

import ctypes
import numbers
from dataclasses import dataclass
from importlib import resources
from typing import Callable

import numpy as np

from certq import native
from certq.abstraction import METHODS, Abstraction, abstract
from certq.inclusion import down, up
from certq.model import Model
from certq.solution import Solution
from certq.solution.bellman import Backup, check_gamma

Progress = Callable[[int, int], None]
BEHAVIOURS = ("low", "high")
# learn_kernel.c's pair_t: what a target needs of a pair, 32 bytes, two to a cache line.
_PAIR = np.dtype([("lo", np.int32), ("count", np.int32), ("n_real", np.int32), ("mark", np.int32),
                  ("g_low", float), ("g_high", float)])
# The array fields of learn_kernel.c's learn_ctx, in order.
_POINTERS = ("pair", "indices", "terminal", "q", "value", "greedy", "cells", "steps", "draw",
             "pairs", "unique", "new_low", "new_high")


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


class _Walk:
    """What a step of the episodes needs besides the tables: the relation, the parameters and
    the slots of the running episodes (their cells and step counts in the first n slots, and
    the step's uniform draws, 3 per episode, in the first 3 n entries of ``draw``)."""

    def __init__(self, abst: Abstraction, settings: _Settings) -> None:
        self.n_in, self.n_cells = abst.n_inputs, abst.n_cells
        self.exploration, self.alpha = settings.exploration, settings.alpha
        self.max_steps = settings.max_steps
        self.indptr, self.indices, self.terminal = abst.indptr, abst.indices, abst.terminal
        counts = np.diff(self.indptr)
        # Pseudo-successors are stored after the cells of a pair: its first n_real are cells.
        pseudo = np.concatenate([[0], np.cumsum(self.indices >= self.n_cells)])
        self.n_real = counts - (pseudo[self.indptr[1:]] - pseudo[self.indptr[:-1]])
        self.cells = np.empty(settings.batch, np.int64)
        self.steps = np.empty(settings.batch, np.int64)
        self.draw = np.empty(3 * settings.batch)


class _NumpyStep:
    """One Jacobi step of the running episodes with numpy (the reference implementation).

    ``q_low`` and ``q_high`` are the tables being learned (the same array for one table)."""

    def __init__(self, walk: _Walk, backup: Backup, q_low: np.ndarray, q_high: np.ndarray,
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


class _Context(ctypes.Structure):
    """learn_ctx of learn_kernel.c, field for field."""

    _fields_ = ([(name, ctypes.c_int64) for name in ("n_in", "width", "max_steps", "two",
                                                     "by_high")]
                + [(name, ctypes.c_double) for name in ("exploration", "alpha", "gamma")]
                + [(name, ctypes.c_void_p) for name in _POINTERS]
                + [("updates", ctypes.c_int64)])


class _NativeStep:
    """The same step as :class:`_NumpyStep` by the compiled kernel, on its own layout of the
    same data: the relation packed per pair, the rows of both tables of a cell side by side
    (``q_low`` and ``q_high`` are views of them), max_a q(s, a) and the greedy inputs. It
    shares the episode slots."""

    def __init__(self, kernel: ctypes.CDLL, walk: _Walk, backup: Backup, q_low: np.ndarray,
                 q_high: np.ndarray, pseudo: np.ndarray, two_tables: bool,
                 by_high: bool) -> None:
        abst, term, n_in = backup.abstraction, backup.terminal, walk.n_in
        pair = _aligned(abst.n_pairs, _PAIR)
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
        self._context = _Context(n_in, width, walk.max_steps, int(two_tables), int(by_high),
                                 walk.exploration, walk.alpha, backup.gamma,
                                 *(arrays[name].ctypes.data for name in _POINTERS), 0)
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


def _kernel() -> ctypes.CDLL | None:
    """The compiled learning step, or None (no compiler, or CERTQ_NATIVE=0)."""
    source = resources.files("certq.native").joinpath("learn_kernel.c").read_text()
    return native.load(source, "learn")


def kernel_available() -> bool:
    """Whether :func:`learn` runs its steps by the compiled kernel (else by numpy)."""
    return _kernel() is not None


def _learn(abst: Abstraction, settings: _Settings, reference: Solution | None,
           progress: Progress | None, *, two_tables: bool) -> Solution:
    """The batched episode loop shared by both algorithms (one table when not ``two_tables``)."""
    episodes, batch, record_every = settings.episodes, settings.batch, settings.record_every
    starts = np.flatnonzero(~abst.terminal)
    if starts.size == 0:
        raise ValueError("every cell of the abstraction is terminal: there is nothing to learn")
    backup = Backup(abst, settings.gamma)
    q_low, q_high = backup.initial(settings.init)
    by_high = two_tables and settings.behaviour == "high"
    pseudo = backup.values(q_low[:0], q_high[:0])[0]  # the OUTSIDE and GOAL values
    live = np.flatnonzero(np.diff(abst.indptr) > 0)
    walk = _Walk(abst, settings)
    # The kernel holds successor offsets and slot numbers in int32.
    kernel = _kernel() if max(abst.n_transitions, settings.batch) < 2**31 else None
    step = _NumpyStep(walk, backup, q_low, q_high, pseudo, two_tables, by_high) \
        if kernel is None else \
        _NativeStep(kernel, walk, backup, q_low, q_high, pseudo, two_tables, by_high)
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
            history["gap"].append(_max_gap(step.q_low, step.q_high, live))
        if reference is not None:
            history["error_low"].append(_max_abs(step.q_low, reference.q_low))
            history["error_high"].append(_max_abs(step.q_high, reference.q_high))

    n = started = done = updates = 0
    next_record = record_every
    record(0, 0)
    while True:
        fresh = min(batch - n, episodes - started)
        if fresh > 0:
            walk.cells[n:n + fresh] = starts[rng.integers(0, starts.size, fresh)]
            walk.steps[n:n + fresh] = 0
            n += fresh
            started += fresh
        if n == 0:
            break
        rng.random(out=walk.draw[:3 * n])
        alive, updated = step(n)
        updates += updated
        done += n - alive
        n = alive
        if done >= next_record:
            record(done, updates)
            next_record = (done // record_every + 1) * record_every
            if progress is not None:
                progress(done, episodes)
    if history["episodes"][-1] != done:
        record(done, updates)
        if progress is not None:
            progress(done, episodes)
    q_low = np.ascontiguousarray(step.q_low)
    q_high = np.ascontiguousarray(step.q_high) if two_tables else q_low.copy()
    res_low, res_high = backup.residuals(q_low, q_high)
    return Solution(abstraction=abst, gamma=settings.gamma, q_low=q_low, q_high=q_high,
                    solver="q-learning" if two_tables else "uniform", iterations=updates,
                    residual_low=res_low, residual_high=res_high, init=settings.init,
                    history={key: np.asarray(v) for key, v in history.items()})
