"""The successor search at the edges, on both twins: boxes whose bounds are an interior edge, a
face of the state box or of the goal, or one ulp either side, on uniform and skewed edges.

Soundness of the search is a statement about points: every point of a successor box that lies
in the state box has its cell (``Grid.cell_of``, the partition: an interior edge belongs to the
cell above it, the top face to the last cell) among the pair's successors; a point beyond the
state box has GOAL listed if it lies in the goal, else OUTSIDE. The tests check it on the
points of each box that are edges, faces or corners, with the compiled search
(certq/native/successors.c) and with its numpy twin (``Grid.index_range``), each against
``cell_of``, never against the other. The terminal cells are checked the same way: a cell meets
the goal or an avoid box when the closed boxes share a point, even one of a face.
"""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest

import certq
from certq import native
from certq.abstraction import GOAL, OUTSIDE, Grid
from certq.abstraction.successors import index_ranges, write_ids
from certq.solution.bellman import terminal_values

STATE = (np.array([-0.3, 0.1]), np.array([2.9, 0.7]))
GOAL_BOX = (np.array([0.0, 0.25]), np.array([3.4, 0.55]))  # reaches beyond the top in x


def _grid(skewed: bool) -> Grid:
    """7 x 5 cells; skewed: edges at cubes (x) and cube roots (y) of uniform ones, where the
    compiled search's uniform guess is off by several cells."""
    grid = Grid(*STATE, (7, 5))
    if skewed:
        for k, power in ((0, 3.0), (1, 1 / 3)):
            e = STATE[0][k] + (STATE[1][k] - STATE[0][k]) * np.linspace(0, 1, 8 - 2 * k) ** power
            e[0], e[-1] = STATE[0][k], STATE[1][k]
            grid.edges[k] = e
    return grid


