"""The topic contract of the walker testbed, as data (ROS-free).

Every topic and service name, message type, QoS, frame id and unit that the nodes, the recorder, the
replayer, the monitors and the tests agree on is defined here and nowhere else. The README's
"Topic contract" table is checked against this module by ``test/test_contract.py``.

Names: relative names (``walker/encoders``) resolve under a node's namespace (``-r __ns:=/rig1`` gives
``/rig1/walker/encoders``); ``/diagnostics`` and ``/clock`` are absolute. In a bag every topic is stored
under its absolute name (``Topic.bag_name``, e.g. ``/walker/encoders``).

QoS is plain data (:class:`QosSpec`); ``walker_ros.qos.to_profile`` turns it into an rclpy
``QoSProfile``. ``Topic.qos`` is what the publisher offers and what an ordinary subscriber asks for. A
subscriber that must not lose samples while it is busy asks for a deeper queue; the depths such
subscribers use are named here too (``ANALYSIS_QUEUE_DEPTH``, ``RECORDER_QUEUE_DEPTH``).

Trial events (``walker/events``, ``walker_msgs/TrialEvent``) carry their structured fields as a JSON
object in ``detail`` (:func:`event_detail` / :func:`parse_event_detail`); ``detail["message"]`` is the
human-readable line. The message definition is unchanged (``detail`` is a string).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

__all__ = [
    "QosSpec",
    "Topic",
    "Service",
    "SENSOR_QOS",
    "EVENT_QOS",
    "LATCHED_QOS",
    "DIAGNOSTICS_QOS",
    "CLOCK_QOS",
    "ENCODERS",
    "ACCELEROMETER",
    "INCLINOMETER",
    "GROUND_TRUTH_STATE",
    "GROUND_TRUTH_STEPS",
    "EVENTS",
    "GAIT_STEPS",
    "GAIT_SUMMARY",
    "TRIAL_METADATA",
    "DIAGNOSTICS",
    "CLOCK",
    "TOPICS",
    "SENSOR_TOPICS",
    "HEADER_STAMPED",
    "RESET",
    "CALIBRATE_ENCODERS",
    "CALIBRATE_INCLINOMETER",
    "MONITOR_SAVE_PNG",
    "SERVICES",
    "ANALYSIS_QUEUE_DEPTH",
    "RECORDER_QUEUE_DEPTH",
    "DISPLAY_QUEUE_DEPTH",
    "EVENT_NAMES",
    "by_name",
    "bag_name",
    "event_detail",
    "parse_event_detail",
    "FOXGLOVE_SCENE",
    "FOXGLOVE_TF",
    "FOXGLOVE_SIGNALS",
    "FOXGLOVE_HEEL_STRIKES",
    "FOXGLOVE_TRUE_HEEL_STRIKES",
    "FOXGLOVE_CHANNELS",
]

RELIABLE, BEST_EFFORT = "reliable", "best_effort"
VOLATILE, TRANSIENT_LOCAL = "volatile", "transient_local"
KEEP_LAST, KEEP_ALL = "keep_last", "keep_all"


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain data (the words are the lower-case rclpy policy names)."""

    reliability: str = RELIABLE  # "reliable" | "best_effort"
    depth: int = 10  # history depth (messages), keep_last
    durability: str = VOLATILE  # "volatile" | "transient_local"
    history: str = KEEP_LAST  # "keep_last" | "keep_all"

    def __post_init__(self) -> None:
        if self.reliability not in (RELIABLE, BEST_EFFORT):
            raise ValueError(f"reliability: {self.reliability!r} is not reliable or best_effort")
        if self.durability not in (VOLATILE, TRANSIENT_LOCAL):
            raise ValueError(f"durability: {self.durability!r} is not volatile or transient_local")
        if self.history not in (KEEP_LAST, KEEP_ALL):
            raise ValueError(f"history: {self.history!r} is not keep_last or keep_all")
        if int(self.depth) < 1:
            raise ValueError(f"depth: must be >= 1, got {self.depth}")

    @property
    def latched(self) -> bool:
        return self.durability == TRANSIENT_LOCAL

    def with_depth(self, depth: int) -> QosSpec:
        """The same profile with another history depth (a subscriber's deeper queue)."""
        return replace(self, depth=int(depth))

    def describe(self) -> str:
        """The README's wording: ``reliable, keep last 5000, volatile``."""
        history = f"keep last {self.depth}" if self.history == KEEP_LAST else "keep all"
        return f"{self.reliability.replace('_', ' ')}, {history}, {self.durability.replace('_', ' ')}"


