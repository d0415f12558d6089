"""certq.native: C kernels compiled once, cached on disk, and switched off on request."""

from __future__ import annotations

import ctypes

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
