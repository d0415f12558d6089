"""SCOTS's vehicle benchmark: a 3-D car-like unicycle reaching a target through a 15-wall maze.

The model of SCOTS v0.2, ``examples/vehicle/vehicle.cc`` (Rungger & Zamani, HSCC 2016), exactly.
State (x, y, theta): position and heading; inputs (u0, u1) in [-1, 1]^2: speed and steering.

    alpha  = atan(tan(u1) / 2)
    x'     = u0 cos(alpha + theta) / cos(alpha)
    y'     = u0 sin(alpha + theta) / cos(alpha)
    theta' = u0 tan(u1)

integrated over tau = 0.3 s by 10 RK4 steps. SCOTS grids [0, 10]^2 x [-3.5, 3.5] with
eta = 0.2: its grid points are the multiples of 0.2 in the box (51 x 51 x 35 of them) and each
stands for the cell of width 0.2 centred on it. The certq state box is the union of those
cells, [-0.1, 10.1]^2 x [-3.5, 3.5], so that ``cells=CELLS`` reproduces SCOTS's 91,035 cells;
SCOTS's input grid (eta 0.3 in [-1, 1]^2) is the 7 x 7 values ``INPUT_VALUES`` in
[-0.9, 0.9]^2. The 15 obstacles ``OBSTACLES`` (SCOTS's array H, in the plane, any heading) are
avoid boxes; SCOTS avoids every cell that meets one, as certq's tables do. The target is
[9, 9.5] x [0, 0.5] in any heading; SCOTS counts only the cells inside it as target cells,
which are certq's ``goal_inside`` cells. Reward -1 per step: reach-avoid in minimum time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from certq.model.model import Model

if TYPE_CHECKING:
    from certq.abstraction import Abstraction

CELLS = (51, 51, 35)
STATE_BOUNDS = ([-0.1, -0.1, -3.5], [10.1, 10.1, 3.5])
INPUT_BOUNDS = ([-1.0, -1.0], [1.0, 1.0])
INPUT_VALUES = np.stack(np.meshgrid(np.linspace(-0.9, 0.9, 7), np.linspace(-0.9, 0.9, 7),
                                    indexing="ij"), axis=-1).reshape(-1, 2)
# SCOTS's H: one row (x_lo, x_hi, y_lo, y_hi) per obstacle.
OBSTACLES = ((1.0, 1.2, 0.0, 9.0), (2.2, 2.4, 0.0, 5.0), (2.2, 2.4, 6.0, 10.0),
             (3.4, 3.6, 0.0, 9.0), (4.6, 4.8, 1.0, 10.0), (5.8, 6.0, 0.0, 6.0),
             (5.8, 6.0, 7.0, 10.0), (7.0, 7.2, 1.0, 10.0), (8.2, 8.4, 0.0, 8.5),
             (8.4, 9.3, 8.3, 8.5), (9.3, 10.0, 7.1, 7.3), (8.4, 9.3, 5.9, 6.1),
             (9.3, 10.0, 4.7, 4.9), (8.4, 9.3, 3.5, 3.7), (9.3, 10.0, 2.3, 2.5))
TARGET = (9.0, 9.5, 0.0, 0.5)
DEFAULTS = {"cells": CELLS, "input_values": INPUT_VALUES}
"""``certq certify scots_vehicle``: SCOTS's grid and inputs (the maze's walls are one cell
thick at it; a coarser grid closes the corridors)."""


def planar_box(rect: tuple[float, float, float, float]) -> tuple[list[float], list[float]]:
    """The box of a rectangle (x_lo, x_hi, y_lo, y_hi) of the plane, in any heading."""
    x_lo, x_hi, y_lo, y_hi = rect
    lo, hi = STATE_BOUNDS
    return [x_lo, y_lo, lo[2]], [x_hi, y_hi, hi[2]]


def build(dt: float = 0.3, substeps: int = 10, disturbance: float = 0.0,
          goal: bool = True, integrator: str = "rk4") -> Model:
    """The SCOTS vehicle.

    Args:
        dt: sampling time tau (s), 0.3 in SCOTS.
        substeps: RK4 steps per sampling time, 10 in SCOTS.
        disturbance: if positive, a bounded additive disturbance w on the three state
            derivatives, |w_i| <= disturbance, held over each sampling period (SCOTS's vehicle
            example has none; 0.05 is the disturbed variant of docs/results.md).
        goal: False leaves the target out, for a task that names regions itself
            (``certq.product_game``; ``TARGET`` and ``planar_box`` give its box).
        integrator: ``"rk4"`` (the guarantees are about the RK4 map) or ``"validated"``
            (about the ODE's exact solution), see :class:`certq.Model`.
    """
    if isinstance(disturbance, bool) or not isinstance(disturbance, (int, float)) \
            or not 0 <= disturbance < float("inf"):
        raise ValueError(f"disturbance must be a finite number >= 0, got {disturbance!r}")
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 2)
    alpha = ca.atan(ca.tan(u[1]) / 2)
    rhs = ca.vertcat(u[0] * ca.cos(alpha + x[2]) / ca.cos(alpha),
                     u[0] * ca.sin(alpha + x[2]) / ca.cos(alpha),
                     u[0] * ca.tan(u[1]))
    disturbed = {}
    if disturbance > 0:
        w = ca.SX.sym("w", 3)
        rhs = rhs + w
        disturbed = dict(w=w, disturbance_bounds=([-disturbance] * 3, [disturbance] * 3),
                         disturbance_names=("w_x [m/s]", "w_y [m/s]", "w_heading [rad/s]"))
    return Model(x, u, rhs, state_bounds=STATE_BOUNDS, input_bounds=INPUT_BOUNDS,
                 reward=-1.0, goal=planar_box(TARGET) if goal else None,
                 avoid=[planar_box(h) for h in OBSTACLES],
                 dt=dt, substeps=substeps, integrator=integrator,
                 name="scots_vehicle",
                 state_names=("x [m]", "y [m]", "heading [rad]"),
                 input_names=("speed [m/s]", "steering [rad]"), **disturbed)


def kept_transitions(abst: Abstraction) -> int:
    """The transitions SCOTS v0.2 would store of an abstraction of this model.

    SCOTS's ``compute_gb`` skips a pair when its source cell is an avoid cell or its successor
    box leaves the grid, and otherwise stores every cell the box meets, obstacle cells
    included: it asks ``avoid`` of the source only. So this counts the successors of the pairs
    from a cell off the obstacles and outside the goal (certq stores no transitions from goal
    cells; SCOTS does) none of whose successors is OUTSIDE or GOAL. certq keeps the other
    pairs, with leaving as a terminal event."""
    n = abst.n_cells
    leaves = abst.indices >= n
    cum = np.concatenate([[0], np.cumsum(leaves, dtype=np.int64)])
    leaving_per_pair = cum[abst.indptr[1:]] - cum[abst.indptr[:-1]]
    count = np.diff(abst.indptr)
    source_ok = np.repeat(~abst.terminal & ~abst.avoid_meets, abst.n_inputs)
    return int(count[(leaving_per_pair == 0) & source_ok].sum())
