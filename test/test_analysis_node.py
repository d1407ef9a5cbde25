"""The live gait-analysis node over real DDS, fed by the simulation node (sensor topics only), against the
simulator's ground truth; and the README's main command end to end."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ros_helpers import REPO_ROOT, TopicCollector

SIM = [sys.executable, "-m", "walker_sim.sim_node"]
ANALYSIS = [sys.executable, "-m", "walker_analysis.analysis_node"]


def _seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def test_live_steps_match_the_ground_truth(ros_node, rclpy_context, unique_name):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from walker_msgs.msg import GaitStep, GaitSummary, TrialEvent

    latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    collector = TopicCollector(rclpy_context, "collector_" + unique_name)
    collector.subscribe("steps", GaitStep, "walker/gait/steps", latched)
    collector.subscribe("summary", GaitSummary, "walker/gait/summary", latched)
    collector.subscribe("truth", GaitStep, "walker/ground_truth/steps", latched)
    collector.subscribe("events", TrialEvent, "walker/events", latched)
    collector.subscribe("diag", DiagnosticArray, "/diagnostics", 10)
    analysis = ros_node(ANALYSIS + ["--ros-args", "-p", "params:=table5_1"], name="analysis")
    # the sim waits for the analysis node's subscriptions: it must see the trial from its first sample
    sim = ros_node(SIM + ["--ros-args", "-p", "duration:=9.0", "-p", "wait_for_subscribers:=1"], name="sim")
    try:
        collector.spin_until(lambda: any(m.event == "finished" for m in collector.messages("events")), 40.0,
                             sim, "the trial to finish")
        collector.spin_for(1.5, analysis)
        steps, truth = collector.messages("steps"), collector.messages("truth")
        assert len(truth) >= 15
        true_times = [_seconds(s.heel_strike_time) for s in truth]
        # DDS discovery may hide the first samples from the analysis node (the sim waits for its subscription,
        # but a loaded machine can still lose the first moments); from its first step on, no step may be
        # missed or extra (the offline tests check the whole 100-step trial with the same code)
        assert steps and _seconds(steps[0].heel_strike_time) < true_times[3] + 0.01
        later = [t for t in true_times if t >= _seconds(steps[0].heel_strike_time) - 0.01]
        assert len(later) - 1 <= len(steps) <= len(later)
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
        assert summary.cadence == pytest.approx(60.0 / summary.step_period_mean)
        statuses = [st for m in collector.messages("diag") for st in m.status if st.name == "walker_analysis: gait"]
        assert statuses, "the analysis node publishes its health"
    finally:
        collector.close()


def test_data_stopping_is_reported(ros_node, rclpy_context, unique_name):
    """When the sensor data stops (the trial ended, the rig unplugged) diagnostics say so; no step is invented."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from walker_msgs.msg import GaitStep

    latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    collector = TopicCollector(rclpy_context, "collector_" + unique_name)
    collector.subscribe("steps", GaitStep, "walker/gait/steps", latched)
    collector.subscribe("diag", DiagnosticArray, "/diagnostics", 10)
    analysis = ros_node(ANALYSIS + ["--ros-args", "-p", "params:=table5_1"], name="analysis")
    ros_node(SIM + ["--ros-args", "-p", "duration:=3.0", "-p", "wait_for_subscribers:=1"], name="sim")
    try:
        def missing():
            return any(st.level == DiagnosticStatus.ERROR and "missing" in st.message
                       for m in collector.messages("diag") for st in m.status if st.name.startswith("walker_analysis"))
        collector.spin_until(lambda: collector.count("steps") >= 2, 30.0, analysis, "steps")
        collector.spin_until(missing, 20.0, analysis, "a 'signal missing' diagnostic")
        n = collector.count("steps")
        collector.spin_for(1.5, analysis)
        assert collector.count("steps") == n
    finally:
        collector.close()


@pytest.mark.parametrize("args,fragment", [(["-p", "params:=nope"], "nope"),
                                           (["-p", "threshold_ratio:=0.5"], "threshold_ratio")])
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
    env = dict(os.environ, WALKER_DURATION="6", WALKER_PNG=str(png), WALKER_PLOT="false", WALKER_BAG=str(bag),
               ROS_DOMAIN_ID=str(ros_domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen(["bash", str(REPO_ROOT / "tools" / "run_trial.sh")], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO_ROOT, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:                     # never leave the trial's nodes behind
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
