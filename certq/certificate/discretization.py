"""The coarsest uniform grid whose corrected a-priori bound meets a target epsilon.

:func:`select_discretization` inverts :func:`certq.certificate.apriori.eps_apriori`: it asks
the model for its constants, splits the target between the state and the input half-widths,
rounds the cell counts up, and (``verify=True``) checks the built abstraction with
:func:`certq.certificate.apriori.eps_corrected`, refining until the target is met.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from certq._checks import check_gamma, check_horizon, check_instance, check_real, renamed
from certq.abstraction import Grid, abstract
from certq.certificate.apriori import eps_apriori, eps_corrected, value_lipschitz
from certq.certificate.lipschitz import lipschitz_constants
from certq.inclusion import bound_on_grid
from certq.model import Model

MAX_PAIRS = 10**9
"""select_discretization refuses grids of more (cell, input) pairs than this."""


@dataclass(frozen=True)
class Discretization:
    """A uniform grid that meets a target epsilon by the corrected a-priori bound."""

    cells: tuple[int, ...]
    inputs: tuple[int, ...] | None  # input cells per dimension; None with input_values
    input_values: np.ndarray | None
    eta: float  # largest cell half-width
    mu: float  # largest input cell half-width (0 for input values)
    epsilon: float  # eps_apriori of this grid (<= the target)
    target: float
    gamma: float
    horizon: int | None
    lipschitz: dict
    verified: float | None = None  # eps_corrected of the built abstraction, when verified

    @property
    def n_pairs(self) -> int:
        n_in = len(self.input_values) if self.input_values is not None else \
            int(np.prod(self.inputs))
        return int(np.prod(self.cells)) * n_in

    def abstract_kwargs(self) -> dict:
        """Keyword arguments for certq.abstract / certq.certify that build this grid."""
        out: dict = {"cells": self.cells}
        if self.input_values is not None:
            out["input_values"] = self.input_values
        else:
            out["inputs"] = self.inputs
        return out


@dataclass(frozen=True)
class _Request:
    """What select_discretization was asked, with the model's constants it needs."""

    model: Model
    epsilon: float  # the target, as given
    gamma: float
    horizon: int | None
    L_A: float
    lipschitz: dict
    input_values: np.ndarray | None  # (k, m), or None for input cells
    reward_magnitude: float  # bounds |g| over the domain (the rounding margin)

    def bound(self, eta: float, mu: float) -> float:
        """eps_apriori of cells of half-width eta and input cells of half-width mu."""
        return eps_apriori(self.lipschitz, self.gamma, self.horizon, eta, mu, L_A=self.L_A,
                           reward_magnitude=self.reward_magnitude,
                           omega=self.model.disturbance_radius)


def select_discretization(model: Model, epsilon: float, gamma: float, horizon: int | None,
                          L_A: float = 0.0, *, input_values: object = None,
                          enclosure: str | None = None, verify: bool = False,
                          method: str | None = None) -> Discretization:
    """The coarsest uniform grid whose corrected a-priori bound is at most ``epsilon``.

    The bound eps(eta, mu) is linear in the two half-widths, eps = A eta + B mu (plus a
    rounding margin); the number of pairs ~ eta^-n mu^-m is least for A eta = epsilon n / (n+m)
    and B mu = epsilon m / (n+m) (all of epsilon to eta with ``input_values``). Cell counts are
    rounded up, which only shrinks the cells.

    ``verify=True`` builds the abstraction (``enclosure``, default "hybrid"; ``method`` is its
    deprecated name) and checks :func:`eps_corrected`, which
    needs none of eps_apriori's assumptions; while it exceeds ``epsilon``, every count grows by
    a quarter. Raises ValueError when no grid can meet epsilon: the model has terminal sets, the
    reward or dynamics is not Lipschitz, the horizon is unbounded with gamma L_fx >= 1, the
    disturbances alone spread the successors too far, or the grid would exceed MAX_PAIRS
    pairs.
    """
    enclosure = renamed(enclosure, method, "enclosure", "method", "hybrid")
    request = _request(model, epsilon, gamma, horizon, L_A, input_values)
    floor = request.bound(0.0, 0.0)
    if floor >= epsilon:
        raise ValueError(f"no grid meets epsilon={epsilon:g}: the disturbances alone (and the "
                         f"rounding margin) give an a-priori bound of {floor:.4g}")
    cells, inputs = _first_counts(request)
    while True:
        plan = _plan(request, cells, inputs)
        if plan.epsilon > epsilon:  # rounding of the grid's edges: refine once more
            cells = cells + 1
            continue
        if not verify:
            return plan
        verified = _verified(request, plan, enclosure)
        if verified is not None:
            return verified
        cells = np.ceil(cells * 1.25).astype(np.int64)
        if inputs is not None:
            inputs = np.ceil(inputs * 1.25).astype(np.int64)


def _request(model: object, epsilon: object, gamma: object, horizon: object, L_A: float,
             input_values: object) -> _Request:
    """The checked arguments and the model's constants, or the reason no grid meets epsilon."""
    check_instance(model, Model, "model")
    check_real(epsilon, "epsilon", finite=True, positive=True)
    gamma = check_gamma(gamma)
    horizon = check_horizon(horizon)
    if model.goal is not None or model.avoid:
        raise ValueError("the model has a goal or avoid set: the value function jumps at a "
                         "terminal set, so no a-priori bound applies (the a-posteriori epsilon "
                         "and reach certificates still do)")
    values = None if input_values is None else \
        np.asarray(input_values, float).reshape(-1, model.m)
    L = _lipschitz(model, gamma, horizon, L_A, values)
    return _Request(model, epsilon, gamma, horizon, L_A, L, values, _reward_magnitude(model))


