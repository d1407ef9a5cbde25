"""The emulated rig's clocks: :class:`RealClock` paces ``task_read`` in real time like the board's hardware
clock; :class:`VirtualClock` jumps instead of sleeping, for fast tests. The rig's time starts at 0 when it
is first read (the DAQ's first attempt to open the board), so scenario phases and fault times count from
there.
"""

from __future__ import annotations

import math
import threading
import time


# --- clocks --------------------------------------------------------------------------------------
class RealClock:
    """Seconds since the first reading (the DAQ's first open of the board), paced by the wall clock."""

    def __init__(self) -> None:
        self._t0: float | None = None

    def now(self) -> float:
        if self._t0 is None:
            self._t0 = time.monotonic()
        return time.monotonic() - self._t0

    def sleep_until(self, t: float) -> None:
        delay = t - self.now()
        if delay > 0:
            time.sleep(delay)


class VirtualClock:
    """A clock that jumps to the time a reader waits for (fast, deterministic tests).

    ``hold_at(t)``: waits for a time after ``t`` block until the limit is raised (``hold_at`` again or
    ``release()``), so that a test can act at a known rig time however the threads are scheduled.
    """

    def __init__(self, start: float = 0.0, hold: float = math.inf) -> None:
        self._t = float(start)
        self._limit = float(hold)
        self._cond = threading.Condition()

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        with self._cond:
            while float(t) > self._limit:
                self._t = max(self._t, self._limit)
                self._cond.notify_all()
                self._cond.wait(0.5)
            self._t = max(self._t, float(t))
            self._cond.notify_all()

    def advance(self, dt: float) -> None:
        self.sleep_until(self._t + float(dt))

    def hold_at(self, t: float) -> None:
        with self._cond:
            self._limit = float(t)
            self._cond.notify_all()

    def release(self) -> None:
        self.hold_at(math.inf)

    def wait_held(self, timeout: float = 30.0) -> bool:
        """Wait until a reader is blocked at the hold time (True) or ``timeout`` s passed (False)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._t < self._limit:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(min(remaining, 0.1))
        return True
