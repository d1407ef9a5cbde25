"""How every node starts, refuses and ends (walker_ros/node.py run_node, walker_ros/param_table.py).

* Bad parameters are refused the same way by every node: a wrong type or a value out of range, from the
  command line or from a params file, and a params file with no section for the node (a misspelt node name):
  one ``refusing to start`` line naming the key and the expected type (or the file's sections), exit 2, no
  traceback. An integer where a double is declared is taken (``leg_length: 1``).
* SIGINT and SIGTERM end every node within 2 s with exit status 0, no traceback and no "Failed to publish log
  message to rosout" line: idle (several times per node and signal) and under a 1 kHz trial.
* Finite runs end: the sim and the DAQ with a finite duration exit 0 by themselves.
* A replay next to the live analysis: one publisher owns walker/gait/steps (the analysis); the bag's derived
  topics are left out, or published under /replay/ with derived_topics:=remap.
* The Foxglove bridge bound beyond loopback says so with a WARN.
"""

import re
import signal
import sys
import time

import bag_helpers as S
import pytest
from ros_helpers import node_env, start_node

BAD_OUTPUT = ("Traceback", "Failed to publish log message to rosout", "ExternalShutdownException", "RCLError")

# node -> (module, node name, args that start it without hardware, a double parameter, a line it logs once up)
NODES = {
    "sim": ("walker_sim.nodes.sim_node", "walker_sim", [], "rate_factor", "simulating "),
    "daq": ("walker_daq.nodes.daq_node", "walker_daq", ["-p", "source:=emulated"], "duration", "acquiring"),
    "analysis": ("walker_analysis.nodes.analysis_node", "walker_analysis", [], "leg_length", "analysing "),
    "monitor": (
        "walker_analysis.nodes.console_monitor",
        "walker_monitor",
        ["-p", "startup_timeout:=1000.0"],
        "print_period",
        "watching ",
    ),
    "record": (
        "walker_daq.nodes.recorder_node",
        "walker_record",
        ["-p", "sim_node:=''"],
        "flush_period",
        "recording to ",
    ),
    "replay": (
        "walker_daq.nodes.replay_node",
        "walker_replay",
        ["-p", "paused:=true", "-p", "exit_on_end:=false"],
        "rate_factor",
        "replaying ",
    ),
    "foxglove": (
        "walker_analysis.nodes.foxglove_node",
        "walker_foxglove",
        ["-p", "port:=0"],
        "scene_rate",
        "Foxglove WebSocket server at",
    ),
}


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    """0.5 s of the sensor topics at 1 kHz plus a derived topic (walker/gait/steps) and /diagnostics."""
    path = tmp_path_factory.mktemp("bag") / "bag"
    ts = S.store()
    msgs = S.sensor_stream(500)
    T = ts.types
    t0 = msgs[0][2]
    stamp = T["builtin_interfaces/msg/Time"](sec=t0 // 10**9, nanosec=t0 % 10**9)
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="ramp")
    step = T["walker_msgs/msg/GaitStep"](
        header=header,
        heel_strike_time=stamp,
        step_index=1,
        stance_leg=1,
        step_period=0.5,
        step_length=0.16,
        hip_velocity=0.4,
        lead_angle=0.1,
        trail_angle=-0.1,
    )
    diag = T["diagnostic_msgs/msg/DiagnosticArray"](header=header, status=[])
    msgs.append(
        (
            "/walker/gait/steps",
            "walker_msgs/msg/GaitStep",
            t0 + 1000,
            bytes(ts.serialize_cdr(step, "walker_msgs/msg/GaitStep")),
        )
    )
    msgs.append(
        (
            "/diagnostics",
            "diagnostic_msgs/msg/DiagnosticArray",
            t0 + 2000,
            bytes(ts.serialize_cdr(diag, "diagnostic_msgs/msg/DiagnosticArray")),
        )
    )
    msgs.sort(key=lambda m: m[2])
    S.write_bag(path, msgs)
    return path


def _cmd(which, tmp_path, *extra, bag=None, ns=None):
    module, _, args, _, _ = NODES[which]
    cmd = [sys.executable, "-m", module, "--ros-args", *args]
    if which == "record":
        cmd += ["-p", f"output:={tmp_path / 'rec'}"]
    if which == "replay":
        cmd += ["-p", f"bag:={bag}"]
    if ns:
        cmd += ["-r", f"__ns:={ns}"]
    return cmd + list(extra)


