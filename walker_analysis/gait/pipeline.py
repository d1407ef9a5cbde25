"""The gait pipeline (thesis 3.4): sensor samples -> validated samples -> heel strikes -> steps. ROS-free.

One object holds everything between the sensor topics and the published steps, so that the live node
(:mod:`walker_analysis.nodes.analysis_node`, one message at a time) and the offline tools
(:func:`walker_analysis.gait.gait_estimation.analyze_arrays`, whole recorded arrays) compute the same steps
from the same samples:

* input validation (:class:`SampleValidator`): each sample is accepted or rejected, and every rejection is
  counted per stream and reason (``rejected["accelerometer: non-finite"]``);
* the heel-strike detector (:class:`~walker_analysis.gait.heel_strike.HeelStrikeDetector`) on |a|;
* the alpha buffer: the inner-leg angle alpha = leg 1 - leg 2 from the encoders, read at each strike's
  touchdown time by linear interpolation between the two encoder samples around it;
* the step estimator (:class:`~walker_analysis.gait.gait_estimation.StepEstimator`, (3.1)-(3.4));
* the rules that break the step chain (no step spans them):
  - gap: a pause in the accelerometer stamps longer than the detector's ``max_gap``;
  - fall: no heel strike for ``fall_timeout`` s of sample time while data arrives (the detector also forgets
    its step timing then);
  - time jump: a stamp more than ``time_jump`` s before the previous one (a bag looped, the trial restarted)
    restarts the whole analysis;
  - no alpha: no encoder samples around a strike (within ``max_gap`` of each other);
  - time base: a sample of either stream rejected as ``rate implausible`` (closer than ``min_sample_interval``
    to the one before: a burst, samples stamped at reading instead of sampling time) -- the stamps around it
    cannot be trusted, so no step spans its stamp.

A step the walker's geometry makes impossible (:class:`~walker_analysis.gait.gait_estimation.StepBounds`:
inner-leg angle, step length, Froude-limit hip velocity) is rejected and counted as ``steps: <reason>``,
never published. The counters are the same live and offline (:attr:`GaitPipeline.rejected`,
:attr:`OfflineAnalysis.rejected`).

Order independence. A strike is confirmed ``confirm_window`` after its peak, so its touchdown time is normally
already covered by the encoder samples; when it is not yet (the encoder message of that instant has not
arrived), the strike waits in an ordered queue together with the chain breaks that follow it, and is resolved
when an encoder sample at or after it arrives, or as "no alpha" once the accelerometer is ``encoder_wait`` past
it. So the steps depend on the samples, not on how the two streams interleave or are chunked: up to
``encoder_wait`` (10 s, the live node's DDS queue) of encoders behind the accelerometer -- a node catching up
on a backlog takes the two topics' queues in no fixed order -- and up to the alpha buffer's capacity of
encoder samples ahead of it.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from walker_sim.gait import StepRecord

from .gait_estimation import StepEstimator, WalkerGeometry
from .heel_strike import EV_SAMPLE, EV_SIZE, EV_TIME, DetectorConfig, HeelStrikeDetector

ENCODERS = "encoders"
ACCELEROMETER = "accelerometer"
# rejection reasons (the counter keys are "<stream>: <reason>")
NON_FINITE = "non-finite"
JOINT_COUNT = "joint count"
JOINT_NAMES = "joint names"
STAMP_ORDER = "stamp not increasing"
RATE = "rate implausible"
REASONS = (NON_FINITE, JOINT_COUNT, JOINT_NAMES, STAMP_ORDER, RATE)
# why the step chain broke (the counter keys of GaitPipeline.breaks): no step spans a break
GAP = "gap"  # a pause in the accelerometer stamps (samples lost or the stream paused)
FALL = "fall"  # no heel strike for fall_timeout s of sample time
NO_ALPHA = "no alpha"  # no encoder samples around a strike
TIME_BASE = "time base"  # a rate-implausible stamp between two strikes
RESTART = "restart"  # a stamp jumped back (bag looped, trial restarted)
BREAKS = (GAP, FALL, NO_ALPHA, TIME_BASE, RESTART)


@dataclass(frozen=True)
class PipelineConfig:
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    max_step_period: float = 1.5  # s: a longer interval between strikes is no step
    fall_timeout: float = 2.0  # s of sample time without a heel strike = stopped or fell
    time_jump: float = 1.0  # s: a stamp this far back restarts the analysis
    summary_window: int = 10  # steps in the running summary
    alpha_capacity: int = 16384  # encoder samples kept (16 s at 1 kHz) to read alpha at a strike
    min_sample_interval: float = 4e-5  # s: closer stamps are implausible (the sim publishes at most 20 kHz)
    # s of accelerometer time a strike waits for the encoder sample of its instant: as long as the live node's
    # DDS queue (10 s), since a node working through a backlog may take one topic's queue well before the other's
    encoder_wait: float = 10.0
    joint_names: tuple[str, ...] = ("leg1", "leg2")  # expected encoder joints (leg 1 first)

    def __post_init__(self) -> None:
        for name in ("max_step_period", "fall_timeout", "time_jump", "min_sample_interval", "encoder_wait"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a positive number, got {value!r}")
        if int(self.summary_window) < 1:
            raise ValueError(f"summary_window: must be >= 1, got {self.summary_window}")
        if int(self.alpha_capacity) < 16:
            raise ValueError(f"alpha_capacity: must be >= 16 samples, got {self.alpha_capacity}")


@dataclass(frozen=True)
class GaitStats:
    """Running statistics over the last ``window_steps`` steps (population std)."""

    steps_counted: int
    window_steps: int
    step_period_mean: float  # s
    step_period_std: float
    step_length_mean: float  # m
    step_length_std: float
    hip_velocity_mean: float  # m/s
    hip_velocity_std: float
    cadence: float  # steps/min


def gait_stats(steps: Sequence[StepRecord], steps_counted: int) -> GaitStats:
    periods = np.array([s.step_period for s in steps])
    lengths = np.array([s.step_length for s in steps])
    velocities = np.array([s.hip_velocity for s in steps])
    return GaitStats(
        steps_counted,
        len(steps),
        float(periods.mean()),
        float(periods.std()),
        float(lengths.mean()),
        float(lengths.std()),
        float(velocities.mean()),
        float(velocities.std()),
        float(60.0 / periods.mean()),
    )


class SampleValidator:
    """Accepts or rejects samples per stream, counting rejections per reason.

    A stamp more than ``time_jump`` s before the stream's last accepted one is accepted (a restart, handled by
    the pipeline); any other stamp not after the last one is rejected (``stamp not increasing``), as is one
    closer than ``min_sample_interval`` to it (``rate implausible``).
    """

    def __init__(self, config: PipelineConfig):
        self.config = config
        self.rejected: Counter[str] = Counter()
        self.accepted: Counter[str] = Counter()
        self.last: dict[str, float | None] = {ENCODERS: None, ACCELEROMETER: None}
        self.suspect: list[float] = []  # heap of the stamps rejected as "rate implausible" (time base faults)

    def reject(self, stream: str, reason: str, n: int = 1, t: float | None = None) -> None:
        self.rejected[f"{stream}: {reason}"] += n
        if reason == RATE and t is not None:
            heapq.heappush(self.suspect, t)

    def check_names(self, names: Sequence[str] | None, count: int) -> str | None:
        """Reason to reject an encoder message with ``count`` positions and joint ``names`` (None: not given)."""
        expected = self.config.joint_names
        if count != len(expected):
            return JOINT_COUNT
        if names is not None and len(names) and tuple(names) != expected:
            return JOINT_NAMES
        return None

    def accept(self, stream: str, t: float, values: Sequence[float]) -> bool:
        """One sample (the live path: no arrays); updates the counters and the last stamp."""
        if not (math.isfinite(t) and all(math.isfinite(v) for v in values)):
            self.reject(stream, NON_FINITE)
            return False
        last = self.last[stream]
        if last is not None and t - last < self.config.min_sample_interval and not t < last - self.config.time_jump:
            self.reject(stream, STAMP_ORDER if t <= last else RATE, t=t)
            return False
        self.last[stream] = t
        self.accepted[stream] += 1
        return True

    def mask(self, stream: str, times: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Accepted samples of a block (times (n,), values (n, k)); updates the counters and the last stamp."""
        n = times.shape[0]
        finite = np.isfinite(times) & np.isfinite(values).all(axis=1)
        last = self.last[stream]
        jump, gap = self.config.time_jump, self.config.min_sample_interval
        if n and finite.all():  # the fast path: an ordinary block
            d = np.diff(times)
            first_ok = last is None or times[0] - last >= gap or times[0] < last - jump
            if first_ok and ((d >= gap) | (d < -jump)).all():
                self.last[stream] = float(times[-1])
                self.accepted[stream] += n
                return np.ones(n, dtype=bool)
        keep = np.zeros(n, dtype=bool)
        for i in range(n):
            if not finite[i]:
                self.reject(stream, NON_FINITE)
                continue
            t = float(times[i])
            if last is not None and t - last < gap and not t < last - jump:
                self.reject(stream, STAMP_ORDER if t <= last else RATE, t=t)
                continue
            keep[i] = True
            last = t
        self.last[stream] = last
        self.accepted[stream] += int(keep.sum())
        return keep


