"""Recurrence: visit an automaton's accepting states infinitely often (a Buechi game on the
product), for tasks such as "patrol A and B, never touching C".

On the product of :mod:`certq.solvers.product`, the pessimistic game's winning states are the
greatest fixed point ``W = nu Z. Attr(T(Z))``, where ``T(Z)`` is the accepting product states
(of cells that meet no avoid box) with an input all of whose product successors lie in ``Z``,
and ``Attr`` the backward search of the product games (the states that reach ``T`` whatever
nature does). Each round is one linear-time search; ``Z`` only shrinks, so the rounds stop.
From ``W`` the policy reaches ``T(W)`` within ``low`` transitions, plays there an input that
stays in ``W``, and so meets an accepting state again within ``1 + max(low)`` transitions,
forever. The optimistic game, with "some input and some successor" in place of "some input
and every successor", gives ``high``: where it is -1, no controller visits the accepting
states infinitely often from any state of the cell (docs/abstraction.md, "Recurrence").
"""

from __future__ import annotations

import ctypes
from collections.abc import Mapping

import numpy as np

from certq.abstraction import Abstraction
from certq.abstraction.labels import CellLabels
from certq.model.automaton import Automaton
from certq.solution.tasks import TaskSolution
from certq.solvers.product import (Parts, compiled_policy, compiled_search, labelled,
                                   product_kernel, product_policy, row_sums, search,
                                   task_abstraction)


def recurrence(abst: Abstraction, automaton: Automaton,
               regions: Mapping[str, object]) -> TaskSolution:
    """The Buechi games of a task (module docstring), for the labels' ``regions``."""
    regions, labels = labelled(abst, regions, automaton.labels)
    return TaskSolution(abst, automaton, regions, labels,
                        *recurrence_steps(abst, automaton, labels), objective="recurrence")


def recurrence_steps(abst: Abstraction, automaton: Automaton,
                     labels: CellLabels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``low`` (transitions to the next accepting visit under the policy, -1 outside ``W``),
    ``high`` (the fewest for any controller, -1 where none visits them infinitely often) and
    ``policy``, (n_cells, n_states) each."""
    lib = product_kernel(task_abstraction(abst))
    parts = Parts.of(abst, automaton, labels, lib)
    low, stay = _nested(parts, lib, pessimistic=True)
    high, _ = _nested(parts, lib, pessimistic=False)
    policy = compiled_policy(lib, parts, low) if lib is not None else product_policy(parts, low)
    again = low == 0
    policy[again] = stay[again]
    return low, high, policy


def _nested(parts: Parts, lib: ctypes.CDLL | None,
            pessimistic: bool) -> tuple[np.ndarray, np.ndarray]:
    """The steps of the final search and, at its targets, the input that stays in ``W``."""
    accepting = parts.start[not pessimistic]
    alive = np.broadcast_to(~parts.barred[not pessimistic][:, None], accepting.shape).copy()
    while True:
        ok, first = controlled_pre(parts, alive, pessimistic)
        targets = accepting & ok
        step = parts._replace(start=(targets, targets))
        steps = compiled_search(lib, step, pessimistic) if lib is not None else \
            search(step, pessimistic)
        won = steps >= 0
        if np.array_equal(won, alive):
            return steps, first
        alive = won


def controlled_pre(parts: Parts, inside: np.ndarray,
                   pessimistic: bool) -> tuple[np.ndarray, np.ndarray]:
    """Which product states (n_cells, n_states) have an input whose product successors all
    (``pessimistic``; none beyond the box) or some (otherwise) lie in ``inside``, and the
    first such input (-1 where none)."""
    n, n_q = inside.shape
    entries_in = parts.indices < n
    entries = np.where(entries_in, parts.indices, 0)
    rows = np.diff(parts.indptr)
    barred = parts.barred[not pessimistic]
    ok = np.zeros((n, n_q), bool)
    first = np.full((n, n_q), -1, np.int64)
    for q in range(n_q):
        reads = parts.reads[q] == 1  # (n, n_q): the automaton states q reaches at each cell
        if pessimistic:
            good = np.all(~reads | inside, axis=1)[entries] & entries_in
            pair = (row_sums(~good, parts.indptr) == 0) & (rows > 0)
        else:
            good = np.any(reads & inside, axis=1)[entries] & entries_in
            pair = row_sums(good, parts.indptr) > 0
        pair = pair.reshape(n, parts.n_in) & ~barred[:, None]
        ok[:, q] = pair.any(axis=1)
        first[ok[:, q], q] = np.argmax(pair[ok[:, q]], axis=1)
    return ok, first
