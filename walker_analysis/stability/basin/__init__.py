"""Basins of attraction: the BoA edge algorithm of thesis 4.3.1, a grid search to check it, the area (5.5.2).

The tracer and its parts are pure functions of a ``stable(point) -> bool`` oracle on a plane (axis 1, axis 2) with
the attractor at ``centre``: nothing in them is model-specific, so exact test shapes
(``walker_analysis.testing.basin_shapes``) check them. Every evaluation goes through one call, in :class:`.oracle.CountingOracle`. The walker's oracle (a
leg-angle / leg-velocity offset on a Poincare section) is in :mod:`.poi` (with :mod:`.saddle`); one basin of the
walker, the runner's evaluation, in :mod:`.study`. Modules:

* ``search``    - Algorithm 1 (binary search for an edge point along a 1-D parameter) and the arm sweep
* ``tracer``    - the edge algorithm (steps 1-2): :class:`EdgeTracer`, :func:`find_edge`
* ``protocols`` - its protocols, one strategy per module, in one table (:data:`PROTOCOLS`)
* ``stride``    - the cross-sections of a band thinner than the arm (the band stride protocol's measurement)
* ``settings``, ``result``, ``state``, ``oracle``, ``geometry``, ``grid``, ``errors``
* ``poi``, ``saddle``, ``study`` - the walker's oracle, its early verdict next to a period-2 saddle, one basin

The method, its parameters, validation and known limits: docs/stability_basins.md.
"""

from .errors import BasinSearchError
from .geometry import polygon_area
from .grid import GridResult, grid_agreement, grid_search
from .oracle import StableOracle
from .protocols import PROTOCOLS, Protocol, protocol_names
from .result import EdgeResult
from .search import EdgeBracket, binary_edge_search
from .settings import EdgeSettings
from .tracer import EdgeTracer, find_edge, next_angle_guess

__all__ = [
    "PROTOCOLS",
    "BasinSearchError",
    "EdgeBracket",
    "EdgeResult",
    "EdgeSettings",
    "EdgeTracer",
    "GridResult",
    "Protocol",
    "StableOracle",
    "binary_edge_search",
    "find_edge",
    "grid_agreement",
    "grid_search",
    "next_angle_guess",
    "polygon_area",
    "protocol_names",
]
