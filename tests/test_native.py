"""certq.native: C kernels compiled once, cached on disk, and switched off on request."""

from __future__ import annotations

import ctypes
import math
import struct

import pytest

from certq import native

pytestmark = pytest.mark.skipif(native.compiler() is None, reason="no C compiler")

SOURCE = "double twice(double x) { return 2.0 * x; }\n"


def _twice(lib: ctypes.CDLL) -> float:
    lib.twice.restype, lib.twice.argtypes = ctypes.c_double, [ctypes.c_double]
    return lib.twice(1.25)


def test_compiles_once_into_the_cache(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("CERTQ_CACHE", str(tmp_path))
    lib = native.load(SOURCE, "probe")
    assert lib is not None and _twice(lib) == 2.5
    built = list((tmp_path / "native").glob("probe-*.so"))
    assert len(built) == 1
    stamp = built[0].stat().st_mtime_ns
    assert _twice(native.load(SOURCE, "probe")) == 2.5
    assert built[0].stat().st_mtime_ns == stamp  # loaded, not compiled again


def test_switched_off(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("CERTQ_CACHE", str(tmp_path))
    with native.disabled():
        assert not native.enabled() and native.load(SOURCE, "probe") is None
    assert native.enabled()
    monkeypatch.setenv("CERTQ_NATIVE", "0")
    assert native.load(SOURCE, "probe") is None
    with native.disabled(False):  # leaves the setting as it was
        assert not native.enabled()


def test_a_failing_compile_falls_back_with_a_warning(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("CERTQ_CACHE", str(tmp_path))
    with pytest.warns(RuntimeWarning, match="broken kernel failed"):
        assert native.load("this is not C", "broken") is None
    assert native.load("this is not C", "broken") is None  # remembered: no second attempt


SHARED = """
void extremes(const double *x, const double *y, double *out, int64_t n) {
    for (int64_t i = 0; i < n; i++) {
        out[i] = nmin(x[i], y[i]); out[n + i] = nmax(x[i], y[i]);
        out[2 * n + i] = nmin_first(x[i], y[i]); out[3 * n + i] = nmax_first(x[i], y[i]);
    }
}
"""


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _extreme(a: float, b: float, a_wins: bool, tie_to_a: bool) -> float:
    """rounding.h's rule: a NaN operand is the result (a first); else the winner of the
    comparison; of equal numbers (-0.0 and +0.0), a or b as the name says."""
    if math.isnan(a) or math.isnan(b):
        return a if math.isnan(a) else b
    if a == b:
        return a if tie_to_a else b
    return a if a_wins else b


def test_the_shared_minimum_and_maximum_propagate_nan_and_name_their_tie() -> None:
    """rounding.h's NaN-propagating extremes, that every kernel gets: nmin and nmax (the
    interval rules) return b of two equal numbers, nmin_first and nmax_first (the learning
    step) a; they differ only for -0.0 and +0.0."""
    special = [0.0, -0.0, 5e-324, -5e-324, 1.0, -1.0, 2.5, -2.5, 1.7976931348623157e308,
               -math.inf, math.inf, math.nan, -math.nan]
    pairs = [(a, b) for a in special for b in special]
    n = len(pairs)
    x = (ctypes.c_double * n)(*(a for a, _ in pairs))
    y = (ctypes.c_double * n)(*(b for _, b in pairs))
    out = (ctypes.c_double * (4 * n))()
    lib = native.load(SHARED, "extremes")
    lib.extremes(x, y, out, ctypes.c_int64(n))
    for i, (a, b) in enumerate(pairs):
        want = [_extreme(a, b, a < b, False), _extreme(a, b, a > b, False),
                _extreme(a, b, a < b, True), _extreme(a, b, a > b, True)]
        got = [out[k * n + i] for k in range(4)]
        assert list(map(_bits, got)) == list(map(_bits, want)), (a, b, got, want)
