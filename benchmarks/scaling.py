"""Build and solve time and peak memory against the number of (cell, input) pairs, 1e5 to 1e7.

Three models: the gymnasium mountain car (2-D, 3 input values), SCOTS's vehicle (3-D, 49 input
values) and the bundled cart-pole (4-D, 3 input values, ``load_model("cart_pole")``). Each size
runs in ``--runs`` fresh subprocesses: times are the least of them (the machine is shared), peaks the largest. In its
own process a build's peak resident size (VmHWM) is its own: it is read before the solve
starts, and its increase over the peak just before ``abstract`` is compared with the stored
relation (indptr + indices + the two reward tables). The table also gives the system part of
the solve's CPU time (first touches of fresh memory) and the cells the worst-case game wins.
Checks: time per pair within 1.5x from one decade to the next (linear scaling) and peak build
memory at most 1.5x the stored result at the largest size. Writes docs/img/scaling.png and its
section of docs/scaling.md.

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/scaling.py [--pairs 1e5 1e6 1e7]

About 8 minutes on a 2-core machine with the default 5 runs.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np
from doc_section import replace_section

import certq

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "scaling.md"
PNG = ROOT / "docs" / "img" / "scaling.png"
GAMMA = 0.99
THREE = np.array([[-1.0], [0.0], [1.0]])


def setup(name: str) -> tuple[certq.Model, np.ndarray, tuple[float, ...]]:
    """Model, input values and the relative cells per dimension of each benchmark model."""
    if name == "cart_pole":
        return certq.load_model("cart_pole"), THREE, (1.0, 1.0, 1.0, 1.0)
    if name == "scots_vehicle":
        from certq.models.scots_vehicle import CELLS, INPUT_VALUES
        return certq.load_model(name), INPUT_VALUES, tuple(float(c) for c in CELLS)
    return certq.load_model(name), THREE, (1.0, 1.0)


def cells_for(shape: tuple[float, ...], cells: float) -> tuple[int, ...]:
    """Cells per dimension in the ratio ``shape``, about ``cells`` in all."""
    scale = (cells / np.prod(shape)) ** (1.0 / len(shape))
    return tuple(max(2, round(s * scale)) for s in shape)


def peak_rss() -> int:
    """Peak resident bytes of this process's own address space (VmHWM): unlike ru_maxrss it
    is not inherited from the parent across exec."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def worker(name: str, pairs: float) -> dict:
    """Build and solve one size in this process; timings, peaks and sizes."""
    model, values, shape = setup(name)
    cells = cells_for(shape, pairs / len(values))
    base = peak_rss()
    t0 = time.process_time()
    abst = certq.abstract(model, cells=cells, input_values=values, memory_limit=6 * 2**30)
    build_cpu = time.process_time() - t0
    build_peak = peak_rss()
    t0, sys0 = time.process_time(), resource.getrusage(resource.RUSAGE_SELF).ru_stime
    sol = certq.solve(abst, GAMMA)
    solve_cpu = time.process_time() - t0
    solve_sys = resource.getrusage(resource.RUSAGE_SELF).ru_stime - sys0
    peak = peak_rss()
    stored = abst.nbytes + abst.g_low.nbytes + abst.g_high.nbytes
    return {"model": name, "cells": list(cells), "pairs": abst.n_pairs,
            "transitions": abst.n_transitions, "build_s": build_cpu, "solve_s": solve_cpu,
            "solve_sys_s": solve_sys,
            "build_peak_over_base": build_peak - base, "peak": peak, "stored": stored,
            "won": int(np.count_nonzero(sol.history["steps_low"] >= 0))}


def measure(name: str, pairs: float, runs: int) -> dict | None:
    """Run ``worker`` in ``runs`` subprocesses: the least times, the largest peaks; None (with
    a note) when the build is refused."""
    rows = []
    for _ in range(runs):
        run = subprocess.run([sys.executable, __file__, "--worker", name, str(pairs)],
                             capture_output=True, text=True, check=False)
        if run.returncode != 0:
            print(f"  {name} at {pairs:.0e} pairs skipped: "
                  f"{run.stderr.strip().splitlines()[-1]}")
            return None
        rows.append(json.loads(run.stdout.strip().splitlines()[-1]))
    best = min(rows, key=lambda r: r["solve_s"])  # with that solve's system time
    best["build_s"] = min(r["build_s"] for r in rows)
    for key in ("build_peak_over_base", "peak"):
        best[key] = max(r[key] for r in rows)
    return best


