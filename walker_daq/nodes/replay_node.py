"""ROS 2 node ``walker_replay`` (``walker-replay`` / ``ros2 run walker_analysis replay``): publish a bag.

Publishes the recorded topics of a bag with their original timing (bag timestamps), at a rate factor,
with loop, start offset, duration, pause/resume, and ``/clock`` (``rosgraph_msgs/Clock``) with the
recorded time base so ``use_sim_time`` consumers see the recorded time. The messages are the recorded
serialized bytes, published raw (unchanged); each topic gets the QoS it was recorded with
(durability, reliability, depth), so latched topics (events, steps, trial metadata) stay latched.

Parameters: ``bag`` (path, required), ``topics`` ([] = all), ``exclude_topics``, ``rate_factor``
(1.0; 0 = as fast as possible), ``loop`` (false), ``start_offset`` (s), ``duration`` (s, 0 = to the
end), ``clock`` (true), ``clock_period`` (s, 0.001), ``paused`` (false: start playing),
``wait_for_subscribers`` (s to wait until every topic has a subscriber, 0 = don't), ``exit_on_end``
(true). ``rate_factor`` and ``paused`` can be changed at run time (``ros2 param set``), and the
services ``~/pause``, ``~/resume`` (std_srvs/Trigger) and ``~/set_paused`` (std_srvs/SetBool)
pause and resume. Diagnostics on /diagnostics (``walker_replay: replay``).

Bag topics are published relative to the node's namespace (``/walker/encoders`` of the bag becomes
``/replay/walker/encoders`` with ``-r __ns:=/replay``; unchanged in the root namespace); ``/clock`` stays
global.

The node is a thin wrapper around :class:`walker_daq.bags.replay.BagReplayer`; other nodes
(the DAQ node's bag source) can use that engine directly, or :func:`make_publishers` + the engine.
"""

from __future__ import annotations

import sys
import time
from typing import Any

try:
    import rclpy
    import rclpy.task
    from rclpy.duration import Duration
    from builtin_interfaces.msg import Time as TimeMsg
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
    from rclpy.clock import Clock as RosClock, ClockType
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import SetBool, Trigger
except ImportError as exc:  # pragma: no cover
    raise SystemExit(f"walker-replay needs ROS 2 (rclpy): {exc}. Run `make setup` and `source .venv/walker_env.sh`.")

from walker_daq import contract as C
from walker_daq.bags.reader import BagError, TopicInfo
from walker_daq.bags.replay import BagReplayer, ReplayStats
from walker_sim.ros.messages import msg_class
from walker_sim.ros.node import run_node
from walker_sim.ros.qos import to_profile


PAUSE_WAIT = 0.5    # s a pause service waits for playback to hold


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
    return C.QosSpec(C.BEST_EFFORT if rel == "BEST_EFFORT" else C.RELIABLE, max(depth, 10),
                     C.TRANSIENT_LOCAL if durab == "TRANSIENT_LOCAL" else C.VOLATILE)


def make_publishers(node: Node, topics: dict[str, TopicInfo], logger: Any = None) -> dict[str, Any]:
    """rclpy publishers for the recorded topics (those whose message type is installed)."""
    pubs = {}
    for topic, info in topics.items():
        try:
            cls = msg_class(info.msgtype)
        except (ImportError, AttributeError, ValueError):
            if logger is not None:
                logger.warning(f"not replaying {topic}: message type {info.msgtype} is not installed")
            continue
        # relative: in the node's namespace (the recorder stores names relative to its own namespace)
        pubs[topic] = node.create_publisher(cls, topic.lstrip("/"), to_profile(qos_for(info)))
    return pubs


