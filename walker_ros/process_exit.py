"""How a node process ends: :func:`exit_now` (used by :func:`walker_ros.param_table.launch` and the node
modules' ``__main__``), and :func:`exit_deadline`, the bound on the DDS teardown."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

TEARDOWN_DEADLINE_S = 1.0  # s: DDS teardown normally takes 5-50 ms; a node stops within 2 s of a signal

# <signal.h>, <time.h> (Linux, glibc): timer_create with SIGEV_THREAD runs sigev_notify_function(sigev_value) in a
# thread of glibc's own, which needs no Python and no GIL
_SIGEV_THREAD = 2
_CLOCK_MONOTONIC = 1


class _Sigevent(ctypes.Structure):
    _fields_ = [
        ("sigev_value", ctypes.c_void_p),  # union sigval: the notify function's one argument
        ("sigev_signo", ctypes.c_int),
        ("sigev_notify", ctypes.c_int),
        ("sigev_notify_function", ctypes.c_void_p),
        ("sigev_notify_attributes", ctypes.c_void_p),
        ("_pad", ctypes.c_int * 8),  # to sizeof(struct sigevent) = 64
    ]


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


def exit_now(code: int) -> None:
    """End the node process with ``code`` at once, after flushing its output: a node has closed everything it
    owns in ``shutdown()``, and the interpreter's own teardown of the numba/LLVM, DDS and numpy modules took
    about 1 s more (measured on the 2-core VM), too long for a Ctrl-C under ``ros2 launch``."""
    import logging

    logging.shutdown()
    _flush()
    os._exit(int(code))


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # pragma: no cover - closed
            pass


def _libc() -> ctypes.CDLL | None:
    for name in (None, ctypes.util.find_library("rt")):  # glibc >= 2.34 has the timers in libc itself
        try:
            lib = ctypes.CDLL(name)
            if all(hasattr(lib, f) for f in ("timer_create", "timer_settime", "timer_delete", "_exit", "warnx")):
                return lib
        except OSError:  # pragma: no cover
            continue
    return None  # pragma: no cover - not glibc: no deadline


def _arm(lib: ctypes.CDLL, function: str, argument: int | bytes, seconds: float) -> ctypes.c_void_p | None:
    """A one-shot POSIX timer that calls ``function(argument)`` of libc in a new native thread."""
    event = _Sigevent()
    event.sigev_notify = _SIGEV_THREAD
    event.sigev_value = (
        ctypes.cast(ctypes.c_char_p(argument), ctypes.c_void_p) if isinstance(argument, bytes) else argument
    )
    event.sigev_notify_function = ctypes.cast(getattr(lib, function), ctypes.c_void_p)
    timer = ctypes.c_void_p()
    if lib.timer_create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        return None  # pragma: no cover - out of timers: the teardown runs unbounded, as without a deadline
    whole = int(seconds)
    spec = _Itimerspec(_Timespec(0, 0), _Timespec(whole, int((seconds - whole) * 1e9)))
    lib.timer_settime(timer, 0, ctypes.byref(spec), None)
    return timer


@contextmanager
def exit_deadline(code: int, what: str, seconds: float = TEARDOWN_DEADLINE_S) -> Iterator[None]:
    """If the block has not ended after ``seconds``, write one line about ``what`` to stderr and end the process
    with ``code``, even when the block is stuck in C code that holds the GIL.

    For the DDS teardown (``destroy_node``, ``rclpy.shutdown``) after the node has closed everything it owns:
    Fast DDS 3.2 can deadlock there (a DataReader's deletion waits on a timer that a receive thread, removing a
    remote writer, holds; about once in 1100 stops of a whole graph). No Python thread runs while it is stuck, so
    the bound is a POSIX timer whose expiry glibc hands to a native thread: ``warnx`` writes the line, and
    ``_exit`` ends the process 20 ms later. The node's peers then drop its endpoints after the participant's
    lease instead of at once. Elsewhere than glibc the block runs unbounded."""
    lib = _libc()
    if lib is None:  # pragma: no cover
        yield
        return
    _flush()  # what Python has written so far reaches the terminal before a native _exit
    # (warnx takes a format, so a "%" is doubled; the buffer outlives the timers: it is kept in this frame)
    line = (what.replace("%", "%%") + f" did not end within {seconds:g} s; ending the process (status {code})").encode()
    timers = [_arm(lib, "warnx", line, seconds), _arm(lib, "_exit", int(code), seconds + 0.02)]
    try:
        yield
    finally:
        for timer in timers:
            if timer is not None:
                lib.timer_delete(timer)
