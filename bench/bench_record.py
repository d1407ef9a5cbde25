"""Benchmark: the recorder at 1 kHz on all four sensor topics -- message loss and memory over time.

A publisher process publishes walker/encoders, walker/accelerometer, walker/inclinometer and
walker/ground_truth/state at ``--rate`` Hz each (header.stamp = start + k/rate exactly, so every
missing message is found), the recorder (walker_daq.nodes.recorder_node, a separate process) records
them, and this script samples the recorder's RSS and CPU time. At the end it reads the bag back and
prints, per topic, published / recorded / missing, the recorder's own ``messages_lost`` report, RSS
(first sample after warm-up, max, last, slope of a linear fit over the second half), bag size and
rates. DDS stays on localhost (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), domain ``--domain`` (85).

    python bench/bench_record.py [--duration 60] [--rate 1000] [--storage mcap] [--compression zstd] [--out DIR] [--keep]
    python bench/bench_record.py --writer-only [--duration 60]     # CPU of BagWriter alone, per compression

Last line: ``published=<n> recorded=<n> missing=<n> reported_lost=<n> rss_start_mib=<x> rss_max_mib=<x>
rss_end_mib=<x> rss_slope_mib_per_h=<x>``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from walker_ros import contract as C  # noqa: E402

BENCH_TOPICS = (C.ENCODERS, C.ACCELEROMETER, C.INCLINOMETER, C.GROUND_TRUTH_STATE)  # 1 kHz each
TOPICS = [t.bag_name for t in BENCH_TOPICS]


# --- publisher process -----------------------------------------------------------------------------
def run_publisher(args: argparse.Namespace) -> int:
    import rclpy
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import Imu, JointState

    from walker_msgs.msg import Inclination, ModelState
    from walker_ros.messages import msg_class
    from walker_ros.qos import to_profile

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    pubs = [node.create_publisher(msg_class(t.msgtype), t.name, to_profile(t)) for t in BENCH_TOPICS]
    deadline = time.monotonic() + 30.0
    while any(p.get_subscription_count() < 1 for p in pubs):
        if time.monotonic() > deadline:
            print("publisher: no subscriber after 30 s", file=sys.stderr)
            return 1
        time.sleep(0.05)
    time.sleep(0.5)
    enc = JointState(name=["leg1", "leg2"], position=[0.0, 0.0])
    enc.header.frame_id = C.ENCODERS.frame_id
    imu = Imu()
    imu.header.frame_id = C.ACCELEROMETER.frame_id
    imu.linear_acceleration_covariance = [0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 0.0025]
    imu.orientation_covariance[0] = -1.0
    imu.angular_velocity_covariance[0] = -1.0
    incl = Inclination(angle=0.0, angle_variance=3e-6)
    incl.header.frame_id = C.INCLINOMETER.frame_id
    ms = ModelState(model="hunt_crossley", normal_force=[0.0, 0.0], friction_force=[0.0, 0.0], stance_leg=1)
    ms.header.frame_id = C.GROUND_TRUTH_STATE.frame_id
    msgs = [enc, imu, incl, ms]
    period_ns = int(round(1e9 / args.rate))
    n = int(round(args.duration * args.rate))
    t0_stamp = time.time_ns() // 1_000_000 * 1_000_000
    start = time.monotonic()
    print(json.dumps({"publisher_started": t0_stamp}), flush=True)
    late = 0
    for k in range(n):
        due = start + k * period_ns * 1e-9
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -0.05:
            late += 1
        ns = t0_stamp + k * period_ns
        stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        x = (k % 1000) * 1e-3
        enc.position = [x, -x]
        imu.linear_acceleration.x = x
        incl.angle = x
        ms.x_hip = x
        for msg, pub in zip(msgs, pubs):
            msg.header.stamp = stamp
            pub.publish(msg)
    wall = time.monotonic() - start
    time.sleep(2.0)  # let reliable delivery finish
    print(
        json.dumps(
            {
                "published": n,
                "per_topic": n,
                "wall_s": wall,
                "late_samples": late,
                "t0_stamp_ns": t0_stamp,
                "period_ns": period_ns,
            }
        ),
        flush=True,
    )
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# --- orchestrator -----------------------------------------------------------------------------------
def proc_rss_mib(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def proc_cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def slope_per_hour(samples: list[tuple[float, float]]) -> float:
    if len(samples) < 3:
        return float("nan")
    import numpy as np

    t = np.array([s[0] for s in samples])
    r = np.array([s[1] for s in samples])
    return float(np.polyfit(t, r, 1)[0] * 3600.0)


def writer_only(args: argparse.Namespace) -> int:
    """CPU time of the writer alone (serialised messages given), per compression: what compression costs."""
    sys.path.insert(0, str(ROOT / "test"))
    import bag_helpers as S

    from walker_daq.bags.writer import BagWriter

    n = int(args.duration * args.rate)
    block = S.sensor_stream(min(n, 2000), rate=args.rate)  # one block of real messages, written repeatedly
    period = int(round(1e9 / args.rate))
    for comp in ("none", "lz4", "zstd"):
        d = Path(tempfile.mkdtemp(prefix="bench_writer_")) / "bag"
        w = BagWriter(d, compression=comp)
        for topic, typ, _, _ in block[: len(TOPICS)]:
            w.add_topic(topic, typ)
        cpu0 = time.process_time()
        for k in range(0, n, len(block) // len(TOPICS)):
            shift = k * period
            for topic, _typ, stamp, data in block:
                w.write(topic, stamp + shift, data)
        w.close()
        cpu = time.process_time() - cpu0
        size = (d / "bag.mcap").stat().st_size
        msgs = w.messages_written
        print(
            f"compression={comp} messages={msgs} cpu_s={cpu:.2f} cpu_us_per_msg={1e6 * cpu / msgs:.2f} "
            f"core_fraction_at_{len(TOPICS)}x{args.rate:g}Hz={cpu / args.duration:.4f} bag_mib={size / 2**20:.1f} "
            f"mib_per_h={size / 2**20 * 3600 / args.duration:.0f}",
            flush=True,
        )
        shutil.rmtree(d.parent)
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of publishing (60)")
    ap.add_argument("--rate", type=float, default=1000.0, help="Hz per topic (1000)")
    ap.add_argument("--storage", default="mcap", choices=["mcap", "sqlite3"])
    ap.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"], help="mcap chunks (zstd)")
    ap.add_argument(
        "--writer-only",
        action="store_true",
        help="no DDS: CPU seconds of BagWriter for --duration s of the four topics, per compression",
    )
    ap.add_argument("--domain", type=int, default=85, help="ROS_DOMAIN_ID (85)")
    ap.add_argument("--out", default="", help="bag directory (default: a temporary one, removed unless --keep)")
    ap.add_argument("--keep", action="store_true", help="keep the bag")
    ap.add_argument("--sample-period", type=float, default=0.0, help="s between RSS samples (default duration/60, >=1)")
    ap.add_argument("--publisher", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.writer_only:
        return writer_only(args)
    if args.publisher:
        return run_publisher(args)

    env = dict(
        os.environ, ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1"
    )
    env.pop("ROS_STATIC_PEERS", None)
    tmp = Path(tempfile.mkdtemp(prefix="bench_record_"))
    bag = Path(args.out) if args.out else tmp / "bag"
    rec_log = open(tmp / "recorder.log", "w+")
    recorder = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "walker_daq.nodes.recorder_node",
            "--ros-args",
            "-p",
            f"output:={bag}",
            "-p",
            f"storage:={args.storage}",
            "-p",
            f"compression:={args.compression}",
            "-p",
            "topics:=[" + ",".join(TOPICS) + "]",
            "-p",
            "record_walker_types:=false",
            "-p",
            "sim_node:=''",
            "-p",
            "trial_label:=bench",
        ],
        env=env,
        stdout=rec_log,
        stderr=subprocess.STDOUT,
        cwd=ROOT,
    )
    time.sleep(1.0)
    if recorder.poll() is not None:
        rec_log.seek(0)
        print(f"recorder exited with {recorder.returncode}:\n{rec_log.read()}", file=sys.stderr)
        return 1
    publisher = subprocess.Popen(
        [sys.executable, __file__, "--publisher", "--duration", str(args.duration), "--rate", str(args.rate)],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    assert publisher.stdout is not None  # stdout=PIPE
    period = args.sample_period or max(1.0, args.duration / 60.0)
    samples: list[tuple[float, float]] = []
    t_start = None
    print(
        f"bench_record: {args.duration:g} s at {args.rate:g} Hz x {len(TOPICS)} topics, {args.storage}, "
        f"domain {args.domain}, bag {bag}",
        flush=True,
    )
    publisher.stdout.readline()  # its first line: publishing has started
    t_start = time.monotonic()
    cpu_start = proc_cpu_s(recorder.pid)
    next_sample = t_start
    while publisher.poll() is None:
        now = time.monotonic()
        if now >= next_sample:
            rss = proc_rss_mib(recorder.pid)
            samples.append((now - t_start, rss))
            size = (
                sum(f.stat().st_size for f in bag.glob("*") if f.is_file() and not f.name.startswith("."))
                if bag.exists()
                else 0
            )
            print(f"  t={now - t_start:8.1f} s  recorder RSS {rss:7.1f} MiB  bag {size / 2**20:9.1f} MiB", flush=True)
            next_sample += period
        time.sleep(min(0.2, max(0.01, next_sample - time.monotonic())))
    out = publisher.stdout.read()
    pub_info = json.loads([line for line in out.splitlines() if line.startswith("{")][-1])
    wall_pub = time.monotonic() - t_start
    cpu_rec = proc_cpu_s(recorder.pid) - cpu_start
    rss_end = proc_rss_mib(recorder.pid)
    recorder.send_signal(signal.SIGINT)
    try:
        recorder.wait(timeout=60)
    except subprocess.TimeoutExpired:
        recorder.kill()
        recorder.wait()
    rec_log.seek(0)
    log = rec_log.read()
    reported_lost = None
    for line in log.splitlines():
        if "closed " in line and " lost" in line:
            try:
                reported_lost = int(line.rsplit(",", 1)[1].split()[0])
            except (IndexError, ValueError):
                pass
    # read the bag back
    from rosbags.rosbag2 import Reader  # plain rosbags: independent of this package's reader

    t0, period_ns, n = pub_info["t0_stamp_ns"], pub_info["period_ns"], pub_info["per_topic"]
    t_read = time.monotonic()
    counts = {t: 0 for t in TOPICS}
    seen = {t: bytearray(n) for t in TOPICS}
    outside = 0
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in counts]
        for conn, stamp, _data in reader.messages(conns):
            topic = conn.topic
            counts[topic] += 1
            k = (stamp - t0) // period_ns
            if 0 <= k < n and (stamp - t0) % period_ns == 0:
                seen[topic][k] = 1
            else:
                outside += 1
    read_s = time.monotonic() - t_read
    missing = {t: n - sum(seen[t]) for t in TOPICS}
    size = sum(f.stat().st_size for f in bag.glob("*") if f.is_file())
    published = n * len(TOPICS)
    recorded = sum(counts.values())
    print(
        f"recorder exit status {recorder.returncode}; publisher wall {pub_info['wall_s']:.1f} s "
        f"(late samples {pub_info['late_samples']})"
    )
    for t in TOPICS:
        print(f"  {t:32s} published {n:9d}  recorded {counts[t]:9d}  missing {missing[t]:7d}")
    half = [s for s in samples if s[0] >= samples[-1][0] / 2] if samples else []
    warm = [s for s in samples if s[0] >= min(10.0, args.duration / 4)]
    rss_start = warm[0][1] if warm else float("nan")
    rss_max = max(s[1] for s in samples) if samples else float("nan")
    print(
        f"recorder CPU {cpu_rec:.1f} s over {wall_pub:.1f} s ({100 * cpu_rec / max(wall_pub, 1e-9):.0f} % of a core); "
        f"bag {size / 2**20:.1f} MiB ({size / 2**20 / max(wall_pub, 1e-9):.2f} MiB/s written); "
        f"read back {recorded} messages in {read_s:.1f} s ({recorded / max(read_s, 1e-9):.0f} msg/s)"
    )
    print(f"recorder reported messages_lost={reported_lost}; messages outside the expected stamps: {outside}")
    print(
        f"published={published} recorded={recorded} missing={sum(missing.values())} reported_lost={reported_lost} "
        f"rss_start_mib={rss_start:.1f} rss_max_mib={rss_max:.1f} rss_end_mib={rss_end:.1f} "
        f"rss_slope_mib_per_h={slope_per_hour(half):.2f}",
        flush=True,
    )
    rec_log.close()
    if not args.keep and not args.out:
        shutil.rmtree(tmp, ignore_errors=True)
    else:
        print(f"bag kept: {bag}; recorder log {tmp / 'recorder.log'}")
    return 0 if sum(missing.values()) == 0 and recorder.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
