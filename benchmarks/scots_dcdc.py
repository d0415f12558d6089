"""SCOTS's DC-DC boost converter, safety: certq's build plus solve beside SCOTS's.

``certq.models.dcdc`` on SCOTS's grid (639,200 cells x 2 modes), the default ``jacobian``
enclosure (the map is affine in the state for each mode: the affine path of
``certq.abstraction.affine`` builds it), then ``solve(abst, 0.5, objective="safety")``. CPU
seconds of this single-threaded process, the least of ``--repeats`` runs; the model is built
once, so the first run pays for the symbolic checks and the tapes and later runs do not (the
first run's figures are printed too). SCOTS runs in the same process's turn, between certq's
runs, when ``CERTQ_SCOTS_BUILD`` names the directory of its binaries (see
``benchmarks/scots_side.py``); else the figures of a quiet machine recorded in issue 16 stand
in, and the output says so. The safe set must contain SCOTS's 593,089 cells.

Run from the repository root (replaces its section of docs/benchmarks.md):

    OMP_NUM_THREADS=1 CERTQ_SCOTS_BUILD=/tmp/scots-build PYTHONPATH=. \\
        python benchmarks/scots_dcdc.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scots_side  # noqa: E402
from doc_section import replace_section  # noqa: E402
from certq.models.dcdc import CELLS, INPUT_VALUES  # noqa: E402

import certq  # noqa: E402

GAMMA = 0.5
RATIO = 0.5  # issue 16: certq's build + solve at most half of SCOTS's
RECORDED = {"build": 0.34, "solve": 0.006, "winning": 593_089}


def certq_run(model: certq.Model) -> dict:
    """One build and one safety solve: CPU seconds and the winning cells."""
    c0 = time.process_time()
    abst = certq.abstract(model, cells=CELLS, input_values=INPUT_VALUES)
    c1 = time.process_time()
    sol = certq.solve(abst, GAMMA, objective="safety")
    c2 = time.process_time()
    return {"build": c1 - c0, "solve": c2 - c1, "total": c2 - c0, "winning": sol.winning,
            "affine": abst.info.get("affine", False), "transitions": abst.n_transitions}


def side_by_side(repeats: int) -> tuple[list[dict], dict | None]:
    """certq's runs and SCOTS's (None without its binary), alternating."""
    model = certq.load_model("dcdc")
    path = scots_side.binary("dcdc")
    ours, theirs = [], []
    for _ in range(repeats):
        ours.append(certq_run(model))
        if path is not None:
            theirs.append(scots_side.run(path))
    if not theirs:
        return ours, None
    best = dict(theirs[-1])
    for key in ("build", "solve", "process"):
        best[key] = min(r[key] for r in theirs)
    best["total"] = min(r["build"] + r["solve"] for r in theirs)
    return ours, best


def summary(ours: list[dict], scots: dict | None) -> dict:
    """The least figures and the checks."""
    best = {key: min(r[key] for r in ours) for key in ("build", "solve", "total")}
    winning = ours[-1]["winning"]
    out = {**best, "first": ours[0], "count": int(winning.sum()), "affine": ours[-1]["affine"],
           "transitions": ours[-1]["transitions"], "measured": scots is not None}
    ref = scots if scots is not None else {**RECORDED,
                                           "total": RECORDED["build"] + RECORDED["solve"]}
    out["scots"] = ref
    out["ratio"] = best["total"] / ref["total"]
    if scots is not None:
        ids = scots_side.to_certq(scots["cells"], CELLS)
        out["missing"] = int(np.count_nonzero(~winning[ids]))
    return out


def section(s: dict, repeats: int) -> str:
    ref = s["scots"]
    source = ("measured in the same run (`CERTQ_SCOTS_BUILD`), SCOTS's own CPU-clock timing "
              "of its abstraction and synthesis" if s["measured"] else
              "**not measured here**: the quiet-machine figures recorded in issue 16")
    contain = (f"contains SCOTS's {ref['winning']:,} cells ({s['missing']} missing)"
               if "missing" in s else f"counts {s['count']:,} cells against SCOTS's "
               f"{ref['winning']:,} (containment: tests/test_dcdc.py)")
    ok = s["ratio"] <= RATIO and s["count"] >= ref["winning"] and s.get("missing", 0) == 0
    f = s["first"]
    first = (f"| certq, first run (symbolic checks, tapes) | {f['build']:.3f} | {f['solve']:.3f} "
             f"| {f['total']:.3f} | |")
    return f"""## SCOTS's DC-DC converter: safety, build plus solve

Command:

```bash
OMP_NUM_THREADS=1 CERTQ_SCOTS_BUILD=/tmp/scots-build PYTHONPATH=. \\
    python benchmarks/scots_dcdc.py
```

639,200 cells x 2 modes, `jacobian` (affine path: {s['affine']}), {s['transitions']:,} stored
transitions, `solve(abst, {GAMMA}, objective="safety")`. CPU seconds, the least of {repeats}
runs; SCOTS: {source}. Python {platform.python_version()}, numpy {np.__version__},
{platform.machine()}.

| | build CPU s | solve CPU s | build + solve CPU s | safe cells |
|---|---:|---:|---:|---:|
| certq | {s['build']:.3f} | {s['solve']:.3f} | {s['total']:.3f} | {s['count']:,} |
{first}
| SCOTS v0.2 | {ref['build']:.3f} | {ref['solve']:.3f} | {ref['total']:.3f} | {ref['winning']:,} |

certq / SCOTS, build plus solve: **{s['ratio']:.2f}** (issue 16 asks for at most {RATIO});
certq's safe set {contain}: **{'met' if ok else 'not met'}**."""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    ours, scots = side_by_side(args.repeats)
    s = summary(ours, scots)
    ref = s["scots"]
    print(f"certq  build {s['build']:.3f} s, solve {s['solve']:.3f} s, total {s['total']:.3f} s "
          f"CPU (first run {s['first']['total']:.3f} s); {s['count']:,} safe cells; affine "
          f"path: {s['affine']}")
    how = "measured side by side" if s["measured"] else \
        "recorded in issue 16, not measured: set CERTQ_SCOTS_BUILD"
    print(f"SCOTS  build {ref['build']:.3f} s, solve {ref['solve']:.3f} s, total "
          f"{ref['total']:.3f} s ({how}); {ref['winning']:,} winning cells")
    print(f"ratio certq / SCOTS: build {s['build'] / ref['build']:.2f}, solve "
          f"{s['solve'] / ref['solve']:.1f}, total {s['ratio']:.2f} (target <= {RATIO})")
    if "missing" in s:
        print(f"SCOTS's winning cells missing from certq's safe set: {s['missing']}")
    replace_section("scots_dcdc", section(s, args.repeats))
    print("updated docs/benchmarks.md")


if __name__ == "__main__":
    main()
