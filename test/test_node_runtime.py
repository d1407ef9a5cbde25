"""How every node starts, refuses and ends (walker_ros/node.py run_node, walker_ros/param_table.py).

* Bad parameters are refused the same way by every node: a wrong type or a value out of range, from the
  command line or from a params file, and a params file with no section for the node (a misspelt node name):
  one ``refusing to start`` line naming the key and the expected type (or the file's sections), exit 2, no
  traceback. An integer where a double is declared is taken (``leg_length: 1``).
* SIGINT and SIGTERM end every node within 2 s with exit status 0, no traceback and no "Failed to publish log
  message to rosout" line: 10 times idle and 10 times under a 1 kHz trial per node, 5 of each by each signal.
* A stopped node leaves the graph at once (its process keeps its DDS participant to the end).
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
from ros_helpers import start_node

from walker_ros import contract as C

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


def _exits(procs, t0, wait_s=20.0):
    """{key: seconds from ``t0`` to the exit of ``procs[key]``} (polled together, so one node that hangs does
    not delay the others' times); a process still running after ``wait_s`` is missing."""
    ends, deadline = {}, t0 + wait_s
    while len(ends) < len(procs) and time.monotonic() < deadline:
        for key, proc in procs.items():
            if key not in ends and proc.proc.poll() is not None:
                ends[key] = time.monotonic() - t0
        time.sleep(0.005)
    return ends


def _ended_cleanly(proc, sig, elapsed, limit=2.0):
    """'' when ``proc`` exited with status 0 within ``limit`` s of ``sig`` and printed no traceback, else why not."""
    if elapsed is None:
        proc.dump_stacks()
        return f"{proc.name} did not exit after {sig.name}\n{proc.describe()}"
    text = proc.stdout_text() + proc.stderr_text()
    if proc.proc.returncode != 0:
        return f"{proc.name}: exit {proc.proc.returncode} after {sig.name}\n{proc.describe()}"
    if elapsed >= limit:
        return f"{proc.name}: {elapsed:.2f} s to exit after {sig.name}"
    if any(b in text for b in BAD_OUTPUT):
        return f"{proc.name}: an error in its output after {sig.name}\n{proc.describe()}"
    return ""


SIGNAL_ROUNDS = 10  # per node: idle and under a 1 kHz trial, each SIGINT and SIGTERM in turn (5 + 5)


def _idle_set(k, tmp_path, small_bag, ns, domain_id):
    """Every node alone on a domain of its own: the sim and the DAQ waiting for a subscriber, the replay paused."""
    procs = {}
    for which in sorted(NODES):
        out = tmp_path / f"idle{k}_{which}"
        out.mkdir()
        extra = ["-p", "wait_for_subscribers:=1", "-p", "wait_timeout:=600.0"] if which in ("sim", "daq") else []
        procs[which] = start_node(
            _cmd(which, out, *extra, bag=small_bag, ns=f"{ns}_idle_{which}"),
            name=which,
            extra_env={"ROS_DOMAIN_ID": str(domain_id())},
        )
    return procs


def _busy_set(k, tmp_path, small_bag, ns):
    """The sim's real-time 1 kHz trial to the analysis, monitor, recorder and Foxglove bridge; the emulated DAQ
    and a looping replay (1 kHz) on domains of their own. The sim starts once its 4 subscribers match."""
    out = tmp_path / f"busy{k}"
    out.mkdir()
    procs = {w: start_node(_cmd(w, out, ns=ns), name=w) for w in ("record", "analysis", "monitor", "foxglove")}
    procs["sim"] = start_node(_cmd("sim", out, "-p", "wait_for_subscribers:=4", ns=ns), name="sim")
    return procs, out


def _busy_sources(procs, out, small_bag, ns, domain_id):
    """The DAQ and the replay of the busy set, each on a domain of its own, started once the rest is up (they
    publish from the start)."""
    procs["daq"] = start_node(
        _cmd("daq", out, ns=ns + "_daq"), name="daq", extra_env={"ROS_DOMAIN_ID": str(domain_id())}
    )
    procs["replay"] = start_node(
        _cmd("replay", out, "-p", "paused:=false", "-p", "loop:=true", bag=small_bag, ns=ns + "_replay"),
        name="replay",
        extra_env={"ROS_DOMAIN_ID": str(domain_id())},
    )


@pytest.mark.slow
def test_sigint_and_sigterm_end_every_node_idle_and_busy(another_domain_id, tmp_path, small_bag, unique_name):
    """10 rounds. A round starts every node twice at once: idle, and busy with a 1 kHz trial; once the trial
    has run 0.5 s (the monitor's trial time), every node gets SIGINT or SIGTERM at the same moment, the signal
    alternating by node and round, so that each node ends 5 times by each signal idle and 5 times busy. Each
    must exit with status 0 within 2 s, with no traceback; the recorder keeps what it received."""
    order = sorted(NODES)
    ends = {}  # (node, "idle" | "busy", signal name) -> [s from the signal to the exit]
    for k in range(SIGNAL_ROUNDS):
        ns = f"/{unique_name}_{k}"
        idle = _idle_set(k, tmp_path, small_bag, ns, another_domain_id)
        busy, out = _busy_set(k, tmp_path, small_bag, ns)
        try:
            for which in ("record", "analysis", "monitor", "foxglove", "sim"):
                busy[which].wait_for_output(NODES[which][4], timeout=120, stream="stderr")
            _busy_sources(busy, out, small_bag, ns, another_domain_id)
            for which, proc in idle.items():
                proc.wait_for_output(NODES[which][4], timeout=120, stream="stderr")
            for which in ("daq", "replay"):
                busy[which].wait_for_output(NODES[which][4], timeout=120, stream="stderr")
            S.wait_for(lambda: _monitor_trial_time(busy["monitor"]) >= 0.5, 120, "0.5 s of the trial on the monitor")
            signals = {}
            for i, which in enumerate(order):
                signals[("idle", which)] = signal.SIGINT if (i + k) % 2 == 0 else signal.SIGTERM
                signals[("busy", which)] = signal.SIGTERM if (i + k) % 2 == 0 else signal.SIGINT
            procs = {("idle", w): p for w, p in idle.items()} | {("busy", w): p for w, p in busy.items()}
            for proc in procs.values():
                assert proc.running(), proc.describe()
            t0 = time.monotonic()
            for key, proc in procs.items():  # all at once, as Ctrl-C in a terminal or ros2 launch does
                proc._signal(signals[key])
            exits = _exits(procs, t0)
            problems = []
            for (state, which), proc in procs.items():
                sig = signals[state, which]
                why = _ended_cleanly(proc, sig, exits.get((state, which)))
                if why:
                    problems.append(f"round {k}, {state}: {why}")
                else:
                    ends.setdefault((which, state, sig.name), []).append(exits[state, which])
            assert not problems, "\n".join(problems)
            assert "closed " in busy["record"].stderr_text()
            assert len(S.read_all(out / "rec", ["/walker/encoders"])) > 250  # the trial's first 0.5 s at 1 kHz
        finally:
            for proc in [*idle.values(), *busy.values()]:
                proc.close()
    for which in order:
        for state in ("idle", "busy"):
            assert sum(len(ends.get((which, state, sig), [])) for sig in ("SIGINT", "SIGTERM")) == SIGNAL_ROUNDS
            assert len(ends[which, state, "SIGINT"]) == len(ends[which, state, "SIGTERM"]) == SIGNAL_ROUNDS // 2
    slowest = {key: max(v) for key, v in ends.items()}
    print(
        "slowest exit after the signal (s):",
        ", ".join(f"{w} {st} {sig} {t:.2f}" for (w, st, sig), t in sorted(slowest.items())),
    )


def test_a_stopped_node_leaves_the_graph_at_once(ros_node, rclpy_context, tmp_path, unique_name):
    """The process keeps its DDS participant to its end (walker_ros.node.keep_participant), but the node and its
    publishers leave the graph as the node stops: other nodes unmatch them at once, not after a lease."""
    ns = f"/{unique_name}"
    analysis = ros_node(_cmd("analysis", tmp_path, ns=ns), name="analysis")
    analysis.wait_for_output("analysing ", timeout=60, stream="stderr")
    host = S.SpinningNode(rclpy_context, "graph_probe", namespace=ns)
    try:
        S.wait_for(lambda: _publishers(host.node, f"{ns}/walker/gait/steps"), 20, "the analysis' steps publisher")
        assert analysis.stop() == 0  # (waits below: 10 s, half a participant's 20 s lease)
        S.wait_for(lambda: not _publishers(host.node, f"{ns}/walker/gait/steps"), 10, "the publisher to go")
        S.wait_for(
            lambda: (
                "walker_analysis" not in [n for n, space in host.node.get_node_names_and_namespaces() if space == ns]
            ),
            10,
            "the node to leave the graph",
        )
    finally:
        host.close()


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


def test_a_replay_waits_for_the_encoders_and_the_accelerometer_only(
    ros_node, rclpy_context, tmp_path, small_bag, unique_name
):
    """wait_for_subscribers holds playback until the encoders and the accelerometer have a subscriber: the
    derived topics it publishes under /replay/ (derived_topics:=remap) have none here, nor has the inclinometer,
    and playback still starts at once; such a topic with no subscriber at the deadline is named in a warning."""
    from sensor_msgs.msg import Imu, JointState

    ns = f"/{unique_name}"
    host = S.SpinningNode(rclpy_context, "sensor_probe", namespace=ns)
    got = []
    try:
        for cls, topic in ((JointState, C.ENCODERS), (Imu, C.ACCELEROMETER)):
            host.node.create_subscription(cls, topic.name, got.append, 5000)
        waiting = ["-p", "paused:=false", "-p", "derived_topics:=remap", "-p", "wait_for_subscribers:=120.0"]
        waiting += ["-p", "exit_on_end:=true"]
        replay = ros_node(_cmd("replay", tmp_path, *waiting, bag=small_bag, ns=ns), name="replay")
        replay.wait_for_output("replay finished", timeout=60, stream="stderr")  # (not after the 120 s bound)
        S.wait_for(lambda: len(got) == 1000, 10, "every sample of the two topics")
        assert replay.wait(timeout=20) == 0 and "no subscriber" not in replay.stderr_text()
    finally:
        host.close()
    alone = ros_node(
        _cmd(
            "replay",
            tmp_path,
            "-p",
            "paused:=false",
            "-p",
            "wait_for_subscribers:=1.0",
            bag=small_bag,
            ns=ns + "_alone",
        )
    )
    alone.wait_for_output("replay finished", timeout=60, stream="stderr")
    warning = [ln for ln in alone.stderr_text().splitlines() if "no subscriber" in ln]
    assert len(warning) == 1 and "/walker/encoders" in warning[0] and "/walker/accelerometer" in warning[0], warning
    assert "inclinometer" not in warning[0]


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
    why = _ended_cleanly(proc, signal.SIGINT, _exits({which: proc}, t0).get(which))
    assert not why, why
    if which == "record":
        assert "closed " in proc.stderr_text() and (tmp_path / "rec" / "metadata.yaml").is_file(), proc.describe()


def test_wait_for_delivery_shares_one_deadline_over_its_publishers():
    """A node that ends by itself waits for its last messages' acknowledgements, 3 s at most in all: a subscriber
    that never acknowledges costs the deadline once, not once per publisher."""
    from walker_ros import node as runtime

    waits = []

    class Unacked:  # a publisher whose reliable subscriber never acknowledges
        def wait_for_all_acked(self, timeout):
            waits.append(timeout.nanoseconds * 1e-9)
            time.sleep(timeout.nanoseconds * 1e-9)
            return False

    start = time.monotonic()
    runtime.wait_for_delivery([Unacked(), Unacked(), Unacked()], timeout_s=0.3)
    elapsed = time.monotonic() - start
    assert 0.3 + runtime.BEST_EFFORT_GRACE_S <= elapsed < 0.8, elapsed  # (a deadline per publisher: 1.0 s)
    assert waits[0] == pytest.approx(0.3, abs=0.01) and sum(waits) < 0.35, waits
