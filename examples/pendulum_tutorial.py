"""Damped pendulum with a torque input: bring a swing to rest between two end stops.

The model of docs/tutorial.md. State (theta, omega): the angle from the hanging position (rad)
and the angular rate (rad/s). Input: the torque u at the pivot (N m). Equation of motion:

    theta'' = -(g / l) sin(theta) - b theta' + u / (m l^2)

integrated over dt by RK4. End stops at theta = +-max_angle: touching one ends the run as a
failure, so the state box is [-max_angle, max_angle] x [-max_speed, max_speed]. The goal is
"at rest": |theta| <= goal_radius and |omega| <= goal_radius. The reward is minus a quadratic
cost, -(q_angle theta^2 + q_speed omega^2 + r_torque u^2), charged every step until the goal.
"""

import casadi as ca

import certq


def build(dt=0.1, substeps=4, gravity=9.81, length=1.0, mass=1.0, damping=0.5,
          max_torque=4.0, max_angle=1.0, max_speed=4.0, goal_radius=0.2,
          q_angle=1.0, q_speed=0.1, r_torque=0.01):
    """The pendulum as a certq.Model; every physical constant is an option."""
    theta = ca.SX.sym("theta")
    omega = ca.SX.sym("omega")
    torque = ca.SX.sym("torque")
    x = ca.vertcat(theta, omega)
    accel = -(gravity / length) * ca.sin(theta) - damping * omega \
        + torque / (mass * length ** 2)
    return certq.Model(
        x, torque,
        dynamics=ca.vertcat(omega, accel),             # dx/dt, because dt is given
        dt=dt, substeps=substeps,                      # RK4 steps per time step
        state_bounds=([-max_angle, -max_speed], [max_angle, max_speed]),
        input_bounds=([-max_torque], [max_torque]),
        reward=-(q_angle * theta ** 2 + q_speed * omega ** 2 + r_torque * torque ** 2),
        goal=([-goal_radius, -goal_radius], [goal_radius, goal_radius]),
        name="pendulum_tutorial",
    )
