"""Solve speed: the gym mountain car, and the games on SCOTS's vehicle.

Every figure is the least CPU time of this single-threaded process over repeats (the machine is
shared: CPU time, not wall time). The games run with the compiled kernels of
``certq/native/solve_kernel.c`` and, as the baseline in the same process, with the numpy path
(``CERTQ_NATIVE=0``); the two must return identical solutions.

* ``mountain_car_gym`` on 300 x 300 cells with the input values -1, 0, 1 (``jacobian``):
  ``solve(abst, gamma, tol=1e-9)`` (the automatic choice: the games, constant cost), the same
  by numpy, plain value iteration to the same tolerance (``solver="vi"``), and one
  ``Backup.sweep`` of both tables: transitions per second counts each table's stored
  transitions (pseudo-successors included), so one sweep is 2 x ``n_transitions``.
* SCOTS's vehicle (``certq.models.scots_vehicle``: 91,035 cells x 49 input values,
  ``interval``): ``solve(abst, 0.99)``, compiled and numpy; issue 7 asks for building plus
  solving in at most 3 s.

Run from the repository root (replaces the "Solving" section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/solve_speed.py
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import time
from functools import partial
from typing import Callable
from unittest import mock

import numpy as np
from doc_section import replace_section
from certq.models.scots_vehicle import CELLS as VEHICLE_CELLS
from certq.models.scots_vehicle import INPUT_VALUES as VEHICLE_INPUTS

import certq
from certq.model.catalog import load_model
from certq.solvers.value_iteration import solve

CELLS = [300, 300]
VALUES = [[-1.0], [0.0], [1.0]]
GAMMAS = (0.95, 0.99)
VEHICLE_GAMMA = 0.99
TOL = 1e-9
TARGET_SECONDS, TARGET_RATE = 1.0, 5e7
VEHICLE_TARGET, SCOTS_SOLVE = 0.7, 0.15  # CPU s of the solve; SCOTS's, recorded


def least_cpu(repeats: int, run: Callable[[], object]) -> tuple[float, object]:
    """Least CPU seconds of ``repeats`` calls, and the last result."""
    times = []
    for _ in range(repeats):
        c0 = time.process_time()
        out = run()
        times.append(time.process_time() - c0)
    return min(times), out


def identical(a: certq.Solution, b: certq.Solution) -> bool:
    """The same tables, residuals, iterations and history, bit for bit."""
    return (np.array_equal(a.q_low, b.q_low) and np.array_equal(a.q_high, b.q_high)
            and (a.solver, a.iterations, a.residual_low, a.residual_high)
            == (b.solver, b.iterations, b.residual_low, b.residual_high)
            and a.history.keys() == b.history.keys()
            and all(np.array_equal(v, b.history[k]) for k, v in a.history.items()))


def game_both_ways(abst: certq.Abstraction, gamma: float, repeats: int,
                   numpy_repeats: int) -> tuple[float, float, certq.Solution]:
    """Least CPU s of the compiled and of the numpy solve, and the solution; they must agree."""
    t_fast, fast = least_cpu(repeats, lambda: solve(abst, gamma, tol=TOL))
    with mock.patch.dict(os.environ, CERTQ_NATIVE="0"):  # the numpy path
        t_numpy, slow = least_cpu(numpy_repeats, lambda: solve(abst, gamma, tol=TOL))
    if not identical(fast, slow):
        raise SystemExit(f"{abst!r}: the compiled and numpy solvers disagree")
    return t_fast, t_numpy, fast


def gym_lines(repeats: int, vi_repeats: int) -> list[str]:
    abst = certq.abstract(load_model("mountain_car_gym"), cells=CELLS, input_values=VALUES)
    rows = []
    for gamma in GAMMAS:
        t_auto, t_numpy, auto = game_both_ways(abst, gamma, repeats, repeats)
        t_vi, vi = least_cpu(vi_repeats, partial(solve, abst, gamma, solver="vi", tol=TOL))
        gap = max(np.abs(auto.q_low - vi.q_low).max(), np.abs(auto.q_high - vi.q_high).max())
        rows.append(f"| {gamma} | {auto.solver} | {t_auto:.3f} | {t_numpy:.3f} | "
                    f"{max(auto.residual_low, auto.residual_high):.1e} | {t_vi:.2f} | "
                    f"{vi.iterations} | {max(vi.residual_low, vi.residual_high):.1e} | "
                    f"{gap:.1e} |")
    q_low, q_high = auto.q_low, auto.q_high
    t_sweep, _ = least_cpu(5 * repeats, lambda: auto.backup.sweep(q_low, q_high))
    never = int(np.sum(auto.history["steps_low"] < 0))
    longest = int(auto.history["steps_low"].max())
    rate = 2 * abst.n_transitions / t_sweep
    met = "met" if t_auto < TARGET_SECONDS else "**not met**"
    rate_met = "met" if rate >= TARGET_RATE else "**not met**"
    return [
        f"`mountain_car_gym`, {CELLS[0]} x {CELLS[1]} cells x 3 input values (`jacobian`, "
        f"{abst.n_pairs:,} pairs, {abst.n_transitions:,} transitions), tol = {TOL:g}; "
        f"minimum of {repeats} runs (plain value iteration: {vi_repeats}).",
        "",
        "| gamma | auto solver | auto CPU s | same by numpy, CPU s | its residual | plain vi "
        "CPU s | vi sweeps | vi residual | max \\|auto - vi\\| |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|",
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
        f"One outward-rounded Bellman sweep of both tables by numpy (`Backup.sweep`, minimum "
        f"of {5 * repeats}): {t_sweep * 1e3:.1f} ms, {rate:.3g} transitions/s "
        f"(2 x {abst.n_transitions:,} per sweep); target {TARGET_RATE:.0e}, {rate_met}.",
    ]


def vehicle_lines(repeats: int, numpy_repeats: int) -> list[str]:
    model = load_model("scots_vehicle")
    c0 = time.process_time()
    abst = certq.abstract(model, cells=VEHICLE_CELLS, input_values=VEHICLE_INPUTS,
                          enclosure="interval")
    t_build = time.process_time() - c0
    t_fast, t_numpy, sol = game_both_ways(abst, VEHICLE_GAMMA, repeats, numpy_repeats)
    winning = int(np.sum(sol.history["steps_low"] >= 0))
    met = "met" if t_fast <= VEHICLE_TARGET else "**not met**"
    return [
        f"SCOTS's vehicle (`scots_vehicle`, {abst.n_cells:,} cells x {abst.n_inputs} input "
        f"values, `interval`, {abst.n_transitions:,} stored transitions), "
        f"`solve(abst, {VEHICLE_GAMMA})`: the games (solver \"{sol.solver}\", longest "
        f"time to the goal {sol.iterations} steps, {winning:,} cells won in the worst case). "
        f"Minimum of {repeats} runs compiled and {numpy_repeats} by numpy.",
        "",
        "| path | solve CPU s |",
        "|---|---:|",
        f"| compiled (`certq/native/solve_kernel.c`) | {t_fast:.3f} |",
        f"| numpy (`CERTQ_NATIVE=0`), the baseline | {t_numpy:.2f} |",
        f"| SCOTS v0.2 (recorded) | {SCOTS_SOLVE:.2f} |",
        "",
        f"Both paths return identical solutions (tables, residuals, steps). Target: at most "
        f"{VEHICLE_TARGET:g} s CPU for the solve, {met}; {t_numpy / t_fast:.1f} times faster "
        f"than the numpy path, {t_fast / SCOTS_SOLVE:.1f} times SCOTS's time. The build of "
        f"this abstraction took {t_build:.2f} s CPU in the same process (one build, not a "
        f"minimum: `benchmarks/abstraction_speed.py` and docs/scaling.md time builds).",
    ]


def section(repeats: int, vi_repeats: int, vehicle_repeats: int, numpy_repeats: int) -> str:
    if importlib.import_module("certq.solvers.games").kernel() is None:
        raise SystemExit("no C compiler (or CERTQ_NATIVE=0): the compiled kernels are missing")
    return "\n".join([
        "## Solving",
        "",
        "Command (one thread):",
        "",
        "```bash",
        "OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/solve_speed.py",
        "```",
        "",
        f"CPU seconds of this single-threaded process (the machine is shared), the minimum of "
        f"repeats. Python {platform.python_version()}, numpy {np.__version__}, "
        f"{platform.machine()}.",
        "",
        *gym_lines(repeats, vi_repeats),
        "",
        *vehicle_lines(vehicle_repeats, numpy_repeats),
    ])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--vi-repeats", type=int, default=1)
    parser.add_argument("--vehicle-repeats", type=int, default=7)
    parser.add_argument("--numpy-repeats", type=int, default=2,
                        help="vehicle solves by the numpy path (about 5 s each)")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    text = section(args.repeats, args.vi_repeats, args.vehicle_repeats, args.numpy_repeats)
    print(text)
    if not args.no_write:
        replace_section("solve_speed", text)


if __name__ == "__main__":
    main()
