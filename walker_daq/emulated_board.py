"""An emulated Quanser Q8 wired to the HM2L rig, driven by the walker model: the DAQ without a board.

Two layers:

* :class:`EmulatedRig` is the physical world: the walker (:class:`walker_sim.simulation.Simulator`, or a
  static pose: feet locked together, standing), the sensors as wired to the board (walker_sim's sensor
  physics), the board's persistent state (encoder counters, input ranges, plugged in or not) and a fault
  schedule. It outlives any one HIL handle, like a real board does, so a DAQ can close and re-open it.
* :class:`EmulatedHIL` mirrors the subset of ``quanser.hardware.HIL`` described in
  :mod:`walker_daq.hil_api` (same method names, arguments, buffer semantics and HILError codes).
  :func:`make_api` gives a :class:`walker_daq.hil_api.HilApi` whose ``HIL(card_type, card_identifier)``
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
scenario phases and fault times count from there. :class:`RealClock` paces
``task_read`` in real time like the board's hardware clock; :class:`VirtualClock` jumps instead of
sleeping, for fast tests. Faults (:func:`parse_faults`): board absent, unplugged at t for d seconds, a task
overflow at t, a channel stuck from t.

ASSUMED Q8 limits (not from the thesis): 8 analog inputs, 8 encoder inputs, 32 digital I/O, no "other"
input channels, input ranges +-10 V, +-5 V, 0..10 V, 0..5 V, hardware clocks 0 and 1 up to 100 kHz, one
reader task at a time (this emulation's simplification).
"""

from __future__ import annotations

import math
import re
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from walker_sim.params import WalkerParams, load_params
from walker_sim.sensors import specific_force
from walker_sim.simulation import SAMPLE_WIDTH, Simulator

from . import conversions as cv
from . import hil_api as q
from .config import DaqConfig
from .pwm import period_index, pwm_levels

BOARD_TYPES = ("q8", "q8_usb")
NUM_ANALOG_INPUTS = 8
NUM_ENCODER_INPUTS = 8
NUM_DIGITAL_CHANNELS = 32
MAX_CLOCK_FREQUENCY = 100_000.0     # Hz, ASSUMED
ANALOG_RANGES = ((-10.0, 10.0), (-5.0, 5.0), (0.0, 10.0), (0.0, 5.0))
DEFAULT_RANGE = (-10.0, 10.0)
UNCONNECTED_NOISE_V = 1e-3          # V rms on an analog input with nothing connected
GENERATE_CHUNK = 4096               # samples generated per step


# --- the HIL names -------------------------------------------------------------------------------
class HILError(Exception):
    """Same shape as quanser.hardware.HILError: ``error_code`` (negative QERR number), get_error_message()."""

    def __init__(self, error_code: int):
        self.error_code = int(error_code)
        super().__init__(self.get_error_message())

    def get_error_message(self) -> str:
        return q.ERROR_MESSAGES.get(abs(self.error_code), f"HIL error {self.error_code}")


def _fail(number: int) -> None:
    raise HILError(-abs(number))


class Clock:
    SYSTEM_CLOCK_1 = -1
    HARDWARE_CLOCK_0 = 0
    HARDWARE_CLOCK_1 = 1


class EncoderQuadratureMode:
    NONE = 0
    X1 = 1
    X2 = 2
    X4 = 4


class BufferOverflowMode:
    ERROR_ON_OVERFLOW = 0
    OVERWRITE_ON_OVERFLOW = 1


INFINITE = -1


def first_order_lowpass(x: np.ndarray, a: float, y_prev: float) -> np.ndarray:
    """y[n] = y[n-1] + a (x[n] - y[n-1]) from y[-1] = y_prev, vectorised (closed form in blocks of 1024)."""
    x = np.asarray(x, dtype=np.float64)
    out = np.empty_like(x)
    b = 1.0 - a
    for start in range(0, x.size, 1024):
        block = x[start:start + 1024]
        decay = b ** np.arange(block.size)             # b^k; 1/b^k stays well inside float range per block
        out[start:start + block.size] = decay * (b * y_prev + a * np.cumsum(block / decay))
        y_prev = float(out[start + block.size - 1])
    return out


# --- clocks --------------------------------------------------------------------------------------
class RealClock:
    """Seconds since the first reading (the DAQ's first open of the board), paced by the wall clock."""

    def __init__(self) -> None:
        self._t0: float | None = None

    def now(self) -> float:
        if self._t0 is None:
            self._t0 = time.monotonic()
        return time.monotonic() - self._t0

    def sleep_until(self, t: float) -> None:
        delay = t - self.now()
        if delay > 0:
            time.sleep(delay)


