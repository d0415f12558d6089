"""The ``"centre"`` baseline: the paper's uniform discretisation (Algorithm 2), not an
over-approximation.

One successor per pair, the cell holding f(centre, input centre), and the reward at the
centres. ``Abstraction.sound`` is False for it and no guarantee is derived from it.
"""

from __future__ import annotations

import time

import numpy as np

from certq.abstraction.grid import OUTSIDE, Grid, InputSet
from certq.abstraction.csr import index_type
from certq.abstraction.relation import Abstraction
from certq.model import Model

BASELINE_METHODS = ("centre",)
"""The enclosures that are not over-approximations."""


def centre_abstraction(model: Model, grid: Grid, inp: InputSet, t0: float) -> Abstraction:
    """Algorithm 2's model: everything decided at the centres (a baseline, not sound).

    A cell is a goal or avoid cell when its centre is, so both tables coincide.
    """
    idx = np.unravel_index(np.arange(grid.size), grid.shape)
    centres = np.stack([c[i] for c, i in zip(grid.centres, idx)], axis=-1)
    goal_inside = goal_meets = model.in_goal(centres)
    avoid_inside = avoid_meets = model.in_avoid(centres)
    X = np.repeat(centres, inp.size, axis=0)
    U = np.tile(inp.centres, (grid.size, 1))
    Y = model.step(X, U)
    succ = grid.cell_of(Y)
    beyond = succ == OUTSIDE
    succ[beyond] = np.where(model.in_goal(Y[beyond]), grid.size + 1, grid.size)
    live = ~np.repeat(goal_inside | avoid_inside, inp.size)
    indptr = np.zeros(succ.size + 1, index_type(succ.size))
    np.cumsum(live, out=indptr[1:])
    g = model.reward_at(X, U).reshape(grid.size, inp.size)
    return Abstraction(model=model, grid=grid, inputs=inp, method="centre", indptr=indptr,
                       indices=succ[live].astype(np.int32), g_low=g, g_high=g.copy(),
                       goal_inside=goal_inside, goal_meets=goal_meets,
                       avoid_inside=avoid_inside, avoid_meets=avoid_meets,
                       build_seconds=time.perf_counter() - t0)
