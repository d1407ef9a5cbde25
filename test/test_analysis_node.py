"""The live gait-analysis node over real DDS, fed by the simulation node (sensor topics only), against the
simulator's ground truth; and the README's main command end to end."""

import os
import signal
import subprocess
import sys
import time

import pytest
from ros_helpers import REPO_ROOT, TopicCollector

from walker_ros import contract as C

SIM = [sys.executable, "-m", "walker_sim.nodes.sim_node"]
ANALYSIS = [sys.executable, "-m", "walker_analysis.nodes.analysis_node"]


def _seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def _gait_health(collector):
    """The analysis node's latest gait status as a dict (empty before the first)."""
    statuses = [st for m in collector.messages("diag") for st in m.status if st.name == "walker_analysis: gait"]
    if not statuses:
        return {}
    return {"message": statuses[-1].message, **{kv.key: kv.value for kv in statuses[-1].values}}


def _analysed_to(collector):
    """Sample time (s) up to which the analysis node has analysed the accelerometer stream (-inf: not yet)."""
    value = _gait_health(collector).get("last_sample_stamp_s", "never")
    return float("-inf") if value == "never" else float(value)


def test_live_steps_match_the_ground_truth(ros_node, rclpy_context, unique_name):
    """Every step of a live trial, over DDS, against the simulator's ground truth, with the node stalled for 2 s
    in the middle: nothing lost, nothing invented."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from walker_msgs.msg import GaitStep, GaitSummary, TrialEvent

    latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    collector = TopicCollector(rclpy_context, "collector_" + unique_name)
    collector.subscribe("steps", GaitStep, C.GAIT_STEPS.name, latched)
    collector.subscribe("summary", GaitSummary, C.GAIT_SUMMARY.name, latched)
    collector.subscribe("truth", GaitStep, C.GROUND_TRUTH_STEPS.name, latched)
    collector.subscribe("events", TrialEvent, C.EVENTS.name, latched)
    collector.subscribe("diag", DiagnosticArray, C.DIAGNOSTICS.name, 10)
    analysis = ros_node(ANALYSIS + ["--ros-args", "-p", "params:=table5_1"], name="analysis")
    # the sim waits for the analysis node's subscriptions: it must see the trial from its first sample
    sim = ros_node(SIM + ["--ros-args", "-p", "duration:=9.0", "-p", "wait_for_subscribers:=1"], name="sim")
    try:
        # the node stalls for 2 s mid-trial (CPU starvation, a debugger): DDS keeps the samples (the sensor
        # writers 5 s, the node's queue 10 s) and the node catches up; before, a 0.5 s stall lost a step
        collector.spin_until(lambda: collector.count("steps") >= 3, 40.0, analysis, "the first steps")
        os.kill(analysis.proc.pid, signal.SIGSTOP)
        try:
            collector.spin_for(2.0, sim)
        finally:
            os.kill(analysis.proc.pid, signal.SIGCONT)
        collector.spin_until(
            lambda: any(m.event == "finished" for m in collector.messages("events")), 40.0, sim, "the trial to finish"
        )
        finished = _seconds(next(m for m in collector.messages("events") if m.event == "finished").header.stamp)
        # the analysis node may still be working through its backlog on a loaded machine (CI runs had 15 and 12
        # of 17 steps 1.5-4 s after the trial's end): wait until its diagnostics say it has analysed the trial's
        # samples to the end, then for the last step to arrive
        collector.spin_until(
            lambda: _analysed_to(collector) >= finished - 0.01,
            60.0,
            analysis,
            lambda: (
                f"the analysis node to reach the trial's end ({finished:.6f} s): "
                f"{collector.count('diag')} diagnostics, the last gait health "
                f"{_gait_health(collector)}"
            ),
        )
        collector.spin_for(1.0, analysis)
        health = _gait_health(collector)
        steps, truth = collector.messages("steps"), collector.messages("truth")
        # no sample may be lost on the way (DDS keeps 5 s for the node); the diagnostics count each pause
        assert health["breaks: gap"] == "0", health
        assert len(truth) >= 15
        true_times = [_seconds(s.heel_strike_time) for s in truth]
        # DDS discovery may hide the first samples from the analysis node (the sim waits for its subscription,
        # but a loaded machine can still lose the first moments); from its first step on, no step may be
        # missed or extra (the offline tests check the whole 100-step trial with the same code)
        assert steps and _seconds(steps[0].heel_strike_time) < true_times[3] + 0.01
        later = [t for t in true_times if t >= _seconds(steps[0].heel_strike_time) - 0.01]
        assert len(later) - 1 <= len(steps) <= len(later), health
        for s in steps:
            t = _seconds(s.heel_strike_time)
            k = min(range(len(truth)), key=lambda i: abs(true_times[i] - t))
            g = truth[k]
            assert abs(true_times[k] - t) < 0.002
            assert s.stance_leg == g.stance_leg
            assert s.step_period == pytest.approx(g.step_period, rel=0.005)
            assert s.step_length == pytest.approx(g.step_length, rel=0.01)
            assert s.hip_velocity == pytest.approx(g.hip_velocity, rel=0.01)
        indices = [s.step_index for s in steps]
        assert indices == list(range(indices[0], indices[0] + len(steps)))
        summary = collector.messages("summary")[-1]
        assert summary.steps_counted == len(steps) and 0 < summary.window_steps <= 10
        # the Table 5.1 gait's period is 0.49075 s (docs/physics.md), i.e. 122.26 steps per minute
        assert summary.cadence == pytest.approx(122.26, rel=0.01)
        assert summary.step_period_mean == pytest.approx(0.49075, rel=0.005)
        statuses = [st for m in collector.messages("diag") for st in m.status if st.name == "walker_analysis: gait"]
        assert statuses, "the analysis node publishes its health"
    finally:
        collector.close()


def test_data_stopping_is_reported(ros_node, rclpy_context, unique_name):
    """When the sensor data stops after the trial's finished event, diagnostics say finished (OK, not an error:
    waiting and finished are no faults); no step is invented."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from walker_msgs.msg import GaitStep

    latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    collector = TopicCollector(rclpy_context, "collector_" + unique_name)
    collector.subscribe("steps", GaitStep, C.GAIT_STEPS.name, latched)
    collector.subscribe("diag", DiagnosticArray, C.DIAGNOSTICS.name, 10)
    analysis = ros_node(ANALYSIS + ["--ros-args", "-p", "params:=table5_1"], name="analysis")
    ros_node(SIM + ["--ros-args", "-p", "duration:=3.0", "-p", "wait_for_subscribers:=1"], name="sim")
    try:

        def states():
            return [
                ({v.key: v.value for v in st.values}.get("state"), st.level)
                for m in collector.messages("diag")
                for st in m.status
                if st.name.startswith("walker_analysis")
            ]

        collector.spin_until(lambda: collector.count("steps") >= 2, 30.0, analysis, "steps")
        collector.spin_until(
            lambda: ("finished", DiagnosticStatus.OK) in states(), 20.0, analysis, "a 'finished' diagnostic"
        )
        seen = states()
        assert ("live", DiagnosticStatus.OK) in seen
        assert all(
            level == DiagnosticStatus.OK for state, level in seen if state in ("waiting for data", "finished")
        ), seen
        n = collector.count("steps")
        collector.spin_for(1.5, analysis)
        assert collector.count("steps") == n
    finally:
        collector.close()


