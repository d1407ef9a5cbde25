"""Step-to-step variability of a trial: mean, std and coefficient of variation (3.1)-(3.4)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from walker_sim.gait import StepRecord

from .trial import MeasuredTrialError


def step_variability(steps: Sequence[StepRecord]) -> dict[str, float]:
    """Mean, std and coefficient of variation (std/mean) of step period [s], length [m], hip velocity [m/s]."""
    if len(steps) < 3:
        raise MeasuredTrialError(f"step variability needs >= 3 steps, the trial has {len(steps)}")
    out: dict[str, float] = {"n_steps": len(steps)}
    for name, unit in (("step_period", "s"), ("step_length", "m"), ("hip_velocity", "m_s")):
        v = np.array([getattr(s, name) for s in steps])
        mean, std = float(v.mean()), float(v.std(ddof=1))
        out[f"{name}_mean_{unit}"] = mean
        out[f"{name}_std_{unit}"] = std
        out[f"{name}_cv"] = std / abs(mean) if mean else math.nan
    return out