class _AlphaBuffer:
    """The last ``capacity`` (t, alpha) encoder samples, contiguous so that lookups can bisect."""

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.t = np.empty(2 * self.capacity)
        self.v = np.empty(2 * self.capacity)
        self.start = self.end = 0

    def clear(self) -> None:
        self.start = self.end = 0

    def __len__(self) -> int:
        return self.end - self.start

    @property
    def last_time(self) -> float | None:
        return float(self.t[self.end - 1]) if self.end > self.start else None

    def append(self, t: float, alpha: float) -> None:
        if self.end == self.t.shape[0]:
            self.extend(np.array([t]), np.array([alpha]))
            return
        self.t[self.end] = t
        self.v[self.end] = alpha
        self.end += 1
        if self.end - self.start > self.capacity:
            self.start += 1

    def extend(self, times: np.ndarray, alpha: np.ndarray) -> None:
        m = times.shape[0]
        if m >= self.capacity:
            times, alpha, m = times[-self.capacity :], alpha[-self.capacity :], self.capacity
        if self.end + m > self.t.shape[0]:  # compact: keep the newest samples at the front
            keep = min(len(self), self.capacity - m)
            self.t[:keep] = self.t[self.end - keep : self.end]
            self.v[:keep] = self.v[self.end - keep : self.end]
            self.start, self.end = 0, keep
        self.t[self.end : self.end + m] = times
        self.v[self.end : self.end + m] = alpha
        self.end += m
        self.start = max(self.start, self.end - self.capacity)

    def at(self, t: float, max_gap: float) -> float | None:
        """alpha at ``t`` between the encoder samples around it (None: outside the buffer or across a gap)."""
        times = self.t[self.start : self.end]
        if times.size == 0 or t < times[0] or t > times[-1]:
            return None
        k = int(np.searchsorted(times, t))
        if times[k] == t:
            return float(self.v[self.start + k])
        t0, t1 = times[k - 1], times[k]
        if t1 - t0 > max_gap:
            return None
        a0, a1 = self.v[self.start + k - 1], self.v[self.start + k]
        return float(a0 + (a1 - a0) * (t - t0) / (t1 - t0))


