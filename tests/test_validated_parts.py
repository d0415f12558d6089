"""The parts of the validated integrator (certq.model.validated) and of the ODE reference.

RK4's order (the remainder's premise), the step control, the refusals, ``Model.flow`` against
mpmath, the error bound against the true error, macro steps, and ``simulate(plant="flow")``;
and that the RK4-map abstraction of a fast mode does miss true ODE successors, so the sweep's
check can fail.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import certq
from certq import Model
from certq.model import validated
from certq.models import pendulum
from test_validated import (FAST_MODELS, build_validated, confirmed, fast_mode, model, mp_flow,
                            reported_misses, samples)


def test_rk4_has_order_four() -> None:
    """d^i/ds^i RK4(s; z) at s = 0 is the Lie derivative f^[i](z) for i <= 4, not for i = 5:
    the premise of the order-5 remainder."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.vertcat(x[1] * ca.cos(x[0]), (1 - x[0] ** 2) * x[1] - ca.exp(x[0]) + u)
    s = ca.SX.sym("s")
    step = validated.rk4_map(ca.Function("f", [x, u], [f]), x, (u,), s, 1)
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (20, 3))
    for order in range(1, 6):
        lie = ca.Function("l", [x, u], [validated._lie_derivative(f, x, u, order)])
        d = ca.Function("d", [x, u, s], [validated._derivative(step, s, ca.vertcat(x, u, s),
                                                                order)])
        a = np.array([np.asarray(lie(p[:2], p[2])).ravel() for p in points])
        b = np.array([np.asarray(d(p[:2], p[2], 0.0)).ravel() for p in points])
        scale = 1 + np.abs(a).max()
        assert (np.abs(a - b).max() <= 1e-9 * scale) == (order <= 4), order


def test_step_control_doubles_the_substeps_of_a_fast_mode() -> None:
    """Rate -50 at dt 0.1: no a-priori enclosure over a substep of 0.025 s, so the step control
    doubles 4 substeps until one exists and the bound is within the tolerance."""
    m = fast_mode(integrator="validated")
    assert m.substeps >= 16 and m.substeps % 4 == 0
    width = m.state_bounds[1] - m.state_bounds[0]
    assert np.all(m.integration_error <= validated.TOLERANCE * width)
    assert m.integrator == "validated" and "validated" in repr(m)
    assert fast_mode().integrator == "rk4" and fast_mode().integration_error is None


@pytest.mark.parametrize("name", FAST_MODELS)
def test_the_bound_holds_and_is_not_vacuous(name: str) -> None:
    """|flow - step| <= rho + 1e-12 on random points (the reference's and the float
    evaluation's errors are far below 1e-12 here; the abstraction covers the latter with its
    float margin), and rho is within 1000x of the largest error seen (or below 1e-12)."""
    m = model(name)
    rng = np.random.default_rng(3)
    X = rng.uniform(m.state_bounds[0], m.state_bounds[1], (2000, m.n))
    abst = certq.abstract(m, cells=(2,) * m.n, inputs=(1,) * m.m)
    _, U, W = samples(m, abst, 2000, rng)
    err = np.abs(m.flow(X, U, W) - m.step(X, U, W)).max(axis=0)
    assert np.all(err <= m.integration_error + 1e-12), (err, m.integration_error)
    assert np.all(m.integration_error <= 1000 * err + 1e-12), (err, m.integration_error)


def test_flow_matches_mpmath() -> None:
    """The DOP853 reference agrees with mpmath's odefun at 30 digits to 1e-10."""
    m = build_validated(pendulum)
    X = np.array([[2.5, -6.0], [-np.pi, 8.0]])
    U = np.array([[2.0], [-2.0]])
    Y = m.flow(X, U)
    for k in range(2):
        y = mp_flow("pendulum", m, X[k], U[k], np.zeros(m.p))
        assert np.allclose(Y[k], [float(v) for v in y], rtol=0, atol=1e-10)


def test_the_rk4_map_misses_ode_successors_of_a_fast_mode() -> None:
    """With 4 RK4 substeps of rate -50 x 0.025 s, the RK4 map is far from the solution: the
    RK4-map abstraction misses true successors (confirmed by mpmath), the validated one none."""
    m = fast_mode(substeps=4)
    abst = certq.abstract(m, cells=(400, 8), input_values=[[-1.0], [0.0], [1.0]])
    X, U, W = samples(m, abst, 2000, np.random.default_rng(5))
    _, misses = reported_misses(m, abst, X, U, W)
    assert len(misses) > 100
    found = confirmed("fast_mode", m, abst, X, U, W, misses, limit=2)
    assert sum(line.startswith("x=") for line in found) == 2
    valid = fast_mode(integrator="validated")
    abst = certq.abstract(valid, cells=(400, 8), input_values=[[-1.0], [0.0], [1.0]])
    _, misses = reported_misses(valid, abst, X, U, np.zeros((len(X), valid.p)))
    assert not misses


