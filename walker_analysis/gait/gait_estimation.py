"""Steps from heel strikes and the inner-leg angle (thesis 3.4): the measurement the rig can make.

alpha = encoder leg 1 - encoder leg 2 (rad). At each heel strike: the leading leg is leg 1 when alpha > 0;
lead and trail angles from |alpha| and the foot geometry (3.1, 3.2), step length (3.3), step period (time since
the previous strike), average hip velocity (3.4) from the leading leg's angle at the previous strike and the
same leg's (now trailing) angle at this one. The first strike of a chain only starts it: no step is reported
without a previous strike (no bogus first step), and a chain breaks at a data pause, a fall, or a period longer
than ``max_step_period``. The rules that break the chain, and the whole path from samples to steps shared by
the live node and the offline tools, are :class:`walker_analysis.gait.pipeline.GaitPipeline`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from walker_sim.gait import StepRecord, hip_velocity_rolling, lead_trail_angles, step_length


@dataclass(frozen=True)
class WalkerGeometry:
    leg_length: float      # l, m
    foot_radius: float     # rho, m
    foot_offset: float     # delta, rad

    def __post_init__(self) -> None:
        if not (self.leg_length > 0 and math.isfinite(self.leg_length)):
            raise ValueError(f"leg_length: must be > 0 m, got {self.leg_length}")
        if not (0 < self.foot_radius <= self.leg_length):
            raise ValueError(f"foot_radius: must be in (0, leg_length], got {self.foot_radius}")
        if not abs(self.foot_offset) < math.pi / 2:
            raise ValueError(f"foot_offset: must be within +-pi/2 rad, got {self.foot_offset}")

    @classmethod
    def from_params(cls, params) -> "WalkerGeometry":
        return cls(params.leg_length, params.foot_radius, params.foot_offset)


class StepEstimator:
    """Turns (heel-strike time, alpha at that time) into :class:`walker_sim.gait.StepRecord` steps."""

    def __init__(self, geometry: WalkerGeometry, max_step_period: float = 1.5):
        self.geometry = geometry
        self.max_step_period = max_step_period
        self.steps_counted = 0
        self._previous: tuple[float, float] | None = None   # (time, lead angle) of the last strike

    def break_chain(self) -> None:
        self._previous = None

    def on_heel_strike(self, time: float, alpha: float) -> StepRecord | None:
        g = self.geometry
        lead, trail = lead_trail_angles(abs(alpha), g.leg_length, g.foot_radius, g.foot_offset)
        previous, self._previous = self._previous, (time, lead)
        if previous is None:
            return None
        period = time - previous[0]
        if not 0.0 < period <= self.max_step_period:
            return None
        self.steps_counted += 1
        return StepRecord(
            index=self.steps_counted, heel_strike_time=time, stance_leg=1 if alpha > 0 else 2,
            step_period=period, step_length=float(step_length(lead, trail, g.leg_length, g.foot_radius, g.foot_offset)),
            hip_velocity=float(hip_velocity_rolling(previous[1], trail, period, g.leg_length, g.foot_radius,
                                                    g.foot_offset)),
            lead_angle=lead, trail_angle=trail)


def acceleration_magnitude(accel_xyz: np.ndarray) -> np.ndarray:
    """|specific force|, m/s^2, the detector's input."""
    return np.sqrt(np.einsum("ij,ij->i", accel_xyz, accel_xyz))


def inner_leg_angle(encoder_positions: np.ndarray) -> np.ndarray:
    """alpha = leg 1 - leg 2, rad, from (n, 2) encoder angles."""
    return encoder_positions[:, 0] - encoder_positions[:, 1]
