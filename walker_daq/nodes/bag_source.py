"""The DAQ node's second source: a recorded trial bag, its sensor topics published as if live.

Playback is the replay engine of the bags package (:class:`walker_daq.bags.replay.BagReplayer`), imported
when a bag source is made: without rosbags :func:`replay_engine` raises :class:`ReplayUnavailable`. The three
sensor topics of the contract (:data:`walker_ros.contract.SENSOR_TOPICS`; those the bag has) are published
on the DAQ node's own publishers with the recorded spacing (``rate_factor`` bag seconds per wall second).
"As if live": with ``restamp`` (default) every header stamp is shifted by the same amount so that the first
message carries the time playback started (the relative timing, and everything else in the messages, is
exactly as recorded); without it the recorded bytes are published unchanged. ``wait_for_subscribers`` (s)
holds playback until every played topic has a subscriber. ``pacing_clock`` paces playback
(:class:`walker_daq.bags.replay.PacingClock`; the wall clock by default).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from walker_daq.errors import WalkerDaqError
from walker_daq.rig.calibration import CalibrationError
from walker_daq.rig.health import ERROR, OK, WARN, DiagItem
from walker_ros import contract

if TYPE_CHECKING:
    from walker_daq.bags.replay import PacingClock

SENSOR_TOPICS = tuple(t.bag_name for t in contract.SENSOR_TOPICS)  # as stored in a bag
NOT_AVAILABLE = "not available: the bag reader (walker_daq.bags, rosbags) cannot be imported"


class ReplayUnavailable(WalkerDaqError, RuntimeError):
    pass


def replay_engine() -> tuple[Any, Any, type[Exception]]:
    """(open_bag, BagReplayer, BagError) of walker_daq.bags, or ReplayUnavailable."""
    try:
        from walker_daq.bags.reader import BagError, open_bag
        from walker_daq.bags.replay import BagReplayer
    except ImportError as exc:
        raise ReplayUnavailable(f"{NOT_AVAILABLE} ({exc})") from exc
    return open_bag, BagReplayer, BagError


class BagSource:
    """Same interface as the parts of DaqEngine the node uses (run, stop, items, exit_code, calibrate_*)."""

    def __init__(
        self,
        path: str,
        publishers: dict[str, Any],
        message_types: dict[str, type],
        *,
        now: Callable[[], float],
        on_event: Callable[[str, str, float], None],
        log: Callable[[str, str], None],
        rate_factor: float = 1.0,
        loop: bool = False,
        restamp: bool = True,
        duration: float = 0.0,
        wait_for_subscribers: float = 0.0,
        pacing_clock: PacingClock | None = None,
    ):
        open_bag, BagReplayer, BagError = replay_engine()
        self.path = path
        self.now = now
        self.on_event = on_event
        self.log = log
        self.restamp = restamp
        self.wait_for_subscribers = float(wait_for_subscribers)
        self.publishers = publishers
        self.message_types = message_types
        self.exit_code = 0
        self.duration = duration
        self.state = "starting"
        self.message = "starting"
        self.error = ""
        self.stop_event = threading.Event()
        self._offset_ns: int | None = None
        try:
            self.reader = open_bag(path)
        except BagError as exc:
            raise ValueError(str(exc)) from exc
        for text in self.reader.warnings:
            log("warn", text)
        self.reader.on_loss = lambda text: log("warn", text)  # a damaged chunk met during playback: skipped
        self.topics = [t for t in SENSOR_TOPICS if t in self.reader.topics]
        if not self.topics:
            self.reader.close()
            raise ValueError(
                f"{path}: no sensor topics ({', '.join(SENSOR_TOPICS)}); it has "
                f"{', '.join(sorted(self.reader.topics)) or 'none'}"
            )
        try:
            self.replayer = BagReplayer(
                self.reader,
                topics=self.topics,
                rate_factor=rate_factor,
                loop=loop,
                duration=duration if duration > 0 else None,
                pacing_clock=pacing_clock,  # None: the wall clock
            )
        except (BagError, ValueError) as exc:
            self.reader.close()
            raise ValueError(str(exc)) from exc

    @property
    def heel_strikes(self) -> int:
        return 0

    def _publish(self, topic: str, data: bytes) -> None:
        pub = self.publishers[topic]
        if not self.restamp:
            pub.publish(data)
            return
        from rclpy.serialization import deserialize_message

        msg: Any = deserialize_message(data, self.message_types[topic])
        t_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self._offset_ns is None:
            self._offset_ns = int(round(self.now() * 1e9)) - t_ns
        t_ns += self._offset_ns
        msg.header.stamp.sec, msg.header.stamp.nanosec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
        pub.publish(msg)

    def _wait_for_subscribers(self) -> None:
        """Hold playback (up to ``wait_for_subscribers`` s) until every played topic has a subscriber."""
        if self.wait_for_subscribers <= 0:
            return
        self.state, self.message = "waiting", "waiting for subscribers"
        deadline = time.monotonic() + self.wait_for_subscribers
        while time.monotonic() < deadline and not self.stop_event.is_set():
            if all(self.publishers[t].get_subscription_count() > 0 for t in self.topics):
                self.stop_event.wait(0.2)  # let the matched readers settle
                return
            self.stop_event.wait(0.05)
        self.log("warn", f"playing without subscribers on some topics after {self.wait_for_subscribers:g} s")

    def run(self) -> None:
        self._wait_for_subscribers()
        counts = {t: self.reader.topics[t].count for t in self.topics}
        self.state, self.message = "running", f"replaying {self.path}"
        self.on_event(
            "started",
            f"source bag {self.path}: {', '.join(f'{t} ({n})' for t, n in counts.items())}, "
            f"rate factor {self.replayer.rate_factor:g}, restamp {self.restamp}",
            self.now(),
        )
        self.replayer.start({t: (lambda data, t=t: self._publish(t, data)) for t in self.topics})
        while not self.stop_event.is_set():
            if self.replayer.wait(0.1):
                break
        self.replayer.stop()
        self.reader.close()
        stats = self.replayer.stats
        if stats.error is not None:
            self.exit_code = 1
            self.state, self.message = "stopped", f"replay failed: {stats.error!r}"
            self.log("error", self.message)
            self.on_event("stopped", self.message, self.now())
        elif not self.stop_event.is_set():
            self.state = "finished"
            self.message = f"finished: {stats.total} messages of {self.path} published" + self._damage()
            self.log("info", self.message)
            self.on_event("finished", self.message, self.now())

    def _damage(self) -> str:
        """What the bag's damage cost (each span was logged when playback met it), or ""."""
        losses = self.reader.losses
        if not losses:
            return ""
        n = self.reader.messages_lost
        return (
            f"; the bag is damaged: {'an unknown number of' if n is None else n} messages in {len(losses)} "
            f"span(s) skipped (logged)"
        )

    def stop(self) -> None:
        self.stop_event.set()

    def items(self) -> list[DiagItem]:
        stats = self.replayer.stats
        level = ERROR if self.state == "stopped" else (WARN if self.reader.losses else OK)
        values = [
            ("source", "bag"),
            ("bag", str(self.path)),
            ("state", self.state),
            ("published", str(stats.total)),
            ("loops", str(stats.loops)),
            ("max_late_s", f"{stats.max_late_s:.4f}"),
            ("late_messages", str(stats.late_messages)),
            ("restamp", str(self.restamp)),
        ]
        values += [(f"published{t.replace('/', '_')}", str(n)) for t, n in stats.published.items()]
        return [DiagItem("walker_daq: board", level, self.message, values)]

    def calibrate_encoders(self) -> Any:
        raise CalibrationError("not available with source bag: a replayed trial keeps its recorded calibration")

    def calibrate_inclinometer(self) -> Any:
        raise CalibrationError("not available with source bag: a replayed trial keeps its recorded calibration")
