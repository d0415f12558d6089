"""What a certificate says, in plain words: one function per statement.

Each statement is a guarantee with its conditions (a ``condition`` of the summary's
"Guarantees") or what does not hold or apply (a ``note``). docs/theory.md gives the proofs.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np

from certq.certificate.reach import region_cells
from certq.certificate.report import Certificate
from certq.solvers import failure_value

LEARNING_SLACK = 0.1
"""Learned tables whose residual shift exceeds this share of their range get a warning."""


class Statement(NamedTuple):
    """A guarantee (``"condition"``) or a note, in plain words."""

    kind: Literal["condition", "note"]
    text: str


def statements(c: Certificate) -> tuple[list[str], list[str]]:
    """The guarantees in plain words (conditions) and what does not hold or apply (notes)."""
    said = [*_learning(c), *_value_bounds(c), *_reach(c), *_start(c), *_steps_reading(c),
            *_safety(c), *_safe_start(c), *_apriori(c),
            *_infinite_constants(c), *_paper_bound(c), *_lmi(c), *_inputs(c),
            *_the_map(c), *_disturbances(c)]
    return ([s.text for s in said if s.kind == "condition"],
            [s.text for s in said if s.kind == "note"])


def _condition(text: str) -> list[Statement]:
    return [Statement("condition", text)]


def _note(text: str) -> list[Statement]:
    return [Statement("note", text)]


def _residual(r: float) -> str:
    """A residual for people: an exact fixed point (r rounded up from 0) reads as 0."""
    return "0" if r < 1e-300 else f"{r:.3g}"


def _fmt(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:.4g}"


def _horizon(c: Certificate) -> str:
    return f"the {c.horizon}-th iterates" if c.horizon is not None else "the fixed points"


def _value_bounds(c: Certificate) -> list[Statement]:
    """Theorem 3: the sound tables bound every true Q-value, within epsilon."""
    a, s = c.abstraction, c.solution
    value = "optimal Q-value" if s.objective != "safety" else (
        f"safety value (0 if x lies in the box and in no avoid box and, after this input, some "
        f"controller keeps the state there forever, {failure_value(a):g} otherwise)")
    tables = (f"solver {s.solver!r}; the tables are moved outward by residual / (1 - gamma), "
              f"residuals {_residual(s.residual_low)} (low) and {_residual(s.residual_high)} "
              f"(high), so they "
              f"bound the exact fixed points whatever the solver reached")
    return _condition(
        f"Value bounds (Theorem 3, a posteriori): for every state x in a cell s and "
        f"{'the input value a' if a.inputs.is_finite_set else 'every input v in the input cell a'}"
        f", the true {value} q(x, {'a' if a.inputs.is_finite_set else 'v'}) lies between "
        f"q_low(s, a) and q_high(s, a){' (of every disturbance: see below)' if c.model.p else ''}"
        f" ({tables}). epsilon = {_fmt(c.epsilon)} is the largest "
        f"gap over all pairs: each table is within epsilon of the true Q-value everywhere."
        f"{_epsilon_meaning(c)} This needs only a sound abstraction (method {a.method!r}).")


def _epsilon_meaning(c: Certificate) -> str:
    """What epsilon says beside its maximum: vacuous or not, over the winning cells, and its
    distribution over the cells (gap.png)."""
    g = c.gap_profile
    if g is None:
        return " gap.png maps the gap of the input the 'low' controller applies."
    if g.vacuous:
        text = (f" That maximum is vacuous: it is at least the range of the values, "
                f"{_fmt(g.value_range)} (max q_high - min q_low over the live pairs), so it says "
                f"nothing the range does not; what follows says where the gap is small.")
    elif 0 < g.value_range < math.inf:
        text = (f" It is {c.epsilon / g.value_range:.0%} of the range of the values, "
                f"{_fmt(g.value_range)} (max q_high - min q_low over the live pairs).")
    else:
        text = ""
    if g.winning is not None:
        where = "safe" if c.solution.objective == "safety" else "certified to reach the goal"
        text += (f" Over the {g.winning_cells:,} live cells {where}, the gap is at most "
                 f"{_fmt(g.winning)} (every input).")
    return text + (f" Per live cell, at the input the 'low' controller applies (gap.png), the "
                   f"gap is at most {_fmt(g.median)} in half of the cells and at most "
                   f"{_fmt(g.p95)} in 95% of them.")


def _learning(c: Certificate) -> list[Statement]:
    """Learned tables whose residuals move them far out: learning did not converge."""
    s = c.solution
    if s.solver != "q-learning":
        return []
    live = ~c.abstraction.terminal
    shift = max(s.residual_low, s.residual_high) / (1 - s.gamma)
    with np.errstate(invalid="ignore"):
        span = float(np.max(s.q_high[live]) - np.min(s.q_low[live])) if live.any() else 0.0
    if not shift > LEARNING_SLACK * span:
        return []
    return _note(
        f"Warning: learning did not converge. The residuals {_residual(s.residual_low)} (low) "
        f"and {_residual(s.residual_high)} (high) move the tables outward by residual / (1 - "
        f"gamma) = {_fmt(shift)}, more than {LEARNING_SLACK:.0%} of their range "
        f"{_fmt(span)}, so the bounds are loose (epsilon = {_fmt(c.epsilon)}). More episodes "
        f"(certify(..., solver='q-learning', episodes=...), default 2000), longer ones "
        f"(max_steps=...) or a smaller alpha tighten them; solver 'vi' (the command line's "
        f"default) computes the exact fixed points instead.")


def _reach(c: Certificate) -> list[Statement]:
    """The reach certificate of the low controller, or that no cell has one."""
    if c.reach_steps is None:
        return []
    finite = c.reach_steps[np.isfinite(c.reach_steps)]
    if not finite.size:
        return _note("Reach: no cell is certified to reach the goal under the 'low' "
                     "controller; a finer grid or another input set may certify some.")
    if not np.any(np.isfinite(c.reach_steps) & ~c.abstraction.goal_inside):
        return _note("Reach: no state outside the goal is certified to reach it under the "
                     "'low' controller (only the goal's own cells are); a finer grid or "
                     "another input set may certify some.")
    values = "input values" if c.abstraction.inputs.is_finite_set else "input cells"
    k = c.model.steps_per_transition
    macro = "" if k == 1 else (
        f" (steps of the model's map: the controller holds its input for {k} of them, and the "
        f"state box, the goal and the avoid boxes are checked every {k} steps)")
    return _condition(
        f"Reach: for every state in the shaded cells of reach.png "
        f"({100 * c.winning_share:.1f}% of the state box), the 'low' controller (argmax "
        f"q_low, applying its {values[:-1]}) reaches the goal within the cell's number "
        f"of steps, at most {int(finite.max())}{macro}, without leaving the state box or "
        f"entering an avoid box. It is a property of the abstraction's closed loop, "
        f"whatever the reward. Over these cells the gap of the applied input is at most "
        f"{_fmt(float(np.max(c.gap_map[np.isfinite(c.reach_steps)])))}.")


def _start(c: Certificate) -> list[Statement]:
    """The certified steps from the start box, if one was given."""
    if c.reach_steps is None or c.start_steps is None:
        return []
    lo, hi = c.start
    return _condition(
        f"From every start state in [{lo}, {hi}] the goal is reached within "
        f"{_fmt(c.start_steps)} steps." if math.isfinite(c.start_steps) else
        f"Some cell holding a point of the start box [{lo}, {hi}] is not certified to reach "
        f"the goal.")


def _steps_reading(c: Certificate) -> list[Statement]:
    """With a reward of -1 per step, the values read as steps to the goal."""
    a = c.abstraction
    if c.reach_steps is None or not (np.all(a.g_low[~a.terminal] == -1)
                                     and np.all(a.g_high[~a.terminal] == -1)):
        return []
    text = ("With a reward of -1 per step, a value V means T = log(1 + (1 - gamma) V) "
            "/ log(gamma) steps to the goal: q_low bounds the steps from above, q_high "
            "from below, and their gap is the spread between the worst and the best "
            "case.")
    if not np.all(np.isfinite(c.reach_steps[~a.terminal])):
        text += (f" Where the abstraction cannot certify reaching the goal, q_low = "
                 f"-1/(1 - gamma) = {_fmt(-1 / (1 - c.gamma))}, the value of never "
                 f"reaching it.")
    return _condition(text)


def _safety(c: Certificate) -> list[Statement]:
    """The safety certificate of the safe controller, or that no cell has one."""
    s = c.solution
    if s.objective != "safety":
        return []
    winning = s.winning
    if not winning.any():
        return _note("Safety: no cell is certified safe; a finer grid or another input set may "
                     "certify some.")
    disturbed = ", whatever the disturbances do" if _own_disturbances(c.model).size else ""
    k = c.model.steps_per_transition
    macro = "" if k == 1 else f" (checked every {k} steps of the model's map)"
    return _condition(
        f"Safety: every state of the {int(winning.sum()):,} winning cells "
        f"({100 * c.winning_share:.1f}% of the state box) stays in the box and out of the "
        f"avoid boxes forever{macro} under the 'safe' controller (the first input whose "
        f"successor cells all are winning){disturbed}. It is a property of the abstraction's "
        f"closed loop (method {c.abstraction.method!r}), whatever the reward and gamma.")


def _safe_start(c: Certificate) -> list[Statement]:
    """Whether the start box, if one was given, lies in the winning cells."""
    if c.solution.objective != "safety" or c.start is None:
        return []
    lo, hi = c.start
    if c.solution.winning[region_cells(c.abstraction, lo, hi)].all():
        return _condition(f"Every start state in [{lo}, {hi}] is kept safe forever.")
    return _condition(f"Some cell holding a point of the start box [{lo}, {hi}] is not "
                      f"certified safe.")


def _apriori(c: Certificate) -> list[Statement]:
    """The corrected a-priori bound (corrected Theorem 5), or why it does not apply."""
    if math.isfinite(c.epsilon_apriori):
        return _condition(
            f"A-priori bound (corrected Theorem 5, docs/theory.md): max (q_high - q_low) over "
            f"{_horizon(c)} is at most {_fmt(c.epsilon_apriori)}, from the Lipschitz constants "
            f"and the spread of the successor sets, before solving anything.")
    return _note(
        f"The a-priori bound does not apply: {c.apriori_reason}. The epsilon "
        f"theorems need a reward that is Lipschitz in the state, and no terminal "
        f"sets (goal, avoid, leaving the box), so that the value function is "
        f"Lipschitz.")


def _infinite_constants(c: Certificate) -> list[Statement]:
    """Why each infinite Lipschitz constant is infinite."""
    return [Statement("note", f"{k} = inf: {why}.")
            for k, why in c.lipschitz.get("reasons", {}).items()]


def _paper_bound(c: Certificate) -> list[Statement]:
    """The paper's Theorem 5 bound, not a guarantee, and whether the exact iterates break it."""
    horizon = _horizon(c)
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
    if violated is None:
        return _note(paper + ".")
    gap = f"the exact {c.horizon}-th iterate gap is {_fmt(c.iterate_gap)}"
    if violated["width"]:
        paper += f": paper bound violated, {gap}, above both readings."
    elif violated["half_width"]:
        paper += f": paper bound violated with eta the half-width, {gap}."
    else:
        paper += f"; here it holds, {gap}."
    return _note(paper)


