"""ROS 2 node ``sim`` (``ros2 run walker_sim sim`` / ``walker-sim``): the walker model behind the rig's topics.

A thin node around :class:`walker_sim.simulation.Simulator` and :class:`walker_sim.sensors.SensorModel`:
a worker thread integrates the model in chunks and publishes each sample at its time (real-time pacing,
optionally scaled) or as fast as possible with /clock. See README.md, "Topic contract".
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from walker_daq.contract import event_detail

from .ros_spin import enable_stack_dumps
from .ros_time import to_stamp
from .params import ARRAY_FIELDS, ParameterError, WalkerParams, check_state, load_params, parameter_ranges
from .sensors import STANDARD_GRAVITY, SensorConfig, SensorModel
from .simulation import MODELS, Simulator

try:  # ROS is optional for the rest of the package; this module needs it.
    import rclpy
    import rclpy.executors
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
    from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                                  ParameterUninitializedException)
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState
    from walker_msgs.msg import GaitStep, Inclination, ModelState, TrialEvent
    from walker_msgs.srv import ResetSimulation
except ImportError as exc:  # pragma: no cover - exercised only without the ROS set-up
    raise SystemExit(f"walker_sim.sim_node needs ROS 2 (rclpy) and walker_msgs: {exc}. "
                     "Run `make setup` and `source .venv/walker_env.sh`, or source your ROS 2 workspace.")

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
EVENT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
CHUNK_PERIOD = 0.01  # s of simulated time integrated per worker iteration


stamp = to_stamp   # kept: other modules import walker_sim.sim_node.stamp


def _float_range(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]


@dataclass
class _Config:
    params: WalkerParams
    model: str
    impact_variant: str
    initial_state: np.ndarray | None
    sample_rate: float
    sensors: SensorConfig


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__("walker_sim")
        self._declare()
        self._lock = threading.Lock()
        self._config = self._read_config()          # raises ParameterError on bad input
        self.pub_encoders = self.create_publisher(JointState, "walker/encoders", SENSOR_QOS)
        self.pub_accel = self.create_publisher(Imu, "walker/accelerometer", SENSOR_QOS)
        self.pub_incl = self.create_publisher(Inclination, "walker/inclinometer", SENSOR_QOS)
        self.pub_state = self.create_publisher(ModelState, "walker/ground_truth/state", SENSOR_QOS)
        self.pub_steps = self.create_publisher(GaitStep, "walker/ground_truth/steps", EVENT_QOS)
        self.pub_events = self.create_publisher(TrialEvent, "walker/events", EVENT_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.pub_clock = self.create_publisher(Clock, "/clock", 10)
        self.create_service(ResetSimulation, "walker/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._stop = threading.Event()
        self._reset_request: _Config | None = None
        self._published = 0
        self._status = "starting"
        self._status_level = DiagnosticStatus.OK
        self._start_wall = time.monotonic()
        self._start_stamp = self.get_clock().now().nanoseconds * 1e-9
        self._setup_trial(self._config)
        self.create_timer(1.0, self._publish_diagnostics)
        self._worker = threading.Thread(target=self._run, name="walker_sim_worker", daemon=True)
        self._worker.start()

    # --- parameters -------------------------------------------------------------------------
    def _declare(self) -> None:
        d = self.declare_parameter
        d("params", "table5_1", ParameterDescriptor(description="bundled parameter set name (table5_1, trial_L1..L6, "
                                                                 "table5_5, table5_7, hm2l) or a YAML path"))
        d("model", "hunt_crossley", ParameterDescriptor(description="hunt_crossley (proposed model) or impact"))
        d("impact_variant", "thesis", ParameterDescriptor(description="impact map of the impact model: thesis or derived"))
        d("initial_state", Parameter.Type.DOUBLE_ARRAY,
          ParameterDescriptor(description="initial state (10 values for hunt_crossley, 4 for impact); "
                                          "unset = the parameter set's default (5.1)/(5.2)"))
        d("sample_rate", 1000.0, ParameterDescriptor(description="sensor sample rate, Hz",
                                                     floating_point_range=_float_range(10.0, 20000.0)))
        d("real_time", True, ParameterDescriptor(description="pace publication to wall time; false = as fast as "
                                                             "possible with /clock"))
        d("rate_factor", 1.0, ParameterDescriptor(description="simulated seconds per wall second in real-time mode",
                                                  floating_point_range=_float_range(0.01, 100.0)))
        d("duration", 0.0, ParameterDescriptor(description="simulated time to run, s (0 = until stopped)",
                                               floating_point_range=_float_range(0.0, 1e7)))
        d("publish_ground_truth", True, ParameterDescriptor(description="publish walker/ground_truth/*"))
        d("encoder_counts_per_rev", 7200, ParameterDescriptor(description="encoder resolution, counts/rev",
                                                              integer_range=[IntegerRange(from_value=1, to_value=10_000_000, step=1)]))
        d("accel_noise_std", 0.05, ParameterDescriptor(description="accelerometer noise per axis, m/s^2",
                                                       floating_point_range=_float_range(0.0, 100.0)))
        d("accel_range_g", 50.0, ParameterDescriptor(description="accelerometer range, +- g",
                                                     floating_point_range=_float_range(0.1, 10000.0)))
        d("accel_mount_distance", 0.10, ParameterDescriptor(description="accelerometer distance from the hip along leg 1, m",
                                                            floating_point_range=_float_range(0.0, 5.0)))
        d("inclinometer_noise_std_deg", 0.1, ParameterDescriptor(description="inclinometer noise, deg",
                                                                 floating_point_range=_float_range(0.0, 90.0)))
        d("seed", 0, ParameterDescriptor(description="sensor-noise random seed (-1 = random)",
                                         integer_range=[IntegerRange(from_value=-1, to_value=2**31 - 1, step=1)]))
        # every walker parameter can be overridden by hand, e.g. -p walker.com_distance:=0.2 (SI units, rad)
        ranges = parameter_ranges()
        for name in ARRAY_FIELDS:
            low, high, _ = ranges.get(name, (-math.inf, math.inf, True))
            d(f"walker.{name}", Parameter.Type.DOUBLE, ParameterDescriptor(
                description=f"override of the parameter set's {name} (SI units; unset = the file's value); "
                            f"allowed {low:g} .. {high:g}"))
        d("wait_for_subscribers", 0, ParameterDescriptor(
            description="before the trial starts, wait until this many nodes subscribe to the encoders and the "
                        "accelerometer (0 = start at once), so they see the trial from its first sample",
            integer_range=[IntegerRange(from_value=0, to_value=100, step=1)]))
        d("wait_timeout", 30.0, ParameterDescriptor(description="longest wait for those subscribers, s",
                                                    floating_point_range=_float_range(0.0, 3600.0)))
        d("heel_strike_timeout", 3.0, ParameterDescriptor(description="no heel strike for this long = the walker stopped, s",
                                                          floating_point_range=_float_range(0.1, 1000.0)))

    def _value(self, name: str, overrides: dict[str, Any] | None = None) -> Any:
        if overrides and name in overrides:
            return overrides[name]
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:   # initial_state left unset: the parameter set's default
            return None

    def _read_config(self, overrides: dict[str, Any] | None = None) -> _Config:
        v = lambda name: self._value(name, overrides)  # noqa: E731
        overrides_si = {}
        for name in ARRAY_FIELDS:
            value = v(f"walker.{name}")
            if value is not None:
                overrides_si[name] = float(value)
        params = load_params(v("params"), **overrides_si)
        model = v("model")
        if model not in MODELS:
            raise ParameterError("model", f"must be one of {', '.join(MODELS)}, got {model!r}")
        variant = v("impact_variant")
        if variant not in ("thesis", "derived"):
            raise ParameterError("impact_variant", f"must be 'thesis' or 'derived', got {variant!r}")
        raw_state = list(v("initial_state") or [])
        state = None
        if raw_state:
            state = check_state(raw_state, 10 if model == "hunt_crossley" else 4, "initial_state")
        seed = int(v("seed"))
        sensors = SensorConfig(encoder_counts_per_rev=int(v("encoder_counts_per_rev")),
                               accel_noise_std=float(v("accel_noise_std")),
                               accel_range=float(v("accel_range_g")) * STANDARD_GRAVITY,
                               accel_mount_distance=float(v("accel_mount_distance")),
                               inclinometer_noise_std=math.radians(float(v("inclinometer_noise_std_deg"))),
                               seed=None if seed < 0 else seed)
        return _Config(params, model, variant, state, float(v("sample_rate")), sensors)

    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        overrides = {p.name: p.value for p in changes}
        try:
            config = self._read_config(overrides)
        except (ParameterError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        structural = ({"params", "model", "impact_variant", "initial_state", "sample_rate"}
                      | {f"walker.{n}" for n in ARRAY_FIELDS}) & overrides.keys()
        if structural:
            self.get_logger().info(f"{', '.join(sorted(structural))} changed: takes effect at the next reset "
                                   f"(service walker/reset)")
        else:
            with self._lock:
                self._sensors.config = config.sensors
        return SetParametersResult(successful=True)

    # --- trial ------------------------------------------------------------------------------
    def _setup_trial(self, config: _Config) -> None:
        self._config = config
        self.sim = Simulator(config.params, config.model, config.initial_state, impact_variant=config.impact_variant,
                             heel_strike_timeout=float(self.get_parameter("heel_strike_timeout").value))
        self._sensors = SensorModel(config.sensors, config.params.ramp_angle, config.params.gravity,
                                    1.0 / config.sample_rate)
        self._sample_index = 0
        self._trial_wall = time.monotonic()
        self._trial_stamp = self.get_clock().now().nanoseconds * 1e-9 if self.get_parameter("real_time").value else 0.0
        self._finished = False
        self._status = "walking"
        self._status_level = DiagnosticStatus.OK
        self._event("started", f"model {config.model}, parameters {config.params.name}, "
                               "initial state [" + ", ".join(f"{v:.6g}" for v in self.sim.initial_state) + "]", 0.0,
                    model=config.model, params=config.params.name, impact_variant=config.impact_variant,
                    initial_state=[float(v) for v in self.sim.initial_state], sample_rate_hz=config.sample_rate)

    def _event(self, name: str, detail: str, t_sim: float, **fields: Any) -> None:
        # detail on the wire: JSON {"message": detail, **fields} (walker_daq.contract), never text to parse back
        msg = TrialEvent(event=name, detail=event_detail(detail, **fields), step_index=len(self.sim.steps))
        msg.header.stamp = stamp(self._to_stamp(t_sim))
        msg.header.frame_id = "ramp"
        self.pub_events.publish(msg)
        # (rclpy refuses one call site logging at two severities: keep the two calls on separate lines)
        if name == "fell":
            self.get_logger().error(f"{name}: {detail}")
        else:
            self.get_logger().info(f"{name}: {detail}")

    def _to_stamp(self, t_sim: float) -> float:
        return self._trial_stamp + t_sim

    def _on_reset(self, request: Any, response: Any) -> Any:
        # empty initial_state: the node's initial_state parameter (if set), else the parameter set's default;
        # empty model: keep the model running now
        overrides: dict[str, Any] = {"model": request.model or self._config.model}
        if len(request.initial_state):
            overrides["initial_state"] = list(request.initial_state)
        try:
            config = self._read_config(overrides)
        except (ParameterError, ValueError) as exc:
            response.success = False
            response.message = str(exc)
            return response
        with self._lock:
            self._reset_request = config
        response.success = True
        response.message = f"reset to model {config.model}, parameters {config.params.name}"
        return response

    # --- worker -----------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._loop()
        except Exception as exc:  # a bug must not leave a silent zombie node
            if self._stop.is_set() or not rclpy.ok():
                return                # shutting down (SIGINT): publishers die with the context, not an error
            self._status, self._status_level = f"internal error: {exc}", DiagnosticStatus.ERROR
            self.get_logger().error(f"simulation worker failed: {exc!r}")

    def _wait_for_subscribers(self) -> None:
        wanted = int(self.get_parameter("wait_for_subscribers").value)
        if wanted <= 0:
            return
        deadline = time.monotonic() + float(self.get_parameter("wait_timeout").value)
        while not self._stop.is_set() and time.monotonic() < deadline:
            if min(self.pub_encoders.get_subscription_count(), self.pub_accel.get_subscription_count()) >= wanted:
                time.sleep(1.0)           # let the matching finish in both directions
                break
            time.sleep(0.05)
        else:
            if not self._stop.is_set():
                self.get_logger().warning(f"starting without the {wanted} subscriber(s) waited for")
        # the trial's clock starts now
        self._trial_wall = time.monotonic()
        self._trial_stamp = self.get_clock().now().nanoseconds * 1e-9 if self.get_parameter("real_time").value else 0.0

    def _loop(self) -> None:
        self._wait_for_subscribers()
        while not self._stop.is_set():
            with self._lock:
                request, self._reset_request = self._reset_request, None
            if request is not None:
                self._setup_trial(request)
                self._event("reset", "trial restarted", 0.0)
            if self.sim.fell is not None or self._finished:
                time.sleep(0.02)
                continue
            rate = self._config.sample_rate
            duration = float(self.get_parameter("duration").value)
            k0 = self._sample_index
            k1 = k0 + max(1, int(round(CHUNK_PERIOD * rate)))
            times = np.arange(k0, k1) / rate
            if duration > 0:
                times = times[times <= duration + 1e-12]
            if times.size == 0:
                self._finish()
                continue
            advance = self.sim.advance(times[-1], times)
            samples = advance.samples
            self._sample_index = k0 + samples.shape[0]
            with self._lock:
                readings = self._sensors.read(samples) if samples.shape[0] else None
            for i in range(samples.shape[0]):
                if self._stop.is_set():
                    return
                self._pace(samples[i, 0])
                self._publish_sample(samples[i], readings, i)
            for step in advance.steps:
                self._publish_step(step)
            if advance.fell is not None:
                self._status, self._status_level = advance.fell, DiagnosticStatus.ERROR
                self._event("fell", advance.fell, self.sim.time, reason=advance.fell)
            elif duration > 0 and self.sim.time >= duration - 1e-12:
                self._finish()

    def _finish(self) -> None:
        if self._finished:
            return
        self._finished = True
        steps = self.sim.steps
        detail = f"{len(steps)} steps in {self.sim.time:.3f} s"
        if steps:
            tail = steps[-min(10, len(steps)):]
            detail += (f"; last {len(tail)}: period {np.mean([s.step_period for s in tail]):.4f} s, "
                       f"length {np.mean([s.step_length for s in tail]):.4f} m, "
                       f"hip velocity {np.mean([s.hip_velocity for s in tail]):.4f} m/s")
        self._status = "finished: " + detail
        self._event("finished", detail, self.sim.time, steps=len(steps), duration_s=self.sim.time)

    def _pace(self, t_sim: float) -> None:
        if not self.get_parameter("real_time").value:
            return
        factor = float(self.get_parameter("rate_factor").value)
        due = self._trial_wall + t_sim / factor
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)

    def _publish_sample(self, row: np.ndarray, readings: dict[str, np.ndarray], i: int) -> None:
        t = float(row[0])
        st = stamp(self._to_stamp(t))
        if not self.get_parameter("real_time").value:
            self.pub_clock.publish(Clock(clock=st))
        enc = JointState(name=["leg1", "leg2"], position=[float(a) for a in readings["encoder_angles"][i]])
        enc.header.stamp = st
        enc.header.frame_id = "hip"
        self.pub_encoders.publish(enc)
        imu = Imu()
        imu.header.stamp = st
        imu.header.frame_id = "accelerometer"
        f = readings["specific_force"][i]
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = float(f[0]), float(f[1]), float(f[2])
        var = self._sensors.config.accel_noise_std ** 2
        imu.linear_acceleration_covariance = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var]
        imu.orientation_covariance[0] = -1.0        # REP 145: not measured
        imu.angular_velocity_covariance[0] = -1.0
        self.pub_accel.publish(imu)
        incl = Inclination(angle=float(readings["inclination"][i]),
                           angle_variance=self._sensors.config.inclinometer_noise_std ** 2)
        incl.header.stamp = st
        incl.header.frame_id = "inclinometer"
        self.pub_incl.publish(incl)
        if self.get_parameter("publish_ground_truth").value:
            n1, n2, f1, f2 = self.sim.contact_forces(row)
            ms = ModelState(model=self._config.model, x_hip=float(row[1]), y_hip=float(row[2]), theta1=float(row[3]),
                            theta2=float(row[4]), x_hip_dot=float(row[5]), y_hip_dot=float(row[6]),
                            theta1_dot=float(row[7]), theta2_dot=float(row[8]), z1=float(row[9]), z2=float(row[10]),
                            normal_force=[float(n1), float(n2)], friction_force=[float(f1), float(f2)],
                            stance_leg=int(row[11]) + 1, double_support=bool(row[12] > 0.5))
            ms.header.stamp = st
            ms.header.frame_id = "ramp"
            self.pub_state.publish(ms)
        self._published += 1

    def _publish_step(self, step: Any) -> None:
        msg = GaitStep(heel_strike_time=stamp(self._to_stamp(step.heel_strike_time)), step_index=step.index,
                       stance_leg=step.stance_leg, step_period=step.step_period, step_length=step.step_length,
                       hip_velocity=step.hip_velocity, lead_angle=step.lead_angle, trail_angle=step.trail_angle)
        msg.header.stamp = msg.heel_strike_time
        msg.header.frame_id = "ramp"
        self.pub_steps.publish(msg)

    def _publish_diagnostics(self) -> None:
        elapsed = max(1e-9, time.monotonic() - self._start_wall)
        status = DiagnosticStatus(level=self._status_level, name="walker_sim: simulation", hardware_id="walker_sim",
                                  message=self._status)
        status.values = [KeyValue(key="simulated_time_s", value=f"{self.sim.time:.3f}"),
                         KeyValue(key="steps", value=str(len(self.sim.steps))),
                         KeyValue(key="samples_published", value=str(self._published)),
                         KeyValue(key="mean_sample_rate_hz", value=f"{self._published / elapsed:.1f}"),
                         KeyValue(key="model", value=self._config.model),
                         KeyValue(key="params", value=self._config.params.name)]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)

    def shutdown(self) -> None:
        self._stop.set()
        self._worker.join(timeout=2.0)


def main(argv: list[str] | None = None) -> int:
    enable_stack_dumps()
    rclpy.init(args=argv if argv is not None else sys.argv)
    try:
        node = SimNode()
    except (ParameterError, InvalidParameterValueException, InvalidParameterTypeException) as exc:
        rclpy.logging.get_logger("walker_sim").fatal(f"refusing to start: {exc}")
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
