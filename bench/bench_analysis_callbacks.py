"""CPU per sensor message of the live analysis node's callbacks (no DDS: the subscription callbacks are called
directly with messages, the publishers replaced by a counter).

  python bench/bench_analysis_callbacks.py [--seconds 30]

Works against this tree (walker_analysis.nodes.analysis_node) and against an older checkout
(walker_analysis.analysis_node, e.g. ``PYTHONPATH=<worktree> python bench/bench_analysis_callbacks.py``), so
the node before and after a change can be compared on the same machine in the same session. Last line:
``us_per_message=... steps=...`` (one message = one JointState or one Imu).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "95")
    import rclpy
    from builtin_interfaces.msg import Time
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Imu, JointState

    from walker_sim.params import load_params
    from walker_sim.sensors import SensorConfig, SensorModel
    from walker_sim.simulation import simulate

    try:
        from walker_analysis.nodes.analysis_node import GaitAnalysisNode
    except ImportError:  # a checkout without the nodes/ folder
        from walker_analysis.analysis_node import GaitAnalysisNode  # type: ignore[no-redef]  # the older layout

    p = load_params("table5_1")
    r = simulate(p, "hunt_crossley", args.seconds, sample_rate=1000)
    assert r.samples is not None  # sample_rate given
    out = SensorModel(SensorConfig(seed=0), p.ramp_angle, p.gravity, 1e-3).read(r.samples)
    t, enc, acc = r.samples[:, 0] + 1000.0, out["encoder_angles"], out["specific_force"]
    msgs = []
    for k in range(t.size):
        sec, ns = divmod(int(round(t[k] * 1e9)), 10**9)
        m = JointState(name=["leg1", "leg2"], position=[float(enc[k, 0]), float(enc[k, 1])])
        m.header.stamp = Time(sec=sec, nanosec=ns)
        a = Imu()
        a.header.stamp = Time(sec=sec, nanosec=ns)
        a.linear_acceleration.x, a.linear_acceleration.y, a.linear_acceleration.z = (float(v) for v in acc[k])
        msgs.append((m, a))
    rclpy.init()
    try:
        node = GaitAnalysisNode()
        node.set_parameters([Parameter("params", value="table5_1")])
        steps: list[Any] = []
        node.pub_steps.publish = steps.append  # type: ignore[method-assign, assignment]  # this instance's only
        node.pub_summary.publish = lambda msg: None  # type: ignore[method-assign]  # this instance's only
        for m, a in msgs[:2000]:  # warm-up (compiled code, caches)
            node._on_encoders(m)
            node._on_accel(a)
        c0, w0 = time.process_time(), time.perf_counter()
        for m, a in msgs[2000:]:
            node._on_encoders(m)
            node._on_accel(a)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    n = 2 * (len(msgs) - 2000)
    print(
        f"{n} messages ({args.seconds:g} s at 1 kHz, two topics): {1e6 * cpu / n:.1f} us CPU per message "
        f"({1e6 * wall / n:.1f} us wall); {len(steps)} steps (truth {len(r.steps)})"
    )
    print(f"us_per_message={1e6 * cpu / n:.1f} steps={len(steps)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
