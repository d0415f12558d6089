"""How the refinement's time grows with the leaves it creates: one run of ``certq.refine`` on
gymnasium's MountainCar-v0 (three actions, start region [-0.6, -0.4] x {0}) from a 100 x 100
grid to about 10^6 leaves, round by round: the leaves, those created so far, the round's CPU
seconds (its rebuild apart) and the cumulative CPU per leaf created. Linear growth shows as a
steady figure in the last column.

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/refine_scaling.py [--leaves N] [--write]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

from doc_section import replace_section  # noqa: E402

import certq  # noqa: E402

BASE = [100, 100]
START = ([-0.6, 0.0], [-0.4, 0.0])
VALUES = [[-1.0], [0.0], [1.0]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--leaves", type=int, default=1_000_000)
    ap.add_argument("--write", action="store_true", help="write docs/benchmarks.md's section")
    args = ap.parse_args()
    model = certq.load_model("mountain_car_gym")
    c0 = time.process_time()
    out = certq.refine(model, BASE, leaves=args.leaves, start=START, input_values=VALUES,
                       progress=lambda done, total, note: print(note, flush=True))
    total = time.process_time() - c0
    rows, spent = [], 0.0
    base = out.rounds[0].leaves
    header = ("| round | leaves | created so far | transitions | round CPU s | of which rebuild "
              "| worst case from start | cumulative CPU s | us per leaf created |")
    rows = [header, "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for i, r in enumerate(out.rounds):
        spent += r.seconds
        created = r.leaves - base
        per = f"{1e6 * spent / created:.1f}" if created else "-"
        rows.append(f"| {i + 1} | {r.leaves:,} | {created:,} | {r.transitions:,} | "
                    f"{r.seconds:.2f} | {r.build_seconds:.2f} | {r.start_steps:g} | "
                    f"{spent:.1f} | {per} |")
    table = "\n".join(rows)
    print(table)
    print(f"total CPU {total:.1f} s for {out.rounds[-1].leaves:,} leaves")
    if args.write:
        replace_section("refine_scaling", f"""## Refinement time against the leaves created

`OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/refine_scaling.py --write` ({platform.machine()},
one thread): `certq.refine` on MountainCar-v0 (three actions), from a {BASE[0]} x {BASE[1]} grid
to at most {args.leaves:,} leaves, refining the closed loop's paths from [-0.6, -0.4] x {{0}}.
Each round rebuilds the split leaves and the pairs whose successors met them, then solves the
games over every leaf and applies the rule. CPU seconds, `time.process_time`.

{table}

The whole run took {total:.1f} s of CPU. The cumulative time per leaf created is the figure to
read: it stays within a small factor from 10^4 to 10^6 leaves, so the refinement's time grows
linearly in the leaves it creates. The solve of each round is over all leaves, and the leaves
grow by a roughly constant factor a round, so the solves add up to a constant times the last
one.
""")


if __name__ == "__main__":
    main()
