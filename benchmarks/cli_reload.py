"""``certq simulate`` and ``certq export`` on a 600 x 600 certificate folder: reading the saved
abstraction against rebuilding it from run.json (what they did before abstraction.npz).

For the gymnasium mountain car and the pendulum (whose 600 x 600 build is the slow one) this
writes a folder as ``certq certify`` does (run.json, abstraction.npz, tables.npz; the solve is
cut at a few sweeps, which the residual shift keeps sound and which the reading time does not
depend on), then runs each command in fresh processes: with the folder as written, and with
abstraction.npz removed, so that the command rebuilds the abstraction, the baseline. Figures
are the CPU seconds of the child process (user plus system, ``resource.getrusage``), the least
of ``--repeats`` runs, and its wall time. ``export --format c`` runs with an empty PATH, so no
C compiler is found: what is timed is certq's part, not the compiler's (the compile check of a
600 x 600 table takes a C compiler about 4 s whatever certq does).

Run from the repository root (replaces its section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/cli_reload.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

from doc_section import replace_section  # noqa: E402

import certq  # noqa: E402
from certq.certificate import default_input_values  # noqa: E402
from certq.ui.folder import ABSTRACTION_FILE, RUN_FILE, save_abstraction  # noqa: E402

CELLS = (600, 600)
MODELS = {"mountain_car_gym": [-0.5, 0.0], "pendulum": [2.0, 0.0]}
COMMANDS = {"simulate": ["simulate", "{dir}", "--x0", "{x0}", "--quiet"],
            "export casadi": ["export", "{dir}", "--quiet"],
            "export c (no compiler)": ["export", "{dir}", "--format", "c", "--quiet"]}


def write_folder(name: str, folder: Path) -> int:
    """A certificate folder of ``name`` on CELLS, as certq certify writes the files simulate
    and export read; returns the abstraction's transitions."""
    model = certq.load_model(name)
    values = default_input_values(model)
    abst = certq.abstract(model, cells=CELLS, input_values=values)
    with warnings.catch_warnings():  # stopped early on purpose: sound through the shift
        warnings.simplefilter("ignore", RuntimeWarning)
        certq.solve(abst, 0.99, max_iterations=5, solver="vi").save(folder / "tables.npz")
    save_abstraction(abst, folder / ABSTRACTION_FILE)
    run = {"model": name, "options": {}, "cells": list(CELLS), "eta": None, "inputs": None,
           "mu": None, "input_values": values.tolist(), "gamma": 0.99, "method": "jacobian",
           "solver": "vi", "horizon": None, "solver_asked": "vi"}
    (folder / RUN_FILE).write_text(json.dumps(run))
    return abst.n_transitions


def run_once(argv: list[str], env: dict) -> tuple[float, float]:
    """(CPU s, wall s) of one fresh ``python -m certq`` process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "certq", *argv], check=True, env=env,
                   capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime, wall)


def least(argv: list[str], env: dict, repeats: int) -> tuple[float, float]:
    runs = [run_once(argv, env) for _ in range(repeats)]
    return min(r[0] for r in runs), min(r[1] for r in runs)


def measure(name: str, root: Path, repeats: int) -> list[dict]:
    saved, rebuilt = root / f"{name}_saved", root / f"{name}_rebuilt"
    saved.mkdir()
    transitions = write_folder(name, saved)
    shutil.copytree(saved, rebuilt)
    (rebuilt / ABSTRACTION_FILE).unlink()
    x0 = MODELS[name]
    rows = []
    for label, template in COMMANDS.items():
        env = dict(os.environ, PYTHONPATH=os.getcwd())
        if "no compiler" in label:
            env["PATH"] = ""
        figures = {}
        for kind, folder in (("saved", saved), ("rebuilt", rebuilt)):
            argv = [a.format(dir=folder) for a in template if a != "{x0}"]
            if "--x0" in argv:
                i = argv.index("--x0") + 1
                argv[i:i] = [str(v) for v in x0]
            figures[kind] = least(argv, env, repeats)
        rows.append({"model": name, "command": label, "transitions": transitions,
                     "saved": figures["saved"], "rebuilt": figures["rebuilt"]})
        print(f"{name} {label}: saved {figures['saved'][0]:.2f} s CPU "
              f"({figures['saved'][1]:.2f} s wall), rebuilt {figures['rebuilt'][0]:.2f} s CPU "
              f"({figures['rebuilt'][1]:.2f} s wall)", flush=True)
    return rows


def section(rows: list[dict], repeats: int) -> str:
    lines = ["## Reading a certificate folder back: simulate and export", "",
             "Command:", "", "```bash",
             "OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/cli_reload.py", "```", "",
             f"A {CELLS[0]} x {CELLS[1]} folder of each model, each command in fresh processes "
             f"(imports included), the least of {repeats} runs: CPU seconds of the process "
             f"(wall in parentheses), reading the saved `abstraction.npz` against rebuilding "
             f"the abstraction from `run.json` (the folder without it, as an older certq "
             f"wrote). `export c` runs without a C compiler on the PATH: certq's part only.", "",
             "| model | transitions | command | saved: CPU s (wall) | rebuilt: CPU s (wall) "
             "| rebuilt / saved (CPU) |", "|---|---:|---|---:|---:|---:|"]
    for r in rows:
        (sc, sw), (rc, rw) = r["saved"], r["rebuilt"]
        lines.append(f"| {r['model']} | {r['transitions']:,} | {r['command']} | {sc:.2f} "
                     f"({sw:.2f}) | {rc:.2f} ({rw:.2f}) | {rc / sc:.1f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [row for name in MODELS for row in measure(name, Path(tmp), args.repeats)]
    body = section(rows, args.repeats)
    print(body)
    if not args.no_write:
        replace_section("cli_reload", body)


if __name__ == "__main__":
    main()
