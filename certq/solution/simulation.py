"""Closed-loop runs of the true model (``Model.step``, not the abstraction) under a controller.

Each state is classified as in docs/abstraction.md before an input is applied: in the state box
and an avoid box (stop, ``entered_avoid``), in the goal (stop, ``reached_goal``), outside the
box or not a real point (stop, ``left_box``); otherwise the controller's input is applied.
A run also stops after ``steps`` inputs. Many starts run together, vectorised over the batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from certq._checks import check_count, check_instance
from certq.model import Model


@dataclass(frozen=True)
class Trajectory:
    """One closed-loop run of T steps."""

    states: np.ndarray  # (T + 1, n)
    inputs: np.ndarray  # (T, m)
    rewards: np.ndarray  # (T,)
    reached_goal: bool
    steps_to_goal: int | None  # T when the goal was reached
    left_box: bool
    entered_avoid: bool


@dataclass(frozen=True)
class BatchTrajectory:
    """N closed-loop runs side by side; entries after a run has stopped are NaN."""

    states: np.ndarray  # (steps + 1, N, n)
    inputs: np.ndarray  # (steps, N, m)
    rewards: np.ndarray  # (steps, N)
    lengths: np.ndarray  # (N,) inputs applied
    reached_goal: np.ndarray  # (N,) bool
    left_box: np.ndarray
    entered_avoid: np.ndarray

    @property
    def steps_to_goal(self) -> np.ndarray:
        """(N,) steps to the goal, -1 where it was not reached."""
        return np.where(self.reached_goal, self.lengths, -1)

    @property
    def returns(self) -> np.ndarray:
        """(N,) sum of the rewards of each run."""
        return np.nansum(self.rewards, axis=0)

    def __len__(self) -> int:
        return int(self.lengths.size)

    def __getitem__(self, i: int) -> Trajectory:
        t = int(self.lengths[i])
        reached = bool(self.reached_goal[i])
        return Trajectory(self.states[:t + 1, i].copy(), self.inputs[:t, i].copy(),
                          self.rewards[:t, i].copy(), reached, t if reached else None,
                          bool(self.left_box[i]), bool(self.entered_avoid[i]))


def simulate(model: Model, controller: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
             steps: int = 200) -> Trajectory | BatchTrajectory:
    """Run the true model from ``x0`` under ``controller`` (states (N, n) -> inputs (N, m)).

    ``x0`` of shape (n,) gives a :class:`Trajectory`; (N, n) gives a :class:`BatchTrajectory`
    of N runs simulated together (``batch[i]`` is the i-th as a Trajectory).
    """
    check_instance(model, Model, "model")
    steps = check_count(steps, "steps", 0)
    x0 = np.asarray(x0, float)
    if x0.ndim not in (1, 2) or x0.shape[-1] != model.n:
        raise ValueError(f"x0 must have shape ({model.n},) or (N, {model.n}), got {x0.shape}")
    X = x0.reshape(-1, model.n)
    N = len(X)
    states = np.full((steps + 1, N, model.n), np.nan)
    inputs = np.full((steps, N, model.m), np.nan)
    rewards = np.full((steps, N), np.nan)
    lengths = np.zeros(N, np.int64)
    goal = np.zeros(N, bool)
    left = np.zeros(N, bool)
    avoid = np.zeros(N, bool)
    states[0] = X
    active = np.arange(N)
    for t in range(steps + 1):
        x = states[t, active]
        inside = model.in_domain(x)
        hit_avoid = inside & model.in_avoid(x)
        hit_goal = ~hit_avoid & model.in_goal(x)
        out = ~hit_avoid & ~hit_goal & ~inside
        avoid[active[hit_avoid]] = True
        goal[active[hit_goal]] = True
        left[active[out]] = True
        keep = ~(hit_avoid | hit_goal | out)
        active, x = active[keep], x[keep]
        if t == steps or active.size == 0:
            break
        u = np.asarray(controller(x), float).reshape(len(x), model.m)
        inputs[t, active] = u
        rewards[t, active] = model.reward_at(x, u)
        states[t + 1, active] = model.step(x, u)
        lengths[active] += 1
    batch = BatchTrajectory(states, inputs, rewards, lengths, goal, left, avoid)
    return batch[0] if x0.ndim == 1 else batch
