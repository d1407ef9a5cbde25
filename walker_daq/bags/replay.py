"""Replay engine: paced playback of a bag's messages through callbacks (no ROS needed here).

Used by the replay node (:mod:`walker_daq.nodes.replay_node`, ``walker-replay``) and meant for the
DAQ node's ``source:=bag``. API::

    from walker_daq.bags.replay import BagReplayer

    replayer = BagReplayer(path, topics=None, rate_factor=1.0, loop=False, start_offset=0.0, duration=None)
    replayer.topics            # {"/walker/encoders": TopicInfo(msgtype, count, qos, ...), ...} (the selection)
    replayer.start(publish, clock=None, on_finished=None)
    replayer.pause(wait=0.0); replayer.resume(); replayer.set_rate_factor(2.0); replayer.pause_held
    replayer.wait(timeout=None) -> bool     # True once playback ended (end of bag, duration, stop())
    replayer.stop()                          # stops and joins the thread (also: ``with BagReplayer(...) as r:``)
    replayer.stats                           # ReplayStats: published (per topic), loops, max_late_s, ...

* ``path``: bag directory or ``.mcap``/``.db3`` file (recorded here or by any rosbag2 tool), or an open
  :class:`~walker_daq.bags.reader.BagReader`. Damaged bags play up to their damage (with a warning).
* ``topics``: names to play (``"walker/encoders"`` or ``"/walker/encoders"``); None = all topics.
  A name the bag lacks raises :class:`~walker_daq.bags.reader.BagError` (naming the bag and its topics).
* ``expected_types``: ``{topic: "sensor_msgs/msg/JointState", ...}``: raise BagError when the bag has
  one of these topics with another type (a DAQ source expecting the contract's types should pass them).
* ``rate_factor``: bag seconds per wall second (0.1 = ten times slower); ``0`` or ``math.inf`` = as fast
  as possible.
* ``loop``: start again at ``start_offset`` after the end; ``start_offset``: seconds after the first
  message of the selected topics; ``duration``: seconds of bag time to play (None = to the end).
* ``publish``: ``publish(topic, data)`` with ``data`` the recorded serialized (CDR) bytes -- pass them
  to an rclpy publisher's ``publish()`` unchanged (rclpy publishes ``bytes`` raw) -- or a mapping
  ``{topic: callable(data)}`` (topics missing in it are not played).
* ``clock``: ``clock(t_ns)`` with the playback time (recorded time base): called before each message
  whose time is at least ``clock_period`` (1 ms) after the last clock value, and every ``clock_period``
  while waiting for the next message (not while paused). Publish it as ``rosgraph_msgs/Clock`` on
  ``/clock`` for ``use_sim_time`` consumers.
* Timing: message *k* is published at wall ``t0 + (stamp_k - stamp_first) / rate_factor`` (pause time
  excluded), i.e. with the recorded spacing; callbacks run in the replay thread, in timestamp order.
  Stopping, pausing or a callback raising ends/holds playback promptly (an exception is kept in
  ``stats.error`` and re-raised by :meth:`wait` with ``raise_errors=True``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .reader import BagError, BagReader, TopicInfo, normalize_topic, normalize_type, open_bag

PublishFn = Callable[[str, bytes], None]


@dataclass
class ReplayStats:
    published: dict[str, int] = field(default_factory=dict)
    loops: int = 0  # completed passes through the selection
    clock_published: int = 0
    max_late_s: float = 0.0  # largest delay of a message behind its due wall time
    late_messages: int = 0  # published more than 5 ms late
    position_ns: int = 0  # bag time of the message being / last published
    wall_s: float = 0.0  # wall time of playback, pauses excluded
    error: BaseException | None = None
    finished: bool = False

    @property
    def total(self) -> int:
        return sum(self.published.values())


class BagReplayer:
    """Paced playback of a bag in a thread. See the module docstring."""

    def __init__(
        self,
        path: Path | str | BagReader,
        topics: Iterable[str] | None = None,
        rate_factor: float = 1.0,
        loop: bool = False,
        start_offset: float = 0.0,
        duration: float | None = None,
        clock_period: float = 0.001,
        exclude_topics: Iterable[str] = (),
        expected_types: Mapping[str, str] | None = None,
    ):
        self._thread: threading.Thread | None = None
        self._own_reader = not isinstance(path, BagReader)
        self.reader = path if isinstance(path, BagReader) else open_bag(path)
        self.path = self.reader.path
        try:
            selected = self.reader._select(topics)  # raises BagError naming missing topics
            excluded = {normalize_topic(t) for t in exclude_topics}
            self.topics: dict[str, TopicInfo] = {t: self.reader.topics[t] for t in selected if t not in excluded}
            for topic, msgtype in (expected_types or {}).items():
                info = self.reader.topics.get(normalize_topic(topic))
                if info is not None and info.msgtype != normalize_type(msgtype):
                    raise BagError(
                        self.path,
                        f"topic {info.name} has type {info.msgtype} in the bag, expected {normalize_type(msgtype)}",
                    )
            if start_offset < 0:
                raise ValueError(f"start_offset must be >= 0, got {start_offset}")
            if duration is not None and duration < 0:
                raise ValueError(f"duration must be >= 0, got {duration}")
            self.set_rate_factor(rate_factor)
        except BaseException:
            self.close()
            raise
        self.loop = bool(loop)
        self.start_offset = float(start_offset)
        self.duration = None if duration is None else float(duration)
        self.clock_period_ns = max(0, int(clock_period * 1e9))
        # offsets count from the first message of the selected topics (not of the whole bag)
        first = None
        if self.topics:
            head = self.reader.messages(list(self.topics))
            first = next(head, None)
            head.close()
        self.first_ns = first.timestamp if first is not None else self.reader.start_ns
        self.start_ns = self.first_ns + int(round(self.start_offset * 1e9))
        self.stop_ns = None if self.duration is None else self.start_ns + int(round(self.duration * 1e9))
        self.stats = ReplayStats(published={t: 0 for t in self.topics})
        self._cond = threading.Condition()
        self._paused = False
        self._stop = False
        self._thread = None
        self._done = threading.Event()
        self._held = False
        self._pause_started: float | None = None
        self._rebase = False

    # --- control ------------------------------------------------------------------------------
    def set_rate_factor(self, rate_factor: float) -> None:
        """Bag seconds per wall second; 0 or inf: as fast as possible. Takes effect at once."""
        rate = float(rate_factor)
        if math.isnan(rate) or rate < 0:
            raise ValueError(f"rate_factor must be > 0 (or 0/inf for as fast as possible), got {rate_factor}")
        self.rate_factor = math.inf if rate == 0 else rate
        if hasattr(self, "_cond"):
            with self._cond:
                self._rebase = True
                self._cond.notify_all()

    @property
    def as_fast_as_possible(self) -> bool:
        return math.isinf(self.rate_factor)

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def pause_held(self) -> bool:
        """True while the replay thread is held by a pause (it publishes nothing until :meth:`resume`)."""
        return self._held

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def pause(self, wait: float = 0.0) -> bool:
        """Pause; with ``wait`` > 0 return once the replay thread holds (at most ``wait`` s): after that nothing
        more is published until :meth:`resume`. Returns whether it holds (or is not running)."""
        with self._cond:
            if not self._paused:
                self._paused = True
                self._pause_started = time.monotonic()
            self._cond.notify_all()
        deadline = time.monotonic() + wait
        while wait > 0 and self.running and not self._held and self._thread is not threading.current_thread():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.001)
        return self._held or not self.running or self._thread is threading.current_thread()

    def resume(self) -> None:
        with self._cond:
            self._paused = False
            self._cond.notify_all()

    def stop(self, timeout: float | None = 5.0) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        self.close()

    def close(self) -> None:
        if self._own_reader and (self._thread is None or not self._thread.is_alive()):
            self.reader.close()

    def wait(self, timeout: float | None = None, raise_errors: bool = False) -> bool:
        done = self._done.wait(timeout)
        if raise_errors and self.stats.error is not None:
            raise self.stats.error
        return done

    def __enter__(self) -> BagReplayer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # --- playback --------------------------------------------------------------------------------
    def start(
        self,
        publish: PublishFn | Mapping[str, Callable[[bytes], None]],
        clock: Callable[[int], None] | None = None,
        on_finished: Callable[[ReplayStats], None] | None = None,
        paused: bool = False,
    ) -> None:
        """Start playback in a daemon thread (returns at once)."""
        if self._thread is not None:
            raise RuntimeError("BagReplayer.start() was called already")
        if isinstance(publish, Mapping):
            table = {normalize_topic(k): v for k, v in publish.items()}
            publish_fn: PublishFn = lambda topic, data: table[topic](data)  # noqa: E731
            self.topics = {t: i for t, i in self.topics.items() if t in table}
            self.stats.published = {t: 0 for t in self.topics}
        else:
            publish_fn = publish
        if paused:
            self.pause()
        self._thread = threading.Thread(
            target=self._run, args=(publish_fn, clock, on_finished), name="walker_bag_replay", daemon=True
        )
        self._thread.start()

    def run(
        self, publish: PublishFn | Mapping[str, Callable[[bytes], None]], clock: Callable[[int], None] | None = None
    ) -> ReplayStats:
        """Play in the calling thread until the end; returns the stats (re-raises callback errors)."""
        self.start(publish, clock)
        self.wait(raise_errors=True)
        return self.stats

    def _wait_until(self, due: float) -> bool:
        """Sleep until wall time ``due`` (monotonic), honouring pause/stop/rate changes. False = stopped/rebased."""
        with self._cond:
            while True:
                if self._stop:
                    return False
                if self._paused or self._rebase:
                    return False
                delay = due - time.monotonic()
                if delay <= 0:
                    return True
                self._cond.wait(min(delay, 0.05))

    def _hold_while_paused(self) -> float:
        """Block while paused; returns the seconds spent paused."""
        with self._cond:
            if not self._paused:
                return 0.0
            t0 = time.monotonic()
            self._held = True
            try:
                while self._paused and not self._stop:
                    self._cond.wait(0.1)
            finally:
                self._held = False
            return time.monotonic() - t0

    def _run(
        self, publish: PublishFn, clock: Callable[[int], None] | None, on_finished: Callable[[ReplayStats], None] | None
    ) -> None:
        stats = self.stats
        wall_start = time.monotonic()
        try:
            while not self._stop:
                self._play_once(publish, clock)
                if self._stop:
                    break
                stats.loops += 1
                if not self.loop:
                    break
        except BaseException as exc:  # noqa: BLE001 - reported through stats / wait()
            stats.error = exc
        finally:
            stats.wall_s = time.monotonic() - wall_start
            stats.finished = True
            self._done.set()
            if on_finished is not None:
                try:
                    on_finished(stats)
                except Exception:  # noqa: BLE001
                    pass

    def _play_once(self, publish: PublishFn, clock: Callable[[int], None] | None) -> None:
        stats = self.stats
        if not self.topics:
            return
        base_bag: int | None = None
        base_wall = 0.0
        last_clock: int | None = None
        for msg in self.reader.messages(list(self.topics), self.start_ns, self.stop_ns):
            if self._stop:
                return
            t = msg.timestamp
            if base_bag is None:
                base_bag, base_wall = t, time.monotonic()
            # fast path (messages due now, nothing to change): no locking, no waiting -- keeps up with
            # several kHz of messages in Python
            fast = not (self._paused or self._rebase)
            if fast and not self.as_fast_as_possible:
                due = base_wall + (t - base_bag) / (self.rate_factor * 1e9)
                late = time.monotonic() - due
                if late >= -0.0002:
                    if late > stats.max_late_s:
                        stats.max_late_s = late
                    if late > 0.005:
                        stats.late_messages += 1
                else:
                    fast = False
            while not fast:
                paused_for = self._hold_while_paused()
                if self._stop:
                    return
                with self._cond:
                    if self._rebase or paused_for:
                        # rate change or pause: continue from the current bag position, now
                        self._rebase = False
                        base_bag, base_wall = max(stats.position_ns, base_bag), time.monotonic()
                if self.as_fast_as_possible:
                    break
                due = base_wall + (t - base_bag) / (self.rate_factor * 1e9)
                if clock is not None and self.clock_period_ns:
                    # keep /clock ticking during long gaps
                    step = self.clock_period_ns / (self.rate_factor * 1e9)
                    while due - time.monotonic() > step and not self._paused and not self._stop and not self._rebase:
                        now_bag = base_bag + int((time.monotonic() - base_wall) * self.rate_factor * 1e9)
                        if last_clock is None or now_bag - last_clock >= self.clock_period_ns:
                            clock(now_bag)
                            stats.clock_published += 1
                            last_clock = now_bag
                        if not self._wait_until(min(due, time.monotonic() + step)):
                            break
                if self._wait_until(due):
                    late = time.monotonic() - due
                    if late > stats.max_late_s:
                        stats.max_late_s = late
                    if late > 0.005:
                        stats.late_messages += 1
                    break
                if self._stop:
                    return
            if clock is not None and (last_clock is None or t - last_clock >= self.clock_period_ns or t < last_clock):
                clock(t)
                stats.clock_published += 1
                last_clock = t
            stats.position_ns = t
            publish(msg.topic, msg.data)
            stats.published[msg.topic] = stats.published.get(msg.topic, 0) + 1
        if clock is not None and base_bag is not None and last_clock != stats.position_ns and not self._stop:
            clock(stats.position_ns)  # end of the pass: the clock stands at the last message
            stats.clock_published += 1


def replay_to_list(
    path: Path | str, topics: Iterable[str] | None = None, **kwargs: Any
) -> list[tuple[str, int, bytes]]:
    """Play a bag as fast as possible into a list of (topic, timestamp, data) -- for tests and tools."""
    out: list[tuple[str, int, bytes]] = []
    replayer = BagReplayer(path, topics, rate_factor=0, **kwargs)
    try:
        replayer.run(lambda topic, data: out.append((topic, replayer.stats.position_ns, data)))
    finally:
        replayer.stop()
    return out


__all__ = ["BagReplayer", "ReplayStats", "BagError", "replay_to_list"]
