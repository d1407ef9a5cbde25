"""Replay: the engine (timing, rate, offset/duration, loop, pause, clock, errors) and the DAQ's bag source,
paced on a virtual clock and checked in virtual time; the replay node over DDS (wiring, no timing): a
simulated trial recorded, replayed and recorded again gives identical bytes and timestamps, a
``use_sim_time`` consumer of the replay sees exactly the offline data (so its analysis equals the offline
analysis), the pause/resume services and run-time rate reach the engine, and bags of other writers
(mcap_ros2, stock rosbags sqlite3) replay too.
"""

import math
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bag_helpers as S  # noqa: E402
import conftest  # noqa: E402
import ros_helpers  # noqa: E402

from walker_daq.bags.reader import BagError, open_bag  # noqa: E402
from walker_daq.bags.replay import EARLY_S, LATE_S, BagReplayer, MonotonicClock, replay_to_list  # noqa: E402
from walker_ros import contract as C  # noqa: E402

T0 = 1_700_000_000 * 10**9


@pytest.fixture(scope='module')
def one_second(tmp_path_factory):
    """1 s of the four sensor topics at 1 kHz (4000 messages)."""
    path = tmp_path_factory.mktemp('replay') / 'bag'
    msgs = S.sensor_stream(1000, t0_ns=T0)
    S.write_bag(path, msgs)
    return path, msgs


def expected(msgs, start=None, stop=None):
    return [(t, s, d) for t, _, s, d in msgs if (start is None or s >= start) and (stop is None or s < stop)]


# --- engine: pacing on a virtual clock (bag_helpers.VirtualClock: a wait jumps, nothing sleeps) --------------
EXACT = 1e-9  # s: float rounding of the virtual times


class Played:
    """A replayer on a virtual clock and what it released: ``times`` (virtual s), ``stamps`` (bag ns), ``data``;
    ``on_message(played, i)`` runs in the replay thread after message i."""

    def __init__(self, path, rate, topics=(C.ENCODERS.name,), on_message=None, **kwargs):
        self.clock = S.VirtualClock()
        self.start = self.clock.now()
        self.times, self.stamps, self.data = [], [], []
        self.on_message = on_message
        self.r = BagReplayer(path, topics=topics, rate_factor=rate, pacing_clock=self.clock, **kwargs)

    def publish(self, topic, data):
        self.times.append(self.clock.now())
        self.stamps.append(self.r.stats.position_ns)
        self.data.append(data)
        if self.on_message is not None:
            self.on_message(self, len(self.times) - 1)

    def run(self):
        with self.r:
            self.r.run(self.publish)
        return self

    def lag(self, rate, first_ns=T0, start=None):
        """Release time minus due time (start + bag offset / rate) of each message (s)."""
        start = self.start if start is None else start
        return np.array(self.times) - start - (np.array(self.stamps) - first_ns) * 1e-9 / rate


def test_as_fast_as_possible_plays_everything_in_order(one_second):
    path, msgs = one_second
    assert replay_to_list(path) == expected(msgs)
    p = Played(path, 0, topics=None).run()
    assert len(p.times) == len(msgs) and set(p.times) == {p.start}  # nothing waited for
    assert p.r.stats.wall_s == 0.0


@pytest.mark.parametrize('rate', [0.1, 0.5, 1.0, 4.0])
def test_message_k_is_released_at_its_bag_offset_over_the_rate(one_second, rate):
    path, _ = one_second
    p = Played(path, rate, topics=None, duration=0.5).run()
    assert len(p.times) == 4 * 500  # four topics at 1 kHz, 0.5 s of the bag
    assert np.abs(p.lag(rate)).max() < EXACT  # each message at its due time: none early, none late
    span = 0.499 / rate  # first to last message
    assert p.clock.now() - p.start == pytest.approx(span, abs=EXACT)
    assert p.r.stats.wall_s == pytest.approx(span, abs=EXACT)
    assert p.r.stats.max_late_s < EXACT and p.r.stats.late_messages == 0


def test_a_message_due_within_early_s_goes_out_without_waiting(one_second):
    """At 10x the 1 kHz messages are 0.1 ms apart: those due within EARLY_S (0.2 ms) go out together, at most
    that early, never late."""
    path, _ = one_second
    d = Played(path, 10.0, duration=0.1).run().lag(10.0)
    assert len(d) == 100 and d.max() < EXACT and -EARLY_S - EXACT < d.min() < -0.5 * EARLY_S


