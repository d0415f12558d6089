"""A one-line progress bar on stderr, for the ``progress=`` argument of long certq calls.

``certq.abstract(model, ..., progress=ProgressBar("abstract"))`` and ``certq.learn(...,
progress=ProgressBar("learn"))`` call it as ``bar(done, total)``; ``certq.solve`` adds the
residual and the tolerance it iterates to (``bar(done, total, residual=r, tol=t)``), which the
bar shows with the time left at the rate the residual fell so far; ``note=`` (the refinement
rounds of ``certq.certify(refine=...)``) writes a line of its own. It draws only on a terminal
(piped or logged output stays clean) unless ``force=True``; ``quiet=True`` silences it always.
"""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO


class ProgressBar:
    """``bar(done, total)`` redraws ``label [#####.....]  50% 5/10`` at most every ``interval``
    seconds, and always at the end, where it ends the line. Given ``residual`` and ``tol``, it
    draws ``label [###.......] residual 3.2e-04 -> 1e-09, ~12 s left`` instead: ``total`` is
    then the caller's estimate of the sweeps needed, and the time left extrapolates the seconds
    per decade of residual seen since the first call."""

    def __init__(self, label: str = "", *, quiet: bool = False, force: bool = False,
                 stream: TextIO | None = None, width: int = 30, interval: float = 0.1) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.enabled = not quiet and (force or self.stream.isatty())
        self.label = label
        self.width = width
        self.interval = interval
        self._last = -float("inf")
        self._first: tuple[float, float] | None = None  # (time, residual) of the first call

    def __call__(self, done: int, total: int, *, residual: float | None = None,
                 tol: float | None = None, note: str | None = None) -> None:
        if not self.enabled:
            return
        if note is not None:  # a line of its own, e.g. one per refinement round
            self.stream.write(f"\r{self.label + ': ' if self.label else ''}{note:<60}\n")
            self.stream.flush()
            return
        now = time.monotonic()
        if residual is not None and self._first is None:
            self._first = (now, residual)
        finished = done >= total
        if not finished and now - self._last < self.interval:
            return
        self._last = now
        share = min(done / total, 1.0) if total > 0 else 1.0
        filled = int(share * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        prefix = f"{self.label} " if self.label else ""
        tail = f"{share:4.0%} {done}/{total}" if residual is None else \
            self._residual(now, residual, tol, finished)
        self.stream.write(f"\r{prefix}[{bar}] {tail}")
        if finished:
            self.stream.write("\n")
        self.stream.flush()

    def _residual(self, now: float, residual: float, tol: float | None, finished: bool) -> str:
        """``residual 3.2e-04 -> 1e-09, ~12 s left`` (the target and the time left where known;
        padded, so that a shorter line covers a longer one)."""
        text = f"residual {residual:.1e}" + ("" if tol is None else f" -> {tol:.0e}")
        left = None if finished or tol is None else seconds_left(self._first, now, residual,
                                                                 tol)
        if left is not None:
            text += f", ~{left:.0f} s left"
        return f"{text:<44}"


def seconds_left(first: tuple[float, float] | None, now: float, residual: float,
                 tol: float) -> float | None:
    """The seconds until ``residual`` reaches ``tol`` at the rate log(residual) fell since
    ``first`` = (time, residual); None before it has fallen."""
    if first is None or not (0 < tol < residual < first[1]) or not math.isfinite(first[1]):
        return None
    per_decade = (now - first[0]) / math.log10(first[1] / residual)
    return per_decade * math.log10(residual / tol)
