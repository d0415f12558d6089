"""Acceptance: the refined controller drives gymnasium's MountainCar-v0 to the goal.

The abstraction is the gym variant (``mountain_car_gym``, bit-for-bit gymnasium's step) with
the three inputs u in {-1, 0, 1}, applied as the action int(u) + 1. The controller reads
gymnasium's internal float64 state (``env.unwrapped.state``), which is the state the
certificate is about; the float32 observation is a rounding of it.

The game solver's ``steps_low`` is a reach certificate for the refined "low" and "certified"
controllers (they pick a pair that attains the cell's worst-case time): from every state of a
cell the goal is reached within that many steps. The test checks it episode by episode.

Run as a script for the table of docs/results-gym.md::

    OMP_NUM_THREADS=1 PYTHONPATH=. python tests/test_gym_closed_loop.py
"""

from __future__ import annotations

import time

import numpy as np
import pytest

import certq
from certq.model.catalog import load_model
from certq.solution.simulation import simulate
from certq.solution.tables import Solution
from certq.solvers import solve

gym = pytest.importorskip("gymnasium")

THREE = [[-1.0], [0.0], [1.0]]
GAMMA = 0.99
FAST_GRID, FINEST_GRID = (300, 300), (2000, 2000)
GRIDS = [(200, 200), (300, 300), (300, 900), (600, 600), (700, 1400), (1000, 1000), (1500, 1500),
         FINEST_GRID]


def solution(cells: tuple[int, int]) -> Solution:
    model = load_model("mountain_car_gym")
    return solve(certq.abstract(model, cells=list(cells), input_values=THREE), GAMMA)


def episodes(controller, seeds: range) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start states, lengths and successes of seeded MountainCar-v0 episodes (200 steps)."""
    env = gym.make("MountainCar-v0")
    starts, lengths, success = [], [], []
    for seed in seeds:
        env.reset(seed=seed)
        starts.append(np.array(env.unwrapped.state, float))
        done, t = False, 0
        while not done:
            u = controller(np.array(env.unwrapped.state, float))
            _, _, terminated, truncated, _ = env.step(int(u[0]) + 1)
            t += 1
            done = terminated or truncated
        lengths.append(t)
        success.append(terminated)
    env.close()
    return np.array(starts), np.array(lengths), np.array(success)


def check(sol: Solution, kind: str, seeds: range) -> np.ndarray:
    """Every episode reaches the goal, as certq.simulate predicts and within the certificate."""
    ctrl = sol.controller(kind)
    starts, lengths, success = episodes(ctrl, seeds)
    assert success.all(), f"{kind}: {np.sum(~success)} of {len(seeds)} episodes failed"
    runs = simulate(sol.abstraction.model, ctrl, starts, steps=200)
    np.testing.assert_array_equal(runs.steps_to_goal, lengths)
    bound = sol.history["steps_low"][sol.abstraction.cell_of(starts)]
    assert np.all(bound >= 0) and np.all(lengths <= bound)
    return lengths


@pytest.fixture(scope="module")
def fast():
    return solution(FAST_GRID)


@pytest.mark.parametrize("kind", ["low", "certified"])
def test_hundred_episodes(fast, kind):
    lengths = check(fast, kind, range(100))
    assert lengths.mean() < 175 and lengths.max() <= all_starts_bound(fast)


@pytest.mark.slow
def test_thousand_episodes_at_the_finest_grid():
    sol = solution(FINEST_GRID)
    low = check(sol, "low", range(1000))
    certified = check(sol, "certified", range(1000))
    assert certified.mean() <= 105 and low.mean() <= 105  # anchors: optimum 97.7, formula 105.6
    assert certified.mean() <= low.mean()
    assert 0 <= all_starts_bound(sol) <= 110


def all_starts_bound(sol: Solution) -> int:
    """The certified worst case over every gym start x in [-0.6, -0.4], v = 0 (-1: none):
    the largest ``steps_low`` of the cells the controller looks up for them."""
    grid = sol.abstraction.grid
    (i0, j), (i1, _) = grid.locate(np.array([[-0.6, 0.0], [-0.4, 0.0]]))
    cells = np.ravel_multi_index((np.arange(i0, i1 + 1), np.full(i1 - i0 + 1, j)), grid.shape)
    steps = sol.history["steps_low"][cells]
    return -1 if np.any(steps < 0) else int(steps.max())


def main() -> None:
    """Print the table of docs/results-gym.md: 1000 seeded episodes per grid and kind."""
    print("| cells (position x velocity) | transitions | build + solve s | kind | reached "
          "| mean steps | max steps | certified worst case, every start |")
    print("|---|---:|---:|---|---:|---:|---:|---:|")
    for cells in GRIDS:
        t0 = time.perf_counter()
        sol = solution(cells)
        seconds = time.perf_counter() - t0
        bound = all_starts_bound(sol)
        for kind in ("low", "certified"):
            _, lengths, success = episodes(sol.controller(kind), range(1000))
            done = lengths[success]
            print(f"| {cells[0]} x {cells[1]} | {sol.abstraction.n_transitions:,} | "
                  f"{seconds:.1f} | {kind} | {success.mean():.1%} | "
                  f"{done.mean() if done.size else float('nan'):.1f} | "
                  f"{done.max() if done.size else '-'} | {bound if bound >= 0 else 'none'} |",
                  flush=True)


if __name__ == "__main__":
    main()
