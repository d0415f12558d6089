"""Tightness of the abstraction methods on the mountain cars: mean successors per pair.

For each grid and method, the mean number of stored successors (cells plus the OUTSIDE and
GOAL pseudo-successors) over the non-terminal (cell, input) pairs, against a lower bound that
every sound method must reach: the distinct successors hit by 64 uniform samples per cell.
The paper's printed constants (L_fx, L_fu) = (1.0025, 0.001) are built as well; the column
"misses" counts the sampled transitions their ball leaves out.

Run from the repository root (writes docs/tightness.md):

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/tightness.py
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import certq
from certq import Abstraction, Model
from certq.model.catalog import load_model

GRIDS = (40, 80, 160)
VALUES = [[-1.0], [0.0], [1.0]]
SAMPLES_PER_CELL = 64
PAPER_CONSTANTS = (1.0025, 0.001)
ACCEPT_RATIO = 1.25
# Reference figures for the paper car, 3 input values: paper ball, per-dimension Jacobian,
# distinct cells hit by 64 samples per cell (cells only; the last is a floor for any sound method).
REFERENCE = {40: (24.9, 4.29, 3.58), 160: (26.8, 4.31, 3.65)}
COLUMNS = certq.METHODS + ("paper constants",)


def mean_successors(abst: Abstraction) -> tuple[float, float]:
    """Stored successors per non-terminal pair: all of them, and the cells only (without the
    OUTSIDE and GOAL pseudo-successors, as the reference figures count)."""
    live = ~np.repeat(abst.terminal, abst.n_inputs)
    pair = np.repeat(np.arange(abst.n_pairs), np.diff(abst.indptr))
    cells = np.bincount(pair[abst.indices < abst.n_cells], minlength=abst.n_pairs)
    return float(np.diff(abst.indptr)[live].mean()), float(cells[live].mean())


def sampled_transitions(model: Model, abst: Abstraction, per_cell: int,
                        rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(pair, successor index) of ``per_cell`` uniform samples in every non-terminal cell, for
    every input value; beyond the box the index is GOAL (n_cells + 1) in the goal, else
    OUTSIDE (n_cells)."""
    cells = np.repeat(np.flatnonzero(~abst.terminal), per_cell)
    lo, hi = abst.cell_bounds(cells)
    X = np.repeat(lo + rng.random(lo.shape) * (hi - lo), abst.n_inputs, axis=0)
    a = np.tile(np.arange(abst.n_inputs), cells.size)
    Y = model.step(X, abst.input_bounds(a)[0])
    succ = abst.cell_of(Y)
    beyond = succ < 0
    succ[beyond] = np.where(model.in_goal(Y[beyond]), abst.n_cells + 1, abst.n_cells)
    return np.repeat(cells, abst.n_inputs) * abst.n_inputs + a, succ


def distinct(abst: Abstraction, pair: np.ndarray, succ: np.ndarray) -> np.ndarray:
    """The distinct (pair, successor) keys, pair * (n_cells + 2) + successor, sorted."""
    return np.unique(pair * (abst.n_cells + 2) + succ)


