"""Small models with a Lipschitz reward and an invariant box, where the epsilon theorems apply.

Shared by the a-priori bound and certificate tests.
"""

from __future__ import annotations

import casadi as ca

import certq


def clip(e: ca.SX, lo: list, hi: list) -> ca.SX:
    """Clamp to a box: 1-Lipschitz, so the clamped map keeps its constants and the box."""
    return ca.fmin(ca.fmax(e, ca.DM(lo)), ca.DM(hi))


def van_der_pol() -> certq.Model:
    """Euler Van der Pol (tau = 0.05), clipped to its box, reward -|x|^2, no goal."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    tau = 0.05
    f = ca.vertcat(x[0] + tau * x[1], x[1] + tau * (2 * (1 - x[0] ** 2) * x[1] - x[0] + u))
    return certq.Model(x, u, clip(f, [-2, -3], [2, 3]), ([-2, -3], [2, 3]), ([-1], [1]),
                       reward=-(x[0] ** 2 + x[1] ** 2), name="vdp_clipped")


def contraction() -> certq.Model:
    """x' = 0.5 sin(x) + 0.3 u maps [-1, 1] into itself; no clipping needed."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return certq.Model(x, u, 0.5 * ca.sin(x) + 0.3 * u, ([-1], [1]), ([-1], [1]),
                       reward=-x ** 2 + 0.2 * u * x, name="contraction")
