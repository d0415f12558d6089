"""The Dask backend against the numpy backend, in one process, on one mid-size abstraction.

``mountain_car_gym`` on 577 x 577 cells with the input values -1, 0, 1 (``jacobian``, about
10^6 pairs). Timed, each the minimum of repeats (wall clock):

* the build: ``abstract(..., backend="numpy")`` and ``abstract(..., backend="dask")`` on a local
  cluster of two single-threaded worker processes, started once beforehand (its start-up is
  reported apart);
* value iteration: ``solve(abst, gamma, iterations=SWEEPS)`` with ``solver="vi"`` in memory and
  with ``backend="dask"`` on the same cluster (blocks shipped to the workers included).

Both results are compared table for table. Run from the repository root (replaces the "Dask
backend" section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/cluster.py
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import timeit

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import dask
import distributed
import numpy as np

import certq
from doc_section import replace_section

MODEL, CELLS, VALUES = "mountain_car_gym", (577, 577), [[-1.0], [0.0], [1.0]]
GAMMA, SWEEPS = 0.99, 100
WORKERS = 2
TABLES = ("indptr", "indices", "g_low", "g_high", "goal_inside", "goal_meets", "avoid_inside",
          "avoid_meets")


def best_of(repeats: int, run) -> tuple[float, object]:
    """Least wall time of ``repeats`` calls (garbage collection on), and the last result."""
    results = []
    seconds = min(timeit.repeat(lambda: results.append(run()), "gc.enable()", number=1,
                                repeat=repeats))
    return seconds, results[-1]


def section(repeats: int) -> str:
    model = certq.load_model(MODEL)
    t0 = time.perf_counter()
    with distributed.LocalCluster(n_workers=WORKERS, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as client:
        start = time.perf_counter() - t0
        build = {"numpy": {}, "dask": dict(backend="dask", client=client)}
        builds = {name: best_of(repeats, lambda kw=kw: certq.abstract(
            model, cells=CELLS, input_values=VALUES, **kw)) for name, kw in build.items()}
        abst = builds["numpy"][1]
        same_build = all(np.array_equal(getattr(abst, k), getattr(builds["dask"][1], k))
                         for k in TABLES)
        solve = {"numpy": dict(solver="vi"), "dask": dict(backend="dask", client=client)}
        solves = {name: best_of(repeats, lambda kw=kw: certq.solve(
            abst, GAMMA, iterations=SWEEPS, **kw)) for name, kw in solve.items()}
    a, b = solves["numpy"][1], solves["dask"][1]
    same_solve = np.array_equal(a.q_low, b.q_low) and np.array_equal(a.q_high, b.q_high) and \
        (a.residual_low, a.residual_high) == (b.residual_low, b.residual_high)
    rows = [f"| {name} | {builds[name][0]:.2f} | {solves[name][0]:.2f} | "
            f"{solves[name][0] / (SWEEPS + 1) * 1e3:.1f} |" for name in ("numpy", "dask")]
    return "\n".join([
        "## Dask backend",
        "",
        "Command:",
        "",
        "```bash",
        "OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/cluster.py",
        "```",
        "",
        f"`{MODEL}`, {CELLS[0]} x {CELLS[1]} cells x 3 input values (`jacobian`, "
        f"{abst.n_pairs:,} pairs, {abst.n_transitions:,} transitions, "
        f"{abst.nbytes / 2**20:.0f} MiB of relation); value iteration is {SWEEPS} sweeps at "
        f"gamma = {GAMMA} (plus the one that gives the residuals). Dask: a local cluster of "
        f"{WORKERS} single-threaded worker processes on this 2-core machine, started once in "
        f"{start:.1f} s (not counted below). Wall seconds, minimum of {repeats} runs. Python "
        f"{platform.python_version()}, numpy {np.__version__}, dask {dask.__version__}, "
        f"distributed {distributed.__version__}, {platform.machine()}.",
        "",
        "| backend | build s | solve s | s per sweep (ms) |",
        "|---|---:|---:|---:|",
        *rows,
        "",
        f"Identical tables: build {'yes' if same_build else '**no**'}, solve "
        f"{'yes' if same_solve else '**no**'}. On one machine the Dask backend is not a way "
        f"to go faster: its workers share the two cores with the client, every chunk and "
        f"block is pickled across processes, and each sweep costs a few scheduler tasks per "
        f"block. It is the way to build and solve what one process cannot hold "
        f"([cluster.md](cluster.md)).",
    ])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    text = section(args.repeats)
    print(text)
    if not args.no_write:
        replace_section("cluster", text)


if __name__ == "__main__":
    main()
