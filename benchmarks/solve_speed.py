"""Solve speed: the games, strategy iteration, the compiled sweep, SCOTS's vehicle.

Every figure is the least CPU time of this single-threaded process over repeats (the machine is
shared: CPU time, not wall time). Each compiled path runs beside its baseline in the same
process: the games and sweeps of ``certq/native/solve_kernel.c`` against the numpy path
(``CERTQ_NATIVE=0``), which must return identical solutions; strategy iteration against plain
value iteration; the compiled Bellman sweep against a plain gather-min loop over the same CSR,
compiled here by ``certq.native.load`` from this script's own C source.

* ``mountain_car_gym`` on 300 x 300 cells with the input values -1, 0, 1 (``jacobian``):
  ``solve(abst, gamma, tol=1e-9)`` (the automatic choice: the games, constant cost), the same
  by numpy, plain value iteration to the same tolerance (``solver="vi"``).
* ``van_der_pol`` and ``pendulum`` on ``certq certify``'s defaults (400 x 400 cells, the input
  values -1, 0, 1 of ``default_input_values``, ``jacobian``, gamma = 0.99): ``solve`` (the
  automatic choice: strategy iteration, a non-constant reward), against value iteration.
* One outward-rounded sweep of both tables (``Backup.step`` into reused tables, what value
  iteration runs) on the Van der Pol abstraction: transitions per second (2 per stored
  transition, both tables), against the plain loop's (one gather and one minimum per
  transition); issue 16 asks for a ratio of at least 0.5.
* SCOTS's vehicle (``certq.models.scots_vehicle``: 91,035 cells x 49 input values,
  ``interval``): ``solve(abst, 0.99)``, compiled and numpy, beside SCOTS's synthesis: run in
  this process's turn when ``CERTQ_SCOTS_BUILD`` names its binaries
  (``benchmarks/scots_side.py``), else the figure of a quiet machine recorded in issue 16.

Run from the repository root (replaces the "Solving" section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 CERTQ_SCOTS_BUILD=/tmp/scots-build PYTHONPATH=. \\
        python benchmarks/solve_speed.py
"""

from __future__ import annotations

import argparse
import ctypes
import importlib
import os
import platform
import time
from functools import partial
from typing import Callable
from unittest import mock

import numpy as np
import scots_side
from doc_section import replace_section
from certq.models.scots_vehicle import CELLS as VEHICLE_CELLS
from certq.models.scots_vehicle import INPUT_VALUES as VEHICLE_INPUTS

import certq
from certq import native
from certq.certificate.pipeline import default_cells, default_input_values
from certq.model.catalog import load_model
from certq.solution import Backup
from certq.solvers.value_iteration import solve

CELLS = [300, 300]
VALUES = [[-1.0], [0.0], [1.0]]
GAMMAS = (0.95, 0.99)
VEHICLE_GAMMA = 0.99
TOL = 1e-9
TARGET_SECONDS = 1.0
SCOTS_SOLVE = 0.164  # CPU s of SCOTS's synthesis, recorded on a quiet machine (issue 16)
DISCOUNTED = ("van_der_pol", "pendulum")
DISCOUNTED_GAMMA, DISCOUNTED_TARGET = 0.99, 2.0
TARGET_RATIO = 0.5

# The baseline of the sweep: one gather and one minimum per stored transition, nothing else.
PLAIN_LOOP = """
#define GATHER_MIN(NAME, INDEX)                                                          \\
void NAME(int64_t n_pairs, const INDEX *indptr, const int32_t *indices, const double *v, \\
          double *out) {                                                                 \\
    for (int64_t p = 0; p < n_pairs; p++) {                                              \\
        double m = INFINITY;                                                             \\
        for (int64_t e = indptr[p]; e < indptr[p + 1]; e++) {                            \\
            const double x = v[indices[e]];                                              \\
            m = x < m ? x : m;                                                           \\
        }                                                                                \\
        out[p] = m;                                                                      \\
    }                                                                                    \\
}
GATHER_MIN(gather_min_32, int32_t)
GATHER_MIN(gather_min_64, int64_t)
"""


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
    never = int(np.sum(auto.history["steps_low"] < 0))
    longest = int(auto.history["steps_low"].max())
    met = "met" if t_auto < TARGET_SECONDS else "**not met**"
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
    ]


