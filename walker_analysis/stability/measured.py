"""Data-driven stability of a measured trial, without the model: what a recorded rig trial alone can tell.

From the trial's sensors only (encoders -> inner-leg angle alpha, accelerometer -> heel strikes through the live
node's gait code :func:`walker_analysis.gait_estimation.analyze_arrays`, inclinometer -> leg 1's angle phi):

* **Step-to-step variability**: mean, standard deviation and coefficient of variation of the step period,
  length and average hip velocity (3.1)-(3.4).
* **Maximum Floquet multiplier from Poincare return maps** of the measured state. Section: mid-swing, alpha = 0
  (legs together: phi is then the angle of both legs, independent of which leg is in stance). Measured state
  x_k = (phi, |alpha'|, phi') there: the three slow coordinates (angle and both leg rates) of the section. The inclinometer is on leg 1 only, so the step map differs between odd and even
  steps; the stride map x_{k+2} = B x_k + c (least squares over steps) is the same every stride and its
  eigenvalues are the squares of the step map's (a symmetric gait): lambda_max = sqrt(max |eig B|).
* **Maximum finite-time Lyapunov exponent of alpha(t)** by Rosenstein's method (Rosenstein, Collins, De Luca
  1993): delay embedding, nearest neighbours more than a step period apart, slope of the mean log divergence
  over the first ``horizon_steps`` step periods (1/s).

A measured trial is only informative about the multipliers when the gait is disturbed: the simulated trials
of :func:`simulate_disturbed_trial` kick the walker's velocities at every heel strike (a rough ramp), then go
through the sensor model with noise (:mod:`walker_sim.sensors`) into a bag (the study starts from the bag).
The model-based references: :func:`model_floquet_multipliers` (finite-difference Jacobian of the heel-strike
Poincare map of the proposed model) and the same Rosenstein estimate on the model's exact alpha(t).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from scipy.spatial import cKDTree

from walker_sim.gait import StepRecord
from walker_sim.params import WalkerParams
from walker_sim.sensors import SensorConfig, SensorModel
from walker_sim.simulation import Simulator

from ..gait import analyze_arrays


class MeasuredTrialError(ValueError):
    """A trial cannot give the data-driven measures (too few steps or sections); says what is missing."""


# ---------------------------------------------------------------------------------------------------------
# the trial, from a bag

@dataclass(frozen=True)
class MeasuredTrial:
    name: str
    params: WalkerParams                   # from the trial metadata (geometry for the gait code)
    encoder_times: np.ndarray              # s
    alpha: np.ndarray                      # inner-leg angle at encoder_times, rad
    incl_times: np.ndarray                 # s
    inclination: np.ndarray                # leg 1 from the ramp normal, rad (calibrated when the bag allows)
    steps: list[StepRecord]                # analyze_arrays: the live node's steps
    strike_times: np.ndarray               # s, every detected heel strike
    warnings: list[str] = field(default_factory=list)

    @property
    def sample_period(self) -> float:
        return float(np.median(np.diff(self.encoder_times)))


def load_measured_trial(path: str | Path) -> MeasuredTrial:
    """Read a trial bag (walker/encoders, walker/accelerometer, walker/inclinometer + trial metadata) and run
    the live node's gait code over it. Raises postprocess.trial.TrialError for an unusable bag."""
    from ..postprocess.trial import load_trial
    trial = load_trial(path)
    analysis = analyze_arrays(trial.encoder_times, trial.encoder_positions, trial.accel_times, trial.accel_xyz,
                              trial.geometry)
    strikes = analysis.strikes[:, 0] if analysis.strikes.size else np.zeros(0)
    return MeasuredTrial(trial.name, trial.params, trial.encoder_times, trial.alpha, trial.incl_times,
                         trial.inclination, analysis.steps, strikes, list(trial.warnings))


# ---------------------------------------------------------------------------------------------------------
# step-to-step variability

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


# ---------------------------------------------------------------------------------------------------------
# Poincare return map at mid-swing

