"""Van der Pol case study: uniform discretisation (Algorithm 2) against the symbolic controller.

``certq.load_model("van_der_pol")`` (tau 0.01, zeta 2, reward -(x^2 + v^2), goal the box
[-0.1, 0.1]^2 around the origin), eta = mu = 1/20 -> 80 x 120 cells on [-2, 2] x [-3, 3], input
values -1, 0, 1, alpha 0.5, gamma 0.9. Controllers: the Algorithm 2 baseline
(``certq.learn_uniform``), Algorithm 3 on the jacobian abstraction (``certq.learn``) and the
exact fixed point of the same abstraction (``certq.solve``), refined as "low" and "certified".
Each runs on the TRUE model from the same starts for ``--steps`` steps; the table says whether
and when the run enters the goal box and how close it comes to the origin.

    python examples/van_der_pol.py [--out DIR] [--episodes 20000] [--steps 2000]

About 30 s at the default size on a 2-core machine.
"""

from __future__ import annotations

import numpy as np
from _common import THREE, log, parser, write_table

import certq
from certq.certificate.plots import plot_trajectories

GAMMA, ALPHA, EXPLORATION = 0.9, 0.5, 0.4
CELLS = (80, 120)
STARTS = np.array([[1.5, 0.0], [-1.0, 1.0], [0.5, -2.0], [-1.8, -1.0], [0.0, 2.5],
                   [1.0, 1.0], [-0.5, -0.5], [0.3, 0.3]])


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--episodes", type=int, default=20_000)
    p.add_argument("--max-steps", type=int, default=500, help="steps per episode at most")
    p.add_argument("--steps", type=int, default=2000, help="simulated steps per run")
    args = p.parse_args()
    model = certq.load_model("van_der_pol")
    learning = {"alpha": ALPHA, "exploration": EXPLORATION, "episodes": args.episodes,
                "max_steps": args.max_steps, "batch": 1024, "seed": args.seed}
    uniform = certq.learn_uniform(model, cells=CELLS, input_values=THREE, gamma=GAMMA,
                                  **learning)
    log("Algorithm 2 (uniform discretisation) learned")
    abst = certq.abstract(model, cells=CELLS, input_values=THREE)
    learned = certq.learn(abst, GAMMA, **learning)
    log("Algorithm 3 (symbolic, jacobian) learned")
    exact = certq.solve(abst, GAMMA)
    log(f"exact fixed point: {exact.iterations} sweeps")
    cases = [("Algorithm 2 (uniform)", uniform, "low"), ("Algorithm 3 (learned)", learned, "low"),
             ("Algorithm 3 (learned)", learned, "certified"), ("exact (solve)", exact, "low"),
             ("exact (solve)", exact, "certified")]
    rows, summary = [], []
    for name, sol, kind in cases:
        runs = certq.simulate(model, sol.controller(kind), STARTS, steps=args.steps)
        dist = np.nanmin(np.linalg.norm(runs.states, axis=2), axis=0)
        for i, x0 in enumerate(STARTS):
            t = runs.steps_to_goal[i]
            rows.append([name, kind, f"({x0[0]:g}, {x0[1]:g})", t if t >= 0 else "no",
                         "yes" if runs.left_box[i] else "no", float(dist[i])])
        summary.append([name, kind, f"{runs.reached_goal.sum()}/{len(STARTS)}",
                        f"{runs.left_box.sum()}/{len(STARTS)}",
                        float(np.mean(runs.steps_to_goal[runs.reached_goal]))
                        if runs.reached_goal.any() else "-"])
        log(f"{name}, {kind}: {runs.reached_goal.sum()}/{len(STARTS)} reach the goal")
        if kind == "low" and name.startswith("Algorithm 2") or \
                (kind == "certified" and name.startswith("exact")):
            tag = "uniform" if name.startswith("Algorithm 2") else "symbolic"
            plot_trajectories(model, runs, args.out / f"vdp_{tag}.png",
                              f"Van der Pol, {name}, {kind}")
    write_table(args.out, "vdp_runs", ["controller", "kind", "start", "goal box at step",
                                       "left the box", "closest to the origin"], rows)
    write_table(args.out, "vdp_summary", ["controller", "kind", "reach the goal box",
                                          "leave the state box", "mean steps (reached)"],
                summary)


if __name__ == "__main__":
    main()
