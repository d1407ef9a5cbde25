"""The DAQ's hardware path under load: does the board ever wait for DDS?

Runs ``walker-daq -p source:=hardware`` over a stand-in ``quanser.hardware`` (the emulated Q8 under Quanser's
names, on the real clock, with the real 2 s task buffer of ``hm2l_q8.yaml``), with the recorder, the live
analysis and the monitor subscribed and ``--busy`` busy-loop processes beside it, ``--runs`` times for
``--seconds`` each; a baseline run first, with no subscriber and no load. Per run it prints the node's own
figures (its ``finished`` event and its last ``walker_daq: board`` diagnostics): buffer overflows, samples
lost, gaps, publish-queue drops and depth, the latency from a read's return to its last publish (p50, p99),
and the publisher thread's share of the run spent publishing. The reader thread never publishes: its time
blocked in publish is 0 by construction, and a slow publisher shows as queue depth (then drops), not as
board overflows.

    python bench/bench_daq_hardware.py [--runs 10] [--seconds 60] [--busy 1] [--domain 124]

Goal: 0 overflows and 0 lost samples in every loaded run. Last line: ``runs=... overflows=... lost=...``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

ACCOUNT = re.compile(r"(\d+) samples published from ([\d.]+) s to ([\d.]+) s, (\d+) lost in (\d+) reported gaps")

SHIM = """
    # quanser.hardware for the benchmark: the emulated Q8 under Quanser's names, paced by the real clock
    from walker_daq.rig.config import load_config
    from walker_daq.rig.emulated_hil import make_api
    from walker_daq.rig.emulated_rig import EmulatedRig, EmulatorSettings

    _api = make_api(EmulatedRig(load_config(), EmulatorSettings(scenario="locked:0.5,walk")))
    HIL, HILError, Clock, EncoderQuadratureMode = _api.HIL, _api.HILError, _api.Clock, _api.EncoderQuadratureMode
"""


def busy() -> None:  # one core's worth of load
    while True:
        pass


def run(seconds: float, n_busy: int, subscribers: bool, domain: int) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from walker_msgs.msg import TrialEvent
    from walker_ros import contract
    from walker_ros.qos import to_profile

    loads = [mp.Process(target=busy, daemon=True) for _ in range(n_busy)]
    for p in loads:
        p.start()
    with tempfile.TemporaryDirectory() as tmp:
        shim = Path(tmp) / "shim" / "quanser" / "hardware"
        shim.mkdir(parents=True)
        (shim.parent / "__init__.py").write_text("")
        (shim / "__init__.py").write_text(textwrap.dedent(SHIM))
        env = dict(
            os.environ,
            ROS_DOMAIN_ID=str(domain),
            ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
            PYTHONPATH=f"{shim.parent.parent}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
        )
        others: list[subprocess.Popen[Any]] = []
        if subscribers:
            for cmd in (
                ["walker-record", "--ros-args", "-p", f"output:={Path(tmp) / 'bag'}"],
                ["walker-analysis"],
                ["walker-monitor", "--ros-args", "-p", "plot:=false", "-p", "startup_timeout:=120.0"],
            ):
                others.append(subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            time.sleep(4.0)  # let them start and subscribe
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        node = rclpy.create_node("bench_daq_hardware", context=context)
        events: list[tuple[str, str]] = []
        board: dict[str, str] = {}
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
        cmd = [
            sys.executable,
            "-m",
            "walker_daq.nodes.daq_node",
            "--ros-args",
            "-p",
            "source:=hardware",
            "-p",
            f"duration:={seconds}",
            "-p",
            f"calibration_file:={Path(tmp) / 'c.yaml'}",
        ]
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + seconds + 90
        while time.monotonic() < deadline and not any(e in ("finished", "stopped") for e, _ in events):
            executor.spin_once(timeout_sec=0.05)
            if proc.poll() is not None:
                break
        end = time.monotonic() + 1.5  # the last diagnostics
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        for child in [proc, *others]:
            if child.poll() is None:
                child.send_signal(signal.SIGINT)
        for child in [proc, *others]:
            try:
                child.wait(timeout=30)
            except subprocess.TimeoutExpired:
                child.kill()
        stderr = proc.stderr.read() if proc.stderr else ""
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    for p in loads:
        p.terminate()
    final = [d for e, d in events if e in ("finished", "stopped")]
    m = ACCOUNT.search(final[-1]) if final else None
    if m is None:
        return {"error": f"no finished event (exit {proc.returncode}); stderr: {stderr[-800:]}"}
    busy_s = float(board.get("publisher_busy_s", "nan"))
    return {
        "published": int(m[1]),
        "lost": int(m[4]),
        "gaps": int(m[5]),
        "overflows": int(board.get("buffer_overflows", -1)),
        "queue_drops": int(board.get("publish_queue_drops", -1)),
        "queue_max_chunks": int(board.get("publish_queue_max_chunks", -1)),
        "latency_p50_ms": float(board.get("publish_latency_p50_ms", "nan")),
        "latency_p99_ms": float(board.get("publish_latency_p99_ms", "nan")),
        "publisher_busy_share": busy_s / seconds,
        "reader_blocked_in_publish_share": 0.0,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=10, help="loaded runs")
    ap.add_argument("--seconds", type=float, default=60.0, help="acquisition time per run, s")
    ap.add_argument("--busy", type=int, default=1, help="busy-loop processes beside the graph (2 cores: 1)")
    ap.add_argument("--domain", type=int, default=124, help="ROS_DOMAIN_ID (outside the tests' pool 1..101)")
    args = ap.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, python "
        f"{platform.python_version()}",
        flush=True,
    )
    base = run(min(args.seconds, 20.0), 0, False, args.domain)
    print("baseline (no subscriber, no load): " + json.dumps(base), flush=True)
    results = []
    for i in range(args.runs):
        r = run(args.seconds, args.busy, True, args.domain)
        results.append(r)
        print(
            f"run {i + 1}/{args.runs} (recorder + analysis + monitor, {args.busy} busy): " + json.dumps(r), flush=True
        )
    ok = [r for r in results if "error" not in r]
    overflows = sum(r["overflows"] for r in ok)
    lost = sum(r["lost"] for r in ok)
    p99 = max((r["latency_p99_ms"] for r in ok), default=float("nan"))
    print(
        f"runs={len(ok)}/{len(results)} seconds={args.seconds:g} overflows={overflows} lost={lost} "
        f"worst_latency_p99_ms={p99:.1f} baseline_latency_p99_ms={base.get('latency_p99_ms', float('nan')):.1f}"
    )
    return 0 if ok and len(ok) == len(results) and overflows == 0 and lost == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