@dataclass(frozen=True)
class Sections:
    times: np.ndarray          # s, alpha = 0 crossings
    states: np.ndarray         # (n, 3): phi [rad], |alpha'| [rad/s], phi' [rad/s]
    direction: np.ndarray      # +1 alpha rising (leg 1 swings forward), -1 falling


def midswing_sections(times: np.ndarray, alpha: np.ndarray, incl_times: np.ndarray, inclination: np.ndarray,
                      smooth_window_s: float = 0.04, min_gap_s: float = 0.15) -> Sections:
    """alpha = 0 crossings (linear interpolation) with phi and |alpha'| there.

    alpha' is the slope of a least-squares line over ``smooth_window_s`` around the crossing (the encoders are
    quantised); phi is the inclinometer averaged over the same window. Crossings closer than ``min_gap_s``
    (quantisation chatter at the zero) are merged into the first.
    """
    a = np.asarray(alpha, dtype=float)
    t = np.asarray(times, dtype=float)
    positive = a >= 0.0                      # (quantised encoders often read exactly 0)
    idx = np.nonzero(positive[:-1] != positive[1:])[0]
    keep: list[int] = []
    for i in idx:
        if not keep or t[i] - t[keep[-1]] > min_gap_s:
            keep.append(int(i))
    rows, tc, dirs = [], [], []
    half = 0.5 * smooth_window_s
    for i in keep:
        t0 = t[i] - a[i] * (t[i + 1] - t[i]) / (a[i + 1] - a[i])
        w = (t > t0 - half) & (t < t0 + half)
        wi = (incl_times > t0 - half) & (incl_times < t0 + half)
        if w.sum() < 3 or wi.sum() < 1:
            continue
        slope = np.polyfit(t[w] - t0, a[w], 1)[0]
        phi_rate = np.polyfit(incl_times[wi] - t0, inclination[wi], 1)[0] if wi.sum() >= 3 else math.nan
        rows.append((float(np.mean(inclination[wi])), abs(slope), float(phi_rate)))
        tc.append(t0)
        dirs.append(1 if a[i + 1] > a[i] else -1)
    return Sections(np.array(tc), np.array(rows).reshape(-1, 3), np.array(dirs, dtype=int))


def _chains(sections: Sections, max_gap_s: float) -> list[np.ndarray]:
    """Index runs of consecutive sections (alternating direction, no gap) - one per uninterrupted walk."""
    runs, current = [], [0] if sections.times.size else []
    for k in range(1, sections.times.size):
        ok = (sections.times[k] - sections.times[k - 1] <= max_gap_s
              and sections.direction[k] != sections.direction[k - 1])
        if ok:
            current.append(k)
        else:
            runs.append(np.array(current))
            current = [k]
    if current:
        runs.append(np.array(current))
    return runs


def _stride_map_eigenvalues(X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, float]:
    """Eigenvalues of B in Y = B X + c (least squares, in standardised coordinates) and the residual std."""
    finite = np.isfinite(X).all(axis=1) & np.isfinite(Y).all(axis=1)
    X, Y = X[finite], Y[finite]
    mean = X.mean(axis=0)
    scale = X.std(axis=0)
    scale[scale == 0] = 1.0
    Z = np.column_stack(((X - mean) / scale, np.ones(X.shape[0])))
    coef, *_ = np.linalg.lstsq(Z, (Y - mean) / scale, rcond=None)
    resid = (Y - mean) / scale - Z @ coef
    return np.linalg.eigvals(coef[:-1].T), float(resid.std())


