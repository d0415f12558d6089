"""What the validated integrator costs, and how often the RK4 map misses the ODE's solution.

For the pendulum on ``certq certify``'s default grid (400 x 400 cells, input values -2, 0, 2)
and SCOTS's vehicle on SCOTS's grid (91,035 cells x 49 input values), both ``"jacobian"``:
builds the ``integrator="rk4"`` and ``"validated"`` models and abstractions alternately,
``--repeats`` times each in this one process, and reports the least CPU time of the model
construction (the validated bound) and of the abstraction, the mean successors per pair and
their ratios (issue 15: at most 1.10x successors, at most 2x build time). For the vehicle it
also solves the time-to-goal game (winning cells, SCOTS wins 48,018). Then it samples states
of random live pairs of the rk4 abstraction (uniform, corners and edges of the cells) and
counts those whose ODE solution (``Model.flow``, DOP853 at 1e-12) is not a stored successor.

Run from the repository root (updates its section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/validated_cost.py [--repeats 3]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from doc_section import replace_section  # noqa: E402

import certq  # noqa: E402
from certq.certificate.reach import reach_steps  # noqa: E402
from certq.models import pendulum, scots_vehicle  # noqa: E402

GRIDS = {"pendulum": (pendulum, dict(cells=(400, 400), input_values=[[-2.0], [0.0], [2.0]])),
         "scots_vehicle": (scots_vehicle, dict(cells=scots_vehicle.CELLS,
                                               input_values=scots_vehicle.INPUT_VALUES))}
SUCCESSOR_TARGET, TIME_TARGET = 1.10, 2.0
HEADER = ("| model | integrator | substeps | rho | model CPU s | build CPU s | transitions | "
          "successors per pair | winning cells |\n|---|---|---:|---|---:|---:|---:|---:|---:|")


def model(module: object, integrator: str) -> tuple[float, certq.Model]:
    """CPU seconds to build the bundled model with ``integrator``, and the model."""
    t0 = time.process_time()
    m = module.build(integrator=integrator)
    return time.process_time() - t0, m


def build(m: certq.Model, grid: dict) -> tuple[float, certq.Abstraction]:
    t0 = time.process_time()
    abst = certq.abstract(m, enclosure="jacobian", **grid)
    return time.process_time() - t0, abst


def misses(m: certq.Model, abst: certq.Abstraction, n: int, seed: int) -> tuple[int, int]:
    """(checked samples, samples whose ODE solution is not a stored successor of its pair)."""
    rng = np.random.default_rng(seed)
    live = np.flatnonzero(~(abst.goal_inside | abst.avoid_inside))
    s = rng.choice(live, size=n)
    a = rng.integers(abst.n_inputs, size=n)
    lo, hi = abst.cell_bounds(s)
    kind = rng.integers(3, size=(n, 1))
    corner = np.where(rng.random(lo.shape) < 0.5, lo, hi)
    uniform = np.minimum(lo + rng.random(lo.shape) * (hi - lo), hi)
    X = np.where(kind == 0, uniform, np.where((kind == 1) | (rng.random(lo.shape) < 0.5),
                                              corner, uniform))
    U = abst.input_bounds(a)[0]
    Y = m.flow(X, U, np.zeros((n, m.p)) if m.p else None)
    in_box = m.in_domain(Y)
    target = np.where(in_box, abst.cell_of(np.where(in_box[:, None], Y, lo)), abst.n_cells)
    pair = s * abst.n_inputs + a
    ok = np.array([t in abst.indices[abst.indptr[p]:abst.indptr[p + 1]] or
                   (t == abst.n_cells and m.in_goal(y[None])[0] and
                    abst.n_cells + 1 in abst.indices[abst.indptr[p]:abst.indptr[p + 1]])
                   for t, p, y in zip(target, pair, Y)])
    return n, int((~ok).sum())


def measure(name: str, repeats: int, samples: int) -> tuple[str, list[str]]:
    """The table row of one model and its miss count line."""
    module, grid = GRIDS[name]
    times: dict[str, list[tuple[float, float]]] = {"rk4": [], "validated": []}
    last: dict[str, tuple[certq.Model, certq.Abstraction]] = {}
    for _ in range(repeats):
        for integrator in times:
            t_model, m = model(module, integrator)
            t_build, abst = build(m, grid)
            times[integrator].append((t_model, t_build))
            last[integrator] = (m, abst)
            print(f"{name} {integrator}: model {t_model:.2f} s, build {t_build:.2f} s CPU",
                  flush=True)
    rows = []
    per_pair = {k: a.n_transitions / a.n_pairs for k, (_, a) in last.items()}
    least = {k: (min(t[0] for t in v), min(t[1] for t in v)) for k, v in times.items()}
    for k, (m, abst) in last.items():
        winning = ""
        if name == "scots_vehicle":
            policy = certq.solve(abst, 0.99).controller("low").policy
            winning = f"{int(np.isfinite(reach_steps(abst, policy)).sum()):,}"
        rho = "-" if m.integration_error is None else \
            ", ".join(f"{r:.1e}" for r in m.integration_error)
        rows.append(f"| {name} | {k} | {m.substeps} | {rho} | {least[k][0]:.2f} | "
                    f"{least[k][1]:.2f} | {abst.n_transitions:,} | {per_pair[k]:.4f} | "
                    f"{winning or '-'} |")
    succ = per_pair["validated"] / per_pair["rk4"]
    build_ratio = least["validated"][1] / least["rk4"][1]
    total_ratio = sum(least["validated"]) / sum(least["rk4"])
    checked, missed = misses(*last["rk4"], samples, seed=1)
    verdict = "met" if succ <= SUCCESSOR_TARGET and build_ratio <= TIME_TARGET else "NOT met"
    summary = (f"{name}: successors {succ:.5f}x, build {build_ratio:.2f}x, model and build "
               f"{total_ratio:.2f}x (targets {SUCCESSOR_TARGET}x and {TIME_TARGET}x: {verdict}); "
               f"the rk4 abstraction misses the ODE's solution on {missed:,} of {checked:,} "
               f"sampled states")
    print(summary, flush=True)
    return summary, rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument("--repeats", type=int, default=3, help="builds of each integrator")
    p.add_argument("--samples", type=int, default=100_000, help="states checked per model")
    args = p.parse_args()
    summaries, rows = [], []
    for name in GRIDS:
        summary, more = measure(name, args.repeats, args.samples)
        summaries.append(f"* {summary}.")
        rows += more
    body = f"""## The validated integrator: cost and tightness

Command:

```bash
OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/validated_cost.py
```

`integrator="rk4"` against `integrator="validated"` (docs/theory.md, "Validated integration"),
`"jacobian"`, built alternately {args.repeats} times each in one process (least CPU seconds of
the model construction, which for "validated" proves the bound rho, and of the abstraction).
The pendulum on `certq certify`'s default grid (400 x 400 cells, input values -2, 0, 2),
SCOTS's vehicle on SCOTS's grid (91,035 cells x 49 input values; winning cells of the
time-to-goal game, gamma = 0.99). Python {platform.python_version()}, numpy {np.__version__},
{platform.machine()}.

{HEADER}
{chr(10).join(rows)}

{chr(10).join(summaries)}

The misses are counted on {args.samples:,} states per model drawn in random live pairs of the
rk4 abstraction (uniform, cell corners, points on cell edges), the ODE's solution by
`Model.flow` (DOP853, rtol = atol = 1e-12), looked up in the partition (a point on an edge
counts in the cell above it).
"""
    print(body)
    replace_section("validated_cost", body)


if __name__ == "__main__":
    main()
