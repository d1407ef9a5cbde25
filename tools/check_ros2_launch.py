"""Every shipped launch file with every shipped config under the real ``ros2 launch``, then Ctrl-C.

Run by ``tools/check_ros2_launch.sh`` (which puts an upstream ros2cli/launch_ros install on the path); needs
a ``ros2`` whose ``launch`` verb is launch_ros's, never the project's stand-in. Each case runs
``ros2 launch walker_analysis <file> <args>`` in a folder of its own, watches the gait topic until the walker
has walked 10 steps whose periods agree within 1 % (steady walking), lets it walk ``--seconds`` more, then
sends SIGINT to the launch process (``--group``: to its process group, as a terminal's Ctrl-C does) and
checks: the launch and every process it started exit 0 (or the exit status the case expects), no traceback,
no "process has died", no rosout error, no ERROR line; a recorded bag reads back. Prints one line per case
and exits 1 if any case failed.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIM_CONFIGS = sorted(p.stem[len("sim_") :] for p in (ROOT / "walker_sim" / "config").glob("sim_*.yaml"))
STEADY_STEPS = 10  # consecutive steps ...
STEADY_SPREAD = 0.01  # ... whose periods differ by less than this fraction of the period
STARTED = re.compile(r"\[INFO\] \[(?P<proc>[\w-]+)\]: process started with pid \[(?P<pid>\d+)\]")
CLEAN = re.compile(r"\[INFO\] \[(?P<proc>[\w-]+)\]: process has finished cleanly \[pid (?P<pid>\d+)\]")
DIED = re.compile(r"\[ERROR\] \[(?P<proc>[\w-]+)\]: process has died \[pid (?P<pid>\d+), exit code (?P<rc>-?\d+)")
PROBLEMS = (
    re.compile(r"Traceback \(most recent call last\)"),
    re.compile(r"Failed to publish log message to rosout"),
    re.compile(r"\[ERROR\]"),
    re.compile(r"\bException\b"),
)
WARNING = re.compile(r"\[(WARN|WARNING)\]")
OWN_SIGINT = "[launch]: user interrupted with ctrl-c (SIGINT)"  # launch's own line for the Ctrl-C it was sent


@dataclass
class Case:
    """One ``ros2 launch`` run: its launch file and arguments, and what it must show."""

    name: str
    launch_file: str
    args: list[str]
    walks: bool = True  # the gait topic must reach steady walking
    probe_topic: str = "walker/gait/steps"
    expect_rc: dict[str, int] = field(default_factory=dict)  # process (launch's name, e.g. daq-1) -> exit status
    expect_line: str = ""  # a line the output must hold (a refusal's hint)
    beside: list[str] = field(default_factory=list)  # a command run next to the launch (the trial a recorder records)
    records: bool = False  # a bag is written in the case's folder
    makes_bag: bool = False  # its bag feeds the bag cases
    needs_bag: bool = False  # "{bag}" in args is the bag of the case that makes one
    bag: Path | None = None  # the bag it wrote


def cases(only: str) -> list[Case]:
    """Every launch file with every config it takes (docs/nodes.md, "Launch files")."""
    out: list[Case] = []
    for params in SIM_CONFIGS:
        out.append(
            Case(
                f"trial sim {params}",
                "trial.launch.xml",
                ["source:=sim", f"params:={params}"],
                records=True,
                makes_bag=params == "trial_L4",
            )
        )
    out.append(Case("trial sim table5_1 foxglove", "trial.launch.xml", ["source:=sim", "foxglove:=true"], records=True))
    out.append(
        Case(
            "trial sim table5_1 no monitor/record",
            "trial.launch.xml",
            ["source:=sim", "monitor:=false", "record:=false"],
        )
    )
    for params in SIM_CONFIGS:
        out.append(
            Case(
                f"trial rig emulated {params}",
                "trial.launch.xml",
                ["source:=rig", "daq_source:=emulated", f"params:={params}", f"output:=rig_{params}"],
                records=True,
            )
        )
    out.append(
        Case(
            "trial rig hardware (no board)",
            "trial.launch.xml",
            ["source:=rig", "record:=false"],
            walks=False,
            expect_rc={"daq-1": 2},
            expect_line="Quanser",
        )
    )
    out.append(
        Case(
            "trial bag",
            "trial.launch.xml",
            ["source:=bag", "bag:={bag}", "params:=trial_L4", "record:=false"],
            needs_bag=True,
        )
    )
    out.append(
        Case(
            "trial bag foxglove",
            "trial.launch.xml",
            ["source:=bag", "bag:={bag}", "record:=false", "foxglove:=true"],
            needs_bag=True,
        )
    )
    out.append(Case("replay_analysis", "replay_analysis.launch.xml", ["bag:={bag}"], needs_bag=True))
    out.append(
        Case(
            "replay_analysis x2 loop foxglove",
            "replay_analysis.launch.xml",
            ["bag:={bag}", "rate_factor:=2.0", "loop:=true", "foxglove:=true"],
            needs_bag=True,
        )
    )
    out.append(
        Case(
            "replay_analysis no monitor", "replay_analysis.launch.xml", ["bag:={bag}", "monitor:=false"], needs_bag=True
        )
    )
    out.append(
        Case(
            "record beside walker-sim trial_L4",
            "record.launch.xml",
            ["output:=L4", "trial_label:=L#4", "params:=trial_L4"],
            probe_topic="walker/ground_truth/steps",
            beside=["walker-sim", "--ros-args", "-p", "params:=trial_L4", "-p", "wait_for_subscribers:=1"],
            records=True,
        )
    )
    return [c for c in out if re.search(only, c.name)]


class StepProbe:
    """Subscribes to a GaitStep topic; remembers when (wall s after ``t0``) each step arrived and its period."""

    def __init__(self, node, topic: str, t0: float) -> None:
        from walker_msgs.msg import GaitStep
        from walker_ros.contract import GAIT_STEPS
        from walker_ros.qos import to_profile

        self.t0 = t0
        self.steps: list[tuple[float, int, float]] = []  # (arrival s, step index, period s)
        self._lock = threading.Lock()
        self._node = node
        self._sub = node.create_subscription(GaitStep, topic, self._on_step, to_profile(GAIT_STEPS))

    def _on_step(self, msg) -> None:
        with self._lock:
            self.steps.append((time.monotonic() - self.t0, int(msg.step_index), float(msg.step_period)))

    def steady_at(self) -> float | None:
        """Arrival time of the last step of the first run of STEADY_STEPS steps with periods within STEADY_SPREAD."""
        with self._lock:
            steps = list(self.steps)
        for i in range(STEADY_STEPS - 1, len(steps)):
            window = [p for _, _, p in steps[i - STEADY_STEPS + 1 : i + 1]]
            if min(window) > 0 and (max(window) - min(window)) < STEADY_SPREAD * max(window):
                return steps[i][0]
        return None

    def close(self) -> None:
        self._node.destroy_subscription(self._sub)


@dataclass
class Result:
    case: Case
    ok: bool
    launch_rc: int | None
    processes: dict[str, int | None]
    steady_s: float | None
    steps: int
    first_step_s: float | None
    periods: list[float]
    warnings: list[str]
    problems: list[str]
    stop_s: float | None


def _reader(stream, lines: list[str]) -> None:
    for line in iter(stream.readline, ""):
        lines.append(line.rstrip("\n"))


def _stop(proc: subprocess.Popen, group: bool, timeout: float) -> tuple[int | None, float | None]:
    """SIGINT to the launch (or its process group); its exit status and how long it took (None: killed)."""
    t = time.monotonic()
    if proc.poll() is None:
        if group:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
    try:
        rc = proc.wait(timeout=timeout)
        return rc, time.monotonic() - t
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return None, None


def run_case(case: Case, node, work: Path, bag: Path | None, args: argparse.Namespace) -> Result:
    folder = work / re.sub(r"[^A-Za-z0-9_]+", "_", case.name)
    folder.mkdir(parents=True)
    env = dict(os.environ, ROS_LOG_DIR=str(folder / "log"))
    launch_args = [a.replace("{bag}", str(bag)) for a in case.args]
    t0 = time.monotonic()
    probe = StepProbe(node, case.probe_topic, t0)
    beside = None
    beside_lines: list[str] = []
    if case.beside:
        beside = subprocess.Popen(
            case.beside, cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        threading.Thread(target=_reader, args=(beside.stdout, beside_lines), daemon=True).start()
    cmd = ["ros2", "launch", "walker_analysis", case.launch_file, *launch_args]
    proc = subprocess.Popen(
        cmd,
        cwd=folder,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # a group of its own: --group signals it as a terminal would
    )
    lines: list[str] = []
    threading.Thread(target=_reader, args=(proc.stdout, lines), daemon=True).start()
    steady = None
    deadline = t0 + args.timeout
    linger = args.seconds + (args.bag_seconds if case.makes_bag else 0.0)
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            if case.walks:
                steady = steady or probe.steady_at()
                if steady is not None and time.monotonic() - t0 > steady + linger:
                    break
            elif time.monotonic() - t0 > args.seconds + 8.0:
                break
    except KeyboardInterrupt:  # the check itself stopped: stop what it started, then end
        _stop(proc, True, args.stop_timeout)
        if beside is not None:
            beside.kill()
        probe.close()
        raise
    launch_rc, stop_s = _stop(proc, args.group, args.stop_timeout)
    if beside is not None:
        beside.send_signal(signal.SIGINT)
        try:
            beside.wait(timeout=args.stop_timeout)
        except subprocess.TimeoutExpired:
            beside.kill()
            beside.wait()
    time.sleep(0.3)  # the reader thread drains the pipe
    probe.close()
    text = lines + beside_lines
    launch_logs = list((folder / "log").rglob("launch.log"))
    # launch.log: what the screen showed (without a time prefix) and the output of the processes not shown
    log_text = [re.sub(r"^\d+\.\d+ ", "", ln) for f in launch_logs for ln in f.read_text(errors="replace").splitlines()]
    processes: dict[str, int | None] = {}
    for ln in text:
        if m := STARTED.search(ln):
            processes.setdefault(m["proc"], None)
        elif m := CLEAN.search(ln):
            processes[m["proc"]] = 0
        elif m := DIED.search(ln):
            processes[m["proc"]] = int(m["rc"])
    problems: list[str] = []
    for ln in dict.fromkeys(text + log_text):
        if any(p.search(ln) for p in PROBLEMS):
            m = DIED.search(ln)
            if m and case.expect_rc.get(m["proc"]) == int(m["rc"]):
                continue
            if case.expect_line and case.expect_line in ln:
                continue
            problems.append(ln.strip()[:240])
    warnings = list(dict.fromkeys(ln.strip()[:240] for ln in text if WARNING.search(ln) and OWN_SIGINT not in ln))
    if launch_rc != 0:
        problems.append(f"ros2 launch exit status {launch_rc} (None: killed after {args.stop_timeout} s)")
    for name, rc in processes.items():
        if rc != case.expect_rc.get(name, 0):
            problems.append(f"{name}: exit status {rc}, expected {case.expect_rc.get(name, 0)}")
    for name in case.expect_rc:
        if name not in processes:
            problems.append(f"{name}: never started")
    if case.expect_line and not any(case.expect_line in ln for ln in text):
        problems.append(f"no line saying {case.expect_line!r}")
    if case.walks and steady is None:
        problems.append(f"no steady walking within {args.timeout} s ({len(probe.steps)} steps seen)")
    if beside is not None and beside.returncode != 0:
        problems.append(f"{case.beside[0]} beside the launch: exit status {beside.returncode}")
    if case.records:
        bags = [p.parent for p in folder.rglob("metadata.yaml")]
        if len(bags) != 1:
            problems.append(f"{len(bags)} bags written, expected 1")
        else:
            info = subprocess.run(["walker-bag", "info", str(bags[0])], capture_output=True, text=True, env=env)
            if info.returncode != 0:
                problems.append(f"walker-bag info {bags[0].name}: exit {info.returncode}: {info.stderr.strip()[:200]}")
            if case.makes_bag:
                case.bag = bags[0]
    first = probe.steps[0][0] if probe.steps else None
    periods = [p for _, _, p in probe.steps]
    return Result(
        case, not problems, launch_rc, processes, steady, len(probe.steps), first, periods, warnings, problems, stop_s
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default="", help="regular expression: run the cases whose name matches")
    parser.add_argument("--seconds", type=float, default=3.0, help="wall s of walking after steady walking")
    parser.add_argument(
        "--bag-seconds", type=float, default=6.0, help="more wall s for the case whose bag the bag cases replay"
    )
    parser.add_argument("--timeout", type=float, default=90.0, help="wall s to reach steady walking")
    parser.add_argument("--stop-timeout", type=float, default=30.0, help="wall s for the launch to end after SIGINT")
    parser.add_argument(
        "--group", action="store_true", help="SIGINT to the launch's process group (a terminal's Ctrl-C)"
    )
    parser.add_argument("--keep", action="store_true", help="keep the cases' folders (bags, logs)")
    parser.add_argument("--verbose", action="store_true", help="also print the first step periods of each case")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    args = parser.parse_args(argv)
    # started in the background of a script, this process inherits SIGINT ignored, and so would every launch
    # it starts (an ignored signal stays ignored across exec): Ctrl-C must reach them
    signal.signal(signal.SIGINT, signal.default_int_handler)
    todo = cases(args.only)
    if args.list:
        for c in todo:
            print(f"{c.name}: ros2 launch walker_analysis {c.launch_file} {' '.join(c.args)}")
        return 0
    if any(c.needs_bag for c in todo) and not any(c.makes_bag for c in todo):
        todo = [c for c in cases("") if c.makes_bag] + todo
    todo.sort(key=lambda c: c.needs_bag)
    ros2 = subprocess.run(["ros2", "launch", "--help"], capture_output=True, text=True)
    if ros2.returncode != 0 or "package_name" not in ros2.stdout:
        print("check_ros2_launch: `ros2 launch --help` is not launch_ros's ros2 launch:", file=sys.stderr)
        print((ros2.stdout + ros2.stderr).strip()[:400], file=sys.stderr)
        return 2
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C stops the case at hand (below)
    node = rclpy.create_node("check_ros2_launch_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinning = threading.Event()
    spinning.set()

    def spin() -> None:
        while spinning.is_set():
            executor.spin_once(timeout_sec=0.1)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    print(
        f"ros2 launch: {subprocess.run(['which', 'ros2'], capture_output=True, text=True).stdout.strip()}; "
        f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')}; "
        f"Ctrl-C as SIGINT to the {'process group' if args.group else 'launch process'}",
        flush=True,
    )
    results: list[Result] = []
    bag: Path | None = None
    interrupted = False
    with tempfile.TemporaryDirectory(prefix="check_ros2_launch_") as tmp:
        work = Path(tmp)
        for case in todo:
            if case.needs_bag and bag is None:
                results.append(
                    Result(case, False, None, {}, None, 0, None, [], [], ["no bag: its source case failed"], None)
                )
                continue
            try:
                result = run_case(case, node, work, bag, args)
            except KeyboardInterrupt:
                print(f"interrupted during {case.name!r}", flush=True)
                interrupted = True
                break
            bag = case.bag or bag
            results.append(result)
            procs = " ".join(f"{k}={v}" for k, v in result.processes.items())
            steady = f"{result.steady_s:5.1f} s" if result.steady_s is not None else "   -   "
            first = f"{result.first_step_s:5.1f} s" if result.first_step_s is not None else "   -   "
            stop = f"{result.stop_s:4.1f} s" if result.stop_s is not None else "  -  "
            print(
                f"{'ok  ' if result.ok else 'FAIL'} {case.name:40s} launch={result.launch_rc} {procs} | "
                f"first step {first}, steady {steady} ({result.steps} steps) | stop {stop} | {len(result.warnings)} warnings",
                flush=True,
            )
            if args.verbose:
                print("       periods: " + " ".join(f"{p:.4f}" for p in result.periods[:16]))
            for w in result.warnings:
                print(f"       warning: {w}")
            for p in result.problems:
                print(f"       problem: {p}")
        if args.keep:
            keep = Path(tempfile.mkdtemp(prefix="check_ros2_launch_kept_"))
            subprocess.run(["cp", "-a", f"{work}/.", str(keep)], check=False)
            print(f"folders kept in {keep}")
    spinning.clear()
    spinner.join()
    node.destroy_node()
    rclpy.shutdown()
    failed = [r for r in results if not r.ok]
    print(f"{len(results) - len(failed)} passed, {len(failed)} failed" + (" (interrupted)" if interrupted else ""))
    return 130 if interrupted else (1 if failed else 0)


if __name__ == "__main__":
    sys.exit(main())