def misses(abst: Abstraction, keys: np.ndarray) -> tuple[int, int]:
    """How many sampled keys the relation does not store, and in how many pairs."""
    width = abst.n_cells + 2
    pair = np.repeat(np.arange(abst.n_pairs, dtype=np.int64), np.diff(abst.indptr))
    stored = np.sort(pair * width + abst.indices)
    i = np.minimum(np.searchsorted(stored, keys), stored.size - 1)
    missed = keys[stored[i] != keys]
    return int(missed.size), int(np.unique(missed // width).size)


def measure(model: Model, cells: int, rng: np.random.Generator) -> dict:
    """One row of the table: every column, the sampled lower bound and the paper misses."""
    row: dict = {}
    for method in COLUMNS:
        kw = {"enclosure": "lipschitz", "lipschitz": PAPER_CONSTANTS} \
            if method == "paper constants" else {"enclosure": method}
        abst = certq.abstract(model, cells=(cells, cells), input_values=VALUES, **kw)
        row[method], row[method, "cells"] = mean_successors(abst)
        row[method, "outside"] = int(np.sum(~abst.enabled & ~abst.terminal[:, None]))
        if method == "paper constants":
            keys = distinct(abst, *sampled_transitions(model, abst, SAMPLES_PER_CELL, rng))
            n_live = int((~abst.terminal).sum()) * abst.n_inputs
            row["lower bound"] = keys.size / n_live
            row["lower bound", "cells"] = int((keys % (abst.n_cells + 2) < abst.n_cells).sum()) \
                / n_live
            row["misses"] = misses(abst, keys)
            row["sampled"] = keys.size
        if method == "lipschitz":
            row["constants"] = abst.lipschitz
    row["ratio"] = row["jacobian"] / row["lower bound"]
    return row


def markdown_table(rows: dict[int, dict]) -> str:
    head = ["cells", *COLUMNS, f"lower bound ({SAMPLES_PER_CELL} samples/cell)",
            "jacobian / lower bound", "paper-constant misses (pairs)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * 9) + "|"]
    for cells, r in rows.items():
        missed, pairs = r["misses"]
        lines.append("| " + " | ".join(
            [f"{cells} x {cells}", *(f"{r[c]:.2f}" for c in COLUMNS), f"{r['lower bound']:.2f}",
             f"{r['ratio']:.3f}", f"{missed} of {r['sampled']} ({pairs})"]) + " |")
    return "\n".join(lines)


def reference_table(rows: dict[int, dict]) -> str:
    """The reference figures against certq's, both counting cells only."""
    lines = ["| cells | paper ball: reference / certq | per-dimension Jacobian: reference / certq "
             "| samples: reference / certq |", "|---|---:|---:|---:|"]
    for cells, (ball, jac, samples) in REFERENCE.items():
        r = rows[cells]
        lines.append(f"| {cells} x {cells} | {ball} / {r['paper constants', 'cells']:.2f} | "
                     f"{jac} / {r['jacobian', 'cells']:.2f} | "
                     f"{samples} / {r['lower bound', 'cells']:.2f} |")
    return "\n".join(lines)


DOC = """# Tightness of the abstraction methods

Generated in {seconds:.0f} s by

```bash
{command}
```

Each number is the mean count of stored successors per non-terminal (cell, input) pair, the
OUTSIDE and GOAL pseudo-successors included: what the Bellman sweep reads and what `n_transitions` counts. The inputs are the 3
values -1, 0, 1. The lower bound is the mean number of distinct successors (cells, OUTSIDE,
GOAL) hit by {per_cell} samples drawn uniformly in each cell with the same inputs: every sound
abstraction stores at least these, so `jacobian / lower bound` says how far the default method
is from the best possible (acceptance: at most {accept}). "paper constants" is the paper's ball
built with its printed constants (L_fx, L_fu) = (1.0025, 0.001); the last column counts the
sampled transitions that ball leaves out, and the pairs they belong to.

## Paper mountain car (Eq. 40)

{paper}

Constants certq bounds for `enclosure="lipschitz"`: L_fx = {paper_lfx:.4f}, L_fu = {paper_lfu:.4f}.

## Gymnasium mountain car (clipped, inelastic left wall)

{gym}

Constants certq bounds for `enclosure="lipschitz"`: L_fx = {gym_lfx:.4f}, L_fu = {gym_lfu:.4f}.

## Against the reference figures

The reference figures count cells only, without pseudo-successors; certq's figures below do
the same.

{reference}

The anchor's per-dimension figures (4.29, 4.31) are reproduced exactly by radii built from
sup |df_i/dx_j| over the whole state box. certq bounds the Jacobian cell by cell, so the cos
term's slope shrinks with the cell and certq stores fewer successors on fine grids.

## Findings

* **The paper's constants are unsound.** The first row of the map is x1' = x1 + x2, so
  ||df/dx||_inf = 2, not 1.0025. The image of a cell spans h1 + h2 either side of the centre's
  image in position (h the half widths), more than the ball's 1.0025 eta + 0.001 mu with
  eta = h1. The misses above ({paper_misses} sampled transitions on the three grids) are real
  transitions that the paper's abstraction leaves out, so Theorem 3 fails for it.
  `tests/test_soundness.py::test_paper_lipschitz_constants_miss_transitions` finds them on each
  grid, and shows that the constants certq bounds itself (L_fx = {paper_lfx:.4f}) miss none.
* **Sound constants make the ball looser.** With L_fx = {paper_lfx:.4f} the radius doubles. The
  one scalar eta is the position half width, {aspect:.1f} times the velocity one, so at
  {big} x {big} the ball spans about {ball_cells:.0f} velocity cells. It stores
  {sound_ball:.1f} successors per pair, {over_paper:.1f} times the unsound paper ball and
  {over_lower:.0f} times the lower bound. The paper ball's smaller sets come from the wrong
  constant, not from the method. `local-lipschitz` does not help on the paper car: its rows
  have the constant entries 1, 1, so the local and global norms are the same.
* **Per-dimension radii are close to the best possible.** `jacobian / lower bound` is at most
  {worst_ratio:.3f} over both variants and all grids, and falls as the grid is refined
  ({paper_ratios} on the paper car). At {big} x {big}, `interval` ({interval_big:.2f}) and
  `hybrid` ({hybrid_big:.2f}) store slightly fewer successors than `jacobian`
  ({jacobian_big:.2f}) on the paper car.
* **Clipping and the mean-value box.** The gym map clips position and velocity, so it never
  leaves the state box, but a box centred on the clipped image can reach past a wall. Its tape
  may jump (the inelastic wall), so certq computes the interval image anyway and `jacobian`
  intersects its box with it: at {big} x {big} it stores OUTSIDE for {gym_out_jac} gym pairs
  ({gym_out_hyb} for `hybrid`). The ball methods are left as the paper defines them.
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/tightness.md"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    t0 = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    tables, constants = {}, {}
    for name in ("mountain_car", "mountain_car_gym"):
        model = load_model(name)
        rows = {cells: measure(model, cells, rng) for cells in GRIDS}
        tables[name] = rows
        constants[name] = rows[GRIDS[0]]["constants"]
        print(f"\n{name}: mean successors per (cell, input), 3 input values")
        print(markdown_table(rows))
        for cells, r in rows.items():
            verdict = "ok" if r["ratio"] <= ACCEPT_RATIO else "OVER"
            print(f"  {cells} x {cells}: jacobian / lower bound = {r['ratio']:.3f} ({verdict})")
    paper = tables["mountain_car"]
    print("\nAgainst the reference figures:")
    print(reference_table(paper))
    big = paper[GRIDS[-1]]
    lfx = constants["mountain_car"][0]
    aspect = (1.8 / GRIDS[-1]) / (0.14 / GRIDS[-1])
    text = DOC.format(
        command="OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/tightness.py",
        seconds=time.perf_counter() - t0, per_cell=SAMPLES_PER_CELL, accept=ACCEPT_RATIO,
        paper=markdown_table(paper), gym=markdown_table(tables["mountain_car_gym"]),
        reference=reference_table(paper), paper_lfx=lfx, paper_lfu=constants["mountain_car"][1],
        gym_lfx=constants["mountain_car_gym"][0], gym_lfu=constants["mountain_car_gym"][1],
        paper_misses=sum(r["misses"][0] for r in paper.values()), aspect=aspect,
        big=GRIDS[-1], ball_cells=lfx * aspect + 1, sound_ball=big["lipschitz"],
        over_paper=big["lipschitz"] / big["paper constants"],
        over_lower=big["lipschitz"] / big["lower bound"],
        worst_ratio=max(r["ratio"] for rows in tables.values() for r in rows.values()),
        paper_ratios=", ".join(f"{r['ratio']:.3f}" for r in paper.values()),
        interval_big=big["interval"], hybrid_big=big["hybrid"], jacobian_big=big["jacobian"],
        gym_out_jac=tables["mountain_car_gym"][GRIDS[-1]]["jacobian", "outside"],
        gym_out_hyb=tables["mountain_car_gym"][GRIDS[-1]]["hybrid", "outside"])
    args.out.write_text(text)
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
