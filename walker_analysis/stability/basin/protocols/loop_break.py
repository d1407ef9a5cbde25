"""Loop break (not in the thesis): a step that crosses the path again after its backtracking (the same point and
the same new point) has brought the backtracking protocol back to where it started, the arm having grown back
on the way; it would loop until the budget is spent (235 backtracking events in a cycle of ~290 evaluations on
POI 6 at b/l 30 %). The step is searched again from that point with half the arm; met again at the finest arm
(a band thinner than the sag of the chords, where the return side's chords cross the outgoing side's), the
segment is taken as it is and counted in ``EdgeResult.band_crossings`` (the area it can move bounded by
``EdgeResult.band_area_bound``). Consulted before :mod:`.backtrack`, which records the backtracked steps."""

from __future__ import annotations

import numpy as np

from ..state import TraceState
from .base import Act, Protocol


class LoopBreak(Protocol):
    def crossing(self, t: TraceState, new: np.ndarray, key: tuple[float, float, float, float]) -> Act | None:
        if key not in t.backtracked:
            return None
        t.result.loop_breaks += 1
        if t.arm > t.arm_min:
            t.arm = max(t.arm_min, 0.5 * t.arm)
            t.restart_after_event()
            return Act.RETRY
        # kept only if its point survives, like a cut (EdgeTracer._finish)
        t.result.band_crossings.append((t.oracle.to_oracle_units(t.points[-1]), t.oracle.to_oracle_units(new)))
        return Act.TAKE
