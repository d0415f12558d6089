"""When a cell meets an avoid box: decided on a box that holds both the float cell and the exact
one (edges lo + (hi - lo) i / K in rational arithmetic), so an obstacle that touches a cell in
exact arithmetic is honoured although the float edge falls an ulp short of it."""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import numpy as np
from hypothesis import given, settings, strategies as st

import certq
from certq.abstraction import Grid


def _exact_edges(lo: float, hi: float, count: int) -> list[Fraction]:
    a, b = Fraction(lo), Fraction(hi)
    return [a + (b - a) * Fraction(i, count) for i in range(count + 1)]


@settings(max_examples=200, deadline=None)
@given(lo=st.floats(-1e6, 1e6), width=st.floats(1e-6, 1e6), count=st.integers(1, 300))
def test_the_widened_cells_hold_the_float_and_the_exact_cells(lo: float, width: float,
                                                              count: int) -> None:
    hi = lo + width
    grid = Grid([lo], [hi], [count])
    low, high = (v[:, 0] for v in grid.exact_axis_boxes(0))
    exact = _exact_edges(lo, hi, count)
    edges = grid.edges[0]
    for i in range(count):
        assert Fraction(low[i]) <= min(exact[i], Fraction(edges[i]))
        assert Fraction(high[i]) >= max(exact[i + 1], Fraction(edges[i + 1]))
    # Only a few ulps wider: never a neighbour's worth.
    spacing = np.spacing(np.maximum(abs(lo), abs(hi)))
    assert np.all(edges[:-1] - low <= 8 * spacing) and np.all(high - edges[1:] <= 8 * spacing)


def _plane(obstacle: tuple[list[float], list[float]], bounds=([-0.1, -0.1], [10.1, 10.1]),
           cells=(51, 51)) -> certq.Abstraction:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    model = certq.Model(x, u, x, state_bounds=bounds, input_bounds=([0.0], [0.0]),
                        avoid=[obstacle], avoid_value=-10.0, name="plane")
    return certq.abstract(model, cells=cells, input_values=[[0.0]])


def _meets_exactly(bounds, cells, box) -> np.ndarray:
    """Per cell, whether its exact cell or its float cell meets the closed box (Fractions)."""
    grid = Grid(*bounds, cells)
    axes = []
    for k in range(2):
        exact = _exact_edges(bounds[0][k], bounds[1][k], cells[k])
        flt = [Fraction(e) for e in grid.edges[k]]
        b_lo, b_hi = Fraction(box[0][k]), Fraction(box[1][k])
        axes.append(np.array([(exact[i] <= b_hi and exact[i + 1] >= b_lo)
                              or (flt[i] <= b_hi and flt[i + 1] >= b_lo)
                              for i in range(cells[k])]))
    return (axes[0][:, None] & axes[1][None, :]).reshape(-1)


def test_an_obstacle_at_8_3_is_met_by_the_cell_that_ends_there() -> None:
    """SCOTS's vehicle grid: the float edge 8.299999999999999 is one ulp below the obstacle's
    8.3, where the cell [8.1, 8.3] ends in exact decimal arithmetic; it is marked."""
    bounds, cells = ([-0.1, -0.1], [10.1, 10.1]), (51, 51)
    grid = Grid(*bounds, cells)
    assert grid.edges[0][42] < 8.3  # the float edge misses the obstacle
    obstacle = ([8.3, 2.0], [8.5, 3.0])
    abst = _plane(obstacle)
    marked = abst.avoid_meets.reshape(cells)
    assert marked[41, 12] and marked[42, 12] and marked[43, 12]
    assert not marked[40, 12] and not marked[44, 12]
    assert np.all(abst.avoid_meets >= _meets_exactly(bounds, cells, obstacle))
    assert not abst.avoid_inside.any()  # the obstacle is narrower than two cells: none inside


def test_every_cell_meeting_an_obstacle_exactly_or_in_floats_is_marked() -> None:
    """Obstacles with decimal faces on and between the edges of several grids."""
    rng = np.random.default_rng(1)
    for cells in ((51, 51), (30, 17), (7, 13)):
        bounds = ([-0.1, -0.3], [10.1, 4.9])
        for _ in range(4):
            corner = np.round(rng.uniform([0, 0], [8, 3]), 1)
            box = (corner.tolist(), np.round(corner + rng.uniform(0.1, 1.5, 2), 1).tolist())
            abst = _plane(box, bounds, cells)
            exact = _meets_exactly(bounds, cells, box)
            assert np.all(abst.avoid_meets >= exact)
            assert abst.avoid_meets.sum() <= exact.sum() + 2 * sum(cells)  # edge rows at most


def test_scots_vehicle_marks_the_cells_scots_marks() -> None:
    """734 planar obstacle cells, as SCOTS's avoid function (1e-10 tolerance) finds them."""
    from certq.models.scots_vehicle import CELLS, OBSTACLES

    cells = CELLS[:2]
    c = Fraction(1, 10)
    scots = np.array([[any(Fraction(str(a)) - c <= Fraction(2 * i, 10) <= Fraction(str(b)) + c
                           and Fraction(str(d)) - c <= Fraction(2 * j, 10)
                           <= Fraction(str(e)) + c for a, b, d, e in OBSTACLES)
                       for j in range(cells[1])] for i in range(cells[0])])
    model = certq.load_model("scots_vehicle")
    grid = Grid(*model.state_bounds, CELLS)
    from certq.abstraction.build import _terminal_cells

    avoid_meets = _terminal_cells(model, grid)[3].reshape(CELLS)
    np.testing.assert_array_equal(avoid_meets[:, :, 0], scots)
    assert scots.sum() == 734
