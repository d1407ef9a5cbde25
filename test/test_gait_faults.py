"""Without ROS: bad samples never become steps, in the pipeline the live node and the
offline tools share (GaitPipeline / analyze_arrays / post-processing).

Independent numbers: the Table 5.1 walker (l = 0.4143 m, rho = 0.086 m, delta = 0, g = 9.81 m/s^2) can make no
step longer than 2 (l - rho) = 0.6566 m (both legs along the ramp) nor faster than sqrt(g l) = 2.0160 m/s (the
Froude limit of walking).
"""

import dataclasses
import math

import numpy as np
import pytest
from gait_truth import sensor_trial

from walker_analysis.gait import GaitPipeline, StepEstimator, WalkerGeometry, analyze_arrays
from walker_analysis.gait.gait_estimation import StepBounds
from walker_sim.params import load_params


@pytest.fixture(scope="module")
def trial():
    p = load_params("table5_1")
    r, t, enc, acc = sensor_trial(p, "hunt_crossley", 8.0, seed=5)
    return p, r, t, enc, acc


def match_steps_to_truth(measured, truth):
    """Each measured step is a distinct true step (the accuracy of test_gait_analysis's 100-step test, which
    includes the start transient: strike 2 ms, period 0.5 %, length and hip velocity 1 %)."""
    times = np.array([s.heel_strike_time for s in truth])
    found = set()
    for e in measured:
        k = int(np.argmin(np.abs(times - e.heel_strike_time)))
        g = truth[k]
        assert abs(e.heel_strike_time - g.heel_strike_time) < 0.002 and k not in found
        assert e.step_period == pytest.approx(g.step_period, rel=0.005)
        assert e.step_length == pytest.approx(g.step_length, rel=0.01)
        assert e.hip_velocity == pytest.approx(g.hip_velocity, rel=0.01)
        found.add(k)


def _finite_steps(steps):
    return all(
        math.isfinite(v)
        for s in steps
        for v in (s.step_period, s.step_length, s.hip_velocity, s.lead_angle, s.trail_angle)
    )


def test_step_bounds_come_from_the_geometry():
    g = WalkerGeometry.from_params(load_params("table5_1"))
    b = StepBounds.from_geometry(g)
    assert b.max_step_length == pytest.approx(2 * (0.4143 - 0.086), rel=1e-6)
    assert b.max_hip_velocity == pytest.approx(math.sqrt(9.81 * 0.4143), rel=1e-9)
    assert b.max_inner_leg_angle == pytest.approx(math.pi)


def test_impossible_steps_are_counted_and_not_reported():
    """A step at the gait's angles but 0.05 s long (hip speed ~3.4 m/s > sqrt(g l)), and a strike with the
    encoder reading past +-pi: both rejected per reason, the step count does not advance; the chain goes on."""
    g = WalkerGeometry.from_params(load_params("table5_1"))
    est = StepEstimator(g)
    assert est.on_heel_strike(0.0, 0.40) is None  # starts the chain
    ok = est.on_heel_strike(0.49, -0.40)
    assert ok is not None and ok.index == 1 and 0.3 < ok.hip_velocity < 0.5
    assert est.on_heel_strike(0.54, 0.40) is None  # 0.05 s: ~3.4 m/s
    assert est.on_heel_strike(1.03, -3.3) is None  # |alpha| > pi
    nxt = est.on_heel_strike(1.52, 0.40)
    assert est.rejected == {"steps: hip velocity impossible": 1, "steps: inner-leg angle impossible": 1}
    assert nxt is None or nxt.index == 2


def test_nan_encoder_positions_never_reach_a_step_or_the_summary(trial):
    """NaN encoder positions give no NaN step_length/hip_velocity and no NaN summary means.
    One second of NaN leg-1 positions: rejected and counted; every step and every summary finite; the steps
    that are made match the ground truth."""
    p, r, t, enc, acc = trial
    enc = enc.copy()
    bad = (t > 3.0) & (t < 4.0)
    enc[bad, 0] = np.nan
    pipeline = GaitPipeline(WalkerGeometry.from_params(p))
    steps, summaries = [], []
    for k in range(t.size):
        new = pipeline.add_encoder_sample(float(t[k]), [float(v) for v in enc[k]], ["leg1", "leg2"])
        new += pipeline.add_accel_sample(float(t[k]), *(float(v) for v in acc[k]))
        steps += new
        summaries += [pipeline.summary(s.index) for s in new]
    assert dict(pipeline.rejected) == {"encoders: non-finite": int(bad.sum())}
    assert _finite_steps(steps) and len(steps) >= len(r.steps) - 4
    assert all(math.isfinite(v) for s in summaries for v in dataclasses.astuple(s))
    match_steps_to_truth(steps, r.steps)
    offline = analyze_arrays(t, enc, t, acc, WalkerGeometry.from_params(p))
    assert offline.steps == steps and offline.rejected == pipeline.rejected