class GaitPipeline:
    """Validated samples in, steps out (see the module docstring for the rules).

    ``log(level, message)`` (level ``info`` or ``warn``) receives the restarts and falls. With
    ``keep_strikes`` (offline) every confirmed strike's detector event row is kept in :attr:`strikes`, and the
    accepted-sample masks of the array inputs in :attr:`keep`.
    """

    def __init__(
        self,
        geometry: WalkerGeometry,
        config: PipelineConfig | None = None,
        *,
        log: Callable[[str, str], None] | None = None,
        keep_strikes: bool = False,
    ):
        self.config = config or PipelineConfig()
        self.geometry = geometry
        self.log = log or (lambda level, message: None)
        self.keep_strikes = keep_strikes
        self.strikes: list[np.ndarray] = []
        self.validator = SampleValidator(self.config)
        self.detector = HeelStrikeDetector(self.config.detector)
        self.estimator = StepEstimator(geometry, self.config.max_step_period, rejected=self.validator.rejected)
        self.keep: dict[str, list[np.ndarray]] | None = {ENCODERS: [], ACCELEROMETER: []} if keep_strikes else None
        self.alpha = _AlphaBuffer(self.config.alpha_capacity)
        self.recent: deque[StepRecord] = deque(maxlen=int(self.config.summary_window))
        self._queue: deque[tuple[float, np.ndarray | None]] = deque()  # (strike t0, event row) / (nan, None) = break
        self.last_accel_time: float | None = None
        self.last_strike_time: float | None = None
        self.fell = False
        self.breaks: Counter[str] = Counter()  # chain breaks per reason (BREAKS), counted when the rule fires
        self._encoder_restarts = self._accel_restarts = 0  # jumps back seen in each stream

    # --- configuration ------------------------------------------------------------------------------------------
    def reconfigure(self, config: PipelineConfig | None = None, geometry: WalkerGeometry | None = None) -> None:
        """New settings (parameter changes at run time), effective from the next sample; the state is kept."""
        if geometry is not None:
            self.geometry = geometry
            self.estimator.geometry = geometry
        if config is not None:
            self.config = config
            self.validator.config = config
            self.detector.configure(config.detector)
            self.estimator.max_step_period = config.max_step_period
            if config.summary_window != self.recent.maxlen:
                self.recent = deque(self.recent, maxlen=int(config.summary_window))

    # --- state --------------------------------------------------------------------------------------------------
    @property
    def rejected(self) -> Counter[str]:
        return self.validator.rejected

    @property
    def steps_counted(self) -> int:
        return self.estimator.steps_counted

    @property
    def signal_level(self) -> float:
        """The detector's running level of |a|, m/s^2."""
        return self.detector.level

    def summary(self, upto_index: int | None = None) -> GaitStats | None:
        """Statistics over the last ``summary_window`` steps (up to step ``upto_index``); None before a step."""
        steps = [s for s in self.recent if upto_index is None or s.index <= upto_index]
        return gait_stats(steps, self.steps_counted) if steps else None

    def restart(self, why: str) -> list[StepRecord]:
        """Start again (a new trial's stamps): the strikes still queued are resolved first; their steps."""
        self.log("info", f"restarting the analysis: {why}")
        steps = self._drain(final=True)
        self.breaks[RESTART] += 1
        self.detector.reset()
        self.estimator.break_chain()
        self._queue.clear()
        self.validator.suspect.clear()
        self.last_strike_time = None
        self.fell = False
        return steps

    # --- inputs -------------------------------------------------------------------------------------------------
    def add_encoder_sample(
        self, t: float, positions: Sequence[float], names: Sequence[str] | None = None
    ) -> list[StepRecord]:
        """One encoder message (stamp s, positions rad, joint names); the steps it completes."""
        reason = self.validator.check_names(names, len(positions))
        if reason is not None:
            self.validator.reject(ENCODERS, reason)
            return []
        if not self.validator.accept(ENCODERS, t, positions):
            return []
        steps = []  # the live path, without array temporaries
        last = self.alpha.last_time
        if last is not None and t < last - self.config.time_jump:
            steps = self._encoder_restart()
        self.alpha.append(t, positions[0] - positions[1])
        return steps + self._drain() if self._queue else steps

    def add_encoders(self, times: np.ndarray, positions: np.ndarray) -> list[StepRecord]:
        """Encoder samples: times (n,) s, positions (n, 2) rad (leg 1, leg 2)."""
        times = np.asarray(times, dtype=np.float64)
        positions = np.asarray(positions, dtype=np.float64).reshape(times.shape[0], -1)
        if positions.shape[1] != len(self.config.joint_names):
            self.validator.reject(ENCODERS, JOINT_COUNT, times.shape[0])
            if self.keep is not None:
                self.keep[ENCODERS].append(np.zeros(times.shape[0], dtype=bool))
            return []
        keep = self.validator.mask(ENCODERS, times, positions)
        if self.keep is not None:
            self.keep[ENCODERS].append(keep)
        if not keep.all():
            times, positions = times[keep], positions[keep]
        return self._encoders(times, positions[:, 0] - positions[:, 1])

    def _encoders(self, times: np.ndarray, alpha: np.ndarray) -> list[StepRecord]:
        if times.size == 0:
            return []
        jumps = np.nonzero(np.diff(times) < -self.config.time_jump)[0] + 1
        last = self.alpha.last_time
        if last is not None and times[0] < last - self.config.time_jump:
            jumps = np.concatenate(([0], jumps))
        steps: list[StepRecord] = []
        start = 0
        for j in jumps.tolist() + [times.size]:
            if j > start:
                self.alpha.extend(times[start:j], alpha[start:j])
                steps += self._drain()
            if j < times.size:
                steps += self._encoder_restart()
            start = j
        return steps

    def _encoder_restart(self) -> list[StepRecord]:
        """The encoder stream jumped back: the buffered samples belong to the old trial."""
        steps = self._drain(final=True)
        self._encoder_restarts += 1
        self.alpha.clear()
        return steps

    def add_accel_sample(self, t: float, x: float, y: float, z: float) -> list[StepRecord]:
        """One accelerometer message (stamp s, specific force m/s^2)."""
        if not self.validator.accept(ACCELEROMETER, t, (x, y, z)):
            return []
        return self._accel(np.array([t]), np.array([math.sqrt(x * x + y * y + z * z)]))

    def add_accel(self, times: np.ndarray, xyz: np.ndarray) -> list[StepRecord]:
        """Accelerometer samples: times (n,) s, specific force (n, 3) m/s^2."""
        times = np.asarray(times, dtype=np.float64)
        xyz = np.asarray(xyz, dtype=np.float64).reshape(times.shape[0], -1)
        keep = self.validator.mask(ACCELEROMETER, times, xyz)
        if self.keep is not None:
            self.keep[ACCELEROMETER].append(keep)
        if not keep.all():
            times, xyz = times[keep], xyz[keep]
        return self._accel(times, np.sqrt(np.einsum("ij,ij->i", xyz, xyz)))

    def _accel(self, times: np.ndarray, magnitude: np.ndarray) -> list[StepRecord]:
        if times.size == 0:
            return []
        # split where a rule fires before a sample: a gap (break the chain) or a jump back (restart)
        last = math.nan if self.last_accel_time is None else self.last_accel_time
        if times.size == 1:  # the live path, without array temporaries
            cuts = (
                [0]
                if (times[0] - last > self.config.detector.max_gap or times[0] < last - self.config.time_jump)
                else []
            )
        else:
            prev = np.concatenate(([last], times[:-1]))
            with np.errstate(invalid="ignore"):
                cuts = np.nonzero(
                    (times - prev > self.config.detector.max_gap) | (times < prev - self.config.time_jump)
                )[0].tolist()
        steps: list[StepRecord] = []
        start = 0
        for c in cuts + [times.size]:
            if c > start:
                steps += self._feed(times[start:c], magnitude[start:c])
            if c < times.size:
                if times[c] < (last if c == 0 else times[c - 1]) - self.config.time_jump:
                    steps += self.restart("time jumped back (bag looped or trial restarted)")
                    self._accel_restarts += 1
                    if self._encoder_restarts < self._accel_restarts:
                        self.alpha.clear()  # the encoders still hold the old trial: drop it now
                else:
                    self._queue.append((math.nan, None))  # a pause: no step spans it
                    self.breaks[GAP] += 1
            start = c
        return steps + self._drain()

    # --- internals ----------------------------------------------------------------------------------------------
    def _feed(self, t: np.ndarray, s: np.ndarray) -> list[StepRecord]:
        """Detector on a block without gaps or jumps inside, with the fall rule applied at its exact sample."""
        i, n = 0, t.size
        while i < n:
            snapshot = self.detector.snapshot() if n - i > 1 else None  # never needed for one sample
            base = self.detector.samples_seen - i
            events = self.detector.feed(t[i:], s[i:])
            f = self._first_fall(t, i, events, base)
            if f is not None and f < n - 1 and snapshot is not None:
                self.detector.restore(snapshot)  # re-feed up to the fall, which changes the detector
                events = self.detector.feed(t[i : f + 1], s[i : f + 1])
            for row in events:
                self._strike(row)
            if f is None:
                break
            self._fall(float(t[f]))
            i = f + 1
        self.last_accel_time = float(t[n - 1])
        return self._drain()

    def _first_fall(self, t: np.ndarray, i: int, events: np.ndarray, base: int) -> int | None:
        """Index of the first sample (>= i) at which the fall rule fires, given the strikes ``events``."""
        timeout = self.config.fall_timeout
        last, fell, pos = self.last_strike_time, self.fell, i
        if not events.shape[0]:  # the common case, one sample in the live path
            if last is None or fell:
                return None
            if t.size - i == 1:
                return i if t[i] > last + timeout else None
        for row in events:
            c = int(row[EV_SAMPLE]) - base  # the confirming sample (its events come first)
            if last is not None and not fell:
                j = pos + int(np.searchsorted(t[pos:c], last + timeout, side="right"))
                if j < c:
                    return j
            last, fell, pos = float(row[EV_TIME]), False, c
        if last is not None and not fell:
            j = pos + int(np.searchsorted(t[pos:], last + timeout, side="right"))
            if j < t.size:
                return j
        return None

    def _strike(self, row: np.ndarray) -> None:
        t0 = float(row[EV_TIME])
        self.last_strike_time = t0
        self.fell = False
        if self.keep_strikes:
            self.strikes.append(np.array(row[:EV_SIZE]))
        self._queue.append((t0, row))

    def _fall(self, t: float) -> None:
        assert self.last_strike_time is not None  # _first_fall fires only after a strike
        self.fell = True
        self.log("warn", f"walker stopped or fell: no heel strike for {t - self.last_strike_time:.2f} s")
        self._queue.append((math.nan, None))
        self.breaks[FALL] += 1
        self.detector.restart_timing()

    def _time_base_check(self, t0: float) -> None:
        """Break the chain when a rate-implausible stamp lies between the previous strike and ``t0``."""
        suspect = self.validator.suspect
        previous = self.estimator.previous_strike_time
        spans = False
        while suspect and suspect[0] <= t0:
            stamp = heapq.heappop(suspect)
            spans = spans or (previous is not None and stamp > previous)
        if spans:
            self.breaks[TIME_BASE] += 1
            self.estimator.break_chain()

    def _drain(self, final: bool = False) -> list[StepRecord]:
        """Resolve the queued strikes and breaks in order, as far as the encoder samples allow."""
        steps = []
        max_gap, wait = self.config.detector.max_gap, self.config.encoder_wait
        while self._queue:
            t0, row = self._queue[0]
            if row is None:
                self._queue.popleft()
                self.estimator.break_chain()
                continue
            last_enc = self.alpha.last_time
            waiting = last_enc is None or last_enc < t0
            if waiting and not final and (self.last_accel_time is None or self.last_accel_time <= t0 + wait):
                break  # the encoder sample of that instant may still come
            self._queue.popleft()
            if self.validator.suspect:
                self._time_base_check(t0)
            alpha = None if waiting else self.alpha.at(t0, max_gap)
            if alpha is None:
                self.breaks[NO_ALPHA] += 1
                self.estimator.break_chain()
                continue
            step = self.estimator.on_heel_strike(t0, alpha)
            if step is not None:
                self.recent.append(step)
                steps.append(step)
        return steps