# Publisher profiles (what every publisher of the topic offers).
# 5 s of samples at 1 kHz: a subscriber whose process stalls (CPU starvation, a debugger) for that long still
# gets every sample; the writer keeps them until acknowledged (a 3 s stall with 1 s kept lost 2 s of data)
SENSOR_QOS = QosSpec(RELIABLE, 5000, VOLATILE)
EVENT_QOS = QosSpec(RELIABLE, 100, TRANSIENT_LOCAL)  # late joiners still get the trial's events / steps
LATCHED_QOS = QosSpec(RELIABLE, 1, TRANSIENT_LOCAL)  # one current value (trial metadata)
DIAGNOSTICS_QOS = QosSpec(RELIABLE, 10, VOLATILE)
CLOCK_QOS = QosSpec(RELIABLE, 10, VOLATILE)

# Subscriber queues deeper than the publisher's, where the subscriber must not drop samples while busy.
ANALYSIS_QUEUE_DEPTH = 10000  # live gait analysis: 10 s at 1 kHz, so a node starved of CPU catches up
RECORDER_QUEUE_DEPTH = 20000  # recorder default (parameter queue_depth): 20 s at 1 kHz of slack
# Live displays (monitor, Foxglove bridge) keep 1 s: behind, they show the present rather than catch up.
DISPLAY_QUEUE_DEPTH = 1000


def bag_name(name: str) -> str:
    """``walker/encoders`` or ``/walker/encoders`` -> ``/walker/encoders``."""
    return "/" + name.lstrip("/")


@dataclass(frozen=True)
class Topic:
    """One topic of the contract."""

    name: str  # as a node creates it: relative (namespaced) or absolute ("/diagnostics")
    msgtype: str  # ROS 2 interface name, "pkg/msg/Type"
    qos: QosSpec
    frame_id: str  # header.frame_id; "" when the message has no header frame
    units: str  # field units, SI
    publishers: str  # "sim", "daq", "both", "analysis", "recorder", ...

    @property
    def bag_name(self) -> str:
        """The absolute name under which the topic is stored in a bag (namespace ``/``)."""
        return bag_name(self.name)

    @property
    def package(self) -> str:
        return self.msgtype.split("/", 1)[0]

    @property
    def type_name(self) -> str:
        return self.msgtype.rsplit("/", 1)[-1]

    @property
    def short_type(self) -> str:
        """``sensor_msgs/JointState`` (the README's spelling)."""
        return f"{self.package}/{self.type_name}"


@dataclass(frozen=True)
class Service:
    name: str
    srvtype: str
    provider: str


ENCODERS = Topic(
    "walker/encoders", "sensor_msgs/msg/JointState", SENSOR_QOS, "hip", "name = [leg1, leg2]; position rad", "both"
)
ACCELEROMETER = Topic(
    "walker/accelerometer",
    "sensor_msgs/msg/Imu",
    SENSOR_QOS,
    "accelerometer",
    "linear_acceleration m/s^2 (specific force)",
    "both",
)
INCLINOMETER = Topic(
    "walker/inclinometer",
    "walker_msgs/msg/Inclination",
    SENSOR_QOS,
    "inclinometer",
    "angle rad, angle_variance rad^2",
    "both",
)
GROUND_TRUTH_STATE = Topic(
    "walker/ground_truth/state", "walker_msgs/msg/ModelState", SENSOR_QOS, "ramp", "SI (m, rad, m/s, rad/s, N)", "sim"
)
GROUND_TRUTH_STEPS = Topic(
    "walker/ground_truth/steps", "walker_msgs/msg/GaitStep", EVENT_QOS, "ramp", "s, m, m/s, rad", "sim"
)
EVENTS = Topic(
    "walker/events",
    "walker_msgs/msg/TrialEvent",
    EVENT_QOS,
    "ramp",
    "detail: JSON object (message + structured fields)",
    "both",
)
GAIT_STEPS = Topic("walker/gait/steps", "walker_msgs/msg/GaitStep", EVENT_QOS, "ramp", "s, m, m/s, rad", "analysis")
GAIT_SUMMARY = Topic(
    "walker/gait/summary", "walker_msgs/msg/GaitSummary", EVENT_QOS, "ramp", "s, m, m/s, steps/min", "analysis"
)
TRIAL_METADATA = Topic(
    "walker/trial_metadata", "std_msgs/msg/String", LATCHED_QOS, "", "JSON (walker_trial/1)", "recorder, replay"
)
DIAGNOSTICS = Topic(
    "/diagnostics",
    "diagnostic_msgs/msg/DiagnosticArray",
    DIAGNOSTICS_QOS,
    "",
    "per-node status and values",
    "every node",
)
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", CLOCK_QOS, "", "sim time, s", "sim, replay")

