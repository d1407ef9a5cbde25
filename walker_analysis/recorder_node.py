"""ROS 2 node ``walker_record`` (``walker-record`` / ``ros2 run walker_analysis record``): trials as bags.

Subscribes (``raw=True``: the CDR bytes go to the bag untouched) to the walker's sensor, ground-truth,
step and event topics and ``/diagnostics`` -- or a selection -- and writes a rosbag2 bag (mcap by
default, sqlite3 on request) with :class:`walker_analysis.bags.writer.BagWriter`: message
definitions and RIHS01 type hashes in the bag, flushed every ``flush_period`` s so a SIGKILL loses at
most that much (``walker-bag repair`` then rebuilds the index), SIGINT/SIGTERM close it cleanly.

Parameters (``--ros-args -p name:=value``):

=========================  ===============================================================================
``output``                 bag directory (must not exist); "" = ``walker_<label>_<YYYYmmdd-HHMMSS>`` here
``storage``                ``mcap`` (default) or ``sqlite3``
``topics``                 topics to record ("name" or "name:pkg/msg/Type"); [] = the default set below
``record_walker_types``    also record any discovered topic of a ``walker_msgs`` type (true)
``timestamps``             bag timestamp of each message: ``header`` (default: header.stamp for the
                           ``header_stamp_topics``, the recorder clock for the others) or ``receive``
``header_stamp_topics``    topics whose header.stamp is their sample/event time (the contract's six)
``flush_period``           s between writes through to the OS (0.5)
``queue_depth``            subscription queue per topic (10000: 10 s at 1 kHz of slack when starved of CPU)
``duration``               stop after this many wall seconds (0 = until SIGINT/SIGTERM)
``trial_label``            e.g. ``L#4``
``params``                 walker parameter set (name or YAML); "" = the one the simulator reports
``operator_notes``         free text
``calibration``            JSON/YAML mapping or a path to a JSON/YAML file
``ramp_angle``             rad; NaN = from the parameter set
``source``                 ``simulation``/``rig``/...; "" = ``simulation`` once a simulator is seen, else ``rig``
``sim_node``               node whose parameters describe a simulated trial (``walker_sim``; "" = don't ask)
``metadata_json``          extra metadata fields (JSON object)
=========================  ===============================================================================

Topic names are relative (``-r __ns:=/rig2`` records /rig2/walker/...) and stored in the bag relative to the
recorder's namespace (``/walker/encoders``), so a bag does not depend on where it was recorded.

Default topics: walker/encoders, walker/accelerometer, walker/inclinometer, walker/ground_truth/state,
walker/ground_truth/steps, walker/events, /diagnostics. The trial metadata
(:mod:`walker_analysis.bags.metadata`) goes to ``walker/trial_metadata`` in the bag (and is published
latched) and to ``metadata.yaml`` custom_data.

Recording a replay: the trial metadata the replay node republishes (``walker/trial_metadata``) is adopted
(label, parameters, simulation, ...; the parameters set here win; ``extra.upstream_recorder`` names the
original recording), that of another live recorder is not. Discovered ``walker_msgs`` topics are recorded
only inside the recorder's namespace. Messages are taken in batches (one executor pass every few ms), which
keeps the CPU load at 4 x 1 kHz at ~16 % of a core. Exit status: 0, or 1 after a recording error.

Diagnostics (``/diagnostics``, 1 Hz, name ``walker_record: recorder``, with the namespace in front when the
node runs in one): state, output, messages recorded / lost (per topic too, and each topic's matched
publishers), bytes, rate. ``messages_lost`` counts the gaps in each publisher's sequence numbers (or the
middleware's message-lost events where those report more), like rosbag2's recorder.
A storage error (disk full, unwritable path) is logged, reported with level ERROR, and recording
stops; the node keeps running (the rest of the graph is not affected) and the bag written so far
stays readable.
"""

from __future__ import annotations

import datetime as _dt
import importlib
import json
import math
import re
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import rclpy
    import rclpy.executors
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import ParameterDescriptor
    from rcl_interfaces.srv import GetParameters
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.node import Node
    from rclpy.parameter import parameter_value_to_python
    from rclpy.clock import Clock, ClockType
    from rclpy.task import Future
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
except ImportError as exc:  # pragma: no cover
    raise SystemExit(f"walker-record needs ROS 2 (rclpy): {exc}. Run `make setup` and `source .venv/walker_env.sh`.")

from walker_analysis.bags.metadata import (CUSTOM_DATA_KEY, METADATA_TOPIC, METADATA_TYPE, TOPIC_STATS_KEY,
                                           TrialMetadata, now_iso,
                                           parse_calibration, parse_started_detail, software_info)
