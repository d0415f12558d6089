"""certq.certify: abstraction, solution and every guarantee certq can state, in one report.

certify runs in named steps: check the arguments, abstract the model, solve (or learn) the two
tables, compute the guarantees (certq.certificate.guarantees, the a-priori bounds of
certq.certificate.apriori), and assemble the :class:`certq.certificate.report.Certificate` with
its statements (certq.certificate.statements).
"""

from __future__ import annotations

import difflib
import inspect
import time
from contextlib import contextmanager
from typing import Callable, Iterator

import numpy as np

from certq._checks import (Progress, check_choice, check_count, check_gamma, check_horizon,
                           check_instance, check_real, renamed)
from certq.abstraction import METHODS, Abstraction, abstract
from certq.certificate.apriori import eps_corrected, paper_bound
from certq.certificate.guarantees import (Reach, gap_profile, half_widths, iterate_gap,
                                          lmi_check, posterior, reach)
from certq.certificate.lipschitz import lipschitz_constants
from certq.certificate.report import Certificate, plain
from certq.certificate.statements import statements
from certq.model import Model
from certq.refinement import Refinement, Round, refine as refine_grid
from certq.solution import Solution
from certq.solvers import OBJECTIVES, SOUND_SOLVERS, learn, solve

DEFAULT_CELLS = 160_000
"""certify's default number of cells, split evenly over the state dimensions (400 x 400)."""

ProgressFactory = Callable[[str], Progress]

SAFETY_APRIORI = ("the objective is safety, whose tables hold 0 and the failure value; the "
                  "a-priori bounds are about the discounted values of a reward")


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


def certify(model: Model, *, cells: object = None, widths: object = None, inputs: object = None,
            input_widths: object = None, input_values: object = None, gamma: float = 0.99,
            enclosure: str | None = None, solver: str = "vi", horizon: int | None = None,
            L_A: float = 0.0, start: tuple | None = None, progress: ProgressFactory | None = None,
            method: str | None = None, eta: object = None, mu: object = None,
            objective: str | None = None, refine: int | None = None,
            **solver_options: object) -> Certificate:
    """Abstract ``model``, solve (or learn) the two tables, and state every guarantee.

    Args:
        cells / widths: the state grid: cells per dimension, or the largest cell widths
            (default :func:`default_cells`: about 160,000 cells).
        inputs / input_widths / input_values: the input set: input cells per dimension, their
            largest widths, or a finite list of values (default :func:`default_input_values`:
            the corners and the centre of the input box, e.g. -1, 0, 1 for the mountain cars).
        gamma: discount in (0, 1).
        enclosure: a sound over-approximation of ``certq.METHODS`` (default ``"jacobian"``).
        solver: ``"vi"`` (certq.solve: the graph games where they apply, else value
            iteration) or ``"q-learning"`` (certq.learn, made sound by the residual shift).
        horizon: N >= 0 for the finite-horizon bounds: the corrected and paper bounds of the
            N-th iterates, compared with the exact N-th iterate gap (``iterate_gap``). None:
            their limits, for the fixed points.
        L_A: the paper's Lemma 1 constant for state-dependent input sets (certq's input set is
            the same everywhere: 0 is exact).
        start: a box (lo, hi) of initial states whose certified steps to the goal are reported
            (for ``"safety"``: whether every one of them is kept safe).
        objective: ``"reach"`` (the default when the model has a goal: the tables of its
            reward and the reach certificate) or ``"safety"`` (the safety games of
            ``certq.solve``: the cells the ``"safe"`` controller keeps in the state box and out
            of the avoid boxes forever; needs ``solver="vi"`` and no ``horizon``).
        refine: N, the most leaves: refine the grid adaptively (:mod:`certq.refinement`):
            split the leaves the closed loop may visit from ``start`` (without one, the
            winning set's boundary), largest gap first, until N leaves, each round rebuilding
            only what its split changes; the certificate is of the last round. Needs
            ``solver="vi"``, no horizon and an enclosure bounded per leaf (not "lipschitz").
        progress: a factory ``label -> callable(done, total)`` such as
            ``certq.ui.progress.ProgressBar``.
        method / eta / mu: the deprecated names of ``enclosure``, ``widths``, ``input_widths``.
        solver_options: passed to certq.solve (whose own ``solver`` stays "auto") or
            certq.learn.
    """
    given = "enclosure" if method is None else "method"  # the name an error should use
    enclosure = renamed(enclosure, method, "enclosure", "method", "jacobian")
    widths = renamed(widths, eta, "widths", "eta", None)
    input_widths = renamed(input_widths, mu, "input_widths", "mu", None)
    gamma, horizon = _check_arguments(model, gamma, solver, horizon, L_A, (given, enclosure),
                                      start, objective)
    _check_solver_options(solver, solver_options)
    bar = progress if progress is not None else (lambda label: None)
    if refine is not None:
        _check_refine(refine, solver, horizon)
    timings: dict[str, float] = {}
    grid = (cells, widths, inputs, input_widths, input_values)
    abst, sol, rounds = _tables_of(model, grid, refine, dict(
        gamma=gamma, enclosure=enclosure, solver=solver, objective=objective, start=start),
        solver_options, bar, timings)
    return _assemble(abst, sol, gamma, horizon, L_A, start, timings, bar, rounds)


