"""Experiment 3 of the paper: the non-similarity ratio rho of the two policies against n_xi.

rho = (cells s with argmax_a q_low(s, a) != argmax_a q_high(s, a)) / n_xi^2 on the paper's
mountain car, n_xi in {40, 60, ..., 160}, the input values -1, 0, 1, at the exact fixed points
(``certq.solve``) for the ``jacobian`` and sound ``lipschitz`` abstractions. The paper gives no
discount for this experiment; Experiment 1's gamma = 0.99 is the default (``--gamma``). Ties go
to the first input in both tables, as in ``certq.solution.controllers.policy``. Also reported: rho over
the cells where the lower table has a certified input (q_low above the "never" value), where a
policy of q_low means something.

    python examples/experiment3_similarity.py [--out DIR] [--gamma 0.99] [--cells 40 60 ... 160]

About 10 s at the default size on a 2-core machine.
"""

from __future__ import annotations

import numpy as np
from _common import THREE, log, parser, plt, save, write_table

import certq
from certq.solution.controllers import policy


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--cells", type=int, nargs="+", default=list(range(40, 161, 20)))
    p.add_argument("--gamma", type=float, default=0.99)
    args = p.parse_args()
    model = certq.load_model("mountain_car")
    never = -1.0 / (1.0 - args.gamma)
    rows, curves = [], {}
    for method in ("jacobian", "lipschitz"):
        for n in args.cells:
            sol = certq.solve(certq.abstract(model, cells=(n, n), input_values=THREE,
                                             enclosure=method), args.gamma)
            differ = policy(sol.q_low, sol.q_high, "low") != policy(sol.q_low, sol.q_high, "high")
            certified = sol.v_low > never * (1 - 1e-9)
            rho = differ.sum() / n ** 2
            rho_cert = float(np.mean(differ[certified])) if certified.any() else float("nan")
            curves.setdefault(method, []).append((n, rho, rho_cert))
            rows.append([method, n, rho, rho_cert, f"{np.mean(certified):.1%}"])
            log(f"{method} {n} x {n}: rho {rho:.3f}, on certified cells {rho_cert:.3f}")
    write_table(args.out, "exp3_similarity",
                ["method", "n_xi", "rho (all cells)", "rho (certified cells)",
                 "cells with a certified input"], rows)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for i, (method, pts) in enumerate(curves.items()):
        n, rho, rho_cert = np.array(pts).T
        ax.plot(n, rho, "o-", color=f"C{i}", label=f"{method}, all cells")
        ax.plot(n, rho_cert, "s--", color=f"C{i}", label=f"{method}, certified cells")
    ax.set_xlabel("n_xi (cells per axis)")
    ax.set_ylabel("non-similarity ratio rho")
    ax.set_title(f"argmax q_low vs argmax q_high, mountain car, gamma {args.gamma}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, args.out, "exp3_similarity")


if __name__ == "__main__":
    main()