def return_map_multiplier(sections: Sections, skip_sections: int = 10, max_gap_s: float = 1.5,
                          coordinates: Sequence[int] = (0, 1, 2)) -> dict[str, Any]:
    """Maximum Floquet multiplier |lambda| of the step map from least-squares stride maps of the sections.

    x_{k+2} = B x_k + c over the pairs of each parity (leg 1 swinging / in stance at mid-swing: the
    inclinometer reads differently, so each parity has its own B; both have the eigenvalues lambda_i^2) in each
    uninterrupted chain, after ``skip_sections`` (the start-up transient). Per parity
    |lambda_max| = sqrt(max |eig B|); ``max_multiplier`` is their mean.
    """
    pairs: dict[int, tuple[list, list]] = {1: ([], []), -1: ([], [])}
    for run in _chains(sections, max_gap_s):
        run = run[skip_sections:]
        for start in (0, 1):
            sub = run[start::2]
            if sub.size >= 2:
                d = int(sections.direction[sub[0]])
                pairs[d][0].append(sections.states[sub[:-1]][:, list(coordinates)])
                pairs[d][1].append(sections.states[sub[1:]][:, list(coordinates)])
    per_parity: dict[str, Any] = {}
    estimates = []
    for d, (X, Y) in pairs.items():
        n = sum(x.shape[0] for x in X)
        if n < 8:
            continue
        eig, resid = _stride_map_eigenvalues(np.vstack(X), np.vstack(Y))
        lam = math.sqrt(float(np.max(np.abs(eig))))
        estimates.append(lam)
        per_parity["leg1_swing" if d > 0 else "leg1_stance"] = {
            "max_multiplier": lam, "stride_eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
            "stride_pairs": n, "residual_std": resid}
    if not estimates:
        n = sum(sum(x.shape[0] for x in X) for X, _ in pairs.values())
        raise MeasuredTrialError(f"the return map needs >= 8 stride pairs of one parity after the transient, "
                                 f"the trial has {n} in all")
    return {"max_multiplier": float(np.mean(estimates)), "parities": per_parity}


# ---------------------------------------------------------------------------------------------------------
# Rosenstein

def delay_embed(x: np.ndarray, dimension: int, lag: int) -> np.ndarray:
    """Delay vectors (n - (d-1) lag, d) of a scalar series."""
    n = x.size - (dimension - 1) * lag
    if n <= 0:
        raise MeasuredTrialError(f"series of {x.size} samples too short for dimension {dimension}, lag {lag}")
    return np.column_stack([x[i * lag:i * lag + n] for i in range(dimension)])


def rosenstein_lyapunov(x: np.ndarray, dt: float, mean_period_s: float, *, dimension: int = 5,
                        lag_s: float | None = None, horizon_steps: float = 0.5, fit_start_s: float = 0.0
                        ) -> dict[str, Any]:
    """Maximum finite-time Lyapunov exponent [1/s] of a series by Rosenstein's method.

    Embedding: ``dimension`` delays of ``lag_s`` (default a quarter of the mean step period). Each point's
    nearest neighbour more than one mean period away in time; d_j(i) their distance i samples later;
    y(i) = <ln d_j(i)>; the exponent is the least-squares slope of y over [fit_start_s, horizon_steps x period]
    (the gait's short-term exponent: from 0 over half a step; a chaotic system's: after the initial transient,
    e.g. Lorenz from 0.5 s, checked in test_measured.py).
    """
    x = np.asarray(x, dtype=float)
    lag = max(1, int(round((lag_s if lag_s is not None else 0.25 * mean_period_s) / dt)))
    Y = delay_embed(x, dimension, lag)
    horizon = max(2, int(round(horizon_steps * mean_period_s / dt)))
    m = Y.shape[0] - horizon
    if m < 10:
        raise MeasuredTrialError("series too short for the Rosenstein horizon")
    tree = cKDTree(Y[:m])
    k = 12
    dist, nbr = tree.query(Y[:m], k=k)
    exclusion = int(round(mean_period_s / dt))
    idx = np.arange(m)
    chosen = np.full(m, -1)
    for j in range(1, k):
        ok = (chosen < 0) & (np.abs(nbr[:, j] - idx) > exclusion) & (dist[:, j] > 0)
        chosen[ok] = nbr[ok, j]
    valid = chosen >= 0
    if valid.sum() < 10:
        # few close neighbours outside the exclusion window in the k nearest: a full search for the rest
        for i in np.nonzero(~valid)[0]:
            d = np.linalg.norm(Y[:m] - Y[i], axis=1)
            d[max(0, i - exclusion):i + exclusion + 1] = np.inf
            chosen[i] = int(np.argmin(d))
        valid = np.isfinite(chosen)
    a, b = idx[valid], chosen[valid]
    steps = np.arange(horizon + 1)
    logd = np.empty(steps.size)
    for s in steps:
        d = np.linalg.norm(Y[a + s] - Y[b + s], axis=1)
        logd[s] = np.mean(np.log(d[d > 0]))
    first = min(int(round(fit_start_s / dt)), horizon - 2)
    slope = np.polyfit(steps[first:] * dt, logd[first:], 1)[0]
    return {"lyapunov_per_s": float(slope), "lyapunov_per_step": float(slope * mean_period_s),
            "divergence_time_s": (steps * dt).tolist(), "mean_log_divergence": logd.tolist(),
            "pairs": int(valid.sum()), "dimension": dimension, "lag_s": lag * dt}


