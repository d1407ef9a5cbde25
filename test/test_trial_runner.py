"""The simulation loop behind the sim node (walker_sim.trial_runner), without ROS: chunks, stamps, pacing,
resets, falls and the finish summary, through a recording sink and a virtual clock."""

import threading

import numpy as np
import pytest

from walker_sim.gait import StepRecord
from walker_sim.params import load_params
from walker_sim.sensors import SensorConfig
from walker_sim.trial_runner import CHUNK_PERIOD, TrialRunner, TrialSettings, finish_summary


class Sink:
    def __init__(self, clock=None):
        self.samples, self.steps, self.events, self.begins, self.clock = [], [], [], 0, clock
        self.late = []  # how far behind its due wall time each sample was handed over (virtual clock)

    def begin(self, runner):
        self.begins += 1
        self.runner = runner

    def sample(self, row, readings, i):
        self.samples.append((float(row[0]), readings["encoder_angles"][i].copy(), readings["specific_force"][i].copy()))
        if self.clock is not None:
            r = self.runner
            self.late.append(self.clock.now - (r.trial_wall + row[0] / r.rate_factor))

    def step(self, step):
        self.steps.append(step)

    def event(self, name, message, t_sim, **fields):
        self.events.append((name, t_sim, fields))


class VirtualClock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.now += seconds


def settings(**kw):
    base = dict(
        params=load_params("table5_1"),
        model="hunt_crossley",
        impact_variant="thesis",
        initial_state=None,
        sample_rate=1000.0,
        sensors=SensorConfig(seed=0),
    )
    base.update(kw)
    return TrialSettings(**base)


def run_to_end(runner, limit=100000):
    for _ in range(limit):
        if not runner.run_chunk():
            return
    raise AssertionError("the trial did not end")


def test_a_trial_publishes_every_sample_once_then_finishes():
    sink = Sink()
    runner = TrialRunner(settings(), sink, real_time=False, duration=2.0)
    run_to_end(runner)
    times = np.array([t for t, _, _ in sink.samples])
    assert times.size == 2001 and times[0] == 0.0 and times[-1] == pytest.approx(2.0)  # 0, 1 ms, ..., 2 s
    assert np.allclose(np.diff(times), 1e-3, rtol=0, atol=1e-12)
    assert [e[0] for e in sink.events] == ["started", "finished"]
    started, finished = sink.events[0][2], sink.events[1][2]
    assert started["model"] == "hunt_crossley" and started["params"] == "table5_1"
    assert len(started["initial_state"]) == 10
    # the Table 5.1 walker takes a step every 0.49 s (docs/physics.md): 3 or 4 complete steps in 2 s
    assert finished["steps"] == len(sink.steps) and 3 <= len(sink.steps) <= 4
    assert finished["duration_s"] == pytest.approx(2.0)
    assert runner.published == 2001 and runner.status.startswith("finished: ")
    assert not runner.run_chunk()  # over: nothing more until a reset


def test_chunks_are_ten_milliseconds_of_samples():
    sink = Sink()
    runner = TrialRunner(settings(sample_rate=2000.0), sink, real_time=False)
    runner.run_chunk()
    assert len(sink.samples) == round(CHUNK_PERIOD * 2000.0) == 20


def test_real_time_pacing_hands_each_sample_over_at_its_due_time():
    clock = VirtualClock()
    sink = Sink(clock)
    runner = TrialRunner(
        settings(), sink, real_time=True, rate_factor=2.0, duration=0.5, clock=clock, sleep=clock.sleep
    )
    start = clock.now
    run_to_end(runner)
    assert len(sink.samples) == 501
    assert min(sink.late) >= 0.0 and max(sink.late) < 1e-9  # never early, never late (virtual time)
    assert clock.now - start == pytest.approx(0.25)  # 0.5 s of trial at 2 simulated s per wall s


def test_reset_starts_a_new_trial_at_time_zero():
    sink = Sink()
    runner = TrialRunner(settings(), sink, real_time=False)
    for _ in range(30):
        runner.run_chunk()
    assert sink.samples[-1][0] == pytest.approx(0.299)
    runner.request_reset(settings(model="impact"))
    n = len(sink.samples)
    runner.run_chunk()
    assert [e[0] for e in sink.events] == ["started", "started", "reset"]
    assert sink.events[1][2]["model"] == "impact" and len(sink.events[1][2]["initial_state"]) == 4
    assert sink.samples[n][0] == 0.0 and sink.begins == 2


def test_no_heel_strike_for_the_timeout_is_a_fall():
    sink = Sink()
    # both feet on the ramp and still: the walker never takes a step
    state = np.array([0.0, 0.4143 - 0.086 + 0.086, 0.05, -0.05, 0, 0, 0, 0, 0, 0])
    runner = TrialRunner(settings(initial_state=state, heel_strike_timeout=0.5), sink, real_time=False)
    run_to_end(runner)
    name, t_sim, fields = sink.events[-1]
    assert name == "fell" and fields["reason"] and runner.status_level == "error"
    assert t_sim < 2.0 and not sink.steps


def test_stop_ends_the_loop():
    sink = Sink()
    runner = TrialRunner(settings(), sink, real_time=False)
    stop = threading.Event()
    thread = threading.Thread(target=runner.run, args=(stop,))
    thread.start()
    stop.set()
    thread.join(timeout=10)
    assert not thread.is_alive()


def test_finish_summary_means_over_the_last_steps():
    steps = [
        StepRecord(
            index=k,
            heel_strike_time=0.5 * k,
            stance_leg=1,
            step_period=p,
            step_length=0.1 * k,
            hip_velocity=0.2,
            lead_angle=0.2,
            trail_angle=-0.2,
        )
        for k, p in enumerate([0.4, 0.5, 0.6], start=1)
    ]
    assert finish_summary(steps, 1.5, tail=2) == (
        "3 steps in 1.500 s; last 2: period 0.5500 s, length 0.2500 m, hip velocity 0.2000 m/s"
    )
    assert finish_summary([], 0.25) == "0 steps in 0.250 s"
