"""Kinematic bicycle (a car-like unicycle) in continuous time: reach a parking box around a wall.

State (px, py, psi): position (m) and heading (rad); inputs (v, delta): speed (m/s) and front
steering angle (rad). The kinematic bicycle model with the slip angle beta at the centre of
mass, lf and lr the distances from it to the front and rear axles:

    beta  = atan(lr tan(delta) / (lf + lr))
    px'   = v cos(psi + beta)
    py'   = v sin(psi + beta)
    psi'  = v cos(beta) tan(delta) / (lf + lr)

integrated over dt by ``substeps`` RK4 steps. The state box is [0, 10]^2 x [-pi, pi], the input
box [-max_speed, max_speed] x [-max_steer, max_steer]. The heading is not wrapped: turning past
+-pi leaves the box. The goal (reached in any heading) and the obstacle (an avoid box, in any
heading) are rectangles in the plane; the default wall [4, 5] x [0, 6] stands between the lower
left and the goal at the upper right. Reward -1 per step: minimum time.
"""

from __future__ import annotations

import math

import casadi as ca

from certq.model.model import Model

Rectangle = tuple[tuple[float, float], tuple[float, float]]


def build(dt: float = 0.3, substeps: int = 4, lf: float = 0.5, lr: float = 0.5,
          max_speed: float = 1.0, max_steer: float = 0.5,
          goal: Rectangle = ((8.5, 8.5), (9.5, 9.5)),
          obstacle: Rectangle = ((4.0, 0.0), (5.0, 6.0)), integrator: str = "rk4") -> Model:
    """The kinematic bicycle.

    Args:
        dt: time step (s); substeps: RK4 steps per time step.
        lf, lr: distances from the centre of mass to the front and rear axles (m).
        max_speed: speeds range over [-max_speed, max_speed] (m/s).
        max_steer: steering angles range over [-max_steer, max_steer] (rad, below pi/2).
        goal, obstacle: ((x_lo, y_lo), (x_hi, y_hi)) rectangles in the plane.
        integrator: ``"rk4"`` (the guarantees are about the RK4 map) or ``"validated"``
            (about the ODE's exact solution), see :class:`certq.Model`.
    """
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 2)
    psi, v, delta = x[2], u[0], u[1]
    beta = ca.atan(lr * ca.tan(delta) / (lf + lr))
    rhs = ca.vertcat(v * ca.cos(psi + beta),
                     v * ca.sin(psi + beta),
                     v * ca.cos(beta) * ca.tan(delta) / (lf + lr))
    (gx_lo, gy_lo), (gx_hi, gy_hi) = goal
    (ox_lo, oy_lo), (ox_hi, oy_hi) = obstacle
    return Model(x, u, rhs,
                 state_bounds=([0.0, 0.0, -math.pi], [10.0, 10.0, math.pi]),
                 input_bounds=([-max_speed, -max_steer], [max_speed, max_steer]),
                 reward=-1.0,
                 goal=([gx_lo, gy_lo, -math.pi], [gx_hi, gy_hi, math.pi]),
                 avoid=[([ox_lo, oy_lo, -math.pi], [ox_hi, oy_hi, math.pi])],
                 dt=dt, substeps=substeps, integrator=integrator, name="unicycle",
                 state_names=("x [m]", "y [m]", "heading [rad]"),
                 input_names=("speed [m/s]", "steering [rad]"))