def test_nan_accelerations_and_backwards_stamps_are_rejected_and_counted(trial):
    p, r, t, enc, acc = trial
    acc = acc.copy()
    acc[1500:1510, 2] = np.inf
    acc[2500, 0] = np.nan
    at = t.copy()
    at[4000] = at[3990]  # back 10 ms
    at[5000] = at[4999]  # duplicated
    analysis = analyze_arrays(t, enc, at, acc, WalkerGeometry.from_params(p))
    assert analysis.rejected == {"accelerometer: non-finite": 11, "accelerometer: stamp not increasing": 2}
    assert int((~analysis.accel_ok).sum()) == 13 and analysis.encoder_ok.all()
    assert _finite_steps(analysis.steps)
    match_steps_to_truth(analysis.steps, r.steps)


def test_a_burst_of_samples_10_us_apart_makes_no_step(trial):
    """A burst of samples 10 us apart (0.36 s of data stamped within 3.6 ms, the stream going on from
    there) produced an implausible step across it with diagnostics OK. Now: the burst's samples are rejected as
    rate implausible, no step spans the burst, and every step reported is a true step."""
    p, r, t, enc, acc = trial
    a, n = 2850, 360
    tb = t.copy()
    tb[a : a + n] = t[a] + np.arange(n) * 1e-5
    tb[a + n :] = t[a + n :] - (t[a + n] - (tb[a + n - 1] + 1e-3))
    analysis = analyze_arrays(tb, enc, tb, acc, WalkerGeometry.from_params(p))
    assert analysis.rejected["accelerometer: rate implausible"] > 250
    assert analysis.rejected["encoders: rate implausible"] > 250
    burst = (tb[a], tb[a + n - 1])
    for s in analysis.steps:
        assert not (s.heel_strike_time - s.step_period <= burst[1] and s.heel_strike_time >= burst[0])
    shift = t[a + n] - tb[a + n]
    truth_after = [
        dataclasses.replace(s, heel_strike_time=s.heel_strike_time - shift)
        for s in r.steps
        if s.heel_strike_time > t[a + n]
    ]
    before = [s for s in analysis.steps if s.heel_strike_time < burst[0]]
    after = [s for s in analysis.steps if s.heel_strike_time > burst[1]]
    match_steps_to_truth(before, r.steps)
    match_steps_to_truth(after, truth_after)
    assert len(before) + len(after) == len(analysis.steps) >= len(r.steps) - 4
    # the same through the live path, one message at a time
    pipeline = GaitPipeline(WalkerGeometry.from_params(p))
    live = []
    for k in range(tb.size):
        live += pipeline.add_encoder_sample(float(tb[k]), [float(v) for v in enc[k]], ["leg1", "leg2"])
        live += pipeline.add_accel_sample(float(tb[k]), *(float(v) for v in acc[k]))
    assert live == analysis.steps and pipeline.rejected == analysis.rejected


def test_post_processing_uses_only_the_accepted_samples(trial):
    """Offline the same rules: a trial with NaN encoder samples processes to finite steps and alpha fits, and
    says what it rejected."""
    from walker_analysis.postprocess.process import accepted_samples

    p, r, t, enc, acc = trial
    enc = enc.copy()
    enc[3000:3100, 1] = np.nan
    analysis = analyze_arrays(t, enc, t, acc, WalkerGeometry.from_params(p))
    assert analysis.rejected == {"encoders: non-finite": 100}

    @dataclasses.dataclass
    class Arrays:  # the fields of TrialData accepted_samples touches
        encoder_times: np.ndarray
        encoder_positions: np.ndarray
        accel_times: np.ndarray
        accel_xyz: np.ndarray

    clean = accepted_samples(Arrays(t, enc, t, acc), analysis)
    assert clean.encoder_times.size == t.size - 100 and np.isfinite(clean.encoder_positions).all()
    assert clean.accel_times.size == t.size
