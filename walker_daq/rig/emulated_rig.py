"""An emulated Quanser Q8 wired to the HM2L rig, driven by the walker model: the DAQ without a board.

The emulated board is split by concern (walker_daq/rig/): :mod:`.clocks` (real and virtual time),
:mod:`.scenario` (phases and the fault schedule), this module (the rig physics and the board's state) and
:mod:`.emulated_hil` (the HIL handle); :mod:`.q8` has the board's limits and HIL names. Two layers:

* :class:`EmulatedRig` is the physical world: the walker (:class:`walker_sim.simulation.Simulator`, or a
  static pose: feet locked together, standing), the sensors as wired to the board (walker_sim's sensor
  physics), the board's persistent state (encoder counters, input ranges, plugged in or not) and a fault
  schedule. It outlives any one HIL handle, like a real board does, so a DAQ can close and re-open it.
* :class:`~walker_daq.rig.emulated_hil.EmulatedHIL` mirrors the subset of ``quanser.hardware.HIL`` described in
  :mod:`walker_daq.rig.hil_api` (same method names, arguments, buffer semantics and HILError codes).
  :func:`~walker_daq.rig.emulated_hil.make_api` gives a :class:`walker_daq.rig.hil_api.HilApi` whose ``HIL(card_type, card_identifier)``
  opens the rig's board, so the DAQ runs against it unchanged.

What the sensors produce (the DAQ's config gives the wiring and the constants):

* encoders: hardware counters of the leg angles theta1, theta2 (rad from the ramp normal; the hip frame
  does not rotate, as in walker_sim.sensors): ``floor(sign * theta * lines * mode / 2 pi) - reference``,
  1800 lines in X4 = 7200 counts/rev. The counters keep counting between tasks; they read 0 where the
  board was powered up or re-plugged, and ``set_encoder_counts`` sets them.
* accelerometer: ``volts = offset + sensitivity * specific_force / g + noise`` per axis, the specific force
  of the mount point on leg 1 from walker_sim.sensors.specific_force (the mean over each sample interval),
  clipped at the sensor's full scale, then the Q8's ADC (bits over the channel's input range, rails).
* inclinometer (X3M): the direction of its own specific force (mounted with the accelerometer, so heel
  strikes corrupt it as in the thesis) from the vertical, plus a mounting offset, first-order filtered;
  latched once per PWM period (plus its noise) and encoded as the duty cycle of a PWM line with the X3M's
  own period (``x3m_period_error_ppm`` off the nominal one), sampled at the board rate.

Time: the rig's clock starts at 0 when it is first read -- the DAQ's first attempt to open the board -- so
scenario phases and fault times count from there. :class:`~walker_daq.rig.clocks.RealClock`
paces ``task_read`` in real time like the board's hardware clock;
:class:`~walker_daq.rig.clocks.VirtualClock` jumps instead of sleeping, for fast tests. Faults (:func:`~walker_daq.rig.scenario.parse_faults`): board absent, unplugged at t for d seconds, a task
overflow at t, a channel stuck from t.

The Q8's ASSUMED limits: :mod:`walker_daq.rig.q8`.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from walker_sim.gait_start import trial_start
from walker_sim.params import WalkerParams, load_params
from walker_sim.sensors import specific_force
from walker_sim.simulation import SAMPLE_WIDTH, Simulator

from . import conversions as cv
from .clocks import RealClock
from .config import DaqConfig
from .pwm import period_index, pwm_levels
from .q8 import (
    DEFAULT_RANGE,
    GENERATE_CHUNK,
    NUM_ANALOG_INPUTS,
    NUM_ENCODER_INPUTS,
    RUN_UNTIL_STOPPED,
    UNCONNECTED_NOISE_V,
    BufferOverflowMode,
)
from .scenario import Faults, Phase, parse_scenario


@dataclass
class EmulatorSettings:
    """The emulated world's own numbers (the rig's config, DaqConfig, gives the wiring and sensor constants)."""

    scenario: str = "walk"
    params: str = "table5_1"  # walker_sim parameter set (or YAML path) of the walking walker
    model: str = "hunt_crossley"
    seed: int | None = 0
    stand_alpha: float = math.radians(16.0)  # rad, inner-leg angle of the standing walker
    lock_angle: float = 0.0  # rad, both legs' angle with the feet locked together
    x3m_mount_offset: float = math.radians(1.5)  # rad, X3M axis vs leg 1 (removed by the calibration)
    x3m_period_error_ppm: float = 37.0  # the X3M's oscillator vs the nominal PWM period
    x3m_time_constant: float = 0.01  # s, X3M output filter (as walker_sim.sensors)
    x3m_noise_std: float | None = None  # rad per latched value; None: config inclinometer.noise_std
    accel_noise_std_per_sample: float | None = None  # m/s^2 per board sample; None: from the config's noise
    faults: Faults = field(default_factory=Faults)
    record_truth: bool = False
    task_start_latency: float = 0.0  # s from the task_start call to the task's sample 0 (a driver
    # programming the board); the DAQ's stamps must not see it
    # where each walk starts; None: where the simulator starts a trial of the parameter set, on its own gait
    # (walker_sim.gait_start.trial_start: its thesis initial state, else a heel strike on its limit cycle)
    initial_state: tuple[float, ...] | None = None
    initial_support: tuple[int, bool] | None = None  # its (stance leg, double support), with initial_state


def first_order_lowpass(x: np.ndarray, a: float, y_prev: float) -> np.ndarray:
    """y[n] = y[n-1] + a (x[n] - y[n-1]) from y[-1] = y_prev, vectorised (closed form in blocks of 1024)."""
    x = np.asarray(x, dtype=np.float64)
    out = np.empty_like(x)
    b = 1.0 - a
    for start in range(0, x.size, 1024):
        block = x[start : start + 1024]
        decay = b ** np.arange(block.size)  # b^k; 1/b^k stays well inside float range per block
        out[start : start + block.size] = decay * (b * y_prev + a * np.cumsum(block / decay))
        y_prev = float(out[start + block.size - 1])
    return out


# --- motion --------------------------------------------------------------------------------------
class Motion:
    """The walker's kinematics as SAMPLE_COLUMNS rows at increasing times, phase by phase."""

    def __init__(
        self,
        phases: list[Phase],
        params: WalkerParams,
        model: str,
        stand_alpha: float,
        lock_angle: float,
        initial_state: tuple[float, ...] | None = None,
        initial_support: tuple[int, bool] | None = None,
    ):
        self.phases = phases
        self.params = params
        self.model = model
        self.stand_alpha = stand_alpha
        self.lock_angle = lock_angle
        self.starts = np.concatenate(([0.0], np.cumsum([p.duration for p in phases])[:-1]))
        # the walker models are made (and their compiled code loaded) now, not in the middle of a trial,
        # where loading it would stall the reader like a real stall would
        self.initial_state, self.initial_support = initial_state, initial_support
        self._sims: dict[int, Simulator] = {k: self._simulator() for k, p in enumerate(phases) if p.kind == "walk"}
        if self._sims:
            self._simulator().advance(2e-3, np.array([0.0, 1e-3, 2e-3]))
        self._last_row: np.ndarray | None = None
        self._last_time = -math.inf
        self.heel_strikes: list[tuple[float, int]] = []  # (rig time, leg 0/1)

    def _simulator(self) -> Simulator:
        return Simulator(self.params, self.model, self.initial_state, initial_support=self.initial_support)

    def _phase(self, t: float) -> int:
        return int(np.searchsorted(self.starts, t, side="right") - 1)

    def _static(self, times: np.ndarray, th1: float, th2: float) -> np.ndarray:
        rows = np.zeros((times.size, SAMPLE_WIDTH))
        rows[:, 0] = times
        rows[:, 2] = self.params.leg_length
        rows[:, 3] = th1
        rows[:, 4] = th2
        rows[:, 12] = 1.0
        return rows

    def _walk(self, k: int, times: np.ndarray) -> np.ndarray:
        sim = self._sims.get(k)
        if sim is None:
            sim = self._sims[k] = self._simulator()
        local = times - self.starts[k]
        rows = np.zeros((0, SAMPLE_WIDTH))
        if sim.fell is None:
            adv = sim.advance(float(local[-1]), local)
            rows = adv.samples
            for strike in adv.heel_strikes:
                self.heel_strikes.append((strike.time + self.starts[k], strike.leg))
        if rows.shape[0] < times.size:  # fell (or stopped): lies still where it ended
            last = rows[-1] if rows.shape[0] else sim.current_sample()
            rest = np.tile(last, (times.size - rows.shape[0], 1))
            rest[:, 5:9] = 0.0
            rows = np.vstack((rows, rest))
        rows = rows.copy()
        rows[:, 0] = times
        return rows

    def rows(self, times: np.ndarray) -> np.ndarray:
        """Rows at ``times`` (increasing; times at or before the last call repeat its last row)."""
        times = np.asarray(times, dtype=np.float64)
        out = np.empty((times.size, SAMPLE_WIDTH))
        old = times <= self._last_time
        if old.any():
            out[old] = self._last_row
            out[old, 0] = times[old]
        new_idx = np.nonzero(~old)[0]
        if new_idx.size:
            new_t = times[new_idx]
            ph = np.searchsorted(self.starts, new_t, side="right") - 1
            for k in np.unique(ph):
                sel = ph == k
                t_k = new_t[sel]
                kind = self.phases[k].kind
                if kind == "walk":
                    rows = self._walk(int(k), t_k)
                elif kind == "stand":
                    rows = self._static(t_k, 0.5 * self.stand_alpha, -0.5 * self.stand_alpha)
                else:
                    rows = self._static(t_k, self.lock_angle, self.lock_angle)
                out[new_idx[sel]] = rows
            self._last_row = out[new_idx[-1]].copy()
            self._last_time = float(new_t[-1])
        return out


