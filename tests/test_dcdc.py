"""SCOTS's DC-DC boost converter (``certq.models.dcdc``) pinned against SCOTS v0.2.

The map is SCOTS's bit for bit (its RK4 written again here in its order of operations), the
grid is SCOTS's 639,200 cells centred on its grid points, and the safe set certq computes
contains the 593,089 winning cells SCOTS's ``examples/dcdc`` writes to its controller file,
stored in ``tests/data/scots_dcdc_winning.bin`` (zlib of a packed bitmap over certq's cell
ids, 1.7 kB). The "safe" controller keeps sampled runs of the true map in the safe set.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import pytest

import certq
from certq.models import dcdc
from certq.models.dcdc import CELLS, INPUT_VALUES

SCOTS_WINNING = 593_089
DATA = Path(__file__).resolve().parent / "data" / "scots_dcdc_winning.bin"


@pytest.fixture(scope="module")
def solved():
    model = certq.load_model("dcdc")
    abst = certq.abstract(model, cells=CELLS, input_values=INPUT_VALUES)
    return model, abst, certq.solve(abst, 0.5, objective="safety")


def _scots_post(x: np.ndarray, mode: int, tau: float = 0.5, nint: int = 5) -> np.ndarray:
    """SCOTS's system_post: its right-hand side and runge_kutta_fixed4, operation for
    operation (numpy float64 on many states at once)."""
    xc, xl, rc, rl, ro, vs = 70.0, 3.0, 0.005, 0.05, 1.0, 1.0

    def rhs(z):
        if mode == 1:
            return np.stack([-rl / xl * z[:, 0] + vs / xl, -1 / (xc * (ro + rc)) * z[:, 1]], 1)
        return np.stack([-(1 / xl) * (rl + ro * rc / (ro + rc)) * z[:, 0]
                         - (1 / xl) * ro / (5 * (ro + rc)) * z[:, 1] + vs / xl,
                         (1 / xc) * 5 * ro / (ro + rc) * z[:, 0]
                         - (1 / xc) * (1 / (ro + rc)) * z[:, 1]], 1)

    h = tau / nint
    for _ in range(nint):
        k0 = rhs(x)
        k1 = rhs(x + h / 2 * k0)
        k2 = rhs(x + h / 2 * k1)
        k3 = rhs(x + h * k2)
        x = x + (h / 6) * (k0 + 2 * k1 + 2 * k2 + k3)
    return x


@pytest.mark.parametrize("mode", [1, 2])
def test_the_map_is_scots_bit_for_bit(mode):
    model = certq.load_model("dcdc")
    rng = np.random.default_rng(mode)
    X = rng.uniform(*model.state_bounds, (5_000, 2))
    got = model.step(X, np.full((len(X), 1), float(mode)))
    assert np.array_equal(got, _scots_post(X, mode))


def test_the_grid_is_scots():
    """800 x 799 cells of width 0.0005 centred on SCOTS's grid points 1.1505 + 0.0005 i and
    5.4505 + 0.0005 j; the avoid box marks exactly the column centred on 1.55."""
    model = certq.load_model("dcdc")
    abst = certq.abstract(model, cells=CELLS, input_values=[[1.0]], enclosure="interval")
    assert abst.n_cells == 639_200
    for centres, first in zip(abst.grid.centres, (1.1505, 5.4505)):
        np.testing.assert_allclose(centres, first + 0.0005 * np.arange(centres.size),
                                   rtol=0, atol=1e-12)
    column = np.zeros(CELLS, bool)
    column[-1] = True
    assert np.array_equal(abst.avoid_meets, column.reshape(-1))
    assert not abst.avoid_inside.any() and not abst.goal_meets.any()


def test_the_affine_path_builds_it(solved):
    _, abst, _ = solved
    assert abst.info["affine"] is True


def test_the_safe_set_contains_scots(solved):
    _, abst, sol = solved
    scots = np.unpackbits(np.frombuffer(zlib.decompress(DATA.read_bytes()), np.uint8),
                          count=abst.n_cells).astype(bool)
    assert scots.sum() == SCOTS_WINNING
    assert not np.any(scots & ~sol.winning)
    assert sol.winning.sum() >= SCOTS_WINNING
    # Every winning cell is safe: in SCOTS's safe set, off the avoid column.
    assert not np.any(sol.winning & abst.avoid_meets)


def _runs_stay_safe(model, abst, sol, runs: int, steps: int, seed: int) -> None:
    """Runs of the true map from random points of winning cells under the "safe" controller
    stay in winning cells, inside SCOTS's safe set, at every step."""
    rng = np.random.default_rng(seed)
    ctrl = sol.controller("safe")
    lo, hi = abst.cell_bounds(rng.choice(np.flatnonzero(sol.winning), runs))
    X = lo + rng.random(lo.shape) * (hi - lo)
    safe_lo, safe_hi = dcdc.SAFE_SET
    for _ in range(steps):
        X = model.step(X, ctrl(X))
        here = abst.cell_of(X)
        assert np.all(here >= 0) and np.all(sol.winning[here])
        assert np.all((X >= safe_lo) & (X <= safe_hi))


def test_safe_controller_keeps_true_runs_safe(solved):
    _runs_stay_safe(*solved, runs=2_000, steps=100, seed=1)


@pytest.mark.slow
def test_safe_controller_keeps_many_long_true_runs_safe(solved):
    _runs_stay_safe(*solved, runs=100_000, steps=1_000, seed=2)
