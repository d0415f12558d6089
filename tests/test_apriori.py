"""Tests of certq.certificate.apriori and .discretization: the corrected bound against exact
iterate gaps, the paper's erratum, Theorem 4, and select_discretization."""

from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np
import pytest

import certq
from lipschitz_models import clip as _clip
from lipschitz_models import contraction, van_der_pol
from certq.certificate.apriori import (eps_apriori, eps_corrected, paper_bound, successor_spread,
                                       value_lipschitz)
from certq.certificate.discretization import select_discretization
from certq.certificate.lipschitz import lipschitz_constants
from certq.certificate.stability import lipschitz_recursion
from certq.solvers.value_iteration import solve

HORIZONS = (1, 2, 5, 10, 20, 50)
GAMMA = 0.9


def pendulum() -> certq.Model:
    """Damped pendulum, Euler dt = 0.1, clipped, quadratic reward with effort."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    dt = 0.1
    f = ca.vertcat(x[0] + dt * x[1], x[1] + dt * (-9.81 * ca.sin(x[0]) - 0.5 * x[1] + u))
    return certq.Model(x, u, _clip(f, [-np.pi, -4], [np.pi, 4]), ([-np.pi, -4], [np.pi, 4]),
                       ([-2], [2]), reward=-(x[0] ** 2 + 0.1 * x[1] ** 2 + 0.01 * u ** 2),
                       name="pendulum_clipped")


def linear() -> certq.Model:
    """x' = clip(A x + B u), quadratic reward."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.mtimes(ca.DM([[1.0, 0.1], [-0.1, 0.9]]), x) + ca.DM([0.0, 0.1]) * u
    return certq.Model(x, u, _clip(f, [-1, -1], [1, 1]), ([-1, -1], [1, 1]), ([-1], [1]),
                       reward=-(x[0] ** 2 + x[1] ** 2 + 0.1 * u ** 2), name="linear_clipped")


CASES = [(van_der_pol, (20, 40, 80)), (pendulum, (20, 40, 80)), (linear, (20, 40, 80)),
         (contraction, (20, 80, 320))]


def _gap(sol) -> float:
    return float(np.max(sol.q_high - sol.q_low))


def _sweep(make, grids):
    """(model, grid, inputs, N, exact gap, corrected, a-priori, paper half-width) rows."""
    model = make()
    rows = []
    for c, inputs in itertools.product(grids, ({"inputs": (4,)}, {"input_values": [-1, 0, 1]})):
        abst = certq.abstract(model, (c,) * model.n, enclosure="hybrid", **inputs)
        values = abst.inputs.centres if abst.inputs.is_finite_set else None
        L = lipschitz_constants(model, input_values=values)
        eta = max(float(np.max(h)) for h in abst.grid.half_widths)
        mu = float(np.max(abst.inputs.half_widths))
        bound = eps_corrected(abst, GAMMA, max(HORIZONS), lipschitz=L)
        assert bound.reason == ""
        for N in HORIZONS:
            exact = _gap(solve(abst, GAMMA, iterations=N))
            rows.append((model.name, c, next(iter(inputs)), N, exact, bound.per_step[N],
                         eps_apriori(L, GAMMA, N, eta, mu, reward_magnitude=20.0),
                         paper_bound(L, GAMMA, N, eta, mu)))
    return rows


@pytest.fixture(scope="module")
def sweep() -> list[tuple]:
    return [row for make, grids in CASES for row in _sweep(make, grids)]


def test_corrected_bound_is_never_below_the_exact_gap(sweep: list[tuple]) -> None:
    """Acceptance: 4 models x 3 grids x 2 input sets x N in 1..50."""
    assert len(sweep) == 4 * 3 * 2 * len(HORIZONS)
    below = [r for r in sweep if r[5] < r[4]]
    assert not below, below
    # The model-constant version is above it too on these abstractions (its assumptions hold).
    assert not [r for r in sweep if r[6] < r[4]]


def test_corrected_bound_is_exact_at_one_step(sweep: list[tuple]) -> None:
    """q^(1) gap is g_high - g_low: the bound adds only the rounding margin."""
    for r in sweep:
        if r[3] == 1:
            assert r[5] == pytest.approx(r[4], rel=1e-12, abs=1e-12), r


