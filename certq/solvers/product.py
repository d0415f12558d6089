"""Co-safe tasks on the product of an abstraction and an automaton: worst- and best-case steps
to acceptance, by backward games on the product, without copying the relation.

A product state is a cell ``s`` and an automaton state ``q`` that has already read the state's
labels. From ``(s, q)`` input ``a`` leads to every ``(s', q')`` with ``s'`` a successor of the
pair ``(s, a)`` and ``q' = delta(q, v)`` for a valuation ``v`` the cell ``s'`` may read
(:class:`certq.abstraction.labels.CellLabels`). A successor beyond the state box (OUTSIDE,
GOAL) and a cell that meets an avoid box end the run unaccepted, as does a cell without
transitions.

* ``steps_low`` (the pessimistic game, nature against us): 0 on the accepting product states
  of cells that meet no avoid box; otherwise ``1 + min_a max`` over the product successors.
  Every state of cell ``s`` with the automaton in ``q`` then reaches acceptance within
  ``steps_low[s, q]`` transitions under :func:`product_policy`, whatever the true successor
  and its labels (they are among those the game ranges over).

:func:`product_game` returns both in a :class:`certq.solution.tasks.TaskSolution`, whose
controller runs the policy with the automaton as its memory.
* ``steps_high`` (the optimistic game, nature with us): ``1 + min_a min`` over them: no
  controller reaches acceptance sooner from any state of the cell, and -1 (never) means no
  controller reaches it at all.

Both are computed by a backward search that reads each entry of the relation, read backwards,
at most once per pair of automaton states: a pair's counter holds its product successors not
yet won, and reaching zero wins the pair. ``certq/native/product_kernel.c`` runs both games
where a C compiler is found; the numpy twin below runs the same rounds and gives the same
arrays.
"""

from __future__ import annotations

import ctypes
import dataclasses
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from certq import native
from certq.abstraction import Abstraction
from certq.abstraction.labels import CellLabels, label_cells, regions_of
from certq.model.automaton import Automaton
from certq.solution.tasks import TaskSolution


def product_game(abst: Abstraction, automaton: Automaton,
                 regions: Mapping[str, object]) -> TaskSolution:
    """Both games on the product (module docstring), for the labels' ``regions``: ``{"A":
    box or [boxes], ...}``, closed boxes, every label of the automaton among them."""
    regions, labels = labelled(abst, regions, automaton.labels)
    return TaskSolution(abst, automaton, regions, labels, *product_steps(abst, automaton, labels))


def labelled(abst: Abstraction, regions: Mapping[str, object],
             names: tuple[str, ...]) -> tuple[dict, CellLabels]:
    """The regions, checked, and what the cells know of them, after refusing a model with a
    goal (before any work)."""
    regions = regions_of(regions, task_abstraction(abst).grid.dim)
    return regions, label_cells(abst.grid, regions, names=names)


def reach_stay(abst: Abstraction, region: object) -> TaskSolution:
    """Reach ``region`` (a box or a list of boxes) and stay in it forever: "eventually always".

    ``W``, the cells the safety game keeps surely inside the region and off the avoid boxes
    forever, is a controlled-invariant subset of it; ``low`` is the worst case of reaching
    ``W`` (0 on it), ``high`` the best case of reaching the cells the optimistic safety game may
    keep in the region. The policy plays in ``W`` the first input whose successors all lie in
    ``W``, elsewhere the reach game's input. The result's automaton has one state, accepting
    and labelled ``"G"``: the task has no end, and the controller never stops.
    """
    regions, labels = labelled(abst, {"G": region}, ("G",))
    return TaskSolution(abst, _staying(labels.names), regions, labels,
                        *reach_stay_steps(abst, labels), objective="reach-stay")


def _staying(names: tuple[str, ...]) -> Automaton:
    """The one-state automaton of an endless task: always accepting, whatever it reads."""
    return Automaton(["staying"], "staying", ["staying"], [("staying", "true", "staying")],
                     labels=list(names))


