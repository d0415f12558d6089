"""Macro steps: ``Model(..., steps_per_transition=k)`` is the k-step model, soundly abstracted."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from test_soundness import check, sweep  # pytest puts tests/ on sys.path

import certq
from certq.models import van_der_pol


def _again(model: certq.Model, k: int, **options: object) -> certq.Model:
    """The same system with k steps per transition."""
    return certq.Model(model.x, model.u, model.next_state, state_bounds=model.state_bounds,
                       input_bounds=model.input_bounds, reward=model.reward, goal=model.goal,
                       name=f"{model.name}_x{k}", steps_per_transition=k, **options)


def _disturbed(k: int) -> certq.Model:
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("w", 2)
    f = ca.vertcat(x[0] + 0.1 * x[1] + 0.05 * w[0], x[1] + 0.1 * (u - ca.sin(x[0])) + w[1])
    return certq.Model(x, u, f, state_bounds=([-1.0, -1.0], [1.0, 1.0]),
                       input_bounds=([-1.0], [1.0]), reward=-(x[0] ** 2) - 0.1 * w[1] * u,
                       w=w, disturbance_bounds=([-0.1, -0.02], [0.1, 0.03]),
                       disturbance_names=("push", "drift"), name="swing",
                       steps_per_transition=k)


def test_a_transition_is_k_steps_and_its_reward_their_sum_bit_for_bit() -> None:
    base = van_der_pol.build()
    rng = np.random.default_rng(0)
    X = rng.uniform(*base.state_bounds, (500, 2))
    U = rng.uniform(-1.0, 1.0, (500, 1))
    for k in (1, 2, 7):
        model = _again(base, k)
        Z, total = X, np.zeros(len(X))
        for i in range(k):
            total = base.reward_at(Z, U) if i == 0 else total + base.reward_at(Z, U)
            Z = base.step(Z, U)
        assert np.array_equal(model.step(X, U), Z)
        assert np.array_equal(model.reward_at(X, U), total)
    assert "7 steps per transition" in repr(_again(base, 7))


def test_a_disturbed_model_draws_a_fresh_disturbance_every_step() -> None:
    one, three = _disturbed(1), _disturbed(3)
    assert three.p == 6 and three.disturbance_names[:3] == ("push (step 1)", "drift (step 1)",
                                                            "push (step 2)")
    assert np.array_equal(three.disturbance_bounds[0], np.tile(one.disturbance_bounds[0], 3))
    rng = np.random.default_rng(1)
    X = rng.uniform(-1.0, 1.0, (300, 2))
    U = rng.uniform(-1.0, 1.0, (300, 1))
    W = rng.uniform(*three.disturbance_bounds, (300, 6))
    Z, total = X, np.zeros(len(X))
    for i in range(3):
        w = W[:, 2 * i:2 * i + 2]
        total = one.reward_at(Z, U, w) if i == 0 else total + one.reward_at(Z, U, w)
        Z = one.step(Z, U, w)
    assert np.array_equal(three.step(X, U, W), Z)
    assert np.array_equal(three.reward_at(X, U, W), total)


@pytest.mark.parametrize("method", ["jacobian", "interval", "hybrid"])
def test_abstractions_of_macro_models_hold_every_sampled_transition(method: str) -> None:
    rng = np.random.default_rng(2)
    model = _again(van_der_pol.build(), 5)
    abst = certq.abstract(model, cells=(24, 24), inputs=(3,), enclosure=method)
    held, report = sweep(model, abst, 20_000, rng)
    assert held > 0 and not report, report
    disturbed = _disturbed(3)
    abst = certq.abstract(disturbed, cells=(16, 16), inputs=(3,), enclosure=method)
    X = rng.uniform(-1.0, 1.0, (20_000, 2))
    U = rng.uniform(-1.0, 1.0, (20_000, 1))
    corners = rng.integers(0, 2, (20_000, 6)).astype(bool)  # the box's corners, step by step
    W = np.where(corners, *disturbed.disturbance_bounds[::-1])
    held, report = check(disturbed, abst, X, U, W)
    assert held > 0 and not report, report


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "3"])
def test_steps_per_transition_must_be_a_positive_integer(bad: object) -> None:
    with pytest.raises(ValueError, match="steps_per_transition"):
        _again(van_der_pol.build(), bad)
