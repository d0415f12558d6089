"""SCOTS's DC-DC boost converter: keep current and voltage in a box by switching between 2 modes.

The model of SCOTS v0.2, ``examples/dcdc/dcdc.cc`` (after Girard, Pola & Tabuada, IEEE TAC
2010), exactly. State (i_l, v_c): inductor current and capacitor voltage (per unit); the input
u in {1, 2} picks the mode, each affine in the state:

    mode 1:  i_l' = -r_l/x_l i_l + v_s/x_l
             v_c' = -1/(x_c (r_o + r_c)) v_c
    mode 2:  i_l' = -(1/x_l)(r_l + r_o r_c/(r_o + r_c)) i_l - (1/x_l) r_o/(5 (r_o + r_c)) v_c
                    + v_s/x_l
             v_c' = (1/x_c) 5 r_o/(r_o + r_c) i_l - (1/x_c)(1/(r_o + r_c)) v_c

integrated over tau = 0.5 s by 5 RK4 steps, as SCOTS integrates it. The right-hand side is
``(2 - u) f_1 + (u - 1) f_2``: at the two input values the float evaluation is each mode's own,
operation for operation, so that ``Model.step`` is SCOTS's map bit for bit (between them it
interpolates the modes, and stays affine in the state for each u).

SCOTS asks for eta = 0.0005 in [1.15, 1.55] x [5.45, 5.85]; its grid points come out as the
multiples of eta from 1.1505 to 1.55 (800) and from 5.4505 to 5.8495 (799), each the centre of
a cell of width eta. The certq state box ``STATE_BOUNDS`` is the union of those 639,200 cells,
so that ``cells=CELLS`` reproduces them. SCOTS's safe set is the cells inside
[1.15, 1.55] x [5.45, 5.85]: every cell but the column centred on 1.55, which pokes out; here
that column is the avoid box ``AVOID`` (the grid beyond i_l = 1.55). Safety: the objective is
``certq.solve(abst, gamma, objective="safety")``; reward 0, failing is worth -1, no goal.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from certq.model.model import Model

CELLS = (800, 799)
STATE_BOUNDS = ([1.15025, 5.45025], [1.55025, 5.84975])
INPUT_BOUNDS = ([1.0], [2.0])
INPUT_VALUES = np.array([[1.0], [2.0]])
SAFE_SET = ([1.15, 5.45], [1.55, 5.85])
AVOID = ([SAFE_SET[1][0], STATE_BOUNDS[0][1]], [STATE_BOUNDS[1][0], STATE_BOUNDS[1][1]])
DEFAULTS = {"cells": CELLS, "input_values": INPUT_VALUES, "objective": "safety"}
"""``certq certify dcdc``: SCOTS's grid, the two modes, the safety game."""

# SCOTS's parameters.
XC, XL, RC, RL, RO, VS = 70.0, 3.0, 0.005, 0.05, 1.0, 1.0


def modes(x: ca.SX) -> tuple[ca.SX, ca.SX]:
    """The two modes' right-hand sides, each written as SCOTS's C++ evaluates it (the
    constants folded left to right, then the state terms)."""
    f1 = ca.vertcat(-RL / XL * x[0] + VS / XL,
                    -1 / (XC * (RO + RC)) * x[1])
    f2 = ca.vertcat(-(1 / XL) * (RL + RO * RC / (RO + RC)) * x[0]
                    - (1 / XL) * RO / (5 * (RO + RC)) * x[1] + VS / XL,
                    (1 / XC) * 5 * RO / (RO + RC) * x[0] - (1 / XC) * (1 / (RO + RC)) * x[1])
    return f1, f2


def build(dt: float = 0.5, substeps: int = 5, integrator: str = "rk4") -> Model:
    """The SCOTS DC-DC boost converter.

    Args:
        dt: sampling time tau (s), 0.5 in SCOTS.
        substeps: RK4 steps per sampling time, 5 in SCOTS.
        integrator: ``"rk4"`` (the guarantees are about the RK4 map) or ``"validated"``
            (about the ODE's exact solution), see :class:`certq.Model`.
    """
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    f1, f2 = modes(x)
    rhs = (2 - u) * f1 + (u - 1) * f2
    return Model(x, u, rhs, state_bounds=STATE_BOUNDS, input_bounds=INPUT_BOUNDS,
                 reward=0.0, avoid=[AVOID], outside_value=-1.0, avoid_value=-1.0,
                 dt=dt, substeps=substeps, integrator=integrator, name="dcdc",
                 state_names=("i_l [p.u.]", "v_c [p.u.]"), input_names=("mode",))