# ---------------------------------------------------------------------------------------------------------
# simulated disturbed trials and the model-based references

@dataclass(frozen=True)
class DisturbedTrial:
    rows: np.ndarray                  # SAMPLE_COLUMNS rows at the sample rate (the model's truth)
    steps: list[StepRecord]
    fell: str | None


def simulate_disturbed_trial(params: WalkerParams, state: np.ndarray, support: tuple[int, bool] | None,
                             n_steps: int, kick_std: float, sample_rate: float = 1000.0, seed: int = 0,
                             wall_time_limit: float = 120.0) -> DisturbedTrial:
    """Walk ``n_steps`` steps from a heel-strike state; at each heel strike the hip velocity and the leg rates
    are multiplied by (1 + N(0, kick_std)) each (process noise: a rough ramp). Samples every 1/sample_rate s."""
    import time as _time
    rng = np.random.default_rng(seed)
    dt = 1.0 / sample_rate
    deadline = _time.monotonic() + wall_time_limit
    rows, steps, t0, fell = [], [], 0.0, None
    q, sup = np.array(state, dtype=float), support
    x_offset = 0.0
    while len(steps) < n_steps and fell is None:
        if _time.monotonic() > deadline:
            fell = f"wall-time limit {wall_time_limit:g} s after {len(steps)} steps"
            break
        sim = Simulator(params, "hunt_crossley", q, initial_support=sup)
        k0 = int(math.ceil(t0 / dt - 1e-9))
        local = np.arange(k0, k0 + int(3.0 / dt)) * dt - t0
        local = local[local >= 0]
        t = 0.0
        pending = local
        while not sim.heel_strikes and sim.fell is None and t < 3.0:
            t += 0.25
            adv = sim.advance(t, pending[pending <= t])
            pending = pending[pending > t]
            part = adv.samples[adv.samples[:, 0] < (sim.heel_strikes[0].time if sim.heel_strikes else np.inf)]
            if part.size:
                part = part.copy()
                part[:, 0] += t0
                part[:, 1] += x_offset
                rows.append(part)
        if not sim.heel_strikes:
            fell = sim.fell or "no heel strike within 3 s"
            break
        strike = sim.heel_strikes[0]
        period = strike.time
        steps.append(StepRecord(index=len(steps) + 1, heel_strike_time=t0 + period, stance_leg=strike.leg + 1,
                                step_period=period, step_length=math.nan,
                                hip_velocity=float((strike.sample[1] - q[0]) / period),
                                lead_angle=float(strike.sample[3 + strike.leg]),
                                trail_angle=float(strike.sample[3 + 1 - strike.leg])))
        x_offset += float(strike.sample[1] - q[0])
        q, sup = sim.handoff()
        q[4:8] *= 1.0 + kick_std * rng.standard_normal(4)
        t0 += period
    out = np.vstack(rows) if rows else np.zeros((0, 13))
    return DisturbedTrial(out, steps, fell)


def sensor_readings(rows: np.ndarray, params: WalkerParams, sample_rate: float, config: SensorConfig | None = None
                    ) -> dict[str, np.ndarray]:
    """The rig's sensors on the model's samples (encoder quantisation, accelerometer noise, X3M inclinometer)."""
    model = SensorModel(config or SensorConfig(), params.ramp_angle, params.gravity, 1.0 / sample_rate)
    return model.read(rows)