def test_start_offset_and_duration_select_a_window(one_second):
    path, msgs = one_second
    got = replay_to_list(path, start_offset=0.25, duration=0.1)
    assert got == expected(msgs, T0 + 250_000_000, T0 + 350_000_000)
    assert len(got) == 400
    p = Played(path, 2.0, start_offset=0.25, duration=0.1).run()
    assert len(p.times) == 100 and p.stamps[0] == T0 + 250_000_000
    assert np.abs(p.lag(2.0, first_ns=T0 + 250_000_000)).max() < EXACT  # the times count from the window


def test_loop_plays_each_pass_with_the_recorded_spacing(one_second):
    """Each pass starts when the one before ended (at its last message) and keeps the recorded spacing, also
    after a rate change at the end of a pass."""
    path, msgs = one_second
    one_pass = [d for t, _, s, d in msgs if t == C.INCLINOMETER.bag_name and s < T0 + 50_000_000]
    n = len(one_pass)

    def control(p, i):
        if i == n - 1:
            p.r.set_rate_factor(2.0)  # from the second pass on
        if p.r.stats.loops == 3:
            p.r.stop()

    p = Played(path, 1.0, topics=[C.INCLINOMETER.bag_name], loop=True, duration=0.05, on_message=control).run()
    assert n == 50 and p.data == one_pass * 3 + one_pass[:1]  # stopped at the first message of the fourth pass
    assert p.r.stats.loops == 3 and p.r.stats.finished and not p.r.running
    t = np.array(p.times) - p.start
    bag = (np.array(p.stamps) - T0) * 1e-9  # 0 ... 0.049 s in each pass
    assert np.abs(t[:n] - bag[:n]).max() < EXACT
    assert np.abs(t[n : 2 * n] - 0.049 - bag[n : 2 * n] / 2.0).max() < EXACT
    assert np.abs(t[2 * n : 3 * n] - 0.049 - 0.0245 - bag[2 * n : 3 * n] / 2.0).max() < EXACT
    assert t[3 * n] == pytest.approx(0.049 + 2 * 0.0245, abs=EXACT)


def test_pause_holds_playback_and_resume_continues_where_it_held(one_second):
    path, _ = one_second
    paused = threading.Event()

    def pause_after_100(p, i):
        if i == 99:
            p.r.pause()
            paused.set()

    p = Played(path, 1.0, duration=0.3, on_message=pause_after_100)
    r = p.r
    r.start(p.publish)
    try:
        assert paused.wait(10)
        assert r.pause(wait=10) and r.pause_held and r.paused
        p.clock.advance(5.0)  # 5 s go by paused
        assert len(p.times) == 100 and r.pause_held
        r.resume()
        assert r.wait(10, raise_errors=True)
    finally:
        r.stop()
    lag = p.lag(1.0)
    assert len(lag) == 300 and np.abs(lag[:100]).max() < EXACT
    assert np.abs(lag[100:] - 5.0).max() < EXACT  # nothing during the pause, and it is not made up by hurrying
    assert r.stats.wall_s == pytest.approx(0.299, abs=EXACT)  # pauses excluded


def test_started_paused_nothing_is_published_until_resume(one_second):
    path, _ = one_second
    p = Played(path, 2.0, duration=0.1)
    r = p.r
    r.start(p.publish, paused=True)
    try:
        assert r.pause(wait=10) and r.pause_held and p.times == []
        p.clock.advance(3.0)
        r.resume()
        assert r.wait(10, raise_errors=True)
    finally:
        r.stop()
    assert len(p.times) == 100 and np.abs(p.lag(2.0) - 3.0).max() < EXACT  # the first message at the resume


def test_a_rate_change_applies_from_the_message_being_played(one_second):
    path, _ = one_second

    def change(p, i):
        if i == 19:
            p.r.set_rate_factor(2.0)
        elif i == 499:
            p.r.set_rate_factor(0)  # as fast as possible

    p = Played(path, 0.1, on_message=change).run()
    t = np.array(p.times) - p.start
    bag = (np.array(p.stamps) - T0) * 1e-9
    assert len(t) == 1000
    assert np.abs(t[:20] - bag[:20] / 0.1).max() < EXACT  # 0.1x: 1 ms of the bag in 10 ms
    assert np.abs(t[20:500] - t[19] - (bag[20:500] - bag[19]) / 2.0).max() < EXACT  # 2x from message 19 on
    assert np.all(t[500:] == t[499])  # then all at once


