"""The acquisition engine: board -> reader task -> converted samples, with the fault policy (no ROS).

:class:`DaqEngine` runs in a worker thread (``run()``). It opens the board through a
:class:`walker_daq.rig.hil_api.HilApi` (Quanser's or the emulated board's), configures the channels, zeroes the
encoders at the first open when ``encoders.zero_at_start`` (the thesis starts the DAQ with the feet locked
together), runs a hardware-timed reader task and hands every converted chunk to a :class:`Listener`.

Two threads: the *reader* (``run()``) only calls the board, stamps and converts; every chunk goes into a
bounded queue (``board.publish_queue_s``) that a *publisher* thread drains into the listener (DDS), so a slow
subscriber never holds the board. A full queue drops the chunk and the loss is reported like any other gap.

Stamps: sample k of a task is stamped ``base + k / sample_rate``. Sample 0 is taken inside ``task_start``, at a
time the API does not return; ``base`` is bracketed by the clock before and after the call and tightened by
every read (``task_read`` of the samples up to k cannot return before sample k was taken). A read that waited
for its samples returned as they arrived, so the first such read fixes the base for the task; the chunks
read before it are held until then (at most ``BASE_HOLD_S``).

A task's first published sample is the first one with a complete PWM decode window (``inclinometer.
decode_window_s``): the inclinometer is never NaN after a start; at a restart the samples before it are part
of the reported gap.

Faults (each: a log line, a ``fault`` event, /diagnostics ERROR at once and for ``fault_hold_s``; what was
already published stays as it was; the next published sample after a gap comes with a ``data_gap`` event
that gives the gap's start, end and samples lost — never a silent gap):

* board not found at start: retried with exponential back-off, ``reconnect.max_attempts`` times, then stop;
* buffer overflow: the task is stopped, deleted and re-created (the board stays open, so the encoder
  counters keep their zero) -> a gap;
* a short or empty read (the task stopped or ran out): the samples read are published; if the board is
  still valid the task is restarted (a gap), else the board is lost (below);
* a read that has not returned for two read periods: /diagnostics WARN; for ``board.read_timeout_s``: ERROR;
* board lost mid-trial (any other HIL error of a running task): ``fault_policy`` ``stop`` closes and stops
  cleanly; ``recover`` re-opens with back-off. The counters of a re-opened board no longer hold the zero
  (a re-plugged Q8-USB reads 0 wherever the legs are), so nothing is published until the encoders are
  zeroed again (feet locked together, ``calibrate_encoders``); the diagnostics say so;
* a channel stuck (encoder, accelerometer rail, inclinometer line): reported by :mod:`walker_daq.rig.health`;
  the samples keep flowing (a stuck inclinometer line publishes NaN).

Channel numbers, the board type, the sample rate or the analog range that the board refuses at start, and
any "not supported" error of a configuration call, raise :class:`ConfigurationRefused` naming the
configuration key (no retries). A HIL call that raises anything but a ``HILError`` (the layer's type check,
an API that differs) stops the engine with exit code :data:`EXIT_HIL_CALL`; in every case the task is
stopped and deleted and the board closed.

Exit codes (``exit_code``): 0 finished or stopped on request, :data:`EXIT_FAULT` a fault stopped it (board never
found, board lost under ``fault_policy: stop``, an internal error), :data:`EXIT_REFUSED` the configuration was
refused, :data:`EXIT_HIL_CALL` a HIL call failed outside the HIL error contract.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from walker_ros.contract import event_detail

from ..errors import WalkerDaqError
from . import hil_api as q
from .calibration import (
    Calibration,
    CalibrationError,
    EncoderZero,
    InclinometerZero,
    encoder_record,
    encoder_zero,
    inclinometer_record,
    inclinometer_zero,
)
from .config import DaqConfig
from .converter import Converter, Samples
from .health import ERROR, OK, WARN, DiagItem, Health

POLICIES = ("recover", "stop")
EXIT_FAULT, EXIT_REFUSED, EXIT_HIL_CALL = 1, 2, 3
#: s of a task's samples held before publishing when no read has waited for its samples yet (a reader that
#: only catches up cannot bound sample 0's time tightly); then they go out on the bound they have
BASE_HOLD_S = 1.0
#: when the reader is this far behind the board (s), the publisher sleeps PUBLISHER_YIELD_S after each read's
#: samples: the board's buffer (2 s) is the hard limit, the publish queue (10 s) can wait
READER_LAG_YIELD_S = 0.1
PUBLISHER_YIELD_S = 0.002


def slot_index(elapsed: float, period: float) -> int:
    """The publish-grid slot of a sample ``elapsed`` s after the first published one: round half up, robust to
    the float error of the stamps (so the slot of the last sample is the first one's plus the samples between).
    Expected samples from the first to the last stamp: ``slot_index(last - first, period) + 1``."""
    return math.floor(elapsed / period + 0.5 + 1e-6)


def unbroken_sample_counts(span: float, period: float, stamp_error: float = 2e-6) -> frozenset[int]:
    """The sample counts an unbroken stream whose first and last stamps lie ``span`` s apart can have, for
    checking an account (published + lost) from its printed stamps: ``slot_index(span, period) + 1``, and the
    neighbouring count too when ``span`` lies within ``stamp_error`` s of half a period off the grid. A task
    restarted after a gap samples on its own grid, at any fraction of a period from the old one; near half a
    period, which slot its samples take is decided by the stamps' last bits, which printed stamps (1 us) and
    float seconds at today's epoch (ulp 0.24 us) do not keep."""
    below = math.floor(span / period)
    if abs(span / period - below - 0.5) * period > stamp_error:
        return frozenset({slot_index(span, period) + 1})
    return frozenset({below + 1, below + 2})


class ConfigurationRefused(WalkerDaqError):
    """The board refused a configured value: ``key`` names the configuration key."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key = key


class _ShortRead(Exception):
    """A short read that means the board is lost; handled like a HIL error of a running task."""


class Listener(Protocol):
    def on_samples(self, samples: Samples, base: float, mask: np.ndarray) -> None:
        """Publish ``samples`` where ``mask``; stamp = base + samples.offsets (s)."""

    def on_event(self, name: str, detail: str, stamp: float) -> None:
        """A trial event (started, fault, data_gap, resumed, calibrated, stopped, finished, ...)."""

    def on_fault(self) -> None:
        """Something went wrong (or the acquisition ended): publish the diagnostics now."""


@dataclass
class _Collector:
    samples: int  # published-rate samples wanted
    counts: list
    raw: list
    alpha: list
    done: threading.Event
    failed: str | None = None

    @property
    def have(self) -> int:
        return sum(len(c) for c in self.counts)


@dataclass
class _Chunk:
    """One read's samples on their way from the reader to the publisher."""

    samples: Samples
    base: float  # s, the task's sample-0 stamp
    mask: np.ndarray  # samples to publish
    gap_reason: str | None  # why samples before this chunk are missing (None: none are)
    read_at: float  # time.monotonic() when its task_read returned


@dataclass
class PublishStats:
    """The publisher's timing: latency from the read's return to the chunk's last publish, and time in publish."""

    latencies: deque[float] = field(default_factory=lambda: deque(maxlen=6000))  # s, the last chunks
    publish_time: float = 0.0  # s spent inside listener.on_samples
    chunks: int = 0
    dropped_chunks: int = 0  # chunks the full queue refused
    max_queued: int = 0  # the deepest the queue has been, chunks


class _CheckedBoard:
    """A board handle whose calls raise the layer's ``HILError`` or :class:`~walker_daq.rig.hil_api.HilCallFailed`,
    nothing else, so that every failure of a HIL call takes one of the two paths of the fault policy."""

    def __init__(self, board: Any, hil_error: type[Exception]):
        self._board = board
        self._hil_error = hil_error

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._board, name)
        if not callable(attr):
            return attr
        hil_error = self._hil_error

        def call(*args: Any) -> Any:
            try:
                return attr(*args)
            except hil_error:
                raise
            except Exception as exc:  # noqa: BLE001 - mapped to one type the engine handles
                raise q.HilCallFailed(name, exc) from exc

        return call


