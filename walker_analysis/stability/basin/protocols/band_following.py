"""Band following (not in the thesis): a stable band traced out and back has its return side within an arm of
its outgoing side. When the finest arm finds no edge round a point, before the sweeps: where the path already
traced crosses the arm's circle ahead, the band is next to it, narrower than the sweep's pi/32 steps; directions
at resolution x 2^k (k = 0..9) on both sides of each such crossing are tried, and the edge is found by
Algorithm 1 from the first stable one (``EdgeResult.guided_events``)."""

from __future__ import annotations

import math
from collections.abc import Callable

from ..geometry import circle_crossings, direction, wrap
from ..search import EdgeBracket, binary_edge_search
from ..settings import EdgeSettings
from ..state import TraceState
from .base import Protocol


def path_guided_search(
    stable_at: Callable[[float], bool],
    points: list,
    arm: float,
    previous: float,
    settings: EdgeSettings,
    doublings: int = 10,
) -> EdgeBracket | None:
    """A lost edge looked for next to the path already traced: the crossings of the path with the arm's circle
    ahead (within a right angle of ``previous``, nearest first), directions at resolution x 2^k on both sides of
    each, then Algorithm 1 counterclockwise from the first stable one."""
    p = points[-1]
    ahead = [a for a in circle_crossings(points, p, arm, skip=2) if abs(wrap(a - previous)) <= 0.5 * math.pi]
    tol = settings.resolution
    max_turn = math.radians(settings.max_turn_deg)
    for phi in sorted(ahead, key=lambda a: abs(wrap(a - previous)))[:4]:
        for k in range(doublings):
            for side in (1.0, -1.0):
                alpha = phi + side * tol * 2.0**k
                if stable_at(alpha):
                    bracket = binary_edge_search(
                        stable_at, tol, tol, start=alpha, start_is_stable=True, max_step=max_turn, max_evaluations=200
                    )
                    if bracket is not None and abs(wrap(bracket.edge - previous)) <= max_turn:
                        return bracket
                    return None
    return None


class BandFollowing(Protocol):
    def find_lost(self, t: TraceState) -> EdgeBracket | None:
        if len(t.points) <= 3:
            return None
        p, arm = t.points[-1], t.arm
        bracket = path_guided_search(
            lambda a: t.oracle(p + arm * direction(a)), t.points, arm, t.previous, self.settings
        )
        t.result.guided_events += bracket is not None
        return bracket
