"""Every command of the README's ```sh blocks (and docs/setup.md's) runs, as written (a docs check, in CI).

``RUNS`` below is the table: for each command the test that runs it and the only changes made to its text
(a shorter duration or a coarser resolution, a rig walker placed as the command's comment says, the test's
own domain id). ``test_every_command_is_run`` fails when a command of the docs has no row, so a new README
command cannot ship unchecked, and when a row's test does not hold the command's text.

Each command runs in ``bash`` after the README's own set-up lines (``. .venv/walker_env.sh`` and ``export
ROS_DOMAIN_ID=...``), in a folder of the test's own that has what the command needs: a ``.venv`` link to the
environment and, for the bag commands, the trials ``trials/L1`` .. ``trials/L6`` recorded through the
emulated Q8 (walker_analysis.testing.rig_synthetic, each walker starting on its gait as the simulator starts
it). A command the README starts in the background (``&``) is started, seen publishing, and stopped with
SIGINT (exit 0); one that needs a second command runs with it; ``source:=hardware`` must refuse here
(exit 2, one line naming Quanser's API), as it does for a user without the board.
"""

from __future__ import annotations

import fcntl
import inspect
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bag_helpers  # noqa: E402
import ros_helpers  # noqa: E402
from readme_commands import Run, sh_commands  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DOCS = (REPO / "README.md", REPO / "docs" / "setup.md")
VENV = Path(os.environ.get("WALKER_VENV", REPO / ".venv"))
SHORT = "shortened: the same command, less of it"
L4_WALK_S = 24.0  # s of walking in trials/L4: the return maps of `measured` need >= 8 stride pairs of a parity
OTHER_WALK_S = 6.0  # s of walking in the other trials (validate: one settled run each)

