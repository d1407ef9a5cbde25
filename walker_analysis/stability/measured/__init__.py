"""Data-driven stability of a measured trial, without the model: what a recorded rig trial alone can tell.

From the trial's sensors only (encoders -> inner-leg angle alpha, accelerometer -> heel strikes through the live
node's gait code :func:`walker_analysis.gait.analyze_arrays`, inclinometer -> leg 1's angle phi). One module a
concern:

* :mod:`.trial`       -- the trial from its bag (:func:`load_measured_trial`) and :class:`MeasuredTrialError`
* :mod:`.variability` -- step-to-step variability: mean, std and coefficient of variation of the step period,
  length and average hip velocity (3.1)-(3.4)
* :mod:`.return_map`  -- maximum Floquet multiplier from Poincare return maps of the measured state at mid-swing
  (alpha = 0): x_k = (phi, |alpha'|, phi'); the stride map x_{k+2} = B x_k + c (least squares over steps; the
  inclinometer is on leg 1 only, so odd and even steps differ) has the squares of the step map's eigenvalues:
  lambda_max = sqrt(max |eig B|)
* :mod:`.rosenstein`  -- maximum finite-time Lyapunov exponent of alpha(t) by Rosenstein's method (Rosenstein,
  Collins, De Luca 1993): delay embedding, nearest neighbours more than a step period apart, slope of the mean log
  divergence over the first ``horizon_steps`` step periods (1/s)
* :mod:`.synthesis`   -- simulated disturbed trials (:func:`simulate_disturbed_trial` kicks the walker's
  velocities at every heel strike, a rough ramp), read through the sensor model with noise
  (:mod:`walker_sim.sensors`) into a bag: a measured trial is only informative about the multipliers when the
  gait is disturbed; the study starts from the bag
* :mod:`.floquet`     -- the model-based reference: :func:`model_floquet_multipliers` (finite-difference Jacobian
  of the proposed model's heel-strike Poincare map); the other reference is the same Rosenstein estimate on the
  model's exact alpha(t)
* :mod:`.study`       -- the runner evaluation of one trial (:func:`evaluate_measured`, used by
  ``walker-stability measured``) and the agreement of the measured and model-based values with their tolerances
"""

from .floquet import heel_strike_map, model_floquet_multipliers
from .return_map import Sections, midswing_sections, return_map_multiplier
from .rosenstein import delay_embed, rosenstein_lyapunov
from .study import (
    MULTIPLIER_TOLERANCE_FLOOR,
    ROSENSTEIN_RELATIVE_TOLERANCE,
    ROSENSTEIN_SAMPLE_PERIOD_S,
    agreement,
    analyse_trial,
    evaluate_measured,
    multiplier_tolerance,
)
from .synthesis import DisturbedTrial, sensor_readings, simulate_disturbed_trial, write_disturbed_trial_bag
from .trial import MeasuredTrial, MeasuredTrialError, load_measured_trial
from .variability import step_variability

__all__ = [
    "DisturbedTrial",
    "MULTIPLIER_TOLERANCE_FLOOR",
    "MeasuredTrial",
    "MeasuredTrialError",
    "ROSENSTEIN_RELATIVE_TOLERANCE",
    "ROSENSTEIN_SAMPLE_PERIOD_S",
    "Sections",
    "agreement",
    "analyse_trial",
    "delay_embed",
    "evaluate_measured",
    "heel_strike_map",
    "load_measured_trial",
    "midswing_sections",
    "model_floquet_multipliers",
    "multiplier_tolerance",
    "return_map_multiplier",
    "rosenstein_lyapunov",
    "sensor_readings",
    "simulate_disturbed_trial",
    "step_variability",
    "write_disturbed_trial_bag",
]
