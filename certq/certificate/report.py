"""The certificate certify returns: its numbers, the report in plain words, and its files.

A :class:`Certificate` holds the abstraction and the tables, and the numbers that say what they
guarantee (docs/theory.md gives each statement, its proof and its conditions):

* ``epsilon``: the a-posteriori gap max (sound_high - sound_low). By Theorem 3 every true
  Q-value of a state in a cell lies between the two tables, so each is within epsilon of it;
* ``reach_steps``: for every cell, the most steps the ``"low"`` controller needs to reach the
  goal from any of its states (certq.certificate.reach), and ``winning_share``, the share of
  the state box where that is finite. Steps are those of the model's map: a transition of a
  macro model (``steps_per_transition=k``) counts k;
* ``epsilon_apriori``: the corrected a-priori bound (certq.certificate.apriori), or inf with
  the reason;
* ``epsilon_paper`` and ``lmi``: the paper's Theorem 5 bound and Theorem 6 LMI, reported beside
  the others with whether they hold; they are not guarantees.

The statements themselves (``conditions`` and ``notes``) are written by
certq.certificate.statements.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from certq.abstraction import Abstraction, Partition
from certq.certificate.guarantees import GapProfile, half_widths
from certq.certificate.reach import region_steps
from certq.model import Model
from certq.refinement import Round
from certq.solution import Solution, policy as refine, simulate


NOTHING_CERTIFIED = "no state outside the goal is certified"
"""What the reach map and the runs' figure say when only goal cells have a count of steps."""
GOAL_COLOUR = "#a6dba0"
"""The reach map's colour for goal cells when no other cell is certified."""
AGREED_LOST_COLOUR = "#4393c3"
"""The gap map's colour for cells both tables agree are lost (the colour map's black is 0)."""
RUN_STEPS = 200
"""The fewest steps of the runs in trajectories.png."""


