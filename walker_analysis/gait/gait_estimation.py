"""Steps from heel strikes and the inner-leg angle (thesis 3.4): the measurement the rig can make.

alpha = encoder leg 1 - encoder leg 2 (rad). At each heel strike: the leading leg is leg 1 when alpha > 0;
lead and trail angles from |alpha| and the foot geometry (3.1, 3.2), step length (3.3), step period (time since
the previous strike), average hip velocity (3.4) from the leading leg's angle at the previous strike and the
same leg's (now trailing) angle at this one. The first strike of a chain only starts it: no step is reported
without a previous strike (no bogus first step), and a chain breaks at a data pause, a fall, or a period longer
than ``max_step_period``. The rules that break the chain, and the whole path from samples to steps shared by
the live node and the offline tools, are :class:`walker_analysis.gait.pipeline.GaitPipeline`.

A step no walker of the geometry can make (:class:`StepBounds`) is not a step: it is counted as rejected
(``steps: <reason>``) and not reported; the chain goes on from its strike.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from walker_sim.gait import StepRecord, hip_velocity_rolling, lead_trail_angles, step_length

STANDARD_GRAVITY = 9.80665  # m/s^2, when the geometry comes without a parameter set


@dataclass(frozen=True)
class WalkerGeometry:
    leg_length: float  # l, m
    foot_radius: float  # rho, m
    foot_offset: float  # delta, rad
    gravity: float = STANDARD_GRAVITY  # g, m/s^2 (only for the step bounds)

    def __post_init__(self) -> None:
        if not (self.leg_length > 0 and math.isfinite(self.leg_length)):
            raise ValueError(f"leg_length: must be > 0 m, got {self.leg_length}")
        if not (0 < self.foot_radius <= self.leg_length):
            raise ValueError(f"foot_radius: must be in (0, leg_length], got {self.foot_radius}")
        if not abs(self.foot_offset) < math.pi / 2:
            raise ValueError(f"foot_offset: must be within +-pi/2 rad, got {self.foot_offset}")
        if not (self.gravity > 0 and math.isfinite(self.gravity)):
            raise ValueError(f"gravity: must be > 0 m/s^2, got {self.gravity}")

    @classmethod
    def from_params(cls, params) -> WalkerGeometry:
        return cls(params.leg_length, params.foot_radius, params.foot_offset, params.gravity)


# rejection reasons of a step (the pipeline counts them as "steps: <reason>")
STEP_NON_FINITE = "non-finite"
STEP_ANGLE = "inner-leg angle impossible"
STEP_LENGTH = "step length impossible"
STEP_SPEED = "hip velocity impossible"


@dataclass(frozen=True)
class StepBounds:
    """Limits no step of a walker with this geometry can exceed: hard physics, not statistics.

    * inner-leg angle |alpha| < pi: at pi both legs lie along the ramp (the hip at foot-radius height); a larger
      reading is an encoder fault, not a posture;
    * step length (3.3) <= its largest value over 0 < alpha < pi (2 (l - rho) for delta = 0, the "2 l sin(max
      angle)" of a point-foot walker with the feet's radius taken off);
    * 0 < hip velocity (3.4) <= sqrt(g l): the Froude limit of walking. On the stance leg the hip moves on a
      circle of radius ~l; keeping the foot on the ground needs v^2 / l <= g (the ground can push, not pull),
      so no walking step of any walker of leg length l is faster (the thesis's gaits: ~0.43 m/s, Froude 0.045);
    * step period: 0 < T <= ``max_step_period`` (a longer interval is no step, the chain rule) and, through
      the velocity limit, T >= the hip's travel / sqrt(g l).
    """

    max_inner_leg_angle: float  # rad
    max_step_length: float  # m
    max_hip_velocity: float  # m/s

    @classmethod
    def from_geometry(cls, g: WalkerGeometry) -> StepBounds:
        alpha = np.linspace(1e-6, math.pi, 4097)
        lead, trail = lead_trail_angles(alpha, g.leg_length, g.foot_radius, g.foot_offset)
        longest = float(np.max(step_length(lead, trail, g.leg_length, g.foot_radius, g.foot_offset)))
        return cls(math.pi, longest * (1.0 + 1e-9), math.sqrt(g.gravity * g.leg_length))

    def violation(self, alpha: float, step: StepRecord) -> str | None:
        """Why ``step`` (ending at inner-leg angle ``alpha``) is impossible, or None."""
        values = (alpha, step.step_period, step.step_length, step.hip_velocity, step.lead_angle, step.trail_angle)
        if not all(math.isfinite(v) for v in values):
            return STEP_NON_FINITE
        if abs(alpha) >= self.max_inner_leg_angle:
            return STEP_ANGLE
        if not 0.0 < step.step_length <= self.max_step_length:
            return STEP_LENGTH
        if not 0.0 < step.hip_velocity <= self.max_hip_velocity:
            return STEP_SPEED
        return None


class StepEstimator:
    """Turns (heel-strike time, alpha at that time) into :class:`walker_sim.gait.StepRecord` steps."""

    def __init__(self, geometry: WalkerGeometry, max_step_period: float = 1.5, rejected: Counter[str] | None = None):
        self.geometry = geometry
        self.max_step_period = max_step_period
        self.steps_counted = 0
        self.rejected: Counter[str] = Counter() if rejected is None else rejected  # "steps: <reason>" -> count
        self._previous: tuple[float, float] | None = None  # (time, lead angle) of the last strike

    @property
    def geometry(self) -> WalkerGeometry:
        return self._geometry

    @geometry.setter
    def geometry(self, geometry: WalkerGeometry) -> None:
        self._geometry = geometry
        self.bounds = StepBounds.from_geometry(geometry)

    @property
    def previous_strike_time(self) -> float | None:
        """s, the strike the next step would start from (None: the chain is broken)."""
        return None if self._previous is None else self._previous[0]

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
        step = StepRecord(
            index=self.steps_counted + 1,
            heel_strike_time=time,
            stance_leg=1 if alpha > 0 else 2,
            step_period=period,
            step_length=float(step_length(lead, trail, g.leg_length, g.foot_radius, g.foot_offset)),
            hip_velocity=float(
                hip_velocity_rolling(previous[1], trail, period, g.leg_length, g.foot_radius, g.foot_offset)
            ),
            lead_angle=lead,
            trail_angle=trail,
        )
        reason = self.bounds.violation(alpha, step)
        if reason is not None:
            self.rejected[f"steps: {reason}"] += 1
            return None
        self.steps_counted += 1
        return step


def acceleration_magnitude(accel_xyz: np.ndarray) -> np.ndarray:
    """|specific force|, m/s^2, the detector's input."""
    return np.sqrt(np.einsum("ij,ij->i", accel_xyz, accel_xyz))


def inner_leg_angle(encoder_positions: np.ndarray) -> np.ndarray:
    """alpha = leg 1 - leg 2, rad, from (n, 2) encoder angles."""
    return encoder_positions[:, 0] - encoder_positions[:, 1]
