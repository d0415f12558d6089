"""Q-learning on an abstraction: the paper's Algorithm 3 (two tables) and Algorithm 2 (one).

Algorithm 3 as printed has two typos: the update misses "- Q", and the upper table is
backed up with g_low. certq uses the standard rule with g_high for the upper table::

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

The steps (:mod:`certq.solvers.learning_steps`) run in C (certq/native/learn_kernel.c,
compiled once by :mod:`certq.native`) when a C compiler is available, and in numpy otherwise or
with ``CERTQ_NATIVE=0``. Both draw the same random numbers from the same numpy Generator and
perform the same floating-point operations with the same outward rounding (one ulp, nextafter,
down for q_low and up for q_high), so they return bit-identical tables and histories for a
seed; the C step is three to five times faster (docs/benchmarks.md, docs/learning.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from certq._checks import (Progress, check_choice, check_count, check_gamma, check_instance,
                           check_real, renamed)
from certq.abstraction import METHODS, Abstraction, abstract
from certq.model import Model
from certq.solution import Backup, Solution
from certq.solvers.learning_steps import NativeStep, NumpyStep, Walk, episode_step, kernel
from certq.solvers.names import LEARNERS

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
    check_instance(abst, Abstraction, "abst")
    if not abst.sound:
        raise ValueError(f"the abstraction was built with method={abst.method!r}, Algorithm 2's "
                         f"uniform baseline; learn it with certq.learn_uniform, or build a sound "
                         f"one (enclosure in {', '.join(METHODS)})")
    settings = _Settings.checked(gamma, alpha, exploration, episodes, max_steps, seed, batch,
                                 init, behaviour, record_every)
    _check_reference(reference, abst, settings.gamma)
    return _learn(abst, settings, reference, progress, two_tables=True)


def learn_uniform(model: Model, *, cells: object = None, widths: object = None,
                  inputs: object = None, input_widths: object = None,
                  input_values: object = None, gamma: float, alpha: float = 0.4,
                  exploration: float = 0.4, episodes: int = 2000, max_steps: int = 500,
                  seed: int = 0, batch: int = 256, init: float = 0.0,
                  record_every: int | None = None, progress: Progress | None = None,
                  eta: object = None, mu: object = None) -> Solution:
    """The paper's Algorithm 2 baseline: Q-learning on the uniform discretisation.

    Builds ``abstract(model, ..., enclosure="centre")`` (one successor per pair, the cell of
    f(centre, input centre), the reward at the centres) and learns one table with the corrected
    rule Q <- Q + alpha (g + gamma max_a' Q(s', a') - Q), episodes as in :func:`learn`. It is
    returned as both ``q_low`` and ``q_high`` (equal arrays), ``solver="uniform"``. The model is
    not sound (``Solution.abstraction.sound`` is False): these values bound nothing about the
    true system.

    The table follows the lower operator of the centre model. Both operators agree there except
    at cells that meet the goal or an avoid box only in part, where the lower one takes the
    worse terminal value; ``residual_high`` measures that difference.

    ``cells`` / ``widths`` and ``inputs`` / ``input_widths`` / ``input_values`` are the grids of
    :func:`certq.abstract`; ``eta`` and ``mu`` are the deprecated names of the two widths.
    """
    widths = renamed(widths, eta, "widths", "eta", None)
    input_widths = renamed(input_widths, mu, "input_widths", "mu", None)
    check_instance(model, Model, "model")
    settings = _Settings.checked(gamma, alpha, exploration, episodes, max_steps, seed, batch,
                                 init, "low", record_every)
    abst = abstract(model, cells, widths=widths, inputs=inputs, input_widths=input_widths,
                    input_values=input_values, enclosure="centre")
    return _learn(abst, settings, None, progress, two_tables=False)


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
        alpha_ = check_real(alpha, "alpha")
        if not 0.0 < alpha_ <= 1.0:
            raise ValueError(f"alpha must lie in (0, 1], got {alpha!r}")
        exploration_ = check_real(exploration, "exploration")
        if not 0.0 <= exploration_ <= 1.0:
            raise ValueError(f"exploration must lie in [0, 1], got {exploration!r}")
        episodes_ = check_count(episodes, "episodes", 1)
        init_ = check_real(init, "init", finite=True)
        check_choice(behaviour, "behaviour", BEHAVIOURS)
        every = max(1, episodes_ // 100) if record_every is None else \
            check_count(record_every, "record_every", 1)
        return cls(check_gamma(gamma), alpha_, exploration_, episodes_,
                   check_count(max_steps, "max_steps", 1), check_count(seed, "seed", 0),
                   check_count(batch, "batch", 1), init_, str(behaviour), every)


def _check_reference(reference: object, abst: Abstraction, gamma: float) -> None:
    """A reference must be a Solution of the same abstraction and discount."""
    if reference is None:
        return
    check_instance(reference, Solution, "reference")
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


def kernel_available() -> bool:
    """Whether :func:`learn` runs its steps by the compiled kernel (else by numpy)."""
    return kernel() is not None


def _learn(abst: Abstraction, settings: _Settings, reference: Solution | None,
           progress: Progress | None, *, two_tables: bool) -> Solution:
    """The batched episode loop shared by both algorithms (one table when not ``two_tables``)."""
    starts = np.flatnonzero(~abst.terminal)
    if starts.size == 0:
        raise ValueError("every cell of the abstraction is terminal: there is nothing to learn")
    backup = Backup(abst, settings.gamma)
    q_low, q_high = backup.initial(settings.init)
    by_high = two_tables and settings.behaviour == "high"
    pseudo = backup.values(q_low[:0], q_high[:0])[0]  # the OUTSIDE and GOAL values
    live = np.flatnonzero(np.diff(abst.indptr) > 0)
    walk = Walk(abst, settings.exploration, settings.alpha, settings.max_steps, settings.batch)
    step = episode_step(walk, backup, q_low, q_high, pseudo, two_tables, by_high)
    history = _History(step, live, reference, two_tables)
    updates = _run_episodes(walk, step, starts, settings, history, progress)
    q_low = np.ascontiguousarray(step.q_low)
    q_high = np.ascontiguousarray(step.q_high) if two_tables else q_low.copy()
    res_low, res_high = backup.residuals(q_low, q_high)
    q_learning, uniform = LEARNERS
    return Solution(abstraction=abst, gamma=settings.gamma, q_low=q_low, q_high=q_high,
                    solver=q_learning if two_tables else uniform, iterations=updates,
                    residual_low=res_low, residual_high=res_high, init=settings.init,
                    history=history.arrays())


class _History:
    """What learning records every ``record_every`` episodes: the episodes done, the pair
    updates so far, the gap of the two tables over the live pairs and, with a reference, the
    distance of each table to it."""

    def __init__(self, step: NumpyStep | NativeStep, live: np.ndarray,
                 reference: Solution | None, two_tables: bool) -> None:
        self.step, self.live, self.reference, self.two_tables = step, live, reference, two_tables
        self.columns: dict[str, list] = {"episodes": [], "updates": []}
        if two_tables:
            self.columns["gap"] = []
        if reference is not None:
            self.columns["error_low"], self.columns["error_high"] = [], []

    def record(self, done: int, updates: int) -> None:
        columns, step = self.columns, self.step
        columns["episodes"].append(done)
        columns["updates"].append(updates)
        if self.two_tables:
            columns["gap"].append(_max_gap(step.q_low, step.q_high, self.live))
        if self.reference is not None:
            columns["error_low"].append(_max_abs(step.q_low, self.reference.q_low))
            columns["error_high"].append(_max_abs(step.q_high, self.reference.q_high))

    def arrays(self) -> dict[str, np.ndarray]:
        return {key: np.asarray(v) for key, v in self.columns.items()}


def _run_episodes(walk: Walk, step: NumpyStep | NativeStep, starts: np.ndarray,
                  settings: _Settings, history: _History, progress: Progress | None) -> int:
    """All episodes, from uniformly drawn cells of ``starts``, ``batch`` at a time in the slots
    of ``walk``, each to its end; the history is recorded on the way. Returns the pair
    updates made."""
    episodes, batch, record_every = settings.episodes, settings.batch, settings.record_every
    rng = np.random.default_rng(settings.seed)
    n = started = done = updates = 0
    next_record = record_every
    history.record(0, 0)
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
            history.record(done, updates)
            next_record = (done // record_every + 1) * record_every
            if progress is not None:
                progress(done, episodes)
    if history.columns["episodes"][-1] != done:
        history.record(done, updates)
        if progress is not None:
            progress(done, episodes)
    return updates