def _goal(grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """The goal with its faces on interior edges inside the state box (and beyond the box's top
    face in x)."""
    lo = np.array([grid.edges[0][4], grid.edges[1][2]])
    return lo, np.array([GOAL_BOX[1][0], grid.edges[1][4]])


def _specials(grid: Grid, goal: tuple | None, k: int) -> np.ndarray:
    """Along axis k: every edge, the goal's faces, points beyond the state box, and the floats
    one ulp either side of each."""
    base = list(grid.edges[k]) + [STATE[0][k] - 0.4, STATE[1][k] + 0.4]
    if goal is not None:
        base += [goal[0][k], goal[1][k]]
    base = np.array(base)
    return np.unique(np.concatenate([base, np.nextafter(base, -np.inf),
                                     np.nextafter(base, np.inf)]))


def _intervals(values: np.ndarray, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Point intervals at every special value, intervals between neighbours and one apart,
    and random pairs of special values."""
    out = [(v, v) for v in values]
    out += list(itertools.pairwise(values))
    out += [(a, b) for a, b in zip(values[:-3], values[3:])]
    for _ in range(40):
        a, b = sorted(rng.choice(values, 2))
        out.append((a, b))
    return out


def _boxes(grid: Grid, goal: tuple | None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    rng = np.random.default_rng(7)
    per_axis = [_intervals(_specials(grid, goal, k), rng) for k in range(grid.dim)]
    pairs = list(itertools.product(*per_axis))
    lo = [np.array([p[k][0] for p in pairs]) for k in range(grid.dim)]
    hi = [np.array([p[k][1] for p in pairs]) for k in range(grid.dim)]
    return lo, hi


def _successors(grid: Grid, goal: tuple | None, lo: list[np.ndarray], hi: list[np.ndarray],
                compiled: bool) -> tuple[np.ndarray, np.ndarray]:
    """The CSR (indptr, indices) the build writes for these boxes, by one twin."""
    with native.disabled(not compiled):
        live = np.ones(lo[0].size, bool)
        ranges = index_ranges(grid, STATE, goal, lo, hi, np.zeros(live.size, bool), live)
        counts = ranges.counts
        indptr = np.concatenate([[0], np.cumsum(counts)])
        indices = np.empty(int(indptr[-1]), np.int32)
        write_ids(grid, ranges, indptr[:-1], indices)
    return indptr, indices


def _expected(grid: Grid, goal: tuple | None, points: np.ndarray) -> np.ndarray:
    """The id a point must find among its box's successors: its cell, else GOAL or OUTSIDE."""
    want = grid.cell_of(points)
    want[want == OUTSIDE] = grid.size
    if goal is not None:
        in_goal = np.all((points >= goal[0]) & (points <= goal[1]), axis=1)
        want[(want == grid.size) & in_goal] = grid.size + 1
    return want


def _axis_points(lo: np.ndarray, hi: np.ndarray, k: int, goal: tuple | None) -> np.ndarray:
    """Per box, the coordinates along axis k to look at: both ends, the floats next to them
    inside the box, and the faces of the state box and of the goal that lie in it (an end
    where a candidate falls outside the box). Shape (boxes, 8)."""
    faces = [STATE[0][k], STATE[1][k]] + ([goal[0][k], goal[1][k]] if goal is not None
                                          else [lo, hi])
    cand = np.stack(np.broadcast_arrays(lo, hi, np.nextafter(lo, np.inf),
                                        np.nextafter(hi, -np.inf), *faces), axis=1)
    return np.where((cand >= lo[:, None]) & (cand <= hi[:, None]), cand, lo[:, None])


def _check(grid: Grid, goal: tuple | None, compiled: bool) -> int:
    """Every end, face and corner point of every box finds its id; returns the points seen."""
    lo, hi = _boxes(grid, goal)
    indptr, indices = _successors(grid, goal, lo, hi, compiled)
    n_boxes, width = lo[0].size, grid.size + 2
    axes = [_axis_points(lo[k], hi[k], k, goal) for k in range(grid.dim)]
    points = np.stack([np.repeat(axes[0], 8, axis=1), np.tile(axes[1], (1, 8))], axis=-1)
    box = np.repeat(np.arange(n_boxes), points.shape[1])
    points = points.reshape(-1, 2)
    want = box * width + _expected(grid, goal, points)
    listed = np.repeat(np.arange(n_boxes), np.diff(indptr)) * width + indices
    lost = ~np.isin(want, listed)
    examples = [(lo[0][b], lo[1][b], hi[0][b], hi[1][b], points[i].tolist(), want[i] % width)
                for i, b in zip(np.flatnonzero(lost)[:3], box[lost][:3])]
    assert not lost.any(), f"{lost.sum()} points lose their successor, e.g. {examples}"
    return points.shape[0]


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
@pytest.mark.parametrize("skewed", [False, True], ids=["uniform", "skewed"])
@pytest.mark.parametrize("with_goal", [True, False], ids=["goal", "no-goal"])
def test_every_edge_point_of_a_box_finds_its_successor(compiled: bool, skewed: bool,
                                                       with_goal: bool) -> None:
    if compiled and not native.enabled():
        pytest.skip("no C compiler: the numpy twin is the only one")
    grid = _grid(skewed)
    goal = _goal(grid) if with_goal else None
    assert _check(grid, goal, compiled) > 10_000


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_a_box_on_an_interior_edge_lists_the_cell_above(compiled: bool) -> None:
    """A box [e_i, e_i] or [e_{i-1}, e_i] on interior edge e_i meets the cell above it; one ulp
    below the edge it does not need to (and the point box there is the cell below)."""
    if compiled and not native.enabled():
        pytest.skip("no C compiler: the numpy twin is the only one")
    grid = _grid(False)
    e = grid.edges[0]
    y = np.full(e.size - 2, 0.4)
    for lo_x, hi_x, cells in ((e[1:-1], e[1:-1], [[1], [2], [3], [4], [5], [6]]),
                              (e[:-2], e[1:-1], [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5],
                                                 [5, 6]])):
        indptr, indices = _successors(grid, None, [lo_x, y], [hi_x, y], compiled)
        row = int(grid.cell_of([[0.0, 0.4]])[0] % grid.shape[1])
        for p, want in enumerate(cells):
            got = indices[indptr[p]:indptr[p + 1]]
            assert sorted(got.tolist()) == [c * grid.shape[1] + row for c in want], p


def test_boxes_equal_to_cells_list_their_upper_neighbours() -> None:
    """Through the whole build: the interval image of the identity is the cell itself, whose
    upper edges belong to the cells above; its corners' cells are successors."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    model = certq.Model(x, u, x, state_bounds=STATE, input_bounds=([0.0], [0.0]), name="id")
    abst = certq.abstract(model, cells=(7, 5), input_values=[[0.0]], enclosure="interval")
    lo, hi = abst.cell_bounds(np.arange(abst.n_cells))
    for s in range(abst.n_cells):
        succ = abst.successors(s, 0)
        corners = [[a, b] for a in (lo[s, 0], hi[s, 0]) for b in (lo[s, 1], hi[s, 1])]
        assert np.isin(abst.cell_of(corners), succ).all(), s
        assert OUTSIDE not in succ and GOAL not in succ


def _exact_terminal(grid: Grid, box: tuple) -> tuple[np.ndarray, np.ndarray]:
    """(meets, inside) of every closed cell with the closed box, one comparison at a time."""
    lo, hi = grid.cell_bounds(np.arange(grid.size))
    meets = np.array([all(lo[c, k] <= box[1][k] and hi[c, k] >= box[0][k] for k in range(2))
                      for c in range(grid.size)])
    inside = np.array([all(lo[c, k] >= box[0][k] and hi[c, k] <= box[1][k] for k in range(2))
                       for c in range(grid.size)])
    return meets, inside


@pytest.mark.parametrize("shift", [-1, 0, 1], ids=["ulp-in", "on-edges", "ulp-out"])
def test_terminal_cells_and_values_at_the_faces(shift: int) -> None:
    """Goal and avoid boxes with their faces on edges, or one ulp inside or outside them: a
    cell that shares one point with the goal is worth 0 among its terminal values, one that
    shares a point with an avoid box takes the avoid value, and only a cell inside one of them
    is terminal."""
    grid = Grid(*STATE, (7, 5))
    ex, ey = grid.edges

    def nudged(lo: list[float], hi: list[float]) -> tuple[np.ndarray, np.ndarray]:
        out = np.inf if shift > 0 else -np.inf
        lo, hi = np.array(lo), np.array(hi)
        if shift:
            lo, hi = np.nextafter(lo, -out), np.nextafter(hi, out)
        return lo, hi

    goal = nudged([ex[3], ey[1]], [ex[6], ey[4]])
    avoid = nudged([ex[0], ey[1]], [ex[2], ey[3]])
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    model = certq.Model(x, u, x, state_bounds=STATE, input_bounds=([0.0], [0.0]), goal=goal,
                        avoid=[avoid], avoid_value=-50.0, name="faces")
    abst = certq.abstract(model, cells=(7, 5), input_values=[[0.0]])
    goal_meets, goal_inside = _exact_terminal(grid, goal)
    avoid_meets, avoid_inside = _exact_terminal(grid, avoid)
    for got, want in ((abst.goal_meets, goal_meets), (abst.goal_inside, goal_inside),
                      (abst.avoid_inside, avoid_inside)):
        np.testing.assert_array_equal(got, want)
    # "meets an avoid box" is decided on each cell widened to hold its exact cell too
    (xl, xh), (yl, yh) = (grid.exact_axis_boxes(k) for k in range(2))
    along_x = ((xl <= avoid[1][0]) & (xh >= avoid[0][0]))[:, 0]
    along_y = ((yl <= avoid[1][1]) & (yh >= avoid[0][1]))[:, 0]
    widened = along_x[:, None] & along_y[None, :]
    assert np.all(abst.avoid_meets >= avoid_meets)
    np.testing.assert_array_equal(abst.avoid_meets, widened.reshape(-1))
    term = terminal_values(abst, 0.9)
    reaches_goal = goal_meets & ~avoid_inside
    assert np.all(term.lo_term[reaches_goal] <= 0) and np.all(term.hi_term[reaches_goal] >= 0)
    assert np.all(term.lo_term[avoid_meets] <= -50) and np.all(term.hi_term[avoid_meets] >= -50)
    np.testing.assert_array_equal(abst.terminal, goal_inside | avoid_inside)
    assert goal_meets.sum() > goal_inside.sum() > 0