# README command (as written, without its comment) -> how it is run here.
RUNS: dict[str, Run] = {
    # the two commands
    "make run": Run(
        "test_make_run",
        env={"WALKER_DURATION": "4", "WALKER_BAG": "{tmp}/trials/sim", "WALKER_PNG": "{tmp}/walker_monitor.png"},
        why=f"{SHORT} (4 s of walking, not 30); the bag and the figure in the test's folder, not the repository",
    ),
    "make test": Run("test_make_test_is_what_ci_runs", why="CI itself: .ci/run is `make test`"),
    # the set-up lines: every command below runs after them
    ". .venv/walker_env.sh": Run("test_setup_lines", why="run before every command of this module"),
    "export ROS_DOMAIN_ID=17": Run(
        "test_setup_lines", replace=(("=17", "={domain}"),), why="the test's own domain id: tests never share one"
    ),
    # simulate a trial and watch it
    "make run WALKER_DURATION=20 WALKER_PARAMS=trial_L4": Run(
        "test_make_run",
        replace=(("WALKER_DURATION=20", "WALKER_DURATION=4"),),
        env={"WALKER_BAG": "{tmp}/trials/L4", "WALKER_PNG": "{tmp}/walker_monitor.png"},
        why=f"{SHORT}; the bag and the figure in the test's folder",
    ),
    "ros2 run walker_sim sim --ros-args -p params:=trial_L6 -p duration:=20.0 &": Run(
        "test_simulate_and_watch", replace=(("duration:=20.0", "duration:=8.0"),), why=SHORT
    ),
    "walker-analysis &": Run("test_simulate_and_watch"),
    "walker-monitor --ros-args -p duration:=20.0": Run(
        "test_simulate_and_watch", replace=(("duration:=20.0", "duration:=8.0"),), why=SHORT
    ),
    "walker-sim --ros-args --params-file .venv/share/walker_sim/config/sim_table5_7.yaml": Run(
        "test_sim_from_a_params_file", why="runs until Ctrl-C: stopped with SIGINT once it publishes"
    ),
    "walker simulate --params hm2l --duration 10": Run("test_walker_simulate"),
    # record on the rig, replay, post-process and report
    "walker-daq --ros-args -p source:=hardware &": Run("test_hardware_daq_refuses_without_the_board"),
    "walker-daq --ros-args -p source:=emulated &": Run(
        "test_rig_calibrate_and_record",
        append="-p emulated.scenario:=locked:15,stand:20,walk -p config:={config}",
        why="the emulated walker placed as the calibrations' comments say (feet locked, standing, then "
        "walking); calibration.stand_duration_s 1 s instead of the thesis's 20 s (a copy of the rig config)",
    ),
    "walker-calibrate encoders": Run("test_rig_calibrate_and_record"),
    "walker-calibrate inclinometer": Run("test_rig_calibrate_and_record"),
    "walker-record --ros-args -p output:=trials/L4 -p trial_label:=L#4": Run(
        "test_rig_calibrate_and_record", why="runs until Ctrl-C: stopped with SIGINT after 3 s of walking"
    ),
    "walker-bag info trials/L4": Run("test_bag_info"),
    "walker-replay --ros-args -p bag:=trials/L4 &": Run("test_replay_into_live_analysis"),
    "walker-analysis": Run("test_replay_into_live_analysis", why="runs until Ctrl-C: stopped once it publishes steps"),
    "walker-postprocess process trials/L4 --out pp/": Run("test_postprocess_process"),
    "walker-postprocess report trials/L4 --out report/": Run("test_postprocess_report"),
    "walker-postprocess validate trials/L[1-6] --out val/": Run("test_postprocess_validate"),
    # stability studies, identification
    "walker-stability cycle --bag trials/L4 --out st/cycle": Run("test_stability_cycle"),
    "walker-stability lyapunov --bag trials/L4 --duration 8450 --out st/lyap": Run(
        "test_stability_lyapunov", replace=(("--duration 8450", "--duration 5"),), why=f"{SHORT}: 5 s, not 8450 s"
    ),
    "walker-stability basin --bag trials/L4 --out st/basin": Run(
        "test_stability_basin", append="--resolution 0.3", why=f"{SHORT}: a coarse edge (default 1e-2)"
    ),
    "walker-stability measured --bag trials/L4 --out st/measured": Run("test_stability_measured"),
    "walker-stability momentum --out st/momentum": Run(
        "test_stability_momentum",
        append="--com 0.1422 --human none",
        why=f"{SHORT}: one CoM position (b/l = 0.35) instead of Table 5.6's eight, no Table 5.7 walker",
    ),
    "walker-identify trials/L4 --params trial_L4 --out fit/": Run(
        "test_identify", append="--duration 2 --profile none", why=f"{SHORT}: 2 s of the trial, no profiles"
    ),
}


def doc_commands() -> dict[str, str]:
    """Every command of the docs (its text, `` &`` after it when it runs in the background) -> where it is."""
    found: dict[str, str] = {}
    for doc in DOCS:
        for c in sh_commands(doc):
            found.setdefault(c.text + (" &" if c.background else ""), c.source)
    return found


def test_every_command_is_run():
    commands = doc_commands()
    missing = sorted(f"{where}: {text}" for text, where in commands.items() if text not in RUNS)
    assert not missing, "README commands no test runs (add a row to RUNS and run them in a test):\n" + "\n".join(
        missing
    )
    stale = sorted(set(RUNS) - set(commands))
    assert not stale, f"RUNS rows for commands the docs no longer have: {stale}"
    tests = {name: obj for name, obj in globals().items() if name.startswith("test_") and callable(obj)}
    for text, run in RUNS.items():
        assert run.test in tests, f"{text!r}: no test {run.test}"
        assert repr(text) in inspect.getsource(tests[run.test]) or text in inspect.getsource(tests[run.test]), (
            f"{run.test} does not run {text!r}"
        )


def test_background_commands_are_started_and_the_others_waited_for():
    for text, run in RUNS.items():
        source = inspect.getsource(globals()[run.test])
        if text.endswith(" &"):
            assert f"start(ros_node, {text!r}" in source.replace('"', "'"), f"{run.test} must start {text!r}"
        else:
            assert f"start(ros_node, {text!r}" not in source.replace('"', "'") or "Ctrl-C" in run.why, text


