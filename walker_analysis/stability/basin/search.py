"""Algorithm 1 of thesis 4.3.1 (binary search for an edge point along a 1-D parameter) and the arm sweep."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class EdgeBracket:
    stable: float  # the closest stable parameter value found
    unstable: float  # the closest unstable one
    evaluations: int

    @property
    def edge(self) -> float:
        return 0.5 * (self.stable + self.unstable)


def binary_edge_search(
    stable_at: Callable[[float], bool],
    initial_step: float,
    step_min: float,
    *,
    start: float = 0.0,
    start_is_stable: bool = True,
    max_step: float = math.inf,
    max_evaluations: int = 200,
) -> EdgeBracket | None:
    """Algorithm 1 (thesis 4.3.1): the edge between ``start`` and ``start + s`` along a 1-D parameter.

    The first guess is ``start + initial_step`` (its sign is the search direction). Until a crossover the
    offset doubles while the guesses are of the same kind as the start and halves otherwise (stable start:
    doubles while stable, halves while unstable); after the crossover each guess is half way between the
    closest stable and unstable values. Stops when half the bracket is below ``step_min``. Returns None when
    no crossover is found before the step leaves ``max_step`` (or underflows below ``step_min``) or the
    evaluations run out.
    """
    if not (initial_step != 0 and step_min > 0):
        raise ValueError(f"initial_step must be non-zero and step_min > 0, got {initial_step}, {step_min}")
    last_stable_value = start if start_is_stable else None
    last_unstable_value = None if start_is_stable else start
    offset = initial_step
    n = 0
    while n < max_evaluations:
        value = start + offset
        point_stable = bool(stable_at(value))
        n += 1
        if point_stable:
            last_stable_value = value
        else:
            last_unstable_value = value
        if last_stable_value is not None and last_unstable_value is not None:
            break
        # no crossover yet: move away from the start while the guesses agree with it, closer otherwise
        offset = offset * 2.0 if point_stable == start_is_stable else offset * 0.5
        if abs(offset) > max_step or abs(offset) < step_min:
            return None
    else:
        return None
    s, u = float(last_stable_value), float(last_unstable_value)
    while 0.5 * abs(u - s) > step_min and n < max_evaluations:
        mid = 0.5 * (s + u)
        if stable_at(mid):
            s = mid
        else:
            u = mid
        n += 1
    return EdgeBracket(s, u, n)


def sweep_clockwise(
    stable_at: Callable[[float], bool],
    previous: float,
    step: float,
    tol: float,
    start: float | None = None,
    span: float | None = None,
) -> EdgeBracket | None:
    """The arm swept from previous + (pi - step) clockwise to previous - (pi - step) in ``step`` increments
    (or from ``start`` over ``span`` rad); the first unstable -> stable change (the outermost edge) is refined
    by bisection to ``tol``."""
    if start is None:
        start = previous + math.pi - step
    if span is None:
        span = 2.0 * (math.pi - step)
    n = int(math.floor(span / step + 1e-9)) + 1  # + 1e-9: a span of whole steps ends on its last step
    last_unstable = None
    count = 0
    for j in range(n):
        a = start - j * step
        count += 1
        if not stable_at(a):
            last_unstable = a
        elif last_unstable is not None:
            s, u = a, last_unstable
            while 0.5 * abs(u - s) > tol:
                mid = 0.5 * (s + u)
                count += 1
                if stable_at(mid):
                    s = mid
                else:
                    u = mid
            return EdgeBracket(s, u, count)
    return None