def test_macro_steps_hold_the_solution_over_every_period() -> None:
    """steps_per_transition=2 with validated RK4: the bound covers both periods."""
    m = build_validated(pendulum, steps_per_transition=2)
    assert m.p == 4 and m.integration_error.shape == (2,)
    assert m.integration_error_columns.tolist() == [0, 1, 2, 3]
    assert m.disturbance_names[2] == "integration error of angle [rad] (step 2)"
    disturbed = model("van_der_pol_disturbed")
    assert disturbed.integration_error_columns.tolist() == [1, 2]
    assert pendulum.build().integration_error_columns.size == 0
    rng = np.random.default_rng(7)
    X = rng.uniform(m.state_bounds[0], m.state_bounds[1], (500, 2))
    U = rng.uniform(-2, 2, (500, 1))
    one = build_validated(pendulum)
    twice = one.flow(one.flow(X, U), U)
    assert np.allclose(m.flow(X, U), twice, rtol=0, atol=1e-12)
    abst = certq.abstract(m, cells=(30, 34), input_values=[[-2.0], [0.0], [2.0]])
    X, U, W = samples(m, abst, 2000, rng)
    _, misses = reported_misses(m, abst, X, U, W)
    assert not confirmed("pendulum", m, abst, X, U, W, misses)


@pytest.mark.parametrize("rhs, message", [
    (lambda x, u: ca.vertcat(ca.fabs(x[1]), -x[0] + u), "smooth"),
    (lambda x, u: ca.vertcat(x[1], ca.if_else(x[0] > 0, -1, 1) + u), "smooth"),
    (lambda x, u: ca.vertcat(x[0] ** 2 * 1e6, u), "a-priori enclosure"),
])
def test_refusals(rhs: object, message: str) -> None:
    """Non-smooth dynamics and a solution that blows up within dt are refused, by name."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    with pytest.raises(ValueError, match=message):
        Model(x, u, rhs(x, u), ([0.5, -1.0], [1.0, 1.0]), ([-1.0], [1.0]), dt=0.5,
              integrator="validated")


def test_integrator_argument_is_checked() -> None:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    for kwargs in ({"integrator": "euler", "dt": 0.1}, {"integrator": "validated"}):
        with pytest.raises(ValueError, match="integrator"):
            Model(x, u, -x + u, ([-1.0], [1.0]), ([-1.0], [1.0]), **kwargs)
    discrete = Model(x, u, x + u, ([-1.0], [1.0]), ([-1.0], [1.0]))
    assert discrete.integrator is None
    with pytest.raises(ValueError, match="continuous-time"):
        discrete.flow([0.0], [0.0])


def test_simulate_on_the_flow() -> None:
    """plant="flow" steps the runs by Model.flow; the default stays Model.step."""
    m = build_validated(pendulum)
    x0 = np.array([[1.0, 0.5], [-2.0, 3.0]])
    policy = lambda X: -np.clip(X[:, 1:], -2, 2)  # noqa: E731
    on_flow = certq.simulate(m, policy, x0, 5, plant="flow")
    on_step = certq.simulate(m, policy, x0, 5)
    x1 = m.flow(x0, policy(x0))
    assert np.array_equal(on_flow.states[1], x1)
    assert np.array_equal(on_step.states[1], m.step(x0, policy(x0)))
    assert np.all(np.abs(on_flow.states - on_step.states) <= 1e-5)
    with pytest.raises(ValueError, match="plant"):
        certq.simulate(m, policy, x0, 5, plant="ode")



def test_flow_is_nan_where_the_solution_does_not_last_the_period() -> None:
    """dx/dt = x^2 from x in [2, 3] blows up before t = 1/2 < dt: NaN, not a number."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    m = Model(x, u, x ** 2 + 0 * u, ([-1.0], [3.0]), ([0.0], [0.0]), dt=1.0)
    Y = m.flow([[2.5], [-0.5]], [[0.0], [0.0]])
    assert np.isnan(Y[0, 0]) and np.isclose(Y[1, 0], -0.5 / 1.5, rtol=1e-10)


def test_the_certificate_says_which_map_it_is_about() -> None:
    """'validated': a guarantee about the ODE's solution, with rho; 'rk4': a note that it is
    about the RK4 map; the JSON names the integrator; a user's w stays a disturbance."""
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("w")
    rhs = ca.vertcat(x[1], -x[0] - x[1] + u + w)
    for integrator in ("rk4", "validated"):
        model = certq.Model(x, u, rhs, ([-1, -1], [1, 1]), ([-1], [1]), dt=0.1, w=w,
                            disturbance_bounds=([-0.01], [0.01]), integrator=integrator,
                            goal=([-0.1, -0.1], [0.1, 0.1]))
        cert = certq.certify(model, cells=[40, 40])
        said = " ".join(" ".join(cert.conditions + cert.notes).split())
        assert cert.to_dict()["abstraction"]["integrator"] == integrator
        assert "Disturbances: every guarantee holds whatever disturbance w in [[-0.01], [0.01]]" \
            in said
        if integrator == "validated":
            assert "about the ODE's exact solution" in " ".join(cert.conditions)
            assert f"{model.integration_error[1]:.3g}" in said
        else:
            assert "about the RK4 map of the ODE" in " ".join(cert.notes)
