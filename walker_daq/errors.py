"""The one exception base of walker_daq: the rig, its configuration and calibration, and the bags."""

from __future__ import annotations

from walker_sim.errors import WalkerError


class WalkerDaqError(WalkerError):
    """The rig or a bag cannot be used as asked (a bad config, a missing HIL layer, an unreadable bag)."""
