"""ROS 2 node ``walker_record`` (``walker-record`` / ``ros2 run walker_daq record``): trials as bags.

Subscribes (``raw=True``: the CDR bytes go to the bag untouched) to the walker's sensor, ground-truth,
step and event topics and ``/diagnostics`` -- or a selection -- and writes a rosbag2 bag (mcap by
default, sqlite3 on request) with :class:`walker_daq.bags.writer.BagWriter`: message
definitions and RIHS01 type hashes in the bag, flushed every ``flush_period`` s so a SIGKILL loses at
most that much (``walker-bag repair`` then rebuilds the index), SIGINT/SIGTERM close it cleanly.

Parameters: the table :data:`walker_daq.nodes.recorder_params.SPEC` (``walker-record --help``,
docs/node_parameters.md). A bag that cannot be created (``output`` exists, or its directory cannot be made)
refuses the start: ``refusing to start: cannot record to PATH: REASON``, exit status 2.

Topic names are relative (``-r __ns:=/rig2`` records /rig2/walker/...) and stored in the bag relative to the
recorder's namespace (``/walker/encoders``), so a bag does not depend on where it was recorded.

Default topics: walker/encoders, walker/accelerometer, walker/inclinometer, walker/ground_truth/state,
walker/ground_truth/steps, walker/events, /diagnostics. The trial metadata
(:mod:`walker_daq.bags.metadata`) goes to ``walker/trial_metadata`` in the bag (and is published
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
A storage error while recording (disk full) is logged, reported with level ERROR, and recording
stops; the node keeps running (the rest of the graph is not affected) and the bag written so far
stays readable.

The node is the ROS side only (parameters, subscriptions, discovery, QoS, the simulator's parameter service,
diagnostics); what happens to a message once it arrives (stamps, time base, loss counting, spans, metadata
adoption, writing) is :class:`walker_daq.bags.recording.RecordingSession`, tested without DDS.
"""

from __future__ import annotations

import json
import math
import time
import uuid
from pathlib import Path
from typing import Any

try:
    import rclpy
    import rclpy.executors
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.srv import GetParameters
    from rclpy.client import Client
    from rclpy.clock import Clock, ClockType
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.node import Node
    from rclpy.parameter import parameter_value_to_python
    from rclpy.task import Future
    from std_msgs.msg import String
except ImportError as exc:  # pragma: no cover
    raise SystemExit(
        f"walker-record needs ROS 2 (rclpy): {exc}. Run `make setup` and `source .venv/walker_env.sh`."
    ) from exc

from walker_daq.bags.metadata import CUSTOM_DATA_KEY
from walker_daq.bags.recording import RecordingSession, TopicStats, default_output, initial_metadata, recorder_info
from walker_daq.bags.sim_query import SimParameterQuery
from walker_daq.bags.typestore import walker_typestore
from walker_daq.bags.writer import BagWriteError, BagWriter
from walker_daq.errors import WalkerDaqError
from walker_daq.nodes.recorder_params import SPEC
from walker_ros import contract as C
from walker_ros.messages import msg_class
from walker_ros.node import exit_now, run_node
from walker_ros.qos import from_profile, to_profile

DEFAULT_TOPICS = [
    t.name
    for t in (
        C.ENCODERS,
        C.ACCELEROMETER,
        C.INCLINOMETER,
        C.GROUND_TRUTH_STATE,
        C.GROUND_TRUTH_STEPS,
        C.EVENTS,
        C.DIAGNOSTICS,
    )
]
BATCH_WAIT = 0.004  # s to let messages queue up after a callback that recorded (see _subscribe)


class CannotRecord(WalkerDaqError, ValueError):
    """The bag cannot be created (the output exists, or cannot be made): the recorder refuses to start."""


