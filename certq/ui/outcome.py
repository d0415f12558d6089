"""What ``certq simulate`` says of a run: how it ended, why it stopped, and what the
certificate says of its start cell."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from certq.abstraction import Abstraction
from certq.model import Model
from certq.solution import Trajectory


def certified_steps(folder: Path, abst: Abstraction, x0: np.ndarray) -> float | None:
    """The certified steps to the goal of x0's cell (maps.npz), None if not recorded."""
    try:
        with np.load(folder / "maps.npz") as maps:
            steps = maps["reach_steps"] if "reach_steps" in maps.files else None
    except (OSError, ValueError):
        return None
    cell = int(abst.cell_of(x0[None, :])[0])
    return None if steps is None or steps.shape != (abst.n_cells,) else float(steps[cell])


def outcome(traj: Trajectory, model: Model, objective: str | None,
            certified: float | None) -> str:
    """What happened to the run; for a run that failed, why it stopped and what the certificate
    says of its start cell."""
    k = len(traj.inputs)
    if traj.reached_goal:
        n, per = traj.steps_to_goal, model.steps_per_transition
        if per == 1:
            return f"reached the goal in {n} steps"
        return (f"reached the goal in {n} transitions ({n * per} steps of the model's map, "
                f"each input held for {per})")
    if traj.entered_avoid:
        text = f"entered an avoid box at step {k}"
    elif traj.left_box:
        text = f"left the state box at step {k}"
    elif objective == "safety":
        return f"stayed in the box and off the avoid boxes for all {k} steps (--steps)"
    elif model.goal is None:
        return f"ran {k} steps (--steps)"
    else:
        text = f"did not reach the goal within the step limit, {k} steps (--steps)"
    if certified is None or model.goal is None or objective == "safety":
        return text
    if certified < math.inf:
        return text + (f"; from its start cell the certificate bounds the 'low' controller's "
                       f"steps to the goal by {certified:.0f}")
    return text + "; its start cell is not certified to reach the goal (see reach.png)"