def test_stop_ends_playback_at_once(one_second):
    path, _ = one_second

    def stop_at_10(p, i):
        if i == 10:
            p.r.stop()

    p = Played(path, 1.0, on_message=stop_at_10).run()
    assert len(p.times) == 11 and p.r.stats.finished and not p.r.running
    assert p.clock.now() == p.times[-1]  # nothing waited for after the stop


def test_a_slow_publisher_makes_messages_late_and_playback_catches_up(one_second):
    path, _ = one_second

    def slow_at_100(p, i):
        if i == 100:
            p.clock.advance(0.0105)  # this publish takes 10.5 ms

    p = Played(path, 1.0, duration=0.2, on_message=slow_at_100).run()
    lag = p.lag(1.0)
    assert len(lag) == 200  # late, not dropped
    assert np.abs(lag[:101]).max() < EXACT and np.abs(lag[111:]).max() < EXACT  # on time before and after
    assert lag[101:111] == pytest.approx(0.0105 - 0.001 * np.arange(1, 11), abs=EXACT)  # sent at once, catching up
    assert p.r.stats.max_late_s == pytest.approx(0.0095, abs=EXACT)
    assert p.r.stats.late_messages == 5  # 9.5, 8.5, 7.5, 6.5 and 5.5 ms > LATE_S
    assert LATE_S == 0.005


def test_wall_clock_waits_are_cut_short_by_pause_and_stop(one_second):
    """The default pacing clock: a pause, then a stop, wake the replay thread waiting for a message due 10 s
    later (the hand-overs are bounded by 5 s; nothing is timed)."""
    path, _ = one_second
    first = threading.Event()
    r = BagReplayer(path, topics=[C.ENCODERS.name], rate_factor=1e-4)  # 1 ms of the bag in 10 s
    assert isinstance(r.pacing_clock, MonotonicClock)
    r.start(lambda topic, data: first.set())
    try:
        assert first.wait(10)
        assert r.pause(wait=5) and r.pause_held
        r.resume()
        r.stop(timeout=5)
        assert not r.running and r.stats.finished and r.stats.total == 1
    finally:
        r.stop()


def assert_clock_within_a_period_behind(events, period_ns=10**6):
    """Each message of ``events`` [('clock' | 'msg', ns)] goes out with /clock at most one period behind its
    stamp, and never ahead of it."""
    last_clock = None
    for kind, t in events:
        if kind == 'clock':
            last_clock = t
        else:
            assert last_clock is not None and t - period_ns < last_clock <= t


def test_clock_follows_the_recorded_time(one_second):
    path, _ = one_second
    events = []
    with BagReplayer(path, rate_factor=0, duration=0.2) as r:
        r.run(
            lambda topic, data: events.append(('msg', r.stats.position_ns)),
            clock=lambda ns: events.append(('clock', ns)),
        )
    clocks = [t for kind, t in events if kind == 'clock']
    assert clocks == sorted(clocks) and clocks[0] == T0
    assert len(clocks) == 200  # one per ms of bag time (clock_period 1 ms)
    assert_clock_within_a_period_behind(events)


@pytest.mark.parametrize('rate', [1.0, 0.5])
def test_clock_ticks_every_clock_period_during_gaps(tmp_path, rate):
    msgs = S.sensor_stream(2, t0_ns=T0, rate=5.0, topics=[C.ENCODERS.bag_name])  # 200 ms apart
    S.write_bag(tmp_path / 'bag', msgs)
    clock = S.VirtualClock()
    ticks = []
    with BagReplayer(tmp_path / 'bag', rate_factor=rate, clock_period=0.02, pacing_clock=clock) as r:
        r.run(lambda topic, data: None, clock=lambda ns: ticks.append((clock.now(), ns)))
    at = np.array([w for w, _ in ticks]) - 1000.0
    ns = np.array([n for _, n in ticks])
    assert list(ns) == [T0 + k * 20_000_000 for k in range(11)]  # every 20 ms of the bag, from message to message
    assert np.abs(at - (ns - T0) * 1e-9 / rate).max() < EXACT  # each when the bag time it carries is due
    assert r.stats.clock_published == 11


