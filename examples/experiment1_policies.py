"""Experiment 1 of the paper: the two policies of the mountain car and the car under each.

The paper's mountain car (Eq. 40, ``certq.load_model("mountain_car")``), n_xi = 160 cells per
axis, the input values -1, 0, 1, jacobian abstraction. Both tables are learned by Algorithm 3
(``certq.learn``: alpha 0.4, gamma 0.99, exploration 0.4) and solved exactly (``certq.solve``).
Writes the policy maps argmax q_low and argmax q_high of the learned tables, the same of the
exact fixed point, the car's position and velocity against time on the TRUE model from
(-0.5, 0) under the refined controllers, and a table of steps to the goal from 16 starts
(x in [-1.1, 0.4], v = 0). At 160 x 160 only about a quarter of the cells are certified, so a
second grid (``--fine``, 300) is solved exactly too: there the certified controllers reach the
goal from every start. The paper's car has no wall: a run that passes x = -1.2 leaves the box.

    python examples/experiment1_policies.py [--out DIR] [--cells 160] [--fine 300]
        [--episodes 100000]

About 30 s at the default size on a 2-core machine.
"""

from __future__ import annotations

import numpy as np
from _common import THREE, log, parser, plt, save, write_table

import certq
from certq.solution.controllers import policy
from certq.certificate.plots import plot_policy

GAMMA, ALPHA, EXPLORATION = 0.99, 0.4, 0.4
X0 = np.array([-0.5, 0.0])
STARTS = np.column_stack([np.linspace(-1.1, 0.4, 16), np.zeros(16)])


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--cells", type=int, default=160, help="cells per state axis (n_xi)")
    p.add_argument("--fine", type=int, default=300,
                   help="cells per axis of a second, exactly solved grid (0: none)")
    p.add_argument("--episodes", type=int, default=100_000)
    p.add_argument("--max-steps", type=int, default=300, help="steps per episode at most")
    args = p.parse_args()
    model = certq.load_model("mountain_car")
    args.out.mkdir(parents=True, exist_ok=True)
    n = args.cells
    abst = certq.abstract(model, cells=(n, n), input_values=THREE)
    log(f"{abst!r}")
    exact = certq.solve(abst, GAMMA)
    learned = certq.learn(abst, GAMMA, alpha=ALPHA, exploration=EXPLORATION,
                          episodes=args.episodes, max_steps=args.max_steps, batch=1024,
                          seed=args.seed)
    log(f"learned: {args.episodes:,} episodes, {learned.iterations:,} pair updates")
    cases = [(f"learned {n}", learned, ("low", "high")),
             (f"exact {n}", exact, ("low", "high", "certified"))]
    if args.fine:
        fine = certq.solve(certq.abstract(model, cells=(args.fine, args.fine),
                                          input_values=THREE), GAMMA)
        cases.append((f"exact {args.fine}", fine, ("low", "high", "certified")))
        log(f"solved {args.fine} x {args.fine}")

    live = ~abst.terminal
    rows, runs = [], {}
    for label, sol in ((f"learned {n}", learned), (f"exact {n}", exact)):
        for kind in ("low", "high"):
            table = f"q_{kind}"
            plot_policy(abst, policy(sol.q_low, sol.q_high, kind),
                        args.out / f"exp1_policy_{label.split()[0]}_{kind}.png",
                        f"argmax {table}, {label.split()[0]}, {n} x {n}")
    for label, sol, kinds in cases:
        steps = sol.history.get("steps_low")
        share = np.mean(steps[~sol.abstraction.terminal] >= 0) if steps is not None else None
        for kind in kinds:
            pol = policy(sol.q_low, sol.q_high, kind)
            ctrl = sol.controller(kind)
            runs[label, kind] = certq.simulate(model, ctrl, X0, steps=1000)
            batch = certq.simulate(model, ctrl, STARTS, steps=1000)
            same = np.mean(pol[live] == policy(exact.q_low, exact.q_high, kind)[live]) \
                if sol.abstraction is abst else "-"
            rows.append([label, kind, runs[label, kind].steps_to_goal or "not reached",
                         f"{batch.reached_goal.sum()}/{len(STARTS)}",
                         float(np.mean(batch.steps_to_goal[batch.reached_goal]))
                         if batch.reached_goal.any() else "-",
                         same if isinstance(same, str) else f"{same:.1%}",
                         "-" if share is None else f"{share:.1%}"])
    write_table(args.out, "exp1_steps",
                ["tables", "controller", "steps from (-0.5, 0)", "starts reaching the goal",
                 "mean steps (reached)", "cells agreeing with the exact policy",
                 "cells certified to reach the goal"], rows)

    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for (label, kind), tr in runs.items():
        if kind == "certified" and label.endswith(f" {n}"):
            continue
        style = "-" if label.startswith("learned") else "--" if label.endswith(f" {n}") else ":"
        axes[0].plot(tr.states[:, 0], style, lw=1.3, label=f"{label}, {kind}")
        axes[1].plot(tr.states[:, 1], style, lw=1.3)
    axes[0].axhline(0.6, color="grey", lw=0.8)
    axes[0].set_ylabel("position")
    axes[1].set_ylabel("velocity")
    axes[1].set_xlabel("step")
    axes[0].legend(fontsize=7, ncol=2)
    axes[0].set_title("mountain car from (-0.5, 0) on the true model (goal: position 0.6)",
                      fontsize=10)
    save(fig, args.out, "exp1_trajectories")


if __name__ == "__main__":
    main()
