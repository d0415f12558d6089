"""Validated integration (issue 15): every method's successor sets hold the ODE's solution.

For the bundled pendulum, SCOTS's vehicle, a continuous-time Van der Pol oscillator and a fast
linear mode (rate -50 at dt 0.1, which forces the step control), built with
``integrator="validated"``, states are drawn in cells (grid vertices, corners, edges, one ulp
off edges, interiors) and inputs in input cells or from input values; the solution at dt, by
scipy's DOP853 at rtol = atol = 1e-12 (``Model.flow``), must lie in a stored successor of every
pair holding the sample. A reported miss counts only if mpmath's ``odefun`` at 30 digits
confirms it. Zero confirmed misses are allowed.
"""

from __future__ import annotations

import functools
from typing import Callable

import casadi as ca
import mpmath
import numpy as np
import pytest

import certq
from certq import Abstraction, Model
from certq.models import pendulum, scots_vehicle
from test_soundness import VERTEX_SHARE, holders, join, relation_keys, sample_states, stored

FAST_SAMPLES = 1_000  # per (model, method): 5,000 per model in the default run (the disturbed
# vehicle, whose tapes take a minute to compile, only in the slow sweep)
SLOW_SAMPLES = 200_000  # per (model, method): 10^6 per model in the slow sweep
DIGITS = 30

MpRhs = Callable[[list, list, list], list]


def build_validated(module: object, **options: object) -> Model:
    """A bundled model exactly as its ``build`` makes it, with integrator="validated"."""
    return module.build(integrator="validated", **options)


def _mp_pendulum(y: list, u: list, w: list) -> list:
    return [y[1], -mpmath.mpf(9.81) * mpmath.sin(y[0]) - mpmath.mpf(0.1) * y[1] + u[0]]


def _mp_vehicle(y: list, u: list, w: list) -> list:
    alpha = mpmath.atan(mpmath.tan(u[1]) / 2)
    d = [u[0] * mpmath.cos(alpha + y[2]) / mpmath.cos(alpha),
         u[0] * mpmath.sin(alpha + y[2]) / mpmath.cos(alpha), u[0] * mpmath.tan(u[1])]
    return [a + b for a, b in zip(d, w)] if w else d


def _mp_van_der_pol(y: list, u: list, w: list) -> list:
    return [y[1], (1 - y[0] ** 2) * y[1] - y[0] + u[0]]


def _mp_van_der_pol_disturbed(y: list, u: list, w: list) -> list:
    return [y[1], (1 - y[0] ** 2) * y[1] - y[0] + u[0] + w[0]]


def _mp_fast(y: list, u: list, w: list) -> list:
    return [-50 * (y[0] - u[0]), y[0] - y[1]]


def van_der_pol(**options: object) -> Model:
    """dx/dt = v, dv/dt = (1 - x^2) v - x + u on [-3, 3]^2, u in [-1, 1], dt = 0.1."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return Model(x, u, ca.vertcat(x[1], (1 - x[0] ** 2) * x[1] - x[0] + u),
                 ([-3.0, -3.0], [3.0, 3.0]), ([-1.0], [1.0]), dt=0.1,
                 goal=([-0.1, -0.1], [0.1, 0.1]), name="van der pol (continuous)", **options)


def van_der_pol_disturbed(**options: object) -> Model:
    """:func:`van_der_pol` with a force |w| <= 0.1 on dv/dt, held over each period."""
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("w")
    return Model(x, u, ca.vertcat(x[1], (1 - x[0] ** 2) * x[1] - x[0] + u + w),
                 ([-3.0, -3.0], [3.0, 3.0]), ([-1.0], [1.0]), dt=0.1, w=w,
                 disturbance_bounds=([-0.1], [0.1]), name="disturbed van der pol", **options)


def fast_mode(**options: object) -> Model:
    """A fast linear mode: dx/dt = -50 (x - u), dy/dt = x - y, on [-1, 1]^2, dt = 0.1."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return Model(x, u, ca.vertcat(-50 * (x[0] - u), x[0] - x[1]), ([-1.0, -1.0], [1.0, 1.0]),
                 ([-1.0], [1.0]), dt=0.1, name="fast mode", **options)


