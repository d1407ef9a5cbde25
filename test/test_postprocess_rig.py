"""Post-processing (thesis 3.6) of a trial recorded through the emulated rig.

The bag is made by walker_analysis.testing.rig_synthetic: the walker model through the emulated Q8
(7200-count encoders, accelerometer volts with noise through the 14-bit ADC at 40 kHz, the X3M's PWM line
with a 1.5 deg mounting offset), the DAQ engine's conversions (counts -> rad, volt block means -> m/s^2,
PWM decode -> rad, 1 kHz) and the DAQ node's messages, with a rig recording's metadata. Scenario: feet
locked 1 s, standing 4 s, a 9 s run, standing, a 1.3 s run (a bad push: one complete step), standing, a
9 s run. Ground truth: the rig's own simulators.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

# live node accuracy on simulated trials with noise (heel strike s, relative period/length/hip velocity),
# the same bounds as test_postprocess.py
from gait_truth import match_steps_to_truth  # noqa: E402

from walker_analysis.postprocess.process import process_trial
from walker_analysis.postprocess.trial import load_trial
from walker_analysis.testing.rig_synthetic import (
    ACCELEROMETER,
    DEFAULT_SCENARIO,
    ENCODERS,
    INCLINOMETER,
    write_rig_trial,
)
from walker_daq.bags.reader import open_bag
from walker_ros import contract as C

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each


@pytest.fixture(scope="module")
def rig_trial(tmp_path_factory):
    return write_rig_trial(tmp_path_factory.mktemp("rig_bags") / "rig_L4", DEFAULT_SCENARIO, "trial_L4", seed=0)


@pytest.fixture(scope="module")
def result(rig_trial):
    return process_trial(rig_trial.path)


def _overlap(a0, a1, b0, b1):
    return min(a1, b1) - max(a0, b0)


def test_the_bag_is_a_rig_recording(rig_trial):
    """What a rig recording carries: the DAQ's topics, source rig, label, parameters, the DAQ's calibration,
    no simulator block and no ground-truth topic."""
    with open_bag(rig_trial.path) as bag:
        meta = bag.trial_metadata()
        topics = {t: info.count for t, info in bag.topics.items()}
        incl = [msg for _, msg in bag.decoded([INCLINOMETER])]
    assert meta.source == "rig" and meta.trial_label == "L#4" and meta.params_name == "trial_L4"
    assert meta.simulation is None
    assert meta.walker_params["com_distance"] == pytest.approx(rig_trial.params.com_distance)
    assert meta.ramp_angle == pytest.approx(rig_trial.params.ramp_angle)
    assert meta.calibration["encoders"]["zero_counts"] == [0, 0]  # zeroed with the feet locked
    assert meta.calibration["inclinometer"]["method"] == "configured"  # not calibrated live
    assert set(topics) == {ENCODERS, ACCELEROMETER, INCLINOMETER, C.EVENTS.bag_name, C.TRIAL_METADATA.bag_name}
    n = rig_trial.samples
    assert topics[ENCODERS] == topics[ACCELEROMETER] == topics[INCLINOMETER] == n
    # 1 kHz over the whole scenario from the first complete PWM decode window (0.2-0.25 s after the task's start)
    assert 28.3e3 - 250 <= n <= 28.3e3 - 200
    angles = np.array([m.angle for m in incl])
    assert np.isfinite(angles).all() and all(math.isfinite(m.angle_variance) for m in incl)


def test_finds_exactly_the_two_long_runs_and_rejects_the_rest_with_a_reason(rig_trial, result):
    walks = rig_trial.walks
    assert [len(w.steps) for w in walks][1] < 4 <= min(len(walks[0].steps), len(walks[2].steps))
    assert not any(w.fell for w in walks)
    used = result.used_runs
    assert len(used) == 2
    for run, walk in zip(used, (walks[0], walks[2])):
        s = run.section
        assert _overlap(s.start, s.end, walk.span.start, walk.span.end) > 0.95 * (s.end - s.start)
    # the 1.3 s walk (one complete step between the release and the pick-up): nothing of it is used, and the
    # reason is its steps. Its alpha has four extrema that meet (a)-(c) -- the release pose and the pick-up
    # in mid-swing count as peaks -- so it is a section, and the settling rule rejects it as a run.
    short = walks[1].span
    near = [r for r in result.runs if _overlap(r.section.start, r.section.end, short.start, short.end) > 0]
    assert len(near) == 1 and not near[0].usable
    assert "no settled step left" in near[0].reason and len(near[0].steps) < 4
    # every locked and standing phase lies in a rejected section with a reason; the standing ones are "still"
    rejected = [s for s in result.sections if not s.usable]
    assert all(s.reason for s in rejected)
    for ph in rig_trial.phases:
        if ph.kind == "walk":
            continue
        mid = 0.5 * (ph.start + ph.end)
        where = [s for s in result.sections if s.start <= mid <= s.end]
        assert len(where) == 1 and not where[0].usable, ph
        if ph.kind == "stand":
            assert "still" in where[0].reason
    edges = sorted((s.start, s.end) for s in result.sections)  # a partition without overlap
    assert all(e0[1] <= e1[0] + 1e-9 for e0, e1 in zip(edges, edges[1:]))


def test_recovers_the_rig_gait_within_the_live_node_accuracy(rig_trial, result):
    truth = rig_trial.truth_steps
    times = np.array([s.heel_strike_time for s in truth])
    used = [s for r in result.used_runs for s in r.used]
    assert len(used) >= 20
    matched = match_steps_to_truth(used, truth)
    # every used step is a step of one of the two long walks, never of the short one
    short = {id(s) for s in rig_trial.walks[1].steps}
    assert not any(id(truth[k]) in short for k in matched)
    # each true heel strike used is one of the rig's (the Motion's record agrees with its simulators' steps)
    assert np.min(np.abs(rig_trial.heel_strike_times[:, None] - times[matched][None, :]), axis=0).max() < 1e-9


def test_inclinometer_calibrated_to_the_ramp_normal(rig_trial, result):
    cal = result.trial.calibration
    stand = [ph for ph in rig_trial.phases if ph.kind == "stand"][0]
    # the first still section of >= 1 s is the standing one (the 1 s with the feet locked is just too short)
    assert stand.start - 0.01 <= cal.window[0] and cal.window[1] <= stand.end + 0.01
    assert cal.window[1] - cal.window[0] > 3.0
    # the X3M reads leg 1 from the vertical plus its mounting offset: from the ramp normal that is the mount
    # offset minus the ramp angle (the DAQ's configured zero offset is 0)
    assert rig_trial.inclinometer_offset == pytest.approx(
        rig_trial.inclinometer_mount_offset - rig_trial.params.ramp_angle, abs=1e-12
    )
    assert math.degrees(cal.offset) == pytest.approx(math.degrees(rig_trial.inclinometer_offset), abs=0.1)
    # standing with delta = 0, the calibrated inclinometer reads alpha / 2 = 8 deg (3.5)
    t = result.trial
    sel = (t.incl_times > stand.start + 0.5) & (t.incl_times < stand.end - 0.5)
    assert np.median(t.inclination[sel]) == pytest.approx(math.radians(8.0), abs=math.radians(0.05))


def test_calibration_from_the_first_still_section_of_a_rig_trial(tmp_path):
    """Feet locked for 2 s: the first still section starts with the DAQ's stream, at its first complete decode
    window (no undecoded readings); the offset comes from it (feet locked: alpha = 0, leg 1 on the ramp normal)."""
    rig = write_rig_trial(tmp_path / "locked_first", "locked:2,stand:1.5,walk:1", "trial_L4", seed=3)
    trial = load_trial(rig.path)
    cal = trial.calibration
    assert cal.window[0] < 0.3 and cal.window[1] > 1.5
    assert np.isfinite(trial.incl_raw).all()
    assert math.degrees(cal.offset) == pytest.approx(math.degrees(rig.inclinometer_offset), abs=0.1)
