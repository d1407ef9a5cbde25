"""Reverse protocol (thesis 4.3.1, figure 4.7): a step with no edge within the obtuse angle, or one turning beyond
it (a tongue's tip, a notch's bottom, or a jump across a tongue narrower than the arm), is searched again with
half the arm, down to the finest arm (``min_arm_fraction``), so that the thin part is followed, not skipped.
At the finest arm the turn is taken; the tracer grows the arm back after 2 clean steps."""

from __future__ import annotations

from ..search import EdgeBracket
from ..state import TraceState
from .base import Protocol


class Reverse(Protocol):
    def refine(self, t: TraceState, bracket: EdgeBracket | None) -> bool:
        if t.arm <= t.arm_min:
            return False
        t.result.reverse_events += 1
        t.arm = max(t.arm_min, 0.5 * t.arm)
        t.restart_search()
        return True
