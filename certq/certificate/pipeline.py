"""certq.certify: abstraction, solution and every guarantee certq can state, in one report.

A :class:`Certificate` holds the abstraction and the tables, and the numbers that say what they
guarantee (docs/theory.md gives each statement, its proof and its conditions):

* ``epsilon``: the a-posteriori gap max (sound_high - sound_low). By Theorem 3 every true
  Q-value of a state in a cell lies between the two tables, so each is within epsilon of it;
* ``reach_steps``: for every cell, the most steps the ``"low"`` controller needs to reach the
  goal from any of its states (certq.reach), and ``winning_share``, the share of the state box
  where that is finite;
* ``epsilon_apriori``: the corrected a-priori bound (certq.apriori), or inf with the reason;
* ``epsilon_paper`` and ``lmi``: the paper's Theorem 5 bound and Theorem 6 LMI, reported beside
  the others with whether they hold; they are not guarantees.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from certq.abstraction import METHODS, Abstraction, abstract
from certq.certificate.apriori import eps_corrected, paper_bound
from certq.certificate.lipschitz import lipschitz_constants
from certq.certificate.reach import reach_steps, region_steps
from certq.certificate.stability import recursion_limit, recursion_matrix, solve_lmi
from certq.model import Model
from certq.solution import Solution, policy as refine, simulate
from certq.solution.bellman import check_gamma
from certq.solvers import learn, solve

SOLVERS = ("vi", "q-learning")
DEFAULT_CELLS = 160_000
"""certify's default number of cells, split evenly over the state dimensions (400 x 400)."""

ProgressFactory = Callable[[str], Callable[[int, int], None]]


def default_cells(n: int) -> tuple[int, ...]:
    """About DEFAULT_CELLS cells, the same count in every dimension (at least 2)."""
    return (max(2, round(DEFAULT_CELLS ** (1.0 / n))),) * n


def default_input_values(model: Model) -> np.ndarray:
    """The corners of the input box and its centre: bang-bang inputs and "do nothing".

    For one input that is (lo, mid, hi): the three actions of the gymnasium mountain car. A
    degenerate dimension (lo == hi) contributes its one value.
    """
    lo, hi = model.input_bounds
    axes = [np.unique([l, h]) for l, h in zip(lo, hi)]
    corners = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, model.m)
    centre = ((lo + hi) / 2)[None, :]
    values = np.concatenate([corners, centre])
    return np.unique(values, axis=0)


def half_widths(abst: Abstraction) -> tuple[float, float]:
    """(eta, mu): the largest cell and input cell half-widths, as the paper's ball uses them."""
    hw = abst.inputs.half_widths
    return (float(max(np.max(h) for h in abst.grid.half_widths)),
            float(np.max(hw)) if hw.size else 0.0)


def _pair_gap(high: np.ndarray, low: np.ndarray) -> np.ndarray:
    """high - low per pair, 0 where both are the same infinity."""
    with np.errstate(invalid="ignore"):
        gap = high - low
    return np.where(high == low, 0.0, gap)


