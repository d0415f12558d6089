"""SCOTS's vehicle end to end: build plus solve on one core, beside SCOTS's.

``certq.models.scots_vehicle`` on SCOTS's grid (91,035 cells x 49 input values), reach-avoid
with reward -1, ``solve(abst, 0.99)`` (the worst-case game). For the ``jacobian`` (default) and
``interval`` methods: CPU seconds of this single-threaded process for build and solve, the
least of ``--repeats`` runs (the machine is shared, so CPU time and the minimum), and the
figures issues 7 and 16 check: SCOTS-kept transitions (at most SCOTS's 35,772,302), the winning
domain under the certified ``"low"`` controller (at least SCOTS's 48,018 cells, and SCOTS's
cells among them), build plus solve at most half of SCOTS's and the solve at most SCOTS's.
SCOTS runs side by side, between certq's runs, when ``CERTQ_SCOTS_BUILD`` names the directory
of its binaries (``benchmarks/scots_side.py``); else the quiet-machine figures of issue 16
stand in, and the output says so. Each step of the games' solve is also timed alone, beside
SCOTS's synthesis. Then the same build and solve in fresh processes (imports,
kernel loading and first-touch page faults included; the compiled kernels come from the
cache), wall and CPU.

Run from the repository root (replaces its section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 CERTQ_SCOTS_BUILD=/tmp/scots-build PYTHONPATH=. \\
        python benchmarks/scots_vehicle.py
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
import scots_side  # noqa: E402
from doc_section import replace_section  # noqa: E402
from certq.models.scots_vehicle import CELLS, INPUT_VALUES, kept_transitions  # noqa: E402

import certq  # noqa: E402
from certq.certificate.reach import reach_steps  # noqa: E402
from certq.solution import Backup  # noqa: E402
from certq.solvers import games  # noqa: E402

GAMMA = 0.99
TARGET_S = 3.0  # issue 7
RATIO = 0.5  # issue 16: build + solve at most half of SCOTS's, the solve at most SCOTS's
SCOTS = {"build": 2.92, "solve": 0.164, "kept": 35_772_302, "winning": 48_018}  # quiet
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


def in_process(model: certq.Model, method: str, repeats: int, scots: list) -> dict:
    """Least CPU seconds of build and of solve over repeats, and the issue's checks; SCOTS's
    binary (if given) runs after each of certq's runs, its results appended to ``scots``."""
    builds, solves = [], []
    path = scots_side.binary("vehicle")
    for _ in range(repeats):
        # The last run's relation is let go first, as SCOTS's next run starts afresh: kept, it
        # made the next build up to 1.5 times slower here (its pages stay taken).
        abst = sol = None
        b, abst = cpu(lambda: certq.abstract(model, cells=CELLS, input_values=INPUT_VALUES,
                                             enclosure=method))
        s, sol = cpu(lambda: certq.solve(abst, GAMMA))
        builds.append(b)
        solves.append(s)
        if path is not None:
            scots.append(scots_side.run(path))
    steps = reach_steps(abst, sol.controller("low").policy)
    winning = np.isfinite(steps)
    return {"method": method, "build": min(builds), "solve": min(solves),
            "total": min(b + s for b, s in zip(builds, solves)),
            "transitions": abst.n_transitions, "kept": kept_transitions(abst),
            "winning": int(winning.sum()), "mask": winning, "solver": sol.solver,
            "parts": solve_parts(abst, repeats)}