class VirtualClock:
    """A clock that jumps to the time a reader waits for (fast, deterministic tests).

    ``hold_at(t)``: waits for a time after ``t`` block until the limit is raised (``hold_at`` again or
    ``release()``), so that a test can act at a known rig time however the threads are scheduled.
    """

    def __init__(self, start: float = 0.0, hold: float = math.inf) -> None:
        self._t = float(start)
        self._limit = float(hold)
        self._cond = threading.Condition()

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        with self._cond:
            while float(t) > self._limit:
                self._t = max(self._t, self._limit)
                self._cond.notify_all()
                self._cond.wait(0.5)
            self._t = max(self._t, float(t))
            self._cond.notify_all()

    def advance(self, dt: float) -> None:
        self.sleep_until(self._t + float(dt))

    def hold_at(self, t: float) -> None:
        with self._cond:
            self._limit = float(t)
            self._cond.notify_all()

    def release(self) -> None:
        self.hold_at(math.inf)

    def wait_held(self, timeout: float = 30.0) -> bool:
        """Wait until a reader is blocked at the hold time (True) or ``timeout`` s passed (False)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._t < self._limit:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(min(remaining, 0.1))
        return True


# --- scenario and faults -------------------------------------------------------------------------
PHASE_KINDS = ("walk", "stand", "locked")


@dataclass(frozen=True)
class Phase:
    kind: str                   # walk, stand (double support, legs at +-alpha/2), locked (feet together)
    duration: float             # s (inf for the last phase)


def parse_scenario(text: str) -> list[Phase]:
    """``"locked:1.0,stand:20,walk"``: phases with durations in s; the last one may omit it (lasts forever)."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError("empty scenario: give e.g. 'walk' or 'locked:1,stand:20,walk'")
    phases = []
    items = [t.strip() for t in text.split(",")]
    for n, item in enumerate(items):
        kind, _, dur = item.partition(":")
        kind = kind.strip()
        if kind not in PHASE_KINDS:
            raise ValueError(f"scenario phase {item!r}: kind must be one of {', '.join(PHASE_KINDS)}")
        if dur.strip():
            try:
                duration = float(dur)
            except ValueError:
                raise ValueError(f"scenario phase {item!r}: duration must be a number of seconds") from None
            if not duration > 0:
                raise ValueError(f"scenario phase {item!r}: duration must be > 0 s")
        elif n == len(items) - 1:
            duration = math.inf
        else:
            raise ValueError(f"scenario phase {item!r}: only the last phase may omit its duration")
        phases.append(Phase(kind, duration))
    return phases


@dataclass
class Faults:
    """Fault schedule of the rig, in rig-clock seconds."""

    absent_until: float = 0.0                       # open() fails with BOARD_NOT_FOUND before this (inf: never found)
    unplug_at: float = math.inf                     # the board disappears at this time ...
    unplug_for: float = math.inf                    # ... for this long (inf: for good)
    overflow_at: list[float] = field(default_factory=list)   # a running task's buffer overflows at these times
    stuck_encoder: dict[int, float] = field(default_factory=dict)            # channel -> from time
    stuck_analog: dict[int, tuple[float, float]] = field(default_factory=dict)  # channel -> (from, volts)
    stuck_digital: dict[int, tuple[float, int]] = field(default_factory=dict)   # channel -> (from, level)

    def unplugged(self, t: float) -> bool:
        return self.unplug_at <= t < self.unplug_at + self.unplug_for


_NUMBER = r"-?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_FAULT_RE = re.compile(rf"^(?P<kind>[a-z_]+)(?::(?P<channel>\d+)(?:=(?P<value>{_NUMBER}))?)?"
                       rf"(?:@(?P<at>{_NUMBER}))?(?:\+(?P<duration>{_NUMBER}))?$")
FAULT_KINDS = ("absent", "unplug", "overflow", "stuck_encoder", "stuck_analog", "stuck_digital")


def parse_faults(tokens: Sequence[str]) -> Faults:
    """Fault schedule from tokens (times in rig seconds):

    ``absent`` (never found), ``absent+1.5`` (found after 1.5 s), ``unplug@2.0+0.5`` (unplugged at 2.0 s
    for 0.5 s; without ``+d`` for good), ``overflow@1.5``, ``stuck_encoder:1@1.0`` (counter frozen),
    ``stuck_analog:2=10@1.0`` (input at 10 V, the default), ``stuck_digital:0=1@1.0`` (level, default 0).
    """
    f = Faults()
    for raw in tokens:
        token = str(raw).strip()
        if not token:
            continue
        m = _FAULT_RE.match(token)
        if m is None or m["kind"] not in FAULT_KINDS:
            raise ValueError(f"fault {token!r}: not one of absent[+d], unplug@t[+d], overflow@t, "
                             "stuck_encoder:c@t, stuck_analog:c[=volts]@t, stuck_digital:c[=level]@t")
        kind = m["kind"]
        needs_channel = kind.startswith("stuck_")
        if needs_channel != (m["channel"] is not None):
            raise ValueError(f"fault {token!r}: {'needs' if needs_channel else 'takes no'} ':<channel>'")
        if (kind != "absent") != (m["at"] is not None):
            raise ValueError(f"fault {token!r}: {'takes no' if kind == 'absent' else 'needs'} '@<time in s>'")
        if m["duration"] is not None and kind not in ("absent", "unplug"):
            raise ValueError(f"fault {token!r}: only absent and unplug take '+<duration in s>'")
        if m["value"] is not None and kind not in ("stuck_analog", "stuck_digital"):
            raise ValueError(f"fault {token!r}: only stuck_analog and stuck_digital take '=<value>'")
        try:
            at = float(m["at"]) if m["at"] is not None else 0.0
            duration = float(m["duration"]) if m["duration"] is not None else math.inf
            value = float(m["value"]) if m["value"] is not None else None
        except ValueError:
            raise ValueError(f"fault {token!r}: bad number") from None
        if kind == "absent":
            f.absent_until = duration
        elif kind == "unplug":
            f.unplug_at, f.unplug_for = at, duration
        elif kind == "overflow":
            f.overflow_at.append(at)
        elif kind == "stuck_encoder":
            f.stuck_encoder[int(m["channel"])] = at
        elif kind == "stuck_analog":
            f.stuck_analog[int(m["channel"])] = (at, 10.0 if value is None else value)
        else:
            if value not in (None, 0.0, 1.0):
                raise ValueError(f"fault {token!r}: a digital level is 0 or 1")
            f.stuck_digital[int(m["channel"])] = (at, int(value or 0))
    return f


