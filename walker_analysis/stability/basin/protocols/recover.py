"""Lost-edge recovery (not in the thesis): when the finest arm's sweeps find no edge round the last point, it
sits on a sliver thinner than the sweep's steps. It is dropped (2^(k-1) points at the k-th loss in a row, reset
after 8 clean steps) and the trace goes on from the point before with the finest arm, at most
``max_recoveries`` times per edge (a tongue that tapers below the sweep's steps is lost again each time:
without the cap it spends the evaluation budget)."""

from __future__ import annotations

from ..geometry import drop_points, heading
from ..settings import EdgeSettings
from ..state import TraceState
from .base import Act, Found, Protocol


class Recover(Protocol):
    def __init__(self, settings: EdgeSettings) -> None:
        super().__init__(settings)
        self.in_a_row = 0  # recoveries since the last 8 clean steps

    def lost(self, t: TraceState) -> Act | Found | None:
        if len(t.points) <= 2 or t.result.recovery_events >= self.settings.max_recoveries:
            return None
        self.in_a_row += 1
        t.result.recovery_events += 1
        t.winding -= drop_points(t.points, min(len(t.points) - 2, 2 ** (self.in_a_row - 1)))
        t.arm = t.arm_min
        t.previous = heading(t.points)
        t.restart_after_event()
        return Act.RETRY

    def stepped(self, t: TraceState, turn: float, arm: float) -> None:
        if t.since_backtrack >= 8:
            self.in_a_row = 0
