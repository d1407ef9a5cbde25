"""The one exception base of post-processing: a trial or selection it cannot process."""

from __future__ import annotations

from walker_sim.errors import WalkerError


class PostprocessError(WalkerError):
    """A bag, trial or step selection that post-processing cannot work with."""
