"""The one small base of the tracer's protocols: the hooks the tracer calls at fixed points of a step.

A protocol overrides only the hooks it needs; every default says "not mine". The tracer
(:class:`..tracer.EdgeTracer`) consults the protocols in use in the registry's order
(:data:`walker_analysis.stability.basin.protocols.PROTOCOLS`), and the first that acts decides.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..search import EdgeBracket
from ..settings import EdgeSettings
from ..state import TraceState


class Act(enum.Enum):
    RETRY = "retry"  # the protocol changed the state: the step is searched again
    TAKE = "take"  # the step is taken as it is


@dataclass(frozen=True)
class Found:
    """A lost edge's next point: the bracket of its angle from the (new) last point, and the arm of a filament
    cut (0: not a cut)."""

    bracket: EdgeBracket
    cut_arm: float = 0.0


class Protocol:
    """A strategy of the edge tracer, one per module; state of its own in its fields."""

    #: on unless the settings name the protocols in use
    default: ClassVar[bool] = True

    def __init__(self, settings: EdgeSettings) -> None:
        self.settings = settings

    def before_step(self, t: TraceState) -> bool:
        """Before the arm search. True: the protocol made this step (the tracer starts the next)."""
        return False

    def holds_open(self, t: TraceState) -> bool:
        """True: the edge must not close now."""
        return False

    def refine(self, t: TraceState, bracket: EdgeBracket | None) -> bool:
        """The arm found no edge (``bracket`` None) or one turning beyond the sharp turn. True: search again."""
        return False

    def find_lost(self, t: TraceState) -> EdgeBracket | None:
        """No edge on the finest arm's search: where else it is, before the sweeps."""
        return None

    def lost(self, t: TraceState) -> Act | Found | None:
        """No edge even on the sweeps: Act.RETRY (the state changed) or the next point found."""
        return None

    def crossing(self, t: TraceState, new: np.ndarray, key: tuple[float, float, float, float]) -> Act | None:
        """The step to ``new`` crosses the path (``key``: the step's point and new point)."""
        return None

    def stepped(self, t: TraceState, turn: float, arm: float) -> None:
        """The step was taken: it turned ``turn`` rad from the previous line with arm ``arm``."""