class DaqEngine:
    def __init__(
        self,
        api: q.HilApi,
        config: DaqConfig,
        calibration: Calibration,
        listener: Listener,
        *,
        policy: str = "recover",
        duration: float = 0.0,
        now: Callable[[], float] = time.time,
        log: Callable[[str, str], None] | None = None,
        source: str = "hardware",
        sleep: Callable[[float], None] | None = None,
    ):
        if policy not in POLICIES:
            raise ValueError(f"fault_policy must be one of {', '.join(POLICIES)}, got {policy!r}")
        self.api = api
        self.config = config
        self.calibration = calibration
        self.listener = listener
        self.policy = policy
        self.duration = float(duration)
        self.now = now
        self.source = source
        self._log = log or (lambda level, msg: None)
        self.stop_event = threading.Event()
        self._sleep = sleep or self.stop_event.wait  # back-off waits (a virtual clock's advance in tests)
        self.lock = threading.RLock()
        self.converter = Converter(config, calibration)
        self.health = Health(config)
        self.board: Any = None
        self.task: Any = None
        self.state = "starting"
        self.message = "starting"
        self.exit_code = 0
        self.opens = 0
        self.tasks = 0
        self.open_failures = 0
        self.overflows = 0
        self.board_losses = 0
        self.gaps = 0
        self.samples_lost = 0
        self.published = 0
        self.last_fault = ""
        self.last_fault_time = -math.inf
        self.first_stamp: float | None = None
        self.last_stamp: float | None = None
        self.first_task_wall: float | None = None
        self._gap_reason: str | None = None
        self._base = 0.0
        self._base_before = 0.0  # s, the clock just before task_start: sample 0 is not earlier
        self._base_fixed = True  # the task's stamps are fixed (no task yet: nothing to fix)
        self._base_tight = False  # a read that waited for its samples has bounded the base
        self._pending: list[_Chunk] = []  # the task's chunks waiting for the base to be fixed
        self._start_event: tuple[str, str] | None = None  # the task's started/resumed event, until then
        self._zero_reads = 0  # consecutive tasks that ended without a sample
        self._read_since: float | None = None  # time.monotonic() at the start of the read in progress
        self._end: tuple[str, str] | None = None  # (event, detail) announced once the publisher drained
        self._collectors: list[_Collector] = []
        c = config.board
        # chunks and the tasks' started/resumed events, in order; the bound is on chunks (an event never waits)
        self._queue: queue.Queue[_Chunk | tuple[str, str, float]] = queue.Queue()
        self._queue_chunks = max(2, math.ceil(c.publish_queue * c.sample_rate / c.read_chunk))
        self._reader_done = threading.Event()
        self.stats = PublishStats()
        self.reader_lag = 0.0  # s the reader is behind the board at its last read
        self._a_ch = np.array(config.accelerometer.channels, dtype=np.uint32)
        self._e_ch = np.array(config.encoders.channels, dtype=np.uint32)
        self._d_ch = np.array([config.inclinometer.channel], dtype=np.uint32)
        self._abuf = np.zeros(c.read_chunk * 3, dtype=np.float64)
        self._ebuf = np.zeros(c.read_chunk * 2, dtype=np.int32)
        self._dbuf = np.zeros(c.read_chunk, dtype=np.int8)

    # --- logging / faults -----------------------------------------------------------------------
    def log(self, level: str, message: str) -> None:
        self._log(level, message)

    def _fault(self, kind: str, message: str) -> None:
        with self.lock:
            self.last_fault = f"{kind}: {message}"
            self.last_fault_time = time.monotonic()
        self.log("error", message)
        self.listener.on_event("fault", f"{kind}: {message}", self.now())
        self.listener.on_fault()

    def _stop(self, message: str, code: int = EXIT_FAULT) -> None:
        """Stop with ``code``; the ``stopped`` event (with the account) follows once the publisher drained."""
        with self.lock:
            if self.state == "stopped":
                return
            self.state, self.message, self.exit_code = "stopped", message, code
        self._end = ("stopped", message)
        self.stop_event.set()

    def _set_state(self, state: str, message: str) -> None:
        with self.lock:
            self.state, self.message = state, message

    # --- board --------------------------------------------------------------------------------
    def _configure(self, board: Any) -> None:
        cfg = self.config
        try:
            board.set_encoder_quadrature_mode(
                self._e_ch, 2, np.array([self.api.quadrature(cfg.encoders.quadrature)] * 2, dtype=np.int32)
            )
        except q_errors(self.api) as exc:
            self._refuse_if_config(exc, "encoders.quadrature")
            raise
        lo, hi = cfg.accelerometer.input_range
        try:
            board.set_analog_input_ranges(self._a_ch, 3, np.full(3, lo), np.full(3, hi))
        except q_errors(self.api) as exc:
            self._refuse_if_config(exc, "accelerometer.input_range_v")
            raise
        try:
            board.set_digital_directions(self._d_ch, 1, None, 0)
        except q_errors(self.api) as exc:
            self._refuse_if_config(exc, "inclinometer.digital_channel")
            raise

    def _refuse_if_config(self, exc: BaseException, default_key: str) -> None:
        """A channel or value the board refuses, or a "not supported" error: :class:`ConfigurationRefused` with
        the configuration key at once (retrying cannot help)."""
        number = q.error_number(exc)
        if number in q.CHANNEL_ERRORS or number in self.api.not_supported:
            what = "not supported by the board" if number in self.api.not_supported else "refused by the board"
            raise ConfigurationRefused(
                q.CHANNEL_ERRORS.get(number, default_key),
                f"{what} ({self.config.board.type} {self.config.board.identifier}): {q.error_text(exc)}",
            ) from exc

    def _open(self) -> None:
        cfg = self.config
        try:
            board = _CheckedBoard(self.api.HIL(cfg.board.type, cfg.board.identifier), self.api.HILError)
        except self.api.HILError:
            raise
        except Exception as exc:  # noqa: BLE001 - outside the HIL error contract
            raise q.HilCallFailed("HIL(card_type, card_identifier)", exc) from exc
        try:
            self._configure(board)
            first = self.opens == 0
            if first and cfg.encoders.zero_at_start:
                board.set_encoder_counts(self._e_ch, 2, np.zeros(2, dtype=np.int32))
                zero = EncoderZero((0, 0), (0, 0), 0)
                self.calibration.encoder_zero_counts = zero.zero_counts
                rec = encoder_record(zero, cfg.encoders.counts_per_rev, f"{cfg.board.type} {cfg.board.identifier}")
                rec["method"] = "counters set to 0 at the first board open (encoders.zero_at_start: feet locked)"
                self.calibration.encoder_record = rec
            elif not first and self.calibration.encoders_referenced:
                self.calibration.encoder_zero_counts = None
                self.log(
                    "error",
                    "the re-opened board's encoder counters no longer hold the zero: lock the feet "
                    "together and call walker/calibrate_encoders (nothing is published until then)",
                )
        except BaseException:
            try:
                board.close()
            except Exception:  # noqa: BLE001 - best effort
                pass
            raise
        self.board = board
        self.opens += 1

    def _open_with_backoff(self) -> bool:
        r = self.config.reconnect
        delay = r.initial_backoff
        attempts = 0
        reopening = self.opens > 0
        while not self.stop_event.is_set():
            try:
                self._open()
                if attempts or reopening:
                    self.log(
                        "info",
                        f"board {self.config.board.type} {self.config.board.identifier} opened "
                        f"after {attempts + 1} attempt(s)",
                    )
                    self.listener.on_event("recovered", f"board opened after {attempts + 1} attempt(s)", self.now())
                return True
            except (ConfigurationRefused, q.HilCallFailed):
                raise
            except q_errors(self.api) as exc:
                number = q.error_number(exc)
                if number == q.QERR_UNRECOGNIZED_BOARD_TYPE:
                    raise ConfigurationRefused(
                        "board.type", f"{self.config.board.type!r}: {q.error_text(exc)}"
                    ) from exc
                attempts += 1
                self.open_failures += 1
                self._set_state(
                    "reopening" if reopening else "opening",
                    f"cannot open board {self.config.board.type} {self.config.board.identifier}: {q.error_text(exc)}",
                )
                self._fault(
                    "board_not_found",
                    f"cannot open board {self.config.board.type} "
                    f"{self.config.board.identifier}: {q.error_text(exc)} (attempt "
                    f"{attempts}{'/' + str(r.max_attempts) if r.max_attempts else ''})",
                )
                if r.max_attempts and attempts >= r.max_attempts:
                    self._stop(
                        f"board {self.config.board.type} {self.config.board.identifier} not found after "
                        f"{attempts} attempts"
                    )
                    return False
                self._sleep(delay)
                delay = min(2.0 * delay, r.max_backoff)
        return False

    def _close(self) -> None:
        board, task = self.board, self.task
        self.board, self.task = None, None
        if board is None:
            return
        if task is not None:
            for call in (board.task_stop, board.task_delete):
                try:
                    call(task)
                except Exception:  # noqa: BLE001 - the board may be gone
                    pass
        try:
            board.close()
        except Exception:  # noqa: BLE001
            pass

    def _start_task(self) -> None:
        cfg = self.config
        b = cfg.board
        board = self.board
        if not self._base_fixed:
            self._fix_base()  # the previous task's start and chunks, on its own base
        try:
            task = board.task_create_reader(b.samples_in_buffer, self._a_ch, 3, self._e_ch, 2, self._d_ch, 1, None, 0)
        except q_errors(self.api) as exc:
            self._refuse_if_config(exc, "board")
            raise
        # Sample 0 is taken inside task_start. The clock before the call is a bound it cannot precede; the clock
        # after it, and every read's return, are bounds it cannot follow (_tighten_base): the base starts at the
        # latter and is tightened by the reads until the first sample is published.
        before = self.now()
        try:
            board.task_start(task, self.api.clock(b.hardware_clock), b.sample_rate, q.TASK_RUN_UNTIL_STOPPED)
        except BaseException as exc:
            try:
                board.task_delete(task)
            except Exception:  # noqa: BLE001 - the board may be gone
                pass
            if isinstance(exc, self.api.HILError):
                self._refuse_if_config(exc, "board.sample_rate_hz")
            raise
        after = self.now()
        self._base_before, self._base = before, max(before, after)
        self._base_fixed = self._base_tight = False
        self.task = task
        self.tasks += 1
        if self.first_task_wall is None:
            self.first_task_wall = time.monotonic()
        self.converter.reset()
        self.health.reset_task()
        name = "started" if self.tasks == 1 else "resumed"
        # (first_sample_event: the stream starts later than this stamp, at the "first_sample" event: a subscriber
        # judges a missing start from that one)
        detail = event_detail(
            f"source {self.source}, board {b.type} {b.identifier}, {b.sample_rate:g} Hz sampled, "
            f"{b.publish_rate:g} Hz published, task {self.tasks}; publishing from the first complete "
            f"{cfg.inclinometer.decode_window:g} s PWM decode window",
            sample_rate_hz=b.publish_rate,
            first_sample_event=True,
        )
        self._start_event = (name, detail)  # announced with the base, once it is fixed (_fix_base)
        referenced = self.calibration.encoders_referenced
        self._set_state(
            "running" if referenced else "waiting_for_zero",
            "acquiring" if referenced else "acquiring; encoders not referenced",
        )

    # --- the loop -----------------------------------------------------------------------------
    def run(self) -> None:
        """The reader: open, configure, read until stopped; the publisher thread drains what it read."""
        publisher = threading.Thread(target=self._drain, name="walker_daq_publisher", daemon=True)
        publisher.start()
        try:
            self._loop()
        except ConfigurationRefused as exc:
            self._stop(f"refused at start: {exc}", code=EXIT_REFUSED)
            raise
        except q.HilCallFailed as exc:
            self._stop(
                f"HIL call failed outside the HIL error contract ({exc}): the installed Quanser layer and "
                "this DAQ disagree on the API",
                code=EXIT_HIL_CALL,
            )
        except Exception as exc:  # noqa: BLE001 - a bug must not leave a silent zombie node
            self._stop(f"internal error: {exc!r}", code=EXIT_FAULT)
            raise
        finally:
            self._close()
            if not self._base_fixed:
                self._fix_base()
            self._reader_done.set()
            publisher.join()
            self._announce_end()
            for c in list(self._collectors):
                c.failed = c.failed or "acquisition stopped"
                c.done.set()

    def _announce_end(self) -> None:
        """The ``finished`` or ``stopped`` event with the account, after the publisher drained the queue."""
        if self._end is None:
            return
        name, message = self._end
        detail = f"{message}; {self.accounting()}"
        self.log("info" if name == "finished" else "error", f"{name}: {detail}")
        self.listener.on_event(name, detail, self.now())
        self.listener.on_fault()  # (publish the final diagnostics now)

    def _loop(self) -> None:
        while not self.stop_event.is_set():
            if self.board is None and not self._open_with_backoff():
                return
            if self.task is None:
                try:
                    self._start_task()
                except (ConfigurationRefused, q.HilCallFailed):
                    raise
                except q_errors(self.api) as exc:
                    if not self._board_lost(exc):
                        return
                    continue
            try:
                self._read_chunk()
            except _ShortRead as exc:
                if not self._board_lost(exc):
                    return
                continue
            except q_errors(self.api) as exc:
                if q.is_overflow(exc):
                    self._overflowed(exc)
                elif not self._board_lost(exc):
                    return
                continue
            if (
                self.duration > 0
                and self.first_task_wall is not None
                and time.monotonic() - self.first_task_wall >= self.duration
            ):
                self._finish()
                return

    def _read_chunk(self) -> None:
        b = self.config.board
        n, d = b.read_chunk, b.decimation
        self._read_since = time.monotonic()
        called = self.now()
        try:
            got = int(self.board.task_read(self.task, n, self._abuf, self._ebuf, self._dbuf, None))
        finally:
            self._read_since = None
        returned = self.now()
        whole = (max(0, min(got, n)) // d) * d  # a short read's samples up to its last whole block
        if whole:
            # a read that waited returned as its last sample arrived: a tight bound on sample 0's time
            waited = returned - called > 0.25 * n / b.sample_rate
            self._tighten_base(returned, self.converter.index + got - 1, waited)
            # how far the reader is behind the board: the time since the last sample it read was taken
            self.reader_lag = max(0.0, returned - self._base - (self.converter.index + got - 1) / b.sample_rate)
            held = (self.converter.index + whole) / b.sample_rate
            if not self._base_fixed and (self._base_tight or held >= BASE_HOLD_S):
                self._fix_base()
            self._take(
                self._abuf[: 3 * whole].reshape(whole, 3), self._ebuf[: 2 * whole].reshape(whole, 2), self._dbuf[:whole]
            )
        if got < n:
            self._short_read(got, n)

    def _tighten_base(self, returned: float, last_index: int, waited: bool) -> None:
        """A read that returned at ``returned`` holds sample ``last_index``: sample 0 was taken no later than
        ``returned - last_index / sample_rate``."""
        if not self._base_fixed:
            bound = returned - last_index / self.config.board.sample_rate
            self._base = max(self._base_before, min(self._base, bound))
            self._base_tight = self._base_tight or waited

    def _take(self, volts: np.ndarray, counts: np.ndarray, levels: np.ndarray) -> None:
        """Convert one read and queue it for the publisher (never waiting for it). A task's chunks wait here
        until a read that waited for its samples fixed the base (at most :data:`BASE_HOLD_S` of them)."""
        samples = self.converter.convert(volts, counts, levels)
        # published: referenced encoders, from the first complete PWM decode window of the task on
        mask = samples.ready & samples.referenced
        self.health.update(samples, volts, self.converter.decoder)
        self._feed_collectors(samples)
        if not mask.any():
            return
        if self.state == "waiting_for_zero":
            self._set_state("running", "acquiring")
        chunk = _Chunk(samples, self._base, mask, None, time.monotonic())
        if self._base_fixed:
            self._enqueue(chunk)
        else:
            self._pending.append(chunk)

    def _fix_base(self) -> None:
        """The task's stamps are final: announce its start (stamped with sample 0) and release what it held."""
        self._base_fixed = True
        if self._start_event is not None:
            name, detail = self._start_event
            self._start_event = None
            self._queue.put_nowait((name, detail, self._base))  # after the previous task's last samples
        self._flush_pending()

    def _flush_pending(self) -> None:
        for chunk in self._pending:
            chunk.base = self._base
            self._enqueue(chunk)
        self._pending.clear()

    def _enqueue(self, chunk: _Chunk) -> None:
        if self._queue.qsize() >= self._queue_chunks:
            self.stats.dropped_chunks += 1
            self._gap_reason = self._gap_reason or (
                f"publish queue full (the publisher fell {self.config.board.publish_queue:g} s behind the board)"
            )
            return
        chunk.gap_reason = self._gap_reason
        self._queue.put_nowait(chunk)
        self.stats.max_queued = max(self.stats.max_queued, self._queue.qsize())
        self._gap_reason = None

    def _short_read(self, got: int, wanted: int) -> None:
        """``task_read`` returned fewer samples than asked: the task stopped or ran out. A board still valid gets
        a new task (a gap); a board gone (or a task that keeps ending empty) is a lost board."""
        self._zero_reads = self._zero_reads + 1 if got <= 0 else 0
        try:
            valid = bool(self.board.is_valid())
        except q_errors(self.api):
            valid = False
        reason = f"task_read returned {got} of {wanted} samples"
        if not valid or self._zero_reads >= 2:
            raise _ShortRead(
                reason + (": the board is no longer valid" if not valid else ": the restarted task ended at once")
            )
        for call in (self.board.task_stop, self.board.task_delete):
            try:
                call(self.task)
            except q_errors(self.api):
                pass
        self.task = None
        self._gap_reason = self._gap_reason or f"reader task ended ({reason})"
        self._fail_collectors("reader task ended")
        self._fault("task_ended", f"the reader task ended ({reason}): restarting it")

    def _drain(self) -> None:
        """The publisher: hand every queued chunk to the listener, with the gap accounting, until the reader is
        done and the queue empty."""
        while True:
            try:
                chunk = self._queue.get(timeout=0.05)
            except queue.Empty:
                if self._reader_done.is_set() and self._queue.empty():
                    return
                continue
            try:
                if isinstance(chunk, tuple):
                    self.listener.on_event(*chunk)
                    continue
                self._publish(chunk)
                if self.reader_lag > READER_LAG_YIELD_S:
                    time.sleep(PUBLISHER_YIELD_S)  # the board's buffer is the hard limit: let the reader run
            except Exception as exc:  # noqa: BLE001 - a publisher that dies would lose every later sample
                self.log("error", f"publishing failed: {exc!r}")
                self._stop(f"internal error while publishing: {exc!r}", code=EXIT_FAULT)

    def _publish(self, chunk: _Chunk) -> None:
        samples, mask = chunk.samples, chunk.mask
        k = int(mask.sum())
        stamps = chunk.base + samples.offsets[mask]
        if chunk.gap_reason is not None and self.last_stamp is not None:
            period = 1.0 / self.config.board.publish_rate
            # Lost = this sample's place on the publish grid since the first published sample, minus the samples
            # accounted for so far: rounding the whole span once (not each gap) keeps published + lost equal to
            # the samples a 1 kHz stream has between the first and the last stamp, exactly, however many gaps
            # (a restarted task's samples lie at an arbitrary fraction of a period from the old grid; half a period
            # off counts as the later slot, with a tolerance for the stamps' rounding: slot_index()).
            index = slot_index(stamps[0] - self.first_stamp, period)
            lost = max(0, index - self.published - self.samples_lost)
            self.samples_lost += lost
            self.gaps += 1
            detail = (
                f"no samples from {self.last_stamp + period:.6f} s to {stamps[0] - period:.6f} s "
                f"({lost} samples lost): {chunk.gap_reason}"
            )
            self.log("warn", f"data gap: {detail}")
            self.listener.on_event("data_gap", detail, float(stamps[0]))
        if self.first_stamp is None:
            self.listener.on_event("first_sample", f"first sample published: {stamps[0]:.6f} s", float(stamps[0]))
        started = time.monotonic()
        self.listener.on_samples(samples, chunk.base, mask)
        done = time.monotonic()
        self.stats.publish_time += done - started
        self.stats.latencies.append(done - chunk.read_at)
        self.stats.chunks += 1
        self.health.publish_rate.add(k)
        self.published += k
        if self.first_stamp is None:
            self.first_stamp = float(stamps[0])
        self.last_stamp = float(stamps[-1])

    def _overflowed(self, exc: BaseException) -> None:
        count = -1
        try:
            count = int(self.board.task_get_buffer_overflows(self.task))
        except Exception:  # noqa: BLE001
            pass
        self.overflows += max(1, count)
        for call in (self.board.task_stop, self.board.task_delete):
            try:
                call(self.task)
            except Exception:  # noqa: BLE001
                pass
        self.task = None
        self._gap_reason = self._gap_reason or "task buffer overflow"
        self._fail_collectors("task buffer overflow")
        self._fault(
            "overflow",
            f"reader task buffer overflow ({q.error_text(exc)}; task_get_buffer_overflows = "
            f"{count}): restarting the task",
        )

    def _board_lost(self, exc: BaseException) -> bool:
        """Handle a lost board; True to go on (re-open), False when the engine stopped."""
        self.board_losses += 1
        self._close()
        self._gap_reason = self._gap_reason or "board lost"
        self._fail_collectors("board lost")
        self._fault(
            "board_lost", f"board {self.config.board.type} {self.config.board.identifier} lost: {q.error_text(exc)}"
        )
        if self.policy == "stop":
            self._stop(f"board lost ({q.error_text(exc)}); fault_policy is 'stop'")
            return False
        self._set_state("reopening", f"board lost ({q.error_text(exc)}): re-opening with back-off")
        return True

    def accounting(self) -> str:
        """What was published and lost: published + lost samples cover first..last at the publish rate."""
        if self.first_stamp is None:
            return "nothing published"
        return (
            f"{self.published} samples published from {self.first_stamp:.6f} s to {self.last_stamp:.6f} s, "
            f"{self.samples_lost} lost in {self.gaps} reported gaps"
        )

    def _finish(self) -> None:
        """The duration is over: the ``finished`` event (with the account) follows once the publisher drained."""
        self._close()
        elapsed = time.monotonic() - self.first_task_wall if self.first_task_wall is not None else 0.0
        detail = f"{elapsed:.1f} s acquired (duration {self.duration:g} s)"
        self._set_state("finished", "finished: " + detail)
        self._end = ("finished", detail)

    def stop(self) -> None:
        self.stop_event.set()

    @property
    def heel_strikes(self) -> int:
        return self.health.heel_strikes

    # --- calibration ---------------------------------------------------------------------------
    def _feed_collectors(self, samples: Samples) -> None:
        if not self._collectors:
            return
        alpha = samples.angles[:, 0] - samples.angles[:, 1]
        for c in list(self._collectors):
            c.counts.append(samples.counts)
            sel = samples.ready
            c.raw.append(samples.incl_raw[sel])
            c.alpha.append(alpha[sel])
            if c.have >= c.samples:
                c.done.set()

    def _fail_collectors(self, reason: str) -> None:
        for c in list(self._collectors):
            c.failed = f"acquisition interrupted ({reason})"
            c.done.set()

    def _collect(self, duration: float) -> _Collector:
        if self.state in ("stopped", "finished") or self.stop_event.is_set():
            raise CalibrationError(f"acquisition is {self.state}: nothing to calibrate from")
        c = _Collector(int(math.ceil(duration * self.config.board.publish_rate)), [], [], [], threading.Event())
        self._collectors.append(c)
        try:
            if not c.done.wait(duration + 10.0):
                raise CalibrationError(f"no data within {duration + 10.0:g} s (acquisition {self.state})")
        finally:
            self._collectors.remove(c)
        if c.failed:
            raise CalibrationError(c.failed)
        return c

    def calibrate_encoders(self) -> EncoderZero:
        """Thesis 3.5, step 1: the feet are locked together; zero both encoders (blocks
        ``calibration.encoder_zero_duration_s``)."""
        cal = self.config.calibration
        c = self._collect(cal.encoder_zero_duration)
        zero = encoder_zero(np.vstack(c.counts), cal.encoder_zero_max_spread)
        b = self.config.board
        with self.lock:
            self.calibration.encoder_zero_counts = zero.zero_counts
            self.calibration.encoder_record = encoder_record(
                zero, self.config.encoders.counts_per_rev, f"{b.type} {b.identifier}"
            )
        self.log("info", f"encoders zeroed at counts {list(zero.zero_counts)} (spread {list(zero.spread_counts)})")
        return zero

    def calibrate_inclinometer(self) -> InclinometerZero:
        """Thesis 3.5, step 4: the walker stands on the ramp (delta = 0) for ``calibration.stand_duration_s``;
        the inclinometer is zeroed so that it reads alpha/2."""
        if not self.calibration.encoders_referenced:
            raise CalibrationError("the encoders are not referenced: zero them first (walker/calibrate_encoders)")
        cal = self.config.calibration
        c = self._collect(cal.stand_duration)
        zero = inclinometer_zero(np.concatenate(c.raw), np.concatenate(c.alpha), cal.stand_max_alpha_spread)
        with self.lock:
            self.calibration.inclinometer_offset = zero.offset
            self.calibration.inclinometer_record = inclinometer_record(zero, cal.stand_duration)
        d = math.degrees
        self.log(
            "info",
            f"inclinometer zeroed: offset {d(zero.offset):.4f} deg (raw mean {d(zero.mean_raw):.4f} deg, "
            f"std {d(zero.std_raw):.4f} deg; alpha/2 = {d(zero.expected):.4f} deg)",
        )
        return zero

    # --- diagnostics ---------------------------------------------------------------------------
    def board_item(self) -> DiagItem:
        b = self.config.board
        with self.lock:
            state, message = self.state, self.message
            age = time.monotonic() - self.last_fault_time
        hold = self.config.diagnostics.fault_hold
        board_rate = self.health.board_rate.rate()
        publish_rate = self.health.publish_rate.rate()
        values = [
            ("source", self.source),
            ("board", f"{b.type} {b.identifier}"),
            ("state", state),
            ("sample_rate_hz", f"{b.sample_rate:g}"),
            ("board_samples_per_s", f"{board_rate:.1f}"),
            ("publish_rate_hz", f"{b.publish_rate:g}"),
            ("published_per_s", f"{publish_rate:.1f}"),
            ("samples_published", str(self.published)),
            ("buffer_overflows", str(self.overflows)),
            ("board_losses", str(self.board_losses)),
            ("open_failures", str(self.open_failures)),
            ("gaps", str(self.gaps)),
            ("samples_lost", str(self.samples_lost)),
            ("tasks_started", str(self.tasks)),
            ("fault_policy", self.policy),
            ("last_fault", self.last_fault or "none"),
            ("last_fault_age_s", f"{age:.1f}" if math.isfinite(age) else "none"),
        ]
        read_since = self._read_since
        blocked = time.monotonic() - read_since if read_since is not None else 0.0
        read_period = b.read_chunk / b.sample_rate
        values += [
            ("read_blocked_s", f"{blocked:.3f}"),
            ("publish_queue_chunks", str(self._queue.qsize())),
            ("publish_queue_max_chunks", str(self.stats.max_queued)),
            ("publish_queue_drops", str(self.stats.dropped_chunks)),
        ]
        latencies = np.array(self.stats.latencies) if self.stats.latencies else np.zeros(1)
        values += [
            ("publish_latency_p50_ms", f"{1e3 * np.percentile(latencies, 50):.2f}"),
            ("publish_latency_p99_ms", f"{1e3 * np.percentile(latencies, 99):.2f}"),
            ("publisher_busy_s", f"{self.stats.publish_time:.3f}"),
            ("reader_lag_s", f"{self.reader_lag:.3f}"),
        ]
        acquiring = state in ("running", "waiting_for_zero") and self.first_task_wall is not None
        warmed_up = acquiring and self.first_task_wall is not None and time.monotonic() - self.first_task_wall > 3.0
        if state in ("stopped", "opening", "reopening", "waiting_for_zero"):
            level = ERROR
        elif acquiring and blocked > b.read_timeout:
            level = ERROR
            message = (
                f"board not responding: task_read has not returned for {blocked:.1f} s (read period "
                f"{read_period * 1e3:g} ms, timeout {b.read_timeout:g} s)"
            )
        elif age < hold:
            level = ERROR
            message = f"{message} (fault {age:.1f} s ago: {self.last_fault})"
        elif acquiring and blocked > 2 * read_period:
            level = WARN
            message = f"task_read has not returned for {blocked * 1e3:.0f} ms (read period {read_period * 1e3:g} ms)"
        elif warmed_up and publish_rate < 0.95 * b.publish_rate:
            level = ERROR if publish_rate == 0 else WARN
            message = f"publishing {publish_rate:.1f} samples/s of {b.publish_rate:g}"
        else:
            level = OK
        return DiagItem("walker_daq: board", level, message, values)

    def items(self) -> list[DiagItem]:
        with self.lock:
            referenced = self.calibration.encoders_referenced
            zero = self.calibration.encoder_zero_counts
        items = [self.board_item()]
        if self.opens:
            items.extend(self.health.items(referenced, zero))
        return items


def q_errors(api: q.HilApi) -> tuple[type[Exception], ...]:
    """The exception classes that mean a HIL error for ``api``."""
    return (api.HILError,)
