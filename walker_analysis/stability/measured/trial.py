"""A measured trial, read from its bag: alpha, the inclinometer and the live node's steps.

The heel strikes and steps come from the live node's gait code, :func:`walker_analysis.gait.analyze_arrays`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walker_sim.gait import StepRecord
from walker_sim.params import WalkerParams

from ...gait import analyze_arrays
from ..errors import WalkerStabilityError


class MeasuredTrialError(WalkerStabilityError, ValueError):
    """A trial cannot give the data-driven measures (too few steps or sections); says what is missing."""


@dataclass(frozen=True)
class MeasuredTrial:
    name: str
    params: WalkerParams  # from the trial metadata (geometry for the gait code)
    encoder_times: np.ndarray  # s
    alpha: np.ndarray  # inner-leg angle at encoder_times, rad
    incl_times: np.ndarray  # s
    inclination: np.ndarray  # leg 1 from the ramp normal, rad (calibrated when the bag allows)
    steps: list[StepRecord]  # analyze_arrays: the live node's steps
    strike_times: np.ndarray  # s, every detected heel strike
    warnings: list[str] = field(default_factory=list)

    @property
    def sample_period(self) -> float:
        return float(np.median(np.diff(self.encoder_times)))


def load_measured_trial(path: str | Path) -> MeasuredTrial:
    """Read a trial bag (walker/encoders, walker/accelerometer, walker/inclinometer + trial metadata) and run
    the live node's gait code over it. Raises postprocess.trial.TrialError for an unusable bag."""
    from ...postprocess.trial import load_trial

    trial = load_trial(path)
    analysis = analyze_arrays(
        trial.encoder_times, trial.encoder_positions, trial.accel_times, trial.accel_xyz, trial.geometry
    )
    strikes = analysis.strikes[:, 0] if analysis.strikes.size else np.zeros(0)
    return MeasuredTrial(
        trial.name,
        trial.params,
        trial.encoder_times,
        trial.alpha,
        trial.incl_times,
        trial.inclination,
        analysis.steps,
        strikes,
        list(trial.warnings),
    )
