"""The pendulum brought to rest and kept there: the task "eventually always in the rest box".

``certq.load_model("pendulum", goal=False)`` on 300 x 300 cells, torques -2, 0, 2. The rest box
is |angle| <= 0.3 rad, |rate| <= 1 rad/s; ``certq.reach_stay`` finds the cells the safety game
keeps inside it forever (a controlled-invariant set) and the most transitions to reach them
from everywhere else. The script prints the share certified and the worst case, checks 2,000
runs of the true map (each enters the invariant set within its certified steps and stays in
the box for 500 more), and draws the certified cells with three runs.

    OMP_NUM_THREADS=1 python examples/pendulum_reach_stay.py [--out DIR]

About 10 s on a 2-core machine.
"""

from __future__ import annotations

import time

import numpy as np
from _common import log, parser

import certq
from certq.certificate.plots import plot_task

CELLS = (300, 300)
TORQUES = [[-2.0], [0.0], [2.0]]
REST = ([-0.3, -1.0], [0.3, 1.0])
AFTER = 500  # transitions the runs are followed after entering the invariant set


def main() -> None:
    args = parser(__doc__).parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    model = certq.load_model("pendulum", goal=False)
    t0 = time.process_time()
    abst = certq.abstract(model, cells=CELLS, input_values=TORQUES)
    task = certq.reach_stay(abst, REST)
    log(f"abstraction and games in {time.process_time() - t0:.1f} s CPU")
    worst, _ = task.from_start(np.arange(abst.n_cells))
    invariant = task.low[:, 0] == 0
    log(f"invariant set: {invariant.mean():.2%} of the cells; certified to reach it and stay: "
        f"{np.isfinite(worst).mean():.1%}, within {worst[np.isfinite(worst)].max():.0f} "
        f"transitions ({worst[np.isfinite(worst)].max() * model.dt:.1f} s)")
    runs = closed_loop(model, task, worst, 2000, args.seed)
    log(f"2,000 true runs: each entered the invariant set in time and stayed in the rest box "
        f"for {AFTER} transitions more")
    path = plot_task(task, args.out / "pendulum_reach_stay.png",
                     "pendulum: reach the rest box G and stay in it", runs[:3])
    log(f"figure: {path}")


def closed_loop(model: certq.Model, task, worst: np.ndarray, count: int,
                seed: int) -> list[np.ndarray]:
    """``count`` runs from uniform states of certified cells, checked: each enters the
    invariant set within its cell's certified steps and stays in the rest box after."""
    abst = task.abstraction
    rng = np.random.default_rng(seed)
    cells = rng.choice(np.flatnonzero(np.isfinite(worst)), count)
    lo, hi = abst.grid.cell_bounds(cells)
    X = lo + rng.random(lo.shape) * (hi - lo)
    ctrl, q = task.controller(), np.zeros(count, np.int64)
    invariant = task.low[:, 0] == 0
    entered, states = np.full(count, -1), [X.copy()]
    for t in range(int(worst[cells].max()) + AFTER):
        entered[(entered < 0) & invariant[abst.grid.cell_of(X)]] = t
        if np.any((entered < 0) & (t >= worst[cells])):
            raise AssertionError("a run did not reach the invariant set in its certified steps")
        settled = X[entered >= 0]
        if not np.all((settled >= REST[0]) & (settled <= REST[1])):
            raise AssertionError("a run left the rest box after entering the invariant set")
        U, q = ctrl(X, q)
        X = model.step(X, U)
        states.append(X.copy())
    path = np.stack(states, axis=1)
    return [path[i, :entered[i] + AFTER] for i in range(count)]


if __name__ == "__main__":
    main()