def _refusal(proc, *words):
    assert proc.wait(60.0) == 2, proc.describe()
    err = proc.stderr_text() + proc.stdout_text()
    lines = [ln for ln in err.splitlines() if "refusing to start" in ln]
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not any(b in err for b in BAD_OUTPUT), err


@pytest.mark.parametrize("which", sorted(NODES))
def test_bad_parameters_are_refused_the_same_way(which, ros_node, tmp_path, small_bag):
    """Wrong type on the command line, out of range / wrong type in a params file, no section for the node."""
    _, name, _, double, _ = NODES[which]
    r = ros_node(_cmd(which, tmp_path, "-p", f"{double}:=abc", bag=small_bag), name=which)
    _refusal(r, f"parameter '{double}'", "expected a double", "got string 'abc'")
    f = tmp_path / "p.yaml"
    f.write_text(f"/**/{name}:\n  ros__parameters:\n    {double}: -1.0e+12\n")
    r = ros_node(_cmd(which, tmp_path, "--params-file", str(f), bag=small_bag), name=which)
    _refusal(r, f"parameter '{double}'", "expected a double", "(out of range)")
    f.write_text(f"{name}:\n  ros__parameters:\n    {double}: [1.0]\n")
    r = ros_node(_cmd(which, tmp_path, "--params-file", str(f), bag=small_bag), name=which)
    _refusal(r, f"parameter '{double}'", "expected a double", "got double array [1.0]")
    typo = name[:-2] + name[-1] + name[-2]  # walker_analyis-style misspelling
    f.write_text(f"/{typo}:\n  ros__parameters:\n    {double}: 1.0\nother_node:\n  ros__parameters: {{a: 1}}\n")
    r = ros_node(_cmd(which, tmp_path, "--params-file", str(f), bag=small_bag), name=which)
    _refusal(r, f"--params-file {f}: no section for the node /{name}", f"'/{typo}'", "'other_node'")
    assert not (tmp_path / "rec").exists()


def test_an_integer_is_taken_for_a_double_in_a_params_file(ros_node, tmp_path):
    f = tmp_path / "a.yaml"
    f.write_text("/**/walker_analysis:\n  ros__parameters:\n    leg_length: 1\n    max_gap: 1\n")
    node = ros_node(_cmd("analysis", tmp_path, "--params-file", str(f)), name="analysis")
    node.wait_for_output("analysing ", timeout=60, stream="stderr")
    assert "leg_length=1.0" in node.stderr_text()
    assert node.stop() == 0


def test_a_remapped_node_name_matches_its_section(ros_node, tmp_path):
    f = tmp_path / "a.yaml"
    f.write_text("/rig7/gait:\n  ros__parameters:\n    leg_length: 0.5\n")
    node = ros_node(
        _cmd("analysis", tmp_path, "--params-file", str(f), "-r", "__node:=gait", "-r", "__ns:=/rig7"), name="analysis"
    )
    node.wait_for_output("analysing ", timeout=60, stream="stderr")
    assert "leg_length=0.5" in node.stderr_text()
    assert node.stop() == 0


def _stop_cleanly(proc, sig, limit=2.0, t0=None):
    """Signal ``proc`` (unless ``t0``: signalled then) and check it ends cleanly within ``limit`` s."""
    if t0 is None:
        t0 = time.monotonic()
        proc._signal(sig)
    try:
        rc = proc.proc.wait(timeout=20.0)
    except Exception:
        proc.dump_stacks()
        raise AssertionError(f"{proc.name} did not exit after {sig.name}\n{proc.describe()}") from None
    elapsed = time.monotonic() - t0
    text = proc.stdout_text() + proc.stderr_text()
    assert rc == 0, f"{proc.name}: exit {rc} after {sig.name}\n{proc.describe()}"
    assert elapsed < limit, f"{proc.name}: {elapsed:.2f} s to exit after {sig.name}"
    assert not any(b in text for b in BAD_OUTPUT), proc.describe()
    return elapsed


IDLE_ROUNDS = 3  # per node and signal


