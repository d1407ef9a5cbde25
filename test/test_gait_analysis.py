"""Gait analysis from the sensors against the simulator's ground truth (default sensor noise), offline with the
same code the live node runs: heel strikes within 2 ms, period within 0.5 %, length and hip velocity within 1 %,
no missed or extra steps, correct behaviour at the start, at a fall and across a pause in the data."""

import math

import numpy as np
import pytest
from gait_truth import sensor_trial

from walker_analysis.gait import DetectorConfig, HeelStrikeDetector, StepEstimator, WalkerGeometry, analyze_arrays
from walker_sim.params import load_params


def match(estimated, truth, t_offset=0.0):
    """Pairs (estimate, truth) by heel-strike time; asserts one truth per estimate within 20 ms."""
    times = np.array([s.heel_strike_time + t_offset for s in truth])
    pairs = []
    for e in estimated:
        k = int(np.argmin(np.abs(times - e.heel_strike_time)))
        assert abs(times[k] - e.heel_strike_time) < 0.02, f"step at {e.heel_strike_time:.3f} s has no true strike"
        pairs.append((e, truth[k]))
    return pairs


@pytest.mark.slow
@pytest.mark.parametrize("model", ["hunt_crossley", "impact"])
def test_accuracy_over_100_steps(model):
    p = load_params("table5_1")
    r, t, enc, acc = sensor_trial(p, model, 58.0, seed=1)
    truth = r.steps
    analysis = analyze_arrays(t, enc, t, acc, WalkerGeometry.from_params(p))
    est = analysis.steps
    assert len(truth) >= 100
    assert not analysis.breaks, "a clean trial breaks the step chain nowhere"
    # every true step is found except possibly the last (its peak needs the confirmation window after it)
    assert len(truth) - 1 <= len(est) <= len(truth)
    pairs = match(est, truth)
    assert len({id(g) for _, g in pairs}) == len(pairs)  # no step found twice
    assert pairs[0][1].index == 1  # the first step is the first true step
    for e, g in pairs:
        assert abs(e.heel_strike_time - g.heel_strike_time) < 0.002
        assert e.step_period == pytest.approx(g.step_period, rel=0.005)
        assert e.step_length == pytest.approx(g.step_length, rel=0.01)
        assert e.hip_velocity == pytest.approx(g.hip_velocity, rel=0.01)
        assert e.stance_leg == g.stance_leg


@pytest.mark.slow
def test_other_trials_after_the_start_transient():
    """L#2 and L#5 from (5.1) take ~10 steps to settle, sliding meanwhile: (3.4) assumes a rolling foot, so the
    hip velocity is checked on the settled gait; the strike times and lengths on every step."""
    for name in ("trial_L2", "trial_L5"):
        p = load_params(name)
        r, t, enc, acc = sensor_trial(p, "hunt_crossley", 30.0, seed=2)
        est = analyze_arrays(t, enc, t, acc, WalkerGeometry.from_params(p)).steps
        pairs = match(est, r.steps)
        assert len(pairs) >= len(r.steps) - 1
        for e, g in pairs:
            assert abs(e.heel_strike_time - g.heel_strike_time) < 0.0025
            assert e.step_length == pytest.approx(g.step_length, rel=0.01)
            if g.index > 10:
                assert e.step_period == pytest.approx(g.step_period, rel=0.005)
                assert e.hip_velocity == pytest.approx(g.hip_velocity, rel=0.01)


def test_fall_and_restart_make_no_bogus_step():
    """A run, the walker lying still for 3 s (no strikes), then a new run: no step spans the still period."""
    p = load_params("table5_1")
    r1, t1, e1, a1 = sensor_trial(p, "hunt_crossley", 6.0, seed=3)
    still_t = t1[-1] + np.arange(1, 3001) * 1e-3
    still_e = np.repeat(e1[-1:], still_t.size, axis=0)
    still_a = np.tile([0.0, 9.81, 0.0], (still_t.size, 1)) + np.random.default_rng(0).normal(0, 0.05, (still_t.size, 3))
    offset = still_t[-1] + 1e-3
    r2, t2, e2, a2 = sensor_trial(p, "hunt_crossley", 6.0, seed=4, t_offset=offset)
    t = np.concatenate([t1, still_t, t2])
    analysis = analyze_arrays(
        t, np.vstack([e1, still_e, e2]), t, np.vstack([a1, still_a, a2]), WalkerGeometry.from_params(p)
    )
    est = analysis.steps
    # the still period is one fall (no strike for fall_timeout s), named as such; the data has no gap
    assert analysis.breaks == {"fall": 1}
    assert all(s.step_period < 1.0 for s in est)
    first = [s for s in est if s.heel_strike_time < offset]
    second = [s for s in est if s.heel_strike_time >= offset]
    assert len(first) >= len(r1.steps) - 1 and len(second) >= len(r2.steps) - 1
    assert len(second) <= len(r2.steps)
    match(second, r2.steps, t_offset=offset)