@pytest.mark.parametrize(
    "args,fragment", [(["-p", "params:=nope"], "nope"), (["-p", "threshold_ratio:=0.5"], "threshold_ratio")]
)
def test_bad_parameters_are_refused(ros_node, args, fragment):
    node = ros_node(ANALYSIS + ["--ros-args", *args], name="analysis")
    deadline = time.monotonic() + 20
    while node.running() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not node.running()
    assert node.proc.returncode == 2
    assert fragment in node.stderr_text()


def test_main_command_runs_a_monitored_trial(ros_domain_id, tmp_path):
    """`make run`'s trial script: sim + analysis + monitor over DDS, bounded, summary and figure at the end."""
    png = tmp_path / "monitor.png"
    bag = tmp_path / "trials" / "trial"
    env = dict(
        os.environ,
        WALKER_DURATION="6",
        WALKER_PNG=str(png),
        WALKER_PLOT="false",
        WALKER_BAG=str(bag),
        ROS_DOMAIN_ID=str(ros_domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
    )
    proc = subprocess.Popen(
        ["bash", str(REPO_ROOT / "tools" / "run_trial.sh")],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO_ROOT,
        start_new_session=True,
    )
    try:
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:  # never leave the trial's nodes behind
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, stdout[-3000:] + stderr[-3000:]
    assert "summary:" in stdout and "walker did not fall" in stdout
    assert "measured steps" in stdout
    assert png.read_bytes()[:4] == b"\x89PNG"
    # the trial was recorded, and the offline post-processing reads it as it is
    assert f"trial recorded: {bag}" in stdout, stdout[-3000:] + stderr[-3000:]
    from walker_analysis.postprocess.cli import main as postprocess

    assert postprocess(["process", str(bag), "--out", str(tmp_path / "pp"), "-q"]) == 0
    import csv

    (row,) = list(csv.DictReader((tmp_path / "pp" / "trials.csv").open()))
    assert row["trial"] == "Table 5.1" and int(row["runs"]) == 1 and int(row["steps"]) >= 4, row
    # the Table 5.1 gait (docs/physics.md: period 0.49075 s, length 0.16613 m) within 0.5 %
    assert float(row["step_period"]) == pytest.approx(0.49075, rel=5e-3)
    assert float(row["step_length"]) == pytest.approx(0.16613, rel=5e-3)


def _trial_with_gap_and_fall():
    """Sensor samples (stamps rounded to ns as on the wire): a walk with a 0.35 s pause in the data, the walker
    lying still for 3 s (no strike for longer than fall_timeout), a second walk; plus one NaN accelerometer
    sample, one duplicated encoder stamp."""
    import numpy as np
    from gait_truth import sensor_trial

    from walker_sim.params import load_params

    p = load_params("table5_1")
    r1, t1, e1, a1 = sensor_trial(p, "hunt_crossley", 6.0, seed=3, t_offset=100.0)
    still_t = t1[-1] + np.arange(1, 3001) * 1e-3
    still_e = np.repeat(e1[-1:], still_t.size, axis=0)
    still_a = np.tile([0.0, 9.81, 0.0], (still_t.size, 1)) + np.random.default_rng(0).normal(0, 0.05, (still_t.size, 3))
    r2, t2, e2, a2 = sensor_trial(p, "hunt_crossley", 6.0, seed=4, t_offset=still_t[-1] + 1e-3)
    t = np.concatenate([t1, still_t, t2])
    enc, acc = np.vstack([e1, still_e, e2]), np.vstack([a1, still_a, a2])
    keep = (t < 103.0) | (t > 103.35)  # the pause
    ns = np.round(t[keep] * 1e9).astype(np.int64)
    t, enc, acc = ns // 10**9 + (ns % 10**9) * 1e-9, enc[keep], acc[keep].copy()  # as walker_ros.stamps reads them
    acc[500, 1] = float("nan")
    enc_t = t.copy()
    enc_t[700] = enc_t[699]  # a duplicated stamp
    return p, enc_t, enc, t, acc, len(r1.steps) + len(r2.steps)


def test_node_callbacks_and_analyze_arrays_give_identical_steps(rclpy_context):
    """The same samples, including a pause, a fall and bad samples, through the node's subscription callbacks
    (one message at a time, encoders first as the simulator publishes) and through analyze_arrays (whole arrays):
    the same steps, field by field, and the same rejections."""
    import numpy as np
    from builtin_interfaces.msg import Time
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Imu, JointState

    from walker_analysis.gait import WalkerGeometry, analyze_arrays
    from walker_analysis.nodes.analysis_node import GaitAnalysisNode

    p, enc_t, enc, acc_t, acc, n_true = _trial_with_gap_and_fall()
    offline = analyze_arrays(enc_t, enc, acc_t, acc, WalkerGeometry.from_params(p))
    node = GaitAnalysisNode(context=rclpy_context, parameter_overrides=[Parameter("params", value="table5_1")])
    published, logged = [], []
    try:
        node.pub_steps.publish = published.append  # the callbacks' output, without DDS
        node.pub_summary.publish = lambda msg: None
        node.pipeline.log = lambda level, message: logged.append(message)
        for k in range(acc_t.size):
            sec, ns = divmod(int(round(enc_t[k] * 1e9)), 10**9)
            m = JointState(name=["leg1", "leg2"], position=[float(enc[k, 0]), float(enc[k, 1])])
            m.header.stamp = Time(sec=sec, nanosec=ns)
            node._on_encoders(m)
            sec, ns = divmod(int(round(acc_t[k] * 1e9)), 10**9)
            a = Imu()
            a.header.stamp = Time(sec=sec, nanosec=ns)
            a.linear_acceleration.x, a.linear_acceleration.y, a.linear_acceleration.z = (float(v) for v in acc[k])
            node._on_accel(a)
        rejected, breaks = dict(node.pipeline.rejected), dict(node.pipeline.breaks)
        diagnostics = []
        node.pub_diag.publish = diagnostics.append
        node._publish_diagnostics()
    finally:
        node.destroy_node()
    assert any("stopped or fell" in text for text in logged)  # the fall rule fired
    assert rejected == dict(offline.rejected) == {"accelerometer: non-finite": 1, "encoders: stamp not increasing": 1}
    # the pause and the still period, each counted under its reason, live and offline alike
    assert breaks == dict(offline.breaks) == {"gap": 1, "fall": 1}
    (status,) = diagnostics[0].status
    values = {kv.key: kv.value for kv in status.values}
    assert values["breaks: gap"] == "1" and values["breaks: fall"] == "1" and values["breaks: no alpha"] == "0"
    assert "data gaps x1" in status.message and "rejected: " in status.message
    assert float(values["last_sample_stamp_s"]) == pytest.approx(acc_t[-1], abs=1e-6)
    live = [
        (
            s.heel_strike_time.sec + s.heel_strike_time.nanosec * 1e-9,
            s.step_index,
            s.stance_leg,
            s.step_period,
            s.step_length,
            s.hip_velocity,
            s.lead_angle,
            s.trail_angle,
        )
        for s in published
    ]
    off = [
        (
            s.heel_strike_time,
            s.index,
            s.stance_leg,
            s.step_period,
            s.step_length,
            s.hip_velocity,
            s.lead_angle,
            s.trail_angle,
        )
        for s in offline.steps
    ]
    assert len(live) == len(off) and n_true - 8 <= len(off) < n_true  # the pause and the fall cost some steps
    for a, b in zip(live, off):
        assert abs(a[0] - b[0]) < 1e-9 and a[1:] == b[1:]
    times = np.array([s.heel_strike_time for s in offline.steps])
    spans = times - np.array([s.step_period for s in offline.steps])
    assert not np.any((spans < 103.0) & (times > 103.35))  # no step spans the pause
    assert not np.any((spans < 106.0) & (times > 109.0))  # nor the still period
