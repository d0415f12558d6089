"""certq controllers run directly on gymnasium's MountainCar-v0."""

from __future__ import annotations

import numpy as np
import pytest

import certq
import certq.ui.gym
from certq.ui.gym import GymPolicy, mountain_car_action, run_episodes

gymnasium = pytest.importorskip("gymnasium")


def test_action_mapping() -> None:
    assert [mountain_car_action(np.array([u])) for u in (-1.0, 0.0, 1.0)] == [0, 1, 2]


def test_certified_controller_solves_seeded_episodes() -> None:
    model = certq.load_model("mountain_car_gym")
    abst = certq.abstract(model, cells=(300, 300), input_values=[[-1.0], [0.0], [1.0]])
    policy = GymPolicy(certq.solve(abst, gamma=0.99).controller("low"))
    stats = run_episodes(policy, episodes=20, seed=7)
    assert stats.success_rate == 1.0
    assert stats.lengths.max() < 200
    np.testing.assert_array_equal(stats.returns, -stats.lengths)


def test_true_state_is_read_from_the_environment() -> None:
    env = gymnasium.make("MountainCar-v0")
    obs, _ = env.reset(seed=0)
    env.unwrapped.state = np.array([-1.2, 0.0])
    assert float(np.float32(-1.2)) < -1.2  # the float32 observation lies outside the box
    np.testing.assert_array_equal(certq.ui.gym.true_state(np.float32([-1.2, 0.0]), env), [-1.2, 0.0])
    np.testing.assert_array_equal(certq.ui.gym.true_state(obs, None), obs.astype(float))


def test_outside_the_box_is_an_error() -> None:
    model = certq.load_model("mountain_car_gym")
    abst = certq.abstract(model, cells=(20, 20), input_values=[[-1.0], [0.0], [1.0]])
    policy = GymPolicy(certq.solve(abst, gamma=0.9).controller("low"))
    with pytest.raises(ValueError, match="outside"):
        policy(np.array([2.0, 0.0]))