def solve_parts(abst: certq.Abstraction, repeats: int) -> dict:
    """Least CPU seconds of each step of the games' solve (certq/solvers/games.py), run one
    by one as ``solve_game`` runs them: the worst-case and the best-case game, the tables from
    the steps and their residuals; beside them, in parentheses, the relation read backwards,
    which ``abstract`` builds (its time is in the build's), and the sweep over every
    transition that the residuals once took."""
    backup = Backup(abst, GAMMA)
    best: dict[str, float] = {}
    for _ in range(repeats):
        times = {}
        times["(relation read backwards, in the build)"], rev = cpu(
            lambda: certq.abstraction.Reverse(abst.indptr, abst.indices, abst.n_cells,
                                              abst.n_inputs))
        times["worst-case game"], (low, _) = cpu(lambda: games.worst_case(abst, rev))
        times["best-case game"], (high, _) = cpu(lambda: games._best_case(abst, rev))
        top = int(max(low.max(), high.max(), 0))
        value = np.append(games.steps_value(np.arange(top + 1), -1.0, GAMMA),
                          backup.terminal.v_out)
        times["tables and values"], out = cpu(lambda: games.tables(backup, low, high, value))
        times["residuals from the steps"], _ = cpu(
            lambda: games.game_residuals(backup, -1.0, value, out))
        times["(a residual sweep, not run)"], _ = cpu(
            lambda: games._residuals(backup, out.q_low, out.q_high, (out.v_low, out.v_high)))
        best = {k: min(v, best.get(k, v)) for k, v in times.items()}
    return best


def reference(scots: list) -> dict:
    """SCOTS's least times and its winning cells from the side-by-side runs, or the recorded
    figures (``"measured"`` False)."""
    if not scots:
        return {**SCOTS, "total": SCOTS["build"] + SCOTS["solve"], "measured": False}
    out = {key: min(r[key] for r in scots) for key in ("build", "solve", "process")}
    out.update(total=min(r["build"] + r["solve"] for r in scots), kept=SCOTS["kept"],
               winning=scots[-1]["winning"], cells=scots[-1]["cells"], measured=True)
    return out


def missing(row: dict, ref: dict) -> int | None:
    """SCOTS's winning cells that certq's winning domain lacks (None: not measured)."""
    if "cells" not in ref:
        return None
    return int(np.count_nonzero(~row["mask"][scots_side.to_certq(ref["cells"], CELLS)]))


def fresh(method: str, runs: int) -> list[list[float]]:
    """[build wall, build CPU, solve wall, solve CPU] of each fresh process."""
    out = []
    for _ in range(runs):
        done = subprocess.run([sys.executable, "-c", FRESH.format(method=method, gamma=GAMMA)],
                              check=True, capture_output=True, text=True,
                              env=dict(os.environ, OMP_NUM_THREADS="1"))
        out.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return out