from walker_analysis.bags.typestore import walker_typestore
from walker_daq.contract import parse_event_detail
from walker_analysis.bags.writer import BagWriteError, BagWriter
from walker_sim.ros_spin import enable_stack_dumps

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
EVENT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAG_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: topic -> (type, subscription QoS, QoS stored in the bag as the offered one)
KNOWN_TOPICS: dict[str, tuple[str, QoSProfile]] = {
    "/walker/encoders": ("sensor_msgs/msg/JointState", SENSOR_QOS),
    "/walker/accelerometer": ("sensor_msgs/msg/Imu", SENSOR_QOS),
    "/walker/inclinometer": ("walker_msgs/msg/Inclination", SENSOR_QOS),
    "/walker/ground_truth/state": ("walker_msgs/msg/ModelState", SENSOR_QOS),
    "/walker/ground_truth/steps": ("walker_msgs/msg/GaitStep", EVENT_QOS),
    "/walker/events": ("walker_msgs/msg/TrialEvent", EVENT_QOS),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", DIAG_QOS),
    "/" + METADATA_TOPIC: (METADATA_TYPE, LATCHED_QOS),
    "/clock": ("rosgraph_msgs/msg/Clock", QoSProfile(depth=100)),
}
DEFAULT_TOPICS = ["walker/encoders", "walker/accelerometer", "walker/inclinometer", "walker/ground_truth/state",
                  "walker/ground_truth/steps", "walker/events", "/diagnostics"]
HEADER_STAMP_TOPICS = ["walker/encoders", "walker/accelerometer", "walker/inclinometer",
                       "walker/ground_truth/state", "walker/ground_truth/steps", "walker/events"]
SIM_PARAMETERS = ["params", "model", "impact_variant", "initial_state", "sample_rate", "real_time", "rate_factor",
                  "duration", "seed", "publish_ground_truth", "encoder_counts_per_rev", "accel_noise_std",
                  "accel_range_g", "accel_mount_distance", "inclinometer_noise_std_deg", "heel_strike_timeout"]
CLOCK_SKEW_LIMIT_NS = 600 * 10**9
BATCH_WAIT = 0.004   # s to let messages queue up after a busy executor pass (see main)   # header stamps this far from the recorder clock: other time base