def _finite_max(values: np.ndarray) -> float:
    return float(np.max(values)) if values.size else 0.0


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
        cells = " x ".join(str(c) for c in a.grid.shape)
        inputs = (f"{a.n_inputs} input values" if a.inputs.is_finite_set
                  else f"{a.n_inputs} input cells")
        lines = [f"certq certificate for {self.model.name!r}",
                 f"  abstraction: {cells} cells, {inputs}, method {a.method!r}, "
                 f"{a.n_transitions:,} transitions",
                 f"  tables: solver {s.solver!r}, {s.iterations} iterations, gamma = {self.gamma}"
                 + (f", horizon N = {self.horizon}" if self.horizon is not None else ""),
                 "", "Guarantees"]
        lines += [_bullet(c) for c in self.conditions]
        if self.notes:
            lines += ["", "Notes"] + [_bullet(n) for n in self.notes]
        t = ", ".join(f"{k} {v:.2f} s" for k, v in self.timings.items())
        lines += ["", f"Time: {t}"]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """Every number of the certificate as plain JSON types (per-cell maps are in save's
        maps.npz); infinities stay floats (json writes them as Infinity)."""
        a, s = self.abstraction, self.solution
        finite = self.reach_steps[np.isfinite(self.reach_steps)] \
            if self.reach_steps is not None else np.zeros(0)
        out = {
            "model": self.model.name,
            "abstraction": {"cells": list(a.grid.shape), "n_inputs": a.n_inputs,
                            "input_values": a.inputs.is_finite_set,
                            "inputs": a.inputs.centres.tolist(), "method": a.method,
                            "transitions": a.n_transitions, "digest": a.digest,
                            "eta": self.eta, "mu": self.mu},
            "solution": {"solver": s.solver, "iterations": s.iterations,
                         "residual_low": s.residual_low, "residual_high": s.residual_high,
                         "init": s.init},
            "gamma": self.gamma, "horizon": self.horizon,
            "epsilon": self.epsilon,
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
        return _plain(out)

    def save(self, directory: str | os.PathLike) -> list[Path]:
        """Write summary.txt, certificate.json, tables.npz (Solution.save), maps.npz and the
        figures into ``directory`` (created if needed); returns the paths written."""
        from certq.certificate import plots

        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        written = [out / "summary.txt", out / "certificate.json", out / "tables.npz",
                   out / "maps.npz"]
        written[0].write_text(self.summary() + "\n")
        written[1].write_text(json.dumps(self.to_dict(), indent=2))
        self.solution.save(written[2])
        maps = {"gap_map": self.gap_map}
        if self.reach_steps is not None:
            maps["reach_steps"] = self.reach_steps
        np.savez(written[3], **maps)
        a, s, name = self.abstraction, self.solution, self.model.name
        for kind in ("low", "high"):
            written.append(plots.plot_policy(
                a, refine(s.q_low, s.q_high, kind), out / f"policy_{kind}.png",
                f"{name}: {kind} controller (argmax q_{kind})"))
        written.append(plots.plot_cell_map(
            a, self.gap_map, out / "gap.png", f"{name}: gap of the two tables, epsilon = "
            f"{self.epsilon:.4g} (all inputs)", "q_high - q_low at the low controller's input",
            cmap="magma"))
        if self.reach_steps is not None:
            written.append(plots.plot_cell_map(
                a, self.reach_steps, out / "reach.png",
                f"{name}: certified steps to the goal ({100 * self.winning_share:.1f}% of the "
                f"box)", "steps, at most", unreached="not certified"))
        runs = simulate(self.model, s.controller("low"), self._starts(),
                        steps=self._run_length())
        written.append(plots.plot_trajectories(
            self.model, runs, out / "trajectories.png",
            f"{name}: low controller on the true model",
            reach=None if self.reach_steps is None else (a, self.reach_steps)))
        return written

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
        if self.reach_steps is not None and np.isfinite(self.reach_steps).any():
            return int(np.max(self.reach_steps[np.isfinite(self.reach_steps)])) + 1
        return 200


def _bullet(text: str) -> str:
    return textwrap.fill(text, width=96, initial_indent="  - ", subsequent_indent="    ")


def _plain(obj: object) -> object:
    """JSON types all the way down: numpy scalars and arrays to Python, NaN to None."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, numbers.Integral):
        return int(obj)
    if isinstance(obj, numbers.Real):
        return None if math.isnan(obj) else float(obj)
    return obj


# -------------------------------------------------------------------------- certify
def _check_args(model: object, gamma: object, solver: object, horizon: object, L_A: object,
                method: object, start: object) -> None:
    if not isinstance(model, Model):
        raise TypeError(f"model must be a certq.Model, got {type(model).__name__}")
    check_gamma(gamma)
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)} (sound "
                         f"over-approximations), got {method!r}")
    if horizon is not None and (isinstance(horizon, bool) or not isinstance(
            horizon, numbers.Integral) or horizon < 1):
        raise ValueError(f"horizon must be a positive integer or None, got {horizon!r}")
    if isinstance(L_A, bool) or not isinstance(L_A, numbers.Real) or not 0 <= L_A < math.inf:
        raise ValueError(f"L_A must be a finite number >= 0, got {L_A!r}")
    if start is not None and (not isinstance(start, (tuple, list)) or len(start) != 2):
        raise ValueError(f"start must be a box (lo, hi), got {start!r}")


def _lmi(L: dict, gamma: float, L_A: float, eta: float, mu: float) -> dict:
    """Theorem 6 on the recursion's actual matrix, and the limits it speaks of."""
    fx, fu, gx, gu = L["L_fx"], L["L_fu"], L["L_gx"], L["L_gu"]
    claimed = float(np.float64(gx) * eta + (0.0 if mu == 0 else gu * mu))
    if not (math.isfinite(fx) and math.isfinite(fu)):
        return {"status": "not applicable", "feasible": False, "P": None,
                "spectral_radius": math.inf, "eps_inf_paper": math.inf,
                "paper_claimed_limit": claimed,
                "message": "the dynamics are not Lipschitz (L_fx or L_fu is inf)"}
    res = solve_lmi(recursion_matrix(fx, fu, L_A), gamma)
    lx, lu = recursion_limit(fx, fu, gx, gu, gamma, L_A=L_A)
    eps_inf = lx * eta + (0.0 if mu == 0 else lu * mu)
    return {"status": res.status, "feasible": bool(res.feasible),
            "P": None if res.P is None else np.asarray(res.P).tolist(),
            "spectral_radius": float(res.spectral_radius), "eps_inf_paper": float(eps_inf),
            "paper_claimed_limit": claimed, "message": res.message}


def certify(model: Model, *, cells: object = None, eta: object = None, inputs: object = None,
            mu: object = None, input_values: object = None, gamma: float = 0.99,
            method: str = "jacobian", solver: str = "vi", horizon: int | None = None,
            L_A: float = 0.0, start: tuple | None = None,
            progress: ProgressFactory | None = None, **solver_options: object) -> Certificate:
    """Abstract ``model``, solve (or learn) the two tables, and state every guarantee.

    Args:
        cells / eta: the state grid (default :func:`default_cells`: about 160,000 cells).
        inputs / mu / input_values: the input set (default :func:`default_input_values`: the
            corners and the centre of the input box, e.g. -1, 0, 1 for the mountain cars).
        gamma: discount in (0, 1).
        method: a sound over-approximation of ``certq.METHODS``.
        solver: ``"vi"`` (certq.solve: the graph games where they apply, else value
            iteration) or ``"q-learning"`` (certq.learn, made sound by the residual shift).
        horizon: N for the finite-horizon bounds: the corrected and paper bounds of the N-th
            iterates, compared with the exact N-th iterate gap (``iterate_gap``). None: their
            limits, for the fixed points.
        L_A: the paper's Lemma 1 constant for state-dependent input sets (certq's input set is
            the same everywhere: 0 is exact).
        start: a box (lo, hi) of initial states whose certified steps to the goal are reported.
        progress: a factory ``label -> callable(done, total)`` such as
            ``certq.ui.progress.ProgressBar``.
        solver_options: passed to certq.solve (whose own ``method`` stays "auto") or
            certq.learn.
    """
    _check_args(model, gamma, solver, horizon, L_A, method, start)
    gamma = float(gamma)
    if cells is None and eta is None:
        cells = default_cells(model.n)
    if inputs is None and mu is None and input_values is None:
        input_values = default_input_values(model)
    bar = progress if progress is not None else (lambda label: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    abst = abstract(model, cells, eta=eta, inputs=inputs, mu=mu, input_values=input_values,
                    method=method, progress=bar("abstract"))
    timings["abstract"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if solver == "vi":
        sol = solve(abst, gamma, progress=bar("solve"), **solver_options)
    else:
        sol = learn(abst, gamma, progress=bar("learn"), **solver_options)
    timings["solve"] = time.perf_counter() - t0

    gap = _pair_gap(sol.sound_high, sol.sound_low)
    live = ~abst.terminal
    epsilon = float(np.max(gap[live])) if live.any() else 0.0
    low_policy = refine(sol.q_low, sol.q_high, "low")
    gap_map = gap[np.arange(abst.n_cells), low_policy]

    t0 = time.perf_counter()
    values = abst.inputs.centres if abst.inputs.is_finite_set else None
    L = lipschitz_constants(model, input_values=values)
    timings["lipschitz"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    cert_eta, cert_mu = half_widths(abst)
    corrected = eps_corrected(abst, gamma, horizon, lipschitz=L, L_A=L_A)
    eps_paper = paper_bound(L, gamma, horizon, cert_eta, cert_mu, L_A)
    lmi = _lmi(L, gamma, L_A, cert_eta, cert_mu)
    iterate_gap = None
    if horizon is not None:
        it = solve(abst, gamma, iterations=horizon, method="vi", init=sol.init)
        iterate_gap = float(np.max(_pair_gap(it.q_high, it.q_low)[live])) if live.any() else 0.0
    timings["bounds"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    steps, share, start_steps = None, 0.0, None
    if model.goal is not None:
        steps = reach_steps(abst, low_policy)
        share = float(np.mean(np.isfinite(steps)))
        if start is not None:
            start_steps = region_steps(abst, steps, *start)
    timings["reach"] = time.perf_counter() - t0

    cert = Certificate(abst, sol, gamma, horizon, epsilon, gap_map, corrected.epsilon,
                       corrected.reason, eps_paper, iterate_gap, _plain(L), _plain(lmi), steps,
                       share, None if start is None else
                       (np.asarray(start[0], float).tolist(), np.asarray(start[1], float).tolist()),
                       start_steps, timings=timings)
    cert.conditions, cert.notes = _statements(cert)
    return cert


# ------------------------------------------------------------------------ statements
def _residual(r: float) -> str:
    """A residual for people: an exact fixed point (r rounded up from 0) reads as 0."""
    return "0" if r < 1e-300 else f"{r:.3g}"


def _fmt(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:.4g}"


def _statements(c: Certificate) -> tuple[list[str], list[str]]:
    """The guarantees in plain words (conditions) and what does not hold or apply (notes)."""
    a, s, m = c.abstraction, c.solution, c.model
    cond: list[str] = []
    notes: list[str] = []
    values = "input values" if a.inputs.is_finite_set else "input cells"
    tables = (f"solver {s.solver!r}; the tables are moved outward by residual / (1 - gamma), "
              f"residuals {_residual(s.residual_low)} (low) and {_residual(s.residual_high)} "
              f"(high), so they "
              f"bound the exact fixed points whatever the solver reached")
    cond.append(
        f"Value bounds (Theorem 3, a posteriori): for every state x in a cell s and "
        f"{'the input value a' if a.inputs.is_finite_set else 'every input v in the input cell a'}"
        f", the true optimal Q-value q(x, {'a' if a.inputs.is_finite_set else 'v'}) lies between "
        f"q_low(s, a) and q_high(s, a) ({tables}). epsilon = {_fmt(c.epsilon)} is the largest "
        f"gap over all pairs: each table is within epsilon of the true Q-value everywhere. "
        f"gap.png maps the gap of the input the 'low' controller applies. This needs only a "
        f"sound abstraction (method {a.method!r}).")
    if c.reach_steps is not None:
        finite = c.reach_steps[np.isfinite(c.reach_steps)]
        if finite.size:
            cond.append(
                f"Reach: for every state in the shaded cells of reach.png "
                f"({100 * c.winning_share:.1f}% of the state box), the 'low' controller (argmax "
                f"q_low, applying its {values[:-1]}) reaches the goal within the cell's number "
                f"of steps, at most {int(finite.max())}, without leaving the state box or "
                f"entering an avoid box. It is a property of the abstraction's closed loop, "
                f"whatever the reward. Over these cells the gap of the applied input is at most "
                f"{_fmt(float(np.max(c.gap_map[np.isfinite(c.reach_steps)])))}.")
        else:
            notes.append("Reach: no cell is certified to reach the goal under the 'low' "
                         "controller; a finer grid or another input set may certify some.")
        if c.start_steps is not None:
            lo, hi = c.start
            cond.append(
                f"From every start state in [{lo}, {hi}] the goal is reached within "
                f"{_fmt(c.start_steps)} steps." if math.isfinite(c.start_steps) else
                f"Some cell meeting the start box [{lo}, {hi}] is not certified to reach "
                f"the goal.")
        if np.all(a.g_low[~a.terminal] == -1) and np.all(a.g_high[~a.terminal] == -1):
            text = ("With a reward of -1 per step, a value V means T = log(1 + (1 - gamma) V) "
                    "/ log(gamma) steps to the goal: q_low bounds the steps from above, q_high "
                    "from below, and their gap is the spread between the worst and the best "
                    "case.")
            if not np.all(np.isfinite(c.reach_steps[~a.terminal])):
                text += (f" Where the abstraction cannot certify reaching the goal, q_low = "
                         f"-1/(1 - gamma) = {_fmt(-1 / (1 - c.gamma))}, the value of never "
                         f"reaching it.")
            cond.append(text)
    horizon = f"the {c.horizon}-th iterates" if c.horizon is not None else "the fixed points"
    if math.isfinite(c.epsilon_apriori):
        cond.append(
            f"A-priori bound (corrected Theorem 5, docs/theory.md): max (q_high - q_low) over "
            f"{horizon} is at most {_fmt(c.epsilon_apriori)}, from the Lipschitz constants and "
            f"the spread of the successor sets, before solving anything.")
    else:
        notes.append(f"The a-priori bound does not apply: {c.apriori_reason}. The epsilon "
                     f"theorems need a reward that is Lipschitz in the state, and no terminal "
                     f"sets (goal, avoid, leaving the box), so that the value function is "
                     f"Lipschitz.")
    reasons = c.lipschitz.get("reasons", {})
    for k, why in reasons.items():
        notes.append(f"{k} = inf: {why}.")
    if math.isfinite(c.epsilon_paper):
        paper = (f"The paper's Theorem 5 bound L_x eta + L_u mu for {horizon} is "
                 f"{_fmt(c.epsilon_paper)} with eta = {c.eta:.4g}, mu = {c.mu:.4g} the largest "
                 f"half-widths ({_fmt(2 * c.epsilon_paper)} reading eta as the width, as its "
                 f"proof does). It is not a guarantee (docs/theory.md, Theorem 5 erratum)")
    else:
        why = ("some of its Lipschitz constants are (see above)" if any(
            math.isinf(c.lipschitz[k]) for k in ("L_fx", "L_fu", "L_gx", "L_gu"))
            else "its recursion diverges (gamma L_fx >= 1)")
        paper = (f"The paper's Theorem 5 bound for {horizon} is infinite: {why}. It would "
                 f"not be a guarantee anyway (docs/theory.md, Theorem 5 erratum)")
    violated = c.paper_violated
    if violated is not None:
        gap = f"the exact {c.horizon}-th iterate gap is {_fmt(c.iterate_gap)}"
        if violated["width"]:
            paper += f": paper bound violated, {gap}, above both readings."
        elif violated["half_width"]:
            paper += f": paper bound violated with eta the half-width, {gap}."
        else:
            paper += f"; here it holds, {gap}."
    else:
        paper += "."
    notes.append(paper)
    lmi = c.lmi
    if lmi["status"] == "not applicable":
        notes.append(f"Theorem 6 (LMI): not applicable, {lmi['message']}.")
    elif lmi["feasible"]:
        notes.append(
            f"Theorem 6 (LMI on the recursion's matrix, not the one printed in Eq. 37): "
            f"feasible, spectral radius {lmi['spectral_radius']:.4g} < 1, so the Lipschitz "
            f"recursion converges; its fixed point gives L*_x eta + L*_u mu = "
            f"{_fmt(lmi['eps_inf_paper'])} (the paper claims L_gx eta + L_gu mu = "
            f"{_fmt(lmi['paper_claimed_limit'])}, which ignores the fixed point's gamma M "
            f"term).")
    else:
        notes.append(
            f"Theorem 6 (LMI): not feasible (status {lmi['status']!r}, spectral radius "
            f"{lmi['spectral_radius']:.4g} >= 1): the Lipschitz recursion diverges, so it gives "
            f"no bound that holds at every horizon.")
    if a.inputs.is_finite_set:
        which = (f"the finite set {a.inputs.centres.reshape(-1).tolist()}" if m.m == 1
                 else f"{a.n_inputs} fixed values")
        notes.append(f"The inputs are {which}: every guarantee is about controllers that "
                     f"apply only these values.")
    return cond, notes
