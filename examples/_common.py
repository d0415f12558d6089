"""Shared helpers of the example scripts: options, progress lines, tables and figures."""

from __future__ import annotations

import argparse
import csv
import time
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

THREE = np.array([[-1.0], [0.0], [1.0]])
DEFAULT_OUT = Path("docs/img/results")
_START = time.perf_counter()


def parser(doc: str) -> argparse.ArgumentParser:
    """An argument parser with --out and --seed; the description is the docstring's first line."""
    p = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder for figures and tables")
    p.add_argument("--seed", type=int, default=0, help="seed of learning and sampling")
    return p


def log(message: str) -> None:
    """Print a progress line with the seconds since the script started."""
    print(f"[{time.perf_counter() - _START:7.1f} s] {message}", flush=True)


def values(n: int) -> np.ndarray:
    """n input values evenly spaced in [-1, 1], shape (n, 1)."""
    return np.linspace(-1.0, 1.0, n)[:, None]


def fmt(x: object) -> str:
    """A table entry: floats with 4 significant digits, the rest as str."""
    if isinstance(x, (float, np.floating)):
        return f"{float(x):.4g}"
    return str(x)


def write_table(out: Path, name: str, header: Sequence[str], rows: Sequence[Sequence]) -> str:
    """Write ``name``.csv and ``name``.md under ``out``; return the Markdown text."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / f"{name}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([[fmt(x) for x in r] for r in rows])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(x) for x in r) + " |" for r in rows]
    text = "\n".join(lines) + "\n"
    (out / f"{name}.md").write_text(text)
    log(f"wrote {out / name}.md and .csv")
    return text


def save(fig: plt.Figure, out: Path, name: str) -> Path:
    """Save a figure as ``out``/``name``.png and close it."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    log(f"wrote {path}")
    return path