def discounted_lines(repeats: int) -> tuple[list[str], certq.Abstraction]:
    """Strategy iteration against value iteration on ``certq certify``'s defaults; returns the
    lines and the Van der Pol abstraction (for the sweep's rate)."""
    rows, first = [], None
    for name in DISCOUNTED:
        model = load_model(name)
        abst = certq.abstract(model, default_cells(model.n),
                              input_values=default_input_values(model), enclosure="jacobian")
        first = first or abst
        t_fast, fast = least_cpu(repeats, lambda: solve(abst, DISCOUNTED_GAMMA, tol=TOL))
        t_vi, vi = least_cpu(1, lambda: solve(abst, DISCOUNTED_GAMMA, tol=TOL, solver="vi"))
        gap = max(np.abs(fast.q_low - vi.q_low).max(), np.abs(fast.q_high - vi.q_high).max())
        met = "met" if t_fast <= DISCOUNTED_TARGET else "**not met**"
        rows.append(f"| `{name}` | {abst.n_transitions:,} | {fast.solver} | {t_fast:.2f} | "
                    f"{fast.iterations} | {fast.history['jumps'].size} | "
                    f"{max(fast.residual_low, fast.residual_high):.1e} | {t_vi:.1f} | "
                    f"{vi.iterations} | {gap:.1e} | {met} |")
    shape = " x ".join(map(str, first.grid.shape))
    return [
        f"`certq certify`'s defaults for the two models with a non-constant reward: {shape} "
        f"cells x {first.n_inputs} input values (`jacobian`), gamma = {DISCOUNTED_GAMMA}, "
        f"tol = {TOL:g}; `solve(abst, gamma)` (the automatic choice) in the minimum of "
        f"{repeats} runs, value iteration (`solver=\"vi\"`) once. Target: the solve in at "
        f"most {DISCOUNTED_TARGET:g} s CPU.",
        "",
        "| model | transitions | auto solver | auto CPU s | its sweeps | jumps | its residual "
        "| vi CPU s | vi sweeps | max \\|auto - vi\\| | target |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---|",
        *rows,
        "",
        "Both stop by the same rule (a change within tol in one outward-rounded sweep), so "
        "they agree to within 2 tol / (1 - gamma) = "
        f"{2 * TOL / (1 - DISCOUNTED_GAMMA):.0e}; \"jumps\" counts the sweeps whose tables "
        "came from an evaluated strategy (docs/theory.md, section 13).",
    ], first