def _tables_of(model: Model, grid: tuple, refine: int | None, run: dict, solver_options: dict,
               bar: ProgressFactory, timings: dict[str, float]
               ) -> tuple[Abstraction, Solution, list[Round] | None]:
    """The abstraction and the tables, timed: abstracted and solved, or with ``refine`` grown
    by the refinement loop (and its rounds)."""
    if refine is not None:
        with _timed(timings, "refine"):
            grown = _refine(model, grid, dict(
                leaves=refine, start=run["start"], gamma=run["gamma"],
                enclosure=run["enclosure"], objective=run["objective"],
                progress=bar("refine"), solve_options=solver_options))
        return grown.abstraction, grown.solution, grown.rounds
    with _timed(timings, "abstract"):
        abst = _abstract(model, *grid, run["enclosure"], bar("abstract"))
    with _timed(timings, "solve"):
        sol = _tables(abst, run["gamma"], run["solver"], bar,
                      dict(solver_options, objective=run["objective"]))
    return abst, sol, None


def _check_arguments(model: object, gamma: object, solver: object, horizon: object,
                     L_A: object, enclosure: tuple[str, object], start: object,
                     objective: object) -> tuple[float, int | None]:
    """Every argument certify checks before any work; returns gamma and the horizon.
    ``enclosure`` is (the name it was given by, its value)."""
    check_instance(model, Model, "model")
    gamma = check_gamma(gamma)
    check_choice(solver, "solver", SOUND_SOLVERS)
    check_choice(enclosure[1], enclosure[0], METHODS, " (sound over-approximations)")
    horizon = check_horizon(horizon)  # 0 too: the bounds of the initial tables, a gap of 0
    check_real(L_A, "L_A", finite=True, least=0)
    if start is not None and (not isinstance(start, (tuple, list)) or len(start) != 2):
        raise ValueError(f"start must be a box (lo, hi), got {start!r}")
    if objective is not None:
        check_choice(objective, "objective", OBJECTIVES)
    if objective == "reach" and model.goal is None:
        raise ValueError(f"objective='reach' needs a goal; the model {model.name!r} has none")
    if objective == "safety" and (solver != "vi" or horizon is not None):
        raise ValueError("objective='safety' is solved by its games: it needs solver='vi' "
                         "and no horizon")
    return gamma, horizon


# What certify sets itself of the function that fills the tables: not a solver option.
_SET_BY_CERTIFY = {"abst", "gamma", "progress", "objective", "solver", "method"}


def _check_solver_options(solver: str, options: dict) -> None:
    """Refuse a keyword that neither certify nor the solver it calls takes, before any work,
    as Python would refuse it of certify (with the close names)."""
    function = solve if solver == "vi" else learn
    taken = set(inspect.signature(function).parameters) - _SET_BY_CERTIFY
    for name in options:
        if name not in taken:
            known = taken | set(inspect.signature(certify).parameters) - {"solver_options"}
            close = difflib.get_close_matches(name, sorted(known), n=2)
            hint = f"; did you mean {' or '.join(map(repr, close))}?" if close else ""
            raise TypeError(f"certify() got an unexpected keyword argument {name!r} (its "
                            f"solver {solver!r} takes {', '.join(sorted(taken))}){hint}")


@contextmanager
def _timed(timings: dict[str, float], step: str,
           bar: ProgressFactory | None = None) -> Iterator[None]:
    """Record the seconds the block takes as ``timings[step]``; with ``bar``, report the step
    as a phase of one unit of work, begun and done."""
    phase = bar(step) if bar is not None else None
    if phase is not None:
        phase(0, 1)
    t0 = time.perf_counter()
    yield
    timings[step] = time.perf_counter() - t0
    if phase is not None:
        phase(1, 1)


