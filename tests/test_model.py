"""Tests of certq.Model: every bad argument is refused by name, and the true map is right."""

from __future__ import annotations

import math
from typing import Callable

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from certq.inclusion import SUPPORTED_OPS, UnsupportedOperation
from certq.model.model import Model
from certq.models import pendulum

X = ca.SX.sym("x", 2)
U = ca.SX.sym("u")
F = ca.vertcat(X[0] + X[1], X[1] + 0.001 * U - 0.0025 * ca.cos(3 * X[0]))
GOOD: dict[str, object] = dict(x=X, u=U, dynamics=F, state_bounds=([-1.2, -0.07], [0.6, 0.07]),
                               input_bounds=([-1.0], [1.0]))


def _with(**changes: object) -> dict[str, object]:
    return {**GOOD, **changes}


_A, _B = ca.SX.sym("a"), ca.SX.sym("b")
_STRAY = ca.SX.sym("stray")
_Y3 = ca.SX.sym("y", 3)
_XM, _UM = ca.MX.sym("x", 2), ca.MX.sym("u")

# (id, keyword arguments, error, pattern the message must match)
BAD: list[tuple[str, dict[str, object], type[Exception], str]] = [
    ("nan bound", _with(state_bounds=([math.nan, -0.07], [0.6, 0.07])), ValueError,
     "state_bounds must be finite"),
    ("inf bound", _with(input_bounds=([-1.0], [math.inf])), ValueError,
     "input_bounds must be finite"),
    ("lo == hi in the state box", _with(state_bounds=([-1.2, 0.1], [0.6, 0.1])), ValueError,
     r"state_bounds: need lo < hi .* dimension 1"),
    ("lo > hi in the input box", _with(input_bounds=([1.0], [-1.0])), ValueError,
     r"input_bounds: need lo <= hi"),
    ("bound of wrong length", _with(state_bounds=([-1.0], [1.0])), ValueError,
     "state_bounds: lo and hi must each have 2 entries"),
    ("bound not a pair", _with(state_bounds=([-1, -1], [0, 0], [1, 1])), ValueError,
     r"state_bounds must be a pair \(lo, hi\)"),
    ("bound not numbers", _with(input_bounds=(["low"], [1.0])), ValueError,
     "input_bounds: lo and hi must be numbers"),
    ("too few state names", _with(state_names=("position",)), ValueError,
     "state_names must be 2 non-empty strings"),
    ("input names a string", _with(input_names="force"), ValueError,
     "input_names must be 1 non-empty strings"),
    ("x not SX", _with(x=np.zeros(2)), TypeError, "x must be a casadi.SX"),
    ("x is MX", _with(x=_XM), TypeError, "x must be a casadi.SX"),
    ("x holds an expression", _with(x=ca.vertcat(X[0], 2 * X[1])), ValueError,
     "x must hold only plain symbols"),
    ("x holds a symbol twice", _with(x=ca.vertcat(_A, _A), dynamics=ca.vertcat(_A, U)),
     ValueError, "x holds the same symbol more than once"),
    ("u is a row", _with(u=ca.SX.sym("w", 1, 2)), ValueError,
     "u must be a non-empty column vector"),
    ("u shares symbols with x", _with(u=X[1]), ValueError, "x and u share symbols: x_1"),
    ("dynamics of wrong size", _with(dynamics=X[0]), ValueError,
     r"dynamics must have 2 entries"),
    ("dynamics with a free symbol", _with(dynamics=ca.vertcat(X[0], _STRAY * X[1])), ValueError,
     "dynamics uses symbols that are neither states nor inputs: stray"),
    ("dynamics with a symbol named like a state", _with(dynamics=ca.vertcat(ca.SX.sym("x_0"),
                                                                              X[1])),
     ValueError, "dynamics uses symbols that are neither states nor inputs: x_0"),
    ("MX dynamics", _with(dynamics=ca.vertcat(_XM[1], _UM)), TypeError,
     "dynamics is a casadi.MX expression"),
    ("dynamics not an expression", _with(dynamics="x + u"), TypeError,
     "dynamics must be a casadi.SX expression"),
    ("dynamics list with a string", _with(dynamics=[X[0], "u"]), TypeError,
     "dynamics: a list must hold numbers or SX expressions"),
    ("dynamics constant NaN", _with(dynamics=[math.nan, 0.0]), ValueError,
     "dynamics is a constant that is not finite"),
    ("Function with one input", _with(dynamics=ca.Function("f", [X], [X])), ValueError,
     r"dynamics: a casadi.Function must map \(x, u\) to one output, it has 1 inputs"),
    ("Function with two outputs", _with(dynamics=ca.Function("f", [X, U], [X, U])), ValueError,
     "it has 2 inputs and 2 outputs"),
    ("Function with inputs of wrong size",
     _with(dynamics=ca.Function("f", [_Y3, U], [_Y3[:2]])),
     ValueError, r"dynamics: the casadi.Function takes inputs of shapes \(3, 1\)"),
    ("unsupported op fmod", _with(dynamics=ca.vertcat(ca.fmod(X[0], 1.0), X[1])),
     UnsupportedOperation, "dynamics uses the operation 'fmod'"),
    ("unsupported op erfinv in the reward", _with(reward=ca.erfinv(U / 2)), UnsupportedOperation,
     "reward uses the operation 'erfinv'"),
    ("non-scalar reward", _with(reward=X), ValueError, "reward must have 1 entry"),
    ("reward with a free symbol", _with(reward=_STRAY * U), ValueError,
     "reward uses symbols that are neither states nor inputs: stray"),
    ("reward NaN", _with(reward=math.nan), ValueError, "reward is a constant that is not finite"),
    ("goal of wrong length", _with(goal=([0.5], [0.6])), ValueError,
     "goal: lo and hi must each have 2 entries"),
    ("goal lo > hi", _with(goal=([0.6, 0.0], [0.5, 0.07])), ValueError,
     r"goal: need lo <= hi .* dimension 0"),
    ("goal NaN", _with(goal=([0.5, math.nan], [0.6, 0.07])), ValueError, "goal must be finite"),
    ("avoid one box, not a list", _with(avoid=([0.0, 0.0], [0.1, 0.01])), ValueError,
     r"avoid\[0\]: lo and hi must each have 2 entries.*avoid is a list of boxes"),
    ("avoid a string", _with(avoid="box"), TypeError, "avoid must be a list of"),
    ("avoid a dict", _with(avoid={"lo": 0}), TypeError, "avoid must be a list of"),
    ("avoid entry not a pair", _with(avoid=[([0.0, 0.0], [0.1, 0.01]), ([0.0, 0.0],)]),
     ValueError, r"avoid\[1\] must be a pair"),
    ("avoid entry lo > hi", _with(avoid=[([0.1, 0.0], [0.0, 0.01])]), ValueError,
     r"avoid\[0\]: need lo <= hi"),
    ("dt zero", _with(dt=0.0), ValueError, "dt must be a positive finite number"),
    ("dt negative", _with(dt=-0.1), ValueError, "dt must be a positive finite number"),
    ("dt NaN", _with(dt=math.nan), ValueError, "dt must be a positive finite number"),
    ("dt a string", _with(dt="0.1"), ValueError, "dt must be a positive finite number"),
    ("substeps 0", _with(substeps=0), ValueError, "substeps must be a positive integer"),
    ("substeps 2.5", _with(substeps=2.5), ValueError, "substeps must be a positive integer"),
    ("substeps True", _with(substeps=True), ValueError, "substeps must be a positive integer"),
    ("name not a string", _with(name=3), TypeError, "name must be a non-empty string"),
    ("name empty", _with(name=""), TypeError, "name must be a non-empty string"),
    ("outside_value NaN", _with(outside_value=math.nan), ValueError,
     "outside_value must be a number"),
    ("outside_value +inf", _with(outside_value=math.inf), ValueError,
     "outside_value must be a number"),
    ("avoid_value a string", _with(avoid_value="bad"), ValueError,
     "avoid_value must be a number"),
    # A finite box wider than a float can hold has no grid edges (the red team's miss: every
    # edge past the first became inf, and every method lost the identity's successor).
    ("state box width overflows", _with(state_bounds=([-1.5e308, 0.0], [1.5e308, 0.07])),
     ValueError, r"state_bounds: the width hi - lo overflows float64 in dimension 0"),
    ("input box width overflows", _with(input_bounds=([-1e308], [1e308])), ValueError,
     r"input_bounds: the width hi - lo overflows float64 in dimension 0"),
]