def _lmi(c: Certificate) -> list[Statement]:
    """Theorem 6 on the recursion's matrix: feasible, infeasible or not applicable."""
    lmi = c.lmi
    if lmi["status"] == "not applicable":
        return _note(f"Theorem 6 (LMI): not applicable, {lmi['message']}.")
    if lmi["feasible"]:
        return _note(
            f"Theorem 6 (LMI on the recursion's matrix, not the one printed in Eq. 37): "
            f"feasible, spectral radius {lmi['spectral_radius']:.4g} < 1, so the Lipschitz "
            f"recursion converges; its fixed point gives L*_x eta + L*_u mu = "
            f"{_fmt(lmi['eps_inf_paper'])}, which is not a bound on these tables (their gap "
            f"is epsilon = {_fmt(c.epsilon)}; docs/theory.md, section 8). The paper claims "
            f"L_gx eta + L_gu mu = {_fmt(lmi['paper_claimed_limit'])}, which ignores the "
            f"fixed point's gamma M term.")
    return _note(
        f"Theorem 6 (LMI): not feasible (status {lmi['status']!r}, spectral radius "
        f"{lmi['spectral_radius']:.4g} >= 1): the Lipschitz recursion diverges, so it gives "
        f"no bound that holds at every horizon.")


def _inputs(c: Certificate) -> list[Statement]:
    """With input values, every guarantee is about controllers that apply only these."""
    a = c.abstraction
    if not a.inputs.is_finite_set:
        return []
    which = (f"the finite set {a.inputs.centres.reshape(-1).tolist()}" if c.model.m == 1
             else f"{a.n_inputs} fixed values")
    return _note(f"The inputs are {which}: every guarantee is about controllers that "
                 f"apply only these values.")


