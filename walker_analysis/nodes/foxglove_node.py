"""ROS 2 node ``walker_foxglove`` (``ros2 run walker_analysis foxglove`` / ``walker-foxglove``): the live
Foxglove view of a trial.

A Foxglove WebSocket server (PyPI ``foxglove-sdk``) that serves

* the contract topics as they are on the wire: raw CDR (``raw=True`` subscriptions, nothing decoded on
  the way) with their ``ros2msg`` schemas (the ``.msg`` definition with its dependencies, as rosbag2 and
  mcap store it, from the project's rosbags typestore), so Foxglove decodes them like foxglove_bridge's;
* ``/walker/foxglove/scene`` (``foxglove.SceneUpdate``): the walker in 3-D (:mod:`walker_analysis.visual.scene`),
  from the ground truth when there is one (simulation, a replayed simulated trial), else from the encoders
  and the inclinometer (the rig, any replayed bag); ``/walker/foxglove/tf`` (``foxglove.FrameTransforms``,
  ``world`` -> ``walker_hip``) for the 3-D panel to follow;
* ``/walker/foxglove/signals`` (JSON): alpha = encoder leg1 - leg2 (rad), |a| (m/s^2, the peak since the
  previous sample sent, so heel-strike spikes survive the decimation to ``signal_rate``) and the
  inclination (rad); ``/walker/foxglove/heel_strikes`` and ``/walker/foxglove/true_heel_strikes`` (JSON):
  alpha and |a| at each measured (``walker/gait/steps``) and true (``walker/ground_truth/steps``) heel strike.

JSON messages carry ``header.stamp`` (the sample time), so the layout
``share/walker_analysis/foxglove/walker_layout.json`` plots every series against header stamps.

Parameters: ``host`` (``127.0.0.1``: other machines must be asked for, e.g. ``-p host:=0.0.0.0``),
``port`` (8765; 0 = any free port), ``topics`` (bridged topics, [] = the contract's but /clock),
``params`` (geometry; "" = the trial metadata's or the simulator's ``started`` event's, table5_1 until then),
``scene_source`` (``auto`` | ``ground_truth`` | ``sensors``), ``scene_rate`` (Hz, wall), ``signal_rate``
(Hz of samples), ``max_heel_strikes``, ``retry_period`` (s between bind attempts while the port is taken), ``mcap_output`` (also
write everything served to a new .mcap: run it next to ``walker-replay`` to turn a trial bag into an mcap that
the layout shows in full, scene included).

A port in use is logged (``port 8765 on 127.0.0.1 is in use ...``) and retried every ``retry_period``; the
node keeps running. A client that goes away is logged when its last subscription ends; the others go on.
"""

from __future__ import annotations

import importlib
import ipaddress
import json
import math
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

try:
    import rclpy
    import rclpy.executors  # noqa: F401  (the executors the node spins on; checked here with the others)
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
except ImportError as exc:  # pragma: no cover
    raise SystemExit(
        f"walker-foxglove needs ROS 2 (rclpy): {exc}. Run `make setup` and `source .venv/walker_env.sh`."
    ) from exc

try:
    import foxglove
    from foxglove import Channel, Context, Schema
    from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
    from foxglove.messages import FrameTransforms
except ImportError as exc:  # pragma: no cover
    raise SystemExit(f"walker-foxglove needs the foxglove-sdk package: {exc}. Run `make setup`.") from exc

from walker_analysis.visual import layout
from walker_analysis.visual.scene import (
    SensorPoseEstimator,
    WalkerPose,
    WalkerScene,
    choose_pose,
    pose_from_ground_truth,
)
from walker_daq.bags.typestore import shared_typestore
from walker_ros import contract
from walker_ros.node import exit_now, run_node
from walker_ros.qos import to_profile
from walker_sim.params import ParameterError, load_params, params_from_mapping

from .foxglove_params import SPEC

NODE_NAME = "walker_foxglove"
SCENE_TOPIC, TF_TOPIC, SIGNALS_TOPIC = layout.SCENE, layout.TF, layout.SIGNALS
HEEL_STRIKES_TOPIC, TRUE_HEEL_STRIKES_TOPIC = layout.HEEL_STRIKES, layout.TRUE_HEEL_STRIKES
DEFAULT_TOPICS = [t.name for t in contract.TOPICS if t is not contract.CLOCK]
GROUND_TRUTH_FRESH_S = 0.5  # wall s: an older ground truth no longer drives the scene (auto)
ACCEL_HISTORY = 2000  # |a| samples kept (2 s at 1 kHz) to read the peak at a heel strike
STRIKE_WINDOW_NS = 30_000_000  # +-30 ms around a heel strike for its |a| peak

