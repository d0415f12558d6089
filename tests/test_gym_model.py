"""models/mountain_car_gym.py against gymnasium's own MountainCar-v0, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from certq.models import mountain_car_gym
from certq.models.mountain_car_gym import ACTIONS_TO_INPUT, INPUT_VALUES, input_to_action

gym = pytest.importorskip("gymnasium")

MIN_X, MAX_X, MAX_V = -1.2, 0.6, 0.07


def _states(rng: np.random.Generator) -> np.ndarray:
    """Random states of the box plus the places where gymnasium's branches switch."""
    uniform = np.column_stack([rng.uniform(MIN_X, MAX_X, 10_000),
                               rng.uniform(-MAX_V, MAX_V, 10_000)])
    corners = np.array([[x, v] for x in (MIN_X, MAX_X, 0.5, -0.5236)
                        for v in (-MAX_V, 0.0, MAX_V)])
    # at the left wall, moving left (clip to -1.2 and stop) or barely right
    wall = np.column_stack([rng.uniform(MIN_X, MIN_X + 0.08, 1000),
                            rng.uniform(-MAX_V, 0.005, 1000)])
    # at the speed limits, where v + 0.001 a - 0.0025 cos(3 x) is clipped
    fast = np.column_stack([rng.uniform(MIN_X, MAX_X, 1000),
                            rng.choice([-1, 1], 1000) * rng.uniform(0.066, MAX_V, 1000)])
    # around the goal line x' = 0.5 with small velocities of both signs, and at the right end
    goal = np.column_stack([rng.uniform(0.42, MAX_X, 1000), rng.uniform(-0.01, 0.01, 1000)])
    return np.vstack([uniform, corners, wall, fast, goal])


def _gym_steps(env: object, states: np.ndarray, action: int) -> tuple[np.ndarray, np.ndarray]:
    """Gymnasium's next internal state (float64) and termination flag for each state."""
    out = np.empty_like(states)
    terminated = np.empty(len(states), bool)
    for i, s in enumerate(states):
        env.unwrapped.state = np.array(s)
        _, reward, terminated[i], _, _ = env.step(action)
        assert reward == -1.0
        out[i] = env.unwrapped.state
    return out, terminated


@pytest.fixture(scope="module")
def env() -> object:
    env = gym.make("MountainCar-v0")
    env.reset(seed=0)
    yield env
    env.close()


@pytest.mark.parametrize("action", [0, 1, 2])
def test_step_and_termination_equal_gymnasium_bitwise(env: object, action: int) -> None:
    model = mountain_car_gym.build()
    states = _states(np.random.default_rng(action))
    expected, terminated = _gym_steps(env, states, action)
    got = model.step(states, np.full((len(states), 1), ACTIONS_TO_INPUT[action]))
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(model.in_goal(got), terminated)
    # the special cases were exercised: wall stops, speed clipping, both termination outcomes
    assert np.any((got[:, 0] == MIN_X) & (got[:, 1] == 0.0))
    assert np.any(np.abs(got[:, 1]) == MAX_V)
    assert 0 < terminated.sum() < len(states)


def test_goal_velocity_option_matches_gymnasium() -> None:
    env = gym.make("MountainCar-v0", goal_velocity=0.02)
    env.reset(seed=0)
    model = mountain_car_gym.build(goal_velocity=0.02)
    rng = np.random.default_rng(7)
    states = np.column_stack([rng.uniform(0.42, MAX_X, 2000), rng.uniform(-0.01, 0.04, 2000)])
    expected, terminated = _gym_steps(env, states, 2)
    got = model.step(states, np.full((len(states), 1), 1.0))
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(model.in_goal(got), terminated)
    assert 0 < terminated.sum() < len(states)
    env.close()


def test_the_model_boxes_are_gymnasiums(env: object) -> None:
    """The float64 constants of the step; the observation space holds their float32 roundings."""
    car = env.unwrapped
    model = mountain_car_gym.build()
    np.testing.assert_array_equal(model.state_bounds[0], [car.min_position, -car.max_speed])
    np.testing.assert_array_equal(model.state_bounds[1], [car.max_position, car.max_speed])
    np.testing.assert_array_equal(model.goal[0], [car.goal_position, car.goal_velocity])
    np.testing.assert_array_equal(model.goal[1], [car.max_position, car.max_speed])
    np.testing.assert_array_equal(model.input_bounds[0], [-1.0])
    np.testing.assert_array_equal(model.input_bounds[1], [1.0])


def test_actions_and_inputs_correspond() -> None:
    assert [input_to_action(u) for u in ACTIONS_TO_INPUT] == [0, 1, 2]
    assert input_to_action(np.array([1.0])) == 2
    np.testing.assert_array_equal(INPUT_VALUES, [[-1.0], [0.0], [1.0]])
    for bad in (0.5, -1.0000001, np.array([1.0, 0.0]), np.nan):
        with pytest.raises(ValueError, match="applies only the inputs"):
            input_to_action(bad)
