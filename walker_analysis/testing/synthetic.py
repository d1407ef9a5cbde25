"""Messy simulated trial bags with known ground truth: test data for the tests and benchmarks of the
post-processing (not used by the production code; the bags are written by
:func:`walker_analysis.postprocess.trial.write_trial_bag`).

A trial is a list of segments, as an operator makes them on the ramp (thesis 3.5):

* ``stand``  -- the walker placed standing on both feet (inner-leg angle ``stand_alpha``), still;
* ``walk``   -- a run down the ramp: the proposed model from the parameter set's initial condition (5.1)
  with its velocities scaled by ``push``; ``trip_at`` (s): the swing leg is stopped there (it hits
  something) and the walker falls; a walker that falls lies still where it fell for the rest of the segment;
* ``carry``  -- the walker lifted, carried back up the ramp and put down: hip moved smoothly (lift, carry,
  set down, the operator's gait bobbing at 1.8 Hz), the legs swinging freely (small pendulum swings).

The samples go through :class:`walker_sim.sensors.SensorModel` (encoder quantisation, accelerometer noise and
ADC steps, X3M inclinometer) at ``sample_rate``, the X3M gets an uncalibrated mounting offset, and the
topics of the README's contract are written with the project's :class:`~walker_daq.bags.BagWriter`,
with the trial metadata (walker parameters, ``source: simulation``). The ground truth (every simulated step,
with trial times) is returned, not stored in the bag.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from walker_daq.bags.metadata import TrialMetadata, software_info
from walker_ros import contract
from walker_sim.gait import StepRecord
from walker_sim.params import WalkerParams, load_params
from walker_sim.sensors import SensorConfig, SensorModel
from walker_sim.simulation import SAMPLE_WIDTH, Simulator

from ..postprocess.trial import write_trial_bag

ENCODERS, ACCELEROMETER, INCLINOMETER = (t.bag_name for t in contract.SENSOR_TOPICS)  # as stored in a bag


@dataclass(frozen=True)
class Segment:
    kind: str  # stand | walk | carry
    duration: float  # s
    push: float = 1.0  # walk: scale of the initial velocities of (5.1)
    trip_at: float | None = None  # walk: s into the segment at which the swing leg is stopped


@dataclass
class SyntheticTrial:
    path: Path
    params: WalkerParams
    truth_steps: list[StepRecord]  # every simulated step, heel_strike_time in trial s
    segments: list[tuple[Segment, float, float]]  # (segment, start s, end s) in trial time
    walk_steps: list[int]  # number of true steps of each walk segment
    inclinometer_offset: float  # rad, the X3M mounting offset written into the data
    duration: float  # s


def messy_scenario() -> list[Segment]:
    """~35 s: placed standing, a good run, a run that trips and falls, a bad push that falls after one step
    (a run shorter than four steps), placed standing again, a good run; carried back between runs."""
    return [
        Segment("stand", 2.5),
        Segment("walk", 7.0),
        Segment("carry", 2.5),
        Segment("walk", 7.0, trip_at=5.0),
        Segment("carry", 2.0),
        Segment("walk", 2.5, push=1.12),
        Segment("carry", 2.0),
        Segment("stand", 1.5),
        Segment("walk", 6.0),
        Segment("carry", 1.5),
    ]


def _static_rows(times: np.ndarray, theta1: float, theta2: float, leg_length: float) -> np.ndarray:
    rows = np.zeros((times.size, SAMPLE_WIDTH))
    rows[:, 0] = times
    rows[:, 2] = leg_length
    rows[:, 3], rows[:, 4] = theta1, theta2
    rows[:, 12] = 1.0
    return rows


def _walk_rows(params: WalkerParams, segment: Segment, times: np.ndarray) -> tuple[np.ndarray, list[StepRecord]]:
    """Samples at ``times`` (segment-local, from 0) and the true steps (segment-local strike times)."""
    state = np.array(params.initial_state_hunt_crossley, dtype=np.float64)
    state[4:8] *= segment.push
    sim = Simulator(params, "hunt_crossley", state)
    end = segment.duration if segment.trip_at is None else min(segment.trip_at, segment.duration)
    adv = sim.advance(end, times[times <= end])
    rows, steps = [adv.samples], list(sim.steps)
    if segment.trip_at is not None and sim.fell is None:
        row = sim.current_sample()
        stance, double = int(row[11]), bool(row[12])
        tripped = row[1:11].copy()
        tripped[7 if stance == 0 else 6] = 0.0  # the swing leg stops dead
        sim2 = Simulator(params, "hunt_crossley", tripped, initial_support=(stance, double))
        later = times[times > end] - end
        adv2 = sim2.advance(float(later[-1]) if later.size else 0.0, later)
        part = adv2.samples.copy()
        part[:, 0] += end
        rows.append(part)
        steps += [replace(s, heel_strike_time=s.heel_strike_time + end) for s in sim2.steps]
    out = np.vstack(rows)
    if out.shape[0] < times.size:  # fell: lies still where it fell
        last = out[-1].copy()
        last[5:9] = 0.0
        out = np.vstack((out, np.tile(last, (times.size - out.shape[0], 1))))
    out[:, 0] = times
    return out, steps


def _carry_rows(
    times: np.ndarray, start: np.ndarray, end_theta: tuple[float, float], rng: np.random.Generator, leg_length: float
) -> np.ndarray:
    """Lifted, carried ~1.5 m up the ramp and set down, the legs swinging freely (analytic velocities)."""
    tau = times - times[0]
    d = max(float(tau[-1]), 1e-3)
    u = tau / d
    rows = np.zeros((times.size, SAMPLE_WIDTH))
    rows[:, 0] = times
    lift, back, bob, f_bob = 0.15, 1.5, 0.01, 1.8
    rows[:, 1] = start[1] - back * (u - np.sin(2 * np.pi * u) / (2 * np.pi))
    rows[:, 5] = -back * (1 - np.cos(2 * np.pi * u)) / d
    envelope = np.sin(np.pi * u)
    rows[:, 2] = leg_length + lift * envelope**2 + bob * np.sin(2 * np.pi * f_bob * tau) * envelope
    rows[:, 6] = lift * 2 * envelope * np.cos(np.pi * u) * np.pi / d + bob * (
        2 * np.pi * f_bob * np.cos(2 * np.pi * f_bob * tau) * envelope
        + np.sin(2 * np.pi * f_bob * tau) * np.cos(np.pi * u) * np.pi / d
    )
    smooth = u * u * (3 - 2 * u)
    dsmooth = 6 * u * (1 - u) / d
    for leg, (amp, period) in enumerate(((0.12, 0.95), (0.10, 1.07))):
        w, phase = 2 * np.pi / period, rng.uniform(0, 2 * np.pi)
        th0, th1 = float(start[3 + leg]), end_theta[leg]
        rows[:, 3 + leg] = th0 + (th1 - th0) * smooth + amp * np.sin(w * tau + phase) * envelope
        rows[:, 7 + leg] = (
            (th1 - th0) * dsmooth
            + amp * w * np.cos(w * tau + phase) * envelope
            + amp * np.sin(w * tau + phase) * np.cos(np.pi * u) * np.pi / d
        )
    return rows


def build_trial_rows(
    params: WalkerParams, segments: Sequence[Segment], sample_rate: float, seed: int, stand_alpha: float
) -> tuple[list[np.ndarray], list[StepRecord], list, list[int]]:
    """Model rows of every segment (trial times), the true steps, (segment, start, end), steps per walk."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / sample_rate
    t0 = 0.0
    rows_all, truth, spans, walk_steps = [], [], [], []
    walk_start = np.array(params.initial_state_hunt_crossley)[2:4]
    previous: np.ndarray | None = None
    for k, seg in enumerate(segments):
        n = int(round(seg.duration * sample_rate))
        local = np.arange(n) * dt
        times = t0 + local
        if seg.kind == "stand":
            rows = _static_rows(times, 0.5 * stand_alpha, -0.5 * stand_alpha, params.leg_length)
        elif seg.kind == "walk":
            rows, steps = _walk_rows(params, seg, local)
            rows[:, 0] = times
            truth += [replace(s, heel_strike_time=s.heel_strike_time + t0) for s in steps]
            walk_steps.append(len(steps))
        elif seg.kind == "carry":
            nxt = next((s for s in segments[k + 1 :]), None)
            end = (
                (0.5 * stand_alpha, -0.5 * stand_alpha)
                if nxt is not None and nxt.kind == "stand"
                else (float(walk_start[0]), float(walk_start[1]))
            )
            start = previous if previous is not None else _static_rows(times[:1], 0, 0, params.leg_length)[0]
            rows = _carry_rows(times, start, end, rng, params.leg_length)
        else:
            raise ValueError(f"segment kind {seg.kind!r}: must be stand, walk or carry")
        rows_all.append(rows)
        spans.append((seg, t0, t0 + n * dt))
        previous = rows[-1]
        t0 += n * dt
    return rows_all, truth, spans, walk_steps


