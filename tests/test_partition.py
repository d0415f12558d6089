"""certq.abstraction.partition: leaves of dyadic splits of a base grid's cells. Their boxes are
the refined uniform grids' cells, float for float; they tile the box; cell_of and meeting agree
with a brute force over all leaves, on points and boxes at every edge, one ulp either side."""

from __future__ import annotations

import numpy as np
import pytest

from certq.abstraction.grid import OUTSIDE, Grid
from certq.abstraction.partition import MAX_LEVEL, Partition

LO, HI = np.array([-1.2, -0.07, 0.1]), np.array([0.6, 0.07, 2.9])


def _random_partition(seed: int, rounds: int = 6, counts=(5, 3, 7)) -> Partition:
    """A base grid of odd counts split at random leaves along random axes, several rounds, so
    that leaves of many sizes neighbour each other."""
    rng = np.random.default_rng(seed)
    part = Partition.uniform(Grid(LO, HI, list(counts)))
    for _ in range(rounds):
        leaves = rng.choice(part.size, size=max(1, part.size // 4), replace=False)
        part = part.split(leaves, rng.integers(0, part.dim, leaves.size))
    return part


def _brute_holds(part: Partition, X: np.ndarray) -> np.ndarray:
    """(N, leaves) whether each leaf's half-open box holds each point (closed at the top of
    the state box), from the leaves' bounds alone."""
    lo, hi = part.bounds(np.arange(part.size))
    x = X[:, None, :]
    top = hi[None] == part.base.hi
    return np.all((lo[None] <= x) & ((x < hi[None]) | (top & (x <= hi[None]))), axis=2)


def _edge_points(part: Partition, rng: np.random.Generator, n: int) -> np.ndarray:
    """Points whose coordinates are leaf edges, one ulp either side, or interior values."""
    lo, hi = part.bounds(np.arange(part.size))
    choices = [np.concatenate([lo[:, k], hi[:, k], np.nextafter(lo[:, k], -np.inf),
                               np.nextafter(hi[:, k], np.inf),
                               rng.uniform(part.base.lo[k], part.base.hi[k], 50)])
               for k in range(part.dim)]
    return np.stack([rng.choice(c, n) for c in choices], axis=1)


def test_the_uniform_partition_is_the_base_grid():
    grid = Grid(LO, HI, [5, 3, 7])
    part = Partition.uniform(grid)
    assert part.size == grid.size
    for a, b in zip(part.bounds(np.arange(part.size)), grid.cell_bounds(np.arange(grid.size))):
        assert np.array_equal(a, b)
    X = _edge_points(part, np.random.default_rng(0), 2000)
    assert np.array_equal(part.cell_of(X), grid.cell_of(X))


@pytest.mark.parametrize("seed", range(4))
def test_leaves_are_cells_of_the_refined_grids_and_tile_the_box(seed):
    part = _random_partition(seed)
    lo, hi = part.bounds(np.arange(part.size))
    nodes = part.leaf_nodes
    for k in range(part.dim):
        for level in np.unique(part.levels[nodes, k]):
            at = part.levels[nodes, k] == level
            fine = Grid(LO, HI, [c * 2 ** int(level) if j == k else c
                                 for j, c in enumerate(part.base.shape)])
            i = part.index[nodes[at], k]
            assert np.array_equal(lo[at, k], fine.edges[k][i])
            assert np.array_equal(hi[at, k], fine.edges[k][i + 1])
    # Volumes add up to the box's, computed in exact fractions of the base cells.
    depth = part.levels[nodes].astype(np.int64).sum(axis=1)
    assert np.sum(2.0 ** -depth) == part.base.size
    # Every point is in exactly one leaf, including the edges.
    X = _edge_points(part, np.random.default_rng(seed), 3000)
    X = X[np.all((X >= LO) & (X <= HI), axis=1)]
    assert np.all(_brute_holds(part, X).sum(axis=1) == 1)


@pytest.mark.parametrize("seed", range(4))
def test_cell_of_is_the_leaf_that_holds_the_point(seed):
    part = _random_partition(seed)
    X = _edge_points(part, np.random.default_rng(10 + seed), 4000)
    got = part.cell_of(X)
    holds = _brute_holds(part, X)
    inside = np.all((X >= LO) & (X <= HI), axis=1)
    assert np.all(got[~inside] == OUTSIDE)
    assert np.array_equal(got[inside], np.argmax(holds[inside], axis=1))
    assert np.all(part.cell_of(np.full((1, 3), np.nan)) == OUTSIDE)


@pytest.mark.parametrize("seed", range(4))
def test_meeting_lists_the_leaves_that_hold_a_point_of_the_box(seed):
    part = _random_partition(seed)
    rng = np.random.default_rng(20 + seed)
    a = _edge_points(part, rng, 600)
    b = _edge_points(part, rng, 600)
    blo, bhi = np.minimum(a, b), np.maximum(a, b)
    blo[:50] -= 5.0  # boxes reaching beyond the state box
    blo[50:55] = bhi[50:55] + 1.0  # empty boxes
    blo[55, 1] = np.nan
    indptr, leaves = part.meeting(blo, bhi)
    lo, hi = part.bounds(np.arange(part.size))
    c_lo, c_hi = np.maximum(blo, LO), np.minimum(bhi, HI)
    top = hi == HI
    for j in range(len(blo)):
        got = leaves[indptr[j]:indptr[j + 1]]
        if not np.all(c_lo[j] <= c_hi[j]):
            assert got.size == 0
            continue
        # A leaf holds a point of the closed box iff lo <= bhi and blo < hi (blo <= hi at the top).
        meets = np.all((lo <= c_hi[j]) & ((c_lo[j] < hi) | (top & (c_lo[j] <= hi))), axis=1)
        assert np.array_equal(got, np.flatnonzero(meets)), j
        inner = rng.uniform(c_lo[j], c_hi[j], (20, 3))
        assert np.all(np.isin(part.cell_of(np.vstack([inner, c_lo[j], c_hi[j]])), got))


def test_split_numbers_the_halves_after_the_leaves_kept():
    part = Partition.uniform(Grid([0.0, 0.0], [1.0, 1.0], [2, 1]))
    two = part.split([0], 1)
    assert two.size == 3
    lo, hi = two.bounds(np.arange(3))
    np.testing.assert_array_equal(lo, [[0.5, 0.0], [0.0, 0.0], [0.0, 0.5]])
    np.testing.assert_array_equal(hi, [[1.0, 1.0], [0.5, 0.5], [0.5, 1.0]])
    assert list(two.cell_of([[0.25, 0.5], [0.25, 0.4999], [0.5, 0.0], [1.0, 1.0]])) == \
        [2, 1, 0, 0]


def test_bad_splits_are_refused():
    part = Partition.uniform(Grid([0.0], [1.0], [4]))
    with pytest.raises(IndexError, match=r"leaf ids must be integers in \[0, 4\)"):
        part.split([4], 0)
    with pytest.raises(IndexError):
        part.split([0.5], 0)
    with pytest.raises(ValueError, match="listed twice"):
        part.split([1, 1], 0)
    with pytest.raises(ValueError, match=r"split axes must be in \[0, 1\)"):
        part.split([1], 1)
    # 4 cells split 38 times make 2^40 along the axis, MAX_CELLS: one more split is refused.
    deep = part
    for _ in range(38):
        deep = deep.split([deep.size - 1], 0)
    with pytest.raises(ValueError, match="finer than 1099511627776 cells"):
        deep.split([deep.size - 1], 0)
    one = Partition.uniform(Grid([0.0], [1.0], [1]))
    for _ in range(MAX_LEVEL):
        one = one.split([one.size - 1], 0)
    with pytest.raises(ValueError, match="MAX_LEVEL"):
        one.split([one.size - 1], 0)


@pytest.mark.parametrize("seed", range(3))
def test_exact_bounds_hold_the_exact_leaves_and_the_float_ones(seed):
    """Each leaf's exact edges lo + (hi - lo) i / (K 2^l), in fractions, lie within its exact
    bounds, and so do its float bounds."""
    from fractions import Fraction
    part = _random_partition(seed)
    lo, hi = part.bounds(np.arange(part.size))
    e_lo, e_hi = part.exact_bounds(np.arange(part.size))
    assert np.all(e_lo <= lo) and np.all(e_hi >= hi)
    nodes = part.leaf_nodes
    for leaf in np.random.default_rng(seed).choice(part.size, 200, replace=False):
        for k in range(part.dim):
            count = part.base.shape[k] * 2 ** int(part.levels[nodes[leaf], k])
            i = int(part.index[nodes[leaf], k])
            a, b = Fraction(float(LO[k])), Fraction(float(HI[k]))
            assert Fraction(float(e_lo[leaf, k])) <= a + (b - a) * Fraction(i, count)
            assert Fraction(float(e_hi[leaf, k])) >= a + (b - a) * Fraction(i + 1, count)


@pytest.mark.parametrize("seed", range(4))
def test_compiled_meeting_is_numpys_bit_for_bit(seed, monkeypatch):
    from certq import native
    if native.kernel("partition_kernel.c") is None:
        pytest.skip("no C compiler (or CERTQ_NATIVE=0): the numpy path is the only one")
    part = _random_partition(seed, rounds=8)
    rng = np.random.default_rng(40 + seed)
    a, b = _edge_points(part, rng, 2000), _edge_points(part, rng, 2000)
    blo, bhi = np.minimum(a, b), np.maximum(a, b)
    blo[:100] -= 3.0
    blo[100:110] = bhi[100:110] + 1.0
    bhi[110, 2] = np.nan
    compiled = part.meeting(blo, bhi)
    with native.disabled():
        by_numpy = part.meeting(blo, bhi)
    for got, want in zip(compiled, by_numpy):
        assert got.dtype == want.dtype and np.array_equal(got, want)
    assert compiled[1].size > 10 * len(blo)


def test_half_widths_hold_every_leaf_about_its_centre_in_real_arithmetic():
    """Partition.half_widths and Slab.of_leaves round up: c - h <= lo and hi <= c + h exactly,
    for leaves whose centres and differences round."""
    from fractions import Fraction

    from certq.abstraction.slab import Slab

    # Edges near a tiny negative bound make c - lo inexact, so the rounding up matters.
    base = Grid(np.array([-1e-17, -7.0]), np.array([1.0, 3e-17]), [7, 3])
    part = Partition.uniform(base)
    rng = np.random.default_rng(11)
    for _ in range(7):
        chosen = rng.choice(part.size, part.size // 2, replace=False)
        part = part.split(chosen, rng.integers(0, 2, chosen.size))
    lo, hi = part.bounds(np.arange(part.size))
    slab = Slab.of_leaves(lo, hi, slice(0, part.size))
    centre = (lo + hi) / 2
    for half in (np.stack(part.half_widths, axis=1), slab.half_widths[0]):
        for i in range(part.size):
            for k in range(part.dim):
                c, h = Fraction(float(centre[i, k])), Fraction(float(half[i, k]))
                assert c - h <= Fraction(float(lo[i, k])) and Fraction(float(hi[i, k])) <= c + h