@dataclass
class EmulatorSettings:
    """The emulated world's own numbers (the rig's config, DaqConfig, gives the wiring and sensor constants)."""

    scenario: str = "walk"
    params: str = "table5_1"            # walker_sim parameter set (or YAML path) of the walking walker
    model: str = "hunt_crossley"
    seed: int | None = 0
    stand_alpha: float = math.radians(16.0)      # rad, inner-leg angle of the standing walker
    lock_angle: float = 0.0                      # rad, both legs' angle with the feet locked together
    x3m_mount_offset: float = math.radians(1.5)  # rad, X3M axis vs leg 1 (removed by the calibration)
    x3m_period_error_ppm: float = 37.0           # the X3M's oscillator vs the nominal PWM period
    x3m_time_constant: float = 0.01              # s, X3M output filter (as walker_sim.sensors)
    x3m_noise_std: float | None = None           # rad per latched value; None: config inclinometer.noise_std
    accel_noise_std_per_sample: float | None = None  # m/s^2 per board sample; None: from the config's noise
    faults: Faults = field(default_factory=Faults)
    record_truth: bool = False


# --- motion --------------------------------------------------------------------------------------
class Motion:
    """The walker's kinematics as SAMPLE_COLUMNS rows at increasing times, phase by phase."""

    def __init__(self, phases: list[Phase], params: WalkerParams, model: str, stand_alpha: float,
                 lock_angle: float):
        self.phases = phases
        self.params = params
        self.model = model
        self.stand_alpha = stand_alpha
        self.lock_angle = lock_angle
        self.starts = np.concatenate(([0.0], np.cumsum([p.duration for p in phases])[:-1]))
        # the walker models are made (and their compiled code loaded) now, not in the middle of a trial,
        # where loading it would stall the reader like a real stall would
        self._sims: dict[int, Simulator] = {k: Simulator(params, model) for k, p in enumerate(phases)
                                            if p.kind == "walk"}
        if self._sims:
            Simulator(params, model).advance(2e-3, np.array([0.0, 1e-3, 2e-3]))
        self._last_row: np.ndarray | None = None
        self._last_time = -math.inf
        self.heel_strikes: list[tuple[float, int]] = []   # (rig time, leg 0/1)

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
            sim = self._sims[k] = Simulator(self.params, self.model)
        local = times - self.starts[k]
        rows = np.zeros((0, SAMPLE_WIDTH))
        if sim.fell is None:
            adv = sim.advance(float(local[-1]), local)
            rows = adv.samples
            for strike in adv.heel_strikes:
                self.heel_strikes.append((strike.time + self.starts[k], strike.leg))
        if rows.shape[0] < times.size:       # fell (or stopped): lies still where it ended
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
class _Task:
    ident: int
    samples_in_buffer: int
    analog: np.ndarray
    encoder: np.ndarray
    digital: np.ndarray
    frequency: float = 0.0
    num_samples: int = INFINITE
    start_time: float = math.nan     # rig time of sample 0
    running: bool = False
    deleted: bool = False
    generated: int = 0               # samples produced so far
    consumed: int = 0                # samples read so far
    overflows: int = 0
    overflowed: bool = False
    mode: int = BufferOverflowMode.ERROR_ON_OVERFLOW
    pending: list = field(default_factory=list)   # produced, unread chunks: (first index, analog, enc, dig)


