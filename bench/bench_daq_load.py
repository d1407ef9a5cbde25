"""The emulated DAQ node under CPU load: does it hold 1 kHz, and is every lost sample accounted for?

Runs ``walker-daq -p source:=emulated -p duration:=S`` twice -- without load, then with ``--busy`` busy-loop
processes (default 2: both cores of the CI machine) started before it -- and subscribes to walker/encoders,
walker/events and /diagnostics on a private domain id (LOCALHOST discovery). Prints per run:

* published: the node's own account (its ``finished`` event: samples published, first/last stamp, lost in
  reported gaps), and whether published + lost = the 1 kHz samples from first to last (exact accounting);
* data_gap events and the sum of their lost samples (must equal the node's lost count), buffer overflows and
  samples_lost from its last board diagnostics;
* received: what this subscriber got, its rate over the run, and the longest pause between two messages
  (what ``ros2 topic hz`` on a loaded machine shows is mostly the subscriber's own starvation).

    python bench/bench_daq_load.py --seconds 20 [--busy 2] [--domain 123]
Last line: ``load_rate_hz=... load_lost=... load_accounted=... idle_rate_hz=...``.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ACCOUNT = re.compile(r"(\d+) samples published from ([\d.]+) s to ([\d.]+) s, (\d+) lost in (\d+) reported gaps")
LOST = re.compile(r"\((\d+) samples lost\)")


def busy() -> None:  # one core's worth of load
    while True:
        pass


def run(seconds: float, n_busy: int, domain: int) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from walker_daq.rig.acquisition import unbroken_sample_counts
    from walker_msgs.msg import TrialEvent
    from walker_ros import contract
    from walker_ros.qos import to_profile

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    loads = [mp.Process(target=busy, daemon=True) for _ in range(n_busy)]
    for p in loads:
        p.start()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("bench_daq_load", context=context)
    arrivals: list[float] = []
    events: list[tuple[str, str]] = []
    board: dict[str, str] = {}

    def on_encoders(msg: JointState) -> None:
        arrivals.append(time.monotonic())

    node.create_subscription(JointState, contract.ENCODERS.name, on_encoders, to_profile(contract.ENCODERS, depth=5000))
    node.create_subscription(
        TrialEvent,
        contract.EVENTS.name,
        lambda m: events.append((m.event, contract.parse_event_detail(m.detail)["message"])),
        to_profile(contract.EVENTS),
    )

    def diag(msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == "walker_daq: board":
                board.update({kv.key: kv.value for kv in s.values})

    node.create_subscription(DiagnosticArray, contract.DIAGNOSTICS.name, diag, to_profile(contract.DIAGNOSTICS))
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            "-m",
            "walker_daq.nodes.daq_node",
            "--ros-args",
            "-p",
            "source:=emulated",
            "-p",
            f"duration:={seconds}",
            "-p",
            f"calibration_file:={Path(tmp) / 'c.yaml'}",
        ]
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + seconds + 90
        while time.monotonic() < deadline and not any(e == "finished" or e == "stopped" for e, _ in events):
            executor.spin_once(timeout_sec=0.05)
            if proc.poll() is not None and not any(e in ("finished", "stopped") for e, _ in events):
                end = time.monotonic() + 2.0
                while time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
                break
        end = time.monotonic() + 1.5  # the last messages and diagnostics
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # the node stays up after `finished` (services)
        proc.wait(timeout=30)
        assert proc.stderr is not None  # stderr=PIPE
        stderr = proc.stderr.read()
        if proc.returncode not in (0, None):
            print(f"walker-daq exit status {proc.returncode}; stderr tail:\n{stderr[-1500:]}", file=sys.stderr)
    for p in loads:
        p.terminate()
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()
    final = [d for e, d in events if e in ("finished", "stopped")]
    out: dict = {"busy": n_busy, "rc": proc.returncode, "received": len(arrivals)}
    m = ACCOUNT.search(final[-1]) if final else None
    if m is None:
        out["error"] = f"no finished event; stderr: {stderr[-500:]}"
        return out
    n, first, last, lost, gaps = int(m[1]), float(m[2]), float(m[3]), int(m[4]), int(m[5])
    expected = unbroken_sample_counts(last - first, 1e-3)
    gap_lost = sum(int(hit[1]) for e, d in events if e == "data_gap" and (hit := LOST.search(d)) is not None)
    span = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else math.nan
    out.update(
        published=n,
        lost=lost,
        gaps=gaps,
        expected=sorted(expected),
        accounted=(n + lost in expected),
        gap_events=sum(1 for e, _ in events if e == "data_gap"),
        gap_events_lost=gap_lost,
        publish_rate_hz=n / max(last - first, 1e-9),
        received_rate_hz=len(arrivals) / span,
        longest_pause_s=max((b - a for a, b in zip(arrivals, arrivals[1:])), default=math.nan),
        overflows=board.get("buffer_overflows"),
        diag_samples_lost=board.get("samples_lost"),
    )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="acquisition time per run, s")
    ap.add_argument("--busy", type=int, default=2, help="busy-loop processes in the loaded run")
    ap.add_argument(
        "--domain",
        type=int,
        default=123,
        help="ROS_DOMAIN_ID of the runs (default 123: outside the tests' pool 1..101)",
    )
    args = ap.parse_args()
    results = {}
    for label, n in (("idle", 0), ("load", args.busy)):
        r = run(args.seconds, n, args.domain)
        results[label] = r
        print(f"{label}: " + json.dumps(r, default=str), flush=True)
    idle, load = results["idle"], results["load"]
    print(
        f"load_rate_hz={load.get('publish_rate_hz', math.nan):.1f} load_lost={load.get('lost')} "
        f"load_accounted={load.get('accounted')} load_received_rate_hz={load.get('received_rate_hz', math.nan):.1f} "
        f"idle_rate_hz={idle.get('publish_rate_hz', math.nan):.1f} idle_lost={idle.get('lost')}"
    )
    return 0 if all(r.get("accounted") and r.get("lost") == r.get("gap_events_lost") for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
