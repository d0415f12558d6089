"""Gymnasium MountainCar-v0 under certq's controllers: success rate and episode length.

Certified controllers: ``mountain_car_gym`` (gymnasium's step, bit for bit), jacobian
abstraction, input values -1, 0, 1, solved exactly (``certq.solve``, gamma 0.99), refined as
"low" and "certified", at each grid of ``--grids``. Baseline: Algorithm 2
(``certq.learn_uniform``, alpha 0.4, exploration 0.4, gamma 0.99, episodes of at most 200
steps from uniformly drawn cells) at 40 x 40 and 300 x 300, and its limit, the exact fixed
point of the same centre model (``certq.solve`` on ``enclosure="centre"``). Default budgets:
200,000 episodes at 40 x 40 (converged to 0.02 of the fixed point), 1,000,000 at 300 x 300.
Each controller runs ``--episodes`` episodes ``env.reset(seed=i)``, 200 steps at most, reading
the env's float64 state ``env.unwrapped.state`` (the observation is its float32 rounding; the
certificate is about the true state) and applying the action int(u) + 1. The certified worst
case is ``certq.region_steps`` of the worst-case game's steps over every cell meeting the start
region x in [-0.6, -0.4], v = 0 ("none" if one of them is not certified).

    python examples/gym_evaluation.py [--out DIR] [--grids 300 600 1000 1500] [--episodes 1000]

About 4 to 7 minutes at the default size on a 2-core machine.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import gymnasium
import numpy as np
from _common import THREE, log, parser, write_table

import certq

GAMMA, ALPHA, EXPLORATION = 0.99, 0.4, 0.4
START_LO, START_HI = [-0.6, 0.0], [-0.4, 0.0]
REFERENCE = "optimum ~97.7; best closed-form policy ~105.6; tabular Q-learning 114-148"


def episodes(controller: Callable[[np.ndarray], np.ndarray], n: int) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """Lengths and successes of ``n`` seeded MountainCar-v0 episodes."""
    env = gymnasium.make("MountainCar-v0")
    lengths, success = np.zeros(n, np.int64), np.zeros(n, bool)
    for i in range(n):
        env.reset(seed=i)
        done = False
        while not done:
            u = controller(np.array(env.unwrapped.state, float))
            _, _, terminated, truncated, _ = env.step(int(u[0]) + 1)
            lengths[i] += 1
            done = terminated or truncated
        success[i] = terminated
    env.close()
    return lengths, success


def row(label: str, kind: str, seconds: float, ctrl: Callable, n: int, bound: str) -> list:
    """One table row: success rate, mean length over all and over successful episodes."""
    lengths, success = episodes(ctrl, n)
    log(f"{label} {kind}: {success.mean():.1%} reach the goal, mean {lengths.mean():.1f} steps")
    return [label, kind, f"{seconds:.1f}", f"{success.mean():.1%}", float(lengths.mean()),
            float(lengths[success].mean()) if success.any() else "-",
            int(lengths[success].max()) if success.any() else "-", bound]


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--grids", type=int, nargs="+", default=[300, 600, 1000, 1500])
    p.add_argument("--baseline-grids", type=int, nargs="*", default=[40, 300])
    p.add_argument("--baseline-episodes", type=int, nargs="+", default=[200_000, 1_000_000],
                   help="learning episodes per baseline grid (one value: every grid)")
    p.add_argument("--episodes", type=int, default=1000, help="gymnasium episodes per controller")
    args = p.parse_args()
    model = certq.load_model("mountain_car_gym")
    rows = []
    for n in args.grids:
        t0 = time.perf_counter()
        abst = certq.abstract(model, cells=(n, n), input_values=THREE)
        sol = certq.solve(abst, GAMMA)
        seconds = time.perf_counter() - t0
        worst = certq.region_steps(abst, sol.history["steps_low"], START_LO, START_HI)
        bound = "none" if worst < 0 else str(int(worst))
        for kind in ("low", "certified"):
            rows.append(row(f"certified {n} x {n}", kind, seconds, sol.controller(kind),
                            args.episodes, bound))
    budgets = args.baseline_episodes * len(args.baseline_grids) \
        if len(args.baseline_episodes) == 1 else args.baseline_episodes
    for n, budget in zip(args.baseline_grids, budgets, strict=True):
        t0 = time.perf_counter()
        sol = certq.learn_uniform(model, cells=(n, n), input_values=THREE, gamma=GAMMA,
                                  alpha=ALPHA, exploration=EXPLORATION,
                                  episodes=budget, max_steps=200, batch=1024,
                                  seed=args.seed)
        rows.append(row(f"Algorithm 2, {n} x {n}, {budget:,} episodes", "low",
                        time.perf_counter() - t0, sol.controller("low"), args.episodes,
                        "none (not sound)"))
        t0 = time.perf_counter()
        limit = certq.solve(certq.abstract(model, cells=(n, n), input_values=THREE,
                                           enclosure="centre"), GAMMA)
        rows.append(row(f"Algorithm 2's fixed point, {n} x {n}", "low", time.perf_counter() - t0,
                        limit.controller("low"), args.episodes, "none (not sound)"))
    write_table(args.out, "gym_mountain_car",
                ["controller", "refinement", "build + solve / learn s", "success",
                 "mean length (all)", "mean length (successes)", "max length",
                 "certified worst case, start region"], rows)
    log(f"reference figures: {REFERENCE}")


if __name__ == "__main__":
    main()