def to_time_msg(ns: int) -> TimeMsg:
    return TimeMsg(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


class ReplayNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("walker_replay", **kwargs)
        self._wall = RosClock(clock_type=ClockType.STEADY_TIME)   # timers independent of use_sim_time
        d = lambda n, v, t: self.declare_parameter(  # noqa: E731
            n, v, ParameterDescriptor(description=t, dynamic_typing=isinstance(v, float)))  # 0 as well as 0.0
        d("bag", "", "bag directory or .mcap/.db3 file")
        d("topics", [""], "topics to replay (empty = all)")
        d("exclude_topics", [""], "topics not to replay")
        d("rate_factor", 1.0, "bag seconds per wall second (0 = as fast as possible)")
        d("loop", False, "start again after the end")
        d("start_offset", 0.0, "seconds after the bag start to begin at")
        d("duration", 0.0, "seconds of bag time to play (0 = to the end)")
        d("clock", True, "publish /clock with the recorded time")
        d("clock_period", 0.001, "s between /clock messages (bag time)")
        d("paused", False, "pause playback")
        d("wait_for_subscribers", 0.0, "wait this many s for a subscriber on every topic before playing")
        d("exit_on_end", True, "shut the node down when playback ends")
        p = lambda n: self.get_parameter(n).value  # noqa: E731
        if not p("bag"):
            raise ValueError("parameter 'bag' is required (-p bag:=path/to/bag)")
        duration = float(p("duration"))
        self.replayer = BagReplayer(str(p("bag")), topics=[t for t in p("topics") if t] or None,
                                    rate_factor=float(p("rate_factor")), loop=bool(p("loop")),
                                    start_offset=float(p("start_offset")), duration=duration if duration > 0 else None,
                                    clock_period=float(p("clock_period")),
                                    exclude_topics=[t for t in p("exclude_topics") if t])
        for w in self.replayer.reader.warnings:
            self.get_logger().warning(w)
        if p("paused"):
            self.replayer.pause()      # now: a resume that comes before playback starts must not be lost
        self.pubs = make_publishers(self, self.replayer.topics, self.get_logger())
        self.pub_clock = self.create_publisher(Clock, C.CLOCK.name, to_profile(C.CLOCK)) if p("clock") else None
        self.pub_diag = self.create_publisher(DiagnosticArray, C.DIAGNOSTICS.name, to_profile(C.DIAGNOSTICS))
        self.create_service(Trigger, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/resume", self._srv_resume)
        self.create_service(SetBool, "~/set_paused", self._srv_set_paused)
        self.add_on_set_parameters_callback(self._on_parameters)
        self.create_timer(1.0, self._diagnostics, clock=self._wall)
        self.finished = rclpy.task.Future()
        self._started = False
        self._wait_deadline = time.monotonic() + float(p("wait_for_subscribers"))
        self.get_logger().info(
            f"replaying {self.replayer.path}: {', '.join(self.pubs)} at "
            f"{'max speed' if self.replayer.as_fast_as_possible else f'{self.replayer.rate_factor:g}x'}")
        self._start_timer = self.create_timer(0.05, self._maybe_start, clock=self._wall)

    def _maybe_start(self) -> None:
        if self._started:
            return
        if time.monotonic() < self._wait_deadline and any(pub.get_subscription_count() < 1 for pub in self.pubs.values()):
            return
        self._started = True
        self._start_timer.cancel()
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
            self.get_logger().info(f"replay finished: {stats.total} messages, {stats.loops} pass(es), "
                                   f"max lateness {stats.max_late_s * 1e3:.1f} ms")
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
        state = ("error" if s.error else "finished" if s.finished else "paused" if r.paused
                 else "playing" if self._started else "waiting for subscribers")
        status = DiagnosticStatus(level=DiagnosticStatus.ERROR if s.error else DiagnosticStatus.OK,
                                  name=f"{self.get_fully_qualified_name().lstrip('/')}: replay", hardware_id="walker_replay",
                                  message=f"{state}: {r.path}" if not s.error else str(s.error))
        status.values = [KeyValue(key=k, value=v) for k, v in (
            ("state", state), ("bag", str(r.path)), ("messages_published", str(s.total)), ("loops", str(s.loops)),
            ("position_s", f"{(s.position_ns - r.first_ns) * 1e-9:.3f}" if s.position_ns else "0"),
            ("rate_factor", "max" if r.as_fast_as_possible else f"{r.rate_factor:g}"),
            ("late_messages", str(s.late_messages)), ("max_late_ms", f"{s.max_late_s * 1e3:.1f}"))]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)

    def shutdown(self) -> None:
        self.replayer.stop()


def _finish(node: ReplayNode) -> int:
    """After the end of playback (exit_on_end): let reliable subscribers get the last messages; 1 after an error."""
    if not node.finished.done() or not node.get_parameter("exit_on_end").value:
        return 0                      # stopped by SIGINT/SIGTERM
    stats = node.finished.result()
    for pub in [*node.pubs.values(), *([node.pub_clock] if node.pub_clock else [])]:
        pub.wait_for_all_acked(Duration(seconds=2.0))   # reliable subscribers get the last messages
    time.sleep(0.1)                                      # (best-effort ones, e.g. /clock of TimeSource)
    return 1 if stats is not None and stats.error is not None else 0


def main(argv: list[str] | None = None) -> int:
    return run_node(ReplayNode, "walker_replay", argv, refuse=(ValueError, BagError),
                    until=lambda node: bool(node.get_parameter("exit_on_end").value) and node.finished.done(),
                    finish=_finish)


if __name__ == "__main__":
    sys.exit(main())