def test_replay_offers_the_recorded_qos():
    """What the replay node publishes with: the first recorded profile (latched stays latched, best effort
    stays best effort); a bag without QoS (another tool's) gets the contract's profile of the topic."""
    pytest.importorskip('rclpy')
    from walker_daq.bags.reader import TopicInfo
    from walker_daq.bags.writer import default_qos
    from walker_daq.nodes.replay_node import qos_for

    latched = TopicInfo(C.EVENTS.bag_name, C.EVENTS.msgtype, qos=[default_qos(transient_local=True, depth=100)])
    assert qos_for(latched) == C.QosSpec(C.RELIABLE, 100, C.TRANSIENT_LOCAL)
    lossy = TopicInfo(C.ENCODERS.bag_name, C.ENCODERS.msgtype, qos=[default_qos(reliable=False, depth=3)])
    assert qos_for(lossy) == C.QosSpec(C.BEST_EFFORT, 10, C.VOLATILE)  # depth at least 10
    assert qos_for(TopicInfo(C.EVENTS.bag_name, C.EVENTS.msgtype)) == C.EVENTS.qos
    assert qos_for(TopicInfo('/other', 'std_msgs/msg/String')) == C.SENSOR_QOS


def test_publish_table_and_errors(one_second):
    path, msgs = one_second
    got = []
    with BagReplayer(path, pacing_clock=S.VirtualClock()) as r:
        r.run({C.ACCELEROMETER.name: got.append})
        assert set(r.stats.published) == {C.ACCELEROMETER.bag_name}
    assert got == [d for t, _, _, d in msgs if t == C.ACCELEROMETER.bag_name]
    with pytest.raises(BagError, match='no topic walker/nothing in the bag'):
        BagReplayer(path, topics=['walker/nothing'])
    with pytest.raises(
        BagError,
        match=(
            'topic %s has type sensor_msgs/msg/JointState in the bag, '
            'expected std_msgs/msg/String' % C.ENCODERS.bag_name
        ),
    ):
        BagReplayer(path, expected_types={C.ENCODERS.name: 'std_msgs/String'})
    with pytest.raises(ValueError, match='rate_factor'):
        BagReplayer(path, rate_factor=-1)
    with pytest.raises(ValueError, match='start_offset'):
        BagReplayer(path, start_offset=-1)

    def boom(topic, data):
        raise RuntimeError('publisher gone')

    r = BagReplayer(path, pacing_clock=S.VirtualClock())
    r.start(boom)
    assert r.wait(5)
    with pytest.raises(RuntimeError, match='publisher gone'):
        r.wait(0, raise_errors=True)
    assert r.stats.total == 0
    with pytest.raises(BagError, match='does not exist'):
        BagReplayer(path.parent / 'missing')


