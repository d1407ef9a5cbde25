"""``walker-monitor`` / ``ros2 run walker_analysis monitor``: a live console view of a trial.

Shows what the rig (or the simulator) publishes: sample rate, inner-leg angle alpha = encoder1 - encoder2,
acceleration magnitude, inclinometer, the step count and the last step's metrics (from the simulator's
ground truth until the live analysis node publishes its own), and trial events ("walker fell").
Bounded: it exits after ``duration`` seconds of trial time (0 = until a "finished" or "fell" event), then
prints a summary. Exit status 0 when steps were seen and the walker did not fall, 1 otherwise.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from typing import Any

try:
    import rclpy
    import rclpy.executors
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, JointState
    from walker_msgs.msg import GaitStep, Inclination, TrialEvent
except ImportError as exc:  # pragma: no cover
    raise SystemExit(f"walker-monitor needs ROS 2 (rclpy) and walker_msgs: {exc}. Run `make setup` and "
                     "`source .venv/walker_env.sh`, or source your ROS 2 workspace.")

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
EVENT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class ConsoleMonitor(Node):
    def __init__(self) -> None:
        super().__init__("walker_monitor")
        rng = lambda lo, hi: [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]  # noqa: E731
        self.declare_parameter("duration", 0.0, ParameterDescriptor(
            description="trial time to watch, s (0 = until the trial's finished/fell event)", floating_point_range=rng(0.0, 1e7)))
        self.declare_parameter("print_period", 0.5, ParameterDescriptor(
            description="wall time between status lines, s", floating_point_range=rng(0.05, 60.0)))
        self.declare_parameter("startup_timeout", 30.0, ParameterDescriptor(
            description="give up when no sensor data arrives for this long, s", floating_point_range=rng(1.0, 3600.0)))
        self.declare_parameter("steps_topic", "walker/ground_truth/steps", ParameterDescriptor(
            description="per-step gait metrics to show (walker_msgs/GaitStep)"))
        self.duration = float(self.get_parameter("duration").value)
        self.create_subscription(JointState, "walker/encoders", self._on_encoders, SENSOR_QOS)
        self.create_subscription(Imu, "walker/accelerometer", self._on_accel, SENSOR_QOS)
        self.create_subscription(Inclination, "walker/inclinometer", self._on_incl, SENSOR_QOS)
        self.create_subscription(GaitStep, str(self.get_parameter("steps_topic").value), self._on_step, EVENT_QOS)
        self.create_subscription(TrialEvent, "walker/events", self._on_event, EVENT_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.samples = 0
        self.first_stamp: float | None = None
        self.last_stamp: float | None = None
        self.arrivals: deque[float] = deque(maxlen=2000)
        self.alpha = math.nan
        self.accel = math.nan
        self.peak_accel = 0.0
        self.incl = math.nan
        self.steps: list[GaitStep] = []
        self.fell: str | None = None
        self.finished: str | None = None
        self.health = "no diagnostics yet"
        self.started_wall = time.monotonic()
        self.done = False
        self.create_timer(float(self.get_parameter("print_period").value), self._print_status)

    def _on_encoders(self, msg: JointState) -> None:
        t = _seconds(msg.header.stamp)
        if self.first_stamp is None:
            self.first_stamp = t
        self.last_stamp = t
        self.samples += 1
        self.arrivals.append(time.monotonic())
        if len(msg.position) >= 2:
            self.alpha = msg.position[0] - msg.position[1]
        if self.duration > 0 and t - self.first_stamp >= self.duration - 1e-9:
            self.done = True

    def _on_accel(self, msg: Imu) -> None:
        a = msg.linear_acceleration
        self.accel = math.sqrt(a.x * a.x + a.y * a.y + a.z * a.z)
        self.peak_accel = max(self.peak_accel, self.accel)

    def _on_incl(self, msg: Inclination) -> None:
        self.incl = msg.angle

    def _on_step(self, msg: GaitStep) -> None:
        self.steps.append(msg)

    def _on_event(self, msg: TrialEvent) -> None:
        if msg.event == "fell":
            self.fell = msg.detail or "fell"
            print(f"*** WALKER FELL: {self.fell}", flush=True)
            self.done = True
        elif msg.event == "finished":
            self.finished = msg.detail
            if self.duration == 0:
                self.done = True
        elif msg.event in ("started", "reset"):
            print(f"[event] {msg.event}: {msg.detail}", flush=True)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            level = {DiagnosticStatus.OK: "OK", DiagnosticStatus.WARN: "WARN", DiagnosticStatus.ERROR: "ERROR",
                     DiagnosticStatus.STALE: "STALE"}.get(status.level, str(status.level))
            self.health = f"{level} {status.message}"

    def _rate(self) -> float:
        if len(self.arrivals) < 2 or self.arrivals[-1] - self.arrivals[0] <= 0:
            return 0.0
        return (len(self.arrivals) - 1) / (self.arrivals[-1] - self.arrivals[0])

    def _print_status(self) -> None:
        if self.samples == 0:
            if time.monotonic() - self.started_wall > float(self.get_parameter("startup_timeout").value):
                print("no sensor data received: is the simulator or the DAQ running on this ROS_DOMAIN_ID?", flush=True)
                self.done = True
            return
        t = (self.last_stamp or 0.0) - (self.first_stamp or 0.0)
        line = (f"t={t:7.2f} s  rate={self._rate():7.1f} Hz  alpha={math.degrees(self.alpha):7.2f} deg  "
                f"|a|={self.accel:6.1f} m/s^2  incl={math.degrees(self.incl):6.2f} deg  steps={len(self.steps):4d}")
        if self.steps:
            s = self.steps[-1]
            line += f"  last: T={s.step_period:.4f} s L={s.step_length:.4f} m v={s.hip_velocity:.4f} m/s"
        print(line + f"  [{self.health}]", flush=True)

    def summary(self) -> str:
        n = len(self.steps)
        lines = [f"summary: {self.samples} sensor samples, {n} steps"]
        if n:
            tail = self.steps[-min(n, 10):]
            mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
            std = lambda xs: math.sqrt(sum((x - mean(xs)) ** 2 for x in xs) / len(xs))  # noqa: E731
            for name, unit in (("step_period", "s"), ("step_length", "m"), ("hip_velocity", "m/s")):
                values = [getattr(s, name) for s in tail]
                lines.append(f"  {name:13s} {mean(values):.5f} +- {std(values):.5f} {unit} (last {len(tail)} steps)")
        lines.append(f"  peak |acceleration| {self.peak_accel:.1f} m/s^2 (heel strikes)")
        lines.append("  walker FELL: " + self.fell if self.fell else "  walker did not fall")
        return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    rclpy.init(args=argv if argv is not None else sys.argv)
    node = ConsoleMonitor()
    try:
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    node._print_status()
    print(node.summary(), flush=True)
    ok = bool(node.steps) and node.fell is None
    node.destroy_node()
    rclpy.try_shutdown()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
