"""SCOTS's vehicle end to end: build plus solve on one core, against SCOTS's 2.21 s + 0.15 s.

``certq.models.scots_vehicle`` on SCOTS's grid (91,035 cells x 49 input values), reach-avoid
with reward -1, ``solve(abst, 0.99)`` (the worst-case game). For the ``jacobian`` (default) and
``interval`` methods: CPU seconds of this single-threaded process for build and solve, the
least of ``--repeats`` runs (the machine is shared, so CPU time and the minimum), and the
figures issue 7 checks: SCOTS-kept transitions (at most SCOTS's 35,772,302) and the winning
domain under the certified ``"low"`` controller (at least SCOTS's 48,018 cells). Then the same
build and solve in fresh processes (imports, kernel loading and first-touch page faults
included; the compiled kernels come from the cache), wall and CPU.

Run from the repository root (replaces its section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/scots_vehicle.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from doc_section import replace_section  # noqa: E402
from certq.models.scots_vehicle import CELLS, INPUT_VALUES, kept_transitions  # noqa: E402

import certq  # noqa: E402
from certq.certificate.reach import reach_steps  # noqa: E402

GAMMA = 0.99
TARGET_S = 3.0
SCOTS = {"build": 2.21, "solve": 0.15, "kept": 35_772_302, "winning": 48_018}
FRESH = """
import json, time, certq
from certq.models.scots_vehicle import CELLS, INPUT_VALUES
t0, c0 = time.perf_counter(), time.process_time()
model = certq.load_model("scots_vehicle")
abst = certq.abstract(model, cells=CELLS, input_values=INPUT_VALUES, enclosure={method!r})
t1, c1 = time.perf_counter(), time.process_time()
certq.solve(abst, {gamma})
t2, c2 = time.perf_counter(), time.process_time()
print(json.dumps([t1 - t0, c1 - c0, t2 - t1, c2 - c1]))
"""


def cpu(run):
    c0 = time.process_time()
    out = run()
    return time.process_time() - c0, out


def in_process(model: certq.Model, method: str, repeats: int) -> dict:
    """Least CPU seconds of build and of solve over repeats, and the issue's checks."""
    builds, solves = [], []
    for _ in range(repeats):
        b, abst = cpu(lambda: certq.abstract(model, cells=CELLS, input_values=INPUT_VALUES,
                                             enclosure=method))
        s, sol = cpu(lambda: certq.solve(abst, GAMMA))
        builds.append(b)
        solves.append(s)
    steps = reach_steps(abst, sol.controller("low").policy)
    return {"method": method, "build": min(builds), "solve": min(solves),
            "total": min(b + s for b, s in zip(builds, solves)),
            "transitions": abst.n_transitions, "kept": kept_transitions(abst),
            "winning": int(np.isfinite(steps).sum()), "solver": sol.solver}


def fresh(method: str, runs: int) -> list[list[float]]:
    """[build wall, build CPU, solve wall, solve CPU] of each fresh process."""
    out = []
    for _ in range(runs):
        done = subprocess.run([sys.executable, "-c", FRESH.format(method=method, gamma=GAMMA)],
                              check=True, capture_output=True, text=True,
                              env=dict(os.environ, OMP_NUM_THREADS="1"))
        out.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return out


def section(rows: list[dict], fresh_runs: list[list[float]], repeats: int) -> str:
    table = ["| method | build CPU s | solve CPU s | build + solve CPU s | stored transitions "
             "| SCOTS-kept transitions | winning cells |", "|---|---:|---:|---:|---:|---:|---:|"]
    table += [f"| {r['method']} | {r['build']:.2f} | {r['solve']:.2f} | {r['total']:.2f} | "
              f"{r['transitions']:,} | {r['kept']:,} | {r['winning']:,} |" for r in rows]
    table.append(f"| SCOTS v0.2 (recorded) | {SCOTS['build']:.2f} | {SCOTS['solve']:.2f} | "
                 f"{SCOTS['build'] + SCOTS['solve']:.2f} | | {SCOTS['kept']:,} | "
                 f"{SCOTS['winning']:,} |")
    walls = [f[0] + f[2] for f in fresh_runs]
    cpus = [f[1] + f[3] for f in fresh_runs]
    best = rows[0]
    ok = (best["total"] <= TARGET_S and best["kept"] <= SCOTS["kept"]
          and best["winning"] >= SCOTS["winning"])
    return f"""## SCOTS's vehicle: build plus solve

Command:

```bash
OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/scots_vehicle.py
```

91,035 cells x 49 input values, `solve(abst, {GAMMA})` (solver "{best['solver']}"). CPU seconds
of this single-threaded process, the least of {repeats} runs for build and for solve; "build +
solve" is the least sum of one run's two. Python {platform.python_version()}, numpy
{np.__version__}, {platform.machine()}.

{chr(10).join(table)}

Issue 7 asks, with `jacobian`: build plus solve in at most {TARGET_S:.0f} s, at most SCOTS's
transitions, a winning domain of at least SCOTS's: **{'met' if ok else 'not met'}**
({best['total']:.2f} s, {best['kept']:,} SCOTS-kept transitions, {best['winning']:,} cells).

In {len(fresh_runs)} fresh processes (`python -c`: imports, model, build, solve; kernels loaded
from the cache), build plus solve took {min(walls):.2f} to {max(walls):.2f} s wall and
{min(cpus):.2f} to {max(cpus):.2f} s CPU: the first touch of the relation's fresh memory adds
system time that a second build in the same process does not pay."""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--fresh", type=int, default=3, help="fresh processes for the cold figure")
    args = p.parse_args()
    model = certq.load_model("scots_vehicle")
    rows = []
    for method in ("jacobian", "interval"):
        rows.append(in_process(model, method, args.repeats))
        r = rows[-1]
        print(f"{method:9s} build {r['build']:.2f} s, solve {r['solve']:.2f} s, build + solve "
              f"{r['total']:.2f} s CPU; {r['kept']:,} SCOTS-kept transitions, "
              f"{r['winning']:,} winning cells", flush=True)
    runs = fresh("jacobian", args.fresh)
    for f in runs:
        print(f"fresh process: build {f[0]:.2f} s wall ({f[1]:.2f} CPU), solve {f[2]:.2f} s "
              f"wall ({f[3]:.2f} CPU)")
    replace_section("scots_vehicle", section(rows, runs, args.repeats))
    print("updated docs/benchmarks.md")


if __name__ == "__main__":
    main()
