"""certq.abstraction.successors: the compiled and numpy expansions write the same CSR entries, and whole
abstractions built with compiled kernels equal those built without."""

from __future__ import annotations

import numpy as np
import pytest

import certq
from certq import native
from certq.abstraction.grid import Grid
from certq.abstraction.successors import Ranges, index_ranges, write_ids

needs_c = pytest.mark.skipif(not native.enabled(), reason="no C compiler for compiled kernels")


def _random_ranges(rng: np.random.Generator, shape: tuple[int, ...], pairs: int) -> Ranges:
    first, span = [], []
    for k in shape:
        f = rng.integers(0, k, pairs)
        first.append(f)
        span.append(rng.integers(1, k - f + 1))
    n_in = np.prod(span, axis=0)
    n_in[rng.random(pairs) < 0.2] = 0  # terminal sources or boxes that miss the state box
    return Ranges(first, span, n_in, rng.random(pairs) < 0.3, rng.random(pairs) < 0.2)


@needs_c
@pytest.mark.parametrize("cells", [1, 2, 7, 51, 300])
@pytest.mark.parametrize("skew", [1.0, 3.0, 1 / 3])
def test_compiled_cells_along_an_axis_are_grid_index_range(cells: int, skew: float,
                                                           monkeypatch) -> None:
    """On every edge, one ulp either side of it, the centres, both ends of the box and beyond,
    infinities, signed zeros and random keys: the compiled search (successors.c's cell_of)
    gives Grid.index_range's first and last cells of each box clipped to the state box. Its
    start is a guess for uniform edges; with skewed edges (cubes or cube roots of uniform
    ones: guesses too low, then too high) it walks further and is still exact."""
    grid = Grid(np.array([-0.3]), np.array([2.9]), (cells,), None)
    if skew != 1.0:
        grid.edges[0] = -0.3 + 3.2 * np.linspace(0.0, 1.0, cells + 1) ** skew
    e = grid.edges[0]
    rng = np.random.default_rng(cells)
    keys = np.concatenate([e, np.nextafter(e, -np.inf), np.nextafter(e, np.inf),
                           e[:-1] / 2 + e[1:] / 2, [-np.inf, np.inf, 0.0, -0.0, -5.0, 7.0],
                           rng.uniform(-0.5, 3.1, 2000)])
    rng.shuffle(keys)
    half = keys.size // 2
    lo, hi = np.minimum(keys[:half], keys[half:2 * half]), np.maximum(keys[:half],
                                                                        keys[half:2 * half])
    state = (np.array([-0.3]), np.array([2.9]))
    args = (grid, state, None, [lo], [hi], np.zeros(half, bool), np.ones(half, bool))
    compiled = index_ranges(*args)
    monkeypatch.setenv("CERTQ_NATIVE", "0")
    by_numpy = index_ranges(*args)
    first, last = grid.index_range(np.maximum(lo, -0.3), np.minimum(hi, 2.9), 0)
    inside = (hi >= -0.3) & (lo <= 2.9)
    for got in (compiled, by_numpy):
        assert got.first[0].dtype == np.int64
        np.testing.assert_array_equal(got.first[0][inside], first[inside])
        np.testing.assert_array_equal((got.first[0] + got.span[0] - 1)[inside], last[inside])
        np.testing.assert_array_equal(got.n_in, np.where(inside, got.span[0], 0))
    np.testing.assert_array_equal(compiled.first[0], by_numpy.first[0])
    np.testing.assert_array_equal(compiled.span[0], by_numpy.span[0])


@needs_c
@pytest.mark.parametrize("shape", [(7,), (5, 9), (4, 3, 6), (3, 2, 4, 5)])
def test_compiled_and_numpy_write_the_same_entries(shape: tuple[int, ...], monkeypatch) -> None:
    rng = np.random.default_rng(len(shape))
    grid = Grid(np.zeros(len(shape)), np.ones(len(shape)), shape, None)
    ranges = _random_ranges(rng, shape, 500)
    counts = ranges.counts
    starts = np.cumsum(counts) - counts
    compiled = np.full(int(counts.sum()) + 3, -7, np.int32)  # the tail must stay untouched
    write_ids(grid, ranges, starts, compiled)
    monkeypatch.setenv("CERTQ_NATIVE", "0")
    by_numpy = np.full_like(compiled, -7)
    write_ids(grid, ranges, starts, by_numpy)
    assert np.array_equal(compiled, by_numpy)
    assert np.all(compiled[-3:] == -7) and np.all(compiled[:-3] >= 0)
    p = int(np.flatnonzero(ranges.n_in > 0)[0])  # one pair by hand: its box in C order
    box = np.ravel_multi_index(np.indices([int(s[p]) for s in ranges.span]).reshape(len(shape), -1)
                               + np.array([[int(f[p])] for f in ranges.first]), shape)
    assert np.array_equal(compiled[starts[p]:starts[p] + box.size], box)


@needs_c
@pytest.mark.parametrize("method", certq.METHODS)
@pytest.mark.parametrize("inputs", [dict(inputs=(3,)), dict(input_values=[[-1.0], [0.5]])])
def test_abstraction_is_the_same_with_or_without_compiled_kernels(method: str, inputs: dict,
                                                                 monkeypatch) -> None:
    """Van der Pol's tape uses IEEE operations only, on which compiled and numpy interval
    rules agree bit for bit: the whole relation and both reward tables are equal."""
    model = certq.load_model("van_der_pol")
    compiled = certq.abstract(model, cells=(70, 60), enclosure=method, **inputs)
    monkeypatch.setenv("CERTQ_NATIVE", "0")
    by_numpy = certq.abstract(model, cells=(70, 60), enclosure=method, **inputs)
    assert compiled.digest == by_numpy.digest
