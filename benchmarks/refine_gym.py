"""Gymnasium's MountainCar-v0 under a refined partition and under the uniform 2000 x 2000 grid,
side by side in one process: CPU time of the build and the solve (the refinement's rounds),
leaves, the certified worst case from every start of [-0.6, -0.4] x {0}, and 1000 seeded
episodes of gymnasium (the float64 state) per controller.

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/refine_gym.py [--base B] [--leaves N]
        [--write]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from doc_section import DOCS, replace_section  # noqa: E402

import certq  # noqa: E402
from certq.solvers import policy_steps  # noqa: E402
from certq.ui.gym import GymPolicy, run_episodes  # noqa: E402

VALUES = [[-1.0], [0.0], [1.0]]
START = ([-0.6, 0.0], [-0.4, 0.0])
UNIFORM = (2000, 2000)
TARGETS = {"leaves": 1_000_000, "worst": 108, "mean": 99.7}


def episodes(controller, count: int = 1000) -> tuple[float, float, int]:
    """Success share, mean and longest length of ``count`` seeded episodes (200 steps), the
    controller reading gymnasium's float64 state."""
    stats = run_episodes(GymPolicy(controller), episodes=count)
    done = stats.lengths[stats.success]
    return stats.success_rate, float(done.mean()), int(done.max())


def worst_from_start(abst: certq.Abstraction, sol: certq.Solution) -> float:
    """The certified worst case of the "low" controller from every start state."""
    steps = policy_steps(abst, sol.controller("low").policy)
    steps = steps[abst.grid.cells_holding(np.array(START[0]), np.array(START[1]))]
    return float("inf") if np.any(steps < 0) else float(steps.max())


def run(label: str, build) -> dict:
    """Build and solve with ``build() -> (abst, sol, extra)``, timed, then the episodes."""
    c0 = time.process_time()
    abst, sol, extra = build()
    cpu = time.process_time() - c0
    row = {"label": label, "cells": abst.n_cells, "transitions": abst.n_transitions,
           "cpu": cpu, "worst": worst_from_start(abst, sol), **extra}
    for kind in ("low", "certified"):
        row[kind] = episodes(sol.controller(kind))
    print(row, flush=True)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", type=int, default=100)
    ap.add_argument("--leaves", type=int, default=TARGETS["leaves"])
    ap.add_argument("--write", action="store_true", help="write docs/results-gym.md's section")
    args = ap.parse_args()
    model = certq.load_model("mountain_car_gym")

    def refined():
        out = certq.refine(model, [args.base] * 2, leaves=args.leaves, start=START,
                           input_values=VALUES,
                           progress=lambda done, total, note: print(note, flush=True))
        return out.abstraction, out.solution, {"rounds": len(out.rounds)}

    def uniform():
        abst = certq.abstract(model, cells=list(UNIFORM), input_values=VALUES)
        return abst, certq.solve(abst, 0.99), {}

    rows = [run(f"refined from {args.base} x {args.base}", refined)]
    rows.append(run(f"uniform {UNIFORM[0]} x {UNIFORM[1]}", uniform))
    text = section(rows, args)
    print(text)
    if args.write:
        replace_section("refine_gym", text, DOCS / "results-gym.md")


def section(rows: list[dict], args: argparse.Namespace) -> str:
    """The table and the targets, met or not."""
    lines = ["## Adaptive partition against the uniform 2000 x 2000 grid", "",
             f"`OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/refine_gym.py --base {args.base} "
             f"--leaves {args.leaves} --write`, one process, one thread: `certq.refine` from a "
             f"{args.base} x {args.base} grid up to {args.leaves:,} leaves, refining the closed "
             f"loop's paths from [-0.6, -0.4] x {{0}}, and the uniform grid, each built and "
             f"solved (CPU seconds, `time.process_time`), then 1000 seeded episodes of "
             f"gymnasium per controller.", "",
             "| abstraction | cells or leaves | transitions | CPU s | certified worst case, "
             "every start | controller | reached | mean steps | max steps |",
             "|---|---:|---:|---:|---:|---|---:|---:|---:|"]
    for r in rows:
        for kind in ("low", "certified"):
            ok, mean, longest = r[kind]
            lines.append(f"| {r['label']} | {r['cells']:,} | {r['transitions']:,} | "
                         f"{r['cpu']:.1f} | {r['worst']:g} | {kind} | {ok:.1%} | {mean:.1f} | "
                         f"{longest} |")
    mine, grid = rows
    best = min(mine["low"][1], mine["certified"][1])
    checks = [("at most 1,000,000 leaves", mine["cells"] <= TARGETS["leaves"]),
              ("every episode reaches the goal",
               mine["low"][0] == 1.0 and mine["certified"][0] == 1.0),
              (f"mean at most {TARGETS['mean']} steps (best controller {best:.1f})",
               best <= TARGETS["mean"]),
              (f"certified worst case at most {TARGETS['worst']} ({mine['worst']:g})",
               mine["worst"] <= TARGETS["worst"]),
              (f"less CPU than the uniform grid ({mine['cpu']:.1f} s against "
               f"{grid['cpu']:.1f} s)", mine["cpu"] < grid["cpu"])]
    lines += ["", "Targets:", ""] + [f"* {what}: **{'met' if ok else 'not met'}**"
                                     for what, ok in checks]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