def test_paper_bound_is_violated_erratum(sweep: list[tuple]) -> None:
    """Theorem 5 fails: below the exact gap on every model, in both readings of eta."""
    half = {r[0] for r in sweep if r[7] < r[4]}
    width = {r[0] for r in sweep if 2 * r[7] < r[4]}
    assert half == {"vdp_clipped", "pendulum_clipped", "linear_clipped", "contraction"}
    assert {"linear_clipped", "contraction"} <= width


def test_paper_bound_fails_on_a_constant_map() -> None:
    """The cleanest counterexample: x' = 0.55, g = x on [0, 1] with 10 cells of width W.

    The true Q is 1-Lipschitz (L_fx = 0), so Theorem 5 claims a gap of at most W for all k;
    the abstraction only knows 0.55 lies in [0.5, 0.6], so the gap is W (1 - gamma^k) / (1 -
    gamma). The corrected bound equals it (one successor cell: no spread).
    """
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    m = certq.Model(x, u, 0.55 + 0 * x, ([0], [1]), ([0], [0]), reward=x, name="constant")
    abst = certq.abstract(m, (10,), input_values=[[0.0]], enclosure="hybrid")
    L = lipschitz_constants(m, input_values=[[0.0]])
    assert L["L_fx"] == 0.0 and L["L_gx"] == 1.0
    for k in (1, 2, 5, 30):
        exact = _gap(solve(abst, GAMMA, iterations=k))
        assert exact == pytest.approx(0.1 * (1 - GAMMA ** k) / (1 - GAMMA), rel=1e-9)
        width_reading = 2 * paper_bound(L, GAMMA, k, 0.05, 0.0)
        assert width_reading == pytest.approx(0.1)
        if k > 1:
            assert width_reading < exact
        assert eps_corrected(abst, GAMMA, k, lipschitz=L).epsilon == \
            pytest.approx(exact, rel=1e-9)


def test_unbounded_horizon_bounds_the_fixed_point() -> None:
    model = contraction()
    for kw in ({"inputs": (4,)}, {"input_values": [-1, 0, 1]}):
        abst = certq.abstract(model, (80,), enclosure="hybrid", **kw)
        sol = solve(abst, GAMMA, solver="vi", tol=1e-12)
        limit = eps_corrected(abst, GAMMA, None)
        finite = eps_corrected(abst, GAMMA, 200)
        assert math.isfinite(limit.epsilon)
        assert _gap(sol) <= limit.epsilon
        assert np.all(finite.per_step <= limit.epsilon)


def test_spread_from_the_successor_indices() -> None:
    abst = certq.abstract(linear(), (20, 20), input_values=[-1, 0, 1], enclosure="hybrid")
    spread = successor_spread(abst)
    width = 0.1
    for p in np.random.default_rng(0).choice(abst.n_pairs, 200):
        s, a = divmod(int(p), abst.n_inputs)
        idx = np.array(np.unravel_index(abst.successors(s, a), abst.grid.shape))
        span = idx.max(axis=1) - idx.min(axis=1)
        assert spread.to_any[p] == pytest.approx(width * span.max(), rel=1e-9)
        assert spread.between[p] == pytest.approx(width * max(span.max() - 1, 0), rel=1e-9,
                                                  abs=1e-15)
        assert spread.single[p] == (span.max() == 0)


def test_theorem4_value_lipschitz_constant_holds_on_true_values() -> None:
    """V^(k) of the true 1-D contraction (3 inputs, by enumeration) is L_V^(k)-Lipschitz."""
    model = contraction()
    values = np.array([-1.0, 0.0, 1.0])
    L = lipschitz_constants(model, input_values=values[:, None])
    K = 5
    L_V = value_lipschitz(L, GAMMA, K)
    rows = lipschitz_recursion(L["L_fx"], L["L_fu"], L["L_gx"], L["L_gu"], GAMMA, K)
    assert np.all(L_V >= rows[:, 0]) and np.allclose(L_V, rows[:, 0], rtol=1e-12)
    X = np.linspace(-1, 1, 401)

    def value(x: np.ndarray, k: int) -> np.ndarray:
        if k == 0:
            return np.zeros_like(x)
        q = [model.reward_at(x[:, None], np.full((x.size, 1), v))
             + GAMMA * value(model.step(x[:, None], np.full((x.size, 1), v))[:, 0], k - 1)
             for v in values]
        return np.max(q, axis=0)

    for k in range(1, K + 1):
        V = value(X, k)
        slopes = np.abs(np.diff(V)) / np.diff(X)
        assert slopes.max() <= L_V[k] * (1 + 1e-9)