def msg_class(msgtype: str) -> Any:
    """Python class of a ROS type name like ``sensor_msgs/msg/Imu``."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def header_stamp_ns(data: bytes) -> int | None:
    """header.stamp (ns) read straight from the CDR bytes of a message whose first field is a Header."""
    if len(data) < 12:
        return None
    little = data[1] & 1
    order = "little" if little else "big"
    sec = int.from_bytes(data[4:8], order, signed=True)
    nsec = int.from_bytes(data[8:12], order, signed=False)
    if nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


@dataclass
class TopicStats:
    msgtype: str
    count: int = 0
    bytes: int = 0
    errors: int = 0
    seq_lost: int = 0        # gaps in the publishers' sequence numbers
    event_lost: int = 0      # the middleware's message-lost events (the same losses, where it reports them)
    last_seq: dict[bytes, int] = field(default_factory=dict)

    @property
    def lost(self) -> int:
        return max(self.seq_lost, self.event_lost)


def _float_param(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


class RecorderNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("walker_record", **kwargs)
        self._declare()
        self._bag_names: dict[str, str] = {}
        self._bag_owner: dict[str, str] = {}     # bag topic name -> the graph topic recorded under it
        self._draining: list[tuple[Any, str, TopicStats, bool]] = []
        self._draining_now = False
        # housekeeping runs on the steady clock: with use_sim_time a paused or absent /clock must not stop
        # flushing, discovery or diagnostics
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        p = lambda name: self.get_parameter(name).value  # noqa: E731
        self._lock = threading.RLock()
        self.instance = uuid.uuid4().hex
        self.typestore = walker_typestore()
        self.state = "starting"
        self.level = DiagnosticStatus.OK
        self.error: str = ""
        self.stats: dict[str, TopicStats] = {}
        self._subs: dict[str, Any] = {}
        self._started_wall = time.monotonic()
        self.queue_depth = int(p("queue_depth"))
        self.mode = str(p("timestamps"))
        if self.mode not in ("header", "receive"):
            raise ValueError(f"timestamps must be 'header' or 'receive', got {self.mode!r}")
        self.header_topics = {self._fq(t) for t in p("header_stamp_topics")} if self.mode == "header" else set()
        self._clock_offset_ns: int | None = None if self.mode == "header" else 0
        self._pending: list[tuple[str, int, bytes]] = []   # receive-stamped messages before the time base is known
        self._pending_since = 0.0
        self._metadata_written = False
        self._metadata_dirty = False
        self._last_meta_json = ""
        self._last_bag_ns = 0
        self._time_went_back: set[str] = set()
        self._latched: set[str] = set()
        self._type_mismatch: set[str] = set()
        self.problems: list[str] = []
        self._spans: dict[str, list[int]] = {}   # topic -> [first, last, count] of the bag timestamps
        self.meta = self._initial_metadata()
        self.output = Path(p("output") or self._default_output())
        self.writer: BagWriter | None = None
        self.pub_meta = self.create_publisher(String, METADATA_TOPIC, LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        try:
            self.writer = BagWriter(self.output, storage=str(p("storage")), typestore=self.typestore,
                                    flush_period=float(p("flush_period")),
                                    custom_data={CUSTOM_DATA_KEY: self.meta.to_json()})
        except (BagWriteError, ValueError) as exc:
            self._fail(f"not recording: {exc}")
        else:
            self.state = "recording"
            self.get_logger().info(f"recording to {self.output} ({self.writer.storage})")
        self._wanted = self._topic_specs([t for t in p("topics") if t.strip()] or DEFAULT_TOPICS)
        self._record_walker_types = bool(p("record_walker_types"))
        if self.writer is not None:
            for topic, msgtype in self._wanted.items():
                if msgtype:
                    self._subscribe(topic, msgtype)
            self._discover()
            self.create_timer(0.5, self._discover, clock=self._wall)
            self.create_timer(min(0.25, float(p("flush_period"))), self._tick, clock=self._wall)
        self.create_subscription(String, METADATA_TOPIC, self._on_upstream_metadata, LATCHED_QOS)
        self._sim_client = None
        if p("sim_node"):
            name = str(p("sim_node")).strip("/")
            # (relative: the simulator in the recorder's namespace)
            self._sim_client = self.create_client(GetParameters, f"{name}/get_parameters")
        self._sim_asked = False
        self._sim_tries = 0
        self._sim_query: dict[str, Any] | None = None
        self._sim_answered: dict[str, Any] = {}
        self._sim_applied = 0
        self._sim_single: set[str] = set()
        self.create_timer(1.0, self._publish_diagnostics, clock=self._wall)
        self._publish_metadata()
        duration = float(p("duration"))
        self.done = Future()
        if duration > 0:
            self.create_timer(duration, self._on_duration, clock=self._wall)

    # --- set-up --------------------------------------------------------------------------------
    def _declare(self) -> None:
        d = lambda name, value, text: self.declare_parameter(name, value, ParameterDescriptor(description=text))  # noqa
        d("output", "", "bag directory (must not exist); empty = walker_<label>_<time> in the working directory")
        d("storage", "mcap", "mcap or sqlite3")
        d("topics", [""], "topics to record, 'name' or 'name:pkg/msg/Type'; empty = the default set")
        d("record_walker_types", True, "also record every discovered topic of a walker_msgs type")
        d("timestamps", "header", "bag timestamps: header (header.stamp of the header_stamp_topics) or receive")
        d("header_stamp_topics", HEADER_STAMP_TOPICS, "topics whose header.stamp is the sample time")
        d("flush_period", 0.5, "seconds between writes through to the OS (crash safety)")
        d("queue_depth", 10000, "subscription queue depth (messages per topic held while the recorder is busy)")
        d("duration", 0.0, "stop after this many wall seconds (0 = until stopped)")
        d("trial_label", "", "trial label, e.g. L#4")
        d("params", "", "walker parameter set (name or YAML path); empty = as reported by the simulator")
        d("operator_notes", "", "free text")
        d("calibration", "", "calibration: JSON/YAML mapping or path to a JSON/YAML file")
        d("ramp_angle", math.nan, "ramp angle, rad (NaN = from the parameter set)")
        d("source", "", "simulation, rig, ...; empty = simulation when a simulator is seen, else rig")
        d("sim_node", "walker_sim", "simulator node to ask for its parameters (empty = don't)")
        d("metadata_json", "", "extra metadata fields, a JSON object")

    def _fq(self, topic: str) -> str:
        return self.resolve_topic_name(topic.split(":", 1)[0].strip())

    def _bag(self, fq: str) -> str:
        """Name in the bag: relative to the recorder's namespace (a bag does not depend on where it was recorded;
        the replay node publishes it relative to its own namespace)."""
        name = self._bag_names.get(fq)
        if name is None:
            ns = self.get_namespace()
            name = self._bag_names[fq] = fq[len(ns):] if ns != "/" and fq.startswith(ns + "/") else fq
        return name

    def _topic_specs(self, entries: list[str]) -> dict[str, str]:
        specs: dict[str, str] = {}
        for entry in entries:
            entry = entry.strip()
            if not entry:
                continue
            name, _, msgtype = entry.partition(":")
            topic = self._fq(name)
            msgtype = msgtype.strip() or KNOWN_TOPICS.get(self._bag(topic), ("", None))[0]
            specs[topic] = msgtype   # "" = type from discovery
        return specs

    def _default_output(self) -> str:
        label = re.sub(r"[^A-Za-z0-9_.-]+", "", self.meta.trial_label.replace("#", "")) or "trial"
        return f"walker_{label}_{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}"

    def _initial_metadata(self) -> TrialMetadata:
        p = lambda name: self.get_parameter(name).value  # noqa: E731
        meta = TrialMetadata(trial_label=str(p("trial_label")), source=str(p("source")),
                             operator_notes=str(p("operator_notes")), calibration=parse_calibration(str(p("calibration"))),
                             software=software_info())
        if p("params"):
            meta.set_params(str(p("params")))
            if p("trial_label"):
                meta.trial_label = str(p("trial_label"))
        ramp = _float_param(p("ramp_angle"))
        if not math.isnan(ramp):
            meta.ramp_angle = ramp
        if p("metadata_json"):
            extra = json.loads(str(p("metadata_json")))
            if not isinstance(extra, dict):
                raise ValueError("metadata_json must be a JSON object")
            known = TrialMetadata.from_dict(extra)
            for key in extra:
                if key in TrialMetadata.__dataclass_fields__ and key not in ("format",):
                    setattr(meta, key, getattr(known, key))
            meta.extra.update(known.extra)
        meta.recorder = {"node": self.get_fully_qualified_name(), "instance": self.instance,
                         "started_wall_time": now_iso(), "timestamps": str(p("timestamps"))}
        self._user_set = {k for k in ("trial_label", "source", "operator_notes", "calibration") if p(k)}
        if p("params"):
            self._user_set |= {"params_name", "walker_params"}
        if not math.isnan(ramp):
            self._user_set.add("ramp_angle")
        return meta

    # --- subscriptions -------------------------------------------------------------------------
    def _subscribe(self, topic: str, msgtype: str, qos: QoSProfile | None = None) -> None:
        if topic in self._subs or self.writer is None:
            return
        if self._bag(topic) == "/" + METADATA_TOPIC:
            return   # the recorder writes the trial metadata itself
        try:
            cls = msg_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            self.get_logger().error(f"cannot record {topic}: message type {msgtype} is not installed")
            self._subs[topic] = None
            return
        if msgtype not in self.typestore.fielddefs:
            self.get_logger().error(f"cannot record {topic}: no message definition of {msgtype} for the bag")
            self._subs[topic] = None
            return
        name = self._bag(topic)
        owner = self._bag_owner.setdefault(name, topic)
        if owner != topic:
            self.get_logger().error(f"not recording {topic}: its name in the bag, {name}, is {owner}'s")
            self._subs[topic] = None
            return
        offered = qos or KNOWN_TOPICS.get(name, (None, SENSOR_QOS))[1]
        # the bag stores the publishers' QoS; the subscription queues more (slack when the recorder is starved
        # of CPU for a while: a full KEEP_LAST queue drops the oldest message)
        sub_qos = QoSProfile(history=offered.history, depth=max(offered.depth, self.queue_depth),
                             reliability=offered.reliability, durability=offered.durability)
        try:
            self.writer.add_topic(self._bag(topic), msgtype, qos=offered)
        except BagWriteError as exc:
            self._fail(str(exc))
            return
        stats = self.stats[topic] = TopicStats(msgtype)
        if sub_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
            self._latched.add(topic)
        use_header = topic in self.header_topics and self._has_header(msgtype)

        def callback(data: bytes, info: Any) -> None:
            try:
                self._on_message(topic, stats, use_header, data, info)
                self._drain_all()
            except Exception as exc:  # noqa: BLE001 - a bug must not stop the recording of the other topics
                stats.errors += 1
                if stats.errors == 1:
                    self.get_logger().error(f"{topic}: message not recorded: {exc!r} (further errors counted)")

        def lost(event: Any) -> None:
            stats.event_lost += int(getattr(event, "total_count_change", 0))

        # (no default event handlers: each one is another wait-set entry on every executor iteration)
        sub = self.create_subscription(cls, topic, callback, sub_qos, raw=True, event_callbacks=SubscriptionEventCallbacks(
            message_lost=lost, use_default_callbacks=False))
        self._draining.append((sub, topic, stats, use_header))
        self._subs[topic] = sub
        self.get_logger().info(f"recording {topic} ({msgtype})")

    DRAIN_BATCH = 256

    def _drain_all(self) -> None:
        """Take the messages already queued on every recorded topic, in the callback of one of them.

        The executor hands over one message per subscription and wait-set pass, which costs more than
        recording it; the sensor topics arrive together, so one pass records them all, and when the
        recorder falls behind the batches grow and the cost per message drops. (Uses the rclpy 9
        subscription handle, as the executor does; without it: one message per callback.)
        """
        if self._draining_now:
            return
        self._draining_now = True
        try:
            for sub, topic, stats, use_header in self._draining:
                handle = getattr(sub, "handle", None)
                if handle is None or not hasattr(handle, "take_message"):
                    return
                for _ in range(self.DRAIN_BATCH):
                    try:
                        with handle:
                            taken = handle.take_message(sub.msg_type, True)
                    except Exception:  # noqa: BLE001 - destroyed (recording stopped)
                        break
                    if taken is None:
                        break
                    try:
                        self._on_message(topic, stats, use_header, taken[0], taken[1])
                    except Exception as exc:  # noqa: BLE001
                        stats.errors += 1
                        if stats.errors == 1:
                            self.get_logger().error(f"{topic}: message not recorded: {exc!r} (further errors counted)")
        finally:
            self._draining_now = False

    def _has_header(self, msgtype: str) -> bool:
        fields = self.typestore.fielddefs.get(msgtype, ((), ()))[1]
        return bool(fields) and fields[0][0] == "header"

    def _discover(self) -> None:
        if self.writer is None:
            return
        missing = {t for t, ty in self._wanted.items() if not ty and t not in self._subs}
        for topic, types in self.get_topic_names_and_types():
            expected = self._wanted.get(topic)
            if expected and topic not in self._type_mismatch:
                wrong = sorted({i.topic_type for i in self.get_publishers_info_by_topic(topic)} - {expected})
                if wrong:
                    self._type_mismatch.add(topic)
                    text = (f"{topic} is published as {', '.join(wrong)}, but recorded as {expected}: those messages "
                            f"are not recorded (topics:=['{topic}:TYPE'] records another type)")
                    self.get_logger().error(text)
                    self.problems.append(text)
            if topic in self._subs or not types:
                continue
            ns = self.get_namespace()
            mine = ns == "/" or topic.startswith(ns + "/")     # auto-discovery stays in the recorder's namespace
            if topic in missing or (self._record_walker_types and mine and types[0].startswith("walker_msgs/msg/")
                                    and self._bag(topic) != "/" + METADATA_TOPIC):
                qos = self._qos_from_publishers(topic)
                self._subscribe(topic, types[0], qos)

    def _qos_from_publishers(self, topic: str) -> QoSProfile:
        """Like rosbag2: reliable / transient_local only if every publisher offers it."""
        infos = self.get_publishers_info_by_topic(topic)
        if not infos:
            return KNOWN_TOPICS.get(self._bag(topic), (None, SENSOR_QOS))[1]
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    # --- messages ------------------------------------------------------------------------------
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_message(self, topic: str, stats: TopicStats, use_header: bool, data: bytes, info: Any) -> None:
        with self._lock:
            if self.writer is None or self.state != "recording":
                return
            self._count(stats, data, info)
            stamp = header_stamp_ns(data) if use_header else None
            if stamp is not None:
                if self._clock_offset_ns is None:
                    self._set_time_base(stamp)
                self._write(topic, stamp, data)
            else:
                now = self._now_ns()
                if self._clock_offset_ns is None:
                    if not self._pending:
                        self._pending_since = time.monotonic()
                    self._pending.append((topic, now, data))
                else:
                    self._write(topic, now + self._clock_offset_ns, data)
        if stats.msgtype == "walker_msgs/msg/TrialEvent":
            self._on_event_bytes(data)

    def _count(self, stats: TopicStats, data: bytes, info: Any) -> None:
        stats.count += 1
        stats.bytes += len(data)
        seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
        gid = info.get("publisher_gid") if isinstance(info, dict) else None
        if seq:
            key = bytes(gid["data"]) if isinstance(gid, dict) and "data" in gid else b""
            last = stats.last_seq.get(key)
            if last is not None and seq > last + 1:
                stats.seq_lost += seq - last - 1
            if last is None or seq > last:
                stats.last_seq[key] = seq

    def _set_time_base(self, stamp: int) -> None:
        """First header stamp: keep receive-stamped topics (diagnostics, ...) in the data's time base."""
        now = self._now_ns()
        offset = 0
        if abs(stamp - now) > CLOCK_SKEW_LIMIT_NS:
            offset = stamp - now
            self.get_logger().warning(
                f"header stamps are {offset * 1e-9:.0f} s away from the recorder clock (a simulation with "
                "real_time:=false? then run the recorder with use_sim_time:=true): receive-stamped topics "
                "are shifted into the header time base")
        self._clock_offset_ns = offset
        pending, self._pending = self._pending, []
        for topic, t, data in pending:
            self._write(topic, t + offset, data)

    def _write(self, topic: str, stamp: int, data: bytes) -> None:
        if not self._metadata_written:
            self._metadata_written = True
            self._write_metadata(stamp)
        name = self._bag(topic)
        span = self._spans.get(name)
        if span is not None and stamp < span[1] - 10**9 and topic not in self._time_went_back \
                and topic not in self._latched:
            # (per topic: time bases of different topics may differ; latched topics deliver old messages
            # to a late joiner by design)
            self._time_went_back.add(topic)
            self.get_logger().warning(f"{topic}: time went back by {(span[1] - stamp) * 1e-9:.3f} s "
                                      "(trial reset, or a clock jump); the bag holds out-of-order timestamps")
        self._last_bag_ns = max(self._last_bag_ns, stamp)
        if span is None:
            self._spans[name] = [stamp, stamp, 1]
        else:
            span[0], span[1], span[2] = min(span[0], stamp), max(span[1], stamp), span[2] + 1
        try:
            self.writer.write(name, stamp, data)
        except BagWriteError as exc:
            self._fail(str(exc))

    def _write_metadata(self, stamp: int | None = None) -> None:
        if self.writer is None or self.state != "recording":
            return
        self._metadata_dirty = False
        text = self._last_meta_json = self.meta.to_json()
        try:
            self.writer.set_custom_data(CUSTOM_DATA_KEY, text)
            if "/" + METADATA_TOPIC not in self.writer.topics:
                self.writer.add_topic("/" + METADATA_TOPIC, METADATA_TYPE, qos=LATCHED_QOS)
            data = bytes(self.typestore.serialize_cdr(self.typestore.types[METADATA_TYPE](data=text), METADATA_TYPE))
            t = stamp if stamp is not None else max(self._last_bag_ns, self._now_ns() + (self._clock_offset_ns or 0))
            self.writer.write("/" + METADATA_TOPIC, t, data)
        except BagWriteError as exc:
            self._fail(str(exc))

    def _metadata_changed(self) -> None:
        self.meta.recorder["topics"] = sorted(self._bag(t) for t in self.stats)
        self._publish_metadata()
        with self._lock:
            if self._metadata_written:
                self._write_metadata()
            else:
                self._metadata_dirty = True
                if self.writer is not None and self.state == "recording":
                    self.writer.set_custom_data(CUSTOM_DATA_KEY, self.meta.to_json())

    def _publish_metadata(self) -> None:
        self.pub_meta.publish(String(data=self.meta.to_json()))

    # --- trial metadata from the simulator / an upstream recorder or replayer ----------------------
    def _on_event_bytes(self, data: bytes) -> None:
        try:
            msg = self.typestore.deserialize_cdr(data, "walker_msgs/msg/TrialEvent")
        except Exception:  # noqa: BLE001
            return
        if msg.event in ("started", "reset", "finished", "fell"):
            self.get_logger().info(f"trial event {msg.event}: {parse_event_detail(msg.detail)['message']}")
        if msg.event not in ("started", "reset"):
            return
        info = parse_started_detail(msg.detail)
        if info:
            sim = dict(self.meta.simulation or {})
            sim.update(model=info["model"], initial_state=info.get("initial_state"), params=info["params"])
            self.meta.simulation = sim
            if "source" not in self._user_set:
                self.meta.source = "simulation"
            if "params_name" not in self._user_set and info["params"] != self.meta.params_name:
                try:
                    self.meta.set_params(info["params"])
                except Exception as exc:  # noqa: BLE001 - a YAML path of another machine, ...
                    self.meta.params_name = info["params"]
                    self.get_logger().warning(f"parameter set {info['params']!r} of the simulator not found: {exc}")
            self._metadata_changed()
        # (re)ask now, or at the next tick when not yet reachable (a reset may come with new parameters)
        self._sim_tries, self._sim_asked, self._sim_answered, self._sim_applied = 0, False, {}, 0
        self._ask_sim()

    def _ask_sim(self) -> None:
        """Ask the simulator for the parameters that describe the trial (answers are applied by _tick).

        GetParameters answers nothing at all when one of the names is unset, so the always-set parameters
        go in one request and the optional ones (initial_state, walker.* overrides) one by one. Requests
        sent right after discovery, or to a busy simulator, can go unanswered: unanswered names are asked
        again (10 tries, 3 s apart); what comes back is applied as it comes.
        """
        if self._sim_client is None or not self._sim_client.service_is_ready():
            return
        try:
            from walker_sim.params import ARRAY_FIELDS
        except ImportError:  # pragma: no cover
            ARRAY_FIELDS = ()
        optional = ["initial_state"] + [f"walker.{n}" for n in ARRAY_FIELDS]
        wanted = [n for n in SIM_PARAMETERS + optional if n not in self._sim_answered]
        if not wanted:
            return
        group = [n for n in wanted if n not in optional and n not in self._sim_single]
        requests = ([group] if group else []) + [[n] for n in wanted if n not in group]
        query: dict[str, Any] = {"asked_at": time.monotonic(), "pending": len(requests), "new": 0}
        self._sim_query = query
        self._sim_asked = True
        self._sim_tries += 1

        def done(names: list[str], future: Any) -> None:
            query["pending"] -= 1
            try:
                values = future.result().values
            except Exception:  # noqa: BLE001
                return
            if len(values) == len(names):
                for name, value in zip(names, values):
                    self._sim_answered[name] = parameter_value_to_python(value)
                    query["new"] += 1
            elif len(names) == 1:
                self._sim_answered[names[0]] = None      # unset on the simulator
            else:
                self._sim_single.update(names)            # one of them unset: ask one by one

        for names in requests:
            future = self._sim_client.call_async(GetParameters.Request(names=names))
            future.add_done_callback(lambda f, names=names: done(names, f))

    def _check_sim_query(self) -> None:
        """(from _tick) apply the simulator's answers that came in; ask again for the rest after 3 s."""
        known = sum(v is not None for v in self._sim_answered.values())
        if known != self._sim_applied:
            self._sim_applied = known
            self._on_sim_parameters(dict(self._sim_answered))
        query = self._sim_query
        if query is None or (query["pending"] and time.monotonic() - query["asked_at"] < 3.0):
            return
        self._sim_query = None
        self.get_logger().debug(f"simulator parameters: try {self._sim_tries}: {query['new']} new answers, "
                                f"{query['pending']} requests unanswered")
        if query["pending"] and self._sim_tries < 10:
            self._sim_asked = False      # ask the rest again at the next tick (late answers still count)

    def _on_sim_parameters(self, params: dict[str, Any]) -> None:
        params = {n: v for n, v in params.items() if v is not None}
        if not params:
            return
        overrides = {n[7:]: float(v) for n, v in params.items() if n.startswith("walker.")}
        sim = dict(self.meta.simulation or {})
        sim.update({n: (list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v)
                    for n, v in params.items() if not n.startswith("walker.")})
        if overrides:
            sim["walker_overrides"] = overrides
        if "initial_state" not in params and self.meta.walker_params:
            # unset = the parameter set's default, exactly (the event detail has 6 digits only)
            key = "initial_state_impact" if sim.get("model") == "impact" else "initial_state_hunt_crossley"
            default = self.meta.walker_params.get(key)
            if default is not None:
                sim["initial_state"] = list(default)
                sim["initial_state_source"] = "parameter set default"
        self.meta.simulation = sim
        self.get_logger().info(f"trial metadata: parameters of the simulator {self._sim_client.srv_name[:-15]}")
        if "source" not in self._user_set:
            self.meta.source = "simulation"
        if "params_name" not in self._user_set and params.get("params"):
            try:
                self.meta.set_params(str(params["params"]), **overrides)
                if "trial_label" in self._user_set:
                    self.meta.trial_label = str(self.get_parameter("trial_label").value)
            except Exception:  # noqa: BLE001
                pass
        self._metadata_changed()

    def _publisher_node(self, topic: str, info: Any) -> str | None:
        """Name of the node that published a message (from its publisher GID), None if unknown."""
        gid = info.get("publisher_gid") if isinstance(info, dict) else None
        data = bytes(gid["data"]) if isinstance(gid, dict) and "data" in gid else b""
        if not data:
            return None
        for endpoint in self.get_publishers_info_by_topic(topic):
            if bytes(endpoint.endpoint_gid)[:len(data)] == data:
                return endpoint.node_name
        return None

    def _on_upstream_metadata(self, msg: Any, info: Any) -> None:
        """Trial metadata published by a replay: the trial being recorded again is that one.

        Another recorder running at the same time publishes its metadata too: that is not adopted.
        """
        try:
            upstream = json.loads(msg.data)
        except ValueError:
            return
        if not isinstance(upstream, dict) or upstream.get("recorder", {}).get("instance") == self.instance:
            return
        publisher = self._publisher_node(self.resolve_topic_name(METADATA_TOPIC), info)
        if publisher == self.get_name():
            return      # a live recorder (same node name), not a replay
        up = TrialMetadata.from_dict(upstream)
        for name in TrialMetadata.__dataclass_fields__:
            if name in ("software", "recorder", "format") or name in self._user_set:
                continue
            value = getattr(up, name)
            if value not in (None, "", {}, []):
                setattr(self.meta, name, value)
        self.meta.extra["upstream_recorder"] = up.recorder
        self.meta.extra["upstream_software"] = up.software
        self._metadata_changed()

    # --- housekeeping ---------------------------------------------------------------------------
    def _tick(self) -> None:
        with self._lock:
            if self.writer is None or self.state != "recording":
                return
            if self._pending and time.monotonic() - self._pending_since > 1.0:
                self._set_time_base(self._now_ns())   # no header-stamped data: the recorder clock it is
            if self._metadata_dirty and self._metadata_written:
                self._write_metadata()
            try:
                self.writer.flush_if_due()
            except BagWriteError as exc:
                self._fail(str(exc))
        if self._sim_client is not None:
            self._check_sim_query()
            if not self._sim_asked and self._sim_client.service_is_ready():
                self._ask_sim()

    def _fail(self, message: str) -> None:
        if self.state == "error":
            return
        self.state, self.level, self.error = "error", DiagnosticStatus.ERROR, message
        self.get_logger().error(message)
        self._draining = []
        for topic, sub in list(self._subs.items()):
            if sub is not None:
                self.destroy_subscription(sub)
            self._subs[topic] = None

    @property
    def messages_lost(self) -> int:
        return sum(s.lost for s in self.stats.values())

    @property
    def messages_recorded(self) -> int:
        return sum(s.count for s in self.stats.values())

    def _publish_diagnostics(self) -> None:
        elapsed = max(1e-9, time.monotonic() - self._started_wall)
        w = self.writer
        message = self.error or f"{self.state}: {self.output}"
        level = self.level
        if self.problems and level == DiagnosticStatus.OK:
            level, message = DiagnosticStatus.WARN, f"{message}; {self.problems[-1]}"
        status = DiagnosticStatus(level=level, name=f"{self.get_fully_qualified_name().lstrip('/')}: recorder",
                                  hardware_id="walker_record",
                                  message=message)
        values = [("state", self.state), ("output", str(self.output)), ("storage", w.storage if w else ""),
                  ("messages_recorded", str(self.messages_recorded)), ("messages_lost", str(self.messages_lost)),
                  ("messages_written", str(w.messages_written if w else 0)),
                  ("bytes_written", str(w.bytes_written if w else 0)),
                  ("mean_message_rate_hz", f"{self.messages_recorded / elapsed:.1f}")]
        for topic, s in sorted(self.stats.items()):
            values.append((f"{topic}: messages", str(s.count)))
            values.append((f"{topic}: lost", str(s.lost)))
            sub = self._subs.get(topic)
            values.append((f"{topic}: publishers", str(sub.get_publisher_count() if sub is not None else 0)))
        status.values = [KeyValue(key=k, value=v) for k, v in values]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)

    def _on_duration(self) -> None:
        if not self.done.done():
            self.done.set_result(True)

    def close(self) -> None:
        with self._lock:
            if self._pending:
                self._set_time_base(self._now_ns())
            w, self.state = self.writer, ("closed" if self.state == "recording" else self.state)
            if w is not None and not w.closed:
                try:
                    if not self.meta.source:
                        self.meta.source = "rig"        # no simulator and no upstream recording seen
                    if self._metadata_written and self.meta.to_json() != self._last_meta_json:
                        self.state = "recording"
                        self._write_metadata()           # the final state of the metadata, also on the topic
                        self.state = "closed"
                    w.set_custom_data(CUSTOM_DATA_KEY, self.meta.to_json())
                    lost = {self._bag(t): st.lost for t, st in self.stats.items()}
                    w.set_custom_data(TOPIC_STATS_KEY, json.dumps(
                        {t: {"first_ns": a, "last_ns": b, "count": n, "lost": lost.get(t, 0)}
                         for t, (a, b, n) in self._spans.items()}, sort_keys=True))
                    w.close()
                except BagWriteError as exc:
                    rclpy.logging.get_logger("walker-record").error(str(exc))
                    return
                # (not the node's logger: after SIGINT the context is gone and /rosout with it)
                rclpy.logging.get_logger("walker-record").info(
                    f"closed {self.output}: {w.messages_written} messages, {self.messages_lost} lost")


def main(argv: list[str] | None = None) -> int:
    enable_stack_dumps()
    rclpy.init(args=argv if argv is not None else sys.argv)
    try:
        node = RecorderNode()
    except (ValueError, OSError) as exc:
        rclpy.logging.get_logger("walker_record").fatal(f"refusing to start: {exc}")
        rclpy.try_shutdown()
        return 2
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    rc = 0
    try:
        # Batching: after a pass that recorded messages, let the next ones queue up for a moment (the
        # subscriptions hold them): one executor pass per few ms instead of one per message, which is
        # most of the recorder's CPU time at 4 x 1 kHz. Costs at most BATCH_WAIT of latency.
        while rclpy.ok() and not node.done.done():
            before = node.messages_recorded
            executor.spin_once(timeout_sec=0.1)
            if node.messages_recorded != before:
                time.sleep(BATCH_WAIT)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.close()
        if node.state == "error":
            rc = 1
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
