"""Which leaves a refinement round splits, and along which axis.

The rule, in order:

1. **Where it matters.** With a start region: the leaves the closed loop of the "low"
   controller may visit from it in the abstraction (its tube: the start leaves and, step by
   step, every successor of their chosen pair), since the worst case from ``start`` is the
   longest path through them. Without one: the boundary of the winning set, the live leaves
   not won that have a pair with a won successor (or the goal beyond the box) or that lie
   partly in the goal, since those are the leaves a finer abstraction may win.
2. **Largest gap first.** Those leaves are ranked by ``q_high - q_low`` at the controller's
   input, largest first (ties by id), and as many are taken as the leaf budget allows.
3. **Along the coarsest axis.** A leaf is split along the axis it has been split least often
   along (ties: the first such axis).
4. **Flow balance, along a tube.** A successor leaf (of any pair of a split leaf) that would
   stay coarser than that leaf along some axis is split too, along that axis, for a few
   passes. Without it a fine leaf whose successor box reaches a coarse neighbour inherits that
   neighbour's worst case: on the mountain car, refining the tube alone did worse than
   uniform grids, and with the balance better (docs/abstraction.md, "Adaptive partitions").
   At the winning set's boundary the successors that matter are won already, coarse or not:
   there the balance only spends leaves (the cart-pole certified 1.9 times the uniform grid's
   share with it, 5.5 times without), so it is left out.

Every step is an array operation over the leaves or the transitions.
"""

from __future__ import annotations

import numpy as np

from certq.abstraction import Abstraction, Partition, concat_ranges, pair_ids

BALANCE_PASSES = 8
"""Passes of the flow balance: each adds the successors that would stay coarser than a leaf
split in the pass before."""


def entries(abst: Abstraction, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(owner, successor id) for every stored successor of ``pairs``, OUTSIDE and GOAL
    (``n_cells`` and ``n_cells + 1``) included: owner indexes ``pairs``."""
    lo = abst.indptr[pairs].astype(np.int64)
    n = abst.indptr[pairs + 1].astype(np.int64) - lo
    return np.repeat(np.arange(pairs.size), n), \
        abst.indices[concat_ranges(lo, n)].astype(np.int64)


def successors_of(abst: Abstraction, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`entries` without the pseudo-successors OUTSIDE and GOAL."""
    owner, succ = entries(abst, pairs)
    real = succ < abst.n_cells
    return owner[real], succ[real]


def tube(abst: Abstraction, policy: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The leaves the closed loop under ``policy`` may visit from the leaves ``start`` in the
    abstraction (breadth first, one array step per depth), sorted."""
    seen = np.zeros(abst.n_cells, bool)
    seen[start] = True
    front = np.unique(start)
    while front.size:
        _, succ = successors_of(abst, front * abst.n_inputs + policy[front])
        front = np.unique(succ[~seen[succ]])
        seen[front] = True
    return np.flatnonzero(seen)


def boundary(abst: Abstraction, winning: np.ndarray) -> np.ndarray:
    """The live leaves not won with some pair whose successors hold a won leaf or GOAL, and
    the live leaves partly in the goal (the goal's own boundary, where a finer partition makes
    leaves inside it)."""
    losing = np.flatnonzero(~winning & ~abst.terminal)
    owner, succ = entries(abst, pair_ids(losing, abst.n_inputs))
    good = np.append(winning, [False, True])[succ]  # OUTSIDE never, GOAL always
    owner //= abst.n_inputs
    partly = np.flatnonzero(abst.goal_meets & ~abst.terminal & ~winning)
    return np.union1d(losing[owner[good]], partly)


def split_axes(partition: Partition, leaves: np.ndarray) -> np.ndarray:
    """The axis each leaf is split along: the one it has been split least often along."""
    return np.argmin(partition.levels[partition.leaf_nodes[leaves]], axis=1)


def balanced(abst: Abstraction, leaves: np.ndarray, axes: np.ndarray,
             passes: int = BALANCE_PASSES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``leaves`` (split along ``axes``) with the successor leaves that would stay coarser
    than a split leaf whose pair lists them, each split along its largest lag, pass after
    pass; a leaf is split once a round. Also returns each leaf's origin: the position in
    ``leaves`` of the first of them whose balance added it (its own for those)."""
    part = abst.grid
    after = part.levels[part.leaf_nodes].astype(np.int64)
    after[leaves, axes] += 1
    origin = np.full(abst.n_cells, -1, np.int64)
    origin[leaves] = np.arange(leaves.size)
    out_leaves, out_axes, front = [leaves], [axes], leaves
    k = abst.n_inputs
    for _ in range(passes):
        owner, succ = successors_of(abst, pair_ids(front, k))
        owner = front[owner // k]
        keep = (origin[succ] < 0) & ~abst.terminal[succ]
        owner, succ = owner[keep], succ[keep]
        lag = after[owner] - after[succ]
        axis = np.argmax(lag, axis=1)
        behind = lag[np.arange(succ.size), axis] > 0
        owner, succ, axis = owner[behind], succ[behind], axis[behind]
        order = np.lexsort((origin[owner], succ))  # per successor, its first origin first
        succ, first = np.unique(succ[order], return_index=True)
        axis, came = axis[order][first], origin[owner[order][first]]
        fits = part.can_split(succ, axis)
        succ, axis, came = succ[fits], axis[fits], came[fits]
        if not succ.size:
            break
        after[succ, axis] += 1
        origin[succ] = came
        out_leaves.append(succ)
        out_axes.append(axis)
        front = succ
    out = np.concatenate(out_leaves)
    return out, np.concatenate(out_axes), origin[out]


def pick(abst: Abstraction, candidates: np.ndarray, gap: np.ndarray, room: int,
         balance: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The leaves to split this round and their axes: the candidates of largest gap first,
    with ``balance`` balanced along the flow, at most ``room`` (each split adds one leaf).
    Where the balance of all of them overflows the room, the first candidates are kept with
    their balance, as many as fit; where even the first one's overflows it, its balance is cut
    to the room, the passes nearest the candidate kept."""
    candidates = candidates[np.argsort(-gap[candidates], kind="stable")]
    candidates = candidates[abst.grid.can_split(candidates, split_axes(abst.grid, candidates))]
    chosen = candidates[:max(0, min(candidates.size, room))]
    if not chosen.size:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    leaves, axes, origin = balanced(abst, chosen, split_axes(abst.grid, chosen),
                                    BALANCE_PASSES if balance else 0)
    if leaves.size > room:
        cut = np.sort(origin)[room]  # the candidates before it fit with their balance
        keep = origin < cut
        leaves, axes = (leaves[keep], axes[keep]) if keep.any() else (leaves[:room],
                                                                     axes[:room])
    return leaves, axes
