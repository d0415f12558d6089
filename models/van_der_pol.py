"""Van der Pol oscillator of the paper, Euler-discretised: steer to a small box at the origin.

State (x, v), input u in [-1, 1] (the paper uses the input values -1, 0, 1). The map is the
paper's explicit Euler step with tau = 0.01 and zeta = 2:

    x' = x + tau v
    v' = v + tau (zeta (1 - x^2) v - x + u)

on the state box [-2, 2] x [-3, 3]. The reward -(x^2 + v^2) charges the squared distance to the
origin at every step, and the goal, absorbing with value 0, is the box [-r, r]^2 with
r = goal_radius (the paper's episodes stop at the origin's cell and count a success inside a
small circle; the box holds the circle of radius r and its corners lie a little beyond).
"""

from __future__ import annotations

import casadi as ca

from certq.model.model import Model

DEFAULTS = {"options": {"steps_per_transition": 20}}
"""``certq certify van_der_pol``: one transition is 20 Euler steps (0.2 s). One step of 0.01 s
moves a state far less than a cell of a 400 x 400 grid, so almost every successor set holds its
own cell, and the pessimistic game may stay there forever: nothing is certified. With 20 steps
the defaults certify about 70% of the state box."""


def build(tau: float = 0.01, zeta: float = 2.0, goal_radius: float = 0.1,
          steps_per_transition: int = 1) -> Model:
    """The paper's Van der Pol oscillator.

    Args:
        tau: the Euler time step (the paper: 0.01).
        zeta: the damping parameter (the paper: 2).
        goal_radius: half-width of the goal box around the origin.
        steps_per_transition: Euler steps per transition of the abstraction (the paper: 1;
            ``DEFAULTS``: 20), see :class:`certq.Model`.
    """
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    pos, vel = x[0], x[1]
    dynamics = ca.vertcat(pos + tau * vel,
                          vel + tau * (zeta * (1 - pos ** 2) * vel - pos + u))
    return Model(x, u, dynamics,
                 state_bounds=([-2.0, -3.0], [2.0, 3.0]),
                 input_bounds=([-1.0], [1.0]),
                 reward=-(pos ** 2 + vel ** 2),
                 goal=([-goal_radius, -goal_radius], [goal_radius, goal_radius]),
                 name="van_der_pol", steps_per_transition=steps_per_transition,
                 state_names=("x", "v"),
                 input_names=("u",))
