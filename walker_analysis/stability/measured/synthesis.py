"""Simulated disturbed trials: the proposed model kicked at every heel strike (a rough ramp), read through
the sensor model with noise (:mod:`walker_sim.sensors`) and written to a trial bag (the study starts from the bag)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from walker_sim.gait import StepRecord
from walker_sim.params import WalkerParams
from walker_sim.sensors import SensorConfig, SensorModel
from walker_sim.simulation import Simulator


@dataclass(frozen=True)
class DisturbedTrial:
    rows: np.ndarray  # SAMPLE_COLUMNS rows at the sample rate (the model's truth)
    steps: list[StepRecord]
    fell: str | None


def simulate_disturbed_trial(
    params: WalkerParams,
    state: np.ndarray,
    support: tuple[int, bool] | None,
    n_steps: int,
    kick_std: float,
    sample_rate: float = 1000.0,
    seed: int = 0,
    wall_time_limit: float = 120.0,
) -> DisturbedTrial:
    """Walk ``n_steps`` steps from a heel-strike state; at each heel strike the hip velocity and the leg rates
    are multiplied by (1 + N(0, kick_std)) each (process noise: a rough ramp). Samples every 1/sample_rate s."""
    import time as _time

    rng = np.random.default_rng(seed)
    dt = 1.0 / sample_rate
    deadline = _time.monotonic() + wall_time_limit
    steps: list[StepRecord]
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
        steps.append(
            StepRecord(
                index=len(steps) + 1,
                heel_strike_time=t0 + period,
                stance_leg=strike.leg + 1,
                step_period=period,
                step_length=math.nan,
                hip_velocity=float((strike.sample[1] - q[0]) / period),
                lead_angle=float(strike.sample[3 + strike.leg]),
                trail_angle=float(strike.sample[3 + 1 - strike.leg]),
            )
        )
        x_offset += float(strike.sample[1] - q[0])
        q, sup = sim.handoff()
        q[4:8] *= 1.0 + kick_std * rng.standard_normal(4)
        t0 += period
    out = np.vstack(rows) if rows else np.zeros((0, 13))
    return DisturbedTrial(out, steps, fell)


def sensor_readings(
    rows: np.ndarray, params: WalkerParams, sample_rate: float, config: SensorConfig | None = None
) -> dict[str, np.ndarray]:
    """The rig's sensors on the model's samples (encoder quantisation, accelerometer noise, X3M inclinometer)."""
    model = SensorModel(config or SensorConfig(), params.ramp_angle, params.gravity, 1.0 / sample_rate)
    return model.read(rows)


def write_disturbed_trial_bag(
    path: str | Path,
    trial: DisturbedTrial,
    params: WalkerParams,
    sample_rate: float,
    sensor_config: SensorConfig | None = None,
    label: str = "disturbed",
    simulation: dict[str, Any] | None = None,
) -> Path:
    """The trial's sensor readings as a trial bag with trial metadata (source: simulation)."""
    from walker_daq.bags.metadata import TrialMetadata, software_info

    from ...postprocess.trial import write_trial_bag

    out = sensor_readings(trial.rows, params, sample_rate, sensor_config)
    meta = TrialMetadata(
        trial_label=label,
        source="simulation",
        software=software_info(),
        params_name=params.name,
        walker_params=params.to_dict(),
        ramp_angle=float(params.ramp_angle),
        operator_notes="disturbed gait for the data-driven stability study (stability.measured)",
        simulation=dict(simulation or {}, model="hunt_crossley", sample_rate=sample_rate),
    )
    return write_trial_bag(
        path, trial.rows[:, 0], out["encoder_angles"], out["specific_force"], out["inclination"], meta
    )
