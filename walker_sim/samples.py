"""The simulator's sample rows and heel-strike records, shared by every stepper (the compiled Rodas4 path and
the impact model in :mod:`walker_sim.simulation`, the scipy reference path in :mod:`walker_sim.reference`).

A sample row is ``SAMPLE_COLUMNS``: time (s), hip position (m) and velocity (m/s) in the ramp frame, the leg
angles (rad) and rates (rad/s), the LuGre bristle states z1, z2 (m), the stance leg (0/1) and double support
(0/1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SAMPLE_COLUMNS = (
    "t",
    "x_hip",
    "y_hip",
    "theta1",
    "theta2",
    "x_hip_dot",
    "y_hip_dot",
    "theta1_dot",
    "theta2_dot",
    "z1",
    "z2",
    "stance",
    "double_support",
)
SAMPLE_WIDTH = len(SAMPLE_COLUMNS)


@dataclass
class HeelStrike:
    time: float  # s
    leg: int  # 0 or 1: the striking leg
    sample: np.ndarray  # a SAMPLE_COLUMNS row at the strike (pre-impact for the impact model)