def write_disturbed_trial_bag(path: str | Path, trial: DisturbedTrial, params: WalkerParams, sample_rate: float,
                              sensor_config: SensorConfig | None = None, label: str = "disturbed",
                              simulation: dict[str, Any] | None = None) -> Path:
    """The trial's sensor readings as a trial bag with trial metadata (source: simulation)."""
    from walker_daq.bags.metadata import TrialMetadata, software_info
    from ..postprocess.synthetic import write_trial_bag
    out = sensor_readings(trial.rows, params, sample_rate, sensor_config)
    meta = TrialMetadata(trial_label=label, source="simulation", software=software_info(),
                         params_name=params.name, walker_params=params.to_dict(), ramp_angle=float(params.ramp_angle),
                         operator_notes="disturbed gait for the data-driven stability study (stability.measured)",
                         simulation=dict(simulation or {}, model="hunt_crossley", sample_rate=sample_rate))
    return write_trial_bag(path, trial.rows[:, 0], out["encoder_angles"], out["specific_force"],
                           out["inclination"], meta)


def heel_strike_map(params: WalkerParams, state: np.ndarray, support: tuple[int, bool],
                    rtol: float = 1e-9) -> np.ndarray:
    """One step of the proposed model's heel-strike Poincare map: the next heel-strike state (x reset to 0)."""
    sim = Simulator(params, "hunt_crossley", state, initial_support=support, rtol=rtol)
    t = 0.0
    while not sim.heel_strikes and sim.fell is None and t < 3.0:
        t += 0.5
        sim.advance(t)
    if not sim.heel_strikes:
        raise MeasuredTrialError(f"no heel strike from the perturbed state: {sim.fell}")
    q = sim.heel_strikes[0].sample[1:11].copy()
    q[0] = 0.0
    return q


def _mirror(q: np.ndarray) -> np.ndarray:
    # the symmetric walker: swap the legs (angles, rates, bristles) to compare consecutive steps
    m = q.copy()
    m[[2, 3]], m[[6, 7]], m[[8, 9]] = q[[3, 2]], q[[7, 6]], q[[9, 8]]
    return m


def _foot_depth(params: WalkerParams, theta: float) -> float:
    # c_y of (2.14): depth of a foot's lowest point below the hip
    return (params.leg_length * math.cos(theta)
            - params.foot_radius * (math.cos(theta - params.foot_offset) - 1.0))


def model_floquet_multipliers(params: WalkerParams, state: np.ndarray, support: tuple[int, bool],
                              relative_step: float = 1e-4) -> np.ndarray:
    """Floquet multipliers of the gait from the central-difference Jacobian of the heel-strike map.

    ``state`` is a heel-strike state on the gait (Simulator.handoff: the striking foot just touches). The map
    is taken on the heel-strike surface: coordinates u = (theta1, theta2, x', y', theta1', theta2'), with the
    hip height y set so that the striking foot keeps its contact height (perturbing y alone would lift the
    foot off the surface and make it strike again at once). The image is mirrored (legs swapped) so that
    consecutive steps are compared in the same leg order; the bristle states z relax within ms and are left.
    Returns the 6 eigenvalues sorted by decreasing modulus.
    """
    base = np.array(state, dtype=float)
    lead = 1 - int(support[0])
    height = base[1] - _foot_depth(params, base[2 + lead])      # contact height of the striking foot, m

    def on_surface(u: np.ndarray) -> np.ndarray:
        q = base.copy()
        q[2:8] = u
        q[1] = height + _foot_depth(params, q[2 + lead])
        return q

    u0 = base[2:8]
    scale = np.maximum(np.abs(u0), [1e-2, 1e-2, 1e-2, 1e-2, 1e-1, 1e-1])
    J = np.zeros((6, 6))
    for j in range(6):
        h = relative_step * scale[j]
        du = np.zeros(6)
        du[j] = h
        fp = _mirror(heel_strike_map(params, on_surface(u0 + du), support))
        fm = _mirror(heel_strike_map(params, on_surface(u0 - du), support))
        J[:, j] = (fp[2:8] - fm[2:8]) / (2 * h)
    eig = np.linalg.eigvals(J)
    return eig[np.argsort(-np.abs(eig))]


