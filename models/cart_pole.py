"""Cart-pole of gymnasium's CartPole-v1, four states: bring the pole upright and slow.

State (theta, theta_dot, x, x_dot): the pole's angle from upright (rad) and its rate (rad/s),
the cart's position (m) and velocity (m/s), the pole first so that the figures draw its plane
(gymnasium's observation is (x, x_dot, theta, theta_dot)); input u in [-1, 1], the force 10 u
(N). One step is gymnasium's explicit Euler step (tau = 0.02 s, gravity 9.8, cart 1 kg, pole
0.1 kg, half length 0.5 m):

    temp = (10 u + m_p l theta_dot^2 sin theta) / (m_c + m_p)
    theta_acc = (g sin theta - cos theta temp) / (l (4/3 - m_p cos^2 theta / (m_c + m_p)))
    x_acc = temp - m_p l theta_acc cos theta / (m_c + m_p)
    (theta, theta_dot, x, x_dot) += tau (theta_dot, theta_acc, x_dot, x_acc)

The state box is gymnasium's termination box in x and theta, |x| <= 2.4 and |theta| <= 0.21
(12 degrees), with |x_dot|, |theta_dot| <= 3: leaving it is a terminal failure. Reward -1 per
step. ``build()`` is the cart-pole of benchmarks/scaling.py: the goal is a small box around
the upright rest state, |x|, |x_dot|, |theta_dot| <= 0.5 and |theta| <= 0.05, which a uniform
grid barely certifies in four dimensions (0.09% of the box at 32^4 cells). ``catch=True``
makes the goal the caught pole anywhere on the track, |theta| <= 0.1 and |theta_dot| <= 1 (16%
of the box): the task of ``DEFAULTS``.
"""

from __future__ import annotations

import casadi as ca

from certq.model.model import Model

DEFAULTS = {"cells": [24, 24, 24, 24], "input_values": [[-1.0], [0.0], [1.0]],
            "options": {"catch": True, "steps_per_transition": 5}}
"""``certq certify cart_pole``: catch the pole (``catch=True``) with five Euler steps a
transition (0.1 s) and the push-left, nothing, push-right inputs, on 24^4 = 331,776 cells:
about 35% of the state box is certified, the goal's 16% included. One step of 0.02 s moves a
state less than a cell along x, so a transition would hold its own cell and nothing outside
the goal would be certified."""

GRAVITY, CART_MASS, POLE_MASS, HALF_LENGTH, TAU, FORCE = 9.8, 1.0, 0.1, 0.5, 0.02, 10.0


def build(catch: bool = False, steps_per_transition: int = 1) -> Model:
    """The cart-pole.

    Args:
        catch: the goal is the caught pole anywhere on the track (|theta| <= 0.1,
            |theta_dot| <= 1) instead of the rest box of benchmarks/scaling.py.
        steps_per_transition: Euler steps per transition of the abstraction (``DEFAULTS``:
            5), see :class:`certq.Model`.
    """
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u")
    theta, omega, vel = x[0], x[1], x[3]
    total = CART_MASS + POLE_MASS
    temp = (FORCE * u + POLE_MASS * HALF_LENGTH * omega ** 2 * ca.sin(theta)) / total
    theta_acc = (GRAVITY * ca.sin(theta) - ca.cos(theta) * temp) / (
        HALF_LENGTH * (4.0 / 3.0 - POLE_MASS * ca.cos(theta) ** 2 / total))
    acc = temp - POLE_MASS * HALF_LENGTH * theta_acc * ca.cos(theta) / total
    step = x + TAU * ca.vertcat(omega, theta_acc, vel, acc)
    box = [0.21, 3.0, 2.4, 3.0]
    goal = [0.1, 1.0, 2.4, 3.0] if catch else [0.05, 0.5, 0.5, 0.5]
    return Model(x, u, step, state_bounds=([-b for b in box], box),
                 input_bounds=([-1.0], [1.0]), reward=-1.0,
                 goal=([-g for g in goal], goal), name="cart_pole",
                 steps_per_transition=steps_per_transition,
                 state_names=("theta [rad]", "theta_dot [rad/s]", "x [m]", "x_dot [m/s]"),
                 input_names=("force / 10 N",))
