"""Gymnasium's MountainCar-v0, step for step: clipped velocity and position, inelastic left wall.

State (position, velocity) in gymnasium's observation order, input the force a = action - 1
in {-1, 0, 1} (the box is [-1, 1]; use ``input_values=INPUT_VALUES`` to abstract the three
actions only). One step, as in ``gymnasium.envs.classic_control.MountainCarEnv.step``:

    v' = clip(v + 0.001 a - 0.0025 cos(3 x), -0.07, 0.07)
    x' = clip(x + v', -1.2, 0.6)
    v' = 0 if x' == -1.2 and v' < 0

The sum in v' is taken in gymnasium's order, v + (0.001 a + cos(3 x) (-0.0025)), so that the
floating-point results agree bit for bit. The episode terminates when x' >= 0.5 and
v' >= goal_velocity: the goal box [0.5, 0.6] x [goal_velocity, 0.07], which is exact because the
clipping keeps x' <= 0.6 and v' <= 0.07. Reward -1 per step. Gymnasium's 200-step time limit is
not part of the model. Gymnasium's observations are float32; its internal state, which this
model reproduces, is float64.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from certq.model.model import Model

ACTIONS_TO_INPUT: tuple[float, ...] = (-1.0, 0.0, 1.0)
"""The model input for each gymnasium action: ``ACTIONS_TO_INPUT[action]``."""

INPUT_VALUES: np.ndarray = np.array(ACTIONS_TO_INPUT)[:, None]
"""The three inputs as an ``input_values`` array of shape (3, 1), in action order."""

MIN_POSITION, MAX_POSITION, MAX_SPEED = -1.2, 0.6, 0.07
FORCE, GRAVITY, GOAL_POSITION = 0.001, 0.0025, 0.5


def input_to_action(u: float | np.ndarray) -> int:
    """The gymnasium action (0, 1 or 2) that applies the model input u (-1, 0 or 1).

    Any other input has no action: gymnasium cannot apply it, so a controller certified with
    it would not be the one that runs. Raises ValueError then.
    """
    values = np.asarray(u, float).reshape(-1)
    if values.shape != (1,) or values[0] not in ACTIONS_TO_INPUT:
        raise ValueError(f"MountainCar-v0 applies only the inputs {ACTIONS_TO_INPUT}, got {u!r}")
    return ACTIONS_TO_INPUT.index(float(values[0]))


def build(goal_velocity: float = 0.0) -> Model:
    """Gymnasium's MountainCar-v0.

    Args:
        goal_velocity: the least velocity at which reaching position 0.5 terminates, as
            ``gymnasium.make("MountainCar-v0", goal_velocity=...)`` (default 0).
    """
    x = ca.SX.sym("x", 2)
    a = ca.SX.sym("a")
    position, velocity = x[0], x[1]
    v1 = velocity + (FORCE * a + ca.cos(3 * position) * (-GRAVITY))
    v1 = ca.fmin(ca.fmax(v1, -MAX_SPEED), MAX_SPEED)
    x1 = ca.fmin(ca.fmax(position + v1, MIN_POSITION), MAX_POSITION)
    v1 = ca.if_else(ca.logic_and(x1 == MIN_POSITION, v1 < 0), 0, v1)
    return Model(x, a, ca.vertcat(x1, v1),
                 state_bounds=([MIN_POSITION, -MAX_SPEED], [MAX_POSITION, MAX_SPEED]),
                 input_bounds=([-1.0], [1.0]),
                 reward=-1.0,
                 goal=([GOAL_POSITION, goal_velocity], [MAX_POSITION, MAX_SPEED]),
                 name="mountain_car_gym",
                 state_names=("position", "velocity (per step)"),
                 input_names=("force",))
