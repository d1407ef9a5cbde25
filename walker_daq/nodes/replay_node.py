"""ROS 2 node ``walker_replay`` (``walker-replay`` / ``ros2 run walker_daq replay``): publish a bag.

Publishes the recorded topics of a bag with their original timing (bag timestamps), at a rate factor,
with loop, start offset, duration, pause/resume, and ``/clock`` (``rosgraph_msgs/Clock``) with the
recorded time base so ``use_sim_time`` consumers see the recorded time. The messages are the recorded
serialized bytes, published raw (unchanged); each topic gets the QoS it was recorded with
(durability, reliability, depth), so latched topics (events, steps, trial metadata) stay latched.

Parameters: the table :data:`walker_daq.nodes.replay_params.SPEC` (``walker-replay --help``,
docs/node_parameters.md). ``rate_factor`` and ``paused`` can be changed at run time (``ros2 param set``), and
the services ``~/pause``, ``~/resume`` (std_srvs/Trigger) and ``~/set_paused`` (std_srvs/SetBool) pause and
resume. Diagnostics on /diagnostics (``walker_replay: replay``).

Derived topics: a bag's ``walker/gait/*`` (the live analysis' results when it was recorded) and
``/diagnostics`` (the recorded nodes' health) are not replayed by default (``derived_topics:=omit``), so that a
live analysis fed by the replay is the one publisher of ``walker/gait/*`` and ``/diagnostics`` shows only the
nodes that run; ``derived_topics:=remap`` publishes them under ``/replay/`` (``/replay/walker/gait/steps``,
``/replay/diagnostics``), ``keep`` as recorded.

Bag topics are published relative to the node's namespace (``/walker/encoders`` of the bag becomes
``/replay/walker/encoders`` with ``-r __ns:=/replay``; unchanged in the root namespace); ``/clock`` stays
global.

The node is a thin wrapper around :class:`walker_daq.bags.replay.BagReplayer`; other nodes
(the DAQ node's bag source) can use that engine directly, or :func:`make_publishers` + the engine.
"""

from __future__ import annotations

import time
from typing import Any

try:
    import rclpy
    import rclpy.task
    from builtin_interfaces.msg import Time as TimeMsg
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.clock import Clock as RosClock
    from rclpy.clock import ClockType
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import SetBool, Trigger
except ImportError as exc:  # pragma: no cover
    raise SystemExit(
        f"walker-replay needs ROS 2 (rclpy): {exc}. Run `make setup` and `source .venv/walker_env.sh`."
    ) from exc

from walker_daq.bags.reader import BagError, TopicInfo, open_bag
from walker_daq.bags.replay import BagReplayer, MonotonicClock, ReplayStats
from walker_daq.bags.storage import normalize_topic
from walker_daq.nodes.replay_params import REPLAY_NAMESPACE, SPEC
from walker_ros import contract as C
from walker_ros.messages import msg_class
from walker_ros.node import exit_now, run_node, wait_for_delivery
from walker_ros.qos import to_profile

PAUSE_WAIT = 0.5  # s a pause service waits for playback to hold


def qos_for(info: TopicInfo) -> C.QosSpec:
    """The QoS to publish a recorded topic with: its first offered profile (rosbag2 play does the same);
    the contract's profile when the bag has none (depth at least 10)."""
    if not info.qos:
        known = C.by_name(info.name)
        return known.qos if known else C.SENSOR_QOS
    q = info.qos[0]
    durab = getattr(q.durability, "name", "VOLATILE").upper()
    rel = getattr(q.reliability, "name", "RELIABLE").upper()
    depth = int(q.depth) if int(q.depth) > 0 else C.SENSOR_QOS.depth
    return C.QosSpec(
        C.BEST_EFFORT if rel == "BEST_EFFORT" else C.RELIABLE,
        max(depth, 10),
        C.TRANSIENT_LOCAL if durab == "TRANSIENT_LOCAL" else C.VOLATILE,
    )


def is_derived(topic: str) -> bool:
    """A bag topic that live nodes derive from the sensors (the gait analysis' walker/gait/*) or that reports
    the health of the recorded nodes (/diagnostics): a replay next to live nodes must not publish it as if
    it were theirs."""
    name = topic.lstrip("/")
    return name.startswith("walker/gait/") or name == C.DIAGNOSTICS.name.lstrip("/")


def replay_name(topic: str) -> str:
    """Where ``derived_topics:=remap`` publishes a derived bag topic: ``/walker/gait/steps`` ->
    ``replay/walker/gait/steps`` (relative: in the node's namespace); other topics unchanged."""
    return f"{REPLAY_NAMESPACE}/{topic.lstrip('/')}" if is_derived(topic) else topic