def sweep_lines(abst: certq.Abstraction, repeats: int) -> list[str]:
    """The compiled sweep's rate against the plain gather-min loop, in the same process."""
    lib = native.load(PLAIN_LOOP, "plain_gather_min")
    backup = Backup(abst, DISCOUNTED_GAMMA)
    q = backup.initial(0.0)
    v = backup.values(*q)
    out = (np.empty_like(q[0]), np.empty_like(q[1]))
    t_sweep, _ = least_cpu(repeats, lambda: backup.step(*v, out=out))
    with native.disabled():
        t_numpy, _ = least_cpu(max(repeats // 5, 1), lambda: backup.step(*v, out=out))
    wide = abst.indptr.dtype == np.int64
    plain = lib.gather_min_64 if wide else lib.gather_min_32
    indptr = np.ascontiguousarray(abst.indptr, np.int64 if wide else np.int32)
    least = np.empty(abst.n_pairs)
    t_plain, _ = least_cpu(repeats, lambda: plain(
        ctypes.c_int64(abst.n_pairs), indptr.ctypes, abst.indices.ctypes, v[0].ctypes,
        least.ctypes))
    rate, rate_numpy = 2 * abst.n_transitions / t_sweep, 2 * abst.n_transitions / t_numpy
    rate_plain = abst.n_transitions / t_plain
    ratio = rate / rate_plain
    met = "met" if ratio >= TARGET_RATIO else "**not met**"
    return [
        f"One outward-rounded Bellman sweep of both tables on the Van der Pol abstraction "
        f"above ({abst.n_pairs:,} pairs, {abst.n_transitions:,} transitions; `Backup.step` "
        f"into reused tables, as value iteration runs it), minimum of {repeats} runs:",
        "",
        "| sweep | ms | transitions/s |",
        "|---|---:|---:|",
        f"| compiled (`solve_kernel.c`), both tables | {t_sweep * 1e3:.2f} | {rate:.3g} |",
        f"| numpy (`CERTQ_NATIVE=0`), both tables | {t_numpy * 1e3:.1f} | {rate_numpy:.3g} |",
        f"| plain gather-min loop, one table (this script's C) | {t_plain * 1e3:.2f} | "
        f"{rate_plain:.3g} |",
        "",
        f"Each table's transition counts once (two per stored transition). The compiled "
        f"sweep runs at {ratio:.2f} of the plain loop's rate; target at least {TARGET_RATIO}, "
        f"{met}. What it does beyond the loop, per pair: both tables' extremes, the outward "
        f"rounding of g + gamma w (four roundings), the terminal values, the writes.",
    ]


def vehicle_lines(repeats: int, numpy_repeats: int) -> list[str]:
    model = load_model("scots_vehicle")
    c0 = time.process_time()
    abst = certq.abstract(model, cells=VEHICLE_CELLS, input_values=VEHICLE_INPUTS,
                          enclosure="interval")
    t_build = time.process_time() - c0
    t_fast, t_numpy, sol = game_both_ways(abst, VEHICLE_GAMMA, repeats, numpy_repeats)
    winning = int(np.sum(sol.history["steps_low"] >= 0))
    scots, label = SCOTS_SOLVE, "recorded on a quiet machine"
    if scots_side.binary("vehicle") is not None:  # CERTQ_SCOTS_BUILD: SCOTS in this run
        scots, label = scots_side.least(scots_side.binary("vehicle"), 3)["solve"], \
            "measured in this run, least of 3"
    met = "met" if t_fast <= scots else "**not met**"  # issue 16: at most SCOTS's solve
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
        f"| SCOTS v0.2, its synthesis ({label}) | {scots:.3f} |",
        "",
        f"Both paths return identical solutions (tables, residuals, steps). Target: at most "
        f"SCOTS's {scots:.3f} s CPU for the solve, {met}; {t_numpy / t_fast:.1f} times faster "
        f"than the numpy path, {t_fast / scots:.1f} times SCOTS's time. The build of "
        f"this abstraction took {t_build:.2f} s CPU in the same process (one build, not a "
        f"minimum: `benchmarks/abstraction_speed.py` and docs/scaling.md time builds).",
    ]


def section(repeats: int, vi_repeats: int, vehicle_repeats: int, numpy_repeats: int) -> str:
    if importlib.import_module("certq.solvers.games").kernel() is None:
        raise SystemExit("no C compiler (or CERTQ_NATIVE=0): the compiled kernels are missing")
    discounted, vdp = discounted_lines(repeats)
    return "\n".join([
        "## Solving",
        "",
        "Command (one thread):",
        "",
        "```bash",
        "OMP_NUM_THREADS=1 CERTQ_SCOTS_BUILD=/tmp/scots-build PYTHONPATH=. \\",
        "    python benchmarks/solve_speed.py",
        "```",
        "",
        f"CPU seconds of this single-threaded process (the machine is shared), the minimum of "
        f"repeats. Python {platform.python_version()}, numpy {np.__version__}, "
        f"{platform.machine()}.",
        "",
        *gym_lines(repeats, vi_repeats),
        "",
        *discounted,
        "",
        *sweep_lines(vdp, 10 * repeats),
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
