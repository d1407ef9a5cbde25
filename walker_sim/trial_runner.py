"""The simulation loop behind the simulator node, ROS-free: trials integrated in chunks, sensors read, samples
paced to the wall clock (or not), steps and trial events handed to a sink, the finish summary.

:class:`TrialRunner` owns one trial at a time (a :class:`walker_sim.simulation.Simulator` and a
:class:`walker_sim.sensors.SensorModel`). Each :meth:`TrialRunner.run_chunk` integrates ``CHUNK_PERIOD`` s of
simulated time (one chunk of samples at ``sample_rate``), reads the sensors for the chunk, then hands every
sample to the sink at its due wall time (``real_time``: trial start + t_sim / ``rate_factor``), then the steps
completed in the chunk, then ``fell`` or, at ``duration``, ``finished``. The ROS node
(:mod:`walker_sim.nodes.sim_node`) is the sink: it turns samples into messages and stamps (trial origin +
t_sim). Settings that apply at once (``real_time``, ``rate_factor``, ``duration``, the sensor configuration)
are attributes; a reset is requested with :meth:`TrialRunner.request_reset` and takes effect at the next chunk.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .gait import StepRecord
from .params import WalkerParams
from .sensors import SensorConfig, SensorModel
from .simulation import Simulator

CHUNK_PERIOD = 0.01  # s of simulated time integrated per chunk
OK, ERROR = "ok", "error"


@dataclass
class TrialSettings:
    """What a trial is: the walker, the model and the sensors (fixed for the trial)."""

    params: WalkerParams
    model: str
    impact_variant: str
    initial_state: np.ndarray | None
    sample_rate: float  # Hz
    sensors: SensorConfig
    heel_strike_timeout: float = 3.0  # s without a heel strike = the walker stopped (fell)
    initial_support: tuple[int, bool] | None = None  # (stance leg, double support); None: Simulator's default
    initial_state_source: str = ""  # where the initial state comes from (the started event says it)


class TrialSink(Protocol):
    def begin(self, runner: TrialRunner) -> None:
        """The trial's clock starts now (the node takes its stamp origin)."""

    def sample(self, row: np.ndarray, readings: dict[str, np.ndarray], i: int) -> None:
        """Sample ``row`` of the simulator (time first) with sensor readings ``readings[...][i]``."""

    def step(self, step: StepRecord) -> None: ...

    def event(self, name: str, message: str, t_sim: float, **fields: Any) -> None:
        """A trial event (started, reset, fell, finished) at simulated time ``t_sim``."""


def finish_summary(steps: list[StepRecord], t_sim: float, tail: int = 10) -> str:
    """``N steps in T s; last n: period .. s, length .. m, hip velocity .. m/s`` (means over the last steps)."""
    detail = f"{len(steps)} steps in {t_sim:.3f} s"
    if steps:
        last = steps[-min(tail, len(steps)) :]
        detail += (
            f"; last {len(last)}: period {np.mean([s.step_period for s in last]):.4f} s, "
            f"length {np.mean([s.step_length for s in last]):.4f} m, "
            f"hip velocity {np.mean([s.hip_velocity for s in last]):.4f} m/s"
        )
    return detail