def test_comments_are_not_commands():
    from readme_commands import strip_comment

    assert strip_comment("walker-record -p trial_label:=L#4   # a comment") == "walker-record -p trial_label:=L#4"
    assert strip_comment("echo '# not a comment' # one") == "echo '# not a comment'"
    assert strip_comment("# only a comment") == ""


# --- running them ------------------------------------------------------------------------------------------
def _domain() -> str:
    return os.environ.get("ROS_DOMAIN_ID", "0")


def prelude() -> str:
    """The README's set-up lines, as run before every command."""
    return "set -e; %s; %s; " % (
        RUNS[". .venv/walker_env.sh"].command(". .venv/walker_env.sh"),
        RUNS["export ROS_DOMAIN_ID=17"].command("export ROS_DOMAIN_ID=17", domain=_domain()),
    )


def as_run(text: str, **values: str) -> tuple[list[str], dict[str, str]]:
    """The bash command line running README command ``text`` (after the set-up lines) and the variables it
    gets beyond the test's environment."""
    run = RUNS[text]
    text = text.removesuffix(" &")  # the test keeps it running: start() does not wait for it
    extra = {k: v.format(**values) for k, v in run.env.items()}
    extra["ROS_LOG_DIR"] = str(Path(values["tmp"]) / "ros_log")  # the nodes' log files in the test's folder
    return ["bash", "-c", prelude() + "exec " + run.command(text, **values)], extra


def prepare(folder: Path) -> Path:
    """A working folder with what the commands expect of the repository root: ``.venv``."""
    folder.mkdir(parents=True, exist_ok=True)
    link = folder / ".venv"
    if not link.exists():
        link.symlink_to(VENV)
    return folder


def run_foreground(text: str, cwd: Path, timeout: float = 240.0, **values: str) -> subprocess.CompletedProcess:
    """Run README command ``text`` in ``cwd`` to its end."""
    cmd, extra = as_run(text, tmp=str(cwd), **values)
    env = ros_helpers.node_env(extra)
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def start(ros_node, text: str, cwd: Path, **values: str) -> ros_helpers.NodeProcess:
    """Start README command ``text`` in ``cwd`` (``ros_node``: stopped with SIGINT at the test's end, at the latest)."""
    cmd, extra = as_run(text, tmp=str(cwd), **values)
    return ros_node(cmd, name=text.split()[0], extra_env=extra, cwd=cwd)


