"""SCOTS's vehicle benchmark in certq: abstraction, reach-avoid game and winning domain vs SCOTS.

``certq.load_model("scots_vehicle")`` on SCOTS's grid (51 x 51 x 35 cells of width 0.2 centred
on SCOTS's grid points, 7 x 7 input values), abstracted with the ``jacobian``, ``interval`` and
``hybrid`` methods and solved by the time-to-goal game (reward -1). For each method the table
gives the stored transitions (pseudo-successors included), the transitions of the pairs SCOTS
would keep (every successor inside the box and off the obstacles), build and solve times, the
winning domain (cells with a finite certified reach bound under the ``"low"`` controller, target
cells included, as SCOTS counts them), the stored bytes per transition and the peak resident
memory per transition (SCOTS's own measure). SCOTS's recorded figures are in docs/benchmarks.md.

    OMP_NUM_THREADS=1 python examples/scots_vehicle.py [--cells-scale 1.0] [--out DIR]

About a minute at full size on a 2-core machine (a few GiB of memory); ``--cells-scale 0.3``
runs in seconds.
"""

from __future__ import annotations

import os
import resource
import time

import numpy as np
from _common import log, parser, write_table
from certq.models.scots_vehicle import CELLS, INPUT_VALUES, kept_transitions

import certq
from certq.certificate.reach import reach_steps

GAMMA = 0.99
METHODS = ("jacobian", "interval", "hybrid")
SCOTS = {"transitions": 35_772_302, "build s": 2.21, "solve s": 0.15, "winning": 48_018,
         "bytes/transition": 12.4}


def run(model: certq.Model, cells: tuple[int, ...], method: str) -> list:
    """One row of the table: abstract, solve, certify reach times."""
    abst = certq.abstract(model, cells=cells, input_values=INPUT_VALUES, enclosure=method)
    log(f"{method}: built {abst!r} in {abst.build_seconds:.2f} s")
    t0 = time.perf_counter()
    sol = certq.solve(abst, GAMMA)
    solve_s = time.perf_counter() - t0
    steps = reach_steps(abst, sol.controller("low").policy)
    winning = int(np.isfinite(steps).sum())
    game = int((sol.history["steps_low"] >= 0).sum())
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    log(f"{method}: solved ({sol.solver}) in {solve_s:.2f} s, winning domain {winning:,}")
    return [method, f"{abst.n_cells:,} x {abst.n_inputs}", f"{abst.n_transitions:,}",
            f"{kept_transitions(abst):,}", f"{abst.build_seconds:.2f}", f"{solve_s:.2f}",
            f"{winning:,}", f"{game:,}", f"{abst.nbytes / abst.n_transitions:.2f}",
            f"{peak / abst.n_transitions:.1f}"]


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--cells-scale", type=float, default=1.0,
                   help="multiply SCOTS's cells per dimension by this (1: SCOTS's grid)")
    p.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    args = p.parse_args()
    if os.environ.get("OMP_NUM_THREADS") != "1":
        log("note: OMP_NUM_THREADS is not 1; SCOTS's figures are single-threaded")
    model = certq.load_model("scots_vehicle")
    cells = tuple(max(2, round(c * args.cells_scale)) for c in CELLS)
    rows = [run(model, cells, method) for method in args.methods]
    rows.append(["SCOTS v0.2 (recorded)", f"{np.prod(CELLS):,} x 49", "",
                 f"{SCOTS['transitions']:,}", f"{SCOTS['build s']:.2f}",
                 f"{SCOTS['solve s']:.2f}", f"{SCOTS['winning']:,}", "", "",
                 f"{SCOTS['bytes/transition']:.1f}"])
    header = ["method", "cells x inputs", "stored transitions", "SCOTS-kept transitions",
              "build s", "solve s", "winning cells (reach bound)", "winning cells (game)",
              "stored bytes/transition", "peak RSS bytes/transition"]
    print(write_table(args.out, "scots_vehicle", header, rows))


if __name__ == "__main__":
    main()