_STAMP_SCHEMA = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
SIGNALS_SCHEMA = {
    "type": "object",
    "properties": {
        "header": {"type": "object", "properties": {"stamp": _STAMP_SCHEMA}},
        "alpha": {"type": "number", "description": "inner-leg angle encoder leg1 - leg2, rad"},
        "accel_norm": {"type": "number", "description": "|a| peak since the previous sample, m/s^2"},
        "inclination": {"type": "number", "description": "leg 1 from the ramp normal, rad"},
    },
}
STRIKE_SCHEMA = {
    "type": "object",
    "properties": {
        "header": {"type": "object", "properties": {"stamp": _STAMP_SCHEMA}},
        "step_index": {"type": "integer"},
        "stance_leg": {"type": "integer"},
        "alpha": {"type": "number", "description": "rad"},
        "accel_norm": {"type": "number", "description": "m/s^2"},
    },
}


def _stamp_json(ns: int) -> dict[str, int]:
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def _msg_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def msg_class(msgtype: str) -> Any:
    """Python class of ``pkg/msg/Type``."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def ros2msg_schema(msgtype: str) -> Schema:
    """Foxglove schema of a ROS 2 type: the ``ros2msg`` text (main definition, then each dependency after a
    line of 80 ``=`` and ``MSG: pkg/Type``), as rosbag2 writes it into mcap (rosbags generates it)."""
    text, _ = shared_typestore().generate_msgdef(msgtype, ros_version=2)
    return Schema(name=msgtype, encoding="ros2msg", data=text.encode("utf-8"))


def check_host(host: str) -> str:
    """``host`` if it is an IP address or ``localhost``; else ValueError naming the parameter."""
    if host == "localhost":
        return host
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise ValueError(
            f"host: {host!r} is not an IP address (e.g. 127.0.0.1, or 0.0.0.0 for every interface)"
        ) from None
    return host


def is_loopback(host: str) -> bool:
    """``localhost`` or a loopback address (127.0.0.0/8, ::1)."""
    return host == "localhost" or ipaddress.ip_address(host).is_loopback


def exposure_warning(host: str) -> str:
    """The WARN for a bridge bound beyond this machine ("" on loopback): the bridge has no authentication."""
    if is_loopback(host):
        return ""
    where = "every network interface" if ipaddress.ip_address(host).is_unspecified else f"the address {host}"
    return (
        f"host {host}: the Foxglove bridge listens on {where}, with no authentication and no encryption: "
        f"anyone who can reach this machine on the network sees the trial live. Prefer host 127.0.0.1 and an "
        f"SSH tunnel (ssh -L 8765:127.0.0.1:8765 <this machine>)"
    )


class _Listener(foxglove.ServerListener):
    """Logs clients' subscriptions; a client whose last subscription ends has left (or unsubscribed)."""

    def __init__(self, node: FoxgloveNode) -> None:
        self.node = node
        self.subscriptions: dict[int, set[str]] = {}
        self.lock = threading.Lock()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            first = client.id not in self.subscriptions
            self.subscriptions.setdefault(client.id, set()).add(channel.topic)
        if first:
            self.node.get_logger().info(f"client {client.id} subscribed ({channel.topic} first)")

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            topics = self.subscriptions.get(client.id)
            if topics is None:
                return
            topics.discard(channel.topic)
            gone = not topics
            if gone:
                del self.subscriptions[client.id]
            remaining = len(self.subscriptions)
        if gone:
            self.node.clients_left += 1
            self.node.get_logger().info(
                f"client {client.id} left: no subscriptions (disconnected or unsubscribed "
                f"from {channel.topic} last); still serving {remaining} client(s)"
            )

    @property
    def clients(self) -> int:
        with self.lock:
            return len(self.subscriptions)


class FoxgloveNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        SPEC.declare(self)  # the table: types, ranges, unknown names refused
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.host = check_host(str(g("host")))
        exposure = exposure_warning(self.host)
        if exposure:
            self.get_logger().warning(exposure)
        self.port = int(g("port"))
        self.scene_source = str(g("scene_source"))
        self._params_fixed = bool(str(g("params")).strip())
        try:
            self.walker = load_params(str(g("params")).strip() or "table5_1")
        except (ParameterError, FileNotFoundError) as exc:
            raise ValueError(f"params: {exc}") from None
        self.signal_period_ns = int(1e9 / float(g("signal_rate")))
        self.retry_period = float(g("retry_period"))
        self.scene = WalkerScene(self.walker, int(g("max_heel_strikes")))
        self.estimator = SensorPoseEstimator(self.walker)

        self.fg_context = Context()
        self.mcap = None
        mcap_output = str(g("mcap_output")).strip()
        if mcap_output:
            if Path(mcap_output).exists():
                raise ValueError(f"mcap_output: {mcap_output} exists (give a new file)")
            try:
                self.mcap = foxglove.open_mcap(mcap_output, context=self.fg_context)
            except (OSError, RuntimeError) as exc:
                raise ValueError(f"mcap_output: cannot write {mcap_output}: {exc}") from None
            self.get_logger().info(f"writing what is served to {mcap_output}")
        self.listener = _Listener(self)
        self.server: Any = None
        self.bind_error = ""
        self.clients_left = 0
        self.messages_served = 0
        self._next_bind = 0.0
        self._bind_failures = 0

        # state for the scene and the derived signals
        self.alpha: float | None = None
        self.inclination: float | None = None
        self.gt_pose: WalkerPose | None = None
        self.gt_wall = -math.inf
        self.sensor_pose: WalkerPose | None = None
        self.sensor_wall = -math.inf
        self.accel_hist: deque[tuple[int, float]] = deque(maxlen=ACCEL_HISTORY)
        self.alpha_hist: deque[tuple[int, float]] = deque(maxlen=ACCEL_HISTORY)
        self._accel_peak = 0.0
        self._last_signal_ns: int | None = None

        self.ch_scene = SceneUpdateChannel(SCENE_TOPIC, context=self.fg_context)
        self.ch_tf = FrameTransformsChannel(TF_TOPIC, context=self.fg_context)
        self.ch_signals = Channel(SIGNALS_TOPIC, schema=SIGNALS_SCHEMA, context=self.fg_context)
        self.ch_strikes = Channel(HEEL_STRIKES_TOPIC, schema=STRIKE_SCHEMA, context=self.fg_context)
        self.ch_true_strikes = Channel(TRUE_HEEL_STRIKES_TOPIC, schema=STRIKE_SCHEMA, context=self.fg_context)

        self.channels: dict[str, Any] = {}
        self.gt_topic: str | None = None  # the ground-truth state topic, when it is bridged
        wanted = [t for t in g("topics") if str(t).strip()] or DEFAULT_TOPICS
        for name in wanted:
            self._bridge(str(name).strip())

        self.pub_diag = self.create_publisher(
            DiagnosticArray, contract.DIAGNOSTICS.name, to_profile(contract.DIAGNOSTICS)
        )
        self.create_timer(1.0 / float(g("scene_rate")), self._publish_scene)
        self.create_timer(1.0, self._tick)
        self._try_bind()

    # -- server ------------------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.server.port}" if self.server is not None else ""

    def _try_bind(self) -> None:
        try:
            self.server = foxglove.start_server(
                name=NODE_NAME,
                host=self.host,
                port=self.port,
                context=self.fg_context,
                server_listener=self.listener,
                supported_encodings=["cdr", "json"],
            )
        except RuntimeError as exc:
            self._bind_failures += 1
            self.bind_error = str(exc)
            self._next_bind = time.monotonic() + self.retry_period
            if self._bind_failures == 1 or self._bind_failures % 30 == 0:
                self.get_logger().error(
                    f"port {self.port} on {self.host} is in use or not available ({exc}); "
                    f"retrying every {self.retry_period:g} s (another port: -p port:=N)"
                )
            return
        self.bind_error = ""
        self.get_logger().info(
            f"Foxglove WebSocket server at {self.url} (Foxglove: Open connection -> "
            f"Foxglove WebSocket -> {self.url}; layout: share/walker_analysis/foxglove/"
            "walker_layout.json)"
        )

    def _tick(self) -> None:
        if self.server is None and time.monotonic() >= self._next_bind:
            self._try_bind()
        self._publish_diagnostics()

    # -- bridged topics ------------------------------------------------------------------------------------
    def _bridge(self, name: str) -> None:
        spec = contract.by_name(name)
        if spec is None:
            raise ValueError(
                f"topics: {name} is not a contract topic (known: {', '.join(t.name for t in contract.TOPICS)})"
            )
        topic = self.resolve_topic_name(spec.name)
        try:
            cls = msg_class(spec.msgtype)
            schema = ros2msg_schema(spec.msgtype)
        except (ImportError, AttributeError, KeyError, ValueError) as exc:
            self.get_logger().error(f"{topic}: type {spec.msgtype} not available ({exc}); not served")
            return
        channel = Channel(topic, schema=schema, message_encoding="cdr", context=self.fg_context)
        if spec is contract.GROUND_TRUTH_STATE:
            self.gt_topic = topic
        self.channels[topic] = channel
        handler = {
            contract.ENCODERS.name: self._on_encoders,
            contract.ACCELEROMETER.name: self._on_accel,
            contract.INCLINOMETER.name: self._on_inclination,
            contract.GROUND_TRUTH_STATE.name: self._on_state,
            contract.GAIT_STEPS.name: lambda m: self._on_strike(m, "measured"),
            contract.GROUND_TRUTH_STEPS.name: lambda m: self._on_strike(m, "true"),
            contract.TRIAL_METADATA.name: self._on_metadata,
            contract.EVENTS.name: self._on_event,
        }.get(spec.name)
        decode_cls = cls

        def callback(data: bytes) -> None:
            if channel.has_sinks():
                channel.log(bytes(data), log_time=self._now_ns())
                self.messages_served += 1
            if handler is not None:
                try:
                    handler(deserialize_message(data, decode_cls))
                except Exception as exc:  # noqa: BLE001 - a bad message must not stop the view
                    self.get_logger().warning(f"{topic}: message not shown: {exc!r}", throttle_duration_sec=5.0)

        # the 1 kHz sensor topics with a display's queue (1 s): behind, the view shows the present
        depth = contract.DISPLAY_QUEUE_DEPTH if spec.qos == contract.SENSOR_QOS else None
        self.create_subscription(cls, spec.name, callback, to_profile(spec, depth=depth), raw=True)

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # -- geometry of the trial -----------------------------------------------------------------------------
    def _set_walker(self, params: Any, why: str) -> None:
        if params == self.walker:
            return
        self.walker = params
        self.scene = WalkerScene(params, self.scene.heel_strikes.maxlen or 0)
        self.estimator = SensorPoseEstimator(params)
        self.get_logger().info(
            f"scene geometry from {why}: l={params.leg_length:g} m, rho={params.foot_radius:g} m, "
            f"delta={params.foot_offset:g} rad, ramp {params.ramp_angle:g} rad"
        )

    def _on_metadata(self, msg: Any) -> None:
        if self._params_fixed:
            return
        meta = json.loads(msg.data)
        walker = meta.get("walker_params")
        if isinstance(walker, dict):
            self._set_walker(params_from_mapping(walker, str(meta.get("params_name") or "trial")), "the trial metadata")

    def _on_event(self, msg: Any) -> None:
        detail = contract.parse_event_detail(msg.detail)
        if msg.event in ("started", "reset"):
            self.scene.clear()
            self.estimator.reset()
            if not self._params_fixed and isinstance(detail.get("params"), str):
                try:
                    self._set_walker(load_params(detail["params"]), f"the simulator's parameter set {detail['params']}")
                except (ParameterError, FileNotFoundError, OSError):
                    pass  # a path only the simulator's machine has: keep the geometry

    # -- sensor and state messages -------------------------------------------------------------------------
    def _on_encoders(self, msg: Any) -> None:
        if len(msg.position) < 2:
            return
        ns = _msg_ns(msg.header.stamp)
        self.alpha = float(msg.position[0] - msg.position[1])
        self.alpha_hist.append((ns, self.alpha))
        if self.inclination is not None:
            self.sensor_pose = self.estimator.update(ns, self.alpha, self.inclination)
            self.sensor_wall = time.monotonic()
        self._maybe_signal(ns)

    def _on_accel(self, msg: Any) -> None:
        a = msg.linear_acceleration
        norm = math.sqrt(a.x * a.x + a.y * a.y + a.z * a.z)
        self.accel_hist.append((_msg_ns(msg.header.stamp), norm))
        self._accel_peak = max(self._accel_peak, norm)

    def _on_inclination(self, msg: Any) -> None:
        self.inclination = float(msg.angle)

    def _on_state(self, msg: Any) -> None:
        self.gt_pose = pose_from_ground_truth(_msg_ns(msg.header.stamp), msg)
        self.gt_wall = time.monotonic()

    def _maybe_signal(self, ns: int) -> None:
        if self._last_signal_ns is not None and 0 <= ns - self._last_signal_ns < self.signal_period_ns:
            return
        self._last_signal_ns = ns
        if self.ch_signals.has_sinks():
            self.ch_signals.log(
                {
                    "header": {"stamp": _stamp_json(ns)},
                    "alpha": self.alpha,
                    "accel_norm": self._accel_peak,
                    "inclination": self.inclination if self.inclination is not None else math.nan,
                },
                log_time=self._now_ns(),
            )
        self._accel_peak = 0.0

    def _strike_json(self, msg: Any) -> dict[str, Any]:
        ns = _msg_ns(msg.heel_strike_time)
        near = [v for t, v in self.accel_hist if abs(t - ns) <= STRIKE_WINDOW_NS]
        alpha = min(self.alpha_hist, key=lambda tv: abs(tv[0] - ns))[1] if self.alpha_hist else math.nan
        return {
            "header": {"stamp": _stamp_json(ns)},
            "step_index": int(msg.step_index),
            "stance_leg": int(msg.stance_leg),
            "alpha": alpha,
            "accel_norm": max(near) if near else math.nan,
        }

    def _on_strike(self, msg: Any, kind: str) -> None:
        """A measured (walker/gait/steps) or true (walker/ground_truth/steps) heel strike: scene marker, JSON."""
        pose = self._pose()
        if pose is not None:
            self.scene.add_heel_strike(pose, int(msg.stance_leg) or 1, kind)
        channel = self.ch_strikes if kind == "measured" else self.ch_true_strikes
        if channel.has_sinks():
            channel.log(self._strike_json(msg), log_time=self._now_ns())

    # -- scene -------------------------------------------------------------------------------------------------
    def _pose(self):
        if self.scene_source == "ground_truth":
            return self.gt_pose
        if self.scene_source == "sensors":
            return self.sensor_pose
        return choose_pose(
            self.gt_pose,
            time.monotonic() - self.gt_wall,
            self.count_publishers(self.gt_topic) if self.gt_topic is not None else 0,
            self.sensor_pose,
            self.sensor_wall - self.gt_wall,
            GROUND_TRUTH_FRESH_S,
        )

    def _publish_scene(self) -> None:
        pose = self._pose()
        if pose is None or not (self.ch_scene.has_sinks() or self.ch_tf.has_sinks()):
            return
        now = self._now_ns()
        label = f"{'ground truth' if pose.source == 'ground_truth' else 'encoders + inclinometer'}"
        self.ch_scene.log(self.scene.scene_update(pose, label), log_time=now)
        self.ch_tf.log(FrameTransforms(transforms=[self.scene.hip_transform(pose)]), log_time=now)

    def _publish_diagnostics(self) -> None:
        if self.server is None:
            level, message = DiagnosticStatus.ERROR, f"not serving: {self.bind_error}"
        else:
            level, message = DiagnosticStatus.OK, f"serving {self.url}"
        status = DiagnosticStatus(level=level, name=f"{NODE_NAME}: foxglove", hardware_id=NODE_NAME, message=message)
        pose = self._pose()
        status.values = [
            KeyValue(key="url", value=self.url),
            KeyValue(key="clients", value=str(self.listener.clients)),
            KeyValue(key="clients_left", value=str(self.clients_left)),
            KeyValue(key="messages_served", value=str(self.messages_served)),
            KeyValue(key="scene_source", value="none" if pose is None else pose.source),
        ]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)

    def shutdown(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None
        if self.mcap is not None:
            self.mcap.close()
            self.mcap = None


def main(argv: list[str] | None = None) -> int:
    return run_node(FoxgloveNode, NODE_NAME, argv, spec=SPEC)


if __name__ == "__main__":
    exit_now(main())