@pytest.mark.parametrize("kwargs, error, pattern", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_argument_is_refused_by_name(kwargs: dict[str, object], error: type[Exception],
                                         pattern: str) -> None:
    with pytest.raises(error, match=pattern):
        Model(**kwargs)


def test_the_good_arguments_build() -> None:
    """The table above varies one argument of a model that is itself valid."""
    model = Model(**GOOD)
    assert (model.n, model.m, model.dt) == (2, 1, None)


def test_ops_used_as_unsupported_are_unsupported() -> None:
    assert ca.OP_FMOD not in SUPPORTED_OPS and ca.OP_ERFINV not in SUPPORTED_OPS


def test_unsupported_op_message_lists_supported_ops() -> None:
    with pytest.raises(UnsupportedOperation, match=r"supported operations \(.*\bsin\b"):
        Model(**_with(dynamics=ca.vertcat(ca.remainder(X[0], 1.0), X[1])))


def test_accepted_variants() -> None:
    """Lists of expressions, symbols that share a name, any name, avoid=None, numpy numbers."""
    twin = ca.SX.sym("x_0")  # another symbol with a state's name: a valid, distinct input
    model = Model(X, twin, [X[1], X[0] + twin], ([-1, -1], [1, 1]), ([-1], [1]), avoid=None,
                  dt=np.float32(0.1), substeps=np.int64(2), outside_value=np.float64(-5.0),
                  name="Van der Pol (paper), v2")
    assert model.avoid == [] and model.dt == pytest.approx(0.1) and model.substeps == 2
    assert model.outside_value == -5.0
    assert "Van_der_Pol_paper_v2" in model.dynamics_function.name()


def _numpy_mountain_car(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    return np.column_stack([X[:, 0] + X[:, 1],
                            X[:, 1] + 0.001 * U[:, 0] - 0.0025 * np.cos(3 * X[:, 0])])


def test_step_is_vectorised() -> None:
    model = Model(**GOOD)
    rng = np.random.default_rng(1)
    X_ = rng.uniform(*model.state_bounds, size=(1000, 2))
    U_ = rng.uniform(*model.input_bounds, size=(1000, 1))
    Y = model.step(X_, U_)
    assert Y.shape == (1000, 2)
    np.testing.assert_array_equal(Y, _numpy_mountain_car(X_, U_))
    assert model.step(X_[0], U_[0]).shape == (1, 2)
    np.testing.assert_array_equal(model.step(X_[0], U_[0])[0], Y[0])
    assert model.step(np.empty((0, 2)), np.empty((0, 1))).shape == (0, 2)
    assert model.reward_at(X_, U_).shape == (1000,)
    assert np.all(model.reward_at(X_, U_) == -1.0)
    assert model.reward_at(np.empty((0, 2)), np.empty((0, 1))).shape == (0,)


@pytest.mark.parametrize("method", ["step", "reward_at"])
@pytest.mark.parametrize("shapes", [((5, 2), (4, 1)), ((5, 3), (5, 1)), ((5, 2), (5, 2)),
                                    ((5, 2, 1), (5, 1))])
def test_step_refuses_mismatched_shapes(method: str, shapes: tuple[tuple[int, ...], ...]) -> None:
    model = Model(**GOOD)
    with pytest.raises(ValueError, match=rf"{method} needs X of shape \(N, 2\)"):
        getattr(model, method)(np.zeros(shapes[0]), np.zeros(shapes[1]))


def test_membership_of_one_point_and_of_many() -> None:
    model = Model(**_with(goal=([0.5, 0.0], [0.6, 0.07]), avoid=[([-1.2, -0.07], [-1.1, 0.0])]))
    pts = np.array([[0.55, 0.01], [0.55, -0.01], [-1.15, -0.01], [0.7, 0.0], [math.nan, 0.0]])
    np.testing.assert_array_equal(model.in_goal(pts), [True, False, False, False, False])
    np.testing.assert_array_equal(model.in_avoid(pts), [False, False, True, False, False])
    np.testing.assert_array_equal(model.in_domain(pts), [True, True, True, False, False])
    assert model.in_goal(pts[0]).tolist() == [True]
    assert Model(**GOOD).in_goal(pts[0]).tolist() == [False]
    assert model.in_avoid(pts[2]).tolist() == [True]


@pytest.mark.parametrize("make", [
    lambda: ca.Function("f", [X, U], [F]),
    lambda: ca.Function("f", [_XM, _UM], [ca.vertcat(_XM[0] + _XM[1],
                                                     _XM[1] + 0.001 * _UM
                                                     - 0.0025 * ca.cos(3 * _XM[0]))]),
], ids=["SX Function", "MX Function"])
def test_function_dynamics_equal_the_expression(make: Callable[[], ca.Function]) -> None:
    by_expr = Model(**GOOD)
    by_fn = Model(**_with(dynamics=make()))
    rng = np.random.default_rng(2)
    X_ = rng.uniform(*by_expr.state_bounds, size=(500, 2))
    U_ = rng.uniform(*by_expr.input_bounds, size=(500, 1))
    np.testing.assert_array_equal(by_fn.step(X_, U_), by_expr.step(X_, U_))


PENDULUM = dict(gravity=9.81, length=0.8, mass=1.5, damping=0.3)


def _pendulum_rhs(t: float, z: np.ndarray, u: float) -> np.ndarray:
    g, l, m, b = PENDULUM["gravity"], PENDULUM["length"], PENDULUM["mass"], PENDULUM["damping"]
    return np.array([z[1], -(g / l) * np.sin(z[0]) - b * z[1] + u / (m * l ** 2)])


def _rk4_error(substeps: int, starts: np.ndarray, inputs: np.ndarray) -> float:
    """Largest deviation of one Model step (dt = 0.05) from a tight solve_ivp solution."""
    model = pendulum.build(dt=0.05, substeps=substeps, **PENDULUM)
    Y = model.step(starts, inputs)
    exact = np.array([solve_ivp(_pendulum_rhs, (0.0, 0.05), z, args=(float(u),),
                                method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
                      for z, u in zip(starts, inputs[:, 0])])
    return float(np.max(np.abs(Y - exact)))


def test_rk4_matches_solve_ivp_on_the_pendulum_at_fourth_order() -> None:
    """RK4 errs by O(h^5) per substep, O(h^4) over the step. On this pendulum (dt = 0.05, four
    substeps, |omega| <= 8) one step errs by 5e-8; the same four substeps of the midpoint rule
    err by 3e-4 and of Kutta's third-order rule by 5e-6. The bound 1e-6 lies between: it fails
    for a wrong coefficient that lowers the order. Halving h must divide the error by about
    2^4 = 16 (2^3 = 8 for a third-order rule). DOP853 at rtol = atol = 1e-13 is accurate far
    below both errors."""
    rng = np.random.default_rng(3)
    starts = rng.uniform([-math.pi, -8.0], [math.pi, 8.0], size=(40, 2))
    inputs = rng.uniform(-2.0, 2.0, size=(40, 1))
    coarse, fine = _rk4_error(4, starts, inputs), _rk4_error(8, starts, inputs)
    assert coarse < 1e-6
    assert 12.0 < coarse / fine < 20.0


def test_continuous_model_records_its_discretisation() -> None:
    model = pendulum.build(dt=0.02, substeps=3)
    assert (model.dt, model.substeps) == (0.02, 3)
    assert "dt=0.02, 3 RK4 substeps" in repr(model)
