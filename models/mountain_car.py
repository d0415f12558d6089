"""Mountain car of the paper (Eq. 40): reach position 0.6 in minimum time, no clipping.

State (position x1, velocity x2), input v (force, continuous in [-1, 1]; the paper also uses
a few input values). The map is the paper's Eq. 40 as written:

    x1' = x1 + x2
    x2' = x2 + force * v - gravity * cos(3 x1)

with no clipping of either coordinate, unlike gymnasium (see ``mountain_car_gym``). The state
box is [-1.2, 0.6] x [-0.07, 0.07] and the reward -1 per step, so the value of a state is
-(1 - gamma^T) / (1 - gamma) for T steps to the goal. The goal "position >= goal_position" is
the box [goal_position, 1.0] x [-1, 1]: it reaches beyond the state box, where the car arrives
from inside (from the box, x1' <= 0.67 and |x2'| < 0.08), so every successor with position at
least goal_position counts as reaching the goal rather than as leaving the box.
"""

from __future__ import annotations

import casadi as ca

from certq.model.model import Model


def build(goal_position: float = 0.6, force: float = 0.001, gravity: float = 0.0025) -> Model:
    """The paper's mountain car.

    Args:
        goal_position: the goal is every position at least this (the paper: 0.6, the right
            end of the state box).
        force: velocity gained per step and unit of input (the paper: 0.001).
        gravity: the slope term's coefficient (the paper: 0.0025).
    """
    x = ca.SX.sym("x", 2)
    v = ca.SX.sym("v")
    position, velocity = x[0], x[1]
    dynamics = ca.vertcat(position + velocity,
                          velocity + force * v - gravity * ca.cos(3 * position))
    return Model(x, v, dynamics,
                 state_bounds=([-1.2, -0.07], [0.6, 0.07]),
                 input_bounds=([-1.0], [1.0]),
                 reward=-1.0,
                 goal=([goal_position, -1.0], [1.0, 1.0]),
                 name="mountain_car",
                 state_names=("position", "velocity (per step)"),
                 input_names=("force",))