TOPICS: tuple[Topic, ...] = (
    ENCODERS,
    ACCELEROMETER,
    INCLINOMETER,
    GROUND_TRUTH_STATE,
    GROUND_TRUTH_STEPS,
    EVENTS,
    GAIT_STEPS,
    GAIT_SUMMARY,
    TRIAL_METADATA,
    DIAGNOSTICS,
    CLOCK,
)
SENSOR_TOPICS: tuple[Topic, ...] = (ENCODERS, ACCELEROMETER, INCLINOMETER)  # the rig's and the sim's alike
# topics whose header.stamp is the sample / event time of the trial (the recorder stores that stamp as the bag
# timestamp, not the arrival time: its default header_stamp_topics); the analysis outputs are stamped on receipt
HEADER_STAMPED: tuple[Topic, ...] = (
    ENCODERS,
    ACCELEROMETER,
    INCLINOMETER,
    GROUND_TRUTH_STATE,
    GROUND_TRUTH_STEPS,
    EVENTS,
)

RESET = Service("walker/reset", "walker_msgs/srv/ResetSimulation", "sim")
CALIBRATE_ENCODERS = Service("walker/calibrate_encoders", "std_srvs/srv/Trigger", "daq")
CALIBRATE_INCLINOMETER = Service("walker/calibrate_inclinometer", "std_srvs/srv/Trigger", "daq")
MONITOR_SAVE_PNG = Service("walker/monitor/save_png", "std_srvs/srv/Trigger", "monitor")
SERVICES: tuple[Service, ...] = (RESET, CALIBRATE_ENCODERS, CALIBRATE_INCLINOMETER, MONITOR_SAVE_PNG)

# Foxglove-side channel names: NOT ROS topics. The Foxglove node serves them over its WebSocket only (foxglove-sdk
# channels, never on DDS, never in a bag); the Foxglove layout (walker_analysis.visual.layout) plots them.
FOXGLOVE_SCENE = "/walker/foxglove/scene"  # foxglove.SceneUpdate
FOXGLOVE_TF = "/walker/foxglove/tf"  # foxglove.FrameTransforms
FOXGLOVE_SIGNALS = "/walker/foxglove/signals"  # JSON: alpha rad, |a| m/s^2, inclination rad
FOXGLOVE_HEEL_STRIKES = "/walker/foxglove/heel_strikes"  # JSON, measured heel strikes
FOXGLOVE_TRUE_HEEL_STRIKES = "/walker/foxglove/true_heel_strikes"  # JSON, true (ground-truth) heel strikes
FOXGLOVE_CHANNELS: tuple[str, ...] = (
    FOXGLOVE_SCENE,
    FOXGLOVE_TF,
    FOXGLOVE_SIGNALS,
    FOXGLOVE_HEEL_STRIKES,
    FOXGLOVE_TRUE_HEEL_STRIKES,
)

# Trial event names (walker/events ``event``)
EVENT_NAMES = (
    "started",
    "reset",
    "fell",
    "finished",
    "fault",
    "data_gap",
    "recovered",
    "resumed",
    "calibrated",
    "stopped",
    "first_sample",  # the rig's first published sample (stamp): it starts streaming after its started event
)

_BY_BAG_NAME = {t.bag_name: t for t in TOPICS}


def by_name(name: str) -> Topic | None:
    """The contract topic named ``name`` (relative or absolute, namespace ``/``), or None."""
    return _BY_BAG_NAME.get(bag_name(name))


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return _plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else value
    return value


def event_detail(message: str, **fields: Any) -> str:
    """The ``detail`` of a TrialEvent: a JSON object with ``message`` (for people) and structured fields."""
    return json.dumps(_plain({"message": message, **fields}), sort_keys=True)


def parse_event_detail(detail: str) -> dict[str, Any]:
    """The fields of a TrialEvent ``detail``; free text (older bags, other publishers) -> ``{"message": text}``."""
    text = (detail or "").strip()
    if text.startswith("{"):
        try:
            data = json.loads(text)
        except ValueError:
            data = None
        if isinstance(data, dict):
            data.setdefault("message", "")
            return data
    return {"message": detail or ""}
