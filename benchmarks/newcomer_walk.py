"""A newcomer's walk: ``certq certify NAME`` on defaults for every bundled model, as on a new
machine, with its time and what it certifies.

Each model runs in a fresh process with an empty kernel cache (``CERTQ_CACHE`` a new folder),
so the times include compiling the model's tapes, as a first run on a new machine does;
``--warm`` keeps one cache across the models and runs each twice, timing the second. Figures:
the wall seconds and the CPU seconds of the child (user plus system, ``resource.getrusage``),
and, read from the certificate folder, the share of the state box certified (reach or safety)
and the worst certified steps to the goal.

Run from the repository root (replaces the walk's section of docs/quickstart.md):

    PYTHONPATH=. python benchmarks/newcomer_walk.py
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from doc_section import DOCS, replace_section

from certq.model import find_model, list_models
from certq.ui.spec import describe_defaults

LIMIT = 30.0
"""Seconds a default run may take on a 2-core machine."""


def run(name: str, folder: Path, cache: Path) -> tuple[float, float]:
    """Wall and CPU seconds of ``certq certify name`` into ``folder``."""
    env = dict(os.environ, CERTQ_CACHE=str(cache))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "certq", "certify", name, "--out", str(folder),
                    "--quiet"], env=env, check=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def certified(folder: Path) -> str:
    """What the certificate certifies, in a few words."""
    cert = json.loads((folder / "certificate.json").read_text())
    share = f"{100 * cert['winning_share']:.1f}%"
    reach = cert["reach"]
    if cert["objective"] == "safety":
        return f"{share} kept safe"
    k = cert["abstraction"]["steps_per_transition"]
    per = "" if k == 1 else f" ({k} per transition)"
    return f"{share} reach the goal, in at most {reach['max_steps']:.0f} steps{per}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warm", action="store_true", help="time a second run, caches warm")
    parser.add_argument("--no-docs", action="store_true", help="print only")
    args = parser.parse_args()
    rows = ["| model | defaults | wall s | CPU s | certifies |", "|---|---|---|---|---|"]
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for name, _ in list_models():
            cache = Path(tmp) / ("cache" if args.warm else f"cache-{name}")
            folder = Path(tmp) / name
            if args.warm:
                run(name, folder, cache)
            wall, cpu = run(name, folder, cache)
            worst = max(worst, wall)
            defaults = describe_defaults(find_model(name).defaults)
            rows.append(f"| `certq certify {name}` | {defaults} | {wall:.1f} | {cpu:.1f} | "
                        f"{certified(folder)} |")
            print(rows[-1], flush=True)
    caches = "warm caches (second run)" if args.warm else "an empty kernel cache per model"
    verdict = "every run within" if worst <= LIMIT else "NOT every run within"
    body = "\n".join([
        f"Measured with `PYTHONPATH=. python benchmarks/newcomer_walk.py"
        f"{' --warm' if args.warm else ''}` on {time.strftime('%Y-%m-%d')}, {caches}, on a "
        f"2-core machine: {verdict} {LIMIT:.0f} s (longest {worst:.1f} s).", "", *rows])
    print(body)
    if not args.no_docs:
        replace_section("newcomer_walk", body, DOCS / "quickstart.md")


if __name__ == "__main__":
    main()
