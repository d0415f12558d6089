"""Solve speed on the gym mountain car: the games, plain value iteration, one Bellman sweep.

The abstraction is ``mountain_car_gym`` on 300 x 300 cells with the input values -1, 0, 1
(``jacobian``). Timed, each the minimum of repeats on one core:

* ``solve(abst, gamma, tol=1e-9)``: the automatic choice (the games: constant cost);
* ``solve(abst, gamma, method="vi", tol=1e-9)``: plain value iteration to the same tolerance;
* one ``Backup.sweep`` of both tables: transitions per second counts each table's stored
  transitions (pseudo-successors included), so one sweep is 2 x ``n_transitions``.

Run from the repository root (replaces the "Solving" section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/solve_speed.py
"""

from __future__ import annotations

import argparse
import platform
import re
import time
from pathlib import Path

import numpy as np

import certq
from certq.catalog import load_model
from certq.solve import solve

CELLS = [300, 300]
VALUES = [[-1.0], [0.0], [1.0]]
GAMMAS = (0.95, 0.99)
TOL = 1e-9
TARGET_SECONDS, TARGET_RATE = 1.0, 5e7
DOC = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"
BEGIN, END = "<!-- solve_speed: begin -->", "<!-- solve_speed: end -->"


def best_of(repeats: int, run) -> tuple[float, object]:
    """Least wall time of ``repeats`` calls, and the last result."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = run()
        times.append(time.perf_counter() - t0)
    return min(times), out


def section(repeats: int, vi_repeats: int) -> str:
    abst = certq.abstract(load_model("mountain_car_gym"), cells=CELLS, input_values=VALUES)
    rows = []
    for gamma in GAMMAS:
        t_auto, auto = best_of(repeats, lambda: solve(abst, gamma, tol=TOL))
        t_vi, vi = best_of(vi_repeats, lambda: solve(abst, gamma, method="vi", tol=TOL))
        gap = max(np.abs(auto.q_low - vi.q_low).max(), np.abs(auto.q_high - vi.q_high).max())
        rows.append(f"| {gamma} | {auto.solver} | {t_auto:.3f} | "
                    f"{max(auto.residual_low, auto.residual_high):.1e} | {t_vi:.2f} | "
                    f"{vi.iterations} | {max(vi.residual_low, vi.residual_high):.1e} | "
                    f"{gap:.1e} |")
    q_low, q_high = auto.q_low, auto.q_high
    t_sweep, _ = best_of(5 * repeats, lambda: auto.backup.sweep(q_low, q_high))
    never = int(np.sum(auto.history["steps_low"] < 0))
    longest = int(auto.history["steps_low"].max())
    rate = 2 * abst.n_transitions / t_sweep
    met = "met" if t_auto < TARGET_SECONDS else "**not met**"
    rate_met = "met" if rate >= TARGET_RATE else "**not met**"
    return "\n".join([
        BEGIN,
        "## Solving",
        "",
        "Command (one thread):",
        "",
        "```bash",
        "OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/solve_speed.py",
        "```",
        "",
        f"`mountain_car_gym`, {CELLS[0]} x {CELLS[1]} cells x 3 input values (`jacobian`, "
        f"{abst.n_pairs:,} pairs, {abst.n_transitions:,} transitions), tol = {TOL:g}; "
        f"minimum of {repeats} runs (plain value iteration: {vi_repeats}). Python "
        f"{platform.python_version()}, numpy {np.__version__}, {platform.machine()}.",
        "",
        "| gamma | auto solver | auto s | its residual | plain vi s | vi sweeps | vi residual "
        "| max \\|auto - vi\\| |",
        "|---:|---|---:|---:|---:|---:|---:|---:|",
        *rows,
        "",
        f"Target: solve to {TOL:g} in under {TARGET_SECONDS:g} s, {met} ({t_auto:.3f} s at "
        f"gamma = {GAMMAS[-1]}, solver \"{auto.solver}\"). The game is one pass per table "
        f"whatever gamma. Plain value iteration settles a cell after its time to the goal, "
        f"and the pairs that never reach it converge geometrically, in about "
        f"log(tol (1 - gamma) / |V|) / log(gamma) sweeps; here {never} cells never reach it "
        f"in the worst case and the longest worst-case time is {longest} steps. The two "
        f"results agree to within tol / (1 - gamma).",
        "",
        f"One outward-rounded Bellman sweep of both tables (minimum of {5 * repeats}): "
        f"{t_sweep * 1e3:.1f} ms, {rate:.3g} transitions/s (2 x {abst.n_transitions:,} per "
        f"sweep); target {TARGET_RATE:.0e}, {rate_met}.",
        END,
    ])


def write(text: str) -> None:
    """Replace this script's section of docs/benchmarks.md (append it if absent)."""
    doc = DOC.read_text() if DOC.exists() else "# Benchmarks\n"
    pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    doc = pattern.sub(lambda _: text, doc) if pattern.search(doc) else \
        doc.rstrip("\n") + "\n\n" + text + "\n"
    DOC.write_text(doc)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--vi-repeats", type=int, default=1)
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    text = section(args.repeats, args.vi_repeats)
    print(text)
    if not args.no_write:
        write(text)


if __name__ == "__main__":
    main()
