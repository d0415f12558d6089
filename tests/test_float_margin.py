"""The float map: every enclosure holds ``Model.step`` (the tape in floating point), not only the
real map, because each mean-value radius is widened by a rigorous bound on the evaluation's
rounding error (certq.abstraction.enclosures._float_margins).

A pinned witness shows why it is needed: on a linear map the mean-value box is exact at the
cells' corners, so the float evaluation there sits within an ulp or two of a face. Before the
margin, one such step lay one ulp inside its box: a box evaluated two ulps tighter, as a
withdrawn variant once did, misses it.
"""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest

import certq
from certq.abstraction.build import _builder
from certq.abstraction.enclosures import (_RADII, METHODS, _around_centre, _float_margins,
                                          successor_boxes)
from certq.abstraction.grid import Grid, InputSet
from certq.abstraction.slab import Slab

A = [[-1 / 3, 0.001, 0.7], [0.1, 0.01, 0.9], [1 / 3, -0.001, -0.001]]
B = [1 / 3, 1.1, 0.001]
CELLS = (5, 6, 7)
VALUES = [[-0.7], [0.1], [0.3]]
WITNESS_VERTEX = (5, 1, 7)  # indices of a grid vertex; input value -0.7, output 1


def _linear() -> certq.Model:
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u")
    f = ca.vertcat(*[sum(A[i][j] * x[j] for j in range(3)) + B[i] + 0.1 * u * x[0]
                     for i in range(3)])
    return certq.Model(x, u, f, ([-1.0] * 3, [1.0] * 3), ([-1.0], [1.0]))


def _setting(model: certq.Model) -> tuple[Grid, InputSet, Slab]:
    grid = Grid(*model.state_bounds, counts=CELLS)
    return grid, InputSet(*model.input_bounds, values=VALUES), Slab.of(grid, 0, CELLS[0])


def _full(arrays: list) -> list[np.ndarray]:
    return [np.broadcast_to(a, CELLS + (len(VALUES),)) for a in arrays]


def _boxes(model: certq.Model, enclosure: str) -> tuple[list, list]:
    """The successor boxes of every pair, as ``abstract`` builds them."""
    grid, inputs, rows = _setting(model)
    ball = _builder(model, grid, inputs, enclosure, None)[0].ball
    lo, hi, _ = successor_boxes(model, rows, inputs, enclosure, ball)
    return _full(lo), _full(hi)


def _holding_cells(grid: Grid, point: np.ndarray) -> list[tuple[int, ...]]:
    """Every closed cell that holds the point (up to 8 at a vertex)."""
    out = []
    for shift in itertools.product((0, -1), repeat=3):
        idx = tuple(int(np.searchsorted(grid.edges[k], point[k], side="right")) - 1 + shift[k]
                    for k in range(3))
        if all(0 <= i < c and grid.edges[k][i] <= point[k] <= grid.edges[k][i + 1]
               for k, (i, c) in enumerate(zip(idx, CELLS))):
            out.append(idx)
    return out


def test_the_witness_needs_the_margin() -> None:
    """The float step at the witness lies one ulp inside the real map's mean-value box: a box
    two ulps tighter misses it, the box with the margin holds it."""
    model = _linear()
    grid, inputs, rows = _setting(model)
    point = np.array([grid.edges[k][i] for k, i in enumerate(WITNESS_VERTEX)])
    y = model.step(point, VALUES[0])[0, 1]
    real_lo, real_hi, _ = _around_centre(model, rows, inputs,
                                         _RADII["jacobian"](model, rows, inputs, None))
    real_lo, real_hi = _full(real_lo)[1], _full(real_hi)[1]
    lo, hi = (b[1] for b in _boxes(model, "jacobian"))
    cells = [c + (0,) for c in _holding_cells(grid, point)]
    assert cells
    assert all(lo[c] <= y <= hi[c] for c in cells)
    two_ulps_tighter = [(np.nextafter(np.nextafter(real_lo[c], np.inf), np.inf),
                         np.nextafter(np.nextafter(real_hi[c], -np.inf), -np.inf))
                        for c in cells]
    assert any(not a <= y <= b for a, b in two_ulps_tighter)


@pytest.mark.parametrize("enclosure", METHODS)
def test_every_method_holds_the_float_step_at_every_vertex(enclosure: str) -> None:
    model = _linear()
    grid, inputs, _ = _setting(model)
    lo, hi = _boxes(model, enclosure)
    vertices = np.stack(np.meshgrid(*grid.edges, indexing="ij"), -1).reshape(-1, 3)
    for a, value in enumerate(inputs.centres):
        Y = model.step(vertices, np.repeat(value[None], len(vertices), 0))
        for p, y in zip(vertices, Y):
            for c in _holding_cells(grid, p):
                for d in range(3):
                    assert lo[d][c + (a,)] <= y[d] <= hi[d][c + (a,)], (enclosure, p, a, d)


def test_the_margin_is_a_few_ulps_on_the_vehicle() -> None:
    """What the margin costs: a few ulps of the state's magnitude, no visible change."""
    model = certq.load_model("scots_vehicle")
    grid = Grid(*model.state_bounds, counts=(10, 10, 7))
    inputs = InputSet(*model.input_bounds, values=[[0.6, 0.3], [-0.9, 0.9]])
    margins = _float_margins(model, Slab.of(grid, 0, 10), inputs)
    for e, magnitude in zip(margins, (10.1, 10.1, 3.5 + 3)):
        assert np.all(np.isfinite(e)) and np.all(e > 0)
        assert np.all(e <= 16 * np.spacing(magnitude))
