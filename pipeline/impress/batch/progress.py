"""A progress line for batch runs: tasks done, failed and remaining, redrawn in place on a terminal and
printed at most once a second (plus the last line) when the output is a log file."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Count tasks as they finish and show `label [#####.....] 12/40 done, 1 failed, 27 left, 3.1 s`."""

    def __init__(self, total: int, label: str = "library", stream: TextIO | None = None,
                 enabled: bool = True, width: int = 24, interval: float = 1.0) -> None:
        self.total, self.label, self.width, self.interval = total, label, width, interval
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.done = self.failed = self.skipped = 0
        self.start = time.perf_counter()
        self._last = 0.0
        self._shown: tuple[int, int] | None = None  # (done, failed) of the last line written

    @property
    def remaining(self) -> int:
        return self.total - self.done - self.failed

    def skip(self, n: int = 1) -> None:
        """Tasks found finished by an earlier run (counted as done)."""
        self.skipped += n
        self.done += n

    def update(self, ok: bool = True) -> None:
        if ok:
            self.done += 1
        else:
            self.failed += 1
        self.draw()

    def line(self) -> str:
        frac = (self.done + self.failed) / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        bar = "#" * fill + "." * (self.width - fill)
        skipped = f" ({self.skipped} already done)" if self.skipped else ""
        return (f"{self.label} [{bar}] {self.done}/{self.total} done{skipped}, {self.failed} failed, "
                f"{self.remaining} left, {time.perf_counter() - self.start:.1f} s")

    def draw(self, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not final and not self.tty and now - self._last < self.interval:
            return
        state = (self.done, self.failed)
        if final and not self.tty and state == self._shown:  # a log: the last line already says it
            return
        self._last, self._shown = now, state
        if self.tty:
            self.stream.write("\r" + self.line() + ("\n" if final else ""))
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """A line above the bar (a failure, a note)."""
        if not self.enabled:
            return
        self.stream.write(("\r\x1b[K" if self.tty else "") + text + "\n")
        self.stream.flush()
