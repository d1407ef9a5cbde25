"""The one exception base of the stability studies: every CLI catches it, prints one line and exits 2."""

from __future__ import annotations

from walker_sim.errors import WalkerError


class WalkerStabilityError(WalkerError):
    """A stability study cannot run on its input (bad parameters, no gait, an unusable store or trial)."""
