"""ROS 2 node ``daq`` (``ros2 run walker_daq daq`` / ``walker-daq``): the HM2L rig on the simulator's topics.

A thin node around :class:`walker_daq.rig.acquisition.DaqEngine`: the rig's Quanser Q8 (``source:=hardware``,
Quanser's HIL Python API, imported only then), the emulated board driven by the walker model
(``source:=emulated``) or a recorded trial bag (``source:=bag``, :mod:`walker_daq.nodes.bag_source`). It publishes
exactly what the simulator node (:mod:`walker_sim.nodes.sim_node`) publishes for the sensors, as the topic
contract (:mod:`walker_ros.contract`) defines them:

* ``walker/encoders`` sensor_msgs/JointState, names ``leg1``, ``leg2``, positions rad, frame ``hip``;
* ``walker/accelerometer`` sensor_msgs/Imu, specific force m/s^2 in the sensor frame ``accelerometer``,
  covariance diag(noise^2), orientation_covariance[0] = angular_velocity_covariance[0] = -1;
* ``walker/inclinometer`` walker_msgs/Inclination, rad, frame ``inclinometer`` (NaN with infinite variance
  where the PWM line cannot be decoded: the first decode window after a task start, a stuck line);

all RELIABLE, KEEP_LAST 1000, at ``board.publish_rate_hz`` (1 kHz); ``walker/events`` walker_msgs/TrialEvent
(started, resumed, fault, data_gap, recovered, calibrated, stopped, finished; RELIABLE, TRANSIENT_LOCAL,
depth 100); ``/diagnostics`` (board state and rates, faults, encoders, accelerometer, inclinometer,
calibration) every ``diagnostics.period_s`` and at once on a fault.

Services (std_srvs/Trigger): ``walker/calibrate_encoders`` (feet locked together: zero the encoders) and
``walker/calibrate_inclinometer`` (walker standing for ``calibration.stand_duration_s``: inclinometer =
alpha/2); each writes ``calibration_file`` and publishes a ``calibrated`` event with its content.

Parameters: the table :data:`walker_daq.nodes.daq_params.SPEC` (``walker-daq --help``, docs/node_parameters.md).

Exit status: 0 when stopped with SIGINT/SIGTERM or when an acquisition of finite ``duration`` ends (unless
``exit_on_end:=false``), 1 when a fault stopped the acquisition (``fault_policy:=stop``, board never found), 2 when it refused to start (bad parameter,
configuration key, channel refused or not supported by the board, Quanser API, cffi or its shared libraries
missing, bag replay not available), 3 when a HIL call failed outside the HIL error contract (the installed
Quanser layer and the DAQ disagree on the API); in every case the task is stopped and deleted and the board
closed first.
"""

from __future__ import annotations

import math
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from walker_daq.errors import WalkerDaqError
from walker_daq.nodes.daq_params import SPEC
from walker_daq.rig import hil_api
from walker_daq.rig.acquisition import POLICIES, ConfigurationRefused, DaqEngine
from walker_daq.rig.calibration import (
    Calibration,
    CalibrationError,
    calibration_to_dict,
    inclinometer_offset_from,
    load_calibration,
    save_calibration,
)
from walker_daq.rig.config import ConfigError, DaqConfig, default_config_path, load_config
from walker_daq.rig.converter import Samples
from walker_daq.rig.health import DiagItem
from walker_ros import contract
from walker_ros.node import exit_now, run_node, wait_for_delivery, wait_for_subscribers
from walker_ros.params import ParameterProblem
from walker_ros.qos import to_profile
from walker_ros.stamps import to_stamp as stamp

try:  # ROS is optional for the rest of the package; this module needs it.
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
        ParameterUninitializedException,
    )
    from rclpy.node import Node
    from sensor_msgs.msg import Imu, JointState
    from std_srvs.srv import Trigger

    from walker_msgs.msg import Inclination, TrialEvent
