"""SCOTS's vehicle with a bounded disturbance: how many cells stay winning when the plant is not nominal.

``certq.load_model("scots_vehicle", disturbance=d)`` adds w to the three state derivatives,
|w_i| <= d, held over each 0.3 s period and chosen by an adversary at every step. For each d the
script abstracts SCOTS's grid (51 x 51 x 35 cells, 7 x 7 input values, ``"jacobian"``), solves
the time-to-goal game and counts the winning cells (a finite certified number of steps under the
``"low"`` controller, target cells included). It then runs the closed loop of the disturbed
plant from sampled states of winning cells, with random disturbances and with an adversary that
pushes each derivative to a corner of the box, and checks every run reaches the target within
its cell's certified steps. The figure shows, per planar cell, the share of headings that win.

    OMP_NUM_THREADS=1 python examples/scots_vehicle_disturbed.py [--disturbances 0 0.05]
        [--cells-scale 1.0] [--runs 2000] [--out DIR]

About a minute at full size with the four default bounds (0, 0.02, 0.04, 0.05) on a 2-core
machine.
"""

from __future__ import annotations

import time

import matplotlib.pyplot as plt
import numpy as np
from _common import log, parser, save, write_table
from certq.models.scots_vehicle import CELLS, INPUT_VALUES, OBSTACLES, TARGET

import certq
from certq.certificate.reach import reach_steps

GAMMA = 0.99


def certified(d: float, cells: tuple[int, ...]) -> tuple[certq.Abstraction, np.ndarray, dict]:
    """The abstraction of the vehicle with disturbance bound d, its reach steps and timings."""
    model = certq.load_model("scots_vehicle", disturbance=d)
    t0 = time.process_time()
    abst = certq.abstract(model, cells=cells, input_values=INPUT_VALUES)
    build = time.process_time() - t0
    t0 = time.process_time()
    sol = certq.solve(abst, GAMMA)
    solve = time.process_time() - t0
    steps = reach_steps(abst, sol.controller("low").policy)
    controller = sol.controller("low")
    log(f"d = {d}: {abst.n_transitions:,} transitions, build {build:.2f} s CPU, solve "
        f"{solve:.2f} s CPU, {int(np.isfinite(steps).sum()):,} winning cells")
    return abst, steps, {"build": build, "solve": solve, "controller": controller}


def closed_loop(abst: certq.Abstraction, steps: np.ndarray, controller: object, runs: int,
                seed: int) -> tuple[int, int]:
    """Runs from sampled states of winning cells (random and corner-pushing disturbances) that
    reach the goal within their cell's certified steps, and the runs made."""
    model = abst.model
    winning = np.flatnonzero(np.isfinite(steps) & ~abst.terminal)
    if winning.size == 0 or runs == 0:
        return 0, 0
    rng = np.random.default_rng(seed)
    cells = rng.choice(winning, size=runs)
    lo, hi = abst.grid.cell_bounds(cells)
    x0 = lo + rng.random(lo.shape) * (hi - lo)
    horizon = int(np.max(steps[cells]))
    d_lo, d_hi = model.disturbance_bounds
    corner = rng.random((horizon, runs, model.p)) < 0.5
    strategies = ["random", np.where(corner, d_hi, d_lo)] if model.p else [None]
    ok = made = 0
    for nature in strategies:
        batch = certq.simulate(model, controller, x0, steps=horizon, disturbance=nature,
                               seed=seed if isinstance(nature, str) else None)
        ok += int(np.sum(batch.reached_goal & (batch.lengths <= steps[cells])))
        made += runs
    return ok, made


def planar_share(abst: certq.Abstraction, steps: np.ndarray) -> np.ndarray:
    """Per planar cell (x, y), the share of headings whose cell is winning."""
    return np.isfinite(steps).reshape(abst.grid.shape).mean(axis=2)


def figure(shares: list[tuple[float, np.ndarray]], abst: certq.Abstraction) -> plt.Figure:
    """Winning headings per planar cell, one panel per disturbance bound."""
    fig, axes = plt.subplots(1, len(shares), figsize=(4.6 * len(shares), 4.4), squeeze=False)
    (xlo, ylo, _), (xhi, yhi, _) = abst.model.state_bounds
    for ax, (d, share) in zip(axes[0], shares):
        im = ax.imshow(share.T, origin="lower", extent=(xlo, xhi, ylo, yhi), vmin=0, vmax=1,
                       cmap="Greens")
        for x0, x1, y0, y1 in OBSTACLES:
            ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.35"))
        x0, x1, y0, y1 = TARGET
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, color="C3", lw=1.5))
        ax.set_title(f"|w_i| <= {d:g}: {int(np.round(share.sum() * abst.grid.shape[2])):,} "
                     f"winning cells", fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.colorbar(im, ax=axes[0][-1], shrink=0.8, label="share of headings winning")
    return fig


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--disturbances", type=float, nargs="+", default=[0.0, 0.02, 0.04, 0.05],
                   help="disturbance bounds d (|w_i| <= d) to compare")
    p.add_argument("--cells-scale", type=float, default=1.0,
                   help="multiply SCOTS's cells per dimension by this (1: SCOTS's grid)")
    p.add_argument("--runs", type=int, default=2000,
                   help="closed-loop runs per disturbance strategy and bound")
    args = p.parse_args()
    if any(not 0 <= d < np.inf for d in args.disturbances):
        p.error("--disturbances must be finite numbers >= 0")
    cells = tuple(max(2, round(c * args.cells_scale)) for c in CELLS)
    rows, shares = [], []
    for d in args.disturbances:
        abst, steps, info = certified(d, cells)
        ok, made = closed_loop(abst, steps, info["controller"], args.runs, args.seed)
        finite = steps[np.isfinite(steps)]
        rows.append([d, f"{abst.n_cells:,} x {abst.n_inputs}", f"{abst.n_transitions:,}",
                     f"{abst.n_transitions / (abst.n_cells * abst.n_inputs):.2f}",
                     f"{info['build']:.2f}", f"{info['solve']:.2f}",
                     f"{int(finite.size):,}", int(finite.max()) if finite.size else "-",
                     f"{ok}/{made}"])
        shares.append((d, planar_share(abst, steps)))
    header = ["disturbance bound", "cells x inputs", "transitions", "successors per pair",
              "build s (CPU)", "solve s (CPU)", "winning cells", "worst certified steps",
              "runs in time (random, corner)"]
    print(write_table(args.out, "scots_vehicle_disturbed", header, rows))
    save(figure(shares, abst), args.out, "scots_vehicle_disturbed")


if __name__ == "__main__":
    main()