def section(rows: list[dict], ref: dict, fresh_runs: list[list[float]], repeats: int) -> str:
    table = ["| method | build CPU s | solve CPU s | build + solve CPU s | stored transitions "
             "| SCOTS-kept transitions | winning cells |", "|---|---:|---:|---:|---:|---:|---:|"]
    table += [f"| {r['method']} | {r['build']:.2f} | {r['solve']:.2f} | {r['total']:.2f} | "
              f"{r['transitions']:,} | {r['kept']:,} | {r['winning']:,} |" for r in rows]
    label = "side by side" if ref["measured"] else "recorded, quiet machine (issue 16)"
    table.append(f"| SCOTS v0.2 ({label}) | {ref['build']:.2f} | {ref['solve']:.3f} | "
                 f"{ref['total']:.2f} | | {ref['kept']:,} | {ref['winning']:,} |")
    walls = [f[0] + f[2] for f in fresh_runs]
    cpus = [f[1] + f[3] for f in fresh_runs]
    best = rows[0]
    lacks = missing(best, ref)
    ok7 = (best["total"] <= TARGET_S and best["kept"] <= SCOTS["kept"]
           and best["winning"] >= SCOTS["winning"])
    ratio = best["total"] / ref["total"]
    ok16 = ratio <= RATIO and best["solve"] <= ref["solve"] and not lacks
    other = rows[-1]
    same = "as many as with `jacobian`" if (other["transitions"], other["winning"]) == \
        (best["transitions"], best["winning"]) else "not those of `jacobian`"
    parts = "\n".join(f"| {k} | {v:.3f} |" for k, v in best["parts"].items())
    source = ("SCOTS measured in the same run (`CERTQ_SCOTS_BUILD`, its own CPU-clock timing of "
              "abstraction and synthesis)" if ref["measured"] else
              "SCOTS **not measured here**: the quiet-machine figures of issue 16")
    contain = (f"SCOTS's winning cells missing from certq's: {lacks}" if lacks is not None
               else "containment of SCOTS's cells not checked (SCOTS not run)")
    return f"""## SCOTS's vehicle: build plus solve

Command:

```bash
OMP_NUM_THREADS=1 CERTQ_SCOTS_BUILD=/tmp/scots-build PYTHONPATH=. \\
    python benchmarks/scots_vehicle.py
```

91,035 cells x 49 input values, `solve(abst, {GAMMA})` (solver "{best['solver']}"). CPU seconds
of this single-threaded process, the least of {repeats} runs for build and for solve, each run
after the last one's abstraction is freed (each of SCOTS's runs is a fresh process); "build +
solve" is the least sum of one run's two; {source}. Python {platform.python_version()}, numpy
{np.__version__}, {platform.machine()}.

{chr(10).join(table)}

Issue 7 asks, with `jacobian`: build plus solve in at most {TARGET_S:.0f} s, at most SCOTS's
transitions, a winning domain of at least SCOTS's: **{'met' if ok7 else 'not met'}**
({best['total']:.2f} s, {best['kept']:,} SCOTS-kept transitions, {best['winning']:,} cells).
Issue 16 asks for build plus solve at most {RATIO} of SCOTS's, the solve at most SCOTS's and
SCOTS's winning cells among certq's: **{'met' if ok16 else 'not met'}** (build plus solve
{ratio:.2f} of SCOTS's, solve {best['solve'] / ref['solve']:.1f} times SCOTS's; {contain}).
With `{other['method']}` ({other['transitions']:,} stored transitions and {other['winning']:,}
winning cells, {same}), build plus solve is {other['total'] / ref['total']:.2f} of SCOTS's.

Where the solve goes (`jacobian`'s abstraction, each step of `solve_game` run alone, least
of {repeats}), beside SCOTS's synthesis, one game on the predecessor lists its abstraction
stored:

| step | CPU s |
|---|---:|
{parts}
| SCOTS v0.2, synthesis | {ref['solve']:.3f} |

`abstract` reads the relation backwards once it is built, when the reward is one negative
constant (the games' condition), as SCOTS's abstraction builds its predecessor lists: that
pass over the {best['transitions']:,} stored transitions is in the build column. The two
games walk the reversed relation, and the residuals come from the step counts, one backup per
step count and kind of cell (`games.game_residuals`, equal to a sweep's), not from a sweep
over every transition.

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
    rows, scots = [], []
    for method in ("jacobian", "interval"):
        rows.append(in_process(model, method, args.repeats, scots if method == "jacobian"
                               else []))
        r = rows[-1]
        print(f"{method:9s} build {r['build']:.2f} s, solve {r['solve']:.2f} s, build + solve "
              f"{r['total']:.2f} s CPU; {r['kept']:,} SCOTS-kept transitions, "
              f"{r['winning']:,} winning cells", flush=True)
    ref = reference(scots)
    how = "measured side by side" if ref["measured"] else \
        "recorded in issue 16, not measured: set CERTQ_SCOTS_BUILD"
    print(f"SCOTS     build {ref['build']:.2f} s, solve {ref['solve']:.3f} s, total "
          f"{ref['total']:.2f} s ({how}); {ref['winning']:,} winning cells")
    best = rows[0]
    print("solve steps (jacobian): " + ", ".join(f"{k} {v:.3f} s"
                                                 for k, v in best["parts"].items()))
    print(f"ratio certq / SCOTS (jacobian): build {best['build'] / ref['build']:.2f}, solve "
          f"{best['solve'] / ref['solve']:.2f}, total {best['total'] / ref['total']:.2f} "
          f"(target <= {RATIO}, solve <= 1)")
    if missing(best, ref) is not None:
        print(f"SCOTS's winning cells missing from certq's: {missing(best, ref)}")
    runs = fresh("jacobian", args.fresh)
    for f in runs:
        print(f"fresh process: build {f[0]:.2f} s wall ({f[1]:.2f} CPU), solve {f[2]:.2f} s "
              f"wall ({f[3]:.2f} CPU)")
    replace_section("scots_vehicle", section(rows, ref, runs, args.repeats))
    print("updated docs/benchmarks.md")


if __name__ == "__main__":
    main()