# ---------------------------------------------------------------------------------------------------------
# the study: one evaluation per trial (a given bag, or a simulated disturbed trial written to a bag first)

ROSENSTEIN_SAMPLE_PERIOD_S = 0.004     # alpha decimated to ~250 Hz: ~120 samples a step is plenty


def analyse_trial(trial: MeasuredTrial) -> dict[str, Any]:
    """The three data-driven measures of a trial: variability, return-map multiplier, Rosenstein exponent."""
    variability = step_variability(trial.steps)
    period = variability["step_period_mean_s"]
    sections = midswing_sections(trial.encoder_times, trial.alpha, trial.incl_times, trial.inclination)
    return_map = return_map_multiplier(sections)
    dec = max(1, int(round(ROSENSTEIN_SAMPLE_PERIOD_S / trial.sample_period)))
    ros = rosenstein_lyapunov(trial.alpha[::dec], trial.sample_period * dec, period)
    return {"variability": variability, "return_map": return_map, "sections": int(sections.times.size),
            "rosenstein": ros,
            "section_states": sections.states.tolist(), "section_direction": sections.direction.tolist()}


def evaluate_measured(payload: dict) -> dict:
    """Runner evaluation of one trial.

    payload ``{"bag": path}``: a recorded trial (the model references are added when its metadata has the walker
    and ``"model_reference": true``). payload ``{"params": name, "bag": path, "steps", "kick_std", "seed",
    "sample_rate"}``: simulate a disturbed trial of that walker, write it to ``bag`` (sensor noise seeded by
    ``seed``), then analyse the bag; the model-based values are computed on the same walker and compared.
    """
    import shutil
    import time as _time
    start = _time.perf_counter()
    bag = Path(payload["bag"])
    model: dict[str, Any] = {}
    try:
        if "params" in payload:
            from .seed import seed_from_params, settle
            seed = settle(seed_from_params(payload["params"]), steps=int(payload.get("settle_steps", 40)))
            rate = float(payload.get("sample_rate", 1000.0))
            trial = simulate_disturbed_trial(seed.params, seed.state, seed.support, int(payload.get("steps", 300)),
                                             float(payload.get("kick_std", 0.01)), rate,
                                             seed=int(payload.get("seed", 0)),
                                             wall_time_limit=float(payload.get("wall_time_limit", 300.0)))
            if trial.fell is not None:
                return {"outcome": "fell", "step": len(trial.steps), "error": trial.fell}
            if bag.exists():
                shutil.rmtree(bag) if bag.is_dir() else bag.unlink()
            write_disturbed_trial_bag(bag, trial, seed.params, rate,
                                      SensorConfig(seed=int(payload.get("seed", 0))),
                                      label=f"disturbed seed {payload.get('seed', 0)}",
                                      simulation={"kick_std": payload.get("kick_std", 0.01),
                                                  "seed": payload.get("seed", 0)})
            exact_alpha = trial.rows[:, 3] - trial.rows[:, 4]
            period = float(np.mean([s.step_period for s in trial.steps]))
            dec = max(1, int(round(ROSENSTEIN_SAMPLE_PERIOD_S * rate)))
            model["rosenstein_exact_alpha_per_s"] = rosenstein_lyapunov(
                exact_alpha[::dec], dec / rate, period)["lyapunov_per_s"]
            model["step_period_cv_truth"] = float(np.std([s.step_period for s in trial.steps], ddof=1) / period)
            multipliers = model_floquet_multipliers(seed.params, seed.state, seed.support)
            model["floquet_multipliers_abs"] = np.abs(multipliers).tolist()
            model["max_floquet_multiplier"] = float(np.abs(multipliers[0]))
        measured = load_measured_trial(bag)
        result = analyse_trial(measured)
        if "params" not in payload and payload.get("model_reference"):
            from .seed import seed_from_bag, settle
            seed = settle(seed_from_bag(bag), steps=40)
            multipliers = model_floquet_multipliers(seed.params, seed.state, seed.support)
            model["floquet_multipliers_abs"] = np.abs(multipliers).tolist()
            model["max_floquet_multiplier"] = float(np.abs(multipliers[0]))
    except MeasuredTrialError as exc:
        return {"outcome": "too_few_steps", "error": str(exc)}
    except Exception as exc:           # noqa: BLE001 - a bad bag or seed is this trial's result
        from ..postprocess.trial import TrialError
        from .seed import SeedError
        if isinstance(exc, (TrialError, SeedError, FileNotFoundError)):
            return {"outcome": "bad_input", "error": f"{type(exc).__name__}: {exc}"}
        raise
    result.update({"outcome": "ok", "trial": measured.name, "bag": str(bag), "warnings": measured.warnings,
                   "model": model, "wall_s": _time.perf_counter() - start})
    if model.get("max_floquet_multiplier") is not None:
        result["agreement"] = agreement(result, model, int(result["return_map"]["parities"].get(
            "leg1_stance", result["return_map"]["parities"].get("leg1_swing"))["stride_pairs"]))
    return result