class EmulatedRig:
    """The HM2L rig with an emulated Q8: walker, sensors, board state, faults (see the module docstring)."""

    def __init__(self, config: DaqConfig, settings: EmulatorSettings | None = None, clock: Any = None):
        self.config = config
        self.settings = settings or EmulatorSettings()
        self.clock = clock or RealClock()
        s = self.settings
        self.faults = s.faults
        self.params = load_params(s.params)
        self.motion = Motion(parse_scenario(s.scenario), self.params, s.model, s.stand_alpha, s.lock_angle)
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
        self.session = 0                 # increments at every (re-)plug: handles of an old session are dead
        self._plugged_session_time = 0.0
        self._reset_board_state(0.0)
        self.handles_open = 0
        self.task: _Task | None = None
        self._task_ids = 0
        self._last_velocity: np.ndarray | None = None
        self._x3m_state: float | None = None
        self._latched: dict[int, float] = {}      # PWM period -> duty
        self._stuck_encoder_value: dict[int, int] = {}
        self.truth: dict[str, list] = {"t": [], "task": [], "index": [], "theta": [], "force": [],
                                       "periods": [], "tasks": []}
        self._replugged = False
        self._fired_overflows: set[float] = set()

    # --- board state --------------------------------------------------------------------------
    def _reset_board_state(self, t: float) -> None:
        self.quadrature = np.full(NUM_ENCODER_INPUTS, 4, dtype=np.int64)
        self.analog_ranges = [DEFAULT_RANGE] * NUM_ANALOG_INPUTS
        self.digital_outputs: set[int] = set()
        self.encoder_reference = np.zeros(NUM_ENCODER_INPUTS, dtype=np.int64)
        pose = self.motion.rows(np.array([t]))[0]
        self.encoder_reference = self._raw_counts(pose[None, :])[0]      # counters read 0 here

    def _wiring_theta(self, rows: np.ndarray) -> np.ndarray:
        """(n, NUM_ENCODER_INPUTS) angle seen by each encoder input (0 where nothing is connected)."""
        th = np.zeros((rows.shape[0], NUM_ENCODER_INPUTS))
        for leg, ch in enumerate(self.config.encoders.channels):
            if ch < NUM_ENCODER_INPUTS:
                th[:, ch] = self.config.encoders.signs[leg] * rows[:, 3 + leg]
        return th

    def _raw_counts(self, rows: np.ndarray) -> np.ndarray:
        th = self._wiring_theta(rows)
        return np.floor(th * (self.encoder_lines * self.quadrature / cv.TWO_PI) + 1e-9).astype(np.int64)

    def _counts(self, rows: np.ndarray, times: np.ndarray) -> np.ndarray:
        counts = self._raw_counts(rows) - self.encoder_reference
        for ch, t_stuck in self.faults.stuck_encoder.items():
            if 0 <= ch < NUM_ENCODER_INPUTS:
                stuck = times >= t_stuck
                if stuck.any():
                    if ch not in self._stuck_encoder_value:
                        self._stuck_encoder_value[ch] = int(counts[np.argmax(stuck), ch])
                    counts[stuck, ch] = self._stuck_encoder_value[ch]
        return counts

    def now(self) -> float:
        return self.clock.now()

    def present(self, t: float) -> bool:
        return t >= self.faults.absent_until and not self.faults.unplugged(t)

    def _check_replug(self, t: float) -> None:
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
    def _accel_volts(self, force: np.ndarray) -> np.ndarray:
        ac = self.config.accelerometer
        limit = ac.range_g * cv.STANDARD_GRAVITY
        f = np.clip(force, -limit, limit)
        volts = cv.specific_force_to_volts(f, np.array(ac.offsets), np.array(ac.sensitivity))
        if self.accel_noise > 0:
            volts = volts + self.rng.normal(0.0, 1.0, size=volts.shape) * (
                np.abs(np.array(ac.sensitivity)) * self.accel_noise / cv.STANDARD_GRAVITY)
        return volts

    def _x3m_duties(self, force: np.ndarray, times: np.ndarray, task: _Task) -> tuple[np.ndarray, int]:
        """Duty cycle of every PWM period the samples fall in (latched at the period's first sample)."""
        ic = self.config.inclinometer
        s = self.settings
        raw = np.arctan2(force[:, 0], force[:, 1]) + s.x3m_mount_offset
        dt = 1.0 / task.frequency
        if s.x3m_time_constant > 0:
            a = 1.0 - math.exp(-dt / s.x3m_time_constant)
            y0 = raw[0] if self._x3m_state is None else self._x3m_state
            filt = first_order_lowpass(raw, a, y0)
            self._x3m_state = float(filt[-1])
        else:
            filt = raw
        k = period_index(times, self.x3m_period, self.x3m_origin)
        k0, k1 = int(k[0]), int(k[-1])
        duties = np.empty(k1 - k0 + 1)
        for kk in range(k0, k1 + 1):
            if kk not in self._latched:
                first = int(np.searchsorted(k, kk))
                angle = float(filt[first]) + (self.rng.normal(0.0, self.x3m_noise) if self.x3m_noise > 0 else 0.0)
                duty = float(cv.angle_to_duty(ic.sign * angle, ic.duty_min, ic.duty_max, ic.angle_min,
                                              ic.angle_max))
                self._latched[kk] = duty
                if self.settings.record_truth:
                    self.truth["periods"].append((task.ident, kk, self.x3m_origin + kk * self.x3m_period, angle, duty))
            duties[kk - k0] = self._latched[kk]
        for old in [kk for kk in self._latched if kk < k0 - 2]:
            del self._latched[old]
        return duties, k0

    def _generate(self, task: _Task, count: int) -> None:
        """Produce the task's next ``count`` samples into its buffer."""
        j = task.generated + np.arange(count)
        times = task.start_time + j / task.frequency
        rows = self.motion.rows(times)
        dt = 1.0 / task.frequency
        force, self._last_velocity = specific_force(rows, self._last_velocity, dt,
                                                    self.config.accelerometer.mount_distance,
                                                    self.params.ramp_angle, self.params.gravity)
        # analog inputs
        analog = np.zeros((count, task.analog.size))
        volts = self._accel_volts(force)
        for col, ch in enumerate(task.analog):
            axis = [i for i, c in enumerate(self.config.accelerometer.channels) if c == ch]
            v = volts[:, axis[0]] if axis else self.rng.normal(0.0, UNCONNECTED_NOISE_V, size=count)
            if int(ch) in self.faults.stuck_analog:
                t_stuck, value = self.faults.stuck_analog[int(ch)]
                v = np.where(times >= t_stuck, value, v)
            lo, hi = self.analog_ranges[int(ch)]
            analog[:, col] = cv.adc_quantize(v, lo, hi, self.config.accelerometer.adc_bits)
        # encoders
        counts = self._counts(rows, times)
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

    def _overflow(self, task: _Task) -> None:
        task.overflows += 1
        if task.mode == BufferOverflowMode.ERROR_ON_OVERFLOW:
            task.overflowed = True
        else:                                   # drop the oldest samples
            self._drop(task, task.generated - task.consumed - task.samples_in_buffer)

    def _drop(self, task: _Task, n: int) -> None:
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
        if task.start_time < self.faults.unplug_at <= t:      # the board went away under the task
            end_time = self.faults.unplug_at - 1e-12
        target = int(math.floor((end_time - task.start_time) * task.frequency + 1e-9)) + 1
        if task.num_samples != INFINITE:
            target = min(target, task.num_samples)
        if task.overflowed:
            return                              # the task stopped acquiring: it must be stopped and restarted
        for t_over in sorted(self.faults.overflow_at):
            if t_over in self._fired_overflows:
                continue
            k_over = int(math.ceil((t_over - task.start_time) * task.frequency - 1e-9))
            if task.generated <= k_over < target:       # the buffer overflows as sample k_over arrives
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
                valid = (starts >= 0) & (task[np.maximum(starts, 0)] == task[ends]) & \
                        (index[np.maximum(starts, 0)] == index[ends] - (decimation - 1))
                ends, starts = ends[valid], starts[valid]
                csum = np.vstack((np.zeros((1, 3)), np.cumsum(force, axis=0)))
                force = (csum[ends + 1] - csum[starts]) / decimation
                t, task, index, theta = t[ends], task[ends], index[ends], theta[ends]
            out.update(t=t, task=task, index=index, theta=theta, force=force)
        else:
            out.update(t=np.zeros(0), task=np.zeros(0, np.int64), index=np.zeros(0, np.int64),
                       theta=np.zeros((0, 2)), force=np.zeros((0, 3)))
        periods = np.array(tr["periods"], dtype=np.float64).reshape(-1, 5)
        out.update(period_task=periods[:, 0].astype(np.int64), period_index=periods[:, 1].astype(np.int64),
                   period_start=periods[:, 2], period_angle=periods[:, 3], period_duty=periods[:, 4])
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
        np.savez_compressed(path, **arrays)


