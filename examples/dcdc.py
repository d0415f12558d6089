"""SCOTS's DC-DC boost converter in certq: the safe set of the safety game, beside SCOTS's count.

``certq.load_model("dcdc")`` on SCOTS's grid (800 x 799 cells of width 0.0005 centred on its
grid points, the two modes as input values), abstracted with the default ``jacobian``
enclosure (the map is affine in the state for each mode, so the affine path builds it:
``docs/abstraction.md``, "Affine maps"), then ``solve(abst, 0.5, objective="safety")``: the
largest set of cells from which the ``"safe"`` controller keeps every state in SCOTS's safe set
[1.15, 1.55] x [5.45, 5.85] forever. SCOTS v0.2 reports 593,089 such cells; certq's set
contains them (tests/test_dcdc.py). The figure shows the safe set, the cells that are only
hopeful, and closed-loop runs of the true map under the "safe" controller.

    OMP_NUM_THREADS=1 python examples/dcdc.py [--cells-scale 1.0] [--runs 8] [--out DIR]

About a second at full size; ``--cells-scale 0.2`` runs in a fraction of it.
"""

from __future__ import annotations

import time

import numpy as np
from _common import log, parser, plt, save, write_table
from certq.models.dcdc import CELLS, INPUT_VALUES, SAFE_SET

import certq

SCOTS_SAFE = 593_089


def figure(abst: certq.Abstraction, sol: certq.Solution, runs: np.ndarray) -> plt.Figure:
    """The safe and the hopeful cells in the state plane, with the runs."""
    state = np.where(sol.winning, 2, np.where(sol.history["hopeful"], 1, 0))
    (xlo, ylo), (xhi, yhi) = abst.model.state_bounds
    fig, ax = plt.subplots(figsize=(5.4, 4.8))
    ax.imshow(state.reshape(abst.grid.shape).T, origin="lower", extent=(xlo, xhi, ylo, yhi),
              cmap=plt.matplotlib.colors.ListedColormap(["0.85", "#f4c27a", "#6aa56a"]),
              vmin=0, vmax=2, aspect="auto", interpolation="nearest")
    for run in runs.transpose(1, 0, 2):
        ax.plot(run[:, 0], run[:, 1], lw=0.3, color="k", alpha=0.5)
    (slo, shi) = SAFE_SET
    ax.add_patch(plt.Rectangle(slo, shi[0] - slo[0], shi[1] - slo[1], fill=False, color="C3"))
    ax.set_title(f"safe: {int(sol.winning.sum()):,} cells (SCOTS at full size: "
                 f"{SCOTS_SAFE:,}); hopeful only: orange", fontsize=9)
    ax.set_xlabel(abst.model.state_names[0])
    ax.set_ylabel(abst.model.state_names[1])
    return fig


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--cells-scale", type=float, default=1.0,
                   help="multiply SCOTS's cells per dimension by this (1: SCOTS's grid)")
    p.add_argument("--runs", type=int, default=8, help="closed-loop runs in the figure")
    p.add_argument("--steps", type=int, default=60, help="steps of each run")
    args = p.parse_args()
    cells = tuple(max(2, round(c * args.cells_scale)) for c in CELLS)
    model = certq.load_model("dcdc")
    c0 = time.process_time()
    abst = certq.abstract(model, cells=cells, input_values=INPUT_VALUES)
    c1 = time.process_time()
    sol = certq.solve(abst, 0.5, objective="safety")
    c2 = time.process_time()
    log(f"built {abst!r} (affine path: {abst.info.get('affine')}) in {c1 - c0:.2f} s CPU, "
        f"solved in {c2 - c1:.3f} s CPU")
    rng = np.random.default_rng(args.seed)
    lo, hi = abst.cell_bounds(rng.choice(np.flatnonzero(sol.winning), args.runs))
    batch = certq.simulate(model, sol.controller("safe"), lo + rng.random(lo.shape) * (hi - lo),
                           steps=args.steps)
    states = np.asarray(batch.states)
    here = abst.cell_of(states.reshape(-1, 2))
    stayed = bool(np.all(here >= 0) and np.all(sol.winning[here]))
    rows = [["certq", f"{abst.n_cells:,} x {abst.n_inputs}", f"{abst.n_transitions:,}",
             f"{c1 - c0:.3f}", f"{c2 - c1:.3f}", f"{int(sol.winning.sum()):,}",
             f"{args.runs} of {args.runs}" if stayed else "no"],
            ["SCOTS v0.2 (its grid)", "639,200 x 2", "3,782,927", "", "", f"{SCOTS_SAFE:,}", ""]]
    header = ["", "cells x inputs", "transitions", "build s (CPU)", "solve s (CPU)",
              "safe cells", "runs kept safe"]
    print(write_table(args.out, "dcdc", header, rows))
    save(figure(abst, sol, states), args.out, "dcdc")


if __name__ == "__main__":
    main()
