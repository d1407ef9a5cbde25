"""Replay engine: paced playback of a bag's messages through callbacks (no ROS needed here).

Used by the replay node (:mod:`walker_daq.nodes.replay_node`, ``walker-replay``) and meant for the
DAQ node's ``source:=bag``. API::

    from walker_daq.bags.replay import BagReplayer

    replayer = BagReplayer(path, topics=None, rate_factor=1.0, loop=False, start_offset=0.0, duration=None,
                           pacing_clock=MonotonicClock())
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
* ``rate_factor``: bag seconds per second of the pacing clock (0.1 = ten times slower); ``0`` or ``math.inf``
  = as fast as possible.
* ``loop``: start again at ``start_offset`` after the end; ``start_offset``: seconds after the first
  message of the selected topics; ``duration``: seconds of bag time to play (None = to the end).
* ``publish``: ``publish(topic, data)`` with ``data`` the recorded serialized (CDR) bytes -- pass them
  to an rclpy publisher's ``publish()`` unchanged (rclpy publishes ``bytes`` raw) -- or a mapping
  ``{topic: callable(data)}`` (topics missing in it are not played).
* ``clock``: ``clock(t_ns)`` with the playback time (recorded time base): called before each message
  whose time is at least ``clock_period`` (1 ms) after the last clock value, and every ``clock_period``
  while waiting for the next message (not while paused). Publish it as ``rosgraph_msgs/Clock`` on
  ``/clock`` for ``use_sim_time`` consumers.
* ``pacing_clock``: what playback is paced by (:class:`PacingClock`); :class:`MonotonicClock`, the wall
  clock, by default. A clock that jumps to the time waited for makes playback deterministic and instant
  (the tests' virtual clock).
* Timing: message *k* is published at ``t0 + (stamp_k - stamp_first) / rate_factor`` on the pacing clock,
  ``t0`` the time the first message went out (pause time excluded; after a rate change or a pause the count
  starts again from the last message published, at the time of the change), i.e. with the recorded spacing,
  at most ``EARLY_S`` (0.2 ms) early; callbacks run in the replay thread, in timestamp order. A message published behind its time is not dropped: the following ones catch up.
  Stopping, pausing or a callback raising ends/holds playback promptly (an exception is kept in
  ``stats.error`` and re-raised by :meth:`wait` with ``raise_errors=True``). The ``wait``/``timeout``
  arguments of :meth:`pause`, :meth:`wait` and :meth:`stop` bound a hand-over between threads and are wall
  seconds whatever the pacing clock.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from .reader import BagError, BagReader, TopicInfo, normalize_topic, normalize_type, open_bag

PublishFn = Callable[[str, bytes], None]
EARLY_S = 0.0002  # s: a message due this soon is published without waiting (so short a wait overshoots)
LATE_S = 0.005  # s behind its time: a message counts in ReplayStats.late_messages


class PacingClock(Protocol):
    """What paces playback: seconds on a monotonic clock, and a wait that a pause, stop or rate change cuts
    short (the replay thread waits on its condition, which every control call notifies)."""

    def now(self) -> float:
        """Seconds on this clock (any origin, never decreasing)."""
        ...

    def wait_until(self, cond: threading.Condition, t: float) -> None:
        """With ``cond`` held: return once ``now() >= t`` or ``cond`` is notified, whichever comes first (the
        caller checks its state and the time again)."""
        ...


class MonotonicClock:
    """The wall clock (``time.monotonic``): the default pacing clock (the replay node's, the DAQ bag source's)."""

    def now(self) -> float:
        return time.monotonic()

    def wait_until(self, cond: threading.Condition, t: float) -> None:
        delay = t - time.monotonic()
        if delay > 0:
            cond.wait(delay)


@dataclass
class ReplayStats:
    published: dict[str, int] = field(default_factory=dict)
    loops: int = 0  # completed passes through the selection
    clock_published: int = 0
    max_late_s: float = 0.0  # largest delay of a message behind its due time (s of the pacing clock)
    late_messages: int = 0  # published more than LATE_S late
    position_ns: int = 0  # bag time of the message being / last published
    wall_s: float = 0.0  # s of the pacing clock (wall time by default) playback took, pauses excluded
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
        pacing_clock: PacingClock | None = None,
    ):
        self._thread: threading.Thread | None = None
        self.pacing_clock: PacingClock = pacing_clock if pacing_clock is not None else MonotonicClock()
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
        self._cond = threading.Condition()  # guards the control state below; notified on every change of it
        self._paused = False
        self._stop = False
        self._done = threading.Event()
        self._held = False
        self._paused_s = 0.0  # s of the pacing clock spent held by pauses
        self._rebase = False

    # --- control ------------------------------------------------------------------------------
    def set_rate_factor(self, rate_factor: float) -> None:
        """Bag seconds per second of the pacing clock; 0 or inf: as fast as possible. Takes effect at once."""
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
        """Pause; with ``wait`` > 0 return once the replay thread holds (at most ``wait`` wall s): after that
        nothing more is published until :meth:`resume`. Returns whether it holds (or is not playing)."""
        with self._cond:
            self._paused = True
            self._cond.notify_all()
            if self._thread is threading.current_thread():  # a callback pausing: held before the next message
                return True
            if wait > 0:
                self._cond.wait_for(lambda: self._held or not self._playing, wait)
            return self._held or not self._playing

    @property
    def _playing(self) -> bool:
        return self._thread is not None and not self._done.is_set()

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
        """Wait until ``due`` on the pacing clock; False (at once) on a pause, stop or rate change."""
        clock = self.pacing_clock
        with self._cond:
            while True:
                if self._stop or self._paused or self._rebase:
                    return False
                if clock.now() >= due:
                    return True
                clock.wait_until(self._cond, due)

    def _hold_while_paused(self) -> bool:
        """Block while paused (a wait for :meth:`resume` or :meth:`stop`, not for a time); True if it held."""
        with self._cond:
            if not self._paused:
                return False
            t0 = self.pacing_clock.now()
            self._held = True
            self._cond.notify_all()  # pause(wait=...) returns
            try:
                self._cond.wait_for(lambda: not self._paused or self._stop)
            finally:
                self._held = False
                self._paused_s += self.pacing_clock.now() - t0
            return True

    def _count_late(self, late: float) -> None:
        if late > self.stats.max_late_s:
            self.stats.max_late_s = late
        if late > LATE_S:
            self.stats.late_messages += 1

    def _run(
        self, publish: PublishFn, clock: Callable[[int], None] | None, on_finished: Callable[[ReplayStats], None] | None
    ) -> None:
        stats = self.stats
        started = self.pacing_clock.now()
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
            stats.wall_s = self.pacing_clock.now() - started - self._paused_s
            stats.finished = True
            with self._cond:
                self._done.set()
                self._cond.notify_all()  # pause(wait=...) returns
            if on_finished is not None:
                try:
                    on_finished(stats)
                except Exception:  # noqa: BLE001
                    pass

    def _play_once(self, publish: PublishFn, clock: Callable[[int], None] | None) -> None:
        stats = self.stats
        if not self.topics:
            return
        now = self.pacing_clock.now
        # message at bag time t is due at base_wall + (t - base_bag) / rate_factor; a pause or a rate change
        # moves the base to the last message published in this pass (position), at the time of the change
        base_bag = position = 0
        base_wall = 0.0
        last_clock: int | None = None
        first = True
        for msg in self.reader.messages(list(self.topics), self.start_ns, self.stop_ns):
            if self._stop:
                return
            t = msg.timestamp
            if first:
                base_bag, base_wall, position, first = t, now(), t, False
            # fast path (messages due now, nothing to change): no locking, no waiting -- keeps up with
            # several kHz of messages in Python
            fast = not (self._paused or self._rebase)
            if fast and not self.as_fast_as_possible:
                due = base_wall + (t - base_bag) / (self.rate_factor * 1e9)
                late = now() - due
                if late >= -EARLY_S:
                    self._count_late(late)
                else:
                    fast = False
            while not fast:
                held = self._hold_while_paused()
                if self._stop:
                    return
                with self._cond:
                    if self._rebase or held:
                        # rate change or pause: continue from the current bag position, now
                        self._rebase = False
                        base_bag, base_wall = position, now()
                if self.as_fast_as_possible:
                    break
                due = base_wall + (t - base_bag) / (self.rate_factor * 1e9)
                if clock is not None and self.clock_period_ns:
                    # keep /clock ticking during long gaps
                    step = self.clock_period_ns / (self.rate_factor * 1e9)
                    while not self._paused and not self._stop and not self._rebase:
                        # one reading for the test and the tick: a thread preempted between two readings
                        # would tick past the message it waits for, and /clock would then run back to it
                        wall = now()
                        if due - wall <= step:
                            break
                        now_bag = min(base_bag + round((wall - base_wall) * self.rate_factor * 1e9), t - 1)
                        if last_clock is None or now_bag - last_clock >= self.clock_period_ns:
                            clock(now_bag)
                            stats.clock_published += 1
                            last_clock = now_bag
                        if not self._wait_until(min(due, now() + step)):
                            break
                if self._wait_until(due):
                    self._count_late(now() - due)
                    break
                if self._stop:
                    return
            if clock is not None and (last_clock is None or t - last_clock >= self.clock_period_ns):
                clock(t)
                stats.clock_published += 1
                last_clock = t
            stats.position_ns = position = t
            publish(msg.topic, msg.data)
            stats.published[msg.topic] = stats.published.get(msg.topic, 0) + 1
        if clock is not None and not first and last_clock != stats.position_ns and not self._stop:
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


__all__ = ["BagReplayer", "BagError", "MonotonicClock", "PacingClock", "ReplayStats", "replay_to_list"]