def make_messy_trial(
    path: Path | str,
    params: str | WalkerParams = "trial_L4",
    *,
    segments: Sequence[Segment] | None = None,
    sample_rate: float = 1000.0,
    seed: int = 0,
    stand_alpha: float = math.radians(16.0),
    inclinometer_offset: float = math.radians(1.5),
    label: str | None = None,
    metadata: TrialMetadata | None | bool = True,
    topics: Sequence[str] = (ENCODERS, ACCELEROMETER, INCLINOMETER),
) -> SyntheticTrial:
    """Simulate ``segments`` (default :func:`messy_scenario`), read them through the sensor model, write a bag.

    ``metadata``: True = the trial's own (parameter set, label, simulation settings); False/None = none
    (a bag without trial metadata); or a TrialMetadata to write instead.
    """
    p = params if isinstance(params, WalkerParams) else load_params(params)
    segments = list(segments or messy_scenario())
    rows_all, truth, spans, walk_steps = build_trial_rows(p, segments, sample_rate, seed, stand_alpha)
    sensors = SensorModel(SensorConfig(seed=seed), p.ramp_angle, p.gravity, 1.0 / sample_rate)
    enc, acc, incl = [], [], []
    for rows, (_seg, _, _) in zip(rows_all, spans):
        sensors.reset()  # each segment is a new placement: no velocity jump through the accelerometer
        out = sensors.read(rows)
        enc.append(out["encoder_angles"])
        acc.append(out["specific_force"])
        incl.append(out["inclination"])
    times = np.concatenate([r[:, 0] for r in rows_all])
    meta: TrialMetadata | None
    if metadata is True:
        meta = TrialMetadata(
            trial_label=label or p.label,
            source="simulation",
            software=software_info(),
            operator_notes="synthetic messy trial (walker_analysis.testing.synthetic)",
            simulation={
                "model": "hunt_crossley",
                "sample_rate": sample_rate,
                "seed": seed,
                "segments": [[s.kind, s.duration, s.push, s.trip_at] for s in segments],
            },
        )
        meta.params_name = p.name
        meta.walker_params = p.to_dict()
        meta.ramp_angle = float(p.ramp_angle)
        if label:
            meta.trial_label = label
    else:
        meta = metadata or None
    write_trial_bag(
        path, times, np.vstack(enc), np.vstack(acc), np.concatenate(incl) + inclinometer_offset, meta, topics
    )
    return SyntheticTrial(Path(path), p, truth, spans, walk_steps, inclinometer_offset, float(times[-1]))
