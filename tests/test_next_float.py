"""certq.inclusion.interval's up and down, one step of the bit pattern, are np.nextafter
towards +inf and -inf bit for bit: zeros, subnormals, the largest floats, infinities, NaN,
random patterns, any shape, scalars; other dtypes are np.nextafter's."""

from __future__ import annotations

import numpy as np

from certq.inclusion.interval import down, up

TINY = np.nextafter(0.0, 1.0)
MAX = np.finfo(float).max
NORMAL = np.finfo(float).tiny
SPECIAL = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, -np.nan, TINY, -TINY, 2 * TINY,
                    -2 * TINY, MAX, -MAX, 1.0, -1.0, NORMAL, -NORMAL, NORMAL - TINY,
                    TINY - NORMAL, np.nextafter(MAX, 0.0), -np.nextafter(MAX, 0.0)])


def _same(got, want) -> bool:
    got, want = np.asarray(got), np.asarray(want)
    if got.shape != want.shape or got.dtype != want.dtype:
        return False
    nan = np.isnan(want)
    return bool(np.array_equal(np.isnan(got), nan)
                and np.array_equal(got[~nan].view(np.int64), want[~nan].view(np.int64)))


def _both(x):
    with np.errstate(over="ignore", invalid="ignore"):
        return np.nextafter(x, np.inf), np.nextafter(x, -np.inf)


def test_up_and_down_are_nextafter_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    patterns = rng.integers(np.iinfo(np.int64).min, np.iinfo(np.int64).max, 20000,
                            dtype=np.int64).view(np.float64)
    with np.errstate(over="ignore"):  # some overflow to +-inf, which are cases too
        scaled = np.ldexp(rng.standard_normal(20000), rng.integers(-1074, 1024, 20000))
    x = np.concatenate([SPECIAL, patterns, scaled])
    want_up, want_down = _both(x)
    assert _same(up(x), want_up) and _same(down(x), want_down)
    grid = x[:60].reshape(3, 4, 5)
    assert _same(up(grid), _both(grid)[0]) and _same(down(grid.T), _both(grid.T)[1])
    strided, wide = x[::3], np.broadcast_to(x[:7], (4, 7))  # views: a stride, a zero stride
    assert _same(up(strided), _both(strided)[0]) and _same(down(wide), _both(wide)[1])
    assert _same(up(np.empty(0)), np.empty(0)) and _same(down(np.empty((2, 0))), np.empty((2, 0)))


def test_scalars_and_other_dtypes_are_as_nextafter() -> None:
    for v in SPECIAL:
        for arg in (float(v), np.float64(v), np.array(v)):
            for got, want in ((up(arg), _both(arg)[0]), (down(arg), _both(arg)[1])):
                assert type(got) is type(want) and _same(got, want), (v, got, want)
    for arg in (np.arange(5), 3, np.float32(1.5), np.array([1.0, -0.0], np.float32)):
        for got, want in ((up(arg), _both(arg)[0]), (down(arg), _both(arg)[1])):
            assert type(got) is type(want) and np.asarray(got).dtype == np.asarray(want).dtype
            assert np.array_equal(got, want)
