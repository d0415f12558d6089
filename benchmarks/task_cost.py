"""What a task as an automaton costs: SCOTS's vehicle visiting two targets in order against the
single-target run, on SCOTS's grid, in one process.

Single target: ``certq.abstract`` of ``scots_vehicle`` (its goal the target) and
``certq.solve`` (the time-to-goal games, both tables). Two targets: the same model with
``goal=False``, abstracted alike, and ``certq.product_game`` with
``Automaton.sequence(["B", "A"])`` (examples/vehicle_two_targets.py's task). Figures are CPU
seconds (``time.process_time``), the least of ``--repeats`` runs, each step timed on its own;
the target is a ratio of at most 3.

Run from the repository root (replaces its section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/task_cost.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

from doc_section import replace_section  # noqa: E402

import certq  # noqa: E402
from certq.models.scots_vehicle import CELLS, INPUT_VALUES, TARGET, planar_box  # noqa: E402

B_BOX = (1.3, 2.1, 5.0, 6.0)
TARGET_RATIO = 3.0


def cpu(step) -> tuple[float, object]:
    t0 = time.process_time()
    out = step()
    return time.process_time() - t0, out


def single() -> tuple[float, float, int]:
    model = certq.load_model("scots_vehicle")
    build, abst = cpu(lambda: certq.abstract(model, cells=CELLS, input_values=INPUT_VALUES))
    solve, sol = cpu(lambda: certq.solve(abst, 0.99))
    return build, solve, int(sol.winning.sum())


def two() -> tuple[float, float, int]:
    model = certq.load_model("scots_vehicle", goal=False)
    build, abst = cpu(lambda: certq.abstract(model, cells=CELLS, input_values=INPUT_VALUES))
    regions = {"A": planar_box(TARGET), "B": planar_box(B_BOX)}
    task = certq.Automaton.sequence(["B", "A"])
    solve, sol = cpu(lambda: certq.product_game(abst, task, regions))
    return build, solve, int(sol.winning.sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-docs", action="store_true")
    args = parser.parse_args()
    single(), two()  # compile every kernel first
    rows = {}
    for name, run in (("one target (reach game)", single), ("B, then A (product game)", two)):
        runs = [run() for _ in range(args.repeats)]
        rows[name] = (min(r[0] for r in runs), min(r[1] for r in runs), runs[0][2])
    base = sum(rows["one target (reach game)"][:2])
    lines = [f"Measured with `OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/task_cost.py` on "
             f"{time.strftime('%Y-%m-%d')}, SCOTS's vehicle on SCOTS's grid (91,035 cells, 49 "
             f"inputs), CPU seconds, the least of {args.repeats} runs in one process:", "",
             "| task | build s | solve s | total s | ratio | cells won from the start state |",
             "|---|---:|---:|---:|---:|---:|"]
    for name, (build, solve, won) in rows.items():
        lines.append(f"| {name} | {build:.2f} | {solve:.2f} | {build + solve:.2f} | "
                     f"{(build + solve) / base:.2f} | {won:,} |")
    ratio = sum(rows["B, then A (product game)"][:2]) / base
    verdict = "within" if ratio <= TARGET_RATIO else "NOT within"
    lines += ["", f"The two-target task costs {ratio:.2f}x the single-target run: {verdict} the "
              f"target of {TARGET_RATIO:.0f}x."]
    body = "\n".join(lines)
    print(body)
    if not args.no_docs:
        replace_section("task_cost", "## Tasks as automata: what a second target costs\n\n"
                        + body)


if __name__ == "__main__":
    main()
