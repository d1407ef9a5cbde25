"""The one exception base of model identification: bad input data or a bad choice of free parameters."""

from __future__ import annotations

from walker_sim.errors import WalkerError


class IdentificationError(WalkerError):
    """Identification cannot run on its input (the bags, the trials, the free parameters)."""
