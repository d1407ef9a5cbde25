"""ROS 2 node ``walker_analysis`` (``ros2 run walker_analysis analysis`` / ``walker-analysis``): live gait measures.

Inputs: the sensor topics of the topic contract only (walker/encoders, walker/accelerometer: the inclinometer
is not used, the thesis found it unusable while walking), so a simulated trial, the rig and a replayed bag look
the same. Honours use_sim_time.
Outputs: walker/gait/steps (walker_msgs/GaitStep, one per step), walker/gait/summary (walker_msgs/GaitSummary,
after each step), /diagnostics (health; the chain breaks per reason; how far the analysis has got in sample
time, ``last_sample_stamp_s``, and its lag behind the node clock, ``sample_lag_s``). A thin node: the
computation (validation, heel strikes, the alpha buffer, the gap/fall/time-jump rules, steps, summary) is
:class:`walker_analysis.gait.pipeline.GaitPipeline`, the same object the offline tools run through
:func:`walker_analysis.gait.pipeline.analyze_arrays`.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from typing import Any

import numpy as np

from walker_ros import contract
from walker_ros.node import exit_now, run_node
from walker_ros.qos import to_profile
from walker_ros.stamps import to_seconds, to_stamp

from ..gait.gait_estimation import WalkerGeometry
from ..gait.heel_strike import DetectorConfig, warm_up
from ..gait.pipeline import BREAKS, GAP, GaitPipeline, GaitStats, PipelineConfig
from .analysis_params import SPEC

try:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.exceptions import InvalidParameterValueException
    from rclpy.node import Node
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import String

    from walker_msgs.msg import GaitStep, GaitSummary, TrialEvent
except ImportError as exc:  # pragma: no cover
    raise SystemExit(
        f"walker_analysis.nodes.analysis_node needs ROS 2 (rclpy) and walker_msgs: {exc}. Run `make setup` "
        "and `source .venv/walker_env.sh`, or source your ROS 2 workspace."
    ) from exc

# 10 s of samples queue on the reader side, so a node starved of CPU for a while catches up instead of losing data
SENSOR_QOS = to_profile(contract.SENSOR_QOS, depth=contract.ANALYSIS_QUEUE_DEPTH)
REJECT_HOLD = 10.0  # s (node clock): diagnostics stay WARN this long after the last rejected sample or step


WAITING, LIVE, STALE, FINISHED = "waiting for data", "live", "stale", "finished"


def stream_state(ages: dict[str, float | None], stale_timeout: float, trial_ended: str) -> str:
    """The analysis' input state from the age of each sensor stream (s since its last message, None: never):
    waiting for data (nothing yet), live (some stream fresher than ``stale_timeout``), finished (the streams
    stopped after the trial's finished/fell event, ``trial_ended``), stale (they stopped without one)."""
    if all(age is None for age in ages.values()):
        return WAITING
    if any(age is not None and age <= stale_timeout for age in ages.values()):
        return LIVE
    return FINISHED if trial_ended else STALE


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class _RecentGrowth:
    """Whether a running count grew within the last ``hold`` s of the node clock (diagnostics stay WARN)."""

    def __init__(self, hold: float) -> None:
        self.hold = hold
        self.count = 0
        self.grew_at: float | None = None  # node clock when the count last grew

    def update(self, count: int, now: float) -> bool:
        if count != self.count:
            self.count, self.grew_at = count, now
        return self.grew_at is not None and now - self.grew_at <= self.hold


class GaitAnalysisNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("walker_analysis", **node_kwargs)  # node_kwargs: e.g. context, parameter_overrides
        SPEC.declare(self)  # the table: types, ranges, unknown names refused
        self.geometry = self._geometry()
        self.pipeline = GaitPipeline(self.geometry, self._pipeline_config(), log=self._log)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        latched = to_profile(contract.GAIT_STEPS)
        self.pub_steps = self.create_publisher(GaitStep, contract.GAIT_STEPS.name, latched)
        self.pub_summary = self.create_publisher(
            GaitSummary, contract.GAIT_SUMMARY.name, to_profile(contract.GAIT_SUMMARY)
        )
        self.pub_diag = self.create_publisher(
            DiagnosticArray, contract.DIAGNOSTICS.name, to_profile(contract.DIAGNOSTICS)
        )
        warm_up(self.pipeline.config.detector)  # compiled before subscribing: the first sample is processed at once
        self.create_subscription(JointState, contract.ENCODERS.name, self._on_encoders, SENSOR_QOS)
        self.create_subscription(Imu, contract.ACCELEROMETER.name, self._on_accel, SENSOR_QOS)
        self.create_subscription(
            String, contract.TRIAL_METADATA.name, self._on_metadata, to_profile(contract.TRIAL_METADATA)
        )
        self.create_subscription(TrialEvent, contract.EVENTS.name, self._on_event, to_profile(contract.EVENTS))
        self.trial_ended = ""  # the last finished/fell event's name, "" while a trial runs
        self.last_msg_wall: dict[str, float | None] = {"encoders": None, "accelerometer": None}
        self.latencies: deque[float] = deque(maxlen=10000)  # s, confirming sample received -> step published
        self._rejections = _RecentGrowth(REJECT_HOLD)  # rejected samples and steps
        self._gaps = _RecentGrowth(REJECT_HOLD)  # data gaps (chain breaks)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f"analysing {self.resolve_topic_name(contract.ENCODERS.name)} and "
            f"{self.resolve_topic_name(contract.ACCELEROMETER.name)}; geometry {self.geometry}"
        )

    # --- configuration ----------------------------------------------------------------------
    def _geometry(self, overrides: dict[str, Any] | None = None) -> WalkerGeometry:
        v = lambda n: (overrides or {}).get(n, self.get_parameter(n).value)  # noqa: E731
        name = v("params")
        if name:
            from walker_sim.params import load_params

            return WalkerGeometry.from_params(load_params(name))
        return WalkerGeometry(float(v("leg_length")), float(v("foot_radius")), float(v("foot_offset")))

    def _pipeline_config(self, overrides: dict[str, Any] | None = None) -> PipelineConfig:
        v = lambda n: (overrides or {}).get(n, self.get_parameter(n).value)  # noqa: E731
        f = lambda n: float(v(n))  # noqa: E731
        detector = DetectorConfig(
            threshold_ratio=f("threshold_ratio"),
            level_time_constant=f("level_time_constant"),
            refractory_fraction=f("refractory_fraction"),
            expected_step_period=f("expected_step_period"),
            confirm_window=f("confirm_window"),
            max_gap=f("max_gap"),
        )
        return PipelineConfig(
            detector=detector,
            max_step_period=f("max_step_period"),
            fall_timeout=f("fall_timeout"),
            summary_window=max(1, int(v("summary_window"))),
        )

    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        overrides = {p.name: p.value for p in changes}
        try:
            geometry = self._geometry(overrides)
            config = self._pipeline_config(overrides)
        except (ValueError, Exception) as exc:  # ParameterError is a ValueError
            return SetParametersResult(successful=False, reason=str(exc))
        self.geometry = geometry
        self.pipeline.reconfigure(config, geometry)
        return SetParametersResult(successful=True)

    def _on_metadata(self, msg: String) -> None:
        """A replayed trial carries its walker: take the geometry from the bag's trial metadata."""
        try:
            meta = json.loads(msg.data)
            walker = meta.get("walker_params") or meta.get("walker") or {}  # the recorder's walker_trial/1 key
            if isinstance(walker, dict) and "leg_length" in walker:
                geometry = WalkerGeometry(
                    float(walker["leg_length"]), float(walker["foot_radius"]), float(walker.get("foot_offset", 0.0))
                )
                if geometry != self.geometry:  # logged once per change, not per metadata message
                    self.geometry = geometry
                    self.pipeline.reconfigure(geometry=self.geometry)
                    self.get_logger().info(f"geometry from trial metadata: {self.geometry}")
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            self.get_logger().warning(f"ignoring unreadable trial metadata: {exc}")

    def _on_event(self, msg: Any) -> None:
        if msg.event in ("finished", "fell", "stopped"):
            self.trial_ended = msg.event
        elif msg.event in ("started", "reset", "resumed"):
            self.trial_ended = ""

    def _log(self, level: str, message: str) -> None:
        # one call site per severity: rclpy refuses a call site whose severity changes between calls
        if level == "warn":
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    # --- inputs -----------------------------------------------------------------------------
    def _on_encoders(self, msg: JointState) -> None:
        received = time.perf_counter()
        accepted = self.pipeline.validator.accepted["encoders"]
        steps = self.pipeline.add_encoder_sample(to_seconds(msg.header.stamp), msg.position, msg.name)
        if self.pipeline.validator.accepted["encoders"] != accepted:
            self.last_msg_wall["encoders"] = time.monotonic()
        self._publish(steps, received)

    def _on_accel(self, msg: Imu) -> None:
        received = time.perf_counter()
        a = msg.linear_acceleration
        accepted = self.pipeline.validator.accepted["accelerometer"]
        steps = self.pipeline.add_accel_sample(to_seconds(msg.header.stamp), a.x, a.y, a.z)
        if self.pipeline.validator.accepted["accelerometer"] != accepted:
            self.last_msg_wall["accelerometer"] = time.monotonic()
        self._publish(steps, received)

    # --- outputs ----------------------------------------------------------------------------
    def _publish(self, steps: list[Any], received: float) -> None:
        for step in steps:
            # the pipeline rejects non-finite steps (StepBounds); this is the last guard before the wire
            if not _finite(step.step_period, step.step_length, step.hip_velocity, step.lead_angle, step.trail_angle):
                self.pipeline.rejected["steps: non-finite"] += 1
                continue
            msg = GaitStep(
                heel_strike_time=to_stamp(step.heel_strike_time),
                step_index=step.index,
                stance_leg=step.stance_leg,
                step_period=step.step_period,
                step_length=step.step_length,
                hip_velocity=step.hip_velocity,
                lead_angle=step.lead_angle,
                trail_angle=step.trail_angle,
            )
            msg.header.stamp = msg.heel_strike_time
            msg.header.frame_id = contract.GAIT_STEPS.frame_id
            self.pub_steps.publish(msg)
            self.latencies.append(time.perf_counter() - received)
            stats = self.pipeline.summary(step.index)
            if stats is not None:  # None when the window has already moved past this step
                self._publish_summary(stats, msg.header.stamp)

    def _publish_summary(self, stats: GaitStats, stamp: Any) -> None:
        if not _finite(
            stats.step_period_mean,
            stats.step_period_std,
            stats.step_length_mean,
            stats.step_length_std,
            stats.hip_velocity_mean,
            stats.hip_velocity_std,
            stats.cadence,
        ):
            return
        msg = GaitSummary(
            steps_counted=stats.steps_counted,
            window_steps=stats.window_steps,
            step_period_mean=stats.step_period_mean,
            step_period_std=stats.step_period_std,
            step_length_mean=stats.step_length_mean,
            step_length_std=stats.step_length_std,
            hip_velocity_mean=stats.hip_velocity_mean,
            hip_velocity_std=stats.hip_velocity_std,
            cadence=stats.cadence,
        )
        msg.header.stamp = stamp
        msg.header.frame_id = contract.GAIT_SUMMARY.frame_id
        self.pub_summary.publish(msg)

    # --- health -----------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        stale = float(self.get_parameter("stale_timeout").value)
        level, message = DiagnosticStatus.OK, "walking"
        ages = {k: (None if v is None else now - v) for k, v in self.last_msg_wall.items()}
        missing = [k for k in ("encoders", "accelerometer") if (age := ages[k]) is None or age > stale]
        rejected = self.pipeline.rejected
        recent = self._rejections.update(sum(rejected.values()), now)
        breaks = self.pipeline.breaks
        gap_recent = self._gaps.update(breaks[GAP], now)
        state = stream_state(ages, stale, self.trial_ended)
        if state == WAITING:
            message = "waiting for sensor data"
        elif state == FINISHED:
            message = f"finished: {self.trial_ended}"
        elif state == STALE:
            level, message = DiagnosticStatus.WARN, "stale: no sensor data for over " + f"{stale:g} s"
        elif missing:  # one stream stopped while the other goes on: a sensor or its link failed
            level, message = DiagnosticStatus.ERROR, "signal missing or stale: " + ", ".join(missing)
        elif self.pipeline.fell:
            level, message = DiagnosticStatus.WARN, "walker stopped or fell: no heel strike"
        elif recent or gap_recent:
            level, message = DiagnosticStatus.WARN, "rejected input" if recent else "data gap"
        elif self.pipeline.last_strike_time is None:
            message = "no heel strike yet"
        if recent:  # whatever else is wrong, name every rejection reason with its count (totals)
            message += "; rejected: " + ", ".join(f"{reason} x{n}" for reason, n in sorted(rejected.items()))
        if gap_recent:  # samples lost on the way or the source paused: the steps around a gap are not measured
            message += f"; data gaps x{breaks[GAP]} (no step spans one)"
        lat = np.array(self.latencies) * 1e3 if self.latencies else np.zeros(1)
        status = DiagnosticStatus(
            level=level, name="walker_analysis: gait", hardware_id="walker_analysis", message=message
        )
        status.values = [
            KeyValue(key="state", value=state),
            KeyValue(key="steps", value=str(self.pipeline.steps_counted)),
            KeyValue(key="signal_level_m_s2", value=f"{self.pipeline.signal_level:.3f}"),
            KeyValue(key="latency_p50_ms", value=f"{np.percentile(lat, 50):.3f}"),
            KeyValue(key="latency_p99_ms", value=f"{np.percentile(lat, 99):.3f}"),
        ]
        for k, age in ages.items():
            status.values.append(KeyValue(key=f"{k}_age_s", value="never" if age is None else f"{age:.3f}"))
        # how far the analysis has got in sample time, and how far that is behind the node's clock (a backlog)
        last = self.pipeline.last_accel_time
        status.values.append(KeyValue(key="last_sample_stamp_s", value="never" if last is None else f"{last:.6f}"))
        lag = None if last is None else self.get_clock().now().nanoseconds * 1e-9 - last
        status.values.append(KeyValue(key="sample_lag_s", value="never" if lag is None else f"{lag:.3f}"))
        for reason in BREAKS:
            status.values.append(KeyValue(key="breaks: " + reason, value=str(breaks[reason])))
        for reason, n in sorted(rejected.items()):
            status.values.append(KeyValue(key="rejected: " + reason, value=str(n)))
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)


def main(argv: list[str] | None = None) -> int:
    # bad geometry or parameter file: refuse with the reason (ParameterError is a ValueError)
    return run_node(
        GaitAnalysisNode, "walker_analysis", argv, spec=SPEC, refuse=(ValueError, InvalidParameterValueException)
    )


if __name__ == "__main__":
    exit_now(main())
