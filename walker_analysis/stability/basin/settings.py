"""The edge algorithm's settings."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class EdgeSettings:
    resolution: float = 1e-2  # relative angular error of the arm search (the thesis's 1e-2, 1e-4):
    #                                   the arm angle to +-resolution rad, so each edge point lies within
    #                                   resolution x arm of the edge
    arm_radius: float = 0.1  # search arm radius, in units of the first edge distances
    first_step: float = 0.1  # Algorithm 1's first offset for step 1, in units of `scale`
    max_turn_deg: float = 135.0  # the widest turn from the previous line the arm search looks at
    sharp_turn_deg: float = 90.0  # "an obtuse angle": a turn beyond it starts the reverse protocol
    min_arm_fraction: float = 1.0 / 16.0  # finest arm radius of the reverse and backtracking protocols
    fit_points: int = 3  # previous points in the next-angle guess's curvature fit
    max_evaluations: int = 20000
    max_points: int = 5000
    protocols: tuple[str, ...] | None = None  # the protocols in use, names in .protocols.PROTOCOLS (None: its
    #                                           defaults; .protocols.protocol_names)
    max_recoveries: int = 8  # lost-edge recoveries per edge (stepping back 1, 2, 4, ... points)
    band_thin: float = 1.0 / 16.0  # band stride: bands thinner than this many set arms are strode along
    band_max_stride: float = 16.0  # ... the longest stride along a band, in set arms
    band_probe_every: int = 16  # ... straight set-arm steps between probes for a thin band
    wall_time_limit: float = math.inf  # s for the whole edge; past it the result is returned unclosed