def _lipschitz(model: Model, gamma: float, horizon: int | None, L_A: float,
               values: np.ndarray | None) -> dict:
    """The model's Lipschitz constants, if the bound they give can be made small."""
    L = lipschitz_constants(model, input_values=values)
    needed = ["L_fx", "L_gx"] + (["L_fu", "L_gu"] if values is None else [])
    bad = [k for k in needed if math.isinf(L[k])]
    if bad:
        raise ValueError("no grid meets epsilon: " + "; ".join(
            f"{k} = inf ({L['reasons'].get(k, 'unbounded')})" for k in bad))
    if horizon is None and not math.isfinite(value_lipschitz(L, gamma, None, L_A)[0]):
        raise ValueError(f"no grid meets epsilon at an unbounded horizon: the Lipschitz "
                         f"recursion diverges (gamma (L_fx + L_A L_fu) = "
                         f"{gamma * (L['L_fx'] + L_A * L['L_fu']):.4g} >= 1), so the bound "
                         f"grows without limit; give a finite horizon")
    return L


def _reward_magnitude(model: Model) -> float:
    """A bound of |g| over the state box times the input box (times the disturbance box)."""
    s_lo, s_hi = model.state_bounds
    g = bound_on_grid(model.reward, [model.x[k] for k in range(model.n)] + [model.input_axis],
                      [(np.array([[l]]), np.array([[h]])) for l, h in zip(s_lo, s_hi)]
                      + [model.with_disturbances(*model.input_bounds)], "reward").entry(0)
    return float(max(np.max(np.abs(g[0])), np.max(np.abs(g[1]))))


def _first_counts(request: _Request) -> tuple[np.ndarray, np.ndarray | None]:
    """Cell and input cell counts from the bound's slopes A and B (select_discretization)."""
    fixed_inputs = request.input_values is not None
    base = request.bound(0.0, 0.0)
    a = request.bound(1.0, 0.0) - base
    b = 0.0 if fixed_inputs else request.bound(0.0, 1.0) - base
    budget = request.epsilon - base
    if budget <= 0:
        raise ValueError(f"epsilon = {request.epsilon!r} is below the rounding margin {base!r}")
    n, m = request.model.n, (0 if fixed_inputs else request.model.m)
    share_u = m / (n + m) if b > 0 else 0.0
    eta = math.inf if a == 0 else budget * (1 - share_u) / a
    mu = math.inf if b == 0 else budget * share_u / b
    cells = _counts(*request.model.state_bounds, eta)
    return cells, None if fixed_inputs else _counts(*request.model.input_bounds, mu)


def _plan(request: _Request, cells: np.ndarray, inputs: np.ndarray | None) -> Discretization:
    """The grid of these counts and its bound; refused beyond MAX_PAIRS pairs."""
    values = request.input_values
    n_in = len(values) if values is not None else int(np.prod(inputs))
    pairs = math.prod(int(c) for c in cells) * n_in
    if pairs > MAX_PAIRS:
        raise ValueError(f"meeting epsilon = {request.epsilon!r} needs {pairs:.3g} pairs (cells "
                         f"{tuple(int(c) for c in cells)}), over MAX_PAIRS = {MAX_PAIRS:.0e}")
    eta = _half_width(*request.model.state_bounds, cells)
    mu = 0.0 if inputs is None else _half_width(*request.model.input_bounds, inputs)
    return Discretization(cells=tuple(int(c) for c in cells),
                          inputs=None if inputs is None else tuple(int(c) for c in inputs),
                          input_values=values, eta=eta, mu=mu, epsilon=request.bound(eta, mu),
                          target=float(request.epsilon), gamma=request.gamma,
                          horizon=request.horizon, lipschitz=request.lipschitz)


def _verified(request: _Request, plan: Discretization, enclosure: str) -> Discretization | None:
    """``plan`` with eps_corrected of its built abstraction if that meets the target, None if
    a finer grid is needed; an error if the abstraction breaks the bound's conditions."""
    abst = abstract(request.model, enclosure=enclosure, **plan.abstract_kwargs())
    got = eps_corrected(abst, request.gamma, request.horizon, lipschitz=request.lipschitz,
                        L_A=request.L_A)
    if got.epsilon <= request.epsilon:
        return replace(plan, verified=got.epsilon)
    if math.isinf(got.epsilon):
        raise ValueError(f"the built abstraction does not meet the bound's conditions: "
                         f"{got.reason}")
    return None


def _half_width(lo: np.ndarray, hi: np.ndarray, counts: np.ndarray) -> float:
    return float(max(np.max(h) for h in Grid(lo, hi, counts).half_widths))


def _counts(lo: np.ndarray, hi: np.ndarray, half_width: float) -> np.ndarray:
    """Cells per dimension so that every half-width is at most ``half_width``."""
    if math.isinf(half_width):
        return np.ones(lo.size, np.int64)
    counts = np.ceil((hi - lo) / (2.0 * half_width) * (1 + 1e-12))
    return np.clip(counts, 1, MAX_PAIRS + 1).astype(np.int64)  # beyond MAX_PAIRS: refused