@pytest.mark.slow
@pytest.mark.parametrize("which", sorted(NODES))
def test_sigint_and_sigterm_end_an_idle_node_cleanly(which, ros_domain_id, tmp_path, small_bag):
    started_line = NODES[which][4]
    times = []
    for i in range(IDLE_ROUNDS):
        for sig in (signal.SIGINT, signal.SIGTERM):
            out = tmp_path / f"run{i}{sig.name}"
            out.mkdir()
            proc = start_node(_cmd(which, out, bag=small_bag), name=which, env=node_env())
            try:
                proc.wait_for_output(started_line, timeout=60, stream="stderr")
                time.sleep(0.3)
                times.append(_stop_cleanly(proc, sig))
            finally:
                proc.close()
    assert len(times) == 2 * IDLE_ROUNDS


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signals_end_every_node_cleanly_during_a_1khz_trial(sig, ros_domain_id, tmp_path, small_bag, unique_name):
    """sim (1 kHz, real time) -> analysis, monitor, recorder, Foxglove; the emulated DAQ and a looping replay in
    other namespaces; all get the signal 3 s into the trial."""
    ns = f"/{unique_name}"
    procs = {}
    try:
        procs["record"] = start_node(_cmd("record", tmp_path, ns=ns), name="record")
        procs["analysis"] = start_node(_cmd("analysis", tmp_path, ns=ns), name="analysis")
        procs["monitor"] = start_node(_cmd("monitor", tmp_path, ns=ns), name="monitor")
        procs["foxglove"] = start_node(_cmd("foxglove", tmp_path, ns=ns), name="foxglove")
        procs["daq"] = start_node(_cmd("daq", tmp_path, ns=ns + "_daq"), name="daq")
        procs["replay"] = start_node(
            _cmd("replay", tmp_path, "-p", "paused:=false", "-p", "loop:=true", bag=small_bag, ns=ns + "_replay"),
            name="replay",
        )
        for which in ("record", "analysis", "monitor", "foxglove"):
            procs[which].wait_for_output(NODES[which][4], timeout=90, stream="stderr")
        procs["sim"] = start_node(_cmd("sim", tmp_path, "-p", "wait_for_subscribers:=4", ns=ns), name="sim")
        procs["daq"].wait_for_output("acquiring", timeout=90, stream="stderr")
        S.wait_for(lambda: _monitor_trial_time(procs["monitor"]) >= 2.0, 90, "2 s of the trial on the monitor")
        for proc in procs.values():
            assert proc.running(), proc.describe()
        t0 = time.monotonic()
        for proc in procs.values():  # all at once, as Ctrl-C in a terminal or ros2 launch does
            proc._signal(sig)
        for proc in procs.values():
            _stop_cleanly(proc, sig, t0=t0)
        assert "closed " in procs["record"].stderr_text()
        recorded = S.read_all(tmp_path / "rec", ["/walker/encoders"])
        assert len(recorded) > 1000  # > 1 s of the 1 kHz trial
    finally:
        for proc in procs.values():
            proc.close()


@pytest.mark.parametrize(
    "which, args, line",
    [
        ("sim", ["-p", "duration:=1", "-p", "real_time:=false"], "finished:"),
        ("daq", ["-p", "duration:=1.5"], "finished:"),
    ],
)
def test_a_finite_run_ends_by_itself(which, args, line, ros_node, tmp_path):
    proc = ros_node(_cmd(which, tmp_path, *args), name=which)
    assert proc.wait(90.0) == 0, proc.describe()
    text = proc.stderr_text()
    assert line in text and not any(b in text for b in BAD_OUTPUT), proc.describe()


def test_exit_on_end_false_lingers(ros_node, tmp_path):
    proc = ros_node(
        _cmd("sim", tmp_path, "-p", "duration:=0.5", "-p", "real_time:=false", "-p", "exit_on_end:=false"), name="sim"
    )
    proc.wait_for_output("finished:", timeout=90, stream="stderr")
    time.sleep(1.5)
    assert proc.running()
    assert proc.stop() == 0


def _monitor_trial_time(monitor):
    """The trial time of the monitor's last status line (s; 0 before the first sample)."""
    times = re.findall(r"^t=\s*([0-9.]+) s", monitor.stdout_text(), re.M)
    return float(times[-1]) if times else 0.0


def _publishers(node, topic):
    return sorted(i.node_name for i in node.get_publishers_info_by_topic(topic))


