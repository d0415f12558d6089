"""Abstraction build speed on one core: pairs per second, transitions, bytes per transition.

Builds both mountain cars at 300 x 300 cells x 3 input values with every method, 5 times each
(the machine is noisy: the minimum is the figure, the median shows the spread). As a baseline
measured in the same process, the "jacobian" abstraction is also built the naive way, one pair
at a time in a Python loop over the same verified inclusion functions, on a random subset of
pairs; its time is extrapolated to all pairs and its successor sets are compared with the
vectorised build's. The same builds are also timed with the numpy tape evaluator
(``CERTQ_NATIVE=0``) against the compiled tapes (the default), and one first build in a fresh
process with an empty kernel cache shows what compiling costs once.

Run from the repository root (updates its section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=. \\
        python benchmarks/abstraction_speed.py
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import itertools  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
from doc_section import replace_section  # noqa: E402

import certq  # noqa: E402
from certq import Abstraction, Model  # noqa: E402
from certq.model.catalog import load_model  # noqa: E402
from certq.inclusion import (IntervalFunction, differentiable_form, down,  # noqa: E402
                             may_be_undefined, may_jump, up)
from certq.inclusion import interval as iv  # noqa: E402
from certq import native  # noqa: E402

CELLS = (300, 300)
VALUES = [[-1.0], [0.0], [1.0]]
REPEATS = 5
NAIVE_PAIRS = 2000
TARGET_PAIRS_PER_S = 2e6
TARGET_BYTES = 6.0
SCOTS_BYTES = 12.4


def timed_builds(model: Model, method: str,
                 kind: str = "c") -> tuple[Abstraction, list[float], list[float]]:
    """The abstraction, and the wall and CPU times of ``REPEATS`` builds. On a shared machine
    the CPU time of this (single-threaded) process is the closer measure of one core."""
    wall, cpu = [], []
    with native.disabled(kind == "numpy"):
        for _ in range(REPEATS):
            t0, c0 = time.perf_counter(), time.process_time()
            abst = certq.abstract(model, cells=CELLS, input_values=VALUES, enclosure=method)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return abst, wall, cpu


def first_build(model: Model, method: str) -> float:
    """Wall seconds of a first build in a fresh process with an empty kernel cache: what
    compiling the tapes costs once per machine (later builds load them from the cache)."""
    with tempfile.TemporaryDirectory() as cache:
        code = (f"import certq; certq.abstract(certq.load_model({model.name!r}), "
                f"cells={CELLS!r}, input_values={VALUES!r}, enclosure={method!r})")
        env = dict(os.environ, CERTQ_CACHE=cache, CERTQ_NATIVE="1")
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, env=env)
        return time.perf_counter() - t0


def same_relation(a: Abstraction, b: Abstraction) -> bool:
    return all(np.array_equal(x, y) for x, y in ((a.indptr, b.indptr), (a.indices, b.indices),
                                                  (a.g_low, b.g_low), (a.g_high, b.g_high)))


class NaiveJacobian:
    """The "jacobian" method written the obvious way: one pair at a time, in Python."""

    def __init__(self, model: Model) -> None:
        z = ca.vertcat(model.x, model.u)
        self.model = model
        self.image = IntervalFunction(ca.Function("f", [z], [model.next_state]), "dynamics")
        jac = ca.jacobian(differentiable_form(model.next_state, z), z)
        self.jacobian = IntervalFunction(ca.Function("J", [z], [jac]), "dynamics Jacobian")
        self.reward = IntervalFunction(ca.Function("g", [z], [model.reward]), "reward")
        # As in certq.abstract: where the interval image is needed anyway, intersect with it.
        self.intersect = may_jump(model.next_state, z) or may_be_undefined(model.next_state, z)

    def pair(self, abst: Abstraction, edges: list[np.ndarray], s: int,
             a: int) -> tuple[set[int], tuple[float, float]]:
        """The successor ids (OUTSIDE and GOAL as n_cells, n_cells + 1) and reward bounds."""
        m, n = self.model, self.model.n
        lo, hi = abst.cell_bounds(s)
        u_lo, u_hi = abst.input_bounds(a)
        z_lo, z_hi = np.concatenate([lo, u_lo]), np.concatenate([hi, u_hi])
        c = (z_lo + z_hi) / 2
        h = up(np.maximum(c - z_lo, z_hi - c))
        box = list(zip(z_lo, z_hi))
        g = self.reward(box)[0]
        image = self.image(box)
        centre = self.image(list(zip(c, c)))
        mag = np.zeros((n, n + m.m))
        for (i, j), b in zip(self.jacobian.positions, self.jacobian(box)):
            mag[i, j] = max(abs(b.lo), abs(b.hi))
        b_lo, b_hi = np.empty(n), np.empty(n)
        undefined = False
        for i in range(n):
            r = 0.0
            for j in range(n + m.m):
                r = up(r + (0.0 if h[j] == 0 else up(mag[i, j] * h[j])))
            b_lo[i], b_hi[i] = down(centre[i].lo - r), up(centre[i].hi + r)
            if self.intersect:
                b_lo[i], b_hi[i] = max(b_lo[i], image[i].lo), min(b_hi[i], image[i].hi)
            if image[i].jump:
                b_lo[i], b_hi[i] = image[i].lo, image[i].hi
            undefined |= bool(image[i].undefined) | bool(centre[i].undefined)
        b_lo, b_hi = np.nan_to_num(b_lo, nan=-np.inf), np.nan_to_num(b_hi, nan=np.inf)
        return self._cells(abst, edges, b_lo, b_hi, undefined), (float(g.lo), float(g.hi))

    def _cells(self, abst: Abstraction, edges: list[np.ndarray], b_lo: np.ndarray,
               b_hi: np.ndarray, undefined: bool) -> set[int]:
        s_lo, s_hi = self.model.state_bounds
        goal = self.model.goal
        out: set[int] = set()
        leaves, reaches = undefined, False
        for k in range(self.model.n):
            for beyond, k_lo, k_hi in ((b_lo[k] < s_lo[k], b_lo[k], min(b_hi[k], s_lo[k])),
                                       (b_hi[k] > s_hi[k], max(b_lo[k], s_hi[k]), b_hi[k])):
                if not beyond:
                    continue
                if goal is None:
                    leaves = True
                    continue
                lo, hi = b_lo.copy(), b_hi.copy()
                lo[k], hi[k] = k_lo, k_hi
                leaves |= not bool(np.all((lo >= goal[0]) & (hi <= goal[1])))
                reaches |= bool(np.all((lo <= goal[1]) & (hi >= goal[0])))
        c_lo, c_hi = np.maximum(b_lo, s_lo), np.minimum(b_hi, s_hi)
        if np.all(c_lo <= c_hi):
            ranges = []
            for k, e in enumerate(edges):
                top = e.size - 2
                first = min(max(int(np.searchsorted(e, c_lo[k], "right")) - 1, 0), top)
                last = min(max(int(np.searchsorted(e, c_hi[k], "right")) - 1, 0), top)
                ranges.append(range(first, last + 1))
            out.update(int(np.ravel_multi_index(idx, abst.grid.shape))
                       for idx in itertools.product(*ranges))
        if leaves:
            out.add(abst.n_cells)
        if reaches:
            out.add(abst.n_cells + 1)
        return out


def naive_baseline(model: Model, abst: Abstraction, rng: np.random.Generator) -> dict:
    """CPU seconds per pair of the naive build, and how many pairs agree with ``abst``."""
    naive = NaiveJacobian(model)
    lo, hi = abst.cell_bounds(np.arange(abst.n_cells))
    edges = [np.unique(np.concatenate([lo[:, k], hi[:, k]])) for k in range(lo.shape[1])]
    live = np.flatnonzero(~np.repeat(abst.terminal, abst.n_inputs))
    pairs = rng.choice(live, size=NAIVE_PAIRS, replace=False)
    c0 = time.process_time()
    results = [naive.pair(abst, edges, int(p) // abst.n_inputs, int(p) % abst.n_inputs)
               for p in pairs]
    seconds = time.process_time() - c0
    same = sum(succ == set(abst.indices[abst.indptr[p]:abst.indptr[p + 1]].tolist()) and
               g == (abst.g_low.flat[p], abst.g_high.flat[p])
               for p, (succ, g) in zip(pairs, results))
    return {"cpu_per_pair": seconds / NAIVE_PAIRS, "same": same}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks.md"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    rows, baseline, numpy_rows = [], {}, []
    for name in ("mountain_car_gym", "mountain_car"):
        model = load_model(name)
        for method in certq.METHODS:
            abst, wall, cpu = timed_builds(model, method)
            best, median, best_cpu = min(wall), float(np.median(wall)), min(cpu)
            rows.append((name, method, best, median, best_cpu, abst.n_pairs / best,
                         abst.n_pairs / best_cpu, abst.n_transitions,
                         abst.nbytes / abst.n_transitions))
            print(f"{name:17s} {method:16s} wall min {best:.3f} s median {median:.3f} s, "
                  f"cpu min {best_cpu:.3f} s: {abst.n_pairs / best:,.0f} pairs/s wall, "
                  f"{abst.n_pairs / best_cpu:,.0f} cpu; {abst.n_transitions:,} transitions, "
                  f"{abst.nbytes / abst.n_transitions:.2f} B/transition", flush=True)
            plain, _, plain_cpu = timed_builds(model, method, "numpy")
            numpy_rows.append((name, method, min(plain_cpu), best_cpu,
                               min(plain_cpu) / best_cpu, same_relation(abst, plain)))
            print(f"{'':17s} numpy tapes: cpu min {min(plain_cpu):.3f} s, compiled "
                  f"{min(plain_cpu) / best_cpu:.2f} x faster; same relation: "
                  f"{numpy_rows[-1][-1]}", flush=True)
            if method == "jacobian":
                b = naive_baseline(model, abst, rng)
                b["pairs"] = abst.n_pairs
                b["ratio"] = b["cpu_per_pair"] * abst.n_pairs / best_cpu
                baseline[name] = b
                print(f"{'':17s} naive loop: {b['cpu_per_pair'] * 1e6:.0f} us/pair (CPU), "
                      f"{b['cpu_per_pair'] * abst.n_pairs:.0f} s extrapolated to "
                      f"{abst.n_pairs:,} pairs, {b['ratio']:.0f} x slower; "
                      f"{b['same']} of {NAIVE_PAIRS} pairs identical", flush=True)
    first = first_build(load_model("mountain_car_gym"), "jacobian")
    print(f"first gym jacobian build in a fresh process, empty kernel cache: {first:.2f} s wall")
    gym = rows[0]
    verdict = "met" if gym[6] >= TARGET_PAIRS_PER_S else "not met"
    print(f"\ntarget {TARGET_PAIRS_PER_S:,.0f} pairs/s (gym, jacobian, CPU time): {verdict} "
          f"({gym[6]:,.0f}; wall {gym[5]:,.0f}); bytes/transition {gym[8]:.2f} "
          f"(target <= {TARGET_BYTES}, SCOTS about {SCOTS_BYTES})")
    table = ["| model | method | wall min s | wall median s | CPU min s | pairs/s (wall) "
             "| pairs/s (CPU) | transitions | bytes/transition |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    table += [f"| {n} | {m} | {b:.3f} | {md:.3f} | {c:.3f} | {pw:,.0f} | {pc:,.0f} | {t:,} "
              f"| {bt:.2f} |" for n, m, b, md, c, pw, pc, t, bt in rows]
    naive = ["| model | naive us/pair (CPU) | extrapolated CPU s | vectorised CPU min s | ratio "
             "| identical pairs |", "|---|---:|---:|---:|---:|---:|"]
    naive += [f"| {n} | {b['cpu_per_pair'] * 1e6:.0f} | {b['cpu_per_pair'] * b['pairs']:.1f} | "
              f"{next(r[4] for r in rows if r[0] == n and r[1] == 'jacobian'):.3f} | "
              f"{b['ratio']:.0f} | {b['same']} of {NAIVE_PAIRS} |" for n, b in baseline.items()]
    versus = ["| model | method | numpy tapes CPU min s | compiled tapes CPU min s | speed-up "
              "| same relation |", "|---|---|---:|---:|---:|---|"]
    versus += [f"| {n} | {m} | {a:.3f} | {b:.3f} | {r:.2f} | {'yes' if same else 'no'} |"
               for n, m, a, b, r, same in numpy_rows]
    body = f"""## Abstraction build speed

