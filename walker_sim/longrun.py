"""Long work on the command line: progress on stderr, a clean Ctrl-C, bounded inputs. ROS-free.

One helper for every long CLI (``walker simulate``/``trials``, ``walker-postprocess``, ``walker-stability``,
``walker-bag``):

* :class:`Progress`: a progress line on stderr that appears only once a task has run for ``delay`` s. On a
  terminal it redraws one line (``\\r``); elsewhere (``force=True``) it prints a line at most every 2 s;
  ``enabled=False`` silences it.
* :func:`run_cli`: runs a command's body with SIGINT turned into a request (:class:`Interrupt`): loops that
  poll ``interrupt.requested`` stop at their next check and report what they have; a second Ctrl-C (or
  work that does not poll) raises KeyboardInterrupt, which ends the command with one line instead of a
  traceback. Either way the exit status is 130 (128 + SIGINT), the shell's convention.
* :func:`bounded_float`: an argparse type for a number within limits (bad input: argparse's one-line error,
  exit 2).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from types import FrameType
from typing import Any, TextIO

INTERRUPTED = 130  # exit status after Ctrl-C (128 + SIGINT)


class Progress:
    def __init__(
        self,
        label: str,
        total: float | None = None,
        unit: str = "",
        *,
        enabled: bool | None = None,
        force: bool = False,
        stream: TextIO | None = None,
        delay: float = 1.0,
    ):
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

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Interrupt:
    """Ctrl-C as a request: the first SIGINT sets :attr:`requested`, the second raises KeyboardInterrupt."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Callable[[int, FrameType | None], Any] | int | None = None
        self._installed = False

    def _handler(self, signum: int, frame: object) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        sys.stderr.write("\ninterrupted: finishing the current piece of work (Ctrl-C again to stop at once)\n")
        sys.stderr.flush()

    def __enter__(self) -> Interrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False

    def __call__(self) -> bool:
        """(a ``stop`` callback) True once Ctrl-C was pressed."""
        return self.requested


def run_cli(prog: str, body: Callable[[Interrupt], int | None], *, polls: bool = True) -> int:
    """``body(interrupt)``'s exit status, or 130 after Ctrl-C (``prog: interrupted ...`` on stderr, no
    traceback). A body that polls the interrupt (``polls``) prints its partial results itself before
    returning; for one that does not (``polls=False``) the first Ctrl-C is a KeyboardInterrupt at once."""
    interrupt = Interrupt()
    try:
        if not polls:
            return int(body(interrupt) or 0)
        with interrupt:
            code = body(interrupt)
    except KeyboardInterrupt:
        sys.stderr.write(f"{prog}: interrupted (Ctrl-C); results so far, if any, are above\n")
        sys.stderr.flush()
        return INTERRUPTED
    if interrupt.requested:
        sys.stderr.write(f"{prog}: interrupted (Ctrl-C)\n")
        return INTERRUPTED
    return int(code or 0)


def bounded_float(low: float, high: float, unit: str = "", *, low_open: bool = True) -> Callable[[str], float]:
    """argparse ``type=``: a finite number in (low, high] (or [low, high]); else a one-line error."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        ok = math.isfinite(value) and (value > low if low_open else value >= low) and value <= high
        if not ok:
            bracket = "(" if low_open else "["
            raise argparse.ArgumentTypeError(
                f"must be in {bracket}{low:g}, {high:g}]{(' ' + unit) if unit else ''}, got {text}"
            )
        return value

    return parse


def warn_renamed(prog: str, argv: Sequence[str], renamed: Mapping[str, str]) -> None:
    """One warning line for each old option name in ``argv`` (the old names are still accepted, for one
    release; the vocabulary is in docs/architecture.md, "Names")."""
    for arg in argv:
        name = arg.split("=", 1)[0]
        if name in renamed:
            print(f"{prog}: warning: {name} is deprecated, use {renamed[name]}", file=sys.stderr)
