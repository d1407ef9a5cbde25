"""The edge tracer's state: the path and the arm, shared by the tracer and its protocols."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .oracle import CountingOracle
from .result import EdgeResult
from .settings import EdgeSettings

#: Algorithm 1's coarsest first angular offset of the arm search [rad]
COARSEST_STEP = math.pi / 16.0


@dataclass
class TraceState:
    """Everything a step of the trace reads and changes, in the plane scaled by the first edge distances."""

    oracle: CountingOracle
    settings: EdgeSettings
    result: EdgeResult
    points: list[np.ndarray] = field(default_factory=list)  # the path so far, clockwise
    arm: float = 0.0  # the arm radius of the next step
    step0: float = COARSEST_STEP  # Algorithm 1's first angular offset, matched to the last guess's error
    previous: float = 0.0  # the last segment's direction [rad] (clockwise along the top: +axis 1)
    winding: float = 0.0  # clockwise angle swept about the centre [rad]
    clean: int = 0  # steps since the last reverse/backtracking event or arm growth
    since_backtrack: int = 0  # steps since the last backtracking, recovery or cut
    backtracked: set[tuple[float, float, float, float]] = field(default_factory=set)  # (point, new point)
    #                                  of every backtracked step

    @property
    def arm0(self) -> float:
        """The set arm radius."""
        return self.settings.arm_radius

    @property
    def arm_min(self) -> float:
        """The finest arm radius."""
        return self.settings.arm_radius * self.settings.min_arm_fraction

    def restart_search(self) -> None:
        """The next arm search starts from the coarsest offset, with no clean steps counted."""
        self.step0 = COARSEST_STEP
        self.clean = 0

    def restart_after_event(self) -> None:
        """As :meth:`restart_search`, and the steps since the last backtracking start again too."""
        self.restart_search()
        self.since_backtrack = 0