except ImportError as exc:  # pragma: no cover - exercised only without the ROS set-up
    raise SystemExit(
        f"walker_daq.nodes.daq_node needs ROS 2 (rclpy), std_srvs and walker_msgs: {exc}. Run `make setup` "
        "and `source .venv/walker_env.sh`, or source your ROS 2 workspace."
    ) from exc

SENSOR_QOS = to_profile(contract.SENSOR_QOS)
EVENT_QOS = to_profile(contract.EVENT_QOS)
SOURCES = ("hardware", "emulated", "bag")
# parameters read once at start
STRUCTURAL = {
    "source",
    "config",
    "fault_policy",
    "bag",
    "bag_rate_factor",
    "bag_loop",
    "bag_restamp",
    "bag_wait_for_subscribers",
    "wait_for_subscribers",
    "wait_timeout",
    "calibration_file",
    "load_calibration",
}


class StartupRefused(WalkerDaqError):
    """The node refuses to start; the message names the parameter (or configuration key)."""


class DaqNode(Node):
    def __init__(self) -> None:
        super().__init__("walker_daq")
        SPEC.declare(self)  # the table: types, ranges, choices, unknown names refused; unset -> []
        self.source = self._choice("source", SOURCES)
        self.policy = self._choice("fault_policy", POLICIES)
        config_path = str(self.get_parameter("config").value) or str(default_config_path())
        try:
            self.config: DaqConfig = load_config(config_path)
        except ConfigError as exc:
            raise StartupRefused(f"parameter 'config' ({config_path}): {exc}") from exc
        self.rig: Any = None
        self.api = self._api()
        self.calibration = Calibration(inclinometer_offset=self.config.inclinometer.zero_offset)
        self.calibration_file = str(self.get_parameter("calibration_file").value)
        self._load_calibration()
        self.pub_encoders = self.create_publisher(JointState, contract.ENCODERS.name, SENSOR_QOS)
        self.pub_accel = self.create_publisher(Imu, contract.ACCELEROMETER.name, SENSOR_QOS)
        self.pub_incl = self.create_publisher(Inclination, contract.INCLINOMETER.name, SENSOR_QOS)
        self.pub_events = self.create_publisher(TrialEvent, contract.EVENTS.name, EVENT_QOS)
        self.pub_diag = self.create_publisher(
            DiagnosticArray, contract.DIAGNOSTICS.name, to_profile(contract.DIAGNOSTICS)
        )
        self._pub_lock = threading.Lock()
        # (a calibration holds the node's one executor thread while it collects samples; the acquisition runs on
        # in the worker thread, and a fault is published from there at once)
        self.create_service(Trigger, contract.CALIBRATE_ENCODERS.name, self._on_calibrate_encoders)
        self.create_service(Trigger, contract.CALIBRATE_INCLINOMETER.name, self._on_calibrate_inclinometer)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        ac = self.config.accelerometer
        self._accel_var = ac.noise_std**2
        self._incl_var = self.config.inclinometer.noise_std**2
        self._msgs = self._messages()
        duration = float(self.get_parameter("duration").value)
        if self.source == "bag":
            self.engine: Any = self._bag_source(duration)
        else:
            assert self.api is not None  # _api() gives one for every source but "bag"
            self.engine = DaqEngine(
                self.api,
                self.config,
                self.calibration,
                self,
                policy=self.policy,
                duration=duration,
                now=self._now,
                log=self._log,
                source=self.source,
            )
        self.create_timer(self.config.diagnostics.period, self.publish_diagnostics)
        self.done = threading.Event()
        self._worker = threading.Thread(target=self._run, name="walker_daq_worker", daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"acquiring from the {self.source} source"
            + (f" for {duration:g} s" if duration > 0 else "")
            + f" ({self.config.board.type} "
            f"at {self.config.board.publish_rate:g} Hz)"
            + (
                f"; emulated walker {self.rig.params.name}, scenario {self.rig.settings.scenario}, walking from "
                f"{self.rig.start_source}"
                if self.source == "emulated" and self.rig is not None
                else ""
            )
        )

    # --- parameters -------------------------------------------------------------------------
    def _value(self, name: str) -> Any:
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:
            return None

    def _choice(self, name: str, allowed: tuple[str, ...]) -> str:
        value = self._value(name)
        if value not in allowed:
            raise StartupRefused(f"parameter '{name}': must be one of {', '.join(allowed)}, got {value!r}")
        return str(value)

    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        for p in changes:
            if p.name in STRUCTURAL or p.name.startswith("emulated."):
                return SetParametersResult(
                    successful=False, reason=f"parameter '{p.name}' is read at start only: restart the node"
                )
            if p.name == "duration":
                try:
                    value = float(p.value)
                except (TypeError, ValueError):
                    return SetParametersResult(successful=False, reason="parameter 'duration': must be a number")
                if not (math.isfinite(value) and value >= 0):
                    return SetParametersResult(
                        successful=False, reason=f"parameter 'duration': must be >= 0 s, got {value}"
                    )
                self.engine.duration = value
        return SetParametersResult(successful=True)

    # --- sources ----------------------------------------------------------------------------
    def _api(self) -> hil_api.HilApi | None:
        if self.source == "hardware":
            try:
                return hil_api.load_quanser_api()
            except hil_api.QuanserApiMissing as exc:
                raise StartupRefused(f"parameter 'source': {exc}") from exc
        if self.source == "bag":
            return None
        return self._emulated_api()

    def _bag_source(self, duration: float) -> Any:
        from walker_daq.nodes.bag_source import BagSource, ReplayUnavailable

        bag = str(self._value("bag") or "")
        if not bag:
            raise StartupRefused("parameter 'bag': source:=bag needs -p bag:=<bag directory or file>")
        pubs = {
            contract.ENCODERS.bag_name: self.pub_encoders,
            contract.ACCELEROMETER.bag_name: self.pub_accel,
            contract.INCLINOMETER.bag_name: self.pub_incl,
        }
        types = {
            contract.ENCODERS.bag_name: JointState,
            contract.ACCELEROMETER.bag_name: Imu,
            contract.INCLINOMETER.bag_name: Inclination,
        }
        try:
            return BagSource(
                bag,
                pubs,
                types,
                now=self._now,
                on_event=self.on_event,
                log=self._log,
                rate_factor=float(self._value("bag_rate_factor")),
                loop=bool(self._value("bag_loop")),
                restamp=bool(self._value("bag_restamp")),
                duration=duration,
                wait_for_subscribers=float(self._value("bag_wait_for_subscribers")),
            )
        except ReplayUnavailable as exc:
            raise StartupRefused(
                f"parameter 'source': 'bag' is {exc}; use source:=hardware or source:=emulated"
            ) from exc
        except ValueError as exc:
            raise StartupRefused(f"parameter 'bag': {exc}") from exc

    def _emulated_api(self) -> hil_api.HilApi:
        from walker_daq.rig.emulated_hil import make_api
        from walker_daq.rig.emulated_rig import EmulatedRig, EmulatorSettings
        from walker_daq.rig.scenario import parse_faults, parse_scenario
        from walker_sim.params import ParameterError
        from walker_sim.simulation import MODELS

        scenario = str(self._value("emulated.scenario"))
        try:
            parse_scenario(scenario)
        except ValueError as exc:
            raise StartupRefused(f"parameter 'emulated.scenario': {exc}") from exc
        try:
            faults = parse_faults(list(self._value("emulated.faults") or []))
        except ValueError as exc:
            raise StartupRefused(f"parameter 'emulated.faults': {exc}") from exc
        model = str(self._value("emulated.model"))
        if model not in MODELS:
            raise StartupRefused(f"parameter 'emulated.model': must be one of {', '.join(MODELS)}, got {model!r}")
        seed = int(self._value("emulated.seed"))
        self.truth_log = str(self._value("emulated.truth_log") or "")
        settings = EmulatorSettings(
            scenario=scenario,
            params=str(self._value("emulated.params")),
            model=model,
            seed=None if seed < 0 else seed,
            stand_alpha=math.radians(float(self._value("emulated.stand_alpha_deg"))),
            x3m_mount_offset=math.radians(float(self._value("emulated.x3m_mount_offset_deg"))),
            x3m_period_error_ppm=float(self._value("emulated.x3m_period_error_ppm")),
            faults=faults,
            record_truth=bool(self.truth_log),
        )
        try:
            self.rig = EmulatedRig(self.config, settings)
        except (ParameterError, ValueError) as exc:
            raise StartupRefused(f"parameter 'emulated.params': {exc}") from exc
        return make_api(self.rig)

    def _load_calibration(self) -> None:
        path = Path(self.calibration_file)
        if not (self.get_parameter("load_calibration").value and self.calibration_file and path.is_file()):
            return
        try:
            offset = inclinometer_offset_from(load_calibration(path))
        except CalibrationError as exc:
            raise StartupRefused(f"parameter 'calibration_file': {exc}") from exc
        if offset is not None:
            self.calibration.inclinometer_offset = offset
            self.get_logger().info(f"inclinometer offset {math.degrees(offset):.4f} deg from {path}")

    # --- engine callbacks (worker thread) ---------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _log(self, level: str, message: str) -> None:
        # one call site per severity: rclpy refuses a call site whose severity changes between calls
        logger = self.get_logger()
        if level == "error":
            logger.error(message)
        elif level == "warn":
            logger.warning(message)
        else:
            logger.info(message)

    def on_samples(self, samples: Samples, base: float, mask: np.ndarray) -> None:
        try:
            self._publish_samples(samples, base, mask)
        except Exception:  # noqa: BLE001
            if not self.context.ok():  # SIGINT shut the context down under the worker: just stop
                self.engine.stop()
                return
            raise

    def _messages(self) -> tuple[Any, Any, Any]:
        """One message object per sensor topic, re-used for every sample (half the CPU of new ones)."""
        enc = JointState(name=["leg1", "leg2"], position=[0.0, 0.0])
        enc.header.frame_id = contract.ENCODERS.frame_id
        imu = Imu()
        imu.header.frame_id = contract.ACCELEROMETER.frame_id
        var = self._accel_var
        imu.linear_acceleration_covariance = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var]
        imu.orientation_covariance[0] = -1.0  # REP 145: not measured
        imu.angular_velocity_covariance[0] = -1.0
        incl = Inclination()
        incl.header.frame_id = contract.INCLINOMETER.frame_id
        return enc, imu, incl

    def _publish_samples(self, samples: Samples, base: float, mask: np.ndarray) -> None:
        if not self.context.ok():
            self.engine.stop()
            return
        idx = np.nonzero(mask)[0]
        # integer nanoseconds: the base to the float's precision, the offsets exact (multiples of 1 / sample rate)
        stamps_ns = int(round(base * 1e9)) + np.round(samples.offsets * 1e9).astype(np.int64)
        angles, accel, inclination = samples.angles.tolist(), samples.accel.tolist(), samples.incl.tolist()
        with self._pub_lock:
            enc, imu, incl = self._msgs
            la = imu.linear_acceleration
            for i in idx.tolist():
                sec, nsec = divmod(int(stamps_ns[i]), 1_000_000_000)
                for m in (enc, imu, incl):
                    m.header.stamp.sec = sec
                    m.header.stamp.nanosec = nsec
                enc.position = angles[i]
                la.x, la.y, la.z = accel[i]
                angle = inclination[i]
                incl.angle = angle
                incl.angle_variance = self._incl_var if math.isfinite(angle) else math.inf
                self.pub_encoders.publish(enc)
                self.pub_accel.publish(imu)
                self.pub_incl.publish(incl)

    def on_event(self, name: str, detail: str, stamp_s: float) -> None:
        if not self.context.ok():
            return
        engine = getattr(self, "engine", None)
        # detail on the wire: JSON {"message": ..., fields} (walker_ros.contract), as every node's events; the
        # engine's details are free text or that JSON already
        fields = contract.parse_event_detail(detail)
        msg = TrialEvent(
            event=name,
            detail=contract.event_detail(str(fields.pop("message")), **fields),
            step_index=int(engine.heel_strikes) if engine is not None else 0,
        )
        msg.header.stamp = stamp(stamp_s)
        msg.header.frame_id = contract.EVENTS.frame_id
        self._publish(self.pub_events, msg)

    def _publish(self, publisher: Any, msg: Any) -> None:
        """Publish, unless SIGINT shut the context down in the meantime: the check before and the publish race
        (a 'finished' event published as the context went down once made a clean stop exit 1)."""
        try:
            publisher.publish(msg)
        except Exception:  # noqa: BLE001 - rclpy raises RCLError for an invalid context
            if self.context.ok():
                raise

    def on_fault(self) -> None:
        self.publish_diagnostics()

    def _wait_for_subscribers(self) -> None:
        """Hold the acquisition's start (the board's open) until ``wait_for_subscribers`` nodes subscribe to the
        encoders and the accelerometer, at most ``wait_timeout`` s, as the simulator does."""
        wanted = int(self._value("wait_for_subscribers"))
        if wanted <= 0:
            return
        stop = self.engine.stop_event
        came = wait_for_subscribers(
            (self.pub_encoders, self.pub_accel), wanted, float(self._value("wait_timeout")), stop
        )
        if not came and not stop.is_set():
            self.get_logger().warning(f"acquiring without the {wanted} subscriber(s) waited for")

    def _run(self) -> None:
        try:
            self._wait_for_subscribers()
            self.engine.run()
        except ConfigurationRefused as exc:
            self.get_logger().fatal(f"refusing to start: {exc}")
        except Exception as exc:  # noqa: BLE001 - reported by the engine as 'stopped'
            self.get_logger().error(f"acquisition failed: {exc!r}")
        finally:
            # a fault that stopped the acquisition, or its end (duration) with exit_on_end: the node exits
            if self.engine.exit_code or (self.engine.state == "finished" and self.get_parameter("exit_on_end").value):
                self.done.set()

    # --- diagnostics ------------------------------------------------------------------------
    def _calibration_item(self) -> DiagItem:
        cal = self.calibration
        values = [
            ("file", self.calibration_file or "none"),
            ("encoder_zero_counts", str(list(cal.encoder_zero_counts)) if cal.encoder_zero_counts else "none"),
            ("inclinometer_offset_deg", f"{math.degrees(cal.inclinometer_offset):.4f}"),
        ]
        for k in ("mean_raw_deg", "std_raw_deg", "mean_alpha_deg", "expected_deg", "stand_duration_s"):
            if k in cal.inclinometer_record:
                values.append((f"inclinometer_{k}", f"{cal.inclinometer_record[k]:.4f}"))
        return DiagItem(
            "walker_daq: calibration",
            0,
            "ok" if cal.inclinometer_record else "inclinometer offset as configured (not calibrated in this run)",
            values,
        )

    def publish_diagnostics(self) -> None:
        if not self.context.ok():
            return
        b = self.config.board
        try:
            items = self.engine.items() + [self._calibration_item()]
        except Exception as exc:  # noqa: BLE001 - a fault in the diagnostics must not stop the acquisition
            self.get_logger().error(f"diagnostics failed: {exc!r}")
            items = [DiagItem("walker_daq: board", 2, f"diagnostics failed: {exc!r}", [])]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        for item in items:
            st = DiagnosticStatus(
                level=bytes([item.level]),
                name=item.name,
                message=item.message,
                hardware_id=f"{self.source}:{b.type}:{b.identifier}",
            )
            st.values = [KeyValue(key=k, value=v) for k, v in item.values]
            msg.status.append(st)
        self._publish(self.pub_diag, msg)

    # --- calibration services ---------------------------------------------------------------
    def _store(self, what: str) -> str:
        extra = {
            "board": {"type": self.config.board.type, "identifier": self.config.board.identifier},
            "source": self.source,
            "config": self.config.source,
            "updated": what,
        }
        text = yaml.safe_dump(calibration_to_dict(self.calibration, extra), sort_keys=False)
        where = ""
        if self.calibration_file:
            try:
                save_calibration(self.calibration_file, self.calibration, extra)
                where = f"; written to {self.calibration_file}"
            except OSError as exc:
                where = f"; could not write {self.calibration_file}: {exc}"
                self.get_logger().error(f"calibration not stored: {exc}")
        self.on_event("calibrated", text, self._now())
        return where

    def _on_calibrate_encoders(self, request: Any, response: Any) -> Any:
        try:
            zero = self.engine.calibrate_encoders()
        except CalibrationError as exc:
            response.success, response.message = False, str(exc)
            self.get_logger().warning(f"calibrate_encoders refused: {exc}")
            return response
        where = self._store("encoders")
        response.success = True
        response.message = (
            f"encoders zeroed (feet locked, alpha = 0): zero counts {list(zero.zero_counts)}, spread "
            f"{list(zero.spread_counts)} counts over {zero.samples} samples{where}"
        )
        return response

    def _on_calibrate_inclinometer(self, request: Any, response: Any) -> Any:
        try:
            zero = self.engine.calibrate_inclinometer()
        except CalibrationError as exc:
            response.success, response.message = False, str(exc)
            self.get_logger().warning(f"calibrate_inclinometer refused: {exc}")
            return response
        where = self._store("inclinometer")
        d = math.degrees
        response.success = True
        response.message = (
            f"inclinometer zeroed to the ramp normal: offset {d(zero.offset):.4f} deg; over "
            f"{self.config.calibration.stand_duration:g} s standing the raw reading was "
            f"{d(zero.mean_raw):.4f} +- {d(zero.std_raw):.4f} deg (mean +- std, {zero.samples} "
            f"samples), alpha/2 = {d(zero.expected):.4f} deg{where}"
        )
        return response

    # --- shutdown ---------------------------------------------------------------------------
    def shutdown(self) -> None:
        self.engine.stop()
        self._worker.join(timeout=5.0)
        if self.rig is not None and getattr(self, "truth_log", None):
            try:
                self.rig.save_truth(self.truth_log, self.config.board.decimation)
            except OSError as exc:
                self.get_logger().error(f"could not write the truth log {self.truth_log}: {exc}")


