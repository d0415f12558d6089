"""Experiment 2 of the paper (Table 1): max |q_low - q_high| for n_xi x n_v on the mountain car.

The paper's car, n_xi in {40, 80, 160} cells per axis, n_v in {3, 6, 12} input values evenly
spaced in [-1, 1] (the reward is constant in the input, so input cells would change only the
successor sets, not g), gamma 0.5. Abstractions: ``jacobian``; ``lipschitz`` with the sound
global constants certq bounds (L_fx = 2, L_fu = 0.001); ``lipschitz`` with the paper's printed
constants (1.0025, 0.001), which are NOT sound (|d x1'/d x2| = 1 alone gives a row sum of 2).
For each: the exact fixed point (``certq.solve``) and Algorithm 3 (``certq.learn``, alpha 0.4,
exploration 0.4, ``--episodes`` episodes of at most 50 steps) for the methods in ``--learn``.

    python examples/experiment2_table1.py [--out DIR] [--episodes 20000] [--cells 40 80 160]

About 1 to 2 minutes at the default size on a 2-core machine.
"""

from __future__ import annotations

import numpy as np
from _common import fmt, log, parser, values, write_table

import certq

GAMMA, ALPHA, EXPLORATION = 0.5, 0.4, 0.4
PAPER = {3: ("2", "1.11", "1.27"), 6: ("1.99", "1.8295", "1.1424"),
         12: ("1.98", "1.18", "0.8558")}
METHODS = {"jacobian": ("jacobian", None), "lipschitz (sound)": ("lipschitz", None),
           "lipschitz (paper constants, unsound)": ("lipschitz", (1.0025, 0.001))}


def gaps(sol: certq.Solution) -> tuple[float, float, float]:
    """Max and mean q_high - q_low over non-terminal pairs, and the share of the cells
    attaining the max that meet the goal."""
    abst = sol.abstraction
    gap = (sol.q_high - sol.q_low)[~abst.terminal]
    top = np.isclose(gap, gap.max()).any(axis=1)
    goal = abst.goal_meets[~abst.terminal]
    return float(gap.max()), float(gap.mean()), float(np.mean(goal[top]))


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--cells", type=int, nargs="+", default=[40, 80, 160])
    p.add_argument("--inputs", type=int, nargs="+", default=[3, 6, 12])
    p.add_argument("--episodes", type=int, default=20_000)
    p.add_argument("--learn", nargs="*", default=list(METHODS),
                   help="methods also learned by Algorithm 3 (names as in the table)")
    args = p.parse_args()
    model = certq.load_model("mountain_car")
    rows = []
    for name, (method, constants) in METHODS.items():
        for nv in args.inputs:
            for n in args.cells:
                abst = certq.abstract(model, cells=(n, n), input_values=values(nv),
                                      enclosure=method, lipschitz=constants)
                exact = certq.solve(abst, GAMMA)
                g_max, g_mean, at_goal = gaps(exact)
                learned = "-"
                if name in args.learn:
                    sol = certq.learn(abst, GAMMA, alpha=ALPHA, exploration=EXPLORATION,
                                      episodes=args.episodes, max_steps=50, batch=1024,
                                      seed=args.seed)
                    learned = gaps(sol)[0]
                paper = PAPER.get(nv, (None,) * 3)[[40, 80, 160].index(n)] \
                    if n in (40, 80, 160) else None
                rows.append([name, nv, n, abst.n_transitions / abst.n_pairs, g_max, g_mean,
                             f"{at_goal:.0%}", learned, "-" if paper is None else paper])
                log(f"{name}, n_v {nv}, n_xi {n}: exact max gap {g_max:.4g} "
                    f"(mean {g_mean:.3g}), learned {fmt(learned)}")
    write_table(args.out, "table1",
                ["method", "n_v", "n_xi", "successors per pair", "max gap (exact)",
                 "mean gap (exact)", "max-gap cells meeting the goal", "max gap (learned)",
                 "paper"], rows)


if __name__ == "__main__":
    main()