def test_damaged_bag_plays_up_to_the_damage(tmp_path, one_second):
    path, msgs = one_second
    import shutil

    shutil.copytree(path, tmp_path / 'cut')
    os.remove(tmp_path / 'cut' / 'metadata.yaml')
    f = tmp_path / 'cut' / 'bag.mcap'
    os.truncate(f, f.stat().st_size // 2)
    with BagReplayer(tmp_path / 'cut', rate_factor=0) as r:
        assert r.reader.damaged
        got = []
        r.run(lambda topic, data: got.append(data))
    assert (
        0 < len(got) < len(msgs)
        and got == [d for _, _, _, d in msgs][: len(got)]
        or sorted(got) == sorted(d for _, _, _, d in msgs[: len(got)])
    )


def test_the_daq_bag_source_plays_at_the_recorded_spacing(one_second):
    """walker-daq source:=bag (BagSource, the DAQ node's engine): its sensor topics, each message at its bag
    offset over rate_factor on the pacing clock, then the finished event."""
    from walker_daq.nodes.bag_source import SENSOR_TOPICS, BagSource

    path, msgs = one_second
    clock = S.VirtualClock()
    released = {t: [] for t in SENSOR_TOPICS}
    events = []

    class Publisher:
        def __init__(self, topic):
            self.topic = topic

        def publish(self, data):
            released[self.topic].append((clock.now(), data))

    source = BagSource(
        str(path),
        {t: Publisher(t) for t in SENSOR_TOPICS},
        {},
        now=clock.now,
        on_event=lambda kind, text, t: events.append(kind),
        log=lambda level, text: None,
        rate_factor=2.0,
        restamp=False,
        duration=0.5,
        pacing_clock=clock,
    )
    source.run()
    assert events == ['started', 'finished'] and source.exit_code == 0
    for topic in SENSOR_TOPICS:
        assert [d for _, d in released[topic]] == [d for t, _, s, d in msgs if t == topic][:500]
        at = np.array([w for w, _ in released[topic]]) - 1000.0
        assert np.abs(at - np.arange(500) * 1e-3 / 2.0).max() < EXACT


# --- over DDS: a simulated trial ------------------------------------------------------------------------
# Every node of these tests runs in a namespace of its own (the bag topic names do not change: the
# recorder stores them relative to its namespace, the replay node publishes them relative to its own).
@pytest.fixture
def ns(unique_name):
    return '/' + unique_name


def resume(node, name):
    """Resume a replay node started with paused:=true (std_srvs/Trigger ~/resume)."""
    from std_srvs.srv import Trigger

    client = node.create_client(Trigger, name + '/resume')
    try:
        assert client.wait_for_service(timeout_sec=30), 'no %s/resume service' % name
        # (called from the test thread while the node spins in its own thread)
        future = client.call_async(Trigger.Request())
        S.wait_for(future.done, 20, 'the resume service')
        assert future.result().success
    finally:
        node.destroy_client(client)


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    """A 3 s simulated trial (walker_sim, trial_L4, real time) recorded by the recorder node."""
    domain = next(conftest._domain_cycle)
    env = ros_helpers.node_env({'ROS_DOMAIN_ID': domain})
    ns = '/tsim%d_%s' % (os.getpid(), os.urandom(4).hex())
    bag = tmp_path_factory.mktemp('sim') / 'trial'
    rec = ros_helpers.start_node(
        S.node_cmd('walker_daq.nodes.recorder_node', 'output:=%s' % bag, 'flush_period:=0.25', ns=ns),
        name='recorder',
        env=env,
    )
    sim = None
    try:
        rec.wait_for_output('recording /diagnostics', timeout=30, stream='stderr')
        # (wait_for_subscribers: the trial starts once the recorder subscribes, so it is recorded from t = 0)
        # (exit_on_end false: the simulator stays to answer the recorder's parameter query on a loaded machine)
        sim = ros_helpers.start_node(
            S.node_cmd(
                'walker_sim.nodes.sim_node',
                'params:=trial_L4',
                'duration:=3.0',
                'exit_on_end:=false',
                'wait_for_subscribers:=1',
                ns=ns,
            ),
            name='sim',
            env=env,
        )
        sim.wait_for_output('finished:', timeout=90, stream='stderr')
        rec.wait_for_output('trial metadata: parameters of the simulator', timeout=20, stream='stderr')
        rec.wait_for_output('trial event finished', timeout=20, stream='stderr')
        time.sleep(0.5)  # the recorder drains its queues
    finally:
        if sim is not None:
            sim.close()
        assert rec.stop() == 0, rec.describe()
        rec.close()
    return bag


@pytest.mark.dds
def test_simulated_trial_is_self_describing(sim_bag):
    import json

    with open_bag(sim_bag) as bag:
        assert not bag.damaged
        meta = bag.trial_metadata()
        counts = {t: i.count for t, i in bag.topics.items()}
        events = [bag.decode(m).event for m in bag.messages([C.EVENTS.name])]
        spans = json.loads(bag.custom_data['walker_topic_stats'])
    assert meta.source == 'simulation' and meta.params_name == 'trial_L4' and meta.trial_label == 'L#4'
    assert meta.ramp_angle == pytest.approx(math.radians(2.05))
    sim = meta.simulation
    assert sim['model'] == 'hunt_crossley' and sim['sample_rate'] == 1000.0 and sim['real_time'] is True
    assert sim['initial_state'] == pytest.approx(
        [0.0, 0.4114, -0.1399, 0.0512, 0.1708, 0.0048, 2.8056, -0.4126, 3e-06, 4.93e-07]
    )
    assert meta.walker_params['leg_length'] == pytest.approx(0.4143)
    assert meta.software['walker_testbed']
    with open_bag(sim_bag) as bag:
        for topic in S.SENSOR_TOPICS:
            assert 2900 <= counts[topic] <= 3001, (topic, counts[topic])
            # what the recorder reports lost is what is missing from the 1 kHz sample grid (0 on an idle machine)
            t = np.array([m.timestamp for m in bag.messages([topic])])
            missing = int(np.sum(np.round(np.diff(t) / 1e6) - 1))
            assert spans[topic]['lost'] == missing, topic
    assert events[0] == 'started' and events[-1] == 'finished'
    assert counts[C.GROUND_TRUTH_STEPS.bag_name] >= 2


def test_record_replay_record_gives_identical_bytes_and_timestamps(sim_bag, tmp_path, ros_node, rclpy_context, ns):
    topics = S.SENSOR_TOPICS + [C.EVENTS.bag_name, C.GROUND_TRUTH_STEPS.bag_name]
    with open_bag(sim_bag) as a:
        counts = {t: a.topics[t].count for t in topics}
    copy = tmp_path / 'again'
    rec = ros_node(S.recorder_cmd(copy, 'use_sim_time:=true', ns=ns), name='recorder2')
    rec.wait_for_output('recording /diagnostics', timeout=30, stream='stderr')
    host = S.SpinningNode(rclpy_context, 'watch', namespace=ns)
    try:
        diag = S.DiagnosticsWatch(host.node, ns)
        play = ros_node(
            S.replay_cmd(
                sim_bag,
                'paused:=true',
                'rate_factor:=2.0',
                'topics:=[%s]' % ','.join(topics + [C.TRIAL_METADATA.bag_name]),
                ns=ns,
            ),
            name='replay',
        )
        # start once the recorder's readers have matched the replay's writers (not merely the other way round)
        try:
            S.wait_for(
                lambda: all(int(diag.last()[2].get('%s%s: publishers' % (ns, t), 0)) >= 1 for t in topics),
                30,
                'the second recorder to see the replay publishers',
            )
        except AssertionError:
            raise AssertionError('recorder reports %s' % (diag.last(),)) from None
        resume(host.node, ns + '/walker_replay')
        play.wait_for_output('replay finished', timeout=60, stream='stderr')
        assert play.wait(timeout=20) == 0, play.describe()
        # (the recorder may still be working through its queues on a loaded machine)
        try:
            S.wait_for(
                lambda: all(int(diag.last()[2].get('%s%s: messages' % (ns, t), -1)) >= n for t, n in counts.items()),
                30,
                'the second recorder to report every replayed message',
            )
        except AssertionError:
            raise AssertionError('expected %s, recorder reports %s' % (counts, diag.last()[2])) from None
        assert diag.last()[2]['messages_lost'] == '0'
    finally:
        host.close()
    assert rec.stop() == 0, rec.describe()
    with open_bag(sim_bag) as a, open_bag(copy) as b:
        for topic in topics:
            first = [(m.timestamp, m.data) for m in a.messages([topic])]
            second = [(m.timestamp, m.data) for m in b.messages([topic])]
            assert len(second) == len(first), topic
            assert second == first, topic
        meta_a, meta_b = a.trial_metadata(), b.trial_metadata()
    assert meta_b.trial_label == meta_a.trial_label == 'L#4'
    assert meta_b.simulation['initial_state'] == meta_a.simulation['initial_state']
    assert meta_b.extra['upstream_recorder']['instance'] == meta_a.recorder['instance']


def test_replay_gives_a_sim_time_consumer_the_offline_data(sim_bag, ros_node, rclpy_context, ns):
    """Replayed with /clock at 4x: a use_sim_time node receives exactly the bag's data, so any analysis of it
    (here the gait analysis of walker_analysis.gait.pipeline) equals the offline analysis of the bag."""
    from rclpy.parameter import Parameter
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    host = S.SpinningNode(
        rclpy_context, 'consumer', namespace=ns, parameter_overrides=[Parameter('use_sim_time', value=True)]
    )
    enc, acc, clocks, at_receive = [], [], [], []
    try:
        node = host.node
        node.create_subscription(
            JointState,
            C.ENCODERS.name,
            lambda m: (enc.append(m), at_receive.append(node.get_clock().now().nanoseconds)),
            qos,
        )
        node.create_subscription(Imu, C.ACCELEROMETER.name, acc.append, qos)
        node.create_subscription(
            Clock, C.CLOCK.name, lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 100
        )
        play = ros_node(
            S.replay_cmd(
                sim_bag,
                'rate_factor:=4.0',
                'paused:=true',
                'topics:=[%s,%s]' % (C.ENCODERS.bag_name, C.ACCELEROMETER.bag_name),
                ns=ns,
            ),
            name='replay',
        )
        S.wait_for(lambda: all(sub.get_publisher_count() >= 1 for sub in node.subscriptions), 30, 'replay publishers')
        resume(node, ns + '/walker_replay')
        play.wait_for_output('replay finished', timeout=60, stream='stderr')
        with open_bag(sim_bag) as bag:
            n_enc = bag.topics[C.ENCODERS.bag_name].count
            n_acc = bag.topics[C.ACCELEROMETER.bag_name].count
            S.wait_for(lambda: len(enc) >= n_enc and len(acc) >= n_acc, 20, 'all replayed messages')
            off_enc = [bag.decode(m) for m in bag.messages([C.ENCODERS.bag_name])]
            off_acc = [bag.decode(m) for m in bag.messages([C.ACCELEROMETER.bag_name])]
            end_ns = max(m.timestamp for m in bag.messages([C.ENCODERS.bag_name, C.ACCELEROMETER.bag_name]))
        sim_now = node.get_clock().now().nanoseconds
    finally:
        host.close()
    stamp = lambda h: h.stamp.sec * 10**9 + h.stamp.nanosec  # noqa: E731
    live_t = np.array([stamp(m.header) for m in enc]) * 1e-9
    live_q = np.array([list(m.position) for m in enc])
    live_at = np.array([stamp(m.header) for m in acc]) * 1e-9
    live_a = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in acc])
    off_t = np.array([stamp(m.header) for m in off_enc]) * 1e-9
    off_q = np.array([list(m.position) for m in off_enc])
    off_at = np.array([stamp(m.header) for m in off_acc]) * 1e-9
    off_a = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in off_acc])
    assert np.array_equal(live_t, off_t) and np.array_equal(live_q, off_q)
    assert np.array_equal(live_at, off_at) and np.array_equal(live_a, off_a)
    # the consumer's ROS time is the recorded time base
    assert clocks == sorted(clocks) and clocks[-1] == end_ns and abs(sim_now - end_ns) < 20 * 10**6
    # (a message may be handled before or after the /clock update sent just before it: separate topics)
    assert at_receive == sorted(at_receive) and at_receive[-1] <= end_ns
    try:
        from walker_analysis.gait import WalkerGeometry, analyze_arrays
        from walker_sim.params import load_params
    except ImportError:  # the offline analysis lives in another module: the data equality above is the contract
        return
    geometry = WalkerGeometry.from_params(load_params('trial_L4'))
    live = analyze_arrays(live_t, live_q, live_at, live_a, geometry)
    offline = analyze_arrays(off_t, off_q, off_at, off_a, geometry)
    assert np.array_equal(live.strikes, offline.strikes) and len(offline.strikes) >= 1
    assert [repr(x) for x in live.steps] == [repr(x) for x in offline.steps]


