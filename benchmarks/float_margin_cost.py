"""What the float margin costs in tightness: transitions with and without it, same grids.

Every mean-value radius is widened by a bound on the tape's rounding error so that the
enclosures hold ``Model.step`` as well as the real map (docs/theory.md, section 12). This builds
each bundled model (200 cells per axis in 2-D, 40 in 3-D, 3 input cells; SCOTS's vehicle on
its grid with its 49 input values) with the margin, and again in the same process with the
margin replaced by zero (the real map's boxes, as before the margin existed), and prints the
transitions of both and their ratio. The margin-free build is a baseline only: it is not sound
for the float map.

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/float_margin_cost.py
"""

from __future__ import annotations

import numpy as np

import certq
from certq.abstraction import enclosures
from certq.model import catalog
from certq.models.scots_vehicle import CELLS, INPUT_VALUES

METHODS = ("jacobian", "hybrid", "local-lipschitz")


def transitions(name: str, method: str) -> int:
    model = catalog.load_model(name)
    grid = dict(cells=CELLS, input_values=INPUT_VALUES) if name == "scots_vehicle" else \
        dict(cells=200 if model.n <= 2 else 40, inputs=3)
    return certq.abstract(model, enclosure=method, **grid).n_transitions


def main() -> None:
    with_margin = enclosures._float_margins
    print("| model | method | with the margin | without | ratio |")
    print("|---|---|---:|---:|---:|")
    for name, _ in catalog.list_models():
        for method in METHODS[:1] if name == "scots_vehicle" else METHODS:
            enclosures._float_margins = with_margin
            sound = transitions(name, method)
            enclosures._float_margins = lambda model, rows, inputs: [np.zeros(())] * model.n
            bare = transitions(name, method)
            print(f"| {name} | {method} | {sound:,} | {bare:,} | {sound / bare:.4f} |",
                  flush=True)
    enclosures._float_margins = with_margin


if __name__ == "__main__":
    main()
