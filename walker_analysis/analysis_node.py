"""ROS 2 node ``gait_analysis`` (``ros2 run walker_analysis analysis`` / ``walker-analysis``): live gait measures.

Inputs: the sensor topics of the topic contract only (walker/encoders, walker/accelerometer: the inclinometer
is not used, the thesis found it unusable while walking), so a simulated trial, the rig and a replayed bag look
the same. Honours use_sim_time.
Outputs: walker/gait/steps (walker_msgs/GaitStep, one per step), walker/gait/summary (walker_msgs/GaitSummary,
after each step), /diagnostics. The computation is :mod:`walker_analysis.heel_strike` and
:mod:`walker_analysis.gait_estimation`, the same code the offline tools run.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from typing import Any

import numpy as np

from walker_sim.ros_spin import enable_stack_dumps, spin
from walker_sim.ros_time import to_seconds, to_stamp

from .gait_estimation import StepEstimator, WalkerGeometry
from .heel_strike import DetectorConfig, HeelStrikeDetector, warm_up

try:
    import rclpy
    import rclpy.executors
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import String
    from walker_msgs.msg import GaitStep, GaitSummary
except ImportError as exc:  # pragma: no cover
    raise SystemExit(f"walker_analysis.analysis_node needs ROS 2 (rclpy) and walker_msgs: {exc}. Run `make setup` "
                     "and `source .venv/walker_env.sh`, or source your ROS 2 workspace.")

# 5 s of samples queue on the reader side, so a node starved of CPU for a moment catches up instead of losing data
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
STEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
ALPHA_BUFFER = 4000           # encoder samples kept (4 s at 1 kHz) to read alpha at a strike's time


_seconds = to_seconds
_stamp = to_stamp


def _positive(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


class GaitAnalysisNode(Node):
    def __init__(self) -> None:
        super().__init__("gait_analysis")
        d = self.declare_parameter
        d("params", "", ParameterDescriptor(description="walker parameter set for the geometry (e.g. table5_1); "
                                                         "empty = use leg_length/foot_radius/foot_offset"))
        d("leg_length", 0.4143, ParameterDescriptor(description="l, m", floating_point_range=_positive(0.01, 5.0)))
        d("foot_radius", 0.086, ParameterDescriptor(description="rho, m", floating_point_range=_positive(0.001, 5.0)))
        d("foot_offset", 0.0, ParameterDescriptor(description="delta, rad", floating_point_range=_positive(-1.5, 1.5)))
        defaults = DetectorConfig()
        d("threshold_ratio", defaults.threshold_ratio, ParameterDescriptor(
            description="heel-strike candidate when |a| > ratio x running level", floating_point_range=_positive(1.05, 100.0)))
        d("level_time_constant", defaults.level_time_constant, ParameterDescriptor(
            description="running level time constant, s", floating_point_range=_positive(0.01, 100.0)))
        d("refractory_fraction", defaults.refractory_fraction, ParameterDescriptor(
            description="refractory period as a fraction of the expected step period", floating_point_range=_positive(0.01, 0.99)))
        d("expected_step_period", defaults.expected_step_period, ParameterDescriptor(
            description="step period assumed before one is measured, s", floating_point_range=_positive(0.05, 5.0)))
        d("confirm_window", defaults.confirm_window, ParameterDescriptor(
            description="peak confirmation window, s", floating_point_range=_positive(0.001, 0.2)))
        d("max_gap", defaults.max_gap, ParameterDescriptor(
            description="a longer pause in the accelerometer data breaks the step chain, s", floating_point_range=_positive(0.002, 10.0)))
        d("max_step_period", 1.5, ParameterDescriptor(
            description="a longer interval between strikes is no step, s", floating_point_range=_positive(0.1, 10.0)))
        d("fall_timeout", 2.0, ParameterDescriptor(
            description="no heel strike for this long while data arrives = walker stopped or fell, s",
            floating_point_range=_positive(0.1, 100.0)))
        d("stale_timeout", 0.5, ParameterDescriptor(
            description="no sensor message for this long (node clock) = signal missing, s", floating_point_range=_positive(0.01, 100.0)))
        d("summary_window", 10, ParameterDescriptor(description="steps in the running summary"))
        self.geometry = self._geometry()
        self.detector = HeelStrikeDetector(self._detector_config())
        self.estimator = StepEstimator(self.geometry, float(self.get_parameter("max_step_period").value))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.pub_steps = self.create_publisher(GaitStep, "walker/gait/steps", STEP_QOS)
        self.pub_summary = self.create_publisher(GaitSummary, "walker/gait/summary", STEP_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        warm_up(self.detector.config)      # compiled before subscribing: the first sample is processed at once
        self.create_subscription(JointState, "walker/encoders", self._on_encoders, SENSOR_QOS)
        self.create_subscription(Imu, "walker/accelerometer", self._on_accel, SENSOR_QOS)
        self.create_subscription(String, "walker/trial_metadata", self._on_metadata, STEP_QOS)
        self.alpha_t: deque[float] = deque(maxlen=ALPHA_BUFFER)
        self.alpha_v: deque[float] = deque(maxlen=ALPHA_BUFFER)
        self.recent_steps: deque[Any] = deque(maxlen=max(1, int(self.get_parameter("summary_window").value)))
        self.last_accel_t: float | None = None
        self.last_strike_t: float | None = None
        self.last_msg_wall = {"encoders": None, "accelerometer": None}
        self.fell_reported = False
        self.latencies: deque[float] = deque(maxlen=10000)   # s, confirming sample received -> step published
        self.create_timer(1.0, self._publish_diagnostics)

    # --- configuration ----------------------------------------------------------------------
    def _geometry(self, overrides: dict[str, Any] | None = None) -> WalkerGeometry:
        v = lambda n: (overrides or {}).get(n, self.get_parameter(n).value)  # noqa: E731
        name = v("params")
        if name:
            from walker_sim.params import load_params
            return WalkerGeometry.from_params(load_params(name))
        return WalkerGeometry(float(v("leg_length")), float(v("foot_radius")), float(v("foot_offset")))

    def _detector_config(self, overrides: dict[str, Any] | None = None) -> DetectorConfig:
        v = lambda n: float((overrides or {}).get(n, self.get_parameter(n).value))  # noqa: E731
        return DetectorConfig(threshold_ratio=v("threshold_ratio"), level_time_constant=v("level_time_constant"),
                              refractory_fraction=v("refractory_fraction"), expected_step_period=v("expected_step_period"),
                              confirm_window=v("confirm_window"), max_gap=v("max_gap"))

    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        overrides = {p.name: p.value for p in changes}
        try:
            geometry = self._geometry(overrides)
            config = self._detector_config(overrides)
        except (ValueError, Exception) as exc:  # ParameterError is a ValueError
            return SetParametersResult(successful=False, reason=str(exc))
        self.geometry = geometry
        self.estimator.geometry = geometry
        self.detector.config = config
        self.detector._cfg = config.as_array()
        return SetParametersResult(successful=True)

    def _on_metadata(self, msg: String) -> None:
        """A replayed trial carries its walker: take the geometry from the bag's trial metadata."""
        import json
        try:
            meta = json.loads(msg.data)
            walker = meta.get("walker_params") or meta.get("walker") or {}   # the recorder's walker_trial/1 key
            if isinstance(walker, dict) and "leg_length" in walker:
                self.geometry = WalkerGeometry(float(walker["leg_length"]), float(walker["foot_radius"]),
                                               float(walker.get("foot_offset", 0.0)))
                self.estimator.geometry = self.geometry
                self.get_logger().info(f"geometry from trial metadata: {self.geometry}")
        except (ValueError, TypeError, KeyError) as exc:
            self.get_logger().warning(f"ignoring unreadable trial metadata: {exc}")

    # --- inputs -----------------------------------------------------------------------------
    def _on_encoders(self, msg: JointState) -> None:
        self.last_msg_wall["encoders"] = time.monotonic()
        if len(msg.position) >= 2:
            self.alpha_t.append(_seconds(msg.header.stamp))
            self.alpha_v.append(msg.position[0] - msg.position[1])

    def _on_accel(self, msg: Imu) -> None:
        received = time.perf_counter()
        self.last_msg_wall["accelerometer"] = time.monotonic()
        t = _seconds(msg.header.stamp)
        a = msg.linear_acceleration
        if self.last_accel_t is not None and t - self.last_accel_t > self.detector.config.max_gap:
            self.estimator.break_chain()        # a pause: no step spans it
        if self.last_accel_t is not None and t < self.last_accel_t - 1.0:
            self._restart("time jumped back (bag looped or trial restarted)")
        self.last_accel_t = t
        events = self.detector.feed(np.array([t]), np.array([math.sqrt(a.x * a.x + a.y * a.y + a.z * a.z)]))
        for row in events:
            self._on_strike(float(row[0]), received)
        if self.last_strike_t is not None and t - self.last_strike_t > float(self.get_parameter("fall_timeout").value):
            if not self.fell_reported:
                self.fell_reported = True
                self.get_logger().warning(f"walker stopped or fell: no heel strike for "
                                          f"{t - self.last_strike_t:.2f} s")
                self.estimator.break_chain()
                self.detector.restart_timing()

    def _restart(self, why: str) -> None:
        self.get_logger().info(f"restarting the analysis: {why}")
        self.detector.reset()
        self.estimator.break_chain()
        self.alpha_t.clear()
        self.alpha_v.clear()
        self.last_strike_t = None

    def _alpha_at(self, t: float) -> float | None:
        if len(self.alpha_t) < 2 or t < self.alpha_t[0] or t > self.alpha_t[-1] + 0.005:
            return None
        times = np.fromiter(self.alpha_t, dtype=np.float64, count=len(self.alpha_t))
        k = int(np.searchsorted(times, t))
        k = min(max(k, 1), times.size - 1)
        t0, t1 = times[k - 1], times[k]
        a0, a1 = self.alpha_v[k - 1], self.alpha_v[k]
        return a0 if t1 == t0 else a0 + (a1 - a0) * (t - t0) / (t1 - t0)

    def _on_strike(self, t0: float, received: float) -> None:
        self.last_strike_t = t0
        self.fell_reported = False
        alpha = self._alpha_at(t0)
        if alpha is None:
            self.estimator.break_chain()
            return
        step = self.estimator.on_heel_strike(t0, alpha)
        if step is None:
            return
        msg = GaitStep(heel_strike_time=_stamp(step.heel_strike_time), step_index=step.index,
                       stance_leg=step.stance_leg, step_period=step.step_period, step_length=step.step_length,
                       hip_velocity=step.hip_velocity, lead_angle=step.lead_angle, trail_angle=step.trail_angle)
        msg.header.stamp = msg.heel_strike_time
        msg.header.frame_id = "ramp"
        self.pub_steps.publish(msg)
        self.latencies.append(time.perf_counter() - received)
        self.recent_steps.append(step)
        self._publish_summary(msg.header.stamp)

    def _publish_summary(self, stamp: Any) -> None:
        steps = list(self.recent_steps)
        periods = np.array([s.step_period for s in steps])
        lengths = np.array([s.step_length for s in steps])
        velocities = np.array([s.hip_velocity for s in steps])
        msg = GaitSummary(steps_counted=self.estimator.steps_counted, window_steps=len(steps),
                          step_period_mean=float(periods.mean()), step_period_std=float(periods.std()),
                          step_length_mean=float(lengths.mean()), step_length_std=float(lengths.std()),
                          hip_velocity_mean=float(velocities.mean()), hip_velocity_std=float(velocities.std()),
                          cadence=float(60.0 / periods.mean()))
        msg.header.stamp = stamp
        msg.header.frame_id = "ramp"
        self.pub_summary.publish(msg)

    # --- health -----------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        stale = float(self.get_parameter("stale_timeout").value)
        level, message = DiagnosticStatus.OK, "walking"
        ages = {k: (None if v is None else now - v) for k, v in self.last_msg_wall.items()}
        missing = [k for k in ("encoders", "accelerometer") if ages[k] is None or ages[k] > stale]
        if all(ages[k] is None for k in ages):
            level, message = DiagnosticStatus.WARN, "waiting for sensor data"
        elif missing:
            level, message = DiagnosticStatus.ERROR, "signal missing or stale: " + ", ".join(missing)
        elif self.fell_reported:
            level, message = DiagnosticStatus.WARN, "walker stopped or fell: no heel strike"
        elif self.last_strike_t is None:
            message = "no heel strike yet"
        lat = np.array(self.latencies) * 1e3 if self.latencies else np.zeros(1)
        status = DiagnosticStatus(level=level, name="walker_analysis: gait", hardware_id="gait_analysis",
                                  message=message)
        status.values = [KeyValue(key="steps", value=str(self.estimator.steps_counted)),
                         KeyValue(key="signal_level_m_s2", value=f"{self.detector.level:.3f}"),
                         KeyValue(key="latency_p50_ms", value=f"{np.percentile(lat, 50):.3f}"),
                         KeyValue(key="latency_p99_ms", value=f"{np.percentile(lat, 99):.3f}")]
        for k, age in ages.items():
            status.values.append(KeyValue(key=f"{k}_age_s", value="never" if age is None else f"{age:.3f}"))
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)


def main(argv: list[str] | None = None) -> int:
    enable_stack_dumps()
    rclpy.init(args=argv if argv is not None else sys.argv)
    try:
        node = GaitAnalysisNode()
    except Exception as exc:  # bad geometry or parameter file: refuse with the reason
        from rclpy.exceptions import InvalidParameterValueException
        if not isinstance(exc, (ValueError, InvalidParameterValueException)):
            raise
        rclpy.logging.get_logger("gait_analysis").fatal(f"refusing to start: {exc}")
        rclpy.try_shutdown()
        return 2
    try:
        spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