def test_a_pause_in_the_data_breaks_the_chain():
    p = load_params("table5_1")
    r, t, enc, acc = sensor_trial(p, "hunt_crossley", 12.0, seed=5)
    keep = (t < 5.0) | (t > 5.6)  # 0.6 s of data lost (longer than a step)
    analysis = analyze_arrays(t[keep], enc[keep], t[keep], acc[keep], WalkerGeometry.from_params(p))
    est = analysis.steps
    assert analysis.breaks == {"gap": 1}  # the pause is counted, under its reason
    for s in est:
        assert not (s.heel_strike_time - s.step_period < 5.0 < s.heel_strike_time)  # nothing spans the pause
    pairs = match(est, r.steps)
    for e, g in pairs:
        assert e.step_period == pytest.approx(g.step_period, rel=0.005)
    # only the steps touching the pause are missing
    missing = len(r.steps) - len(est)
    assert 1 <= missing <= 3


def test_detector_recovers_a_hertzian_onset():
    """Synthetic spikes shaped (t - t0)^1.5 on a noisy level: onset within 0.2 ms, one event per spike."""
    rng = np.random.default_rng(7)
    t = np.arange(0, 5.0, 1e-3)
    onsets = np.array([0.5004, 1.0207, 1.5301, 2.0509, 2.5702, 3.0805, 3.6003, 4.1106])
    s = 9.8 + rng.normal(0, 0.05, t.size)
    for t0 in onsets:
        dt = t - t0
        rise = np.where((dt > 0) & (dt < 0.007), 40.0 * (np.clip(dt, 0, None) / 0.007) ** 1.5, 0.0)
        fall = np.where((dt >= 0.007) & (dt < 0.03), 40.0 * np.exp(-np.clip(dt - 0.007, 0, 1) / 0.005), 0.0)
        s += rise + fall
    events = HeelStrikeDetector(DetectorConfig()).feed(t, s)
    assert len(events) == len(onsets)
    assert np.abs(events[:, 0] - onsets).max() < 2e-4
    assert np.all(events[:, 1] > onsets)  # the peaks come later than the touchdowns


def test_refractory_period_suppresses_an_echo():
    t = np.arange(0, 3.0, 1e-3)
    s = np.full(t.size, 9.8)
    for t0 in (1.0, 1.1, 1.6):  # 1.1: a bounce 100 ms after the strike
        s[int(t0 * 1000)] = 60.0
    cfg = DetectorConfig(expected_step_period=0.5, refractory_fraction=0.5)
    events = HeelStrikeDetector(cfg).feed(t, s)
    assert np.round(events[:, 1], 3).tolist() == [1.0, 1.6]
    assert len(HeelStrikeDetector(DetectorConfig(refractory_fraction=0.1)).feed(t, s)) == 3


def test_step_estimator_geometry():
    g = WalkerGeometry(0.4143, 0.086, 0.0)
    est = StepEstimator(g)
    assert est.on_heel_strike(1.0, 0.5) is None  # first strike: only starts the chain
    step = est.on_heel_strike(1.5, -0.5)
    assert step.index == 1 and step.stance_leg == 2 and step.step_period == pytest.approx(0.5)
    assert step.lead_angle == pytest.approx(0.25) and step.trail_angle == pytest.approx(-0.25)
    assert step.step_length == pytest.approx(2 * (0.4143 - 0.086) * math.sin(0.25))
    assert est.on_heel_strike(4.0, 0.5) is None  # 2.5 s > max_step_period: no step
    with pytest.raises(ValueError, match="foot_radius"):
        WalkerGeometry(0.4, -0.1, 0.0)
    with pytest.raises(ValueError, match="threshold_ratio"):
        DetectorConfig(threshold_ratio=0.5)