# --- the HIL handle ------------------------------------------------------------------------------
def _channels(channels: Any, num: int, limit: int, error: int) -> np.ndarray:
    if num < 0:
        _fail(error)
    if num == 0:
        return np.zeros(0, dtype=np.int64)
    if channels is None:
        _fail(error)
    ch = np.asarray(channels, dtype=np.int64).ravel()
    if ch.size < num:
        raise ValueError(f"{num} channels requested but the channel array holds {ch.size}")
    ch = ch[:num]
    if (ch < 0).any() or (ch >= limit).any():
        _fail(error)
    return ch


def _buffer(buffer: Any, dtype: Any, size: int, missing: int, what: str) -> np.ndarray | None:
    if size == 0:
        return None
    if buffer is None:
        _fail(missing)
    if not isinstance(buffer, np.ndarray) or buffer.dtype != np.dtype(dtype):
        raise TypeError(f"the {what} buffer must be a numpy array of {np.dtype(dtype).name}, "
                        f"got {type(buffer).__name__} {getattr(buffer, 'dtype', '')}")
    if buffer.size < size:
        raise ValueError(f"the {what} buffer holds {buffer.size} values, {size} needed")
    return buffer


class EmulatedHIL:
    """``quanser.hardware.HIL`` for the emulated Q8 of an :class:`EmulatedRig` (see :mod:`walker_daq.hil_api`)."""

    INFINITE = INFINITE
    _default_rig: EmulatedRig | None = None

    def __init__(self, card_type: str | None = None, card_identifier: str = "0", *, rig: EmulatedRig | None = None):
        self._rig = rig or self._default_rig
        if self._rig is None:
            raise ValueError("EmulatedHIL needs a rig (use make_api(rig).HIL)")
        self._session: int | None = None
        self._tasks: list[_Task] = []
        if card_type is not None:
            self.open(card_type, card_identifier)

    # --- open / close -------------------------------------------------------------------------
    def open(self, card_type: str, card_identifier: str = "0") -> None:
        rig = self._rig
        with rig.lock:
            t = rig.now()
            rig._check_replug(t)
            if card_type not in BOARD_TYPES:
                _fail(q.QERR_UNRECOGNIZED_BOARD_TYPE)
            if str(card_identifier) != "0" or not rig.present(t):
                _fail(q.QERR_BOARD_NOT_FOUND)
            if rig.handles_open:
                _fail(q.QERR_BOARD_IN_USE)
            rig.handles_open += 1
            self._session = rig.session
            self.card_type = card_type

    def is_valid(self) -> bool:
        rig = self._rig
        with rig.lock:
            t = rig.now()
            rig._check_replug(t)
            return self._session is not None and self._session == rig.session and not rig.faults.unplugged(t)

    def close(self) -> None:
        rig = self._rig
        with rig.lock:
            if self._session is None:
                return
            for task in self._tasks:
                task.running = False
                task.deleted = True
            if rig.task in self._tasks:
                rig.task = None
            self._tasks = []
            if self._session == rig.session:
                rig.handles_open = max(0, rig.handles_open - 1)
            self._session = None

    def _check(self) -> float:
        """Rig time now; HILError if the handle is closed or its board is gone."""
        rig = self._rig
        t = rig.now()
        rig._check_replug(t)
        if self._session is None:
            _fail(q.QERR_INVALID_BOARD_HANDLE)
        if rig.faults.unplugged(t) or self._session != rig.session:
            _fail(q.QERR_NO_SUCH_DEVICE)
        return t

    # --- configuration ------------------------------------------------------------------------
    def set_encoder_counts(self, channels: Any, num_channels: int, buffer: Any) -> None:
        rig = self._rig
        with rig.lock:
            t = self._check()
            ch = _channels(channels, num_channels, NUM_ENCODER_INPUTS, q.QERR_INVALID_ENCODER_INPUT_CHANNEL)
            values = np.asarray(buffer, dtype=np.int64).ravel()[:ch.size]
            pose = rig.pose(t)
            raw = rig._raw_counts(pose[None, :])[0]
            for c, v in zip(ch, values):
                rig.encoder_reference[c] = raw[c] - int(v)
                rig._stuck_encoder_value.pop(int(c), None)

    def set_encoder_quadrature_mode(self, channels: Any, num_channels: int, modes: Any) -> None:
        rig = self._rig
        with rig.lock:
            t = self._check()
            ch = _channels(channels, num_channels, NUM_ENCODER_INPUTS, q.QERR_INVALID_ENCODER_INPUT_CHANNEL)
            values = [int(m) for m in np.asarray(modes).ravel()[:ch.size]]
            if any(m not in (1, 2, 4) for m in values):
                _fail(q.QERR_INVALID_ENCODER_QUADRATURE_MODE)
            pose = rig.pose(t)
            before = rig._raw_counts(pose[None, :])[0] - rig.encoder_reference
            for c, m in zip(ch, values):
                rig.quadrature[c] = m
            after_raw = rig._raw_counts(pose[None, :])[0]
            for c in ch:                       # the counter value does not jump; it counts at the new rate
                rig.encoder_reference[c] = after_raw[c] - before[c]

    def set_analog_input_ranges(self, channels: Any, num_channels: int, minimums: Any, maximums: Any) -> None:
        rig = self._rig
        with rig.lock:
            self._check()
            ch = _channels(channels, num_channels, NUM_ANALOG_INPUTS, q.QERR_INVALID_ANALOG_INPUT_CHANNEL)
            lo = np.asarray(minimums, dtype=np.float64).ravel()
            hi = np.asarray(maximums, dtype=np.float64).ravel()
            for i, c in enumerate(ch):
                pair = (float(lo[i]), float(hi[i]))
                if pair not in ANALOG_RANGES:
                    _fail(q.QERR_INVALID_ANALOG_INPUT_RANGE)
                rig.analog_ranges[c] = pair

    def set_digital_directions(self, input_channels: Any, num_input_channels: int, output_channels: Any,
                               num_output_channels: int) -> None:
        rig = self._rig
        with rig.lock:
            self._check()
            ins = _channels(input_channels, num_input_channels, NUM_DIGITAL_CHANNELS,
                            q.QERR_INVALID_DIGITAL_INPUT_CHANNEL)
            outs = _channels(output_channels, num_output_channels, NUM_DIGITAL_CHANNELS,
                             q.QERR_INVALID_DIGITAL_OUTPUT_CHANNEL)
            if set(ins.tolist()) & set(outs.tolist()):
                _fail(q.QERR_CONFLICTING_DIGITAL_DIRECTIONS)
            rig.digital_outputs = (rig.digital_outputs - set(ins.tolist())) | set(outs.tolist())

    # --- immediate reads ----------------------------------------------------------------------
    def _now_sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        rig = self._rig
        pose = rig.pose(t)
        return pose, rig._counts(pose[None, :], np.array([t]))[0]

    def read_encoder(self, channels: Any, num_channels: int, buffer: Any) -> None:
        rig = self._rig
        with rig.lock:
            t = self._check()
            ch = _channels(channels, num_channels, NUM_ENCODER_INPUTS, q.QERR_INVALID_ENCODER_INPUT_CHANNEL)
            out = _buffer(buffer, np.int32, ch.size, q.QERR_MISSING_ENCODER_INPUT_BUFFER, "encoder")
            if out is not None:
                _, counts = self._now_sample(t)
                out[:ch.size] = counts[ch]

    def read_analog(self, channels: Any, num_channels: int, buffer: Any) -> None:
        rig = self._rig
        with rig.lock:
            t = self._check()
            ch = _channels(channels, num_channels, NUM_ANALOG_INPUTS, q.QERR_INVALID_ANALOG_INPUT_CHANNEL)
            out = _buffer(buffer, np.float64, ch.size, q.QERR_MISSING_ANALOG_INPUT_BUFFER, "analog")
            if out is not None:
                pose = rig.pose(t)
                rows = np.vstack((pose, pose))
                force, _ = specific_force(rows, None, 1.0, rig.config.accelerometer.mount_distance,
                                          rig.params.ramp_angle, rig.params.gravity)
                volts = rig._accel_volts(force[-1:])[0]
                for i, c in enumerate(ch):
                    axis = [k for k, a in enumerate(rig.config.accelerometer.channels) if a == c]
                    v = volts[axis[0]] if axis else 0.0
                    if int(c) in rig.faults.stuck_analog and t >= rig.faults.stuck_analog[int(c)][0]:
                        v = rig.faults.stuck_analog[int(c)][1]
                    lo, hi = rig.analog_ranges[int(c)]
                    out[i] = float(cv.adc_quantize(v, lo, hi, rig.config.accelerometer.adc_bits))

    def read_digital(self, channels: Any, num_channels: int, buffer: Any) -> None:
        rig = self._rig
        with rig.lock:
            t = self._check()
            ch = _channels(channels, num_channels, NUM_DIGITAL_CHANNELS, q.QERR_INVALID_DIGITAL_INPUT_CHANNEL)
            out = _buffer(buffer, np.int8, ch.size, q.QERR_MISSING_DIGITAL_INPUT_BUFFER, "digital")
            if out is not None:
                out[:ch.size] = 0
                for i, c in enumerate(ch):
                    if int(c) in rig.faults.stuck_digital and t >= rig.faults.stuck_digital[int(c)][0]:
                        out[i] = 1 if rig.faults.stuck_digital[int(c)][1] else 0
                    elif int(c) == rig.config.inclinometer.channel:
                        k = int(period_index(np.array([t]), rig.x3m_period, rig.x3m_origin)[0])
                        duty = rig._latched.get(k, 0.5)
                        phase = (t - rig.x3m_origin) / rig.x3m_period - k
                        out[i] = 1 if phase < duty else 0

    # --- tasks --------------------------------------------------------------------------------
    def _task(self, task: Any) -> _Task:
        if not isinstance(task, _Task) or task.deleted or task not in self._tasks:
            _fail(q.QERR_INVALID_TASK_HANDLE)
        return task

    def task_create_reader(self, samples_in_task_buffer: int, analog_channels: Any, num_analog_channels: int,
                           encoder_channels: Any, num_encoder_channels: int, digital_channels: Any,
                           num_digital_channels: int, other_channels: Any, num_other_channels: int) -> _Task:
        rig = self._rig
        with rig.lock:
            self._check()
            if int(samples_in_task_buffer) <= 0:
                _fail(q.QERR_INVALID_NUMBER_OF_SAMPLES_IN_BUFFER)
            if num_other_channels:
                _fail(q.QERR_OTHER_INPUT_CHANNELS_NOT_SUPPORTED)
            a = _channels(analog_channels, num_analog_channels, NUM_ANALOG_INPUTS, q.QERR_INVALID_ANALOG_INPUT_CHANNEL)
            e = _channels(encoder_channels, num_encoder_channels, NUM_ENCODER_INPUTS,
                          q.QERR_INVALID_ENCODER_INPUT_CHANNEL)
            d = _channels(digital_channels, num_digital_channels, NUM_DIGITAL_CHANNELS,
                          q.QERR_INVALID_DIGITAL_INPUT_CHANNEL)
            rig._task_ids += 1
            task = _Task(rig._task_ids, int(samples_in_task_buffer), a, e, d)
            self._tasks.append(task)
            return task

    def task_set_buffer_overflow_mode(self, task: Any, mode: int) -> None:
        with self._rig.lock:
            self._check()
            t = self._task(task)
            if int(mode) not in (BufferOverflowMode.ERROR_ON_OVERFLOW, BufferOverflowMode.OVERWRITE_ON_OVERFLOW):
                raise ValueError(f"unsupported buffer overflow mode {mode}")
            t.mode = int(mode)

    def task_start(self, task: Any, clock: int, frequency: float, num_samples: int) -> None:
        rig = self._rig
        with rig.lock:
            now = self._check()
            t = self._task(task)
            if int(clock) not in (Clock.HARDWARE_CLOCK_0, Clock.HARDWARE_CLOCK_1):
                _fail(q.QERR_CLOCK_NOT_SUPPORTED)
            if not frequency > 0:
                _fail(q.QERR_CLOCK_FREQUENCY_NOT_POSITIVE)
            if frequency > MAX_CLOCK_FREQUENCY:
                _fail(q.QERR_CLOCK_FREQUENCY_TOO_HIGH)
            if int(num_samples) != INFINITE and int(num_samples) <= 0:
                _fail(q.QERR_INVALID_NUMBER_OF_SAMPLES)
            if rig.task is not None and rig.task.running and rig.task is not t:
                _fail(q.QERR_HARDWARE_CLOCK_IN_USE)
            t.frequency = float(frequency)
            t.num_samples = int(num_samples)
            t.start_time = now
            t.running = True
            t.generated = t.consumed = 0
            t.overflowed = False
            t.pending = []
            rig.task = t
            rig._last_velocity = None
            rig._x3m_state = None
            if rig.settings.record_truth:
                rig.truth["tasks"].append((t.ident, now, t.frequency))

    def task_read(self, task: Any, num_samples: int, analog_buffer: Any, encoder_buffer: Any, digital_buffer: Any,
                  other_buffer: Any) -> int:
        rig = self._rig
        with rig.lock:
            self._check()
            t = self._task(task)
            n = int(num_samples)
            if n <= 0:
                _fail(q.QERR_INVALID_NUMBER_OF_SAMPLES)
            if n > t.samples_in_buffer:
                _fail(q.QERR_TOO_MANY_SAMPLES_FOR_BUFFER)
            a_out = _buffer(analog_buffer, np.float64, n * t.analog.size, q.QERR_MISSING_ANALOG_INPUT_BUFFER, "analog")
            e_out = _buffer(encoder_buffer, np.int32, n * t.encoder.size, q.QERR_MISSING_ENCODER_INPUT_BUFFER,
                            "encoder")
            d_out = _buffer(digital_buffer, np.int8, n * t.digital.size, q.QERR_MISSING_DIGITAL_INPUT_BUFFER,
                            "digital")
            if not t.running:
                _fail(q.QERR_INVALID_TASK_HANDLE)
            if t.num_samples != INFINITE:
                n = min(n, t.num_samples - t.consumed)
                if n <= 0:
                    return 0
            needed = t.start_time + (t.consumed + n - 1) / t.frequency
        # wait (without the lock) until the samples exist, or until the board goes away
        wake = min(needed, rig.faults.unplug_at) if rig.faults.unplug_at > rig.now() else needed
        rig.clock.sleep_until(wake)
        with rig.lock:
            now = max(rig.now(), wake)
            self._check()
            t = self._task(task)
            rig.sync(now)
            if t.overflowed:
                _fail(q.QERR_BUFFER_OVERFLOW)
            if t.generated - t.consumed < n:     # only when unplugged at the end of the wait
                self._check()
                _fail(q.QERR_NO_SUCH_DEVICE)
            self._pop(t, n, a_out, e_out, d_out)
            return n

    @staticmethod
    def _pop(t: _Task, n: int, a_out: np.ndarray | None, e_out: np.ndarray | None, d_out: np.ndarray | None) -> None:
        done = 0
        while done < n:
            first, a, e, d = t.pending[0]
            take = min(n - done, a.shape[0])
            if a_out is not None:
                a_out[done * t.analog.size:(done + take) * t.analog.size] = a[:take].ravel()
            if e_out is not None:
                e_out[done * t.encoder.size:(done + take) * t.encoder.size] = e[:take].ravel()
            if d_out is not None:
                d_out[done * t.digital.size:(done + take) * t.digital.size] = d[:take].ravel()
            if take == a.shape[0]:
                t.pending.pop(0)
            else:
                t.pending[0] = (first + take, a[take:], e[take:], d[take:])
            done += take
        t.consumed += n

    def task_stop(self, task: Any) -> None:
        rig = self._rig
        with rig.lock:
            t = self._task(task)
            t.running = False
            t.pending = []
            if rig.task is t:
                rig.task = None

    def task_delete(self, task: Any) -> None:
        rig = self._rig
        with rig.lock:
            t = self._task(task)
            t.running = False
            t.deleted = True
            self._tasks.remove(t)
            if rig.task is t:
                rig.task = None

    def task_get_buffer_overflows(self, task: Any) -> int:
        with self._rig.lock:
            self._check()
            return self._task(task).overflows

    def task_flush(self, task: Any) -> None:
        with self._rig.lock:
            self._check()
            self._task(task)


def make_api(rig: EmulatedRig) -> q.HilApi:
    """A HilApi whose ``HIL(card_type, card_identifier)`` opens ``rig``'s emulated Q8."""
    bound = type("HIL", (EmulatedHIL,), {"_default_rig": rig})
    return q.HilApi(HIL=bound, HILError=HILError, Clock=Clock, EncoderQuadratureMode=EncoderQuadratureMode,
                    INFINITE=INFINITE, name="walker_daq.emulated_board")
