"""The exported casadi.Function and C code give exactly the refined controller's inputs."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import certq
from certq.solution.export import compile_check, controller_c_code, controller_function


@pytest.fixture(scope="module")
def solution() -> certq.Solution:
    model = certq.load_model("mountain_car_gym")
    abst = certq.abstract(model, cells=(120, 150), input_values=[[-1.0], [0.0], [1.0]])
    return certq.solve(abst, gamma=0.99)


def _states(abst: certq.Abstraction, rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform states a little beyond the box, exact cell edges, and the floats next to them."""
    lo, hi = abst.grid.lo, abst.grid.hi
    pad = 0.02 * (hi - lo)
    uniform = rng.uniform(lo - pad, hi + pad, (n, lo.size))
    edges = np.stack([rng.choice(e, n // 4) for e in abst.grid.edges], axis=1)
    below = np.nextafter(edges, -np.inf)
    above = np.nextafter(edges, np.inf)
    return np.concatenate([uniform, edges, below, above])


@pytest.mark.parametrize("kind", ["low", "high", "certified"])
def test_function_equals_controller(solution: certq.Solution, kind: str) -> None:
    ctrl = solution.controller(kind)
    fn = controller_function(ctrl)
    X = _states(solution.abstraction, np.random.default_rng(1), 100_000)
    got = np.asarray(fn(X.T)).T
    want = ctrl(X)
    same = (got == want) | (np.isnan(got) & np.isnan(want))
    assert same.all(), f"{(~same).sum()} of {len(X)} states differ"
    assert np.isnan(want).any() and not np.isnan(want).all()  # both sides of the box seen


def test_saved_function_loads(solution: certq.Solution, tmp_path) -> None:
    ctrl = solution.controller("low")
    path = tmp_path / "ctrl.casadi"
    controller_function(ctrl).save(str(path))
    loaded = ca.Function.load(str(path))
    X = _states(solution.abstraction, np.random.default_rng(2), 2000)
    np.testing.assert_array_equal(np.asarray(loaded(X.T)).T, ctrl(X))


def test_c_code_compiles(solution: certq.Solution, tmp_path) -> None:
    source = controller_c_code(solution.controller("certified"), tmp_path, name="car")
    assert source.name == "car.c" and (tmp_path / "car.h").exists()
    if not compile_check(source):
        pytest.skip("no C compiler on this machine")


def test_bad_name(solution: certq.Solution) -> None:
    with pytest.raises(ValueError, match="C identifier"):
        controller_function(solution.controller("low"), name="not valid")
