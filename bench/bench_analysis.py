"""Benchmark of the gait analysis (the live gait analysis node).

1. Offline throughput: the live node's detector + estimator over a 1-hour 1 kHz trial (simulated, with the
   rig's sensor noise), compared in the same run with a plain-Python loop over the same samples (baseline).
   Goal: <= 20 s for the hour.
2. Live: the analysis node as its own process fed at 1 kHz over DDS (encoders + accelerometer) by this script
   for --live-seconds; reports the node's CPU use (share of one core, from /proc) and the latency from the
   arrival of the sample that confirms a heel strike to the publication of that step's metrics (p50/p99,
   measured inside the node and read from its /diagnostics). Goal p99 <= 5 ms.
3. The monitor figure: time per redraw of a 5 s window (goal: well under 100 ms for >= 10 Hz).

    python bench/bench_analysis.py [--hours 1.0] [--live-seconds 20] [--skip-live]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from typing import Any

from walker_analysis.gait import DetectorConfig, WalkerGeometry, acceleration_magnitude, analyze_arrays
from walker_ros import contract as C
from walker_sim.params import load_params
from walker_sim.sensors import SensorConfig, SensorModel
from walker_sim.simulation import simulate


def sensor_trial(seconds: float):
    p = load_params("table5_1")
    r = simulate(p, "hunt_crossley", seconds, sample_rate=1000)
    assert r.samples is not None  # sample_rate given
    out = SensorModel(SensorConfig(seed=11), p.ramp_angle, p.gravity, 1e-3).read(r.samples)
    return p, r, r.samples[:, 0], out["encoder_angles"], out["specific_force"]


def python_baseline(t, magnitude, cfg: DetectorConfig) -> int:
    """The same threshold/refractory/confirmation logic in plain Python (no onset fit): the baseline."""
    level, n_level, in_cand, peak_v, peak_t, refract, count = 0.0, 0, False, 0.0, 0.0, -1e300, 0
    for ti, s in zip(t.tolist(), magnitude.tolist()):
        if n_level < 20:
            level = (level * n_level + s) / (n_level + 1)
            n_level += 1
            continue
        if in_cand:
            if s > peak_v:
                peak_v, peak_t = s, ti
            elif ti - peak_t >= cfg.confirm_window:
                count += 1
                refract = peak_t + cfg.refractory_fraction * cfg.expected_step_period
                in_cand = False
            continue
        if s > cfg.threshold_ratio * level and ti >= refract:
            in_cand, peak_v, peak_t = True, s, ti
            continue
        level += (1.0 - math.exp(-1e-3 / cfg.level_time_constant)) * (s - level)
    return count


def offline(hours: float) -> None:
    seconds = hours * 3600.0
    start = time.perf_counter()
    p, r, t, enc, acc = sensor_trial(seconds)
    print(
        f"offline: simulated {seconds:.0f} s of walking with sensors in {time.perf_counter() - start:.1f} s "
        f"({t.size} samples, {len(r.steps)} true steps)"
    )
    geometry = WalkerGeometry.from_params(p)
    analyze_arrays(t[:5000], enc[:5000], t[:5000], acc[:5000], geometry)  # compile outside the timing
    start = time.perf_counter()
    result = analyze_arrays(t, enc, t, acc, geometry)
    wall = time.perf_counter() - start
    base_n = min(t.size, 600_000)
    start = time.perf_counter()
    python_baseline(t[:base_n], acceleration_magnitude(acc[:base_n]), DetectorConfig())
    base_wall = (time.perf_counter() - start) * t.size / base_n
    print(
        f"offline: analysis of the {hours:g} h trial: {wall:.2f} s ({t.size / wall / 1e6:.2f} M samples/s), "
        f"{len(result.steps)} steps found of {len(r.steps)}; plain-Python detector loop (baseline, extrapolated "
        f"from {base_n} samples): {base_wall:.1f} s -> speedup {base_wall / wall:.1f}x; goal <= 20 s per hour: "
        f"{'OK' if wall / hours <= 20 else 'MISSED'}"
    )


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def live(seconds: float) -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, JointState

    from walker_msgs.msg import GaitStep

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "93")
    p, r, t, enc, acc = sensor_trial(seconds + 2.0)
    node_proc = subprocess.Popen(
        [sys.executable, "-m", "walker_analysis.nodes.analysis_node", "--ros-args", "-p", "params:=table5_1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    rclpy.init()
    node = rclpy.create_node("bench_feeder")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pub_enc = node.create_publisher(JointState, C.ENCODERS.name, qos)
    pub_acc = node.create_publisher(Imu, C.ACCELEROMETER.name, qos)
    steps: list[Any] = []
    diags: list[Any] = []
    node.create_subscription(GaitStep, C.GAIT_STEPS.name, lambda m: steps.append(m), 100)
    node.create_subscription(
        DiagnosticArray,
        C.DIAGNOSTICS.name,
        lambda m: diags.extend(s for s in m.status if s.name == "walker_analysis: gait"),
        10,
    )
    deadline = time.monotonic() + 15
    while (
        pub_acc.get_subscription_count() == 0 or pub_enc.get_subscription_count() == 0
    ) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(1.0)
    cpu0, wall0 = _cpu_seconds(node_proc.pid), time.monotonic()
    base = node.get_clock().now().nanoseconds * 1e-9
    n = int(seconds * 1000)
    for k in range(n):
        due = wall0 + t[k]
        while time.monotonic() < due:
            rclpy.spin_once(node, timeout_sec=0.0)
        stamp_s = base + t[k]
        sec = int(stamp_s)
        m = JointState(name=["leg1", "leg2"], position=[float(enc[k, 0]), float(enc[k, 1])])
        m.header.stamp.sec, m.header.stamp.nanosec = sec, int((stamp_s - sec) * 1e9)
        pub_enc.publish(m)
        a = Imu()
        a.header.stamp = m.header.stamp
        a.linear_acceleration.x, a.linear_acceleration.y, a.linear_acceleration.z = map(float, acc[k])
        pub_acc.publish(a)
    wall = time.monotonic() - wall0
    cpu = _cpu_seconds(node_proc.pid) - cpu0
    end = time.monotonic() + 2.5
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    node_proc.terminate()
    node_proc.wait(10)
    true_steps = sum(1 for s in r.steps if s.heel_strike_time < seconds - 0.05)
    values = {kv.key: kv.value for kv in diags[-1].values} if diags else {}
    print(
        f"live: fed {n} samples/topic at 1 kHz for {wall:.1f} s; analysis node CPU {100 * cpu / wall:.1f} % of one "
        f"core; {len(steps)} steps published (truth {true_steps}); latency confirming sample -> step published: "
        f"p50 {values.get('latency_p50_ms', '?')} ms, p99 {values.get('latency_p99_ms', '?')} ms (goal p99 <= 5 ms)"
    )
    node.destroy_node()
    rclpy.shutdown()


def figure() -> None:
    import matplotlib

    matplotlib.use("Agg")
    from walker_analysis.nodes.monitor_plot import MonitorData, MonitorFigure

    p, r, t, enc, acc = sensor_trial(8.0)
    fig = MonitorFigure(window=5.0)
    data = MonitorData(
        times=t,
        alpha=enc[:, 0] - enc[:, 1],
        accel=acceleration_magnitude(acc),
        strike_times=[h.time for h in r.heel_strikes],
    )
    fig.update(data)
    fig.fig.canvas.draw()
    start = time.perf_counter()
    for _ in range(5):
        fig.update(data)
        fig.fig.canvas.draw()
    full = (time.perf_counter() - start) / 5
    start = time.perf_counter()
    for k in range(40):  # the live path: new samples each frame, blitted
        shift = 100 * (k + 1)
        fig.update(
            MonitorData(
                times=t[:-shift] if shift else t,
                alpha=(enc[:, 0] - enc[:, 1])[:-shift],
                accel=acceleration_magnitude(acc)[:-shift],
                strike_times=data.strike_times,
            )
        )
        fig.draw()
    blit = (time.perf_counter() - start) / 40
    print(
        f"monitor figure (Agg, 5 s window at 1 kHz): full redraw {full * 1e3:.0f} ms (baseline), blitted frame "
        f"{blit * 1e3:.1f} ms -> up to {1 / blit:.0f} Hz (goal >= 10 Hz)"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--live-seconds", type=float, default=20.0)
    ap.add_argument("--skip-live", action="store_true")
    args = ap.parse_args()
    offline(args.hours)
    figure()
    if not args.skip_live:
        live(args.live_seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