def reach_stay_steps(abst: Abstraction,
                     labels: CellLabels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``low``, ``high`` (n_cells, 1) and ``policy`` of :func:`reach_stay`, from what the cells
    know of the one label."""
    from certq.solvers.safety import games

    inside, meets = labels.surely[:, 0], labels.maybe[:, 0]
    none = np.zeros(abst.n_cells, bool)
    kept = dataclasses.replace(task_abstraction(abst), avoid_meets=abst.avoid_meets | ~inside,
                               avoid_inside=abst.avoid_inside | ~meets, goal_inside=none,
                               goal_meets=none)
    winning, safe_pairs, _, hopeful, _, _ = games(kept)
    lib = product_kernel(abst)
    parts = Parts.of(abst, _staying(labels.names), labels, lib)._replace(
        start=(winning[:, None], hopeful[:, None]))
    low, high, policy = _games(parts, lib)
    safe = safe_pairs.reshape(abst.n_cells, abst.n_inputs)
    policy[winning, 0] = np.argmax(safe[winning], axis=1)
    return low, high, policy


def product_steps(abst: Abstraction, automaton: Automaton,
                  labels: CellLabels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``low``, ``high`` and ``policy`` of the product (:class:`TaskSolution`), from what the
    cells know of the labels."""
    if tuple(labels.names) != tuple(automaton.labels):
        raise ValueError(f"the cell labels {list(labels.names)} are not the automaton's "
                         f"{list(automaton.labels)}")
    if labels.surely.shape[0] != abst.n_cells:
        raise ValueError(f"the cell labels are of {labels.surely.shape[0]} cells, the "
                         f"abstraction has {abst.n_cells}")
    lib = product_kernel(task_abstraction(abst))
    return _games(Parts.of(abst, automaton, labels, lib), lib)


def _games(parts: Parts, lib: ctypes.CDLL | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both searches and the policy: compiled with ``lib``, by the numpy twins without."""
    if lib is not None:
        low, high = (compiled_search(lib, parts, p) for p in (True, False))
        return low, high, compiled_policy(lib, parts, low)
    low, high = (search(parts, p) for p in (True, False))
    return low, high, product_policy(parts, low)


def task_abstraction(abst: Abstraction) -> Abstraction:
    """``abst``, refused if its model has a goal: a task names its own regions."""
    if abst.model.goal is not None:
        raise ValueError("a task replaces the model's goal: build the model without goal= and "
                         "give the goal as a region")
    return abst


def product_kernel(abst: Abstraction) -> ctypes.CDLL | None:
    """``product_kernel.c``, or None without a compiler or for a relation too wide for it."""
    lib = native.kernel("product_kernel.c")
    return None if lib is None or abst.n_pairs > np.iinfo(np.int32).max else lib


class Parts(NamedTuple):
    """What both games read: the relation read backwards, the automaton's moves at each
    cell, where each game starts and which cells it may never win."""

    n_in: int
    rev_ptr: np.ndarray  # (n_cells + 1,) int64: the pairs with an entry on each cell
    rev_pairs: np.ndarray  # int32
    reads: np.ndarray  # (n_states, n_cells, n_states) uint8: q' in D(q, s')
    pending: np.ndarray  # (n_states, n_pairs) int32: product successors; -1 never wins
    start: tuple[np.ndarray, np.ndarray]  # (n_cells, n_states) bool, pessimistic, optimistic
    barred: tuple[np.ndarray, np.ndarray]  # (n_cells,) bool: avoid_meets, avoid_inside
    indptr: np.ndarray  # the forward relation, for the policy
    indices: np.ndarray

    @classmethod
    def of(cls, abst: Abstraction, automaton: Automaton, labels: CellLabels,
           lib: ctypes.CDLL | None = None) -> Parts:
        """The parts of a product; the relation's are counted by ``product_kernel.c`` with
        ``lib``, by numpy without (the same arrays)."""
        n, n_q = abst.n_cells, len(automaton.states)
        ptr, values = labels.valuations()
        cell = np.repeat(np.arange(n), np.diff(ptr))
        reads = np.zeros((n_q, n, n_q), np.uint8)
        for q in range(n_q):
            reads[q, cell, automaton.delta[q, values]] = 1
        indptr = np.ascontiguousarray(abst.indptr, np.int64)
        indices = np.ascontiguousarray(abst.indices, np.int32)
        rev_ptr, rev_pairs, pending = _compiled_counts(lib, n, indptr, indices, reads) \
            if lib is not None else _counts(n, indptr, indices, reads)
        start = tuple(automaton.accepting[None, :] & ~barred[:, None]
                      for barred in (abst.avoid_meets, abst.avoid_inside))
        return cls(abst.n_inputs, rev_ptr, rev_pairs, reads, pending, start,
                   (abst.avoid_meets, abst.avoid_inside), indptr, indices)


def _counts(n: int, indptr: np.ndarray, indices: np.ndarray,
            reads: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rev_ptr, rev_pairs and pending by numpy: the twin of ``product_prepare``."""
    n_q, n_pairs = reads.shape[0], indptr.size - 1
    inside = indices < n
    pair_of = np.repeat(np.arange(n_pairs), np.diff(indptr))
    rev_pairs = pair_of[inside][np.argsort(indices[inside], kind="stable")]
    rev_ptr = np.concatenate([[0], np.cumsum(np.bincount(indices[inside], minlength=n))])
    width = reads.sum(axis=2, dtype=np.int64)  # (n_q, n): |D(q, s')|
    entries = np.where(inside, indices, 0)
    pending = np.stack([row_sums(np.where(inside, width[q][entries], 0), indptr)
                        for q in range(n_q)])
    leaves = np.zeros(n_pairs, bool)
    leaves[pair_of[~inside]] = True
    pending[:, leaves | (np.diff(indptr) == 0)] = -1
    return rev_ptr.astype(np.int64), rev_pairs.astype(np.int32), pending.astype(np.int32)


def _compiled_counts(lib: ctypes.CDLL, n: int, indptr: np.ndarray, indices: np.ndarray,
                     reads: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rev_ptr, rev_pairs and pending by ``product_prepare``."""
    n_q, n_pairs = reads.shape[0], indptr.size - 1
    rev_ptr = np.empty(n + 1, np.int64)
    rev_pairs = np.empty(int(np.count_nonzero(indices < n)), np.int32)
    pending = np.empty((n_q, n_pairs), np.int32)
    width = np.empty(n_q * n, np.int64)
    reads = np.ascontiguousarray(reads)
    lib.product_prepare(ctypes.c_int64(n), ctypes.c_int64(n_q), ctypes.c_int64(n_pairs),
                        indptr.ctypes, indices.ctypes, reads.ctypes, rev_ptr.ctypes,
                        rev_pairs.ctypes, pending.ctypes, width.ctypes)
    return rev_ptr, rev_pairs, pending


def search(parts: Parts, pessimistic: bool) -> np.ndarray:
    """Steps (n_cells, n_states) of one game, -1 for never, round by round: the numpy twin
    of ``product_kernel.c``."""
    n_q = parts.reads.shape[0]
    start, barred = parts.start[not pessimistic], parts.barred[not pessimistic]
    steps = np.where(start, 0, -1).astype(np.int64)
    pending = parts.pending.astype(np.int64)
    frontier = np.argwhere(start)  # (k, 2): cell, automaton state
    level = 0
    while frontier.size:
        q, pairs = _predecessors(parts, frontier)
        if pessimistic:  # a pair wins when its last product successor is won
            live = pending[q, pairs] > 0
            q, pairs = q[live], pairs[live]
            np.subtract.at(pending, (q, pairs), 1)
            done = pending[q, pairs] == 0
            q, pairs = q[done], pairs[done]
        cells = pairs // parts.n_in
        fresh = (steps[cells, q] < 0) & ~barred[cells]
        found = np.unique(cells[fresh] * n_q + q[fresh])
        level += 1
        steps[found // n_q, found % n_q] = level
        frontier = np.stack([found // n_q, found % n_q], axis=1)
    return steps


def _predecessors(parts: Parts, frontier: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (automaton state, pair) of every product pair with a product successor in
    ``frontier`` (k, 2), once per (product successor, pair): two arrays alike."""
    s_next, q_next = frontier[:, 0], frontier[:, 1]
    q_prev, which = np.nonzero(parts.reads[:, s_next, q_next])  # (q, frontier entry)
    cells = s_next[which]
    count = parts.rev_ptr[cells + 1] - parts.rev_ptr[cells]
    offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    return np.repeat(q_prev, count), parts.rev_pairs[np.repeat(parts.rev_ptr[cells], count)
                                                     + offset].astype(np.int64)


def row_sums(values: np.ndarray, indptr: np.ndarray) -> np.ndarray:
    """The sum of each CSR row of ``values`` (rows may be empty)."""
    total = np.concatenate([[0], np.cumsum(values, dtype=np.int64)])
    return total[indptr[1:]] - total[indptr[:-1]]


def compiled_search(lib: ctypes.CDLL, parts: Parts, pessimistic: bool) -> np.ndarray:
    """One game by ``product_kernel.c``: the same steps as :func:`search`."""
    n_q, n = parts.reads.shape[:2]
    start, barred = parts.start[not pessimistic], parts.barred[not pessimistic]
    steps = np.ascontiguousarray(np.where(start, 0, -1), np.int64)
    pending = np.array(parts.pending, np.int32, order="C")
    reads = np.ascontiguousarray(parts.reads)
    barred = np.ascontiguousarray(barred, np.uint8)
    rev_ptr = np.ascontiguousarray(parts.rev_ptr, np.int64)
    rev_pairs = np.ascontiguousarray(parts.rev_pairs, np.int32)
    frontier = np.empty(2 * n * n_q, np.int64)
    lib.product_search(ctypes.c_int64(n), ctypes.c_int64(parts.n_in), ctypes.c_int64(n_q),
                       ctypes.c_int64(pending.shape[1]), rev_ptr.ctypes, rev_pairs.ctypes,
                       reads.ctypes, barred.ctypes, ctypes.c_int64(pessimistic),
                       pending.ctypes, steps.ctypes, frontier.ctypes)
    return steps


def compiled_policy(lib: ctypes.CDLL, parts: Parts, steps: np.ndarray) -> np.ndarray:
    """:func:`product_policy` by ``product_kernel.c``."""
    n, n_q = steps.shape
    policy = np.empty((n, n_q), np.int64)
    steps = np.ascontiguousarray(steps, np.int64)
    lib.product_policy(ctypes.c_int64(n), ctypes.c_int64(parts.n_in), ctypes.c_int64(n_q),
                       parts.indptr.ctypes, parts.indices.ctypes,
                       np.ascontiguousarray(parts.reads).ctypes, steps.ctypes, policy.ctypes)
    return policy


def product_policy(parts: Parts, steps: np.ndarray) -> np.ndarray:
    """The input the pessimistic game plays at each (cell, automaton state) it wins in one
    step or more (-1 elsewhere): the first input all of whose product successors are won in
    fewer steps (one exists: the pair that won the state)."""
    n, n_q = steps.shape
    big = np.iinfo(np.int64).max
    worth = np.where(steps < 0, big, steps)
    inside = parts.indices < n
    entries = np.where(inside, parts.indices, 0)
    rows = np.diff(parts.indptr) > 0
    policy = np.full((n, n_q), -1, np.int64)
    for q in range(n_q):
        worst_next = np.where(parts.reads[q] == 1, worth, -1).max(axis=1)  # (n,)
        entry_worst = np.where(inside, worst_next[entries], big)
        pair_worst = np.full(rows.size, big)
        pair_worst[rows] = np.maximum.reduceat(entry_worst, parts.indptr[:-1][rows])
        ok = pair_worst.reshape(n, parts.n_in) < worth[:, q, None]
        won = (steps[:, q] > 0) & ok.any(axis=1)
        policy[won, q] = np.argmax(ok[won], axis=1)
    return policy
