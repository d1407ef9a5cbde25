"""The edge tracer's protocols, one strategy per module behind :class:`.base.Protocol`, in one table.

A new protocol is one module and one line here. The tracer consults the protocols in use in this table's order
(the first that acts decides): the band stride before the step; on a lost or too sharp edge the reverse
protocol, band following, then (after the finest arm's sweeps) recovery and the filament cut; on a crossing of
the path the loop break before backtracking.
"""

from __future__ import annotations

from ..settings import EdgeSettings
from .backtrack import Backtrack
from .band_following import BandFollowing
from .band_stride import BandStrideProtocol
from .base import Act, Found, Protocol
from .filament_cut import FilamentCut
from .loop_break import LoopBreak
from .recover import Recover
from .reverse import Reverse

PROTOCOLS: dict[str, type[Protocol]] = {
    "band_stride": BandStrideProtocol,
    "reverse": Reverse,
    "band_following": BandFollowing,
    "loop_break": LoopBreak,
    "backtrack": Backtrack,
    "recover": Recover,
    "filament_cut": FilamentCut,
}


def protocol_names(*, without: tuple[str, ...] = (), using: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The default protocols (those with ``default`` on), less ``without``, plus ``using``, in table order."""
    unknown = sorted((set(without) | set(using)) - set(PROTOCOLS))
    if unknown:
        raise ValueError(f"unknown edge protocols {unknown} (known: {', '.join(PROTOCOLS)})")
    return tuple(name for name, cls in PROTOCOLS.items() if (cls.default or name in using) and name not in without)


def make_protocols(settings: EdgeSettings) -> list[Protocol]:
    """Fresh protocol objects for one trace (each keeps its own state), in table order."""
    names = protocol_names() if settings.protocols is None else tuple(settings.protocols)
    unknown = sorted(set(names) - set(PROTOCOLS))
    if unknown:
        raise ValueError(f"unknown edge protocols {unknown} (known: {', '.join(PROTOCOLS)})")
    return [cls(settings) for name, cls in PROTOCOLS.items() if name in names]


__all__ = ["PROTOCOLS", "Act", "Found", "Protocol", "make_protocols", "protocol_names"]
