"""Learning curve of Algorithm 3 on the mountain car: max gap and distance to the fixed point.

Learns both tables with ``certq.learn`` (alpha 0.4, exploration 0.4, gamma 0.5, as the paper's
Table 1) against the exact tables of ``certq.solve`` on the same abstraction, and plots against
episodes the largest gap max(q_high - q_low) and the largest distance of each learned table to
its fixed point. Writes docs/img/learning_curve.png by default:

    PYTHONPATH=. python examples/learning_curve.py
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import certq  # noqa: E402
from certq.solvers.learning import learn  # noqa: E402
from certq.ui.progress import ProgressBar  # noqa: E402
from certq.solvers.value_iteration import solve  # noqa: E402

GAMMA, ALPHA, EXPLORATION = 0.5, 0.4, 0.4
THREE = [[-1.0], [0.0], [1.0]]
TOLERANCE = 1e-3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="mountain_car", help="a catalog model name")
    parser.add_argument("--cells", type=int, default=40, help="cells per state dimension")
    parser.add_argument("--episodes", type=int, default=200_000)
    parser.add_argument("--max-steps", type=int, default=20, help="steps per episode at most")
    parser.add_argument("--batch", type=int, default=1024, help="episodes run together")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("docs/img/learning_curve.png"))
    args = parser.parse_args()

    abst = certq.abstract(certq.load_model(args.model), cells=(args.cells, args.cells),
                          input_values=THREE)
    ref = solve(abst, GAMMA)
    t0 = time.perf_counter()
    sol = learn(abst, GAMMA, alpha=ALPHA, exploration=EXPLORATION, episodes=args.episodes,
                max_steps=args.max_steps, batch=args.batch, seed=args.seed, reference=ref,
                record_every=max(1, args.episodes // 400), progress=ProgressBar("learn"))
    seconds = time.perf_counter() - t0
    h = sol.history
    error = np.maximum(h["error_low"], h["error_high"])
    within = np.flatnonzero(error <= TOLERANCE)
    reached = f"{h['episodes'][within[0]]:,} episodes" if within.size else "not reached"
    print(f"{abst!r}: {sol.iterations:,} updates in {seconds:.1f} s; "
          f"max |q - q*| <= {TOLERANCE:g} after {reached}; final {error[-1]:.2e}, "
          f"gap {h['gap'][-1]:.4f} (fixed point {np.max(ref.q_high - ref.q_low):.4f})")

    fig, ax = plt.subplots(figsize=(7, 4.2))
    episodes = h["episodes"]
    gap = np.where(h["gap"] > 0, h["gap"], np.nan)  # the tables start equal: off a log axis
    ax.plot(episodes, gap, label="max gap  max(q_high - q_low)", color="tab:purple")
    ax.plot(episodes, h["error_low"], label="max |q_low - q_low*|", color="tab:blue")
    ax.plot(episodes, h["error_high"], label="max |q_high - q_high*|", color="tab:red")
    ax.axhline(float(np.max(ref.q_high - ref.q_low)), color="tab:purple", ls=":", lw=1,
               label="gap of the fixed points (solve)")
    ax.axhline(TOLERANCE, color="grey", ls="--", lw=1, label=f"{TOLERANCE:g}")
    ax.set_yscale("log")
    ax.set_xlabel("episodes")
    ax.set_ylabel("max over pairs")
    ax.set_title(f"Algorithm 3 on {args.model}, {args.cells} x {args.cells} x 3, "
                 f"gamma {GAMMA}, alpha {ALPHA}, exploration {EXPLORATION}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
