"""Learning speed: table updates per second of certq.learn on the gym mountain car.

The abstraction is ``mountain_car_gym`` on 300 x 300 cells with the input values -1, 0, 1
(``jacobian``, 270,000 pairs). One update is one pair's two table entries. Each batch size runs
``learn`` (gamma 0.5, alpha 0.4, exploration 0.4, episodes of at most 500 steps) ``--repeats``
times; the figure is the least time, by CPU time of this single-threaded process (the
machine is shared) and by wall time. ``Backup.targets`` alone, on batches of random live pairs,
is timed too: it bounds what the learning loop can reach.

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

import certq  # noqa: E402
from certq.bellman import Backup  # noqa: E402
from certq.catalog import load_model  # noqa: E402
from certq.learn import learn  # noqa: E402

CELLS = (300, 300)
VALUES = [[-1.0], [0.0], [1.0]]
GAMMA = 0.5
BATCHES = (256, 1024, 4096, 16384)
UPDATES_PER_RUN = 4_000_000
TARGET = 5e6
DOC = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"
BEGIN, END = "<!-- learn_speed: begin -->", "<!-- learn_speed: end -->"


def timed(repeats: int, run) -> tuple[float, float, object]:
    """Least wall and CPU seconds of ``repeats`` calls, and the last result."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = run()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu), out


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

    _, cpu, _ = timed(repeats, run)
    return len(batches) * batch / cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=DOC)
    args = parser.parse_args()
    abst = certq.abstract(load_model("mountain_car_gym"), cells=CELLS, input_values=VALUES)
    rows = []
    for batch in BATCHES:
        # Episodes average about 300 steps here; enough of them for UPDATES_PER_RUN updates.
        episodes = max(2 * batch, UPDATES_PER_RUN // 300)
        wall, cpu, sol = timed(args.repeats, lambda: learn(
            abst, GAMMA, alpha=0.4, exploration=0.4, episodes=episodes, max_steps=500,
            batch=batch, record_every=episodes))
        bare = targets_rate(abst, batch, args.repeats)
        rows.append((batch, episodes, sol.iterations, wall, cpu, sol.iterations / cpu,
                     sol.iterations / wall, bare))
        print(f"batch {batch:6d}: {sol.iterations:,} updates, CPU {cpu:.2f} s, wall {wall:.2f} s:"
              f" {sol.iterations / cpu:,.0f} updates/s (CPU), {sol.iterations / wall:,.0f} "
              f"(wall); Backup.targets alone {bare:,.0f} pairs/s", flush=True)
    best = max(rows, key=lambda r: r[5])
    verdict = "met" if best[5] >= TARGET else "not met"
    print(f"\nbest: batch {best[0]}, {best[5]:,.0f} updates/s; target {TARGET:,.0f}: {verdict}")
    table = ["| batch | episodes | updates | CPU min s | wall min s | updates/s (CPU) "
             "| updates/s (wall) | Backup.targets alone, pairs/s (CPU) |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    table += [f"| {b:,} | {e:,} | {u:,} | {c:.2f} | {w:.2f} | {rc:,.0f} | {rw:,.0f} | {t:,.0f} |"
              for b, e, u, w, c, rc, rw, t in rows]
    body = f"""## Learning

Command (one core; the script sets the same default):

```bash
OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/learn_speed.py
```

`certq.learn` on `mountain_car_gym`, {CELLS[0]} x {CELLS[1]} cells x 3 input values
({abst.n_pairs:,} pairs, {abst.n_transitions:,} transitions), gamma {GAMMA}, alpha 0.4,
exploration 0.4, episodes of at most 500 steps. One update is one pair's two table entries.
Minimum of {args.repeats} runs per row, whole `learn` calls (set-up and the final residual sweep
included). The last column times `Backup.targets` alone on batches of random live pairs: the
Algorithm 3 targets are about half the cost of a step. Python {platform.python_version()}, numpy
{np.__version__}, {platform.machine()}.

{chr(10).join(table)}

Target: at least {TARGET:,.0f} updates/s: **{verdict}** (best {best[5]:,.0f} at batch {best[0]:,},
by CPU time)."""
    text = args.out.read_text() if args.out.exists() else "# Benchmarks\n"
    section = f"{BEGIN}\n{body}\n{END}"
    if BEGIN in text and END in text:
        text = text[:text.index(BEGIN)] + section + text[text.index(END) + len(END):]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    args.out.write_text(text)
    print(f"updated {args.out}")


if __name__ == "__main__":
    main()
