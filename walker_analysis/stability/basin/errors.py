"""The basin tracer's error."""

from __future__ import annotations

from ..errors import WalkerStabilityError


class BasinSearchError(WalkerStabilityError, RuntimeError):
    """The edge algorithm cannot proceed (the centre is not stable, the edge is lost, evaluation budget spent)."""