class Counter:
    """Counts the messages of some topics (a probe beside the commands)."""

    def __init__(self, context, topics: dict[str, type]):
        from walker_ros.contract import by_name
        from walker_ros.qos import to_profile

        self.spin = bag_helpers.SpinningNode(context, "readme_probe")
        self.got: dict[str, list] = {t: [] for t in topics}
        for topic, msg_type in topics.items():
            spec = by_name(topic.lstrip("/"))
            qos = to_profile(spec) if spec is not None else 10
            self.spin.node.create_subscription(msg_type, topic, self.got[topic].append, qos)

    def wait(self, topic: str, n: int, timeout: float, proc: ros_helpers.NodeProcess | None = None) -> None:
        deadline = time.monotonic() + timeout
        while len(self.got[topic]) < n:
            if proc is not None and not proc.running():
                raise AssertionError(f"{proc.name} ended before {n} messages on {topic}\n{proc.describe()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"{len(self.got[topic])} of {n} messages on {topic} in {timeout:g} s")
            time.sleep(0.05)

    def close(self) -> None:
        self.spin.close()


def stop_cleanly(proc: ros_helpers.NodeProcess) -> None:
    rc = proc.stop(timeout=20.0)
    assert rc == 0 and not proc.killed, f"{proc.name}: exit {rc} after SIGINT\n{proc.describe()}"
    text = proc.stdout_text() + proc.stderr_text()
    assert "Traceback" not in text and "Failed to publish log message to rosout" not in text, proc.describe()


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A lab folder: ``.venv`` and the trials ``trials/L1`` .. ``trials/L6`` recorded through the emulated Q8 (built
    once per run: the pytest-xdist workers of a run share one copy, the first one builds it under a lock)."""
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # (popen-gwN are in the run's folder)
    trials = shared / "lab_trials"
    with open(shared / "lab_trials.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (trials / "complete").is_file():
            _record_lab_trials(trials)
            (trials / "complete").write_text("")
    root = prepare(tmp_path_factory.mktemp("lab"))
    (root / "trials").symlink_to(trials)
    return root


def _record_lab_trials(trials: Path) -> None:
    from walker_analysis.testing.rig_synthetic import write_rig_trial
    from walker_sim.gait_start import trial_start
    from walker_sim.params import load_params

    shutil.rmtree(trials, ignore_errors=True)  # (a worker that died mid-way)
    for k in range(1, 7):
        gait = trial_start(load_params(f"trial_L{k}"))
        walk = L4_WALK_S if k == 4 else OTHER_WALK_S
        write_rig_trial(
            trials / f"L{k}",
            scenario=f"locked:1,stand:2,walk:{walk:g}",
            params=f"trial_L{k}",
            seed=k,
            initial_state=tuple(float(v) for v in gait.state),
            initial_support=gait.support,
        )


def workdir(lab: Path, tmp_path: Path) -> Path:
    """The test's own folder with the lab's trials (read-only use: linked, not copied)."""
    folder = prepare(tmp_path / "lab")
    (folder / "trials").symlink_to(lab / "trials")
    return folder


# --- the two commands and the set-up lines -----------------------------------------------------------------
def test_make_test_is_what_ci_runs():
    ci = (REPO / ".ci" / "run").read_text()
    assert re.search(r"^make test$", ci, re.M), ci
    assert re.search(r"^test: setup\n\t@tools/run_tests.sh$", (REPO / "Makefile").read_text(), re.M)


def test_setup_lines(tmp_path, ros_domain_id):
    folder = prepare(tmp_path)
    out = subprocess.run(
        ["bash", "-c", prelude() + 'echo "$ROS_DOMAIN_ID $ROS_AUTOMATIC_DISCOVERY_RANGE $AMENT_PREFIX_PATH"; '
         "command -v walker-sim ros2"],
        cwd=folder, capture_output=True, text=True, timeout=30, env=ros_helpers.node_env(),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    domain, discovery, ament = out.stdout.splitlines()[0].split(" ", 2)
    assert domain == str(ros_domain_id) and discovery == "LOCALHOST"
    assert str(VENV.resolve()) in [str(Path(p).resolve()) for p in ament.split(":") if p]
    assert [Path(p).parent.resolve() for p in out.stdout.splitlines()[1:]] == [(VENV / "bin").resolve()] * 2
    # ". .venv/walker_env.sh" and "export ROS_DOMAIN_ID=17" are the prelude of every command of this module
    assert prelude().startswith("set -e; . .venv/walker_env.sh; export ROS_DOMAIN_ID=")


def test_make_run(tmp_path, ros_domain_id):
    """``make run`` in the repository (it runs `make setup` first: quick when nothing changed)."""
    for text, bag, params in (
        ("make run", "sim", "table5_1"),
        ("make run WALKER_DURATION=20 WALKER_PARAMS=trial_L4", "L4", "trial_L4"),
    ):
        cmd, extra = as_run(text, tmp=str(tmp_path))
        cmd[-1] = cmd[-1].replace("set -e; . .venv/walker_env.sh; ", "set -e; ")  # a fresh clone: no env yet
        out = subprocess.run(
            cmd, cwd=REPO, env=ros_helpers.node_env(extra), capture_output=True, text=True, timeout=240
        )
        assert out.returncode == 0, f"{text}: exit {out.returncode}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
        assert f"trial recorded: {tmp_path}/trials/{bag}" in out.stdout, out.stdout[-2000:]
        meta = yaml.safe_load((tmp_path / "trials" / bag / "metadata.yaml").read_text())
        counts = {
            t["topic_metadata"]["name"]: t["message_count"]
            for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]
        }
        assert counts["/walker/encoders"] > 3000 and counts.get("/walker/gait/steps", 0) >= 4, counts
        assert f"params={params}" in out.stderr and "WALKER FELL" not in out.stdout
        assert (tmp_path / "walker_monitor.png").stat().st_size > 10000
        (tmp_path / "walker_monitor.png").unlink()


# --- simulate a trial and watch it -----------------------------------------------------------------------
def test_simulate_and_watch(tmp_path, ros_node, rclpy_context):
    from sensor_msgs.msg import JointState

    folder = prepare(tmp_path)
    probe = Counter(rclpy_context, {"/walker/encoders": JointState})
    try:
        # one after the other, as pasted: the sim starts walking at once, the others join
        sim = start(ros_node, "ros2 run walker_sim sim --ros-args -p params:=trial_L6 -p duration:=20.0 &", folder)
        analysis = start(ros_node, "walker-analysis &", folder)
        monitor = run_foreground("walker-monitor --ros-args -p duration:=20.0", folder, timeout=120)
        assert monitor.returncode == 0, monitor.stdout[-2000:] + monitor.stderr[-2000:]
        seen = re.search(r"summary: (\d+) sensor samples, (\d+) measured steps", monitor.stdout)
        assert seen and int(seen.group(1)) > 2000 and int(seen.group(2)) >= 4, monitor.stdout[-2000:]
        assert "FELL" not in monitor.stdout and len(probe.got["/walker/encoders"]) > 2000
        stop_cleanly(analysis)
        if sim.running():
            stop_cleanly(sim)
        else:  # a finite duration: the sim ends by itself
            assert sim.proc.returncode == 0, sim.describe()
            assert "finished:" in sim.stdout_text() + sim.stderr_text(), sim.describe()
    finally:
        probe.close()


def test_sim_from_a_params_file(tmp_path, ros_node, rclpy_context):
    from sensor_msgs.msg import JointState

    from walker_msgs.msg import GaitStep

    folder = prepare(tmp_path)
    probe = Counter(rclpy_context, {"/walker/encoders": JointState, "/walker/ground_truth/steps": GaitStep})
    try:
        sim = start(
            ros_node, "walker-sim --ros-args --params-file .venv/share/walker_sim/config/sim_table5_7.yaml", folder
        )
        probe.wait("/walker/ground_truth/steps", 3, 60, sim)
        assert len(probe.got["/walker/encoders"]) > 500
        stop_cleanly(sim)
        assert "table5_7" in sim.stderr_text() + sim.stdout_text()
    finally:
        probe.close()


@pytest.mark.slow
def test_walker_simulate(tmp_path):
    out = run_foreground("walker simulate --params hm2l --duration 10", prepare(tmp_path), timeout=120)
    assert out.returncode == 0, out.stderr
    last = re.search(r"(\d+) steps; walking at the end", out.stdout)
    assert last and int(last.group(1)) >= 15, out.stdout[-1000:]


# --- record on the rig, replay, post-process and report ---------------------------------------------------
def test_hardware_daq_refuses_without_the_board(tmp_path, ros_node):
    daq = start(ros_node, "walker-daq --ros-args -p source:=hardware &", prepare(tmp_path))
    rc = daq.wait(60)
    assert rc == 2, daq.describe()
    said = [ln for ln in (daq.stdout_text() + daq.stderr_text()).splitlines() if ln.strip()]
    assert len(said) == 1 and "refusing to start" in said[0] and "Quanser" in said[0], said


def test_rig_calibrate_and_record(tmp_path, ros_node, rclpy_context):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    folder = prepare(tmp_path)
    rig = yaml.safe_load((REPO / "walker_daq" / "config" / "hm2l_q8.yaml").read_text())
    rig["calibration"]["stand_duration_s"] = 1.0
    config = folder / "hm2l_q8_short_stand.yaml"
    config.write_text(yaml.safe_dump(rig))
    probe = Counter(rclpy_context, {"/walker/encoders": JointState, "/diagnostics": DiagnosticArray})

    def recorded() -> int:  # encoder samples in the bag: the recorder's own count (its diagnostics, 1 Hz)
        counts = [
            int(kv.value)
            for m in probe.got["/diagnostics"]
            for st in m.status
            if st.name.endswith(": recorder")
            for kv in st.values
            if kv.key == "/walker/encoders: messages"
        ]
        return counts[-1] if counts else 0

    def rig_time() -> float:  # s since the first sample (the scenario starts at the board's open)
        msgs = probe.got["/walker/encoders"]
        stamp = lambda m: m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec  # noqa: E731
        return stamp(msgs[-1]) - stamp(msgs[0]) if msgs else 0.0

    daq = start(ros_node, "walker-daq --ros-args -p source:=emulated &", folder, config=str(config))
    try:
        probe.wait("/walker/encoders", 100, 60, daq)  # feet locked (0 .. 15 s: room for a loaded machine)
        enc = run_foreground("walker-calibrate encoders", folder, timeout=60)
        assert enc.returncode == 0 and rig_time() < 15.0, (rig_time(), enc.stdout, enc.stderr)
        assert "zero counts" in enc.stdout, enc.stdout
        bag_helpers.wait_for(lambda: rig_time() > 15.3, 30, "the walker standing")  # standing (15 .. 35 s)
        inc = run_foreground("walker-calibrate inclinometer", folder, timeout=60)
        assert inc.returncode == 0 and rig_time() < 35.0, (rig_time(), inc.stdout, inc.stderr)
        assert "offset" in inc.stdout, inc.stdout
        assert (folder / "walker_daq_calibration.yaml").is_file()
        bag_helpers.wait_for(lambda: rig_time() > 35.2, 30, "the walker walking")  # walking (35 s ..)
        rec = start(ros_node, "walker-record --ros-args -p output:=trials/L4 -p trial_label:=L#4", folder)
        rec.wait_for_output("recording /walker/encoders", timeout=60, stream="stderr")
        # (its subscriptions match the DAQ's publishers a moment after that line: seconds on a loaded machine)
        bag_helpers.wait_for(lambda: recorded() > 3000, 60, "3 s of walking in the bag")
        stop_cleanly(rec)
    finally:
        probe.close()
    stop_cleanly(daq)
    meta = yaml.safe_load((folder / "trials" / "L4" / "metadata.yaml").read_text())
    counts = {
        t["topic_metadata"]["name"]: t["message_count"]
        for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]
    }
    assert counts["/walker/encoders"] > 3000 and counts["/walker/accelerometer"] > 3000, counts  # of 3 s walking


@pytest.mark.slow
def test_bag_info(lab, tmp_path):
    out = run_foreground("walker-bag info trials/L4", workdir(lab, tmp_path))
    assert out.returncode == 0, out.stderr
    assert "/walker/encoders" in out.stdout and "L#4" in out.stdout, out.stdout


def test_replay_into_live_analysis(lab, tmp_path, ros_node, rclpy_context):
    from sensor_msgs.msg import JointState

    from walker_msgs.msg import GaitStep

    folder = workdir(lab, tmp_path)
    probe = Counter(rclpy_context, {"/walker/encoders": JointState, "/walker/gait/steps": GaitStep})
    try:
        replay = start(ros_node, "walker-replay --ros-args -p bag:=trials/L4 &", folder)
        probe.wait("/walker/encoders", 200, 60, replay)
        analysis = start(ros_node, "walker-analysis", folder)
        probe.wait("/walker/gait/steps", 5, 60, analysis)
        stop_cleanly(analysis)
        stop_cleanly(replay)
    finally:
        probe.close()
    # (the first step seen may be the walk's first, out of the stand: 0.32 s in this bag's offline analysis)
    periods = [m.step_period for m in probe.got["/walker/gait/steps"]][1:]
    assert len(periods) >= 4 and all(0.45 < p < 0.55 for p in periods), periods  # L#4 walks at T = 0.49 s


@pytest.mark.slow
def test_postprocess_process(lab, tmp_path):
    folder = workdir(lab, tmp_path)
    out = run_foreground("walker-postprocess process trials/L4 --out pp/", folder)
    assert out.returncode == 0, out.stderr[-2000:]
    assert re.search(r"^L#4 .* 0\.49\d\d ", out.stdout, re.M), out.stdout
    assert (folder / "pp" / "trials.csv").is_file()


@pytest.mark.slow
def test_postprocess_report(lab, tmp_path):
    folder = workdir(lab, tmp_path)
    out = run_foreground("walker-postprocess report trials/L4 --out report/", folder)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (folder / "report" / "index.html").is_file() and (folder / "report" / "L4.html").stat().st_size > 50000


@pytest.mark.slow
def test_postprocess_validate(lab, tmp_path):
    folder = workdir(lab, tmp_path)
    out = run_foreground("walker-postprocess validate trials/L[1-6] --out val/", folder)
    assert out.returncode == 0, out.stderr[-2000:]
    for k in range(1, 7):  # each trial against both models
        assert re.search(rf"^L#{k} +proposed ", out.stdout, re.M) and re.search(rf"^L#{k} +impact ", out.stdout, re.M)
    assert list((folder / "val").glob("*5_4*.png")), sorted(p.name for p in (folder / "val").iterdir())


# --- stability studies, identification --------------------------------------------------------------------
@pytest.mark.slow
def test_stability_cycle(lab, tmp_path):
    folder = workdir(lab, tmp_path)
    out = run_foreground("walker-stability cycle --bag trials/L4 --out st/cycle", folder)
    assert out.returncode == 0 and "stable: True" in out.stdout, out.stdout + out.stderr[-2000:]
    assert (folder / "st" / "cycle" / "cycle.json").is_file()


@pytest.mark.slow
def test_stability_lyapunov(lab, tmp_path):
    folder = workdir(lab, tmp_path)
    out = run_foreground("walker-stability lyapunov --bag trials/L4 --duration 8450 --out st/lyap", folder)
    assert out.returncode == 0 and "integrated 5 s (done)" in out.stdout, out.stdout + out.stderr[-2000:]
    assert (folder / "st" / "lyap" / "lyapunov.json").is_file()


@pytest.mark.slow
def test_stability_basin(lab, tmp_path):
    folder = workdir(lab, tmp_path)
    out = run_foreground("walker-stability basin --bag trials/L4 --out st/basin", folder)
    assert out.returncode == 0 and " closed" in out.stdout, out.stdout + out.stderr[-2000:]


@pytest.mark.slow
def test_stability_measured(lab, tmp_path):
    folder = workdir(lab, tmp_path)
    out = run_foreground("walker-stability measured --bag trials/L4 --out st/measured", folder)
    assert out.returncode == 0, out.stdout + out.stderr[-2000:]
    (result,) = json.loads((folder / "st" / "measured" / "measured.json").read_text())["results"].values()
    assert result["outcome"] == "ok" and 0 < result["return_map"]["max_multiplier"] < 1, result
    assert "max multiplier (return map)" in out.stdout, out.stdout


@pytest.mark.slow
def test_stability_momentum(lab, tmp_path):
    folder = workdir(lab, tmp_path)
    out = run_foreground("walker-stability momentum --out st/momentum", folder)
    assert out.returncode == 0 and "mean|H|=" in out.stdout, out.stdout + out.stderr[-2000:]
    assert (folder / "st" / "momentum" / "momentum.json").is_file()


@pytest.mark.slow
def test_identify(lab, tmp_path):
    folder = workdir(lab, tmp_path)
    out = run_foreground("walker-identify trials/L4 --params trial_L4 --out fit/", folder)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert list((folder / "fit").glob("*/identified_params.yaml")), out.stdout[-2000:]
