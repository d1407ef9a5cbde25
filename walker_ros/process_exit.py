"""How a node process ends: :func:`exit_now` (used by :func:`walker_ros.param_table.launch` and the node
modules' ``__main__``)."""

from __future__ import annotations

import os
import sys


def exit_now(code: int) -> None:
    """End the node process with ``code`` at once, after flushing its output: a node has closed everything it
    owns in ``shutdown()``, and the interpreter's own teardown of the numba/LLVM, DDS and numpy modules took
    about 1 s more (measured on the 2-core VM), too long for a Ctrl-C under ``ros2 launch``."""
    import logging

    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # pragma: no cover - closed
            pass
    os._exit(int(code))