@functools.cache
def model(name: str) -> Model:
    """The validated models of the sweep, built once."""
    return {"pendulum": lambda: build_validated(pendulum),
            "scots_vehicle": lambda: build_validated(scots_vehicle),
            "scots_vehicle_disturbed": lambda: build_validated(scots_vehicle, disturbance=0.05),
            "van_der_pol": lambda: van_der_pol(integrator="validated"),
            "van_der_pol_disturbed": lambda: van_der_pol_disturbed(integrator="validated"),
            "fast_mode": lambda: fast_mode(integrator="validated")}[name]()


MP_RHS: dict[str, MpRhs] = {"pendulum": _mp_pendulum, "scots_vehicle": _mp_vehicle,
                            "scots_vehicle_disturbed": _mp_vehicle,
                            "van_der_pol": _mp_van_der_pol,
                            "van_der_pol_disturbed": _mp_van_der_pol_disturbed,
                            "fast_mode": _mp_fast}
FAST_MODELS = ["pendulum", "scots_vehicle", "van_der_pol", "van_der_pol_disturbed", "fast_mode"]
GRIDS = {"pendulum": ((30, 34), (120, 130)), "scots_vehicle": ((12, 13, 10), (40, 40, 24)),
         "scots_vehicle_disturbed": ((12, 13, 10), (30, 30, 20)),
         "van_der_pol": ((30, 34), (120, 130)), "van_der_pol_disturbed": ((30, 34), (120, 130)),
         "fast_mode": ((30, 34), (120, 130))}


# ------------------------------------------------------------------------------ reference
def mp_flow(name: str, m: Model, x: np.ndarray, u: np.ndarray, w: np.ndarray) -> list:
    """The solution over one transition by mpmath's Taylor-series ``odefun`` at DIGITS digits,
    from the floats x, u and the model's disturbance column w (its user part, per period)."""
    rhs = MP_RHS[name]
    per = m.p // m.steps_per_transition
    user = per - (m.n if m.integrator == "validated" else 0)
    y = [mpmath.mpf(float(v)) for v in x]
    uu = [mpmath.mpf(float(v)) for v in u]
    with mpmath.workdps(DIGITS):
        for i in range(m.steps_per_transition):
            ww = [mpmath.mpf(float(v)) for v in w[i * per:i * per + user]]
            sol = mpmath.odefun(lambda t, z: rhs(z, uu, ww), 0, y)
            y = list(sol(mpmath.mpf(m.dt)))
    return y


def _held(abst: Abstraction, m: Model, y: list, s: int, a: int) -> bool:
    """Whether the (mpmath) point y is held by a stored successor of pair (s, a): a closed
    cell, OUTSIDE beyond the box, or GOAL beyond it inside the goal."""
    succ = abst.successors(s, a)
    lo, hi = m.state_bounds
    inside = all(lo[i] <= y[i] <= hi[i] for i in range(m.n))
    if not inside:
        goal = m.goal is not None and all(m.goal[0][i] <= y[i] <= m.goal[1][i]
                                          for i in range(m.n))
        return bool(np.isin(abst.n_cells, succ) or (goal and np.isin(abst.n_cells + 1, succ)))
    cells = succ[succ < abst.n_cells]
    c_lo, c_hi = abst.cell_bounds(cells)
    return any(all(c_lo[k, i] <= y[i] <= c_hi[k, i] for i in range(m.n))
               for k in range(len(cells)))


