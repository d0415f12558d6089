"""SCOTS's vehicle visits two targets in a given order through its maze: a task as an automaton.

``certq.load_model("scots_vehicle", goal=False)`` on SCOTS's grid (91,035 cells, 49 inputs),
its 15 walls avoid boxes. The task: first the box B in the second corridor, beside the gap in
the second wall, then SCOTS's target A, never touching a wall
(``certq.Automaton.sequence(["B", "A"])``; the walls are the model's avoid boxes). The product
game gives, for every cell and automaton state, the most transitions the controller with memory
needs; the script prints the certified share of the maze and the worst case from SCOTS's start
(0.4, 0.4, 0), checks 1,000 runs of the true map from the start cell against it, and draws the
certified cells with one run.

    OMP_NUM_THREADS=1 python examples/vehicle_two_targets.py [--out DIR]

About 15 s on a 2-core machine.
"""

from __future__ import annotations

import time

import numpy as np
from _common import log, parser

import certq
from certq.certificate.plots import plot_task
from certq.models.scots_vehicle import CELLS, INPUT_VALUES, TARGET, planar_box

B_BOX = (1.3, 2.1, 5.0, 6.0)  # (x_lo, x_hi, y_lo, y_hi): the second corridor at the gap
START = np.array([0.4, 0.4, 0.0])


def main() -> None:
    args = parser(__doc__).parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    model = certq.load_model("scots_vehicle", goal=False)
    t0 = time.process_time()
    abst = certq.abstract(model, cells=CELLS, input_values=INPUT_VALUES)
    regions = {"A": planar_box(TARGET), "B": planar_box(B_BOX)}
    task = certq.product_game(abst, certq.Automaton.sequence(["B", "A"]), regions)
    log(f"abstraction and product game in {time.process_time() - t0:.1f} s CPU")
    start_cell = abst.grid.cell_of(START[None])
    worst, best = task.from_start(start_cell)
    log(f"certified: {task.winning.mean():.1%} of the cells; from {START.tolist()}: B then A "
        f"within {worst[0]:.0f} transitions (no controller in fewer than {best[0]:.0f})")
    runs = closed_loop(model, task, start_cell[0], 1000, int(worst[0]), args.seed)
    log(f"1,000 runs of the true map from the start cell: all visit B, then A, within "
        f"{max(len(r) - 1 for r in runs)} transitions")
    path = plot_task(task, args.out / "vehicle_two_targets.png",
                     "SCOTS's vehicle: B, then A, through the maze", runs[:1])
    log(f"figure: {path}")


def closed_loop(model: certq.Model, task, cell: int, count: int, bound: int,
                seed: int) -> list[np.ndarray]:
    """``count`` runs of the true map from uniform states of ``cell``, checked to complete
    the task within ``bound`` transitions; their states, each run up to acceptance."""
    abst, aut = task.abstraction, task.automaton
    lo, hi = abst.grid.cell_bounds(np.full(count, cell))
    X = lo + np.random.default_rng(seed).random(lo.shape) * (hi - lo)
    ctrl = task.controller()
    U, q = ctrl(X, np.full(count, aut.initial))
    states, ends = [X.copy()], np.full(count, -1)
    for t in range(bound + 1):
        ends[(ends < 0) & aut.accepting[q]] = t
        live = ends < 0
        if not live.any():
            break
        X[live] = model.step(X[live], U[live])
        U[live], q[live] = ctrl(X[live], q[live])
        states.append(X.copy())
    if np.any(ends < 0):
        raise AssertionError("a run did not complete the task within its certified steps")
    path = np.stack(states, axis=1)
    return [path[i, :ends[i] + 1] for i in range(count)]


if __name__ == "__main__":
    main()
