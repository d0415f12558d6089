"""Compile small C kernels at run time and load them with ctypes, with a cache on disk.

This folder holds the kernels' sources: ``rounding.h`` (the outward rounding every kernel
shares), ``csr.h`` (the relation's row pointers), ``interval.c`` (the interval rules that
:mod:`certq.inclusion.codegen` writes tapes against), ``affine.c``, ``successors.c`` and
``reverse_kernel.c`` (the abstraction's build and the relation read backwards),
``solve_kernel.c``, ``safety_kernel.c``, ``product_kernel.c`` and ``learn_kernel.c`` (the
solvers). Each has a numpy twin in the stage
that uses it, and a test that the two agree bit for bit.

certq writes a few hot loops (interval tapes, the learning step) in C when a C compiler is on
the machine, and keeps their numpy versions as the fallback: :func:`load` returns None when
compilation is switched off (``CERTQ_NATIVE=0``), when no compiler is found, or when it fails.
Every source is compiled after ``rounding.h`` and ``csr.h``, what all kernels share: the one-ulp
outward rounding (``up``, ``down``), the NaN-propagating minimum and maximum, and ``row``. Compiled
objects are cached under ``CERTQ_CACHE`` (default ``~/.cache/certq``) by a hash of the source
and flags, so each kernel is compiled once per machine.

The flags keep IEEE semantics exact: no fast-math, no contraction of a*b+c into a fused
multiply-add (the outward rounding of each operation assumes round-to-nearest per operation).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from functools import lru_cache
from pathlib import Path

FLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-fno-fast-math", "-ffp-contract=off",
         "-fno-unsafe-math-optimizations")
_failed: set[str] = set()


def enabled() -> bool:
    """Whether compiled kernels may be used: a C compiler is present and CERTQ_NATIVE != 0."""
    return os.environ.get("CERTQ_NATIVE", "1") != "0" and compiler() is not None


@contextlib.contextmanager
def disabled(off: bool = True):
    """Inside the block, use the numpy versions (CERTQ_NATIVE=0), e.g. to time both."""
    old = os.environ.get("CERTQ_NATIVE")
    if off:
        os.environ["CERTQ_NATIVE"] = "0"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("CERTQ_NATIVE", None)
        else:
            os.environ["CERTQ_NATIVE"] = old


@lru_cache(maxsize=1)
def compiler() -> str | None:
    """The C compiler to use: $CC, else cc, gcc or clang on the PATH."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def cache_dir() -> Path:
    root = os.environ.get("CERTQ_CACHE") or os.path.join(Path.home(), ".cache", "certq")
    return Path(root) / "native"


def kernel(filename: str) -> ctypes.CDLL | None:
    """The library of a kernel of this folder (``"solve_kernel.c"``), or None as :func:`load`.

    Each file is read, hashed and opened once per process; the switch (``CERTQ_NATIVE``) is
    read on every call, so :func:`disabled` takes effect at once."""
    return _file_kernel(filename) if enabled() else None


def read_source(filename: str) -> str:
    """The text of a C file of this folder."""
    return (Path(__file__).parent / filename).read_text()


@lru_cache(maxsize=None)
def _file_kernel(filename: str) -> ctypes.CDLL | None:
    return load(read_source(filename), Path(filename).stem)


def load(source: str, name: str = "kernel") -> ctypes.CDLL | None:
    """The shared library built from C ``source``, after rounding.h and csr.h (what every
    kernel shares), or None (see the module docstring)."""
    if not enabled():
        return None
    source = _prelude() + source
    key = hashlib.sha256("\0".join((source, *FLAGS, compiler() or "")).encode()).hexdigest()[:24]
    if key in _failed:
        return None
    path = cache_dir() / f"{name}-{key}.so"
    if not path.exists():
        try:
            _compile(source, path)
        except (OSError, subprocess.SubprocessError) as err:
            _failed.add(key)
            warnings.warn(f"certq: compiling the {name} kernel failed, using numpy ({err})",
                          RuntimeWarning, stacklevel=2)
            return None
    return _open(str(path))


@lru_cache(maxsize=1)
def _prelude() -> str:
    return read_source("rounding.h") + "\n" + read_source("csr.h") + "\n"


@lru_cache(maxsize=None)
def _open(path: str) -> ctypes.CDLL:
    return ctypes.CDLL(path)


def _compile(source: str, path: Path) -> None:
    """Compile into a temporary file next to ``path`` and rename it: concurrent processes
    never see a half-written library."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        src = Path(tmp) / "kernel.c"
        src.write_text(source)
        out = Path(tmp) / "kernel.so"
        done = subprocess.run([compiler(), *FLAGS, "-o", str(out), str(src), "-lm"],
                              capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            raise subprocess.SubprocessError(done.stderr.strip().splitlines()[-1:] or
                                             f"exit {done.returncode}")
        os.replace(out, path)
