"""Learning speed: table updates per second of certq.learn on the gym mountain car.

The abstraction is ``mountain_car_gym`` on 300 x 300 cells with the input values -1, 0, 1
(``jacobian``, 270,000 pairs). One update is one pair's two table entries. Each batch size runs
``learn`` (gamma 0.5, alpha 0.4, exploration 0.4, episodes of at most 500 steps) ``--repeats``
times with the compiled step (certq/native/learn_kernel.c) and as many with the numpy step
(``CERTQ_NATIVE=0``), alternately, in this process; both must return the same tables bit for
bit. The figure is the least time, by CPU time of this single-threaded process (the machine is
shared) and by wall time. ``Backup.targets`` alone, on batches of random live pairs, is timed
too: it bounds what the numpy step can reach.

Run from the repository root (replaces the "Learning" section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/learn_speed.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from doc_section import replace_section  # noqa: E402

import certq  # noqa: E402
from certq import native  # noqa: E402
from certq.solution.bellman import Backup  # noqa: E402
from certq.model.catalog import load_model  # noqa: E402
from certq.solvers.learning import kernel_available, learn  # noqa: E402

CELLS = (300, 300)
VALUES = [[-1.0], [0.0], [1.0]]
GAMMA = 0.5
BATCHES = (256, 1024, 4096, 16384)
UPDATES_PER_RUN = 4_000_000
TARGET = 5e6
DOC = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"


def timed(run) -> tuple[float, float, object]:
    """Wall and CPU seconds of one call, and its result."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = run()
    return time.perf_counter() - t0, time.process_time() - c0, out


def targets_rate(abst: certq.Abstraction, batch: int, repeats: int) -> float:
    """Pairs per CPU second of Backup.targets alone on batches of random live pairs."""
    backup = Backup(abst, GAMMA)
    q_low, q_high = backup.initial(0.0)
    v_low, v_high = backup.values(q_low, q_high)
    live = np.flatnonzero(np.diff(abst.indptr) > 0)
    rng = np.random.default_rng(0)
    batches = [rng.choice(live, batch) for _ in range(max(1, UPDATES_PER_RUN // 4 // batch))]

    def run() -> None:
        for pairs in batches:
            backup.targets(pairs, v_low, v_high)

    return len(batches) * batch / min(timed(run)[1] for _ in range(repeats))


def same_tables(a: certq.Solution, b: certq.Solution) -> bool:
    return all(np.array_equal(x.view(np.int64), y.view(np.int64))
               for x, y in ((a.q_low, b.q_low), (a.q_high, b.q_high)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=DOC)
    args = parser.parse_args()
    if not kernel_available():
        raise SystemExit("no C compiler (or CERTQ_NATIVE=0): the compiled step is unavailable")
    abst = certq.abstract(load_model("mountain_car_gym"), cells=CELLS, input_values=VALUES)
    rows = []
    for batch in BATCHES:
        # Episodes average about 300 steps here; enough of them for UPDATES_PER_RUN updates.
        episodes = max(2 * batch, UPDATES_PER_RUN // 300)

        def run() -> certq.Solution:
            return learn(abst, GAMMA, alpha=0.4, exploration=0.4, episodes=episodes,
                         max_steps=500, batch=batch, record_every=episodes)

        compiled, by_numpy = [], []
        for _ in range(args.repeats):
            compiled.append(timed(run))
            with native.disabled():  # the numpy step
                by_numpy.append(timed(run))
        if not same_tables(compiled[-1][2], by_numpy[-1][2]):
            raise SystemExit(f"batch {batch}: the compiled and numpy steps disagree")
        updates = compiled[-1][2].iterations
        c_wall, c_cpu = (min(t[i] for t in compiled) for i in (0, 1))
        n_cpu = min(t[1] for t in by_numpy)
        bare = targets_rate(abst, batch, args.repeats)
        rows.append((batch, episodes, updates, c_cpu, c_wall, n_cpu, bare))
        print(f"batch {batch:6d}: {updates:,} updates; compiled CPU {c_cpu:.2f} s, wall "
              f"{c_wall:.2f} s: {updates / c_cpu:,.0f} updates/s (CPU), "
              f"{updates / c_wall:,.0f} (wall); numpy CPU {n_cpu:.2f} s: "
              f"{updates / n_cpu:,.0f} updates/s, {n_cpu / c_cpu:.1f}x slower; tables equal; "
              f"Backup.targets alone {bare:,.0f} pairs/s", flush=True)
    best = max(rows, key=lambda r: r[2] / r[3])
    rate = best[2] / best[3]
    verdict = "met" if rate >= TARGET else "not met"
    print(f"\nbest: batch {best[0]}, {rate:,.0f} updates/s; target {TARGET:,.0f}: {verdict}")
    table = ["| batch | episodes | updates | compiled: CPU min s | compiled: updates/s (CPU) "
             "| compiled: updates/s (wall) | numpy: CPU min s | numpy: updates/s (CPU) "
             "| numpy / compiled time | Backup.targets alone, pairs/s (CPU) |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    table += [f"| {b:,} | {e:,} | {u:,} | {c:.2f} | {u / c:,.0f} | {u / w:,.0f} | {n:.2f} "
              f"| {u / n:,.0f} | {n / c:.1f} | {t:,.0f} |" for b, e, u, c, w, n, t in rows]
    body = f"""## Learning

Command (one core; the script sets the same default):

```bash
OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/learn_speed.py
```

`certq.learn` on `mountain_car_gym`, {CELLS[0]} x {CELLS[1]} cells x 3 input values
({abst.n_pairs:,} pairs, {abst.n_transitions:,} transitions), gamma {GAMMA}, alpha 0.4,
exploration 0.4, episodes of at most 500 steps. One update is one pair's two table entries.
Minimum of {args.repeats} runs per row and step, whole `learn` calls (set-up and the final
residual sweep included), the compiled step (`certq/native/learn_kernel.c`) and the numpy step
(`CERTQ_NATIVE=0`) run alternately in one process; their tables are equal bit for bit. The last
column times `Backup.targets` alone on batches of random live pairs: it is about half of a
numpy step, which therefore stays below that rate. Python {platform.python_version()}, numpy
{np.__version__}, {platform.machine()}.

{chr(10).join(table)}

Target: at least {TARGET:,.0f} updates/s: **{verdict}** (best {rate:,.0f} at batch {best[0]:,},
by CPU time, with the compiled step)."""
    replace_section("learn_speed", body, args.out)
    print(f"updated {args.out}")


if __name__ == "__main__":
    main()
