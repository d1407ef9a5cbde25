"""One identification from a trial bag to a result: steps, fit, uncertainty, verdicts, gait of the fitted model.

:func:`identify` is ROS-free and JSON-friendly at the end (:meth:`IdentificationResult.to_dict`); the CLI
(:mod:`.cli`) and the study runner's ``evaluate`` (:func:`evaluate`) call it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walker_sim.params import ParameterError, WalkerParams, load_params

from ..postprocess.validation import model_gait
from .data import DataSettings, TrialSteps, load_steps
from .fit import FitOutcome, FitSettings, run_fit
from .parameters import DEFAULT_FREE, SYMBOLS, UNITS, ParameterMap, resolve_names
from .shooting import STATE_NAMES, ShootingProblem, simulate_segment
from .uncertainty import (
    Z_95,
    ParameterUncertainty,
    jacobian_uncertainty,
    parameter_information,
    profile_interval,
    verdict,
)

ProgressCallback = Callable[[str], None]
GAIT_KEYS = ("step_period", "step_length", "hip_velocity")


@dataclass(frozen=True)
class StudySettings:
    free: tuple[str, ...] = DEFAULT_FREE
    start: str | None = None  # parameter set name / YAML; None: the bag's own (metadata)
    accelerometer: bool = True
    heel_strikes: bool = True
    strike_sigma: float = 1e-3  # s, the heel-strike time's standard error (the pipeline's dating)
    rtol: float = 1e-8  # the segments' integration tolerance
    profile: tuple[str, ...] = ()  # parameters to profile ("all": every free one)
    profile_steps: tuple[float, ...] = (-2.0, -1.0, 1.0, 2.0)  # x the Jacobian 95 % half-width (or x ln 2)
    profile_nfev: int = 4
    gait: bool = True  # simulate the fitted model's settled gait (T, L, v)
    data: DataSettings = DataSettings()
    fit: FitSettings = FitSettings()


@dataclass
class IdentificationResult:
    trial: str
    bag: str
    converged: bool
    message: str
    start_params: WalkerParams
    fitted_params: WalkerParams | None
    parameters: list[ParameterUncertainty]
    correlation: np.ndarray
    singular_directions: list[dict]
    channels: dict[str, dict[str, float]]
    continuity_defects: dict[str, float]
    reduced_chi2: float
    residual_autocorrelation: float  # lag-1, encoders
    variance_factor: float  # s^2 of the intervals: max(chi2, 1) (1 + rho) / (1 - rho)
    measured_gait: dict[str, float]
    fitted_gait: dict[str, Any] | None
    start_gait: dict[str, Any] | None
    cost: float
    evaluations: dict[str, Any]
    wall_s: float
    segments: int
    noise: dict[str, float]
    trace: dict[str, np.ndarray] = field(default_factory=dict)  # measured vs model, for the figure
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        def clean(v: Any) -> Any:
            if isinstance(v, float):
                return v if math.isfinite(v) else (None if math.isnan(v) else ("inf" if v > 0 else "-inf"))
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, np.ndarray):
                return clean(v.tolist())
            if isinstance(v, (np.floating, np.integer)):
                return clean(v.item())
            return v

        params = []
        for p in self.parameters:
            params.append(
                {
                    "name": p.name,
                    "symbol": SYMBOLS.get(p.name, p.name),
                    "unit": UNITS.get(p.name, ""),
                    "estimate": p.estimate,
                    "start": p.start,
                    "ci95_jacobian": list(p.ci_jacobian),
                    "ci95_profile": list(p.ci_profile) if p.ci_profile is not None else None,
                    "profile": [list(x) for x in p.profile],
                    "sigma_u": p.sigma_u,
                    "at_bound": p.at_bound,
                    "verdict": p.verdict,
                    "reason": p.reason,
                }
            )
        return clean(
            {
                "format": "walker_identification/1",
                "trial": self.trial,
                "bag": self.bag,
                "converged": self.converged,
                "message": self.message,
                "start_params": self.start_params.name,
                "fitted_params": (
                    {k: v for k, v in self.fitted_params.to_dict().items() if k != "provenance"}
                    if self.fitted_params is not None
                    else None
                ),
                "parameters": params,
                "correlation": self.correlation,
                "singular_directions": self.singular_directions,
                "channels": self.channels,
                "continuity_defects": self.continuity_defects,
                "reduced_chi2": self.reduced_chi2,
                "residual_autocorrelation": self.residual_autocorrelation,
                "variance_factor": self.variance_factor,
                "measured_gait": self.measured_gait,
                "fitted_gait": self.fitted_gait,
                "start_gait": self.start_gait,
                "cost": self.cost,
                "evaluations": self.evaluations,
                "wall_s": self.wall_s,
                "segments": self.segments,
                "noise": self.noise,
                "warnings": self.warnings,
            }
        )


def _gait(params: WalkerParams) -> dict[str, Any]:
    row = model_gait(params, "hunt_crossley")
    return {k: row.get(k) for k in GAIT_KEYS + ("fell", "source")}


def _channels(problem: ShootingProblem, r: np.ndarray) -> dict[str, dict[str, Any]]:
    sig = {"encoders": problem.sigma_enc, "accelerometer": problem.sigma_acc, "heel_strike": problem.sigma_strike}
    unit = {"encoders": "rad", "accelerometer": "m/s^2", "heel_strike": "s"}
    out = {}
    for ch, rows in problem.channel_rows.items():
        if ch == "continuity" or not rows:
            continue
        rr = r[np.concatenate(rows)]
        out[ch] = {
            "n": int(rr.size),
            "rms_normalised": float(np.sqrt(np.mean(rr**2))),
            "rms": float(np.sqrt(np.mean(rr**2)) * sig[ch]),
            "max_abs": float(np.max(np.abs(rr)) * sig[ch]),
            "noise": float(sig[ch]),
            "unit": unit[ch],
        }
    return out


def _defects(problem: ShootingProblem, r: np.ndarray) -> dict[str, float]:
    rows = problem.channel_rows["continuity"]
    if not rows:
        return {}
    d = r[np.concatenate(rows)].reshape(-1, len(STATE_NAMES)) * problem_sigma()
    return {name: float(np.max(np.abs(d[:, i]))) for i, name in enumerate(STATE_NAMES)}


def problem_sigma() -> np.ndarray:
    from .shooting import CONTINUITY_SIGMA

    return CONTINUITY_SIGMA


def model_trace(problem: ShootingProblem, x: np.ndarray) -> dict[str, np.ndarray]:
    """Measured and fitted-model leg angles and rates of every segment, and the smoothed measurement (the
    figure's data)."""
    p = problem.packed(x[: problem.n_free])
    t, meas, model, rate = [], [], [], []
    for k, seg in enumerate(problem.segments):
        rows, _, _ = simulate_segment(p, problem.state(x, k), seg.support, seg.t0, seg.t1, seg.times, problem.rtol)
        n = seg.times.size
        t.append(seg.times)
        meas.append(seg.theta)
        model.append(rows[:n, 3:5])
        rate.append(rows[:n, 7:9])
    sm = problem.trial.smoothed
    return {
        "t": np.concatenate(t),
        "theta_measured": np.vstack(meas),
        "theta_model": np.vstack(model),
        "theta_dot_model": np.vstack(rate),
        "strikes": problem.trial.strike_times,
        "smooth_t": sm["t"],
        "smooth_theta_dot": sm["theta_dot"],
        "smooth_theta_ddot": sm["theta_ddot"],
    }


def identify(
    bag: Path | str,
    settings: StudySettings | None = None,
    *,
    steps: TrialSteps | None = None,
    progress: ProgressCallback | None = None,
    stop: Callable[[], bool] | None = None,
) -> IdentificationResult:
    """Fit the free parameters to one trial bag (IdentificationInputError for a bag that cannot be fitted,
    FitInterrupted after ``stop()``)."""
    s = settings or StudySettings()
    t_start = time.monotonic()
    free = resolve_names(s.free)
    trial = steps if steps is not None else load_steps(bag, s.data)
    start = load_params(s.start) if s.start else trial.params
    if progress:
        progress(
            f"{trial.name}: {len(trial.segments)} steps from t = {trial.strike_times[0]:.2f} s to "
            f"{trial.strike_times[-1]:.2f} s; fitting {', '.join(SYMBOLS.get(n, n) for n in free)} "
            f"from {start.name}"
        )
    pmap = ParameterMap(start, free)
    problem = ShootingProblem(
        trial,
        pmap,
        accelerometer=s.accelerometer,
        heel_strikes=s.heel_strikes,
        strike_sigma=s.strike_sigma,
        accel_mount_distance=s.data.accel_mount_distance,
        rtol=s.rtol,
    )
    outcome: FitOutcome = run_fit(problem, problem.initial_vector(), s.fit, stop=stop, progress=progress)
    n_free = pmap.size
    m, n = outcome.residual.size, problem.n_vars
    # the residuals are divided by each channel's noise, so the reduced chi-square is ~1 for a model that fits
    # to the noise; above 1 (a model error, a noise underestimated) it widens every interval, below 1 (a noise
    # overestimated) it is not allowed to narrow them
    chi2 = 2.0 * outcome.cost / max(m - n, 1)
    # the encoder residuals are not independent (quantisation errors repeat where a leg moves by less than a
    # count per sample): their lag-1 autocorrelation rho within the segments cuts the effective number of
    # samples by (1 - rho) / (1 + rho) (AR(1)), which widens the intervals by sqrt((1 + rho) / (1 - rho))
    rho = _lag1_autocorrelation(problem, outcome.residual)
    inflation = (1.0 + rho) / (1.0 - rho) if rho > 0 else 1.0
    s2 = max(chi2, 1.0) * inflation
    info = parameter_information(outcome.jacobian, n_free)
    sigma, cov, corr, directions = jacobian_uncertainty(info, s2)
    lo_b, hi_b = pmap.bounds()
    u = outcome.x[:n_free]
    params: list[ParameterUncertainty] = []
    for i, name in enumerate(free):
        lo_u, hi_u = u[i] - Z_95 * sigma[i], u[i] + Z_95 * sigma[i]
        ci = tuple(float(v) for v in pmap.values(_with(u, i, lo_u))[i : i + 1]) + tuple(
            float(v) for v in pmap.values(_with(u, i, hi_u))[i : i + 1]
        )
        at_bound = bool(u[i] <= lo_b[i] + 1e-6 or u[i] >= hi_b[i] - 1e-6)
        params.append(
            ParameterUncertainty(
                name,
                float(pmap.values(u)[i]),
                float(getattr(start, name)),
                float(u[i]),
                float(sigma[i]),
                (min(ci), max(ci)),
                at_bound=at_bound,
            )
        )
    if "all" in s.profile:
        profiled = free
    else:
        profiled = tuple(n for n in resolve_names(s.profile) if n in free) if s.profile else ()
    for name in profiled:
        i = free.index(name)
        width = Z_95 * sigma[i] if math.isfinite(sigma[i]) and sigma[i] > 0 else math.log(2.0)
        width = min(max(width, 1e-4), math.log(2.0))
        points = []
        for step in s.profile_steps:
            ui = float(np.clip(u[i] + step * width, lo_b[i], hi_b[i]))
            if progress:
                progress(f"{trial.name}: profile of {SYMBOLS.get(name, name)} at {pmap.values(_with(u, i, ui))[i]:.5g}")
            refit = run_fit(
                problem,
                outcome.x,
                FitSettings(max_nfev=s.profile_nfev, ftol=s.fit.ftol, xtol=s.fit.xtol, gtol=s.fit.gtol),
                fixed={i: ui},
                prefit=False,
                stop=stop,
                final_jacobian=False,
            )
            points.append((ui, max(0.0, 2.0 * (refit.cost - outcome.cost) / s2)))
        lo_u, hi_u = profile_interval(points, float(u[i]))
        p = params[i]
        p.profile = [(float(pmap.values(_with(u, i, a))[i]), float(d)) for a, d in sorted(points)]
        ends = [
            float(pmap.values(_with(u, i, v))[i]) if math.isfinite(v) else (-math.inf if v < 0 else math.inf)
            for v in (lo_u, hi_u)
        ]
        if pmap.is_log(name):  # exp(-inf) = 0: an open lower end of a positive parameter
            ends[0] = ends[0] if math.isfinite(lo_u) else 0.0
            ends[1] = ends[1] if math.isfinite(hi_u) else math.inf
        p.ci_profile = (ends[0], ends[1])
        if pmap.is_log(name) and not math.isfinite(lo_u) and not math.isfinite(hi_u):
            p.ci_profile = (0.0, math.inf)
    for i, p in enumerate(params):
        reason = None
        for d in directions:
            comps = np.array(d["components"])
            if abs(comps[i]) > 0.2:
                others = [SYMBOLS.get(free[j], free[j]) for j in np.nonzero(np.abs(comps) > 0.2)[0] if j != i]
                reason = f"a near-singular Jacobian direction (eigenvalue ratio {d['eigenvalue_ratio']:.1e})" + (
                    f" shared with {', '.join(others)}" if others else ": the measured kinematics do not depend on it"
                )
        p.verdict, p.reason = verdict(p, reason)
    fitted = None
    warnings = list(trial.warnings)
    try:
        fitted = pmap.params(u, name=f"identified_{trial.name}".replace("#", ""))
    except ParameterError as exc:
        warnings.append(f"the fitted parameters are not a valid walker: {exc}")
    fitted_gait = start_gait = None
    if s.gait and fitted is not None and outcome.converged:
        if progress:
            progress(f"{trial.name}: the fitted model's settled gait")
        fitted_gait = _gait(fitted)
        start_gait = _gait(start)
    r = outcome.residual
    return IdentificationResult(
        trial=trial.name,
        bag=str(trial.path),
        converged=outcome.converged,
        message=outcome.message,
        start_params=start,
        fitted_params=fitted,
        parameters=params,
        correlation=corr,
        singular_directions=directions,
        channels=_channels(problem, r),
        continuity_defects=_defects(problem, r),
        reduced_chi2=float(chi2),
        residual_autocorrelation=rho,
        variance_factor=float(s2),
        measured_gait=trial.measured_gait,
        fitted_gait=fitted_gait,
        start_gait=start_gait,
        cost=outcome.cost,
        evaluations={
            "least_squares_nfev": outcome.nfev,
            "least_squares_njev": outcome.njev,
            "segment_simulations": outcome.segment_simulations,
            "segments": problem.n_seg,
            "equivalent_trial_simulations": outcome.segment_simulations / max(problem.n_seg, 1),
            "stages_wall_s": outcome.stage_wall_s,
            "fit_wall_s": outcome.wall_s,
        },
        wall_s=time.monotonic() - t_start,
        segments=problem.n_seg,
        noise=dict(trial.noise),
        trace=model_trace(problem, outcome.x),
        warnings=warnings,
    )


def _lag1_autocorrelation(problem: ShootingProblem, r: np.ndarray) -> float:
    """Lag-1 autocorrelation of the encoder residuals, each leg within each segment (clipped to [0, 0.95])."""
    num = den = 0.0
    for rows in problem.channel_rows["encoders"]:
        e = r[rows].reshape(-1, 2)
        e = e - e.mean(axis=0)
        num += float(np.sum(e[1:] * e[:-1]))
        den += float(np.sum(e * e))
    return float(np.clip(num / den, 0.0, 0.95)) if den > 0 else 0.0


def _with(u: np.ndarray, i: int, value: float) -> np.ndarray:
    v = u.copy()
    v[i] = value
    return v


def evaluate(payload: dict) -> dict:
    """The study runner's evaluation (walker_analysis.stability.runner): one bag -> the JSON record."""
    from .data import IdentificationInputError

    settings = settings_from_payload(payload)
    try:
        result = identify(payload["bag"], settings)
    except IdentificationInputError as exc:
        return {"outcome": "refused", "error": str(exc)}
    record = result.to_dict()
    record["trace"] = {k: np.asarray(v).tolist() for k, v in result.trace.items()}
    return record


def settings_payload(s: StudySettings) -> dict:
    """The JSON-able form of the settings (a study runner payload without its bag)."""
    return {
        "free": list(s.free),
        "start": s.start,
        "accelerometer": s.accelerometer,
        "heel_strikes": s.heel_strikes,
        "strike_sigma": s.strike_sigma,
        "rtol": s.rtol,
        "profile": list(s.profile),
        "gait": s.gait,
        "duration": s.data.duration,
        "skip_steps": s.data.skip_steps,
        "encoder_midpoint": s.data.encoder_midpoint,
        "node_offset": s.data.node_offset,
        "max_nfev": s.fit.max_nfev,
    }


def settings_from_payload(payload: dict) -> StudySettings:
    d = DataSettings(
        duration=payload.get("duration", 20.0),
        skip_steps=payload.get("skip_steps", 1),
        encoder_midpoint=payload.get("encoder_midpoint", "auto"),
        node_offset=payload.get("node_offset", DataSettings.node_offset),
    )
    return StudySettings(
        free=tuple(payload["free"]),
        start=payload.get("start"),
        accelerometer=payload.get("accelerometer", True),
        heel_strikes=payload.get("heel_strikes", True),
        strike_sigma=payload.get("strike_sigma", 1e-3),
        rtol=payload.get("rtol", 1e-8),
        profile=tuple(payload.get("profile", ())),
        gait=payload.get("gait", True),
        data=d,
        fit=FitSettings(max_nfev=payload.get("max_nfev", FitSettings.max_nfev)),
    )


def bags_payloads(bags: Sequence[str], settings: StudySettings) -> list[dict]:
    return [dict(settings_payload(settings), bag=str(b)) for b in bags]