class TrialRunner:
    def __init__(
        self,
        settings: TrialSettings,
        sink: TrialSink,
        *,
        real_time: bool = True,
        rate_factor: float = 1.0,
        duration: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ):
        self.sink = sink
        self.real_time = real_time  # pace to the wall clock
        self.rate_factor = rate_factor  # simulated s per wall s
        self.duration = duration  # s of simulated time per trial, 0 = until stopped
        self.clock = clock
        self.sleep = sleep
        self.lock = threading.Lock()  # guards the sensors and the reset request against the node's threads
        self._reset_request: TrialSettings | None = None
        self.published = 0  # samples handed to the sink since the runner was made
        self.setup(settings)

    # --- trials -----------------------------------------------------------------------------
    def setup(self, settings: TrialSettings) -> None:
        """A new trial (the first, or a reset): ``started`` event at t_sim = 0."""
        self.settings = settings
        self.sim = Simulator(
            settings.params,
            settings.model,
            settings.initial_state,
            impact_variant=settings.impact_variant,
            heel_strike_timeout=settings.heel_strike_timeout,
            initial_support=settings.initial_support,
        )
        self.sensors = SensorModel(
            settings.sensors, settings.params.ramp_angle, settings.params.gravity, 1.0 / settings.sample_rate
        )
        self.sample_index = 0
        self.finished = False
        self.status, self.status_level = "walking", OK
        self.begin()
        state = [float(v) for v in self.sim.initial_state]
        support = list(settings.initial_support) if settings.initial_support is not None else None
        source = f" ({settings.initial_state_source})" if settings.initial_state_source else ""
        self.sink.event(
            "started",
            f"model {settings.model}, parameters {settings.params.name}, initial state ["
            + ", ".join(f"{v:.6g}" for v in state)
            + "]"
            + source,
            0.0,
            model=settings.model,
            params=settings.params.name,
            impact_variant=settings.impact_variant,
            initial_state=state,
            initial_support=support,
            initial_state_source=settings.initial_state_source,
            sample_rate_hz=settings.sample_rate,
        )

    def begin(self) -> None:
        """The trial's clock starts now (again after waiting for subscribers)."""
        self.trial_wall = self.clock()
        self.sink.begin(self)

    def request_reset(self, settings: TrialSettings) -> None:
        with self.lock:
            self._reset_request = settings

    def set_sensors(self, config: SensorConfig) -> None:
        with self.lock:
            self.sensors.config = config

    @property
    def ended(self) -> bool:
        return self.sim.fell is not None or self.finished

    # --- the loop ---------------------------------------------------------------------------
    def run(self, stop: threading.Event, idle: float = 0.02) -> None:
        """Chunks until ``stop`` is set; between trials (fell/finished) waits for a reset."""
        while not stop.is_set():
            if not self.run_chunk(stop):
                self.sleep(idle)

    def run_chunk(self, stop: threading.Event | None = None) -> bool:
        """One chunk of the trial (after a pending reset); False when there was nothing to do (trial over)."""
        with self.lock:
            request, self._reset_request = self._reset_request, None
        if request is not None:
            self.setup(request)
            self.sink.event("reset", "trial restarted", 0.0)
        if self.ended:
            return False
        rate = self.settings.sample_rate
        duration = self.duration
        k0 = self.sample_index
        times = np.arange(k0, k0 + max(1, int(round(CHUNK_PERIOD * rate)))) / rate
        if duration > 0:
            times = times[times <= duration + 1e-12]
        if times.size == 0:
            self.finish()
            return True
        advance = self.sim.advance(times[-1], times)
        samples = advance.samples
        self.sample_index = k0 + samples.shape[0]
        with self.lock:
            readings = self.sensors.read(samples) if samples.shape[0] else {}
        for i in range(samples.shape[0]):
            if stop is not None and stop.is_set():
                return True
            self.pace(float(samples[i, 0]))
            self.sink.sample(samples[i], readings, i)
            self.published += 1
        for step in advance.steps:
            self.sink.step(step)
        if advance.fell is not None:
            self.status, self.status_level = advance.fell, ERROR
            self.sink.event("fell", advance.fell, self.sim.time, reason=advance.fell)
        elif duration > 0 and self.sim.time >= duration - 1e-12:
            self.finish()
        return True

    def finish(self) -> None:
        if self.finished:
            return
        self.finished = True
        detail = finish_summary(self.sim.steps, self.sim.time)
        self.status = "finished: " + detail
        self.sink.event("finished", detail, self.sim.time, steps=len(self.sim.steps), duration_s=self.sim.time)

    def pace(self, t_sim: float) -> None:
        """Wait until sample time ``t_sim`` is due (real-time mode)."""
        if not self.real_time:
            return
        delay = self.trial_wall + t_sim / self.rate_factor - self.clock()
        if delay > 0:
            self.sleep(delay)