def test_replay_node_pause_resume_services(tmp_path, ros_node, rclpy_context, one_second, ns):
    """The node's controls reach the engine (whose timing is tested above, in virtual time): started paused it
    publishes nothing, ~/resume plays, ~/pause answers once playback holds (the node's count after it is what
    the subscriber gets), rate_factor set at run time and ~/set_paused false play the rest."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import JointState
    from std_srvs.srv import SetBool, Trigger

    path, _ = one_second
    host = S.SpinningNode(rclpy_context, 'controller', namespace=ns)
    got = []
    try:
        node = host.node
        node.create_subscription(JointState, C.ENCODERS.name, got.append, 2000)
        replay = S.DiagnosticsWatch(node, ns, name='walker_replay: replay')
        play = ros_node(
            S.replay_cmd(
                path,
                'paused:=true',
                'rate_factor:=0.02',  # 1000 messages in 50 s: the pause comes long before the end
                'topics:=[%s]' % C.ENCODERS.name,
                'wait_for_subscribers:=20.0',
                ns=ns,
            ),
            name='replay',
        )
        play.wait_for_output('replaying', timeout=30, stream='stderr')
        resume = node.create_client(Trigger, 'walker_replay/resume')
        pause = node.create_client(Trigger, 'walker_replay/pause')
        set_paused = node.create_client(SetBool, 'walker_replay/set_paused')
        set_params = node.create_client(SetParameters, 'walker_replay/set_parameters')
        for client in (resume, pause, set_paused, set_params):
            assert client.wait_for_service(timeout_sec=20), client.srv_name
        # the node's own count (its diagnostics, 1 Hz): nothing published while it starts paused
        S.wait_for(lambda: replay.last()[2].get('state') == 'paused', 10, 'the replay to report paused')
        assert replay.last()[2]['messages_published'] == '0' and got == []
        assert resume.call(Trigger.Request(), timeout_sec=10).message == 'playing'
        S.wait_for(lambda: len(got) >= 3, 20, 'messages after resume')
        assert pause.call(Trigger.Request(), timeout_sec=10).message == 'paused'  # answered once it holds

        def held():  # the node's count in its first report of the pause (those of the start say 0)
            counts = [int(v['messages_published']) for _, _, v in replay.statuses if v.get('state') == 'paused']
            return next((c for c in counts if c > 0), None)

        S.wait_for(lambda: held() is not None, 10, 'a report after the pause')
        n = held()
        S.wait_for(lambda: len(got) >= n, 10, 'the messages published before the pause')
        assert len(got) == n < 1000
        as_fast_as_possible = Parameter(
            name='rate_factor', value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.0)
        )
        answer = set_params.call(SetParameters.Request(parameters=[as_fast_as_possible]), timeout_sec=10)
        assert answer.results[0].successful
        assert set_paused.call(SetBool.Request(data=False), timeout_sec=10).message == 'playing'
        play.wait_for_output('replay finished', timeout=30, stream='stderr')
        S.wait_for(lambda: len(got) == 1000, 10, 'all messages')
    finally:
        host.close()
    assert play.wait(timeout=10) == 0


def test_bags_of_other_tools_replay(tmp_path, ros_node, rclpy_context, ns):
    """A Foxglove mcap_ros2 file and a stock rosbags sqlite3 bag, same topic types: replayed byte for byte."""
    from mcap_ros2.writer import Writer as McapRos2Writer
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosbags.rosbag2 import StoragePlugin, Writer
    from sensor_msgs.msg import Imu, JointState

    from walker_msgs.msg import Inclination, ModelState

    ts = S.store()
    msgs = S.sensor_stream(200, t0_ns=T0)
    with open(tmp_path / 'foxglove.mcap', 'wb') as f:
        w = McapRos2Writer(f)
        schemas = {}
        for topic, typ, stamp, data in msgs:
            if typ not in schemas:
                schemas[typ] = w.register_msgdef(typ.replace('/msg/', '/'), ts.generate_msgdef(typ, ros_version=2)[0])
            w.write_message(
                topic, schemas[typ], S.to_plain(ts.deserialize_cdr(data, typ)), log_time=stamp, publish_time=stamp
            )
        w.finish()
    with Writer(tmp_path / 'stock', version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {}
        for topic, typ, stamp, data in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], stamp, data)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    for source in (tmp_path / 'foxglove.mcap', tmp_path / 'stock'):
        host = S.SpinningNode(rclpy_context, 'consumer', namespace=ns)
        got = {t: [] for t in S.SENSOR_TOPICS}
        try:
            for topic, cls in zip(S.SENSOR_TOPICS, (JointState, Imu, Inclination, ModelState)):
                host.node.create_subscription(cls, topic.lstrip('/'), got[topic].append, qos, raw=True)
            play = ros_node(
                S.replay_cmd(source, 'rate_factor:=0', 'paused:=true', ns=ns), name='replay_%s' % source.name
            )
            S.wait_for(
                lambda: all(sub.get_publisher_count() >= 1 for sub in host.node.subscriptions), 30, 'replay publishers'
            )
            resume(host.node, ns + '/walker_replay')
            play.wait_for_output('replay finished', timeout=30, stream='stderr')
            S.wait_for(lambda: all(len(v) == 200 for v in got.values()), 10, 'all messages of %s' % source.name)
        finally:
            host.close()
        for topic in S.SENSOR_TOPICS:
            sent = [d + b'\0' * (-len(d) % 4) for t, _, _, d in msgs if t == topic]
            assert got[topic] == sent, (source.name, topic)


class PreemptedClock(S.VirtualClock):
    """A loaded machine: each reading of the pacing clock comes 0-10 ms after the one before it."""

    def __init__(self):
        super().__init__()
        self.rng = np.random.default_rng(7)

    def now(self):
        self.t += self.rng.uniform(0.0, 0.010)
        return self.t


def test_clock_never_runs_back_when_the_replay_thread_is_preempted(tmp_path):
    msgs = S.sensor_stream(50, t0_ns=T0, rate=5.0, topics=[C.ENCODERS.bag_name])  # 200 ms apart
    S.write_bag(tmp_path / 'bag', msgs)
    events = []
    with BagReplayer(tmp_path / 'bag', clock_period=0.001, pacing_clock=PreemptedClock()) as r:
        r.run(
            lambda topic, data: events.append(('msg', r.stats.position_ns)),
            clock=lambda ns: events.append(('clock', ns)),
        )
    clocks = [t for kind, t in events if kind == 'clock']
    assert len(clocks) > 5 and clocks == sorted(clocks) and len(set(clocks)) == len(clocks)
    assert_clock_within_a_period_behind(events)
