"""The tracer's one door to the oracle: counts evaluations, keeps the verdicts, maps the scaled plane."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from .errors import BasinSearchError

StableOracle = Callable[[np.ndarray], bool]


class CountingOracle:
    """Wraps ``stable(point) -> bool``: counts evaluations, keeps the points tried, maps the scaled plane to the
    oracle's (``centre + scale * u``).

    The only place the tracer calls ``stable``: one point in, one bool out (a faster oracle drops in here)."""

    def __init__(self, stable: StableOracle, centre: np.ndarray, budget: int, wall_time_limit: float = math.inf):
        self.deadline = time.monotonic() + wall_time_limit
        self.wall_time_limit = wall_time_limit
        self.stable = stable
        self.centre = centre
        self.scale = np.ones(2)
        self.budget = budget
        self.n = 0
        self.stable_points: list[tuple[float, float]] = []
        self.unstable_points: list[tuple[float, float]] = []

    def __call__(self, u: np.ndarray) -> bool:
        if self.n >= self.budget:
            raise BasinSearchError(f"evaluation budget of {self.budget} spent")
        if time.monotonic() > self.deadline:
            raise BasinSearchError(f"wall-time limit of {self.wall_time_limit:g} s reached")
        p = self.centre + self.scale * np.asarray(u, dtype=float)
        self.n += 1
        ok = bool(self.stable(p))
        (self.stable_points if ok else self.unstable_points).append((float(p[0]), float(p[1])))
        return ok

    def to_oracle_units(self, u: np.ndarray) -> list[float]:
        """A point of the scaled plane in the oracle's units, as a list."""
        return (self.centre + self.scale * u).tolist()