def test_pipeline_steps_do_not_depend_on_chunking_or_interleaving():
    """Whole arrays in chunks of 37 or 5000 samples, one message at a time with the encoders lagging the
    accelerometer by 5 ms, or the encoders 1.5 s behind in blocks: the same steps (a strike waits for the encoder
    sample of its instant)."""
    from walker_analysis.gait import GaitPipeline, PipelineConfig

    p = load_params("table5_1")
    r, t, enc, acc = sensor_trial(p, "hunt_crossley", 8.0, seed=6)
    g = WalkerGeometry.from_params(p)
    a = analyze_arrays(t, enc, t, acc, g, chunk=37).steps
    b = analyze_arrays(t, enc, t, acc, g, chunk=5000).steps
    pipeline = GaitPipeline(g)
    c = []
    lag = 5
    for k in range(t.size + lag):
        if k < t.size:
            c += pipeline.add_accel_sample(float(t[k]), *(float(v) for v in acc[k]))
        if k >= lag:
            c += pipeline.add_encoder_sample(float(t[k - lag]), [float(v) for v in enc[k - lag]], ["leg1", "leg2"])
    assert len(a) >= len(r.steps) - 1
    assert a == b == c
    # a node catching up on a backlog: the accelerometer's queue taken 1.5 s ahead of the encoders', which come
    # in blocks of 800 messages (a live run with the node stopped for 0.5 s lost a step here to "no alpha")
    pipeline = GaitPipeline(g)
    d, fed, lag, block = [], 0, 1500, 800

    def encoder(pipeline, j):
        return pipeline.add_encoder_sample(float(t[j]), [float(v) for v in enc[j]], ["leg1", "leg2"])

    for k in range(t.size):
        d += pipeline.add_accel_sample(float(t[k]), *(float(v) for v in acc[k]))
        while fed + block <= k - lag + 1:
            for j in range(fed, fed + block):
                d += encoder(pipeline, j)
            fed += block
    for j in range(fed, t.size):
        d += encoder(pipeline, j)
    assert d == a and not pipeline.breaks
    # the wait is bounded: encoders that stop at 2 s leave the later strikes unmeasured ("no alpha") once the
    # accelerometer is encoder_wait past them (here 5 s), and no step is made after 2 s
    pipeline = GaitPipeline(g, PipelineConfig(encoder_wait=5.0))
    e = []
    for k in range(t.size):
        if t[k] < 2.0:
            e += encoder(pipeline, k)
        e += pipeline.add_accel_sample(float(t[k]), *(float(v) for v in acc[k]))
    assert e and all(s.heel_strike_time < 2.0 for s in e)
    assert pipeline.breaks["no alpha"] == sum(2.0 < s.heel_strike_time < t[-1] - 5.0 for s in r.steps) > 0


def test_pipeline_rejects_bad_samples_and_counts_them():
    """NaN values, a wrong joint count or names, stamps going back, a burst 10 us apart: rejected, counted per
    reason; no NaN reaches a step."""
    from walker_analysis.gait import GaitPipeline

    p = load_params("table5_1")
    r, t, enc, acc = sensor_trial(p, "hunt_crossley", 6.0, seed=8)
    pipeline = GaitPipeline(WalkerGeometry.from_params(p))
    steps = []
    for k in range(t.size):
        e = [float(v) for v in enc[k]]
        if k % 500 == 7:
            e[0] = math.nan
        steps += pipeline.add_encoder_sample(float(t[k]), e, ["leg1", "leg2"])
        if k == 900:
            pipeline.add_encoder_sample(float(t[k]) + 1e-4, e[:1], ["leg1"])  # one joint
            pipeline.add_encoder_sample(float(t[k]) + 2e-4, e, ["hip", "knee"])  # other joints
        x, y, z = (float(v) for v in acc[k])
        steps += pipeline.add_accel_sample(float(t[k]), x, y if k != 1200 else math.inf, z)
        if k == 2000:
            pipeline.add_accel_sample(float(t[k]) - 0.5, x, y, z)  # back in time
            pipeline.add_accel_sample(float(t[k]) + 1e-5, x, y, z)  # 10 us later
    assert dict(pipeline.rejected) == {
        "encoders: non-finite": len(range(7, t.size, 500)),
        "encoders: joint count": 1,
        "encoders: joint names": 1,
        "accelerometer: non-finite": 1,
        "accelerometer: stamp not increasing": 1,
        "accelerometer: rate implausible": 1,
    }
    assert steps and all(math.isfinite(v) for s in steps for v in (s.step_length, s.hip_velocity, s.step_period))
    assert len(steps) >= len(r.steps) - 2


def test_a_jump_back_in_time_restarts_the_analysis():
    """The same trial twice with stamps from 0 again (a looped bag): two chains of steps, none spanning the jump."""
    p = load_params("table5_1")
    r, t, enc, acc = sensor_trial(p, "hunt_crossley", 5.0, seed=9)
    analysis = analyze_arrays(
        np.concatenate([t, t]),
        np.vstack([enc, enc]),
        np.concatenate([t, t]),
        np.vstack([acc, acc]),
        WalkerGeometry.from_params(p),
    )
    half = len(analysis.steps) // 2
    assert len(analysis.steps) == 2 * half and half >= len(r.steps) - 1
    first, second = analysis.steps[:half], analysis.steps[half:]
    assert [s.heel_strike_time for s in first] == [s.heel_strike_time for s in second]
    assert [s.step_length for s in first] == [s.step_length for s in second]
    assert second[0].index == half + 1  # the step count goes on