def multiplier_tolerance(stride_pairs: int, multiplier: float) -> float:
    """Tolerance on the measured max multiplier: 3 standard errors of the stride-map estimate, >= 0.15.

    The kicks make the stride map's regression noise ~ its signal (residual std ~ 1 in standardised units),
    so an eigenvalue of B has a standard error ~ 1/sqrt(n) for n pairs of one parity; lambda = sqrt(mu)
    carries it as d lambda = d mu / (2 lambda); two parities are averaged (/ sqrt 2): 0.20 at 300 steps
    for lambda = 0.45. The floor covers the estimator's systematic error: three measured coordinates for three
    slow modes of similar modulus (0.45, 0.43) and attenuation by the inclinometer's errors; measured over
    6 seeds: mean 0.451 (150 steps), 0.461 (300), 0.381 (600) for a model value of 0.451
    (docs/stability_studies.md).
    """
    return max(MULTIPLIER_TOLERANCE_FLOOR,
               3.0 / math.sqrt(stride_pairs) / (2.0 * max(multiplier, 0.1)) / math.sqrt(2.0))


MULTIPLIER_TOLERANCE_FLOOR = 0.15
ROSENSTEIN_RELATIVE_TOLERANCE = 0.10   # measured alpha (7200 cpr encoders) vs the model's exact alpha


def agreement(result: dict[str, Any], model: dict[str, Any], stride_pairs: int) -> dict[str, Any]:
    """Measured vs model-based values with their tolerances and pass flags."""
    lam_m, lam = result["return_map"]["max_multiplier"], model["max_floquet_multiplier"]
    tol = multiplier_tolerance(stride_pairs, lam)
    out: dict[str, Any] = {"multiplier_difference": lam_m - lam, "multiplier_tolerance": tol,
                           "multiplier_ok": abs(lam_m - lam) <= tol}
    if "rosenstein_exact_alpha_per_s" in model:
        ref = model["rosenstein_exact_alpha_per_s"]
        rel = result["rosenstein"]["lyapunov_per_s"] / ref - 1.0
        out.update({"rosenstein_relative_difference": rel, "rosenstein_tolerance": ROSENSTEIN_RELATIVE_TOLERANCE,
                    "rosenstein_ok": abs(rel) <= ROSENSTEIN_RELATIVE_TOLERANCE})
    if "step_period_cv_truth" in model:
        cv, ref = result["variability"]["step_period_cv"], model["step_period_cv_truth"]
        out.update({"period_cv_relative_difference": cv / ref - 1.0, "period_cv_tolerance": 0.05,
                    "period_cv_ok": abs(cv / ref - 1.0) <= 0.05})
    return out
