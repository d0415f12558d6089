"""A one-line progress bar on stderr, for the ``progress=`` argument of long certq calls.

``certq.abstract(model, ..., progress=ProgressBar("abstract"))`` and ``certq.learn(...,
progress=ProgressBar("learn"))`` call it as ``bar(done, total)``. It draws only on a terminal
(piped or logged output stays clean) unless ``force=True``; ``quiet=True`` silences it always.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """``bar(done, total)`` redraws ``label [#####.....]  50% 5/10`` at most every ``interval``
    seconds, and always at the end, where it ends the line."""

    def __init__(self, label: str = "", *, quiet: bool = False, force: bool = False,
                 stream: TextIO | None = None, width: int = 30, interval: float = 0.1) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.enabled = not quiet and (force or self.stream.isatty())
        self.label = label
        self.width = width
        self.interval = interval
        self._last = -float("inf")

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        finished = done >= total
        if not finished and now - self._last < self.interval:
            return
        self._last = now
        share = min(done / total, 1.0) if total > 0 else 1.0
        filled = int(share * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        prefix = f"{self.label} " if self.label else ""
        self.stream.write(f"\r{prefix}[{bar}] {share:4.0%} {done}/{total}")
        if finished:
            self.stream.write("\n")
        self.stream.flush()