def test_paper_bound_is_the_printed_formula() -> None:
    L = {"L_fx": 0.5, "L_fu": 0.2, "L_gx": 1.0, "L_gu": 0.3}
    rows = lipschitz_recursion(0.5, 0.2, 1.0, 0.3, 0.9, 7, L_A=0.1)
    got = paper_bound(L, 0.9, 7, 0.01, 0.02, L_A=0.1)
    assert got == pytest.approx(rows[-1, 0] * 0.01 + rows[-1, 1] * 0.02, rel=1e-14)
    assert got >= rows[-1, 0] * 0.01 + rows[-1, 1] * 0.02
    # Assumptions 1 and 2 fail with an infinite constant: no number, even where 0 * inf = 0.
    assert paper_bound({**L, "L_fx": math.inf, "L_gx": 0.0}, 0.9, 7, 0.01, 0.0) == math.inf


def test_not_applicable_says_why() -> None:
    gym = certq.abstract(certq.load_model("mountain_car_gym"), (40, 40),
                         input_values=[-1, 0, 1])
    b = eps_corrected(gym, 0.99, 10)
    assert b.epsilon == math.inf and "terminal" in b.reason
    assert np.all(np.isinf(b.per_step))
    jac = certq.abstract(van_der_pol(), (20, 20), input_values=[-1, 0, 1])
    b = eps_corrected(jac, GAMMA, 5)
    assert b.epsilon == math.inf and "OUTSIDE" in b.reason and "hybrid" in b.reason
    centre = certq.abstract(linear(), (20, 20), input_values=[-1, 0, 1], enclosure="centre")
    assert "over-approximate" in eps_corrected(centre, GAMMA, 5).reason
    vdp = certq.abstract(van_der_pol(), (20, 20), input_values=[-1, 0, 1], enclosure="hybrid")
    b = eps_corrected(vdp, GAMMA, None)  # gamma L_fx = 0.9 * 1.2 > 1
    assert b.epsilon == math.inf and "diverges" in b.reason


@pytest.mark.parametrize(("make", "epsilon", "horizon", "kw"), [
    (contraction, 1.0, None, {"inputs": None}),
    (contraction, 0.2, 20, {"input_values": [[-1.0], [0.0], [1.0]]}),
    (linear, 3.0, 10, {"input_values": [[-1.0], [0.0], [1.0]]}),
])
def test_selected_grid_meets_epsilon(make, epsilon: float, horizon, kw: dict) -> None:
    model = make()
    plan = select_discretization(model, epsilon, GAMMA, horizon,
                                 input_values=kw.get("input_values"))
    assert plan.epsilon <= epsilon and plan.target == epsilon
    abst = certq.abstract(model, enclosure="hybrid", **plan.abstract_kwargs())
    assert abst.n_pairs == plan.n_pairs
    if horizon is None:
        exact = _gap(solve(abst, GAMMA, solver="vi", tol=1e-12))
    else:
        exact = _gap(solve(abst, GAMMA, iterations=horizon))
    assert exact <= epsilon
    assert eps_corrected(abst, GAMMA, horizon).epsilon <= plan.epsilon
    # The plan is the coarsest of its shape: 20% coarser cells miss the target a priori.
    coarse = eps_apriori(plan.lipschitz, GAMMA, horizon, plan.eta * 1.2, plan.mu * 1.2,
                         reward_magnitude=2.0)
    assert coarse > epsilon


def test_select_discretization_verify_builds_and_checks() -> None:
    plan = select_discretization(contraction(), 0.3, GAMMA, 10, verify=True)
    assert plan.verified is not None and plan.verified <= 0.3


def test_select_discretization_takes_enclosure_and_its_old_name() -> None:
    """method= is the deprecated name of enclosure=: the same plan, with a warning."""
    new = select_discretization(contraction(), 0.3, GAMMA, 10, enclosure="interval", verify=True)
    with pytest.warns(DeprecationWarning, match="method= is deprecated"):
        old = select_discretization(contraction(), 0.3, GAMMA, 10, method="interval", verify=True)
    assert new == old
    with pytest.raises(TypeError, match="enclosure= only"):
        select_discretization(contraction(), 0.3, GAMMA, 10, enclosure="interval",
                              method="interval")


