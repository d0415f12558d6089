"""What a task's games give: steps to acceptance per cell and automaton state, and the
controller with memory that attains them.

:func:`certq.product_game` fills a :class:`TaskSolution`; docs/abstraction.md ("Tasks as
automata") says what its numbers guarantee. The controller's memory is the automaton's state:
``u, q = controller(x, q)`` reads the labels of ``x`` (the true valuation, of the closed boxes
of the regions), moves the automaton from ``q`` and returns the input the product game plays
there with the new automaton state, to pass back at the next step. A run starts with
``q = automaton.initial``: the first call reads the start state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from certq.abstraction import Abstraction
from certq.abstraction.grid import box_meets
from certq.abstraction.labels import CellLabels, valuation_of
from certq.model.automaton import Automaton


@dataclass(frozen=True)
class TaskSolution:
    """The product games of a task (arrays (n_cells, n_states), -1 for never): ``low`` the
    most transitions to acceptance under ``policy`` from every state of the cell with the
    automaton in that state (after reading the state), ``high`` the fewest any controller
    needs; ``policy`` the input id the pessimistic game plays (-1 where the task is done or
    not won). ``regions`` are the labels' boxes, ``labels`` what the cells know of them;
    ``objective`` the kind of task: ``"co-safe"`` (done at acceptance), ``"reach-stay"`` or
    ``"recurrence"`` (``low``: steps to the next accepting visit; the controller never
    stops)."""

    abstraction: Abstraction
    automaton: Automaton
    regions: dict
    labels: CellLabels
    low: np.ndarray
    high: np.ndarray
    policy: np.ndarray
    objective: str = "co-safe"

    def from_start(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Worst and best steps from a start in each cell (``inf`` where not won), the
        automaton in its initial state reading the start's labels (any valuation the cell
        may read): two arrays (len(cells),)."""
        ptr, values = self.labels.valuations()
        cells = np.asarray(cells, np.int64)
        count = ptr[cells + 1] - ptr[cells]
        owner = np.repeat(np.arange(cells.size), count)
        entry = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        q = self.automaton.delta[self.automaton.initial, values[ptr[cells][owner] + entry]]
        low, high = self.low[cells[owner], q], self.high[cells[owner], q]
        worst = np.full(cells.size, -np.inf)
        np.maximum.at(worst, owner, np.where(low < 0, np.inf, low))
        best = np.full(cells.size, np.inf)
        np.minimum.at(best, owner, np.where(high < 0, np.inf, high))
        return worst, best

    @property
    def winning(self) -> np.ndarray:
        """The cells from every state of which the controller completes the task, (n_cells,)
        bool."""
        return np.isfinite(self.from_start(np.arange(self.abstraction.n_cells))[0])

    def summary(self, start: tuple | None = None) -> str:
        """What the games certify, in words: the share of the cells won from the automaton's
        initial state and the worst case there, per automaton state the cells won and their
        worst case, and, for a ``start`` box (lo, hi), the worst and best case from it."""
        abst, aut = self.abstraction, self.automaton
        k = abst.model.steps_per_transition
        unit = "transitions" if k == 1 else f"transitions ({k} steps of the model's map each)"
        what = {"co-safe": "completes the task (reaches an accepting state)",
                "reach-stay": "reaches the invariant set in the region, to stay there forever,",
                "recurrence": "visits an accepting state"}[self.objective]
        worst, _ = self.from_start(np.arange(abst.n_cells))
        won = np.isfinite(worst)
        lines = [f"certq task for {abst.model.name!r}: {self.objective}, automaton states "
                 f"{list(aut.states)}, labels {list(aut.labels)}",
                 f"  From every state of the certified cells ({won.mean():.1%} of the cells), "
                 f"the controller with memory, starting in {aut.states[aut.initial]!r}, "
                 f"{what} within the cell's number of {unit}, at most "
                 f"{worst[won].max() if won.any() else 0:.0f}."]
        for q, name in enumerate(aut.states):
            mine = self.low[:, q] >= 0
            if not mine.any():
                continue
            done = self.objective == "co-safe" and aut.accepting[q]
            lines.append(f"  In automaton state {name!r}: " + (
                "accepting, the task is done." if done else
                f"{mine.mean():.1%} of the cells won, at most {self.low[mine, q].max()} "
                f"transitions."))
        if start is not None:
            cells = np.flatnonzero(abst.grid.cells_where(
                tuple(np.asarray(b, float) for b in start), box_meets))
            w, b = self.from_start(cells)
            lines.append(f"  From every state of the box [{list(start[0])}, {list(start[1])}]: "
                         f"at most {w.max():.0f} transitions; no controller needs fewer than "
                         f"{b.min():.0f}." if np.isfinite(w).all() else
                         "  Some cell of the start box is not certified.")
        if self.objective == "recurrence" and won.any():
            lines.append(f"  After each accepting visit the next comes within "
                         f"{1 + self.low.max()} transitions, forever.")
        return "\n".join(lines)

    def controller(self) -> TaskController:
        """The refined state feedback with the automaton as its memory."""
        return TaskController(self)


class TaskController:
    """``u, q = controller(x, q)``: the automaton reads ``x`` from state ``q``; ``u`` is the
    input the product game plays at ``x``'s cell and the new state (NaN where the task is
    done, the state is not won, or ``x`` is outside the state box or NaN), ``q`` the new
    automaton state (a NaN coordinate is in no region). ``x`` (n,) with an int ``q``, or
    (N, n) with (N,) states."""

    def __init__(self, solution: TaskSolution) -> None:
        self.solution = solution
        self.abstraction = solution.abstraction
        self.automaton = solution.automaton

    def read(self, X: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The automaton states after reading the states ``X`` (N, n) from ``q`` (N,)."""
        labels = self.automaton.labels
        return self.automaton.step(q, valuation_of(self.solution.regions, labels, X))

    def __call__(self, X: np.ndarray, q: object) -> tuple[np.ndarray, np.ndarray]:
        X = np.asarray(X, float)
        n, n_q = self.abstraction.grid.dim, len(self.automaton.states)
        if X.ndim not in (1, 2) or X.shape[-1] != n:
            raise ValueError(f"states must have shape ({n},) or (N, {n}), got {X.shape}")
        rows = X.reshape(-1, n)
        given = np.broadcast_to(np.asarray(q), (len(rows),))
        q = given.astype(np.int64) if given.dtype.kind in "iub" else np.full(len(rows), -1)
        if given.dtype.kind == "f" and np.all(np.isfinite(given)):
            q = np.where(given == np.floor(given), given, -1).astype(np.int64)
        if np.any((q < 0) | (q >= n_q)):
            raise ValueError(f"automaton states must be integer ids in [0, {n_q}), got "
                             f"{given[(q < 0) | (q >= n_q)][0]!r}")
        q = self.read(rows, q)  # a NaN coordinate is in no box
        cells = self.abstraction.cell_of(rows)
        inside = cells >= 0
        a = np.where(inside, self.solution.policy[np.maximum(cells, 0), q], -1)
        U = self.abstraction.inputs.centres[np.maximum(a, 0)]
        U[a < 0] = np.nan
        return (U[0], q[0]) if X.ndim == 1 else (U, q)

    def __repr__(self) -> str:
        return f"TaskController({self.automaton!r}, {self.abstraction!r})"