@dataclass(eq=False)
class Certificate:
    """What certq guarantees about one abstraction and its tables (see the module docstring)."""

    abstraction: Abstraction
    solution: Solution
    gamma: float
    horizon: int | None
    epsilon: float
    gap_map: np.ndarray  # (n_cells,) sound_high - sound_low at the low controller's input
    epsilon_apriori: float
    apriori_reason: str
    epsilon_paper: float
    iterate_gap: float | None  # max(q_high^(N) - q_low^(N)) of solve(iterations=horizon)
    lipschitz: dict
    lmi: dict
    reach_steps: np.ndarray | None  # (n_cells,) certified steps to the goal; None: no goal
    winning_share: float
    start: tuple[list[float], list[float]] | None
    start_steps: float | None
    conditions: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    gap_profile: GapProfile | None = None  # epsilon's meaning: range, winning cells, quantiles
    rounds: list[Round] | None = None  # certify(refine=...): each round of the refinement

    @property
    def model(self) -> Model:
        return self.abstraction.model

    @property
    def eta(self) -> float:
        """The largest cell half-width (infinity norm), the paper's eta."""
        return half_widths(self.abstraction)[0]

    @property
    def mu(self) -> float:
        """The largest input cell half-width, 0 for input values."""
        return half_widths(self.abstraction)[1]

    @property
    def paper_violated(self) -> dict[str, bool] | None:
        """Whether the exact N-th iterate gap exceeds Theorem 5's bound, with eta read as the
        half-width ("half_width") and as the width ("width"); None without a horizon."""
        if self.iterate_gap is None or not math.isfinite(self.epsilon_paper):
            return None
        margin = 1e-9 * max(1.0, abs(self.iterate_gap))  # outward rounding of the iterates
        return {"half_width": self.iterate_gap - margin > self.epsilon_paper,
                "width": self.iterate_gap - margin > 2 * self.epsilon_paper}

    def steps_in(self, lo: object, hi: object) -> float:
        """Certified steps to the goal for every state of the box [lo, hi] (inf: none)."""
        if self.reach_steps is None:
            raise ValueError(f"{self.model.name!r} has no goal: there is nothing to reach")
        return region_steps(self.abstraction, self.reach_steps, lo, hi)

    # ------------------------------------------------------------------ report
    def summary(self) -> str:
        """The guarantees in plain words, with their conditions."""
        a, s = self.abstraction, self.solution
        inputs = (f"{a.n_inputs} input values" if a.inputs.is_finite_set
                  else f"{a.n_inputs} input cells")
        lines = [f"certq certificate for {self.model.name!r}",
                 f"  abstraction: {a.grid.describe()}, {inputs}, method {a.method!r}, "
                 f"{a.n_transitions:,} transitions",
                 f"  tables: solver {s.solver!r}, {s.iterations} iterations, gamma = {self.gamma}"
                 + (f", horizon N = {self.horizon}" if self.horizon is not None else ""),
                 *self._refinement_lines(), "", "Guarantees"]
        lines += [_bullet(c) for c in self.conditions]
        if self.notes:
            lines += ["", "Notes"] + [_bullet(n) for n in self.notes]
        t = ", ".join(f"{k} {v:.2f} s" for k, v in self.timings.items())
        lines += ["", f"Time: {t}"]
        return "\n".join(lines)

    def _refinement_lines(self) -> list[str]:
        """The refinement's rounds, one line each (none without refinement)."""
        if not self.rounds:
            return []
        lines = [f"  refinement: {len(self.rounds)} rounds, each rebuilding what its split "
                 f"changed"]
        return lines + [f"    {r.line(i + 1)} ({r.seconds:.1f} s)"
                        for i, r in enumerate(self.rounds)]

    def to_dict(self) -> dict:
        """Every number of the certificate as standard JSON types (per-cell maps are in save's
        maps.npz): an infinity is the string ``"inf"`` or ``"-inf"``, NaN is None (see
        :func:`standard_json`), so that ``certificate.json`` is JSON that every parser reads."""
        a, s = self.abstraction, self.solution
        finite = self.reach_steps[np.isfinite(self.reach_steps)] \
            if self.reach_steps is not None else np.zeros(0)
        out = {
            "model": self.model.name,
            "abstraction": {"cells": a.grid.layout(), "n_inputs": a.n_inputs,
                            "input_values": a.inputs.is_finite_set,
                            "inputs": a.inputs.centres.tolist(), "method": a.method,
                            "transitions": a.n_transitions, "digest": a.digest,
                            "eta": self.eta, "mu": self.mu,
                            "steps_per_transition": self.model.steps_per_transition,
                            "integrator": self.model.integrator,
                            "refinement": None if self.rounds is None else
                            [dataclasses.asdict(r) for r in self.rounds]},
            "solution": {"solver": s.solver, "iterations": s.iterations,
                         "residual_low": s.residual_low, "residual_high": s.residual_high,
                         "init": s.init},
            "gamma": self.gamma, "horizon": self.horizon, "objective": s.objective,
            "winning_share": self.winning_share, "epsilon": self.epsilon,
            "epsilon_profile": None if self.gap_profile is None else self.gap_profile._asdict(),
            "epsilon_apriori": self.epsilon_apriori, "apriori_reason": self.apriori_reason,
            "epsilon_paper": self.epsilon_paper, "epsilon_paper_width": 2 * self.epsilon_paper,
            "iterate_gap": self.iterate_gap, "paper_violated": self.paper_violated,
            "lipschitz": self.lipschitz, "lmi": self.lmi,
            "reach": None if self.reach_steps is None else {
                "max_steps": _finite_max(finite), "winning_share": self.winning_share,
                "winning_cells": int(finite.size), "start": self.start,
                "start_steps": self.start_steps},
            "conditions": self.conditions, "notes": self.notes, "timings": self.timings,
        }
        return standard_json(plain(out))

    # ------------------------------------------------------------------ files
    def save(self, directory: str | os.PathLike) -> list[Path]:
        """Write summary.txt, certificate.json, tables.npz (Solution.save), maps.npz and the
        figures into ``directory`` (created if needed); returns the paths written."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        return (self._write_report(out) + self._write_arrays(out) + self._write_cell_figures(out)
                + [self._write_trajectories(out)])

    def _write_report(self, out: Path) -> list[Path]:
        """summary.txt and certificate.json."""
        text, numbers_json = out / "summary.txt", out / "certificate.json"
        text.write_text(self.summary() + "\n")
        numbers_json.write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False))
        return [text, numbers_json]

    def _write_arrays(self, out: Path) -> list[Path]:
        """tables.npz (the two tables) and maps.npz (the gap map, the reach steps)."""
        tables, maps = out / "tables.npz", out / "maps.npz"
        self.solution.save(tables)
        arrays = {"gap_map": self.gap_map}
        if self.reach_steps is not None:
            arrays["reach_steps"] = self.reach_steps
        np.savez(maps, **arrays)
        return [tables, maps]

    def _write_cell_figures(self, out: Path) -> list[Path]:
        """The cell maps: both controllers' policies, the gap, and the reach steps."""
        from certq.certificate import plots

        a, s, name = self.abstraction, self.solution, self.model.name
        written = [plots.plot_policy(a, refine(s.q_low, s.q_high, kind),
                                     out / f"policy_{kind}.png",
                                     f"{name}: {kind} controller (argmax q_{kind})")
                   for kind in ("low", "high")]
        written.append(plots.plot_cell_map(
            a, self.gap_map, out / "gap.png",
            f"{name}: gap of the two tables, {self._gap_words()}",
            "q_high - q_low at the low controller's input", cmap="magma",
            marked=self._agreed_lost()))
        if self.reach_steps is not None:
            nothing = not self.certifies_outside_goal
            written.append(plots.plot_cell_map(
                a, self.reach_steps, out / "reach.png",
                f"{name}: certified steps to the goal ({100 * self.winning_share:.1f}% of the "
                f"box)", "steps, at most", unreached="not certified",
                marked=[(a.goal_inside, GOAL_COLOUR, "in the goal")] if nothing else (),
                note=NOTHING_CERTIFIED if nothing else None))
        if isinstance(a.grid, Partition):
            written.append(plots.plot_cell_map(
                a, a.grid.depths, out / "leaves.png",
                f"{name}: {a.grid.describe()}, by their splits", "splits of the base cell",
                cmap="cividis"))
        return written

    @property
    def certifies_outside_goal(self) -> bool:
        """Whether some cell not inside the goal has a finite certified count of steps."""
        return self.reach_steps is not None and bool(np.any(
            np.isfinite(self.reach_steps) & ~self.abstraction.goal_inside))

    def _gap_words(self) -> str:
        """epsilon for the gap map's title, and where the gap of most cells lies."""
        g = self.gap_profile
        text = f"epsilon = {self.epsilon:.4g} (all inputs)"
        if g is None:
            return text
        return (text + (" is vacuous" if g.vacuous else "")
                + f"; median {g.median:.3g}, 95% of cells {g.p95:.3g}")

    def _agreed_lost(self) -> list[tuple[np.ndarray, str, str]]:
        """The live cells both tables agree are lost (not winning, q_low = q_high at the
        applied input, so the gap is the residual shift alone), in their own colour: a gap
        near 0 there is agreement on failure, not a tight certificate."""
        s, a = self.solution, self.abstraction
        if s.objective == "safety":
            won, what = s.winning, "both tables agree: not kept safe"
        elif self.reach_steps is not None:
            won, what = np.isfinite(self.reach_steps), "both tables agree: never reaches the goal"
        else:
            return []
        applied = (np.arange(a.n_cells), refine(s.q_low, s.q_high, "low"))
        lost = ~a.terminal & ~won & (s.q_low[applied] == s.q_high[applied])
        return [(lost, AGREED_LOST_COLOUR, what)] if lost.any() else []

    def _write_trajectories(self, out: Path) -> Path:
        """trajectories.png: a few runs of the low controller on the true model."""
        from certq.certificate import plots

        runs = simulate(self.model, self.solution.controller("low"), self._starts(),
                        steps=self._run_length())
        nothing = self.reach_steps is not None and not self.certifies_outside_goal
        return plots.plot_trajectories(
            self.model, runs, out / "trajectories.png",
            f"{self.model.name}: low controller on the true model",
            reach=None if self.reach_steps is None else (self.abstraction, self.reach_steps),
            note=f"{NOTHING_CERTIFIED}: these runs start in random cells" if nothing else None)

    def _starts(self, count: int = 6) -> np.ndarray:
        """A few start states, seeded: uniform in the start box if given, else in certified
        cells (half of them the slowest), else in random non-terminal cells."""
        rng = np.random.default_rng(0)
        a = self.abstraction
        if self.start is not None:
            lo, hi = (np.asarray(v, float) for v in self.start)
            return lo + rng.random((count, a.grid.dim)) * (hi - lo)
        live = np.flatnonzero(~a.terminal)
        if self.reach_steps is not None and np.isfinite(self.reach_steps[live]).any():
            certified = live[np.isfinite(self.reach_steps[live])]
            slow = certified[np.argsort(-self.reach_steps[certified], kind="stable")]
            cells = np.concatenate([slow[:count // 2],
                                    rng.choice(certified, count - count // 2)])
        else:
            cells = rng.choice(live, count)
        lo, hi = a.cell_bounds(cells)
        return lo + rng.random(lo.shape) * (hi - lo)

    def _run_length(self) -> int:
        """Steps of the figure's runs: the longest certified count and one more, and at least
        RUN_STEPS, so that runs from cells of few certified steps (or none) still show where
        the controller goes."""
        if self.reach_steps is not None and np.isfinite(self.reach_steps).any():
            longest = int(np.max(self.reach_steps[np.isfinite(self.reach_steps)]))
            return max(RUN_STEPS, longest // self.model.steps_per_transition + 1)
        return RUN_STEPS


def _finite_max(values: np.ndarray) -> float:
    return float(np.max(values)) if values.size else 0.0


def _bullet(text: str) -> str:
    return textwrap.fill(text, width=96, initial_indent="  - ", subsequent_indent="    ")


def plain(obj: object) -> object:
    """Python types all the way down: numpy scalars and arrays to Python, NaN to None
    (infinities stay floats; :func:`standard_json` turns them into strings for the file)."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, numbers.Integral):
        return int(obj)
    if isinstance(obj, numbers.Real):
        return None if math.isnan(obj) else float(obj)
    return obj


def standard_json(obj: object) -> object:
    """:func:`plain`'s output with every infinity as the string ``"inf"`` or ``"-inf"``: JSON
    has no infinity (``json.dumps`` would write ``Infinity``, which strict parsers refuse), and
    ``float()`` reads the strings back."""
    if isinstance(obj, dict):
        return {k: standard_json(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [standard_json(v) for v in obj]
    if isinstance(obj, float) and math.isinf(obj):
        return "inf" if obj > 0 else "-inf"
    return obj
