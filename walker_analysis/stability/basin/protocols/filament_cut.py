"""Filament cut (not in the thesis): once the recoveries are spent, a lost edge is a filament the sweep cannot
resolve. It is cut where it is wide enough: from the lost point or one 1, 2, 4, ... points back, an arm (finest
first, doubling up to the set arm) is swept clockwise from the line into the filament over half a turn, and the
first unstable -> stable change, the edge on the filament's right, is the next point. The chord leaves out the
filament beyond it and takes in at most the half disc of that arm (``EdgeResult.cuts`` keeps each chord and its
arm; ``EdgeResult.cut_area_bound`` bounds the area they add)."""

from __future__ import annotations

import math

from ..geometry import direction, drop_points
from ..oracle import CountingOracle
from ..search import EdgeBracket, sweep_clockwise
from ..settings import EdgeSettings
from ..state import TraceState
from .base import Act, Found, Protocol


def cut_filament(
    oracle: CountingOracle, points: list, arm_min: float, arm_max: float, settings: EdgeSettings
) -> tuple[int, float, EdgeBracket] | None:
    """A lost edge's filament cut at its base: (points to drop, arm, bracket of the next point's angle from the
    new last point), or None when no base on the path has an edge on its right."""
    step = math.pi / 32.0
    back = 0
    while back <= len(points) - 2:
        base = points[-1 - back]
        line = math.atan2(*(base - points[-2 - back])[::-1])
        arm = arm_min
        while arm <= arm_max * (1.0 + 1e-12):
            bracket = sweep_clockwise(
                lambda a: oracle(base + arm * direction(a)),  # noqa: B023 - swept here, within the iteration
                line,
                step,
                settings.resolution,
                start=line - step,
                span=math.pi - 2.0 * step,
            )
            if bracket is not None:
                return back, arm, bracket
            arm *= 2.0
        back = max(1, 2 * back)
    return None


class FilamentCut(Protocol):
    def lost(self, t: TraceState) -> Act | Found | None:
        if len(t.points) <= 2:
            return None
        cut = cut_filament(t.oracle, t.points, t.arm_min, t.arm0, self.settings)
        if cut is None:
            return None
        back, arm, bracket = cut
        t.winding -= drop_points(t.points, back)
        t.arm = arm
        t.clean = t.since_backtrack = 0
        return Found(bracket, arm)
