"""Executor styles for the project's nodes: CPU per received message at 1 kHz, and whether timers run.

  python bench/bench_executors.py [--seconds 10] [--rate 1000] [--styles events_once,events_spin,single,multi]

A feeder publishes sensor_msgs/Imu at ``--rate`` Hz (RELIABLE, keep last 1000). For each style a fresh
subscriber process (one subscription that only counts, one 10 Hz timer) spins with that executor; its CPU
time (user + system, from /proc) over the feed divided by the messages it received is the cost per message.
Styles: ``events_once`` (rclpy.experimental.EventsExecutor driven by spin_once, what walker_ros.node
uses), ``events_spin`` (EventsExecutor.spin()), ``single`` (SingleThreadedExecutor.spin()), ``multi``
(MultiThreadedExecutor(4).spin()). Last line: ``choice=... us_per_msg=...``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

STYLES = ("events_once", "events_spin", "single", "multi")

CHILD = r"""
import os, sys, threading, time, signal
import rclpy, rclpy.executors
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
style = sys.argv[1]
rclpy.init()
node = rclpy.create_node("bench_sub_" + style)
count = [0]; ticks = [0]
def on_msg(m):
    count[0] += 1
    if count[0] % 100 == 0:       # reported from the callback too: spin() may never let another thread run
        print(f"RESULT {count[0]} {ticks[0]}", flush=True)
def on_timer():
    ticks[0] += 1
node.create_subscription(Imu, "bench/imu", on_msg,
                         QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE))
node.create_timer(0.1, on_timer)
if style.startswith("events"):
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
elif style == "single":
    ex = rclpy.executors.SingleThreadedExecutor()
else:
    ex = rclpy.executors.MultiThreadedExecutor(num_threads=4)
ex.add_node(node)
def report():                    # a thread: EventsExecutor.spin() never returns to Python signal handlers
    while True:
        print(f"RESULT {count[0]} {ticks[0]}", flush=True)
        time.sleep(0.1)
threading.Thread(target=report, daemon=True).start()
print("READY", flush=True)
if style == "events_once":
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.05)
else:
    ex.spin()
"""


def _cpu(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(style: str, seconds: float, rate: float) -> tuple[float, int, int]:
    import tempfile

    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    log = tempfile.TemporaryFile(mode="w+")
    child = subprocess.Popen([sys.executable, "-c", CHILD, style], stdout=log, text=True)
    while True:
        log.seek(0)
        if "READY" in log.read():
            break
        time.sleep(0.05)
    node = rclpy.create_node("bench_feeder_" + style)
    pub = node.create_publisher(
        Imu,
        "bench/imu",
        QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE),
    )
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    msg = Imu()
    cpu0, wall0 = _cpu(child.pid), time.monotonic()
    n = int(seconds * rate)
    for k in range(n):
        due = wall0 + k / rate
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        msg.header.stamp.sec = k
        pub.publish(msg)
    time.sleep(0.5)  # let the queue drain
    cpu = _cpu(child.pid) - cpu0
    wall = time.monotonic() - wall0
    child.kill()  # (EventsExecutor.spin() hangs on shutdown with these wheels)
    child.wait(20)
    log.seek(0)
    line = [x for x in log.read().splitlines() if x.startswith("RESULT")]
    received, ticks = (int(v) for v in line[-1].split()[1:]) if line else (0, 0)
    node.destroy_node()
    print(
        f"{style:12s}: {received}/{n} messages, CPU {cpu:.2f} s over {wall:.1f} s = "
        f"{1e6 * cpu / max(1, received):.0f} us/message ({100 * cpu / wall:.0f} % of a core); "
        f"10 Hz timer ran {ticks} times (0 = timers never run)",
        flush=True,
    )
    return cpu / max(1, received), received, ticks


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--styles", default=",".join(STYLES))
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "94")
    import rclpy

    rclpy.init()
    results = {s: measure(s, args.seconds, args.rate) for s in args.styles.split(",")}
    rclpy.shutdown()
    working = {s: r for s, r in results.items() if r[2] > 0 and r[1] > 0}
    best = min(working, key=lambda s: working[s][0]) if working else "none"
    print(f"choice={best} us_per_msg={1e6 * working[best][0]:.0f}" if working else "choice=none")
    return 0


if __name__ == "__main__":
    sys.exit(main())