@pytest.mark.parametrize("mode", ["omit", "remap"])
def test_one_publisher_owns_each_gait_topic_in_a_replay_graph(
    mode, ros_node, rclpy_context, tmp_path, small_bag, unique_name
):
    ns = f"/{unique_name}"
    ros_node(_cmd("analysis", tmp_path, ns=ns), name="analysis").wait_for_output("analysing ", 60, "stderr")
    replay = ros_node(_cmd("replay", tmp_path, "-p", f"derived_topics:={mode}", bag=small_bag, ns=ns), name="replay")
    replay.wait_for_output("replaying ", timeout=60, stream="stderr")
    host = S.SpinningNode(rclpy_context, "graph_probe", namespace=ns)
    try:
        S.wait_for(lambda: _publishers(host.node, f"{ns}/walker/encoders") == ["walker_replay"], 20, "replay")
        S.wait_for(lambda: _publishers(host.node, f"{ns}/walker/gait/steps"), 20, "the analysis' steps publisher")
        if mode == "remap":
            S.wait_for(lambda: _publishers(host.node, f"{ns}/replay/walker/gait/steps"), 20, "remapped steps")
            assert _publishers(host.node, f"{ns}/replay/walker/gait/steps") == ["walker_replay"]
            assert _publishers(host.node, f"{ns}/replay/diagnostics") == ["walker_replay"]
        time.sleep(1.0)
        assert _publishers(host.node, f"{ns}/walker/gait/steps") == ["walker_analysis"]
        if mode == "omit":
            assert _publishers(host.node, f"{ns}/replay/walker/gait/steps") == []
            assert "not replaying the derived topics /diagnostics, /walker/gait/steps" in replay.stderr_text()
    finally:
        host.close()


@pytest.mark.parametrize("host, warns", [("0.0.0.0", True), ("127.0.0.1", False)])
def test_foxglove_beyond_loopback_warns(host, warns, ros_node, tmp_path):
    fox = ros_node(_cmd("foxglove", tmp_path, "-p", f"host:={host}"), name="foxglove")
    fox.wait_for_output("Foxglove WebSocket server at", timeout=60, stream="stderr")
    text = fox.stderr_text()
    warned = [ln for ln in text.splitlines() if "[WARN]" in ln and "no authentication" in ln]
    assert bool(warned) is warns, text
    if warns:
        assert "every network interface" in warned[0] and "ssh -L" in warned[0]
    assert fox.stop() == 0


def test_a_recorder_started_late_reports_the_missing_start(ros_node, tmp_path, unique_name):
    """The recipe of a lost start: the sim starts at once, the recorder 2 s later. The bag counts the missing
    samples as lost and ``walker-bag info`` shows the span."""
    ns = f"/{unique_name}"
    sim = ros_node(_cmd("sim", tmp_path, "-p", "duration:=6.0", ns=ns), name="sim")
    sim.wait_for_output("simulating ", timeout=90, stream="stderr")
    time.sleep(2.0)
    rec = ros_node(_cmd("record", tmp_path, ns=ns), name="record")
    rec.wait_for_output("recording /diagnostics", timeout=60, stream="stderr")
    assert sim.wait(60.0) == 0, sim.describe()
    assert rec.stop() == 0
    assert "before the recorder joined" in rec.stderr_text()
    import subprocess

    info = subprocess.run(
        [sys.executable, "-m", "walker_daq.bag_cli", "info", str(tmp_path / "rec")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert info.returncode == 0, info.stderr
    lines = [ln for ln in info.stdout.splitlines() if "/walker/encoders: the trial's first" in ln]
    assert lines and "are missing: the trial had started before the recording" in lines[0], info.stdout
    assert "lost while recording:" in info.stdout


@pytest.mark.parametrize("which", ["record", "monitor", "analysis"])
def test_a_ctrl_c_delivered_twice_is_one_clean_stop(which, ros_node, tmp_path):
    """Ctrl-C in the terminal of `ros2 launch` reaches each node twice within milliseconds (the terminal signals
    the whole process group, and launch passes the signal on): one clean stop, exit 0, the bag closed."""
    proc = ros_node(_cmd(which, tmp_path), name=which)
    proc.wait_for_output(NODES[which][4], timeout=90, stream="stderr")
    time.sleep(0.5)
    t0 = time.monotonic()
    proc._signal(signal.SIGINT)
    time.sleep(0.01)  # the two copies come milliseconds apart (one signal, if the handler has not run yet)
    proc._signal(signal.SIGINT)
    _stop_cleanly(proc, signal.SIGINT, t0=t0)
    if which == "record":
        assert "closed " in proc.stderr_text() and (tmp_path / "rec" / "metadata.yaml").is_file(), proc.describe()
