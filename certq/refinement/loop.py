"""The refinement loop: abstract on a coarse grid, solve, split the leaves the rule of
:mod:`certq.refinement.rules` picks, rebuild what the split changes, solve again, and repeat
until the leaf budget, the target or the rounds run out.

Each round's abstraction is over a :class:`certq.abstraction.Partition` and as sound as the
uniform grid's: its successor sets are the leaves that hold a point of each pair's successor
box (``split_abstraction`` rebuilds the split leaves' pairs and those whose sets met a split
leaf, and keeps the rest). Nothing of the solve is carried from one round to the next: the
games, which solve the bundled reach and safety tasks, need no start value and take time linear
in the relation; other solvers start from their default tables.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, replace

import numpy as np

from certq._checks import (Progress, check_choice, check_count, check_gamma, check_instance,
                           check_real)
from certq.abstraction import METHODS, Abstraction, Grid, Partition, abstract
from certq.abstraction.grid import region_box
from certq.abstraction.leaves import split_abstraction
from certq.model import Model
from certq.refinement import rules
from certq.solution import Solution, policy as refine_policy
from certq.solvers import OBJECTIVES, policy_steps, solve


@dataclass(frozen=True)
class Round:
    """One round of the loop, as its progress line reports it."""

    leaves: int  # leaves of the round's partition
    transitions: int
    winning_share: float  # share of the state box's volume won
    start_steps: float | None  # the certified worst case from start (inf: not all of it)
    split: int  # leaves split after this round (0 in the last)
    seconds: float  # CPU seconds of the round: its build (or rebuild), solve and rule
    build_seconds: float  # of which the build or the rebuild after the last split

    def line(self, number: int) -> str:
        """``round 3: 40,000 leaves, 61.2% won, worst case 131 from start``."""
        text = f"round {number}: {self.leaves:,} leaves, {100 * self.winning_share:.1f}% won"
        if self.start_steps is not None:
            text += f", worst case {self.start_steps:g} from start"
        return text


@dataclass(frozen=True)
class Refinement:
    """The last round's abstraction and tables, and every round."""

    abstraction: Abstraction
    solution: Solution
    rounds: list[Round]


def refine(model: Model, cells: object, *, leaves: int, start: tuple | None = None,
           gamma: float = 0.99, target: float | None = None, rounds: int | None = None,
           enclosure: str = "jacobian", progress: Progress | None = None,
           objective: str | None = None, solve_options: dict | None = None,
           **build: object) -> Refinement:
    """Refine the grid of ``cells`` (certq.abstract's grid, with ``build``: its input
    options) until at most ``leaves`` leaves, ``rounds`` rounds or, with ``start``, a worst
    case from start of at most ``target`` steps.

    ``start`` is a box (lo, hi) whose certified worst case to improve (for ``objective``
    "reach"); without it, and for "safety", the rule refines the winning set's boundary.
    ``progress(leaves, budget, note=line)`` is called after each round. The abstraction is
    built with ``enclosure`` (any of ``certq.METHODS`` but the global "lipschitz") and solved
    by ``certq.solve`` (with ``solve_options``)."""
    budget, start = _checked(model, cells, leaves, start, gamma, enclosure, objective,
                             solve_options, build)
    rounds = None if rounds is None else check_count(rounds, "rounds", 1)
    target = None if target is None else check_real(target, "target", least=0)
    t0 = time.process_time()
    grid_abst = abstract(model, cells, enclosure=enclosure, **build)
    abst = replace(grid_abst, grid=Partition.uniform(grid_abst.grid))
    del grid_abst
    history: list[Round] = []
    built = time.process_time() - t0
    while True:
        sol = solve(abst, gamma, objective=objective, **(solve_options or {}))
        chosen, axes, round_ = _round(abst, sol, start, budget, t0, built)
        done = (not chosen.size or (rounds is not None and len(history) + 1 >= rounds)
                or (target is not None and round_.start_steps is not None
                    and round_.start_steps <= target))
        round_ = replace(round_, split=0 if done else int(chosen.size))
        history.append(round_)
        if progress is not None:
            progress(round_.leaves, budget, note=round_.line(len(history)))
        if done:
            return Refinement(abst, sol, history)
        t0 = time.process_time()
        abst = split_abstraction(abst, chosen, axes)
        built = time.process_time() - t0


def _checked(model: Model, cells: object, leaves: object, start: object, gamma: object,
             enclosure: object, objective: object, solve_options: object,
             build: dict) -> tuple[int, tuple | None]:
    """Every argument of :func:`refine` that can be checked before any work (the grid's
    count of cells among them); returns the leaf budget and the start box."""
    check_instance(model, Model, "model")
    budget = check_count(leaves, "leaves", 1)
    check_gamma(gamma)
    if enclosure not in METHODS or enclosure == "lipschitz":
        raise ValueError(f"refinement needs a sound enclosure bounded per leaf, one of "
                         f"{[m for m in METHODS if m != 'lipschitz']}; got {enclosure!r}")
    if objective is not None:
        check_choice(objective, "objective", OBJECTIVES)
    if objective == "reach" and model.goal is None:
        raise ValueError(f"objective='reach' needs a goal; the model {model.name!r} has none")
    taken = set(inspect.signature(solve).parameters) - {"abst", "gamma", "objective",
                                                        "progress"}
    unknown = set(solve_options or {}) - taken
    if unknown:
        raise TypeError(f"solve_options takes {', '.join(sorted(taken))}; got "
                        f"{', '.join(sorted(unknown))}")
    if start is not None:
        if not isinstance(start, (tuple, list)) or len(start) != 2:
            raise ValueError(f"start must be a box (lo, hi), got {start!r}")
        start = region_box(*start, *model.state_bounds)
    base = Grid(*model.state_bounds, cells, build.get("widths"))
    if base.size > budget:
        raise ValueError(f"refine={budget:,} leaves is fewer than the {base.size:,} cells of "
                         f"the grid it starts from")
    return budget, start


def _round(abst: Abstraction, sol: Solution, start: tuple | None, budget: int,
           t0: float, built: float) -> tuple[np.ndarray, np.ndarray, Round]:
    """The leaves to split after this solve, their axes, and the round's record."""
    part = abst.grid
    policy = refine_policy(sol.q_low, sol.q_high, "low")
    winning = sol.winning
    start_steps = None
    if start is not None and sol.objective == "reach":
        first = part.cells_holding(*start)
        steps = policy_steps(abst, policy)[first]
        start_steps = float(np.inf) if np.any(steps < 0) else \
            float(steps.max(initial=0) * abst.model.steps_per_transition)
        candidates = rules.tube(abst, policy, first)
    else:
        candidates = rules.boundary(abst, winning)
    candidates = candidates[~abst.terminal[candidates]]
    rows = np.arange(abst.n_cells)
    high, low = sol.q_high[rows, policy], sol.q_low[rows, policy]
    with np.errstate(invalid="ignore"):
        gap = np.where(high == low, 0.0, high - low)
    chosen, axes = rules.pick(abst, candidates, np.nan_to_num(gap, nan=np.inf),
                              budget - part.size, balance=start_steps is not None)
    return chosen, axes, Round(part.size, abst.n_transitions, part.share(winning), start_steps,
                               0, time.process_time() - t0, built)
