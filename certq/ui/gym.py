"""Run a certq controller on a gymnasium environment (gymnasium is an optional dependency).

The wrapper maps the environment to the model's state and the controller's input value to the
environment's action. For MountainCar-v0 the state is (position, velocity) and the force
u in {-1, 0, 1} is the action u + 1. gymnasium rounds observations to float32 (-1.2 becomes
-1.2000000477, outside the box), while a certificate speaks of the true state, so the state is
read from the environment itself (``env.unwrapped.state``, float64) where it has one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


def mountain_car_action(u: np.ndarray) -> int:
    """MountainCar-v0's discrete action for a force in {-1, 0, 1}."""
    return int(round(float(np.asarray(u).reshape(-1)[0]))) + 1


@dataclass(frozen=True)
class EpisodeStats:
    """Outcome of seeded episodes: one entry per episode."""

    lengths: np.ndarray  # steps taken (the limit where the goal was not reached)
    returns: np.ndarray
    success: np.ndarray  # terminated (reached the goal) before truncation

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.success))

    @property
    def mean_length(self) -> float:
        """Mean episode length over all episodes (failures count at the step limit)."""
        return float(np.mean(self.lengths))


def true_state(observation: np.ndarray, env: object | None) -> np.ndarray:
    """The environment's own float64 state if it keeps one, else the observation."""
    state = getattr(getattr(env, "unwrapped", None), "state", None)
    return np.asarray(observation if state is None else state, float)


class GymPolicy:
    """A certq controller as a gymnasium policy: ``policy(observation, env) -> action``.

    A controller with memory (a task's :class:`certq.solution.TaskController`) keeps its
    automaton's state here between steps; :meth:`reset` starts an episode from the automaton's
    initial state (``run_episodes`` calls it after each ``env.reset``)."""

    def __init__(self, controller: Callable,
                 action_of: Callable[[np.ndarray], object] = mountain_car_action,
                 state_of: Callable[[np.ndarray, object], np.ndarray] = true_state) -> None:
        self.controller = controller
        self.action_of = action_of
        self.state_of = state_of
        self.memory: int | None = None
        self.reset()

    def reset(self) -> None:
        """Start an episode: the automaton's initial state, for a controller with memory."""
        automaton = getattr(self.controller, "automaton", None)
        self.memory = None if automaton is None else int(automaton.initial)

    def __call__(self, observation: np.ndarray, env: object | None = None) -> object:
        state = self.state_of(observation, env)
        if self.memory is None:
            u = self.controller(state)
        else:
            u, memory = self.controller(state, self.memory)
            self.memory = int(memory)
        if np.any(np.isnan(u)):
            raise ValueError(f"the controller has no input for the state {state.tolist()} "
                             f"(outside the certified state box, or a task done or not won)")
        return self.action_of(u)


def run_episodes(policy: GymPolicy, env_id: str = "MountainCar-v0", episodes: int = 1000,
                 seed: int = 0, max_steps: int | None = None) -> EpisodeStats:
    """Episodes with ``env.reset(seed=seed + i)``; the environment's own step limit applies."""
    import gymnasium

    env = gymnasium.make(env_id, max_episode_steps=max_steps) if max_steps else \
        gymnasium.make(env_id)
    lengths, returns, success = [], [], []
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            policy.reset()
            total, steps, terminated, truncated = 0.0, 0, False, False
            while not (terminated or truncated):
                obs, reward, terminated, truncated, _ = env.step(policy(obs, env))
                total += float(reward)
                steps += 1
            lengths.append(steps)
            returns.append(total)
            success.append(bool(terminated))
    finally:
        env.close()
    return EpisodeStats(np.array(lengths), np.array(returns), np.array(success))
