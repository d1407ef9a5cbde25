"""The emulated Q8's HIL handle: :class:`EmulatedHIL` mirrors the subset of ``quanser.hardware.HIL`` described
in :mod:`walker_daq.rig.hil_api` (same method names, arguments, buffer semantics and HILError codes) over
an :class:`~walker_daq.rig.emulated_rig.EmulatedRig`; :func:`make_api` gives a
:class:`~walker_daq.rig.hil_api.HilApi` whose ``HIL(card_type, card_identifier)`` opens the rig's board,
so the DAQ runs against it unchanged.

At the type boundary it follows the real layer: every scalar argument goes through the C prototype's type
(:func:`walker_daq.rig.hil_types.to_c`: a negative ``num_samples`` raises ``OverflowError``, as cffi does in
Quanser's layer), and ``num_samples`` of ``task_start`` is finite unless it is (t_uint32) -1. Buffers are
checked more strictly than the layer does (numpy dtype and size).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from walker_sim.sensors import specific_force

from . import conversions as cv
from . import hil_api as q
from .emulated_rig import EmulatedRig, ReaderTask
from .hil_types import to_c
from .pwm import period_index
from .q8 import (
    ANALOG_RANGES,
    BOARD_TYPES,
    MAX_CLOCK_FREQUENCY,
    NUM_ANALOG_INPUTS,
    NUM_DIGITAL_CHANNELS,
    NUM_ENCODER_INPUTS,
    RUN_UNTIL_STOPPED,
    BufferOverflowMode,
    Clock,
    EncoderQuadratureMode,
    HILError,
    fail,
)


# --- the HIL handle ------------------------------------------------------------------------------
def _channels(channels: Any, num: int, limit: int, error: int) -> np.ndarray:
    if num < 0:
        fail(error)
    if num == 0:
        return np.zeros(0, dtype=np.int64)
    if channels is None:
        fail(error)
    ch = np.asarray(channels, dtype=np.int64).ravel()
    if ch.size < num:
        raise ValueError(f"{num} channels requested but the channel array holds {ch.size}")
    ch = ch[:num]
    if (ch < 0).any() or (ch >= limit).any():
        fail(error)
    return ch


def _buffer(buffer: Any, dtype: Any, size: int, missing: int, what: str) -> np.ndarray | None:
    if size == 0:
        return None
    if buffer is None:
        fail(missing)
    if not isinstance(buffer, np.ndarray) or buffer.dtype != np.dtype(dtype):
        raise TypeError(
            f"the {what} buffer must be a numpy array of {np.dtype(dtype).name}, "
            f"got {type(buffer).__name__} {getattr(buffer, 'dtype', '')}"
        )
    if buffer.size < size:
        raise ValueError(f"the {what} buffer holds {buffer.size} values, {size} needed")
    return buffer


class EmulatedHIL:
    """``quanser.hardware.HIL`` for the emulated Q8 of an :class:`EmulatedRig` (see :mod:`walker_daq.rig.hil_api`)."""

    _default_rig: EmulatedRig | None = None

    def __init__(self, card_type: str | None = None, card_identifier: str = "0", *, rig: EmulatedRig | None = None):
        bound = rig or self._default_rig
        if bound is None:
            raise ValueError("EmulatedHIL needs a rig (use make_api(rig).HIL)")
        self._rig: EmulatedRig = bound
        self._session: int | None = None
        self._tasks: list[ReaderTask] = []
        if card_type is not None:
            self.open(card_type, card_identifier)

    # --- open / close -------------------------------------------------------------------------
    def open(self, card_type: str, card_identifier: str = "0") -> None:
        rig = self._rig
        with rig.lock:
            t = rig.now()
            rig.check_replug(t)
            if card_type not in BOARD_TYPES:
                fail(q.QERR_UNRECOGNIZED_BOARD_TYPE)
            if str(card_identifier) != "0" or not rig.present(t):
                fail(q.QERR_BOARD_NOT_FOUND)
            if rig.handles_open:
                fail(q.QERR_BOARD_IN_USE)
            rig.handles_open += 1
            self._session = rig.session
            self.card_type = card_type

    def is_valid(self) -> bool:
        rig = self._rig
        with rig.lock:
            t = rig.now()
            rig.check_replug(t)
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
        rig.check_replug(t)
        if self._session is None:
            fail(q.QERR_INVALID_BOARD_HANDLE)
        if rig.faults.unplugged(t) or self._session != rig.session:
            fail(q.QERR_NO_SUCH_DEVICE)
        return t

    # --- configuration ------------------------------------------------------------------------
    def set_encoder_counts(self, channels: Any, num_channels: int, buffer: Any) -> None:
        (num_channels,) = to_c("set_encoder_counts", num_channels)
        rig = self._rig
        with rig.lock:
            t = self._check()
            ch = _channels(channels, num_channels, NUM_ENCODER_INPUTS, q.QERR_INVALID_ENCODER_INPUT_CHANNEL)
            values = np.asarray(buffer, dtype=np.int64).ravel()[: ch.size]
            pose = rig.pose(t)
            raw = rig.raw_counts(pose[None, :])[0]
            for c, v in zip(ch, values):
                rig.encoder_reference[c] = raw[c] - int(v)
                rig.stuck_encoder_value.pop(int(c), None)

    def set_encoder_quadrature_mode(self, channels: Any, num_channels: int, modes: Any) -> None:
        (num_channels,) = to_c("set_encoder_quadrature_mode", num_channels)
        rig = self._rig
        with rig.lock:
            t = self._check()
            ch = _channels(channels, num_channels, NUM_ENCODER_INPUTS, q.QERR_INVALID_ENCODER_INPUT_CHANNEL)
            values = [int(m) for m in np.asarray(modes).ravel()[: ch.size]]
            if any(m not in (1, 2, 4) for m in values):
                fail(q.QERR_INVALID_ENCODER_QUADRATURE_MODE)
            pose = rig.pose(t)
            before = rig.raw_counts(pose[None, :])[0] - rig.encoder_reference
            for c, m in zip(ch, values):
                rig.quadrature[c] = m
            after_raw = rig.raw_counts(pose[None, :])[0]
            for c in ch:  # the counter value does not jump; it counts at the new rate
                rig.encoder_reference[c] = after_raw[c] - before[c]

    def set_analog_input_ranges(self, channels: Any, num_channels: int, minimums: Any, maximums: Any) -> None:
        (num_channels,) = to_c("set_analog_input_ranges", num_channels)
        rig = self._rig
        with rig.lock:
            self._check()
            ch = _channels(channels, num_channels, NUM_ANALOG_INPUTS, q.QERR_INVALID_ANALOG_INPUT_CHANNEL)
            lo = np.asarray(minimums, dtype=np.float64).ravel()
            hi = np.asarray(maximums, dtype=np.float64).ravel()
            for i, c in enumerate(ch):
                pair = (float(lo[i]), float(hi[i]))
                if pair not in ANALOG_RANGES:
                    fail(q.QERR_INVALID_ANALOG_INPUT_RANGE)
                rig.analog_ranges[c] = pair

    def set_digital_directions(
        self, input_channels: Any, num_input_channels: int, output_channels: Any, num_output_channels: int
    ) -> None:
        num_input_channels, num_output_channels = to_c(
            "set_digital_directions", num_input_channels, num_output_channels
        )
        rig = self._rig
        with rig.lock:
            self._check()
            ins = _channels(
                input_channels, num_input_channels, NUM_DIGITAL_CHANNELS, q.QERR_INVALID_DIGITAL_INPUT_CHANNEL
            )
            outs = _channels(
                output_channels, num_output_channels, NUM_DIGITAL_CHANNELS, q.QERR_INVALID_DIGITAL_OUTPUT_CHANNEL
            )
            if set(ins.tolist()) & set(outs.tolist()):
                fail(q.QERR_CONFLICTING_DIGITAL_DIRECTIONS)
            rig.digital_outputs = (rig.digital_outputs - set(ins.tolist())) | set(outs.tolist())

    # --- immediate reads ----------------------------------------------------------------------
    def _now_sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        rig = self._rig
        pose = rig.pose(t)
        return pose, rig.counts(pose[None, :], np.array([t]))[0]

    def read_encoder(self, channels: Any, num_channels: int, buffer: Any) -> None:
        (num_channels,) = to_c("read_encoder", num_channels)
        rig = self._rig
        with rig.lock:
            t = self._check()
            ch = _channels(channels, num_channels, NUM_ENCODER_INPUTS, q.QERR_INVALID_ENCODER_INPUT_CHANNEL)
            out = _buffer(buffer, np.int32, ch.size, q.QERR_MISSING_ENCODER_INPUT_BUFFER, "encoder")
            if out is not None:
                _, counts = self._now_sample(t)
                out[: ch.size] = counts[ch]

    def read_analog(self, channels: Any, num_channels: int, buffer: Any) -> None:
        (num_channels,) = to_c("read_analog", num_channels)
        rig = self._rig
        with rig.lock:
            t = self._check()
            ch = _channels(channels, num_channels, NUM_ANALOG_INPUTS, q.QERR_INVALID_ANALOG_INPUT_CHANNEL)
            out = _buffer(buffer, np.float64, ch.size, q.QERR_MISSING_ANALOG_INPUT_BUFFER, "analog")
            if out is not None:
                pose = rig.pose(t)
                rows = np.vstack((pose, pose))
                force, _ = specific_force(
                    rows, None, 1.0, rig.config.accelerometer.mount_distance, rig.params.ramp_angle, rig.params.gravity
                )
                volts = rig.accel_volts(force[-1:])[0]
                for i, c in enumerate(ch):
                    axis = [k for k, a in enumerate(rig.config.accelerometer.channels) if a == c]
                    v = volts[axis[0]] if axis else 0.0
                    if int(c) in rig.faults.stuck_analog and t >= rig.faults.stuck_analog[int(c)][0]:
                        v = rig.faults.stuck_analog[int(c)][1]
                    lo, hi = rig.analog_ranges[int(c)]
                    out[i] = float(cv.adc_quantize(v, lo, hi, rig.config.accelerometer.adc_bits))

    def read_digital(self, channels: Any, num_channels: int, buffer: Any) -> None:
        (num_channels,) = to_c("read_digital", num_channels)
        rig = self._rig
        with rig.lock:
            t = self._check()
            ch = _channels(channels, num_channels, NUM_DIGITAL_CHANNELS, q.QERR_INVALID_DIGITAL_INPUT_CHANNEL)
            out = _buffer(buffer, np.int8, ch.size, q.QERR_MISSING_DIGITAL_INPUT_BUFFER, "digital")
            if out is not None:
                out[: ch.size] = 0
                for i, c in enumerate(ch):
                    if int(c) in rig.faults.stuck_digital and t >= rig.faults.stuck_digital[int(c)][0]:
                        out[i] = 1 if rig.faults.stuck_digital[int(c)][1] else 0
                    elif int(c) == rig.config.inclinometer.channel:
                        k = int(period_index(np.array([t]), rig.x3m_period, rig.x3m_origin)[0])
                        duty = rig.latched.get(k, 0.5)
                        phase = (t - rig.x3m_origin) / rig.x3m_period - k
                        out[i] = 1 if phase < duty else 0

    # --- tasks --------------------------------------------------------------------------------
    def _task(self, task: Any) -> ReaderTask:
        if not isinstance(task, ReaderTask) or task.deleted or task not in self._tasks:
            fail(q.QERR_INVALID_TASK_HANDLE)
        return task

    def task_create_reader(
        self,
        samples_in_task_buffer: int,
        analog_channels: Any,
        num_analog_channels: int,
        encoder_channels: Any,
        num_encoder_channels: int,
        digital_channels: Any,
        num_digital_channels: int,
        other_channels: Any,
        num_other_channels: int,
    ) -> ReaderTask:
        (
            samples_in_task_buffer,
            num_analog_channels,
            num_encoder_channels,
            num_digital_channels,
            num_other_channels,
        ) = to_c(
            "task_create_reader",
            samples_in_task_buffer,
            num_analog_channels,
            num_encoder_channels,
            num_digital_channels,
            num_other_channels,
        )
        rig = self._rig
        with rig.lock:
            self._check()
            if int(samples_in_task_buffer) <= 0:
                fail(q.QERR_INVALID_NUMBER_OF_SAMPLES_IN_BUFFER)
            if num_other_channels:
                fail(q.QERR_OTHER_INPUT_CHANNELS_NOT_SUPPORTED)
            a = _channels(analog_channels, num_analog_channels, NUM_ANALOG_INPUTS, q.QERR_INVALID_ANALOG_INPUT_CHANNEL)
            e = _channels(
                encoder_channels, num_encoder_channels, NUM_ENCODER_INPUTS, q.QERR_INVALID_ENCODER_INPUT_CHANNEL
            )
            d = _channels(
                digital_channels, num_digital_channels, NUM_DIGITAL_CHANNELS, q.QERR_INVALID_DIGITAL_INPUT_CHANNEL
            )
            rig.task_ids += 1
            task = ReaderTask(rig.task_ids, int(samples_in_task_buffer), a, e, d)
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
        clock, frequency, num_samples = to_c("task_start", clock, frequency, num_samples)
        rig = self._rig
        with rig.lock:
            now = self._check()
            t = self._task(task)
            if int(clock) not in (Clock.HARDWARE_CLOCK_0, Clock.HARDWARE_CLOCK_1):
                fail(q.QERR_CLOCK_NOT_SUPPORTED)
            if not frequency > 0:
                fail(q.QERR_CLOCK_FREQUENCY_NOT_POSITIVE)
            if frequency > MAX_CLOCK_FREQUENCY:
                fail(q.QERR_CLOCK_FREQUENCY_TOO_HIGH)
            if num_samples == 0:
                fail(q.QERR_INVALID_NUMBER_OF_SAMPLES)
            if rig.task is not None and rig.task.running and rig.task is not t:
                fail(q.QERR_HARDWARE_CLOCK_IN_USE)
            if rig.settings.task_start_latency > 0:  # the driver programs the board before sample 0
                rig.clock.sleep_until(now + rig.settings.task_start_latency)
                now = rig.now()
            t.frequency = float(frequency)
            t.num_samples = int(num_samples)
            t.start_time = now
            t.running = True
            t.generated = t.consumed = 0
            t.overflowed = False
            t.pending = []
            rig.task = t
            rig.last_velocity = None
            rig.x3m_state = None
            if rig.settings.record_truth:
                rig.truth["tasks"].append((t.ident, now, t.frequency))

    def task_read(
        self,
        task: Any,
        num_samples: int,
        analog_buffer: Any,
        encoder_buffer: Any,
        digital_buffer: Any,
        other_buffer: Any,
    ) -> int:
        (num_samples,) = to_c("task_read", num_samples)
        rig = self._rig
        with rig.lock:
            self._check()
            t = self._task(task)
            n = int(num_samples)
            if n <= 0:
                fail(q.QERR_INVALID_NUMBER_OF_SAMPLES)
            if n > t.samples_in_buffer:
                fail(q.QERR_TOO_MANY_SAMPLES_FOR_BUFFER)
            a_out = _buffer(analog_buffer, np.float64, n * t.analog.size, q.QERR_MISSING_ANALOG_INPUT_BUFFER, "analog")
            e_out = _buffer(
                encoder_buffer, np.int32, n * t.encoder.size, q.QERR_MISSING_ENCODER_INPUT_BUFFER, "encoder"
            )
            d_out = _buffer(digital_buffer, np.int8, n * t.digital.size, q.QERR_MISSING_DIGITAL_INPUT_BUFFER, "digital")
            if not t.running:
                fail(q.QERR_INVALID_TASK_HANDLE)
            if t.num_samples != RUN_UNTIL_STOPPED:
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
                fail(q.QERR_BUFFER_OVERFLOW)
            if t.generated - t.consumed < n:  # only when unplugged at the end of the wait
                self._check()
                fail(q.QERR_NO_SUCH_DEVICE)
            self._pop(t, n, a_out, e_out, d_out)
            return n

    @staticmethod
    def _pop(
        t: ReaderTask, n: int, a_out: np.ndarray | None, e_out: np.ndarray | None, d_out: np.ndarray | None
    ) -> None:
        done = 0
        while done < n:
            first, a, e, d = t.pending[0]
            take = min(n - done, a.shape[0])
            if a_out is not None:
                a_out[done * t.analog.size : (done + take) * t.analog.size] = a[:take].ravel()
            if e_out is not None:
                e_out[done * t.encoder.size : (done + take) * t.encoder.size] = e[:take].ravel()
            if d_out is not None:
                d_out[done * t.digital.size : (done + take) * t.digital.size] = d[:take].ravel()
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
    return q.HilApi(
        HIL=bound,
        HILError=HILError,
        Clock=Clock,
        EncoderQuadratureMode=EncoderQuadratureMode,
        name="walker_daq.rig.emulated_hil",
    )
