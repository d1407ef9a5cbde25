"""ROS 2 node ``sim`` (``ros2 run walker_sim sim`` / ``walker-sim``): the walker model behind the rig's topics.

A thin node: the simulation loop (chunks, sensors, pacing, finish summary) is the ROS-free
:class:`walker_sim.trial_runner.TrialRunner`, run in a worker thread; this node is its sink (samples, steps
and events as messages, stamped trial origin + simulated time), and owns the parameters, the reset service,
/clock and /diagnostics. Topic names, types and QoS: :mod:`walker_ros.contract`; README.md, "Topic contract".
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from walker_ros import contract
from walker_ros.contract import event_detail
from walker_ros.node import exit_now, run_node, wait_for_delivery, wait_for_subscribers
from walker_ros.params import ParameterProblem, is_unset
from walker_ros.qos import to_profile
from walker_ros.stamps import to_stamp
from walker_sim.gait_start import trial_start
from walker_sim.impact_model import IMPACT_VARIANTS
from walker_sim.nodes.sim_params import SPEC
from walker_sim.params import ARRAY_FIELDS, ParameterError, check_model_state, load_params
from walker_sim.sensors import STANDARD_GRAVITY, SensorConfig
from walker_sim.simulation import MODELS
from walker_sim.trial_runner import ERROR, TrialRunner, TrialSettings

try:  # ROS is optional for the rest of the package; this module needs it.
    import rclpy
    import rclpy.executors
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
        ParameterUninitializedException,
    )
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    from walker_msgs.msg import GaitStep, Inclination, ModelState, TrialEvent
    from walker_msgs.srv import ResetSimulation
except ImportError as exc:  # pragma: no cover - exercised only without the ROS set-up
    raise SystemExit(
        f"walker_sim.nodes.sim_node needs ROS 2 (rclpy) and walker_msgs: {exc}. "
        "Run `make setup` and `source .venv/walker_env.sh`, or source your ROS 2 workspace."
    ) from exc

SENSOR_QOS = to_profile(contract.SENSOR_QOS)
EVENT_QOS = to_profile(contract.EVENT_QOS)


class SimNode(Node):
    stopped_by_signal: bool  # set by walker_ros.node.run_node

    def __init__(self) -> None:
        super().__init__("walker_sim")
        SPEC.declare(self)  # the table: types, ranges, unknown names refused; unset -> NaN / []
        self._trial_starts: dict[tuple, Any] = {}  # walkers' own-gait starts, for resets and parameter changes
        settings = self._read_config()  # raises ParameterError on bad input
        self.pub_encoders = self.create_publisher(JointState, contract.ENCODERS.name, SENSOR_QOS)
        self.pub_accel = self.create_publisher(Imu, contract.ACCELEROMETER.name, SENSOR_QOS)
        self.pub_incl = self.create_publisher(Inclination, contract.INCLINOMETER.name, SENSOR_QOS)
        self.pub_state = self.create_publisher(ModelState, contract.GROUND_TRUTH_STATE.name, SENSOR_QOS)
        self.pub_steps = self.create_publisher(GaitStep, contract.GROUND_TRUTH_STEPS.name, EVENT_QOS)
        self.pub_events = self.create_publisher(TrialEvent, contract.EVENTS.name, EVENT_QOS)
        self.pub_diag = self.create_publisher(
            DiagnosticArray, contract.DIAGNOSTICS.name, to_profile(contract.DIAGNOSTICS)
        )
        self.pub_clock = self.create_publisher(Clock, contract.CLOCK.name, to_profile(contract.CLOCK))
        self.create_service(ResetSimulation, contract.RESET.name, self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._stop = threading.Event()
        self._start_wall = time.monotonic()
        self._trial_stamp = 0.0
        self._publish_ground_truth = bool(self.get_parameter("publish_ground_truth").value)
        # events of the first trial before its clock starts (the started event, while waiting for subscribers):
        # published once it starts, stamped like its first sample
        self._held_events: list[tuple[str, str, float, dict[str, Any]]] | None = []
        self.runner = TrialRunner(
            settings,
            self,
            real_time=bool(self.get_parameter("real_time").value),
            rate_factor=float(self.get_parameter("rate_factor").value),
            duration=float(self.get_parameter("duration").value),
        )
        self.create_timer(1.0, self._publish_diagnostics)
        self._worker = threading.Thread(target=self._run, name="walker_sim_worker", daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"simulating {settings.params.name} with the {settings.model} model at "
            f"{settings.sample_rate:g} Hz" + (f" for {self.runner.duration:g} s" if self.runner.duration > 0 else "")
        )

    @property
    def trial_over(self) -> bool:
        """A trial of finite duration has ended (finished or fell) and the node is to exit (exit_on_end)."""
        runner = self.runner
        return (
            runner.duration > 0
            and runner.ended
            and runner._reset_request is None
            and bool(self.get_parameter("exit_on_end").value)
        )

    # --- parameters -------------------------------------------------------------------------
    def _value(self, name: str, overrides: dict[str, Any] | None = None) -> Any:
        if overrides and name in overrides:
            return overrides[name]
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:  # initial_state left unset: the parameter set's default
            return None

    def _read_config(self, overrides: dict[str, Any] | None = None) -> TrialSettings:
        v = lambda name: self._value(name, overrides)  # noqa: E731
        overrides_si = {}
        for name in ARRAY_FIELDS:
            value = v(f"walker.{name}")
            if not is_unset(value):  # NaN: unset, the parameter set's value
                overrides_si[name] = float(value)
        params = load_params(v("params"), **overrides_si)
        model = v("model")
        if model not in MODELS:
            raise ParameterError("model", f"must be one of {', '.join(MODELS)}, got {model!r}")
        variant = v("impact_variant")
        if variant not in IMPACT_VARIANTS:
            raise ParameterError("impact_variant", f"must be one of {', '.join(IMPACT_VARIANTS)}, got {variant!r}")
        raw_state = list(v("initial_state") or [])
        support, source = None, "the initial_state parameter"
        if raw_state:
            state = check_model_state(raw_state, model, "initial_state")
        else:  # the parameter set's own gait (or its own initial state)
            start = trial_start(params, model, overridden=bool(overrides_si), cache=self._trial_starts)
            state, support, source = start.state, start.support, start.source
        seed = int(v("seed"))
        sensors = SensorConfig(
            encoder_counts_per_rev=int(v("encoder_counts_per_rev")),
            accel_noise_std=float(v("accel_noise_std")),
            accel_range=float(v("accel_range_g")) * STANDARD_GRAVITY,
            accel_mount_distance=float(v("accel_mount_distance")),
            inclinometer_noise_std=math.radians(float(v("inclinometer_noise_std_deg"))),
            seed=None if seed < 0 else seed,
        )
        return TrialSettings(
            params,
            model,
            variant,
            state,
            float(v("sample_rate")),
            sensors,
            heel_strike_timeout=float(v("heel_strike_timeout")),
            initial_support=support,
            initial_state_source=source,
        )

    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        overrides = {p.name: p.value for p in changes}
        try:
            config = self._read_config(overrides)
        except (ParameterError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        structural = (
            {"params", "model", "impact_variant", "initial_state", "sample_rate"}
            | {f"walker.{n}" for n in ARRAY_FIELDS}
        ) & overrides.keys()
        runner = self.runner
        if "real_time" in overrides:
            runner.real_time = bool(overrides["real_time"])
        if "rate_factor" in overrides:
            runner.rate_factor = float(overrides["rate_factor"])
        if "duration" in overrides:
            runner.duration = float(overrides["duration"])
        if "publish_ground_truth" in overrides:
            self._publish_ground_truth = bool(overrides["publish_ground_truth"])
        if structural:
            self.get_logger().info(
                f"{', '.join(sorted(structural))} changed: takes effect at the next reset (service walker/reset)"
            )
        else:
            runner.set_sensors(config.sensors)
        return SetParametersResult(successful=True)

    # --- the runner's sink ------------------------------------------------------------------
    def begin(self, runner: TrialRunner) -> None:
        """The trial's stamps start now: ROS time in real-time mode, else simulated time from 0."""
        self._trial_stamp = self.get_clock().now().nanoseconds * 1e-9 if runner.real_time else 0.0

    def event(self, name: str, message: str, t_sim: float, **fields: Any) -> None:
        if self._held_events is not None:
            self._held_events.append((name, message, t_sim, fields))
            return
        # detail on the wire: JSON {"message": message, **fields} (walker_ros.contract), never text to parse back
        msg = TrialEvent(
            event=name,
            detail=event_detail(message, **fields),
            step_index=len(self.runner.sim.steps) if hasattr(self, "runner") else 0,
        )
        msg.header.stamp = to_stamp(self._to_stamp(t_sim))
        msg.header.frame_id = contract.EVENTS.frame_id
        self.pub_events.publish(msg)
        # (rclpy refuses one call site logging at two severities: keep the two calls on separate lines)
        if name == "fell":
            self.get_logger().error(f"{name}: {message}")
        else:
            self.get_logger().info(f"{name}: {message}")

    def _to_stamp(self, t_sim: float) -> float:
        return self._trial_stamp + t_sim

    def _on_reset(self, request: Any, response: Any) -> Any:
        # empty initial_state: the node's initial_state parameter (if set), else the parameter set's default;
        # empty model: keep the model running now
        overrides: dict[str, Any] = {"model": request.model or self.runner.settings.model}
        if len(request.initial_state):
            overrides["initial_state"] = list(request.initial_state)
        try:
            config = self._read_config(overrides)
        except (ParameterError, ValueError) as exc:
            response.success = False
            response.message = str(exc)
            return response
        self.runner.request_reset(config)
        response.success = True
        response.message = f"reset to model {config.model}, parameters {config.params.name}"
        return response

    # --- worker -----------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._wait_for_subscribers()
            self.runner.begin()  # the trial's clock starts now
            held, self._held_events = self._held_events or [], None
            for name, message, t_sim, fields in held:
                self.event(name, message, t_sim, **fields)
            self.runner.run(self._stop)
        except Exception as exc:  # a bug must not leave a silent zombie node
            if self._stop.is_set() or not rclpy.ok():
                return  # shutting down (SIGINT): publishers die with the context, not an error
            self.runner.status, self.runner.status_level = f"internal error: {exc}", ERROR
            self.get_logger().error(f"simulation worker failed: {exc!r}")

    def _wait_for_subscribers(self) -> None:
        wanted = int(self.get_parameter("wait_for_subscribers").value)
        if wanted <= 0:
            return
        timeout_s = float(self.get_parameter("wait_timeout").value)
        came = wait_for_subscribers((self.pub_encoders, self.pub_accel), wanted, timeout_s, self._stop)
        if not came and not self._stop.is_set():
            self.get_logger().warning(f"starting without the {wanted} subscriber(s) waited for")

    def sample(self, row: np.ndarray, readings: dict[str, np.ndarray], i: int) -> None:
        runner = self.runner
        st = to_stamp(self._to_stamp(float(row[0])))
        if not runner.real_time:
            self.pub_clock.publish(Clock(clock=st))
        enc = JointState(name=["leg1", "leg2"], position=[float(a) for a in readings["encoder_angles"][i]])
        enc.header.stamp = st
        enc.header.frame_id = contract.ENCODERS.frame_id
        self.pub_encoders.publish(enc)
        sensors = runner.sensors.config
        imu = Imu()
        imu.header.stamp = st
        imu.header.frame_id = contract.ACCELEROMETER.frame_id
        f = readings["specific_force"][i]
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = (
            float(f[0]),
            float(f[1]),
            float(f[2]),
        )
        var = sensors.accel_noise_std**2
        imu.linear_acceleration_covariance = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var]
        imu.orientation_covariance[0] = -1.0  # REP 145: not measured
        imu.angular_velocity_covariance[0] = -1.0
        self.pub_accel.publish(imu)
        incl = Inclination(angle=float(readings["inclination"][i]), angle_variance=sensors.inclinometer_noise_std**2)
        incl.header.stamp = st
        incl.header.frame_id = contract.INCLINOMETER.frame_id
        self.pub_incl.publish(incl)
        if self._publish_ground_truth:
            n1, n2, f1, f2 = runner.sim.contact_forces(row)
            ms = ModelState(
                model=runner.settings.model,
                x_hip=float(row[1]),
                y_hip=float(row[2]),
                theta1=float(row[3]),
                theta2=float(row[4]),
                x_hip_dot=float(row[5]),
                y_hip_dot=float(row[6]),
                theta1_dot=float(row[7]),
                theta2_dot=float(row[8]),
                z1=float(row[9]),
                z2=float(row[10]),
                normal_force=[float(n1), float(n2)],
                friction_force=[float(f1), float(f2)],
                stance_leg=int(row[11]) + 1,
                double_support=bool(row[12] > 0.5),
            )
            ms.header.stamp = st
            ms.header.frame_id = contract.GROUND_TRUTH_STATE.frame_id
            self.pub_state.publish(ms)

    def step(self, step: Any) -> None:
        msg = GaitStep(
            heel_strike_time=to_stamp(self._to_stamp(step.heel_strike_time)),
            step_index=step.index,
            stance_leg=step.stance_leg,
            step_period=step.step_period,
            step_length=step.step_length,
            hip_velocity=step.hip_velocity,
            lead_angle=step.lead_angle,
            trail_angle=step.trail_angle,
        )
        msg.header.stamp = msg.heel_strike_time
        msg.header.frame_id = contract.GROUND_TRUTH_STEPS.frame_id
        self.pub_steps.publish(msg)

    # --- health -----------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        runner = self.runner
        elapsed = max(1e-9, time.monotonic() - self._start_wall)
        level = DiagnosticStatus.ERROR if runner.status_level == ERROR else DiagnosticStatus.OK
        status = DiagnosticStatus(
            level=level, name="walker_sim: simulation", hardware_id="walker_sim", message=runner.status
        )
        status.values = [
            KeyValue(key="simulated_time_s", value=f"{runner.sim.time:.3f}"),
            KeyValue(key="steps", value=str(len(runner.sim.steps))),
            KeyValue(key="samples_published", value=str(runner.published)),
            KeyValue(key="mean_sample_rate_hz", value=f"{runner.published / elapsed:.1f}"),
            KeyValue(key="model", value=runner.settings.model),
            KeyValue(key="params", value=runner.settings.params.name),
        ]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)

    def shutdown(self) -> None:
        self._stop.set()
        self._worker.join(timeout=2.0)


def _finish(node: SimNode) -> int:
    """After a finite trial ended (exit_on_end): the last diagnostics, and the reliable subscribers get the
    last samples, steps and events before the node goes."""
    if node.stopped_by_signal:
        return 0
    node._stop.set()
    node._publish_diagnostics()
    wait_for_delivery(
        (
            node.pub_events,
            node.pub_diag,
            node.pub_steps,
            node.pub_encoders,
            node.pub_accel,
            node.pub_incl,
            node.pub_state,
        )
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_node(
        SimNode,
        "walker_sim",
        argv,
        spec=SPEC,
        refuse=(ParameterError, ParameterProblem, InvalidParameterValueException, InvalidParameterTypeException),
        until=lambda node: node.trial_over,
        finish=_finish,
    )


if __name__ == "__main__":
    exit_now(main())