def make_publishers(node: Node, topics: dict[str, TopicInfo], logger: Any = None, rename: Any = None) -> dict[str, Any]:
    """rclpy publishers for the recorded topics (those whose message type is installed); ``rename(topic)``:
    the name to publish a topic under (default: the recorded name)."""
    pubs = {}
    for topic, info in topics.items():
        try:
            cls = msg_class(info.msgtype)
        except (ImportError, AttributeError, ValueError):
            if logger is not None:
                logger.warning(f"not replaying {topic}: message type {info.msgtype} is not installed")
            continue
        # relative: in the node's namespace (the recorder stores names relative to its own namespace)
        name = rename(topic) if rename is not None else topic
        pubs[topic] = node.create_publisher(cls, name.lstrip("/"), to_profile(qos_for(info)))
    return pubs


def to_time_msg(ns: int) -> TimeMsg:
    return TimeMsg(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


class ReplayNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("walker_replay", **kwargs)
        self._wall = RosClock(clock_type=ClockType.STEADY_TIME)  # timers independent of use_sim_time
        SPEC.declare(self)  # the table: types, ranges, unknown names refused
        p = lambda n: self.get_parameter(n).value  # noqa: E731
        if not p("bag"):
            raise ValueError("parameter 'bag' is required (-p bag:=path/to/bag)")
        duration = float(p("duration"))
        wanted = [t for t in p("topics") if t]
        reader = open_bag(str(p("bag")))
        self.derived_mode = str(p("derived_topics"))
        derived = [t for t in reader.topics if is_derived(t)]
        if self.derived_mode == "omit":  # topics:= names them explicitly: then they are played
            wanted_norm = {normalize_topic(t) for t in wanted}
            omitted = sorted(t for t in derived if t not in wanted_norm)
        else:
            omitted = []
        try:
            self.replayer = BagReplayer(
                reader,
                topics=wanted or None,
                rate_factor=float(p("rate_factor")),
                loop=bool(p("loop")),
                start_offset=float(p("start_offset")),
                duration=duration if duration > 0 else None,
                clock_period=float(p("clock_period")),
                exclude_topics=[t for t in p("exclude_topics") if t] + omitted,
                pacing_clock=MonotonicClock(),  # paced by the wall clock, whatever use_sim_time says
            )
        except BaseException:
            reader.close()
            raise
        self._reader = reader
        for w in self.replayer.reader.warnings:
            self.get_logger().warning(w)
        if omitted:
            self.get_logger().info(
                f"not replaying the derived topics {', '.join(omitted)} (derived_topics:=omit: "
                "the live nodes publish them; remap publishes them under "
                f"/{REPLAY_NAMESPACE}/)"
            )
        if p("paused"):
            self.replayer.pause()  # now: a resume that comes before playback starts must not be lost
        rename = replay_name if self.derived_mode == "remap" else None
        self.pubs = make_publishers(self, self.replayer.topics, self.get_logger(), rename=rename)
        self.pub_clock = self.create_publisher(Clock, C.CLOCK.name, to_profile(C.CLOCK)) if p("clock") else None
        self.pub_diag = self.create_publisher(DiagnosticArray, C.DIAGNOSTICS.name, to_profile(C.DIAGNOSTICS))
        self.create_service(Trigger, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/resume", self._srv_resume)
        self.create_service(SetBool, "~/set_paused", self._srv_set_paused)
        self.add_on_set_parameters_callback(self._on_parameters)
        self.create_timer(1.0, self._diagnostics, clock=self._wall)
        self.finished: rclpy.task.Future[ReplayStats] = rclpy.task.Future()
        self._started = False
        # the samples of the encoders and the accelerometer (what the gait analysis takes, as the simulator and the
        # DAQ wait for) are what a late subscriber loses (volatile); the events and metadata are latched
        self._wait_s = float(p("wait_for_subscribers"))
        self._wait_deadline = time.monotonic() + self._wait_s
        sensors = {C.bag_name(t.name) for t in (C.ENCODERS, C.ACCELEROMETER)}
        self._awaited = [t for t in self.pubs if self._wait_s > 0 and normalize_topic(t) in sensors]
        self.get_logger().info(
            f"replaying {self.replayer.path}: {', '.join(self.pubs)} at "
            f"{'max speed' if self.replayer.as_fast_as_possible else f'{self.replayer.rate_factor:g}x'}"
        )
        self._start_timer = self.create_timer(0.05, self._maybe_start, clock=self._wall)

    def _maybe_start(self) -> None:
        if self._started:
            return
        unheard = [topic for topic in self._awaited if self.pubs[topic].get_subscription_count() < 1]
        if unheard and time.monotonic() < self._wait_deadline:
            return
        self._started = True
        self._start_timer.cancel()
        if unheard:
            self.get_logger().warning(
                f"playing with no subscriber on {', '.join(unheard)} after {self._wait_s:g} s of waiting"
            )
        pubs = self.pubs

        def publish(topic: str, data: bytes) -> None:
            pub = pubs.get(topic)
            if pub is not None:
                pub.publish(data)

        clock = None
        if self.pub_clock is not None:
            pub_clock = self.pub_clock

            def clock(ns: int) -> None:
                pub_clock.publish(Clock(clock=to_time_msg(ns)))

        self.replayer.start(publish, clock, self._on_finished)

    def _on_finished(self, stats: ReplayStats) -> None:
        if stats.error is not None:
            self.get_logger().error(f"replay failed: {stats.error}")
        else:
            self.get_logger().info(
                f"replay finished: {stats.total} messages, {stats.loops} pass(es), "
                f"max lateness {stats.max_late_s * 1e3:.1f} ms"
            )
        if not self.finished.done():
            self.finished.set_result(stats)

    def _on_parameters(self, params: list[Any]) -> SetParametersResult:
        for prm in params:
            if prm.name == "rate_factor":
                try:
                    self.replayer.set_rate_factor(float(prm.value))
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
            elif prm.name == "paused":
                (self.replayer.pause if prm.value else self.replayer.resume)()
            elif prm.name in ("bag", "topics", "exclude_topics", "loop", "start_offset", "duration", "clock"):
                return SetParametersResult(successful=False, reason=f"{prm.name} cannot be changed while replaying")
        return SetParametersResult(successful=True)

    def _srv_pause(self, _req: Any, resp: Any) -> Any:
        # answered once playback holds: after the answer nothing more is published (a few ms at most)
        self.replayer.pause(wait=PAUSE_WAIT)
        resp.success, resp.message = True, "paused"
        return resp

    def _srv_resume(self, _req: Any, resp: Any) -> Any:
        self.replayer.resume()
        resp.success, resp.message = True, "playing"
        return resp

    def _srv_set_paused(self, req: Any, resp: Any) -> Any:
        if req.data:
            self.replayer.pause(wait=PAUSE_WAIT)
        else:
            self.replayer.resume()
        resp.success, resp.message = True, "paused" if req.data else "playing"
        return resp

    def _diagnostics(self) -> None:
        r = self.replayer
        s = r.stats
        state = (
            "error"
            if s.error
            else "finished"
            if s.finished
            else "paused"
            if r.paused
            else "playing"
            if self._started
            else "waiting for subscribers"
        )
        status = DiagnosticStatus(
            level=DiagnosticStatus.ERROR if s.error else DiagnosticStatus.OK,
            name=f"{self.get_fully_qualified_name().lstrip('/')}: replay",
            hardware_id="walker_replay",
            message=f"{state}: {r.path}" if not s.error else str(s.error),
        )
        status.values = [
            KeyValue(key=k, value=v)
            for k, v in (
                ("state", state),
                ("bag", str(r.path)),
                ("messages_published", str(s.total)),
                ("loops", str(s.loops)),
                ("position_s", f"{(s.position_ns - r.first_ns) * 1e-9:.3f}" if s.position_ns else "0"),
                ("rate_factor", "max" if r.as_fast_as_possible else f"{r.rate_factor:g}"),
                ("late_messages", str(s.late_messages)),
                ("max_late_ms", f"{s.max_late_s * 1e3:.1f}"),
            )
        ]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)

    def shutdown(self) -> None:
        self.replayer.stop()
        self._reader.close()


def _finish(node: ReplayNode) -> int:
    """After the end of playback (exit_on_end): let reliable subscribers get the last messages; 1 after an error."""
    if not node.finished.done() or not node.get_parameter("exit_on_end").value:
        return 0  # stopped by SIGINT/SIGTERM
    stats = node.finished.result()
    wait_for_delivery([*node.pubs.values(), *([node.pub_clock] if node.pub_clock else [])])
    return 1 if stats is not None and stats.error is not None else 0


def main(argv: list[str] | None = None) -> int:
    return run_node(
        ReplayNode,
        "walker_replay",
        argv,
        spec=SPEC,
        refuse=(ValueError, BagError),
        until=lambda node: bool(node.get_parameter("exit_on_end").value) and node.finished.done(),
        finish=_finish,
    )


if __name__ == "__main__":
    exit_now(main())
