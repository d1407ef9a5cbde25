"""A small progress bar on stderr for the bag tools: it appears only once a task has run for 1 s.

On a terminal it redraws one line (``\\r``); elsewhere (``force=True``, e.g. ``--progress`` in a log) it
prints a line at most every 2 s. ``enabled=False`` (``--no-progress``) silences it.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    def __init__(self, label: str, total: float | None = None, unit: str = "", *, enabled: bool | None = None,
                 force: bool = False, stream: TextIO | None = None, delay: float = 1.0):
        self.label = label
        self.total = total
        self.unit = unit
        self.stream = stream or sys.stderr
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = (tty or force) if enabled is None else (enabled and (tty or force))
        self.tty = tty
        self.start = time.monotonic()
        self.delay = delay
        self._last = 0.0
        self._shown = False
        self.value = 0.0

    def update(self, value: float) -> None:
        self.value = value
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.start < self.delay or now - self._last < (0.1 if self.tty else 2.0):
            return
        self._last = now
        self._draw(now)

    def advance(self, n: float = 1) -> None:
        self.update(self.value + n)

    def _draw(self, now: float, final: bool = False) -> None:
        elapsed = now - self.start
        if self.total:
            frac = min(1.0, self.value / self.total)
            width = 30
            bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
            eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
            text = f"{self.label} [{bar}] {100 * frac:5.1f}% {elapsed:6.1f} s"
            if not final and frac > 0:
                text += f" (eta {eta:.0f} s)"
        else:
            text = f"{self.label}: {self.value:,.0f}{(' ' + self.unit) if self.unit else ''} {elapsed:6.1f} s"
        self._shown = True
        self.stream.write(("\r" + text + "\x1b[K") if self.tty else (text + "\n"))
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self._shown:
            self._draw(time.monotonic(), final=True)
            if self.tty:
                self.stream.write("\n")
            self.stream.flush()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
