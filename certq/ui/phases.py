"""What the command line shows of a long command: a progress bar per phase on a terminal, and
one plain line per phase (and per note, such as a refinement round) when the output is a file
or a pipe (a log keeps every phase and its time, without the bars' carriage returns).

:class:`Phases` is the ``progress=`` factory ``certify`` calls with each phase's label
(abstract, solve or learn, or refine; lipschitz, bounds, reach); the command line names its
own phases (figures, saving) with :meth:`Phases.phase`.
"""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from typing import Callable, Iterator, TextIO

from certq.ui.progress import ProgressBar


class Phases:
    """``phases(label)`` starts a phase and returns its ``(done, total)`` callable. On a
    terminal that is a :class:`ProgressBar`; elsewhere each phase is reported by one line,
    ``certq: <label> ... <seconds> s``, when the next one starts or :meth:`close` is called."""

    def __init__(self, stream: TextIO | None = None, terminal: bool | None = None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.terminal = self.stream.isatty() if terminal is None else terminal
        self._open: tuple[str, float] | None = None

    def __call__(self, label: str) -> Callable[..., None]:
        self.close()
        if self.terminal:
            return ProgressBar(label, stream=self.stream, force=True)
        self._open = (label, time.perf_counter())

        def notes(done: int, total: int, *, note: str | None = None, **_: object) -> None:
            """Off a terminal, a phase's notes (one per refinement round) as lines."""
            if note is not None:
                self.stream.write(f"certq: {label}: {note}\n")
                self.stream.flush()

        return notes

    def close(self) -> None:
        """End the phase under way: its line, with the seconds it took."""
        if self._open is not None:
            label, t0 = self._open
            self.stream.write(f"certq: {label} {time.perf_counter() - t0:.2f} s\n")
            self.stream.flush()
            self._open = None

    @contextmanager
    def phase(self, label: str) -> Iterator[None]:
        """A phase of the command line's own, of one unit of work."""
        bar = self(label)
        bar(0, 1)
        yield
        bar(1, 1)
        self.close()
