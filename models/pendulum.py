"""Damped pendulum in continuous time (RK4): brake a swinging pendulum to rest, never over the top.

State (theta, omega): the angle from the hanging rest position (rad) and its rate (rad/s);
input the torque u in [-max_torque, max_torque] (N m). The equation of motion

    theta'' = -(g / l) sin(theta) - b theta' + u / (m l^2)

is integrated over dt by ``substeps`` RK4 steps (certq.Model with dt). The state box is
[-pi, pi] x [-max_speed, max_speed]: theta = +-pi is the upright position, so leaving the box in
theta means swinging over the top, a terminal failure worth ``outside_value``. The goal is rest:
the box [-r, r]^2 around (0, 0) with r = goal_radius. The reward
-(theta^2 + 0.1 omega^2 + 0.01 u^2) charges distance from rest and effort. With the defaults,
the torque (at most 2) is far weaker than gravity (9.81 at theta = pi/2) and the damping is
light, so a controller must brake the swing over many periods; a pendulum passing the bottom
faster than sqrt(4 g / l) = 6.3 rad/s goes over the top unless it brakes.

The angle is not wrapped: wrapping would make the map jump at theta = +-pi, where every
over-approximation would then span the whole angle range.
"""

from __future__ import annotations

import math

import casadi as ca

from certq.model.model import Model


def build(dt: float = 0.05, substeps: int = 4, gravity: float = 9.81, length: float = 1.0,
          mass: float = 1.0, damping: float = 0.1, max_torque: float = 2.0,
          max_speed: float = 8.0, goal_radius: float = 0.2,
          steps_per_transition: int = 1, goal: bool = True, integrator: str = "rk4") -> Model:
    """The damped pendulum.

    Args:
        dt: time step (s); substeps: RK4 steps per time step.
        gravity (m/s^2), length (m), mass (kg): the pendulum.
        damping: b, the viscous damping rate (1/s).
        max_torque: the input box is [-max_torque, max_torque] (N m).
        max_speed: the state box in omega is [-max_speed, max_speed] (rad/s).
        goal_radius: half-width of the goal box around rest (rad and rad/s). At 0.05 the
            goal is about two cells wide in omega on the default 400 x 400 grid and almost
            nothing is certified; 0.2 certifies about 65% of the state box.
        steps_per_transition: time steps per transition of the abstraction, see
            :class:`certq.Model`.
        goal: False leaves the goal out, for a task that names its regions itself
            (``certq.reach_stay``: reach rest and stay there).
        integrator: ``"rk4"`` (the guarantees are about the RK4 map) or ``"validated"``
            (about the ODE's exact solution), see :class:`certq.Model`.
    """
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    theta, omega = x[0], x[1]
    accel = -(gravity / length) * ca.sin(theta) - damping * omega + u / (mass * length ** 2)
    return Model(x, u, ca.vertcat(omega, accel),
                 state_bounds=([-math.pi, -max_speed], [math.pi, max_speed]),
                 input_bounds=([-max_torque], [max_torque]),
                 reward=-(theta ** 2 + 0.1 * omega ** 2 + 0.01 * u ** 2),
                 goal=([-goal_radius, -goal_radius], [goal_radius, goal_radius]) if goal else None,
                 dt=dt, substeps=substeps, integrator=integrator, name="pendulum",
                 steps_per_transition=steps_per_transition,
                 state_names=("angle [rad]", "angular velocity [rad/s]"),
                 input_names=("torque [N m]",))