# --- the task ------------------------------------------------------------------------------------
@dataclass
class ReaderTask:
    ident: int
    samples_in_buffer: int
    analog: np.ndarray
    encoder: np.ndarray
    digital: np.ndarray
    frequency: float = 0.0
    num_samples: int = RUN_UNTIL_STOPPED
    start_time: float = math.nan  # rig time of sample 0
    running: bool = False
    deleted: bool = False
    generated: int = 0  # samples produced so far
    consumed: int = 0  # samples read so far
    overflows: int = 0
    overflowed: bool = False
    mode: int = BufferOverflowMode.ERROR_ON_OVERFLOW
    pending: list = field(default_factory=list)  # produced, unread chunks: (first index, analog, enc, dig)


class EmulatedRig:
    """The HM2L rig with an emulated Q8: walker, sensors, board state, faults (see the module docstring)."""

    def __init__(self, config: DaqConfig, settings: EmulatorSettings | None = None, clock: Any = None):
        self.config = config
        self.settings = settings or EmulatorSettings()
        self.clock = clock or RealClock()
        s = self.settings
        self.faults = s.faults
        self.params = load_params(s.params)
        phases = parse_scenario(s.scenario)
        state, support = s.initial_state, s.initial_support
        self.start_source = "the given initial state"
        if state is None and any(p.kind == "walk" for p in phases):
            start = trial_start(self.params, s.model)  # the sim node's start: every parameter set walks
            state, support, self.start_source = tuple(float(v) for v in start.state), start.support, start.source
        self.motion = Motion(phases, self.params, s.model, s.stand_alpha, s.lock_angle, state, support)
        self.rng = np.random.default_rng(s.seed)
        self.lock = threading.RLock()
        ic = config.inclinometer
        self.x3m_period = ic.pwm_period * (1.0 + s.x3m_period_error_ppm * 1e-6)
        self.x3m_origin = float(self.rng.uniform(0.0, self.x3m_period))
        self.x3m_noise = ic.noise_std if s.x3m_noise_std is None else s.x3m_noise_std
        ac = config.accelerometer
        if s.accel_noise_std_per_sample is None:
            self.accel_noise = ac.noise_std * math.sqrt(config.board.sample_rate / config.board.publish_rate)
        else:
            self.accel_noise = s.accel_noise_std_per_sample
        self.encoder_lines = config.encoders.counts_per_rev // config.encoders.quadrature
        # board state: reset at power-up / re-plug
        self.session = 0  # increments at every (re-)plug: handles of an old session are dead
        self._plugged_session_time = 0.0
        self._reset_board_state(0.0)
        self.handles_open = 0
        self.task: ReaderTask | None = None
        self.task_ids = 0
        self.last_velocity: np.ndarray | None = None
        self.x3m_state: float | None = None
        self.latched: dict[int, float] = {}  # PWM period -> duty
        self.stuck_encoder_value: dict[int, int] = {}
        self.truth: dict[str, list] = {
            "t": [],
            "task": [],
            "index": [],
            "theta": [],
            "force": [],
            "periods": [],
            "tasks": [],
        }
        self._replugged = False
        self._fired_overflows: set[float] = set()

    # --- board state --------------------------------------------------------------------------
    def _reset_board_state(self, t: float) -> None:
        self.quadrature = np.full(NUM_ENCODER_INPUTS, 4, dtype=np.int64)
        self.analog_ranges = [DEFAULT_RANGE] * NUM_ANALOG_INPUTS
        self.digital_outputs: set[int] = set()
        self.encoder_reference = np.zeros(NUM_ENCODER_INPUTS, dtype=np.int64)
        pose = self.motion.rows(np.array([t]))[0]
        self.encoder_reference = self.raw_counts(pose[None, :])[0]  # counters read 0 here

    def _wiring_theta(self, rows: np.ndarray) -> np.ndarray:
        """(n, NUM_ENCODER_INPUTS) angle seen by each encoder input (0 where nothing is connected)."""
        th = np.zeros((rows.shape[0], NUM_ENCODER_INPUTS))
        for leg, ch in enumerate(self.config.encoders.channels):
            if ch < NUM_ENCODER_INPUTS:
                th[:, ch] = self.config.encoders.signs[leg] * rows[:, 3 + leg]
        return th

    def raw_counts(self, rows: np.ndarray) -> np.ndarray:
        th = self._wiring_theta(rows)
        return np.floor(th * (self.encoder_lines * self.quadrature / cv.TWO_PI) + 1e-9).astype(np.int64)

    def counts(self, rows: np.ndarray, times: np.ndarray) -> np.ndarray:
        counts = self.raw_counts(rows) - self.encoder_reference
        for ch, t_stuck in self.faults.stuck_encoder.items():
            if 0 <= ch < NUM_ENCODER_INPUTS:
                stuck = times >= t_stuck
                if stuck.any():
                    if ch not in self.stuck_encoder_value:
                        self.stuck_encoder_value[ch] = int(counts[np.argmax(stuck), ch])
                    counts[stuck, ch] = self.stuck_encoder_value[ch]
        return counts

    def now(self) -> float:
        return self.clock.now()

    def present(self, t: float) -> bool:
        return t >= self.faults.absent_until and not self.faults.unplugged(t)

    def check_replug(self, t: float) -> None:
        """A board that was unplugged and is back: a new session (old handles are dead), counters reading 0
        where it was re-plugged, default settings."""
        replug = self.faults.unplug_at + self.faults.unplug_for
        if not self._replugged and t >= replug:
            self._replugged = True
            self.session += 1
            self.task = None
            self.handles_open = 0
            self._reset_board_state(replug)

    # --- signal generation ----------------------------------------------------------------------
    def accel_volts(self, force: np.ndarray) -> np.ndarray:
        ac = self.config.accelerometer
        limit = ac.range_g * cv.STANDARD_GRAVITY
        f = np.clip(force, -limit, limit)
        volts = cv.specific_force_to_volts(f, np.array(ac.offsets), np.array(ac.sensitivity))
        if self.accel_noise > 0:
            volts = volts + self.rng.normal(0.0, 1.0, size=volts.shape) * (
                np.abs(np.array(ac.sensitivity)) * self.accel_noise / cv.STANDARD_GRAVITY
            )
        return volts

    def _x3m_duties(self, force: np.ndarray, times: np.ndarray, task: ReaderTask) -> tuple[np.ndarray, int]:
        """Duty cycle of every PWM period the samples fall in (latched at the period's first sample)."""
        ic = self.config.inclinometer
        s = self.settings
        raw = np.arctan2(force[:, 0], force[:, 1]) + s.x3m_mount_offset
        dt = 1.0 / task.frequency
        if s.x3m_time_constant > 0:
            a = 1.0 - math.exp(-dt / s.x3m_time_constant)
            y0 = raw[0] if self.x3m_state is None else self.x3m_state
            filt = first_order_lowpass(raw, a, y0)
            self.x3m_state = float(filt[-1])
        else:
            filt = raw
        k = period_index(times, self.x3m_period, self.x3m_origin)
        k0, k1 = int(k[0]), int(k[-1])
        duties = np.empty(k1 - k0 + 1)
        for kk in range(k0, k1 + 1):
            if kk not in self.latched:
                first = int(np.searchsorted(k, kk))
                angle = float(filt[first]) + (self.rng.normal(0.0, self.x3m_noise) if self.x3m_noise > 0 else 0.0)
                duty = float(cv.angle_to_duty(ic.sign * angle, ic.duty_min, ic.duty_max, ic.angle_min, ic.angle_max))
                self.latched[kk] = duty
                if self.settings.record_truth:
                    self.truth["periods"].append((task.ident, kk, self.x3m_origin + kk * self.x3m_period, angle, duty))
            duties[kk - k0] = self.latched[kk]
        for old in [kk for kk in self.latched if kk < k0 - 2]:
            del self.latched[old]
        return duties, k0

    def _generate(self, task: ReaderTask, count: int) -> None:
        """Produce the task's next ``count`` samples into its buffer."""
        j = task.generated + np.arange(count)
        times = task.start_time + j / task.frequency
        rows = self.motion.rows(times)
        dt = 1.0 / task.frequency
        force, self.last_velocity = specific_force(
            rows,
            self.last_velocity,
            dt,
            self.config.accelerometer.mount_distance,
            self.params.ramp_angle,
            self.params.gravity,
        )
        # analog inputs
        analog = np.zeros((count, task.analog.size))
        volts = self.accel_volts(force)
        for col, ch in enumerate(task.analog):
            axis = [i for i, c in enumerate(self.config.accelerometer.channels) if c == ch]
            v = volts[:, axis[0]] if axis else self.rng.normal(0.0, UNCONNECTED_NOISE_V, size=count)
            if int(ch) in self.faults.stuck_analog:
                t_stuck, value = self.faults.stuck_analog[int(ch)]
                v = np.where(times >= t_stuck, value, v)
            lo, hi = self.analog_ranges[int(ch)]
            analog[:, col] = cv.adc_quantize(v, lo, hi, self.config.accelerometer.adc_bits)
        # encoders
        counts = self.counts(rows, times)
        encoder = counts[:, task.encoder].astype(np.int32) if task.encoder.size else np.zeros((count, 0), np.int32)
        # digital inputs
        digital = np.zeros((count, task.digital.size), dtype=np.int8)
        if task.digital.size:
            duties, k0 = self._x3m_duties(force, times, task)
            line = pwm_levels(times, self.x3m_period, self.x3m_origin, duties, k0)
            for col, ch in enumerate(task.digital):
                if int(ch) == self.config.inclinometer.channel:
                    digital[:, col] = line
                if int(ch) in self.faults.stuck_digital:
                    t_stuck, level = self.faults.stuck_digital[int(ch)]
                    digital[times >= t_stuck, col] = 1 if level else 0
        if self.settings.record_truth:
            self.truth["t"].append(times)
            self.truth["task"].append(np.full(count, task.ident))
            self.truth["index"].append(j)
            self.truth["theta"].append(rows[:, 3:5].copy())
            self.truth["force"].append(force.copy())
        task.pending.append((task.generated, analog, encoder, digital))
        task.generated += count

    def _overflow(self, task: ReaderTask) -> None:
        task.overflows += 1
        if task.mode == BufferOverflowMode.ERROR_ON_OVERFLOW:
            task.overflowed = True
        else:  # drop the oldest samples
            self._drop(task, task.generated - task.consumed - task.samples_in_buffer)

    def _drop(self, task: ReaderTask, n: int) -> None:
        while n > 0 and task.pending:
            first, a, e, d = task.pending[0]
            take = min(n, a.shape[0])
            if take == a.shape[0]:
                task.pending.pop(0)
            else:
                task.pending[0] = (first + take, a[take:], e[take:], d[take:])
            task.consumed += take
            n -= take

    def sync(self, t: float) -> None:
        """Bring the running task up to rig time ``t``: produce the samples acquired by then."""
        task = self.task
        if task is None or not task.running:
            return
        end_time = t
        if task.start_time < self.faults.unplug_at <= t:  # the board went away under the task
            end_time = self.faults.unplug_at - 1e-12
        target = int(math.floor((end_time - task.start_time) * task.frequency + 1e-9)) + 1
        if task.num_samples != RUN_UNTIL_STOPPED:
            target = min(target, task.num_samples)
        if task.overflowed:
            return  # the task stopped acquiring: it must be stopped and restarted
        for t_over in sorted(self.faults.overflow_at):
            if t_over in self._fired_overflows:
                continue
            k_over = int(math.ceil((t_over - task.start_time) * task.frequency - 1e-9))
            if task.generated <= k_over < target:  # the buffer overflows as sample k_over arrives
                self._fired_overflows.add(t_over)
                while task.generated < k_over:
                    self._generate(task, min(GENERATE_CHUNK, k_over - task.generated))
                self._overflow(task)
                if task.overflowed:
                    return
        while task.generated < target:
            self._generate(task, min(GENERATE_CHUNK, target - task.generated))
            if task.generated - task.consumed > task.samples_in_buffer:
                self._overflow(task)
                if task.overflowed:
                    break

    def pose(self, t: float) -> np.ndarray:
        """SAMPLE_COLUMNS row at rig time ``t`` (after producing any task samples before it)."""
        self.sync(t)
        return self.motion.rows(np.array([t]))[0]

    # --- truth --------------------------------------------------------------------------------
    def truth_arrays(self, decimation: int = 1) -> dict[str, np.ndarray]:
        """What the emulated sensors were given. Per board sample (``decimation`` 1) or per published sample:
        t (rig s), task, index (sample index in the task), theta (rad, the block's last sample), force
        (m/s^2, the block's mean specific force); per PWM period: period_task, period_start (rig s),
        period_angle (rad, X3M output before the sign), period_duty; heel_strike_time (rig s), heel_strike_leg;
        task_start (rig s of sample 0), task_ident, task_frequency (Hz)."""
        tr = self.truth
        out: dict[str, np.ndarray] = {}
        if tr["t"]:
            t = np.concatenate(tr["t"])
            task = np.concatenate(tr["task"])
            index = np.concatenate(tr["index"])
            theta = np.vstack(tr["theta"])
            force = np.vstack(tr["force"])
            if decimation > 1:
                keep = (index + 1) % decimation == 0
                ends = np.nonzero(keep)[0]
                starts = ends - (decimation - 1)
                valid = (
                    (starts >= 0)
                    & (task[np.maximum(starts, 0)] == task[ends])
                    & (index[np.maximum(starts, 0)] == index[ends] - (decimation - 1))
                )
                ends, starts = ends[valid], starts[valid]
                csum = np.vstack((np.zeros((1, 3)), np.cumsum(force, axis=0)))
                force = (csum[ends + 1] - csum[starts]) / decimation
                t, task, index, theta = t[ends], task[ends], index[ends], theta[ends]
            out.update(t=t, task=task, index=index, theta=theta, force=force)
        else:
            out.update(
                t=np.zeros(0),
                task=np.zeros(0, np.int64),
                index=np.zeros(0, np.int64),
                theta=np.zeros((0, 2)),
                force=np.zeros((0, 3)),
            )
        periods = np.array(tr["periods"], dtype=np.float64).reshape(-1, 5)
        out.update(
            period_task=periods[:, 0].astype(np.int64),
            period_index=periods[:, 1].astype(np.int64),
            period_start=periods[:, 2],
            period_angle=periods[:, 3],
            period_duty=periods[:, 4],
        )
        hs = np.array(self.motion.heel_strikes, dtype=np.float64).reshape(-1, 2)
        out.update(heel_strike_time=hs[:, 0], heel_strike_leg=hs[:, 1].astype(np.int64))
        tasks = np.array(tr["tasks"], dtype=np.float64).reshape(-1, 3)
        out.update(task_ident=tasks[:, 0].astype(np.int64), task_start=tasks[:, 1], task_frequency=tasks[:, 2])
        out["x3m_period"] = np.array(self.x3m_period)
        out["x3m_mount_offset"] = np.array(self.settings.x3m_mount_offset)
        out["ramp_angle"] = np.array(self.params.ramp_angle)
        return out

    def save_truth(self, path: str, decimation: int = 1) -> None:
        with self.lock:
            arrays = self.truth_arrays(decimation)
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]  # array names; none is allow_pickle
