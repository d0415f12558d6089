"""An adaptive partition against uniform grids of as many cells, by the share of the state box
they certify (winning leaves' volume) and their CPU time, in one process.

* ``cart_pole``: the bundled cart-pole as benchmarks/scaling.py builds it (rest goal, one
  Euler step a transition), uniform 32^4 = 1,048,576 cells against a partition refined from
  16^4 to as many leaves at the winning set's boundary. Target: at least twice the uniform
  grid's share. Section of docs/scaling.md.
* ``scots_vehicle``: SCOTS's vehicle, its uniform 51 x 51 x 35 grid (91,035 cells, SCOTS's
  own) and a uniform grid of about a third of that, against a partition refined from
  26 x 26 x 18 to at most a third of SCOTS's cells. Target: the winning leaves cover at least
  the volume of SCOTS's 48,018 winning cells. Section of docs/benchmarks.md.

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/refine_compare.py MODEL [--write]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

from doc_section import DOCS, replace_section  # noqa: E402

import certq  # noqa: E402

THREE = [[-1.0], [0.0], [1.0]]
SCOTS_CELLS, SCOTS_WINNING = 91_035, 48_018


def timed(build) -> tuple:
    c0 = time.process_time()
    out = build()
    return out, time.process_time() - c0


def uniform(model: certq.Model, cells: list[int], values) -> dict:
    """A uniform grid built and solved: its cells, share won and CPU seconds."""
    def run():
        abst = certq.abstract(model, cells=cells, input_values=values)
        return abst, certq.solve(abst, 0.99)

    (abst, sol), cpu = timed(run)
    row = {"what": f"uniform {' x '.join(map(str, cells))}", "cells": abst.n_cells,
           "share": abst.grid.share(sol.winning), "cpu": cpu, "rounds": "-"}
    print(row, flush=True)
    return row


def refined(model: certq.Model, base: list[int], leaves: int, values) -> dict:
    """A partition refined from ``base`` to at most ``leaves`` leaves."""
    out, cpu = timed(lambda: certq.refine(
        model, base, leaves=leaves, input_values=values,
        progress=lambda done, total, note: print(note, flush=True)))
    row = {"what": f"refined from {' x '.join(map(str, base))}",
           "cells": out.abstraction.n_cells, "share": out.rounds[-1].winning_share,
           "cpu": cpu, "rounds": len(out.rounds)}
    print(row, flush=True)
    return row


def table(rows: list[dict]) -> str:
    lines = ["| abstraction | cells or leaves | share of the box won | CPU s | rounds |",
             "|---|---:|---:|---:|---:|"]
    lines += [f"| {r['what']} | {r['cells']:,} | {100 * r['share']:.4f}% | {r['cpu']:.1f} | "
              f"{r['rounds']} |" for r in rows]
    return "\n".join(lines)


def cart_pole() -> tuple[str, str]:
    model = certq.load_model("cart_pole")
    rows = [uniform(model, [32] * 4, THREE), refined(model, [16] * 4, 32 ** 4, THREE)]
    ratio = rows[1]["share"] / rows[0]["share"] if rows[0]["share"] else float("inf")
    verdict = "met" if ratio >= 2 else "not met"
    return "refine_cart_pole", f"""## Adaptive partitions in four dimensions

`OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/refine_compare.py cart_pole --write`: the
bundled cart-pole as `load_model("cart_pole")` builds it (the model of the table above: goal a
box around the upright rest state, one Euler step of 0.02 s a transition, inputs -1, 0, 1), a
uniform grid of 32^4 cells against a partition refined by `certq.refine` from 16^4 cells to as
many leaves, at the winning set's boundary. CPU seconds of build and solve (for the partition,
of every round), one process, one thread.

{table(rows)}

The partition certifies {ratio:.2f} times the uniform grid's share; the target, at least
twice, is **{verdict}**. One step of 0.02 s moves a state by less than a cell along x, so
outside the goal nearly every successor set of the uniform grid holds its own cell, and the
worst case may stay there: two thirds of its share are the cells inside the goal. The refinement
splits the leaves partly in the goal and the losing leaves next to won ones, the pole's axes
first (they come first in the state), without balancing the flow (the won successors need no
finer leaves). `DEFAULTS` take five steps a transition and catch the pole instead.
"""


def scots_vehicle() -> tuple[str, str]:
    from certq.models.scots_vehicle import CELLS, INPUT_VALUES

    model = certq.load_model("scots_vehicle")
    budget = SCOTS_CELLS // 3
    scale = (budget / SCOTS_CELLS) ** (1 / 3)
    third = [max(2, int(c * scale)) for c in CELLS]
    half_headings = [CELLS[0], CELLS[1], (CELLS[2] + 1) // 2]
    rows = [uniform(model, list(CELLS), INPUT_VALUES),
            uniform(model, half_headings, INPUT_VALUES), uniform(model, third, INPUT_VALUES),
            refined(model, [26, 26, 18], budget, INPUT_VALUES)]
    target = SCOTS_WINNING / SCOTS_CELLS  # SCOTS's cells are equal: their share of the box
    verdict = "met" if rows[3]["share"] >= target else "not met"
    return "refine_vehicle", f"""## SCOTS's vehicle on an adaptive partition

`OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/refine_compare.py scots_vehicle --write`:
SCOTS's grid (51 x 51 x 35, 91,035 cells), the same with half the headings, a uniform grid of
about a third of its cells, and a partition refined by `certq.refine` from 26 x 26 x 18 cells
to at most {budget:,} leaves (a third of SCOTS's cells) at the winning set's boundary; 49
input values. CPU seconds of build and solve (for the partition, of every round), one
process, one thread.

{table(rows)}

SCOTS's 48,018 winning cells cover {100 * target:.2f}% of the box. The partition's winning
leaves cover {100 * rows[3]['share']:.2f}%: the target is **{verdict}**. The vehicle needs
SCOTS's resolution nearly everywhere it wins: halving the headings alone leaves
{100 * rows[1]['share']:.2f}% of the box won, and a uniform grid of a third of the cells
{100 * rows[2]['share']:.2f}%, so a third of the leaves cannot cover that volume with leaves
the size of SCOTS's cells or larger.
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", choices=["cart_pole", "scots_vehicle"])
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    name, text = cart_pole() if args.model == "cart_pole" else scots_vehicle()
    print(text)
    if args.write:
        replace_section(name, text, DOCS / ("scaling.md" if args.model == "cart_pole"
                                            else "benchmarks.md"))


if __name__ == "__main__":
    main()
