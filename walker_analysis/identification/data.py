"""What a fit uses from a trial bag: the walking run, its heel strikes, the measured channels per step, and the
smoothed velocities that start the segment states.

* The run: the longest usable section of the inner-leg angle (thesis 3.6 criteria,
  :func:`walker_analysis.postprocess.sections.find_sections`), its steps from the live gait pipeline run over the
  recorded arrays (:func:`walker_analysis.gait.pipeline.analyze_arrays`: heel strikes from the accelerometer,
  dated at touchdown).
* The channels: the two encoder angles (leg angles from the ramp normal: the encoders are zeroed with the feet
  locked together, walker_sim.sensors), the accelerometer's specific force on leg 1 (x, y), the heel-strike times.
* The smoother: :func:`scipy.signal.savgol_filter` (cubic, ``window`` s) of each encoder angle gives the leg
  velocities and accelerations (the figure, the initial segment states); the noise level of each channel is the
  RMS of the channel minus its smoothed self (floored at the encoder's quantisation step / sqrt(12)).

Bad input raises :class:`IdentificationInputError` with one line naming the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter

from walker_sim.params import WalkerParams

from ..gait.pipeline import analyze_arrays
from ..postprocess.sections import find_sections
from ..postprocess.trial import TrialData, TrialError, load_trial
from .errors import IdentificationError

ENCODER_COUNTS_PER_REV = 7200  # the HM2L's encoders (thesis 3.4.1): the quantisation step 2 pi / 7200
FALL_ANGLE = math.radians(45.0)  # rad: a leg this far from the ramp normal has fallen (walking stays < 20 deg)
MIN_STEPS = 3


class IdentificationInputError(IdentificationError, ValueError):
    """A trial that cannot be fitted; the message is one line naming the reason."""


@dataclass(frozen=True)
class DataSettings:
    duration: float = 20.0  # s of walking used (from the first heel strike of the run); <= 0: all
    skip_steps: int = 1  # steps left out at the start of the run: the first starts at the release,
    # not at a heel strike
    smoother_window: float = 0.031  # s, Savitzky-Golay window (cubic)
    impact_guard: float = 0.02  # s either side of a measured heel strike left out of the accelerometer channel
    accel_mount_distance: float = 0.10  # m from the hip along leg 1 (the rig config's mount_distance_m)
    encoder_midpoint: str = "auto"  # add half a count to the encoder angles: "on", "off", "auto" (on for rig bags)
    node_offset: float = 0.2  # x the step period: where after its heel strike a segment starts (0: at it)


@dataclass
class StepSegment:
    """One step of the run: from t0 (its measured heel strike + the node offset) to t1 (the next one's), s."""

    t0: float
    t1: float
    strike_leg: int  # 0 or 1: the leg that struck at the segment's heel strike (its stance leg)
    strike: float  # s, the measured heel strike the segment starts from
    next_strike: float  # s, the measured heel strike inside the segment (the model's is compared)
    support: tuple[int, bool]  # the model's support mode at t0 (stance leg, double support armed)
    times: np.ndarray  # encoder sample times in [t0, t1), s
    theta: np.ndarray  # (n, 2) encoder angles, rad
    accel_index: np.ndarray  # indices into times where the accelerometer channel is used
    accel: np.ndarray  # (k, 2) specific force x, y at those samples, m/s^2
    state_guess: np.ndarray  # (10,) the state at t0 from the smoothed encoders (x = 0)


@dataclass
class TrialSteps:
    name: str
    path: Path
    params: WalkerParams  # the trial's walker (its metadata)
    segments: list[StepSegment]
    strike_times: np.ndarray  # s, the measured heel strikes t0 of every segment and the last t1
    measured_gait: dict[str, float]  # mean step period (s), length (m), hip velocity (m/s) of the steps used
    noise: dict[str, float]  # per channel: encoder rad, accelerometer m/s^2, heel_strike s
    sample_period: float  # s
    smoothed: dict[str, np.ndarray] = field(default_factory=dict)  # t, theta, theta_dot, theta_ddot of the run
    warnings: list[str] = field(default_factory=list)


def _smooth(times: np.ndarray, theta: np.ndarray, window: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    dt = float(np.median(np.diff(times)))
    n = max(5, int(round(window / dt)) | 1)
    smooth = savgol_filter(theta, n, 3, axis=0)
    vel = savgol_filter(theta, n, 3, deriv=1, delta=dt, axis=0)
    acc = savgol_filter(theta, n, 3, deriv=2, delta=dt, axis=0)
    return smooth, vel, acc, dt


def _guess_state(params: WalkerParams, theta: np.ndarray, omega: np.ndarray, stance: int) -> np.ndarray:
    """The state at a heel strike from the leg angles and rates: hip on the stance foot rolling without slip
    (slip velocity (2.24) and height rate (2.16) zero), the stance foot at its static deflection (5.3)."""
    l, rho, delta = params.leg_length, params.foot_radius, params.foot_offset
    th, w = float(theta[stance]), float(omega[stance])
    cx = l * math.sin(th) - rho * math.sin(th - delta)
    cy = l * math.cos(th) - rho * (math.cos(th - delta) - 1.0)
    y = cy - params.static_deflection()
    # bristles: the swinging (striking) foot's saturated at mu_c / sigma_0 (sliding forward), the stance foot's
    # carrying the tangential load of a foot on the ramp, sin(gamma) of the normal force
    z = np.zeros(2)
    z[1 - stance] = params.coulomb_friction / params.bristle_stiffness
    z[stance] = math.sin(params.ramp_angle) / params.bristle_stiffness
    return np.array([0.0, y, theta[0], theta[1], -w * cy, -w * cx, omega[0], omega[1], z[0], z[1]])


def load_steps(path: Path | str, settings: DataSettings | None = None) -> TrialSteps:
    """Read a trial bag and cut its walking run into step segments; IdentificationInputError when it cannot be
    fitted (no encoder data, a fall, no walking, fewer than 3 steps)."""
    s = settings or DataSettings()
    try:
        trial = load_trial(path)
    except TrialError as exc:
        raise IdentificationInputError(str(exc)) from None
    return steps_from_trial(trial, s)


def steps_from_trial(trial: TrialData, s: DataSettings) -> TrialSteps:
    name = trial.name
    et, eq = trial.encoder_times, trial.encoder_positions
    if et.size < 100 or not np.all(np.isfinite(eq)):
        raise IdentificationInputError(f"trial {name}: no usable encoder data ({et.size} samples)")
    beyond = np.nonzero(np.max(np.abs(eq), axis=1) > FALL_ANGLE)[0]
    if beyond.size:
        raise IdentificationInputError(
            f"trial {name}: the walker falls (a leg {math.degrees(float(np.max(np.abs(eq[beyond[0]])))):.0f} deg "
            f"from the ramp normal at t = {et[beyond[0]]:.2f} s); fit a bag of a run without a fall"
        )
    sections = [sec for sec in find_sections(et, trial.alpha) if sec.usable]
    if not sections:
        raise IdentificationInputError(
            f"trial {name}: not a walking trial (no section of alpha meets the thesis's "
            "walking criteria: step period 0.3-1 s, swing >= 20 deg, >= 4 steps)"
        )
    run = max(sections, key=lambda sec: sec.end - sec.start)
    analysis = analyze_arrays(et, eq, trial.accel_times, trial.accel_xyz, trial.geometry)
    steps = [
        st
        for st in analysis.steps
        if run.start - 0.5 <= st.heel_strike_time - st.step_period and st.heel_strike_time <= run.end + 0.5
    ]
    # the longest chain of consecutive steps (each starts at the previous one's heel strike)
    chains: list[list] = []
    for st in steps:
        if chains and abs(st.heel_strike_time - st.step_period - chains[-1][-1].heel_strike_time) < 1e-6:
            chains[-1].append(st)
        else:
            chains.append([st])
    chain = max(chains, key=len) if chains else []
    chain = chain[s.skip_steps :]
    if s.duration > 0 and chain:
        t_first = chain[0].heel_strike_time - chain[0].step_period
        chain = [st for st in chain if st.heel_strike_time <= t_first + s.duration + 1e-9]
    if len(chain) < MIN_STEPS:
        raise IdentificationInputError(
            f"trial {name}: {len(chain)} step(s) detected in its walking run, need at >= {MIN_STEPS}"
        )
    strikes = np.array([chain[0].heel_strike_time - chain[0].step_period] + [st.heel_strike_time for st in chain])
    lo = int(np.searchsorted(et, strikes[0] - 0.1))
    hi = int(np.searchsorted(et, strikes[-1] + s.node_offset * (strikes[-1] - strikes[-2]) + 0.1))
    t_run, th_run = et[lo:hi], eq[lo:hi].copy()
    # An incremental encoder counts edges: a reading of k counts means an angle in [k, k + 1) counts (the Q8's
    # counters, walker_daq.rig); its best estimate is the middle, half a count up. The simulator's sensor
    # model rounds instead (no bias).
    midpoint = s.encoder_midpoint == "on" or (s.encoder_midpoint == "auto" and trial.metadata.source == "rig")
    if midpoint:
        th_run += 0.5 * 2.0 * math.pi / ENCODER_COUNTS_PER_REV
    smooth, vel, acc, dt = _smooth(t_run, th_run, s.smoother_window)
    away = np.ones(t_run.size, dtype=bool)  # samples clear of the impacts (the smoother lags them)
    for t in strikes:
        away &= np.abs(t_run - t) > s.impact_guard
    quant = 2.0 * math.pi / ENCODER_COUNTS_PER_REV / math.sqrt(12.0)
    enc_noise = max(quant, float(np.sqrt(np.mean((th_run[away] - smooth[away]) ** 2))))
    # accelerometer at the encoder times (the rig and the sim publish them together)
    at, axyz = trial.accel_times, trial.accel_xyz
    ai = np.clip(np.searchsorted(at, t_run), 0, at.size - 1)
    matched = np.abs(at[ai] - t_run) < 0.25 * dt
    acc_run = axyz[ai, :2]
    use_acc = matched & away
    acc_smooth = savgol_filter(acc_run, max(5, int(round(s.smoother_window / dt)) | 1), 3, axis=0)
    acc_noise = float(np.sqrt(np.mean((acc_run[use_acc] - acc_smooth[use_acc]) ** 2))) if use_acc.any() else math.nan
    params = trial.params
    segments: list[StepSegment] = []
    periods = np.diff(strikes)
    for k in range(strikes.size - 1):
        offset = s.node_offset * periods[k]
        next_offset = s.node_offset * periods[min(k + 1, periods.size - 1)]
        t0, t1 = float(strikes[k] + offset), float(strikes[k + 1] + next_offset)
        sel = (t_run >= t0) & (t_run < t1)
        idx = np.nonzero(sel)[0]
        # the state at t0; at a heel strike the smoother's window must not straddle the impact: the smoothed
        # values half a window earlier, carried forward by one Taylor step
        j = max(0, int(np.searchsorted(t_run, t0 - (0.5 * s.smoother_window if offset == 0 else 0.0))) - 1)
        h = t0 - t_run[j]
        theta0 = smooth[j] + vel[j] * h + 0.5 * acc[j] * h * h
        omega0 = vel[j] + acc[j] * h
        k_strike = max(0, int(np.searchsorted(t_run, strikes[k])) - 1)
        strike_leg = 0 if smooth[k_strike, 0] > smooth[k_strike, 1] else 1
        # at the strike: the old stance leg with double support armed (2.3.2); after it: the striking leg alone
        support = (1 - strike_leg, True) if offset == 0 else (strike_leg, False)
        guess = _guess_state(params, theta0, omega0, support[0])
        local_acc = np.nonzero(use_acc[idx])[0]
        local_acc = local_acc[local_acc > 0]  # the model's mean acceleration needs the sample before
        segments.append(
            StepSegment(
                t0,
                t1,
                strike_leg,
                float(strikes[k]),
                float(strikes[k + 1]),
                support,
                t_run[idx],
                th_run[idx],
                local_acc,
                acc_run[idx][local_acc],
                guess,
            )
        )
    gait = {
        "step_period": float(np.mean([st.step_period for st in chain])),
        "step_length": float(np.mean([st.step_length for st in chain])),
        "hip_velocity": float(np.mean([st.hip_velocity for st in chain])),
    }
    noise = {"encoders": enc_noise, "accelerometer": acc_noise}
    smoothed = {"t": t_run, "theta": smooth, "theta_dot": vel, "theta_ddot": acc, "theta_raw": th_run}
    return TrialSteps(name, trial.path, params, segments, strikes, gait, noise, dt, smoothed, list(trial.warnings))