Command (one core: every thread pool pinned to one thread; the script sets the same defaults):

```bash
OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=. \\
    python benchmarks/abstraction_speed.py
```

{CELLS[0]} x {CELLS[1]} cells x 3 input values ({CELLS[0] * CELLS[1] * 3:,} pairs), {REPEATS} builds per row.
The machine is shared and noisy: the minimum is the figure and the median shows the spread.
The build is single-threaded, so its CPU time is what one dedicated core would take; wall
times include waiting for the CPU while other jobs run. Python {platform.python_version()},
numpy {np.__version__}, casadi {ca.__version__}, {platform.machine()}.

{chr(10).join(table)}

Target for the gym car with `jacobian`: at least {TARGET_PAIRS_PER_S:,.0f} pairs/s on one core,
**{verdict}** ({gym[6]:,.0f} by CPU time, {gym[5]:,.0f} by wall time). Target of at most
{TARGET_BYTES} bytes per transition (SCOTS: about {SCOTS_BYTES}): {gym[8]:.2f}.

Baseline, measured in the same process: the `jacobian` abstraction built one pair at a time
in a Python loop over the same verified inclusion functions ({NAIVE_PAIRS} random non-terminal
pairs, CPU time extrapolated to all pairs). "identical pairs" counts the pairs whose successor
set and reward bounds equal the vectorised build's.

{chr(10).join(naive)}

Interval tapes compiled to C (`certq.inclusion.codegen`, the default when a C compiler is present)
against the numpy evaluator (`CERTQ_NATIVE=0`), in the same process, same builds. "same
relation" compares indptr, indices and both reward tables entry for entry; the two evaluators
share every rule and differ only in the libm that computes cos (both results are widened by
{iv.LIBM_ULPS} ulps). The tables above use the compiled tapes, loaded from the kernel cache;
the first build on a machine also compiles them: {first:.2f} s wall for the gym car's
`jacobian` build in a fresh process with an empty cache.

{chr(10).join(versus)}"""
    replace_section("abstraction_speed", body, args.out)
    print(f"\nupdated {args.out}")


if __name__ == "__main__":
    main()