def checks(rows: list[dict]) -> list[str]:
    """Linearity per decade and the memory ratio at the largest size, per model."""
    out = []
    for name in dict.fromkeys(r["model"] for r in rows):
        mine = sorted((r for r in rows if r["model"] == name), key=lambda r: r["pairs"])
        for a, b in itertools.pairwise(mine):
            for key in ("build_s", "solve_s"):
                ratio = (b[key] / b["pairs"]) / (a[key] / a["pairs"])
                decades = np.log10(b["pairs"] / a["pairs"])
                ok = ratio ** (1 / decades) <= 1.5
                out.append(f"{name} {key[:-2]}: time per pair x{ratio:.2f} from {a['pairs']:,} "
                           f"to {b['pairs']:,} pairs ({'within' if ok else 'over'} 1.5x "
                           f"per decade)")
        top = mine[-1]
        ratio = top["build_peak_over_base"] / top["stored"]
        out.append(f"{name} memory: build peak {ratio:.2f}x the stored result at "
                   f"{top['pairs']:,} pairs ({'within' if ratio <= 1.5 else 'over'} 1.5x)")
    return out


def plot(rows: list[dict]) -> None:
    """Log-log time and memory per model against pairs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(10, 4))
    for name in dict.fromkeys(r["model"] for r in rows):
        mine = sorted((r for r in rows if r["model"] == name), key=lambda r: r["pairs"])
        p = [r["pairs"] for r in mine]
        ax_t.loglog(p, [r["build_s"] for r in mine], "o-", label=f"{name} build")
        ax_t.loglog(p, [r["solve_s"] for r in mine], "s--", label=f"{name} solve")
        ax_m.loglog(p, [r["build_peak_over_base"] / 2**20 for r in mine], "o-",
                    label=f"{name} build peak")
        ax_m.loglog(p, [r["stored"] / 2**20 for r in mine], "x:", label=f"{name} stored")
    ax_t.set(xlabel="(cell, input) pairs", ylabel="CPU seconds", title="time")
    ax_m.set(xlabel="(cell, input) pairs", ylabel="MiB", title="memory")
    for ax in (ax_t, ax_m):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    PNG.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(PNG, dpi=110)


def section(rows: list[dict], notes: list[str], command: str) -> str:
    """The benchmark's section of docs/scaling.md."""
    lines = ["## Measured scaling", "", "Command:", "", "```bash", command, "```", "",
             ("| model | cells | pairs | transitions | build CPU s | us/pair | solve CPU s | "
              "of it system s | cells won | build peak MiB | stored MiB | peak/stored | process peak MiB |"),
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['model']} | {' x '.join(map(str, r['cells']))} | {r['pairs']:,} | "
                     f"{r['transitions']:,} | {r['build_s']:.2f} | "
                     f"{1e6 * r['build_s'] / r['pairs']:.2f} | {r['solve_s']:.2f} | "
                     f"{r['solve_sys_s']:.2f} | {r['won']:,} | "
                     f"{r['build_peak_over_base'] / 2**20:.0f} | {r['stored'] / 2**20:.0f} | "
                     f"{r['build_peak_over_base'] / r['stored']:.2f} | {r['peak'] / 2**20:.0f} |")
    lines += ["", "![scaling](img/scaling.png)", "", "Checks:", ""]
    lines += [f"* {n}" for n in notes]
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=float, nargs="+", default=[1e5, 1e6, 1e7])
    p.add_argument("--models", nargs="+",
                   default=["mountain_car_gym", "scots_vehicle", "cart_pole"])
    p.add_argument("--runs", type=int, default=5, help="fresh processes per size")
    p.add_argument("--worker", nargs=2, metavar=("MODEL", "PAIRS"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker[0], float(args.worker[1]))))
        return
    rows = []
    for name in args.models:
        for pairs in args.pairs:
            r = measure(name, pairs, args.runs)
            if r is not None:
                rows.append(r)
                print(f"  {name}: {r['pairs']:,} pairs, build {r['build_s']:.2f} s, "
                      f"solve {r['solve_s']:.2f} s, peak/stored "
                      f"{r['build_peak_over_base'] / r['stored']:.2f}", flush=True)
    notes = checks(rows)
    print("\n".join(notes))
    plot(rows)
    command = "OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/scaling.py " + \
        " ".join(sys.argv[1:])
    replace_section("scaling", section(rows, notes, command.strip()), DOC)


if __name__ == "__main__":
    main()
