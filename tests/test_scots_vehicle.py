"""The SCOTS vehicle model: SCOTS's grid, obstacles and target, and a sound small abstraction."""

from __future__ import annotations

import numpy as np
import pytest
from certq.models.scots_vehicle import CELLS, INPUT_VALUES, OBSTACLES, TARGET
from test_soundness import sweep  # pytest puts tests/ on sys.path

import certq


@pytest.fixture(scope="module")
def model() -> certq.Model:
    return certq.load_model("scots_vehicle")


def test_grid_cells_are_centred_on_scots_grid_points(model: certq.Model) -> None:
    grid = certq.abstraction.grid.Grid(*model.state_bounds, CELLS)
    assert grid.size == 91_035
    np.testing.assert_allclose(grid.centres[0], np.arange(51) * 0.2, atol=1e-12)
    np.testing.assert_allclose(grid.centres[2], -3.4 + np.arange(35) * 0.2, atol=1e-12)
    assert INPUT_VALUES.shape == (49, 2)
    np.testing.assert_allclose(np.unique(INPUT_VALUES), np.arange(-3, 4) * 0.3, atol=1e-12)


def test_boxes_obstacles_and_target(model: certq.Model) -> None:
    assert (model.dt, model.substeps, model.n, model.m) == (0.3, 10, 3, 2)
    np.testing.assert_array_equal(model.input_bounds, [[-1, -1], [1, 1]])
    assert len(model.avoid) == len(OBSTACLES) == 15
    np.testing.assert_array_equal(model.avoid[9][0], [8.4, 8.3, -3.5])
    np.testing.assert_array_equal(model.goal[0][:2], TARGET[::2])
    np.testing.assert_array_equal(model.goal[1][:2], TARGET[1::2])
    assert model.in_goal(np.array([[9.2, 0.2, 3.0]]))[0]
    assert model.in_avoid(np.array([[1.1, 4.0, 0.0]]))[0]
    assert not model.in_avoid(np.array([[1.6, 9.5, 0.0]]))[0]


def test_dynamics_match_the_scots_ode(model: certq.Model) -> None:
    """One RK4 step of SCOTS's right-hand side against certq's step at dt / substeps."""
    def rhs(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        alpha = np.arctan(np.tan(u[:, 1]) / 2)
        return np.stack([u[:, 0] * np.cos(alpha + x[:, 2]) / np.cos(alpha),
                         u[:, 0] * np.sin(alpha + x[:, 2]) / np.cos(alpha),
                         u[:, 0] * np.tan(u[:, 1])], axis=1)

    rng = np.random.default_rng(0)
    x = rng.uniform(*model.state_bounds, size=(50, 3))
    u = INPUT_VALUES[rng.integers(49, size=50)]
    y, h = x.copy(), 0.03
    for _ in range(10):
        k1 = rhs(y, u)
        k2 = rhs(y + h / 2 * k1, u)
        k3 = rhs(y + h / 2 * k2, u)
        k4 = rhs(y + h * k3, u)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(model.step(x, u), y, rtol=1e-12, atol=1e-12)


def test_small_abstraction_is_sound_on_samples(model: certq.Model) -> None:
    abst = certq.abstract(model, cells=(12, 12, 8), input_values=INPUT_VALUES[::4])
    checked, msg = sweep(model, abst, 20_000, np.random.default_rng(5))
    assert not msg, msg
    assert checked > 10_000