@dataclass
class OfflineAnalysis:
    steps: list[StepRecord]
    strikes: np.ndarray  # detector event rows (see heel_strike.EV_*)
    rejected: Counter[str]  # rejected samples per "<stream>: <reason>", impossible steps per "steps: <reason>"
    encoder_ok: np.ndarray | None = None  # (n,) bool: the encoder samples the pipeline accepted
    accel_ok: np.ndarray | None = None  # (n,) bool: the accelerometer samples it accepted
    breaks: Counter[str] = field(default_factory=Counter)  # chain breaks per reason (BREAKS)


def _segments(times: np.ndarray, time_jump: float) -> np.ndarray:
    """Start indices of the runs between jumps back by more than ``time_jump`` (plus the end)."""
    return np.concatenate(([0], np.nonzero(np.diff(times) < -time_jump)[0] + 1, [times.size]))


def analyze_arrays(
    encoder_times: np.ndarray,
    encoder_positions: np.ndarray,
    accel_times: np.ndarray,
    accel_xyz: np.ndarray,
    geometry: WalkerGeometry,
    config: DetectorConfig | None = None,
    max_step_period: float = 1.5,
    chunk: int = 2000,
    pipeline_config: PipelineConfig | None = None,
) -> OfflineAnalysis:
    """The live node's computation over whole recorded arrays: the same :class:`GaitPipeline`, fed in
    time order (encoder samples up to ``max_gap`` ahead of each accelerometer chunk of ``chunk`` samples), so
    the same validation, gap, fall and time-jump rules give the same steps."""
    if pipeline_config is None:
        pipeline_config = PipelineConfig(detector=config or DetectorConfig(), max_step_period=max_step_period)
    pipeline = GaitPipeline(geometry, pipeline_config, keep_strikes=True)
    et = np.asarray(encoder_times, dtype=np.float64)
    eq = np.asarray(encoder_positions, dtype=np.float64)
    at = np.asarray(accel_times, dtype=np.float64)
    aa = np.asarray(accel_xyz, dtype=np.float64)
    lead = pipeline_config.detector.max_gap
    e_seg = _segments(et, pipeline_config.time_jump)
    a_seg = _segments(at, pipeline_config.time_jump)
    steps: list[StepRecord] = []
    fed = 0  # encoder samples fed so far
    n_seg = a_seg.size - 1
    for k in range(n_seg):
        e_lo, e_hi = (int(e_seg[k]), int(e_seg[k + 1])) if k + 1 < e_seg.size else (et.size, et.size)
        for start in range(int(a_seg[k]), int(a_seg[k + 1]), chunk):
            stop = min(start + chunk, int(a_seg[k + 1]))
            j = e_lo + int(np.searchsorted(et[e_lo:e_hi], at[stop - 1] + lead, side="right"))
            if j > fed:
                steps += pipeline.add_encoders(et[fed:j], eq[fed:j])
                fed = j
            steps += pipeline.add_accel(at[start:stop], aa[start:stop])
        end = et.size if k == n_seg - 1 else e_hi  # the rest of this run's encoder samples
        if end > fed:
            steps += pipeline.add_encoders(et[fed:end], eq[fed:end])
            fed = end
    strikes = np.array(pipeline.strikes) if pipeline.strikes else np.zeros((0, EV_SIZE))
    assert pipeline.keep is not None  # keep_strikes=True
    ok = {k: np.concatenate(v) if v else np.zeros(0, dtype=bool) for k, v in pipeline.keep.items()}
    return OfflineAnalysis(
        steps, strikes, Counter(pipeline.rejected), ok[ENCODERS], ok[ACCELEROMETER], Counter(pipeline.breaks)
    )