def _abstract(model: Model, cells: object, widths: object, inputs: object,
              input_widths: object, input_values: object, enclosure: str,
              progress: Progress | None) -> Abstraction:
    """The abstraction, with certify's default grid and input values where none is given."""
    if cells is None and widths is None:
        cells = default_cells(model.n)
    if inputs is None and input_widths is None and input_values is None:
        input_values = default_input_values(model)
    return abstract(model, cells, widths=widths, inputs=inputs, input_widths=input_widths,
                    input_values=input_values, enclosure=enclosure, progress=progress)


def _check_refine(refine: object, solver: str, horizon: int | None) -> None:
    """What ``refine=`` asks of certify's other arguments, checked before any work (the
    refinement checks its own, the enclosure among them, before it builds)."""
    check_count(refine, "refine", 1)
    if solver != "vi" or horizon is not None:
        raise ValueError("refine= solves each round with certq.solve: it needs solver='vi' "
                         "and no horizon")


def _refine(model: Model, grid: tuple, options: dict) -> Refinement:
    """certq.refinement.refine from certify's grid and inputs ``grid`` = (cells, widths,
    inputs, input_widths, input_values), its defaults filled in."""
    cells, widths, inputs, input_widths, input_values = grid
    if cells is None and widths is None:
        cells = default_cells(model.n)
    if inputs is None and input_widths is None and input_values is None:
        input_values = default_input_values(model)
    return refine_grid(model, cells, widths=widths, inputs=inputs,
                       input_widths=input_widths, input_values=input_values, **options)


def _tables(abst: Abstraction, gamma: float, solver: str, bar: ProgressFactory,
            options: dict) -> Solution:
    """The two tables, solved (``"vi"``, for ``options["objective"]``) or learned
    (``"q-learning"``, the model's reward)."""
    if solver == "vi":
        return solve(abst, gamma, progress=bar("solve"), **options)
    options.pop("objective")
    return learn(abst, gamma, progress=bar("learn"), **options)


def _assemble(abst: Abstraction, sol: Solution, gamma: float, horizon: int | None, L_A: float,
              start: tuple | None, timings: dict[str, float], bar: ProgressFactory,
              rounds: list[Round] | None = None) -> Certificate:
    """Every guarantee of the tables, timed step by step, in one Certificate."""
    gap = posterior(abst, sol)
    with _timed(timings, "lipschitz", bar):
        values = abst.inputs.centres if abst.inputs.is_finite_set else None
        L = lipschitz_constants(abst.model, input_values=values)
    with _timed(timings, "bounds", bar):
        bounds = _bounds(abst, sol, gamma, horizon, L, L_A)
    with _timed(timings, "reach", bar):
        goal = reach(abst, gap.low_policy, start) if sol.objective != "safety" else \
            Reach(None, abst.grid.share(sol.winning), None)
    winning = sol.winning if sol.objective == "safety" else \
        None if goal.steps is None else np.isfinite(goal.steps)
    box = None if start is None else (np.asarray(start[0], float).tolist(),
                                      np.asarray(start[1], float).tolist())
    cert = Certificate(abstraction=abst, solution=sol, gamma=gamma, horizon=horizon,
                       epsilon=gap.epsilon, gap_map=gap.gap_map, lipschitz=plain(L),
                       reach_steps=goal.steps, winning_share=goal.winning_share, start=box,
                       start_steps=goal.start_steps, timings=timings, rounds=rounds,
                       gap_profile=gap_profile(abst, sol, gap, winning), **bounds)
    cert.conditions, cert.notes = statements(cert)
    return cert


def _bounds(abst: Abstraction, sol: Solution, gamma: float, horizon: int | None, L: dict,
            L_A: float) -> dict:
    """The a-priori bounds (not for safety tables), the LMI and the exact iterate gap, as
    Certificate fields."""
    eta, mu = half_widths(abst)
    if sol.objective == "safety":
        apriori = (np.inf, SAFETY_APRIORI)
    else:
        corrected = eps_corrected(abst, gamma, horizon, lipschitz=L, L_A=L_A)
        apriori = (corrected.epsilon, corrected.reason)
    return {"epsilon_apriori": apriori[0], "apriori_reason": apriori[1],
            "epsilon_paper": paper_bound(L, gamma, horizon, eta, mu, L_A),
            "lmi": plain(lmi_check(L, gamma, L_A, eta, mu)),
            "iterate_gap": iterate_gap(abst, sol, gamma, horizon)}