def _float_param(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


class RecorderNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("walker_record", **kwargs)
        SPEC.declare(self)  # the table: types, ranges, choices, unknown names refused
        self._bag_names: dict[str, str] = {}
        self._bag_owner: dict[str, str] = {}  # bag topic name -> the graph topic recorded under it
        self._draining: list[tuple[Any, str, TopicStats]] = []
        self._draining_now = False
        # housekeeping runs on the steady clock: with use_sim_time a paused or absent /clock must not stop
        # flushing, discovery or diagnostics
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        p = lambda name: self.get_parameter(name).value  # noqa: E731
        self.instance = uuid.uuid4().hex
        self.typestore = walker_typestore()
        self._subs: dict[str, Any] = {}
        self._started_wall = time.monotonic()
        self.queue_depth = int(p("queue_depth"))
        mode = str(p("timestamps"))
        if mode not in ("header", "receive"):
            raise ValueError(f"timestamps must be 'header' or 'receive', got {mode!r}")
        self.header_topics = {self._fq(t) for t in p("header_stamp_topics")} if mode == "header" else set()
        self._type_mismatch: set[str] = set()
        self.problems: list[str] = []
        self.meta, user_set = initial_metadata(
            trial_label=str(p("trial_label")),
            source=str(p("source")),
            operator_notes=str(p("operator_notes")),
            calibration=str(p("calibration")),
            params=str(p("params")),
            ramp_angle=_float_param(p("ramp_angle")),
            metadata_json=str(p("metadata_json")),
            recorder=recorder_info(self.get_fully_qualified_name(), self.instance, mode),
        )
        self.output = Path(p("output") or default_output(self.meta.trial_label))
        self.session: RecordingSession | None = None
        self._start_error = ""
        self.pub_meta = self.create_publisher(String, C.TRIAL_METADATA.name, to_profile(C.TRIAL_METADATA))
        self.pub_diag = self.create_publisher(DiagnosticArray, C.DIAGNOSTICS.name, to_profile(C.DIAGNOSTICS))
        try:
            writer = BagWriter(
                self.output,
                storage=str(p("storage")),
                compression=str(p("compression")),
                typestore=self.typestore,
                flush_period=float(p("flush_period")),
                custom_data={CUSTOM_DATA_KEY: self.meta.to_json()},
            )
        except (BagWriteError, ValueError, OSError) as exc:
            # a recorder that cannot record refuses to start (exit 2): a launched trial must not run unrecorded
            raise CannotRecord(f"cannot record: {exc}") from None
        else:
            self.session = RecordingSession(
                writer,
                self.meta,
                clock_ns=self._now_ns,
                user_set=user_set,
                header_time_base=mode == "header",
                log=self.get_logger(),
                on_metadata=self._publish_metadata,
                on_fail=self._on_fail,
            )
            self.get_logger().info(f"recording to {self.output} ({writer.storage})")
        self._wanted = self._topic_specs([t for t in p("topics") if t.strip()] or DEFAULT_TOPICS)
        self._record_walker_types = bool(p("record_walker_types"))
        if self.session is not None:
            for topic, msgtype in self._wanted.items():
                if msgtype:
                    self._subscribe(topic, msgtype)
            self._discover()
            self.create_timer(0.5, self._discover, clock=self._wall)
            self.create_timer(min(0.25, float(p("flush_period"))), self._tick, clock=self._wall)
        self.create_subscription(
            String, C.TRIAL_METADATA.name, self._on_upstream_metadata, to_profile(C.TRIAL_METADATA)
        )
        self._sim_client: Client[Any, Any] | None = None
        if p("sim_node"):
            name = str(p("sim_node")).strip("/")
            # (relative: the simulator in the recorder's namespace)
            self._sim_client = self.create_client(GetParameters, f"{name}/get_parameters")
        self._sim = SimParameterQuery(self._send_sim_request)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._wall)
        self._publish_metadata(self.meta.to_json())
        duration = float(p("duration"))
        self.done: Future[bool] = Future()
        if duration > 0:
            self.create_timer(duration, self._on_duration, clock=self._wall)

    # --- state (the session's; "error" when the bag could not even be created) -------------------
    @property
    def state(self) -> str:
        return self.session.state if self.session is not None else "error"

    @property
    def error(self) -> str:
        return self.session.error if self.session is not None else self._start_error

    @property
    def stats(self) -> dict[str, TopicStats]:
        return self.session.stats if self.session is not None else {}

    @property
    def messages_lost(self) -> int:
        return self.session.messages_lost if self.session is not None else 0

    @property
    def messages_recorded(self) -> int:
        return self.session.messages_recorded if self.session is not None else 0

    # --- set-up --------------------------------------------------------------------------------
    def _fq(self, topic: str) -> str:
        return self.resolve_topic_name(topic.split(":", 1)[0].strip())

    def _bag(self, fq: str) -> str:
        """Name in the bag: relative to the recorder's namespace (a bag does not depend on where it was recorded;
        the replay node publishes it relative to its own namespace)."""
        name = self._bag_names.get(fq)
        if name is None:
            ns = self.get_namespace()
            name = self._bag_names[fq] = fq[len(ns) :] if ns != "/" and fq.startswith(ns + "/") else fq
        return name

    def _topic_specs(self, entries: list[str]) -> dict[str, str]:
        specs: dict[str, str] = {}
        for entry in entries:
            entry = entry.strip()
            if not entry:
                continue
            name, _, msgtype = entry.partition(":")
            topic = self._fq(name)
            known = C.by_name(self._bag(topic))
            specs[topic] = msgtype.strip() or (known.msgtype if known else "")  # "" = type from discovery
        return specs

    # --- subscriptions -------------------------------------------------------------------------
    def _subscribe(self, topic: str, msgtype: str, qos: C.QosSpec | None = None) -> None:
        session = self.session
        if topic in self._subs or session is None or not session.recording:
            return
        name = self._bag(topic)
        if name == C.TRIAL_METADATA.bag_name:
            return  # the recorder writes the trial metadata itself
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
        owner = self._bag_owner.setdefault(name, topic)
        if owner != topic:
            self.get_logger().error(f"not recording {topic}: its name in the bag, {name}, is {owner}'s")
            self._subs[topic] = None
            return
        known = C.by_name(name)
        offered = qos or (known.qos if known else C.SENSOR_QOS)
        # the bag stores the publishers' QoS; the subscription queues more (slack when the recorder is starved
        # of CPU for a while: a full KEEP_LAST queue drops the oldest message)
        stats = session.add_topic(topic, name, msgtype, offered, header_stamped=topic in self.header_topics)
        if stats is None:
            return

        def callback(data: bytes, info: Any) -> None:
            try:
                self._record(topic, data, info)
                self._drain_all()
            except Exception as exc:  # noqa: BLE001 - a bug must not stop the recording of the other topics
                self._record_error(topic, stats, exc)
            # Batching: let the next messages queue up for a moment (the subscriptions hold them), so that one
            # callback takes a few ms of messages instead of one: most of the recorder's CPU time at
            # 4 x 1 kHz is the per-callback cost. Costs at most BATCH_WAIT of latency.
            time.sleep(BATCH_WAIT)

        def lost(event: Any) -> None:
            stats.event_lost += int(getattr(event, "total_count_change", 0))

        # (no default event handlers: each one is another wait-set entry on every executor iteration)
        sub = self.create_subscription(
            cls,
            topic,
            callback,
            to_profile(offered, depth=max(offered.depth, self.queue_depth)),
            raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=lost, use_default_callbacks=False),
        )
        self._draining.append((sub, topic, stats))
        self._subs[topic] = sub
        self.get_logger().info(f"recording {topic} ({msgtype})")

    def _record_error(self, topic: str, stats: TopicStats, exc: BaseException) -> None:
        stats.errors += 1
        if stats.errors == 1:
            self.get_logger().error(f"{topic}: message not recorded: {exc!r} (further errors counted)")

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
            for sub, topic, stats in self._draining:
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
                        self._record(topic, taken[0], taken[1])
                    except Exception as exc:  # noqa: BLE001
                        self._record_error(topic, stats, exc)
        finally:
            self._draining_now = False

    def _discover(self) -> None:
        if self.session is None or not self.session.recording:
            return
        missing = {t for t, ty in self._wanted.items() if not ty and t not in self._subs}
        for topic, types in self.get_topic_names_and_types():
            expected = self._wanted.get(topic)
            if expected and topic not in self._type_mismatch:
                wrong = sorted({i.topic_type for i in self.get_publishers_info_by_topic(topic)} - {expected})
                if wrong:
                    self._type_mismatch.add(topic)
                    text = (
                        f"{topic} is published as {', '.join(wrong)}, but recorded as {expected}: those messages "
                        f"are not recorded (topics:=['{topic}:TYPE'] records another type)"
                    )
                    self.get_logger().error(text)
                    self.problems.append(text)
            if topic in self._subs or not types:
                continue
            ns = self.get_namespace()
            mine = ns == "/" or topic.startswith(ns + "/")  # auto-discovery stays in the recorder's namespace
            if topic in missing or (
                self._record_walker_types
                and mine
                and types[0].startswith("walker_msgs/msg/")
                and self._bag(topic) != C.TRIAL_METADATA.bag_name
            ):
                self._subscribe(topic, types[0], self._qos_from_publishers(topic))

    def _qos_from_publishers(self, topic: str) -> C.QosSpec:
        """Like rosbag2: reliable / transient_local only if every publisher offers it."""
        offered = [from_profile(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)]
        if not offered:
            known = C.by_name(self._bag(topic))
            return known.qos if known else C.SENSOR_QOS
        reliable = all(q.reliability == C.RELIABLE for q in offered)
        latched = all(q.latched for q in offered)
        return C.QosSpec(
            C.RELIABLE if reliable else C.BEST_EFFORT, C.SENSOR_QOS.depth, C.TRANSIENT_LOCAL if latched else C.VOLATILE
        )

    # --- messages ------------------------------------------------------------------------------
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _record(self, topic: str, data: bytes, info: Any) -> None:
        event = self.session.on_message(topic, data, info) if self.session is not None else None
        if event is None:
            return
        if event.event in ("started", "reset", "finished", "fell"):
            self.get_logger().info(f"trial event {event.event}: {C.parse_event_detail(event.detail)['message']}")
        if event.event in ("started", "reset"):
            # (re)ask now, or at the next tick when not yet reachable (a reset may come with new parameters)
            self._sim.restart()
            self._ask_sim()

    def _publish_metadata(self, text: str) -> None:
        self.pub_meta.publish(String(data=text))

    # --- trial metadata from the simulator / an upstream recorder or replayer ----------------------
    def _ask_sim(self) -> None:
        """Ask the simulator for the parameters that describe the trial (:class:`SimParameterQuery`; answers
        are applied by _tick)."""
        if self._sim_client is not None and self._sim_client.service_is_ready():
            self._sim.ask()

    def _send_sim_request(self, names: list[str], done: Any) -> None:
        client = self._sim_client
        assert client is not None  # asked only with a client (_ask_sim)

        def answered(future: Any) -> None:
            try:
                values = [parameter_value_to_python(v) for v in future.result().values]
            except Exception:  # noqa: BLE001 - no answer (the simulator went away)
                values = None
            done(values)

        client.call_async(GetParameters.Request(names=names)).add_done_callback(answered)

    def _publisher_node(self, topic: str, info: Any) -> str | None:
        """Name of the node that published a message (from its publisher GID), None if unknown."""
        gid = info.get("publisher_gid") if isinstance(info, dict) else None
        data = bytes(gid["data"]) if isinstance(gid, dict) and "data" in gid else b""
        if not data:
            return None
        for endpoint in self.get_publishers_info_by_topic(topic):
            if bytes(endpoint.endpoint_gid)[: len(data)] == data:
                return endpoint.node_name
        return None

    def _on_sim_parameters(self, params: dict[str, Any]) -> None:
        assert self._sim_client is not None  # polled only with a client (_tick)
        if self.session is not None and self.session.adopt_sim_parameters(params):
            self.get_logger().info(f"trial metadata: parameters of the simulator {self._sim_client.srv_name[:-15]}")

    def _on_upstream_metadata(self, msg: Any, info: Any) -> None:
        """Trial metadata published by a replay: the trial being recorded again is that one.

        Another recorder running at the same time publishes its metadata too: that is not adopted.
        """
        try:
            upstream = json.loads(msg.data)
        except ValueError:
            return
        if not isinstance(upstream, dict) or self.session is None:
            return
        if upstream.get("recorder", {}).get("instance") == self.instance:
            return
        if self._publisher_node(self.resolve_topic_name(C.TRIAL_METADATA.name), info) == self.get_name():
            return  # a live recorder (same node name), not a replay
        self.session.adopt_upstream(upstream)

    # --- housekeeping ---------------------------------------------------------------------------
    def _tick(self) -> None:
        if self.session is not None:
            self.session.tick()
        if self._sim_client is not None:
            answers = self._sim.poll()
            if answers is not None:
                self._on_sim_parameters(answers)
            if not self._sim.asked and self._sim_client.service_is_ready():
                self._ask_sim()

    def _on_fail(self, message: str) -> None:
        """The session stopped recording (storage error): unsubscribe, the node stays up."""
        self._draining = []
        for topic, sub in list(self._subs.items()):
            if sub is not None:
                self.destroy_subscription(sub)
            self._subs[topic] = None

    def _publish_diagnostics(self) -> None:
        elapsed = max(1e-9, time.monotonic() - self._started_wall)
        w = self.session.writer if self.session is not None else None
        message = self.error or f"{self.state}: {self.output}"
        level = DiagnosticStatus.ERROR if self.state == "error" else DiagnosticStatus.OK
        if self.problems and level == DiagnosticStatus.OK:
            level, message = DiagnosticStatus.WARN, f"{message}; {self.problems[-1]}"
        status = DiagnosticStatus(
            level=level,
            name=f"{self.get_fully_qualified_name().lstrip('/')}: recorder",
            hardware_id="walker_record",
            message=message,
        )
        values = [
            ("state", self.state),
            ("output", str(self.output)),
            ("storage", w.storage if w else ""),
            ("messages_recorded", str(self.messages_recorded)),
            ("messages_lost", str(self.messages_lost)),
            ("messages_written", str(w.messages_written if w else 0)),
            ("bytes_written", str(w.bytes_written if w else 0)),
            ("mean_message_rate_hz", f"{self.messages_recorded / elapsed:.1f}"),
        ]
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

    def shutdown(self) -> None:
        """(run_node, before the node is destroyed) close the bag, whatever ended the spinning."""
        self.close()

    TAIL_DRAIN_S = 0.5  # s: at most this long taking what the topics still hold when recording stops

    def _drain_tail(self) -> None:
        """Record what was received but not yet taken when the spinning stopped (a signal, the duration): take
        until two passes 20 ms apart find nothing, for at most TAIL_DRAIN_S (publishers may still be going)."""
        deadline, idle = time.monotonic() + self.TAIL_DRAIN_S, 0
        while idle < 2 and time.monotonic() < deadline:
            before = self.messages_recorded
            self._drain_all()
            idle = idle + 1 if self.messages_recorded == before else 0
            if idle:
                time.sleep(0.02)

    def close(self) -> None:
        if self.session is None:
            return
        if self.session.recording:
            self._drain_tail()
        # (not the node's logger: after SIGINT the context is gone and /rosout with it)
        log = rclpy.logging.get_logger("walker_record")
        try:
            closed = self.session.close()
        except BagWriteError as exc:
            log.error(str(exc))
            return
        if closed is not None:
            log.info(
                f"closed {self.output}: {self.session.writer.messages_written} messages, {self.messages_lost} lost"
            )


def _finish(node: RecorderNode) -> int:
    node.close()
    return 1 if node.state == "error" else 0  # exit status 1 after a recording error


def main(argv: list[str] | None = None) -> int:
    # SingleThreadedExecutor, not run_node's default EventsExecutor: the callbacks take the MessageInfo (loss
    # counting by sequence number, the upstream metadata's publisher), which that executor cannot pass here
    return run_node(
        RecorderNode,
        "walker_record",
        argv,
        spec=SPEC,
        refuse=(ValueError, OSError),
        until=lambda node: node.done.done(),
        finish=_finish,
        executor=rclpy.executors.SingleThreadedExecutor,
    )


if __name__ == "__main__":
    exit_now(main())