def _the_map(c: Certificate) -> list[Statement]:
    """What a continuous-time model's guarantees are about: the ODE or its RK4 map."""
    model = c.model
    if model.integrator == "validated":
        rho = ", ".join(f"{r:.3g}" for r in model.integration_error)
        return _condition(
            f"The map: every guarantee is about the ODE's exact solution over each period of "
            f"{model.dt:g} s (RK4 in {model.substeps} substeps plus a proven bound of its "
            f"error, ({rho}) per state, enclosed as a disturbance; docs/theory.md, section 14).")
    if model.integrator == "rk4":
        return _note(
            f"The map: every guarantee is about the RK4 map of the ODE ({model.substeps} "
            f"substeps over each period of {model.dt:g} s), not about the ODE itself; "
            f"Model(..., integrator='validated') certifies the ODE's solution.")
    return []


def _own_disturbances(model) -> np.ndarray:
    """The columns of w that are the model's own disturbances (not a validated model's
    integration error)."""
    return np.setdiff1d(np.arange(model.p), model.integration_error_columns)


def _disturbances(c: Certificate) -> list[Statement]:
    """With disturbances, what the tables and the reach steps are about (the integration
    error of a validated model is said by _the_map)."""
    model = c.model
    own = _own_disturbances(model)
    if not own.size:
        return []
    lo, hi = (b[own].tolist() for b in model.disturbance_bounds)
    names = [model.disturbance_names[i] for i in own]
    return _condition(
        f"Disturbances: every guarantee holds whatever disturbance w in [{lo}, {hi}] "
        f"({', '.join(names)}) occurs at each step, chosen by an adversary "
        f"who may see the state and the input. q_low bounds from below the robust Q-value "
        f"(the worst case over the disturbances) and q_high bounds from above the best case; "
        f"the reach steps hold for every disturbance sequence.")
