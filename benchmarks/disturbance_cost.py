"""What disturbances cost a build: SCOTS's vehicle with and without |w_i| <= 0.05, same grid.

Builds the vehicle on SCOTS's grid (91,035 cells x 49 input values, ``"jacobian"``) with and
without the additive disturbance of ``scots_vehicle(disturbance=0.05)``, alternately, 5 times
each in this one process, and reports the least CPU time of each, their ratio (issue 14 asks for
at most 1.5), the successors per pair and the winning cells of the time-to-goal game.

Run from the repository root (updates its section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/disturbance_cost.py [--repeats 5]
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
from certq.models.scots_vehicle import CELLS, INPUT_VALUES  # noqa: E402

DISTURBANCE = 0.05
TARGET_RATIO = 1.5


def build(model: certq.Model) -> tuple[float, certq.Abstraction]:
    """CPU seconds of one build, and the abstraction."""
    t0 = time.process_time()
    abst = certq.abstract(model, cells=CELLS, input_values=INPUT_VALUES)
    return time.process_time() - t0, abst


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="builds of each model")
    args = p.parse_args()
    models = {d: certq.load_model("scots_vehicle", disturbance=d) for d in (0.0, DISTURBANCE)}
    times: dict[float, list[float]] = {d: [] for d in models}
    last: dict[float, certq.Abstraction] = {}
    for _ in range(args.repeats):
        for d, model in models.items():
            seconds, last[d] = build(model)
            times[d].append(seconds)
            print(f"d = {d}: build {seconds:.2f} s CPU", flush=True)
    rows = []
    for d, abst in last.items():
        sol = certq.solve(abst, 0.99)
        winning = int(np.isfinite(reach_steps(abst, sol.controller("low").policy)).sum())
        rows.append(f"| {d:g} | {min(times[d]):.2f} | {np.median(times[d]):.2f} | "
                    f"{abst.n_transitions:,} | "
                    f"{abst.n_transitions / (abst.n_cells * abst.n_inputs):.2f} | {winning:,} |")
    ratio = min(times[DISTURBANCE]) / min(times[0.0])
    verdict = "met" if ratio <= TARGET_RATIO else "NOT met"
    body = f"""## Disturbances: what w costs a build

Command:

```bash
OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/disturbance_cost.py
```

SCOTS's vehicle, 91,035 cells x 49 input values, `"jacobian"`, without and with the additive
disturbance |w_i| <= {DISTURBANCE} on the three derivatives, built alternately
{args.repeats} times each in one process (CPU seconds; least and median). Python
{platform.python_version()}, numpy {np.__version__}, {platform.machine()}.

| disturbance bound | build CPU s (least) | median | transitions | successors per pair | winning cells |
|---|---:|---:|---:|---:|---:|
{chr(10).join(rows)}

The disturbed build takes {ratio:.2f}x the undisturbed one (issue 14 asks for at most
{TARGET_RATIO}x: **{verdict}**). The extra work is the Jacobian's three columns in w and
the wider boxes' successors.
"""
    print(body)
    replace_section("disturbance_cost", body)


if __name__ == "__main__":
    main()
