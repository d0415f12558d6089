"""PROTOTYPE (branch adaptive-partition, not on main): how far refinement from the start region
takes gymnasium's MountainCar-v0, against the uniform grids.

The abstraction over the leaves is ``certq.abstraction.leaves.abstract_leaves`` (sound: the
grid's enclosures, "jacobian" by default, with their float margins). Each round rebuilds
everything, solves the games, picks leaves by --rule (the closed loop's tube from the start
region, the worst-case critical paths, every leaf, the reachable ones, those with a gap), adds
with --balance the successor leaves that would stay coarser than a split leaf, and splits
them, velocity first (twice as often as position).

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/refine_prototype.py --base 500 \
        --budget 2000000 --rule tube --balance 8
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import certq
from certq.abstraction import Abstraction, concat_ranges
from certq.abstraction.grid import Grid, InputSet
from certq.abstraction.leaves import abstract_leaves
from certq.abstraction.partition import Partition

U = np.array([[-1.0], [0.0], [1.0]])
SLACK = 0
"""Levels a successor leaf may lag behind the leaf whose pair lists it, under --balance (0:
as fine along every axis; 1, the 2:1 rule, measured worse)."""


def tube(abst: Abstraction, policy: np.ndarray | None, start: np.ndarray) -> np.ndarray:
    """Leaves the closed loop may visit from start (policy None: under every input)."""
    seen = np.zeros(abst.n_cells, bool)
    seen[start] = True
    front = start
    k = abst.n_inputs
    while front.size:
        p = front * k + policy[front] if policy is not None else \
            (front[:, None] * k + np.arange(k)).reshape(-1)
        lo = abst.indptr[p].astype(np.int64)
        succ = abst.indices[concat_ranges(lo, abst.indptr[p + 1].astype(np.int64) - lo)]
        succ = succ[succ < abst.n_cells]
        front = np.unique(succ[~seen[succ]])
        seen[front] = True
    return np.flatnonzero(seen)


def critical(abst: Abstraction, steps: np.ndarray, policy: np.ndarray, start: np.ndarray,
             halo: int) -> np.ndarray:
    """Leaves on the worst-case paths from the start leaves that take the most steps: from a
    leaf of t steps under the "low" input, its successors of t - 1 steps (ties included); with
    ``halo``, the leaves within that many policy steps of them too."""
    worst = steps[start].max()
    seen = np.zeros(abst.n_cells, bool)
    front = start[steps[start] == worst]
    seen[front] = True
    k = abst.n_inputs
    while front.size:
        p = front * k + policy[front]
        lo = abst.indptr[p].astype(np.int64)
        n = abst.indptr[p + 1].astype(np.int64) - lo
        succ = abst.indices[concat_ranges(lo, n)]
        owner = np.repeat(front, n)
        keep = (succ < abst.n_cells)
        succ, owner = succ[keep], owner[keep]
        succ = succ[steps[succ] == steps[owner] - 1]
        front = np.unique(succ[~seen[succ]])
        seen[front] = True
    out = np.flatnonzero(seen)
    for _ in range(halo):
        p = (out[:, None] * k + np.arange(k)).reshape(-1)
        lo = abst.indptr[p].astype(np.int64)
        succ = abst.indices[concat_ranges(lo, abst.indptr[p + 1].astype(np.int64) - lo)]
        out = np.union1d(out, succ[succ < abst.n_cells])
    return out


def balanced(abst: Abstraction, part: Partition, visit: np.ndarray, axes: np.ndarray,
             passes: int) -> tuple[np.ndarray, np.ndarray]:
    """The leaves to split, with the successor leaves (any input) that would stay more than one
    level coarser, along some axis, than a leaf whose pair lists them: split along that axis."""
    level = part.levels[part.leaf_nodes].astype(np.int64)
    after = level.copy()
    after[visit, axes] += 1
    chosen = dict(zip(visit.tolist(), axes.tolist()))
    k = abst.n_inputs
    front = visit
    for _ in range(passes):
        p = (front[:, None] * k + np.arange(k)).reshape(-1)
        lo = abst.indptr[p].astype(np.int64)
        n = abst.indptr[p + 1].astype(np.int64) - lo
        succ = abst.indices[concat_ranges(lo, n)]
        owner = np.repeat(np.repeat(front, k), n)
        keep = (succ < abst.n_cells)
        succ, owner = succ[keep], owner[keep]
        keep = ~abst.goal_inside[succ]
        succ, owner = succ[keep], owner[keep]
        deficit = after[owner] - SLACK - after[succ]  # > 0: succ too coarse along that axis
        axis = np.argmax(deficit, axis=1)
        bad = deficit[np.arange(succ.size), axis] > 0
        new = {}
        for leaf, ax in zip(succ[bad].tolist(), axis[bad].tolist()):
            if leaf not in chosen and leaf not in new:
                new[leaf] = ax
        if not new:
            break
        leaves = np.array(list(new), np.int64)
        after[leaves, np.array(list(new.values()))] += 1
        chosen.update(new)
        front = leaves
    leaves = np.array(list(chosen), np.int64)
    return leaves, np.array([chosen[i] for i in leaves.tolist()], np.int64)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--base", type=int, default=250)
    ap.add_argument("--budget", type=int, default=1_000_000)
    ap.add_argument("--enclosure", default="jacobian")
    ap.add_argument("--axis", default="velocity", choices=["velocity", "alternate", "position"],
                    help="which axis a leaf is split along: velocity twice as often, each in "
                    "turn, or position twice as often")
    ap.add_argument("--rule", default="tube", choices=["tube", "all", "reach-all", "gap",
                                                       "gap-tube", "critical"])
    ap.add_argument("--balance", type=int, default=0, help="passes of 2:1 balance along the "
                    "flow: a successor leaf coarser by more than one level than the leaf whose "
                    "pair lists it is split too")
    ap.add_argument("--halo", type=int, default=0, help="critical: also the successors of the "
                    "critical leaves' pairs, this many steps")
    args = ap.parse_args()
    model = certq.load_model("mountain_car_gym")
    inputs = InputSet(*model.input_bounds, values=U)
    part = Partition.uniform(Grid(*model.state_bounds, [args.base, args.base]))
    starts = np.stack([np.linspace(-0.6, -0.4, 4001), np.zeros(4001)], 1)
    t0 = time.process_time()
    while True:
        c0 = time.process_time()
        abst = abstract_leaves(model, part, inputs, args.enclosure)
        sol = certq.solve(abst, 0.99)
        steps = sol.history["steps_low"]
        start = np.unique(part.cell_of(starts))
        worst = steps[start].max() if np.all(steps[start] >= 0) else -1
        policy = np.argmax(sol.q_low, axis=1)
        high = sol.history["steps_high"]
        if args.rule == "tube":
            visit = tube(abst, policy, start)
        elif args.rule == "all":
            visit = np.arange(part.size)
        elif args.rule == "critical":
            visit = critical(abst, steps, policy, start, args.halo)
        elif args.rule == "reach-all":
            visit = tube(abst, None, start)
        else:
            region = tube(abst, policy if args.rule == "gap-tube" else None, start)
            gap = np.where(steps < 0, np.iinfo(np.int64).max, steps) - high
            visit = region[gap[region] > 1]
        visit = visit[~abst.goal_inside[visit]]
        print(f"leaves {part.size:9,}  transitions {abst.n_transitions:11,}  worst from start "
              f"{worst:4d}  tube {visit.size:9,}  round {time.process_time() - c0:6.1f} s  "
              f"total {time.process_time() - t0:6.1f} s", flush=True)
        nodes = part.leaf_nodes[visit]
        lv = part.levels[nodes].astype(int)
        if args.axis == "velocity":
            axes = np.where(lv[:, 1] <= lv[:, 0] + 1, 1, 0)
        elif args.axis == "position":
            axes = np.where(lv[:, 0] <= lv[:, 1] + 1, 0, 1)
        else:
            axes = np.where(lv[:, 1] <= lv[:, 0], 1, 0)
        visit, axes = balanced(abst, part, visit, axes, args.balance)
        if part.size + visit.size > args.budget:
            break
        part = part.split(visit, axes)


if __name__ == "__main__":
    main()
