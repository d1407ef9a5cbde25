"""Gait measures of thesis 3.4, eqs. (3.1)-(3.4): pure functions shared by the simulator's ground truth,
the live analysis node and the offline post-processing, so all three measure a step the same way.

Angles in rad from the ramp normal, lengths in m, times in s.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


def foot_contact_offset(
    theta: float | np.ndarray, leg_length: float, foot_radius: float, foot_offset: float
) -> float | np.ndarray:
    """Down-ramp offset of a foot's contact point from the hip, l sin(th) - rho sin(th - delta) (2.14), m."""
    return leg_length * np.sin(theta) - foot_radius * np.sin(theta - foot_offset)


def lead_trail_angles(
    inner_leg_angle: float | np.ndarray, leg_length: float, foot_radius: float, foot_offset: float
) -> tuple[Any, Any]:
    """Lead and trail leg angles at heel strike from the inner-leg angle alpha > 0, (3.1) and (3.2).

    Both feet touch the ramp, so both contact points lie at the same depth below the hip. With
    delta = 0 this gives +alpha/2 and -alpha/2.
    """
    a = np.asarray(inner_leg_angle, dtype=np.float64)
    l, rho, d = leg_length, foot_radius, foot_offset
    lead = np.arctan2(
        l * (1.0 - np.cos(a)) + rho * (np.cos(a + d) - np.cos(d)), l * np.sin(a) + rho * (-np.sin(a + d) + np.sin(d))
    )
    trail = np.arctan2(
        l * (1.0 - np.cos(a)) + rho * (np.cos(a - d) - np.cos(d)), -l * np.sin(a) + rho * (np.sin(a - d) + np.sin(d))
    )
    # arctan of (3.2) returns the angle of the trailing leg in (-pi/2, 0) for alpha > 0
    trail = np.where(trail > 0.5 * np.pi, trail - np.pi, trail)
    trail = np.where(trail < -0.5 * np.pi, trail + np.pi, trail)
    if np.ndim(a) == 0:
        return float(lead), float(trail)
    return lead, trail


def step_length(
    lead_angle: float | np.ndarray,
    trail_angle: float | np.ndarray,
    leg_length: float,
    foot_radius: float,
    foot_offset: float,
) -> float | np.ndarray:
    """Distance between the two contact points at heel strike (3.3), m."""
    return foot_contact_offset(lead_angle, leg_length, foot_radius, foot_offset) - foot_contact_offset(
        trail_angle, leg_length, foot_radius, foot_offset
    )


def hip_velocity_rolling(
    angle_at_start: float | np.ndarray,
    angle_at_end: float | np.ndarray,
    step_period: float | np.ndarray,
    leg_length: float,
    foot_radius: float,
    foot_offset: float,
) -> float | np.ndarray:
    """Average hip velocity over a step (3.4), m/s.

    ``angle_at_start`` is the front (new stance) leg's angle at the step's first heel strike and
    ``angle_at_end`` the same leg's angle at the next heel strike; the foot rolls without slip between.
    """
    travel = (
        foot_contact_offset(angle_at_start, leg_length, foot_radius, foot_offset)
        - foot_contact_offset(angle_at_end, leg_length, foot_radius, foot_offset)
        + foot_radius * (np.asarray(angle_at_start) - np.asarray(angle_at_end))
    )
    return travel / step_period


@dataclass
class StepRecord:
    """One step, ending at heel strike ``index`` (the thesis counts a step from strike to strike)."""

    index: int  # 1 for the first complete step
    heel_strike_time: float  # s, the strike that ends this step
    stance_leg: int  # 1 or 2: the leg that struck (the new stance leg)
    step_period: float  # s, since the previous strike
    step_length: float  # m, (3.3) at this strike
    hip_velocity: float  # m/s, average over the step
    lead_angle: float  # rad, the striking leg at the strike
    trail_angle: float  # rad, the other leg at the strike
    normal_force: tuple[float, float] = (math.nan, math.nan)  # N, on legs 1 and 2 at the strike
    state: tuple[float, ...] = field(default=(), repr=False)  # model state at the strike

    def to_dict(self, with_state: bool = False) -> dict[str, Any]:
        out = asdict(self)
        if not with_state:
            out.pop("state")
            out.pop("normal_force")
        else:
            out["state"] = list(self.state)
            out["normal_force"] = list(self.normal_force)
        return out


def relative_step_change(steps: list[StepRecord]) -> np.ndarray:
    """Per step, the largest relative change of period, length and hip velocity from the previous step."""
    if len(steps) < 2:
        return np.zeros(0)
    values = np.array([[s.step_period, s.step_length, s.hip_velocity] for s in steps])
    return np.max(np.abs(np.diff(values, axis=0)) / np.abs(values[1:]), axis=1)


SUMMARY_STEPS = 10  # the settled gait is summarised over the last 10 steps


def gait_summary(params: Any, steps: list[StepRecord], fell: str | None) -> dict[str, Any]:
    """Settled gait of a run of ``steps`` of the walker ``params`` (a WalkerParams): b_over_l, fell, steps, and
    step_period/_std [s], step_length/_std [m], hip_velocity/_std [m/s] as mean and (population) standard
    deviation over the last :data:`SUMMARY_STEPS` steps (NaN without steps), last_relative_change
    (:func:`relative_step_change` of the last step, NaN with fewer than 2 steps)."""
    tail = steps[-min(len(steps), SUMMARY_STEPS) :]
    row: dict[str, Any] = {"b_over_l": params.com_distance / params.leg_length, "fell": fell, "steps": len(steps)}
    for name in ("step_period", "step_length", "hip_velocity"):
        values = [getattr(s, name) for s in tail]
        row[name] = float(sum(values) / len(values)) if values else math.nan
        row[name + "_std"] = (
            float((sum((v - row[name]) ** 2 for v in values) / len(values)) ** 0.5) if values else math.nan
        )
    change = relative_step_change(steps)
    row["last_relative_change"] = float(change[-1]) if len(change) else math.nan
    return row