# ------------------------------------------------------------------------------ the check
def reported_misses(m: Model, abst: Abstraction, X: np.ndarray, U: np.ndarray,
                    W: np.ndarray) -> tuple[int, list[tuple[int, int, int]]]:
    """The number of samples held by some non-terminal pair, and the (row, cell, input) whose
    reference solution (``Model.flow``) is not a stored successor."""
    terminal = abst.goal_inside | abst.avoid_inside
    rs, s = holders(X, abst.cell_of, abst.cell_bounds)
    rs, s = rs[~terminal[s]], s[~terminal[s]]
    ru, a = holders(U, abst.input_of, abst.input_bounds)
    rows, s, a = join(rs, s, ru, a, len(X))
    Y = m.flow(X, U, W)
    s_lo, s_hi = m.state_bounds
    in_box = np.all((Y >= s_lo) & (Y <= s_hi), axis=1)
    target = np.where(in_box, abst.cell_of(np.where(in_box[:, None], Y, s_lo)), abst.n_cells)
    pair = s * abst.n_inputs + a
    keys, width = relation_keys(abst), abst.n_cells + 2
    ok = stored(keys, width, pair, target[rows]) | \
        ((~in_box & m.in_goal(Y))[rows] & stored(keys, width, pair, abst.n_cells + 1))
    bad = np.flatnonzero(~ok)
    return int(np.unique(rows).size), list(zip(rows[bad], s[bad], a[bad]))


def confirmed(name: str, m: Model, abst: Abstraction, X: np.ndarray, U: np.ndarray,
              W: np.ndarray, misses: list, limit: int = 20) -> list[str]:
    """The misses that mpmath confirms, described; more than ``limit`` reported misses are a
    failure of their own (reference noise is rare: each one is confirmed or refuted)."""
    out = []
    for r, s, a in misses[:limit]:
        y = mp_flow(name, m, X[r], U[r], W[r])
        if not _held(abst, m, y, s, a):
            out.append(f"x={X[r].tolist()} u={U[r].tolist()} w={W[r].tolist()} "
                       f"phi={[float(v) for v in y]} cell={s} input={a} "
                       f"successors={abst.successors(s, a).tolist()[:12]}")
    if len(misses) > limit:
        out.append(f"{len(misses)} reported misses, more than the {limit} mpmath checks")
    return out


def samples(m: Model, abst: Abstraction, n: int, rng: np.random.Generator
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n samples (X, U, W): X, U as test_soundness samples them (grid vertices, then random
    live pairs); W draws the user's disturbances in their box (the integration-error columns
    are ignored)."""
    X, U = sample_states(abst, n, rng)
    n = len(X)
    lo, hi = m.disturbance_bounds
    W = np.where(np.isin(np.arange(m.p), m.integration_error_columns), 0.0,
                 np.minimum(lo + rng.random((n, m.p)) * (hi - lo), hi))
    return X, U, W


def alphabets(m: Model) -> list[dict]:
    """Input values (corners and centre, or SCOTS's values thinned) and 2 cells per input."""
    lo, hi = m.input_bounds
    if m.m == 2:
        values = scots_vehicle.INPUT_VALUES[::4]
    else:
        values = np.array([lo, (lo + hi) / 2, hi])
    return [{"input_values": values}, {"inputs": (2,) * m.m}]


def run(name: str, method: str, grid: int, budget: int, seed: int) -> None:
    m = model(name)
    rng = np.random.default_rng(seed)
    checked, failures = 0, []
    configs = alphabets(m)
    for alphabet in configs:
        abst = certq.abstract(m, cells=GRIDS[name][grid], enclosure=method, **alphabet)
        X, U, W = samples(m, abst, budget // len(configs), rng)
        k, misses = reported_misses(m, abst, X, U, W)
        checked += k
        failures += confirmed(name, m, abst, X, U, W, misses)
    assert not failures, "\n".join(failures)
    # The vertex share may fall on terminal cells (the vehicle's walls); the rest may not.
    assert checked >= (1 - VERTEX_SHARE) * budget, f"only {checked} of {budget} samples checked"


# The vehicle's jacobian tapes take 40 s to compile on an empty cache; the slow sweep runs them.
@pytest.mark.parametrize("name, method", [(name, method) for name in FAST_MODELS
                                          for method in certq.METHODS
                                          if (name, method) != ("scots_vehicle", "jacobian")])
def test_validated_successors_hold_the_solution(name: str, method: str) -> None:
    run(name, method, 0, FAST_SAMPLES, seed=1)


@pytest.mark.slow
@pytest.mark.parametrize("method", certq.METHODS)
@pytest.mark.parametrize("name", list(MP_RHS))
def test_validated_successors_hold_the_solution_full_sweep(name: str, method: str) -> None:
    run(name, method, 1, SLOW_SAMPLES, seed=2)
