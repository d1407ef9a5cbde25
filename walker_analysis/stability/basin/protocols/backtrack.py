"""Backtracking protocol (thesis 4.3.1): a new segment that crosses the path already traced drops the last 2^n
points and divides the arm by 2^n, n counting the crossings in a row (reset after 8 clean steps)."""

from __future__ import annotations

import numpy as np

from ..geometry import drop_points, heading
from ..settings import EdgeSettings
from ..state import TraceState
from .base import Act, Protocol


class Backtrack(Protocol):
    def __init__(self, settings: EdgeSettings) -> None:
        super().__init__(settings)
        self.level = 0  # crossings in a row

    def crossing(self, t: TraceState, new: np.ndarray, key: tuple[float, float, float, float]) -> Act | None:
        t.backtracked.add(key)
        t.result.backtrack_events += 1
        self.level += 1
        t.winding -= drop_points(t.points, min(len(t.points) - 1, 2**self.level))
        t.arm = max(t.arm_min, t.arm * 0.5**self.level)
        t.previous = heading(t.points) if len(t.points) > 1 else 0.0
        t.restart_after_event()
        return Act.RETRY

    def stepped(self, t: TraceState, turn: float, arm: float) -> None:
        if t.since_backtrack >= 8:
            self.level = 0
