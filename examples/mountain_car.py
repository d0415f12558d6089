"""Certify gymnasium's mountain car on certq's defaults, then drive MountainCar-v0 with it.

Certifies the bundled ``mountain_car_gym`` model (gymnasium's step, bit for bit) on the
defaults of ``certq.certify`` (400 x 400 cells, the forces -1, 0 and 1, gamma 0.99), prints the
summary, saves the certificate folder, and, if gymnasium is installed, runs 100 seeded episodes
of ``MountainCar-v0`` (seeds 0 to 99, gymnasium's 200-step limit) under the "low" controller.

    PYTHONPATH=. python examples/mountain_car.py [--out certificates/mountain_car_gym]

The policy reads the environment's float64 state (``env.unwrapped.state``), the state the
model and the certificate are about, not gymnasium's float32 rounding of it.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import certq

START = ([-0.6, 0.0], [-0.4, 0.0])
"""Gymnasium's start states: position uniform in [-0.6, -0.4], velocity 0."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("certificates/mountain_car_gym"),
                        help="certificate folder")
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()

    model = certq.load_model("mountain_car_gym")
    cert = certq.certify(model, start=START)
    print(cert.summary())
    cert.save(args.out)
    print(f"\nCertificate written to {args.out}/")

    if importlib.util.find_spec("gymnasium") is None:
        print("gymnasium is not installed (pip install -e '.[gym]'): no episodes run")
        return
    from certq.ui.gym import GymPolicy, run_episodes

    policy = GymPolicy(cert.solution.controller("low"))
    stats = run_episodes(policy, "MountainCar-v0", episodes=args.episodes, seed=0)
    print(f"MountainCar-v0, {args.episodes} episodes (seeds 0 to {args.episodes - 1}): "
          f"success rate {stats.success_rate:.0%}, mean length {stats.mean_length:.1f} steps, "
          f"longest {stats.lengths.max()} (certified from the start states: at most "
          f"{cert.start_steps:.0f})")


if __name__ == "__main__":
    main()
