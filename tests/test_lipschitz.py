"""Tests of certq.certificate.lipschitz: exact constants of linear maps, sampled soundness, inf
with reasons."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import certq
from certq.certificate.lipschitz import lipschitz_constants


def _linear_model(A: np.ndarray, B: np.ndarray, c: np.ndarray, d: np.ndarray) -> certq.Model:
    n, m = B.shape
    x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)
    f = ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u)
    g = ca.dot(ca.DM(c), x) + ca.dot(ca.DM(d), u)
    return certq.Model(x, u, f, ([-1.0] * n, [2.0] * n), ([-3.0] * m, [1.0] * m), reward=g)


def test_linear_map_constants_are_the_matrix_norms() -> None:
    rng = np.random.default_rng(3)
    for n, m in [(1, 1), (2, 1), (3, 2)]:
        A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
        c, d = rng.normal(size=n), rng.normal(size=m)
        L = lipschitz_constants(_linear_model(A, B, c, d))
        expected = {"L_fx": np.abs(A).sum(axis=1).max(), "L_fu": np.abs(B).sum(axis=1).max(),
                    "L_gx": np.abs(c).sum(), "L_gu": np.abs(d).sum()}
        for k, v in expected.items():
            assert v <= L[k] <= v * (1 + 1e-12), (k, n, m)
        assert L["reasons"] == {}


def test_zero_derivatives_are_exactly_zero() -> None:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    m = certq.Model(x, u, ca.vertcat(x[0], x[1] + u), ([0, 0], [1, 1]), ([-1], [1]),
                    reward=-1.0)
    L = lipschitz_constants(m)
    assert (L["L_gx"], L["L_gu"]) == (0.0, 0.0)
    assert L["L_fx"] == 1.0 and L["L_fu"] == 1.0


def _sampled_ratios(model: certq.Model, rng: np.random.Generator, n: int = 4000):
    """Largest sampled slopes |f(x)-f(y)|/|x-y| (u fixed), |f(x,u)-f(x,w)|/|u-w| (x fixed), and
    the same for g, each difference first reduced by its floating-point evaluation error."""
    lo, hi = model.state_bounds
    ulo, uhi = model.input_bounds
    X = lo + rng.random((n, model.n)) * (hi - lo)
    # Near pairs probe the local slope, far pairs the global one.
    Y = np.clip(X + rng.normal(size=X.shape) * (hi - lo) * rng.choice([1e-3, 0.3], (n, 1)),
                lo, hi)
    U = ulo + rng.random((n, model.m)) * (uhi - ulo)
    W = ulo + rng.random((n, model.m)) * (uhi - ulo)
    dx = np.abs(X - Y).max(axis=1)
    du = np.abs(U - W).max(axis=1)

    def slope(a: np.ndarray, b: np.ndarray, d: np.ndarray) -> np.ndarray:
        a, b = a.reshape(n, -1), b.reshape(n, -1)
        err = 64 * np.finfo(float).eps * (np.abs(a) + np.abs(b) + 1.0)
        return (np.maximum(np.abs(a - b) - err, 0.0).max(axis=1)) / d

    f_xu = model.step(X, U)
    g_xu = model.reward_at(X, U)
    return {"L_fx": slope(f_xu, model.step(Y, U), dx).max(),
            "L_fu": slope(f_xu, model.step(X, W), du).max(),
            "L_gx": slope(g_xu, model.reward_at(Y, U), dx).max(),
            "L_gu": slope(g_xu, model.reward_at(X, W), du).max()}


@pytest.mark.parametrize("name", ["mountain_car", "van_der_pol", "pendulum", "unicycle"])
def test_constants_bound_sampled_slopes(name: str) -> None:
    model = certq.load_model(name)
    L = lipschitz_constants(model)
    got = _sampled_ratios(model, np.random.default_rng(7))
    for k, v in got.items():
        assert v <= L[k], (name, k, v, L[k])
    # Not absurdly loose either: within a factor 3 of the sampled slope where it is not 0.
    for k in ("L_fx", "L_gx"):
        if got[k] > 0:
            assert L[k] <= 3 * got[k] + 1e-12, (name, k, got[k], L[k])


def test_clipping_keeps_a_finite_constant() -> None:
    """fmin/fmax are Lipschitz: clip(2 x) has constant 2, not inf."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    f = ca.fmin(ca.fmax(2 * x + u, -1), 1)
    m = certq.Model(x, u, f, ([-1], [1]), ([-0.1], [0.1]), reward=ca.fmax(x, 0))
    L = lipschitz_constants(m)
    assert L["L_fx"] == pytest.approx(2.0) and L["L_fu"] == pytest.approx(1.0)
    assert L["L_gx"] == pytest.approx(1.0) and L["reasons"] == {}


def test_input_values_restrict_the_state_constants() -> None:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    m = certq.Model(x, u, x * u, ([-1], [1]), ([-1], [1]), reward=x * u)
    assert lipschitz_constants(m)["L_fx"] == pytest.approx(1.0)
    L = lipschitz_constants(m, input_values=[[0.0], [0.5]])
    assert L["L_fx"] == pytest.approx(0.5) and L["L_gx"] == pytest.approx(0.5)
    assert L["L_fu"] == pytest.approx(1.0)  # still over the input box


def test_gym_mountain_car_is_not_lipschitz_and_says_why() -> None:
    L = lipschitz_constants(certq.load_model("mountain_car_gym"))
    assert L["L_fx"] == math.inf and L["L_fu"] == math.inf
    assert "jump" in L["reasons"]["L_fx"]
    assert L["L_gx"] == 0.0 and L["L_gu"] == 0.0  # reward -1: constant


def test_step_reward_is_not_lipschitz() -> None:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    m = certq.Model(x, u, 0.5 * x, ([-1], [1]), ([-1], [1]),
                    reward=ca.if_else(x > 0.3, 0.0, -1.0))
    L = lipschitz_constants(m)
    assert L["L_gx"] == math.inf and "jump" in L["reasons"]["L_gx"]
    assert L["L_fx"] == pytest.approx(0.5)


def test_undefined_and_unbounded_derivatives_give_inf() -> None:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    undefined = certq.Model(x, u, ca.log(x) + u, ([-1], [1]), ([-1], [1]))
    L = lipschitz_constants(undefined)
    assert L["L_fx"] == math.inf and "undefined" in L["reasons"]["L_fx"]
    steep = certq.Model(x, u, ca.sqrt(x) + u, ([0], [1]), ([-1], [1]))
    L = lipschitz_constants(steep)
    assert L["L_fx"] == math.inf and "unbounded" in L["reasons"]["L_fx"]
    assert L["L_fu"] == 1.0


def test_bad_arguments() -> None:
    with pytest.raises(TypeError, match="certq.Model"):
        lipschitz_constants("mountain_car")
    with pytest.raises(ValueError, match="boxes"):
        lipschitz_constants(certq.load_model("mountain_car"), boxes=1)