def test_select_discretization_refuses_what_no_grid_can_do() -> None:
    with pytest.raises(ValueError, match="goal"):
        select_discretization(certq.load_model("mountain_car"), 1.0, 0.9, 10)
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    step = certq.Model(x, u, 0.5 * x + 0.1 * u, ([-1], [1]), ([-1], [1]),
                       reward=ca.if_else(x > 0, 1.0, 0.0))
    with pytest.raises(ValueError, match="L_gx = inf"):
        select_discretization(step, 1.0, 0.9, 10)
    with pytest.raises(ValueError, match="unbounded horizon"):
        select_discretization(van_der_pol(), 1.0, 0.9, None)
    with pytest.raises(ValueError, match="MAX_PAIRS"):
        select_discretization(van_der_pol(), 1e-3, 0.9, 50)
    with pytest.raises(ValueError, match="epsilon"):
        select_discretization(contraction(), 0.0, 0.9, 10)
    with pytest.raises(ValueError, match="gamma"):
        select_discretization(contraction(), 1.0, 1.0, 10)
    with pytest.raises(ValueError, match="horizon"):
        select_discretization(contraction(), 1.0, 0.9, -2)


def test_paper_bound_is_at_least_the_exact_formula() -> None:
    """Theorem 5 as printed, rounded up: L_x^(3) eta for all constants 0.1 fell below the
    exact value when the recursion's sums rounded to nearest."""
    from fractions import Fraction

    L = {"L_fx": 0.1, "L_fu": 0.1, "L_gx": 0.1, "L_gu": 0.1}
    lx = Fraction(0)
    for _ in range(3):  # L_A = 0: L_x^(k) = gamma L_fx L_x^(k-1) + L_gx
        lx = Fraction(0.9) * Fraction(0.1) * lx + Fraction(0.1)
    assert Fraction(paper_bound(L, 0.9, 3, 1.0, 0.0)) >= lx
    assert Fraction(value_lipschitz(L, 0.9, 3)[3]) >= lx


def test_huge_rewards_give_an_infinite_bound_not_zero() -> None:
    """A reward magnitude whose q_max overflows leaves no finite rounding margin: the bound is
    inf (it was 0.0 at horizon 1, below the exact 2 (L_gx eta + L_gu mu), and a ValueError
    beyond)."""
    L = {"L_fx": 0.5, "L_fu": 0.1, "L_gx": 1.0, "L_gu": 0.2}
    for horizon in (1, 3, None):
        assert eps_apriori(L, 0.99, horizon, 0.1, 0.1, reward_magnitude=1e308) == math.inf
        assert eps_apriori(L, 0.99, horizon, 0.1, 0.1, reward_magnitude=math.inf) == math.inf
    # The same for eps_corrected, whose max |q| also counts the tables' start.
    abst = certq.abstract(contraction(), (20,), input_values=[[-1.0], [0.0], [1.0]],
                          enclosure="hybrid")
    for horizon in (1, 3, None):
        b = eps_corrected(abst, GAMMA, horizon, init=-math.inf)
        assert b.epsilon == math.inf and np.all(np.isinf(b.per_step)) and "overflow" in b.reason


@pytest.mark.parametrize("name", ["eta", "mu", "reward_magnitude", "init"])
def test_eps_apriori_refuses_nan_and_negative_sizes(name: str) -> None:
    L = {"L_fx": 0.5, "L_fu": 0.1, "L_gx": 1.0, "L_gu": 0.2}
    args = {"eta": 0.1, "mu": 0.1, "reward_magnitude": 1.0, "init": 0.0}
    for bad in ((math.nan, -1.0) if name != "init" else (math.nan,)):
        with pytest.raises(ValueError, match=name):
            eps_apriori(L, 0.9, 5, **{**args, name: bad})
    if name in ("eta", "mu"):
        with pytest.raises(ValueError, match=name):
            paper_bound(L, 0.9, 5, **{"eta": 0.1, "mu": 0.1, name: math.nan})
