"""SCOTS v0.2 side by side: build its examples, run them, read their times and winning sets.

SCOTS prints ``Elapsed time is t seconds.`` after its abstraction and after its synthesis,
timed by ``utils/TicToc.hh`` on the wall clock. On a shared machine the wall clock counts the
other processes' turns too, so :func:`build` compiles the examples against a ``TicToc.hh`` of
the same interface that reads the process's CPU clock instead (written next to the binaries,
found before SCOTS's own). :func:`run` starts a binary in a scratch directory and returns its
CPU seconds for the abstraction and the synthesis, the child's whole CPU time by
``getrusage(RUSAGE_CHILDREN)``, the winning domain's size and its cells (SCOTS's ids, axis 0
fastest), read from the ``controller.scs`` it writes.

    python benchmarks/scots_side.py SCOTS_SOURCE OUT_DIR   # builds OUT_DIR/{vehicle,dcdc}
"""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ENV = "CERTQ_SCOTS_BUILD"
EXAMPLES = ("vehicle", "dcdc")
FLAGS = ("-O3", "-march=native", "-std=c++11", "-DNDEBUG", "-include", "limits")
CPU_TICTOC = """// TicToc.hh for certq's benchmarks: SCOTS's interface, the process's CPU clock.
#ifndef TICTOC_HH_
#define TICTOC_HH_
#include <ctime>
#include <iostream>
class TicToc {
  std::clock_t start = 0;
 public:
  void tic() { start = std::clock(); }
  void toc() {
    double dt = double(std::clock() - start) / CLOCKS_PER_SEC;
    std::cout << "Elapsed time is " << dt << " seconds." << std::endl;
  }
};
#endif
"""


def build(source: Path, out: Path) -> list[Path]:
    """Compile SCOTS's vehicle and dcdc examples (no BDD library needed) into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    shim = out / "cpu_clock"
    shim.mkdir(exist_ok=True)
    (shim / "TicToc.hh").write_text(CPU_TICTOC)
    made = []
    for name in EXAMPLES:
        target = out / name
        subprocess.run(["g++", *FLAGS, f"-I{shim}", f"-I{source / 'src'}",
                        f"-I{source / 'utils'}", str(source / "examples" / name / f"{name}.cc"),
                        "-o", str(target)], check=True)
        made.append(target)
    return made


def binary(name: str) -> Path | None:
    """The built example ``name`` in the directory ``$CERTQ_SCOTS_BUILD``, or None."""
    where = os.environ.get(ENV)
    if not where:
        return None
    path = Path(where) / name
    if not path.is_file():
        raise FileNotFoundError(f"{ENV}={where} holds no {name}: build it with "
                                f"python benchmarks/scots_side.py SCOTS_SOURCE {where}")
    return path


def run(path: Path) -> dict:
    """Run a SCOTS example once: its two timed stages (CPU s, from its own output), the
    child's CPU seconds (user + system), the winning domain's size and cells."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as scratch:
        done = subprocess.run([str(path)], cwd=scratch, capture_output=True, text=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        winning = winning_cells(Path(scratch) / "controller.scs")
    times = [float(t) for t in re.findall(r"Elapsed time is ([0-9.eE+-]+) seconds", done.stdout)]
    size = re.search(r"Winning domain size: (\d+)", done.stdout)
    if len(times) != 2 or size is None:
        raise RuntimeError(f"{path} printed no build and synthesis times:\n{done.stdout}")
    child = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"build": times[0], "solve": times[1], "process": child,
            "winning": int(size.group(1)), "cells": winning}


def least(path: Path, repeats: int) -> dict:
    """:func:`run` ``repeats`` times: the least of each time, the last winning set."""
    runs = [run(path) for _ in range(repeats)]
    out = dict(runs[-1])
    for key in ("build", "solve", "process"):
        out[key] = min(r[key] for r in runs)
    out["total"] = min(r["build"] + r["solve"] for r in runs)
    return out


def winning_cells(path: Path) -> np.ndarray:
    """SCOTS's ids of the winning cells in a ``controller.scs`` (the first column of its
    WINNINGDOMAIN matrix)."""
    lines = path.read_text().splitlines()
    start = lines.index("#MATRIX:DATA") + 2  # then a #BEGIN line
    ids = [int(line.split()[0]) for line in lines[start:] if line and not line.startswith("#")]
    return np.array(ids, np.int64)


def to_certq(ids: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """certq's cell ids (C order) of SCOTS's ids (axis 0 fastest) on the same grid."""
    return np.ravel_multi_index(np.unravel_index(ids, shape, order="F"), shape)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__.splitlines()[-1].strip())
    for made in build(Path(sys.argv[1]), Path(sys.argv[2])):
        print(f"built {made}")