def _parameter_message(exc: Exception) -> str:
    """rclpy's parameter exceptions end with ': <parameter name>'; put the name first."""
    text = str(exc)
    message, sep, name = text.rpartition(": ")
    if sep and name and " " not in name:
        return f"parameter '{name}': {message}"
    return text


def _describe(exc: BaseException) -> str:
    if isinstance(exc, (InvalidParameterValueException, InvalidParameterTypeException)):
        return _parameter_message(exc)
    return str(exc)


def _finish(node: DaqNode) -> int:
    """After the acquisition stopped by itself (fault policy stop, duration): its status, the last diagnostics."""
    if not node.done.is_set():
        return 0  # stopped with SIGINT
    node.publish_diagnostics()
    # the reliable subscribers get the last samples, events and diagnostics before the node goes
    wait_for_delivery((node.pub_events, node.pub_diag, node.pub_encoders, node.pub_accel, node.pub_incl))
    return int(node.engine.exit_code)


#: s a thread holds the GIL before one that waits gets it (CPython's default: 5 ms). The reader thread gives the
#: GIL up in every blocking call and numpy operation; at the default it waited up to 5 ms each time to get it
#: back from the publisher thread and fell behind the board (bench/bench_daq_hardware.py).
GIL_SWITCH_INTERVAL_S = 2e-4


def main(argv: list[str] | None = None) -> int:
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    return run_node(
        DaqNode,
        "walker_daq",
        argv,
        spec=SPEC,
        refuse=(StartupRefused, ParameterProblem, InvalidParameterValueException, InvalidParameterTypeException),
        describe=_describe,
        until=lambda node: node.done.is_set(),
        finish=_finish,
    )


if __name__ == "__main__":
    exit_now(main())
