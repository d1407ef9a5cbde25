"""Replay: the engine (timing, rate, offset/duration, loop, pause, clock, errors) and the replay node over
DDS: a simulated trial recorded, replayed and recorded again gives identical bytes and timestamps, a
``use_sim_time`` consumer of the replay sees exactly the offline data (so its analysis equals the
offline analysis), and bags of other writers (mcap_ros2, stock rosbags sqlite3) replay too.
"""

import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bag_helpers as S  # noqa: E402
import conftest  # noqa: E402
import ros_helpers  # noqa: E402

from walker_daq.bags.reader import BagError, open_bag  # noqa: E402
from walker_daq.bags.replay import BagReplayer, replay_to_list  # noqa: E402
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


# --- engine -------------------------------------------------------------------------------------------
def test_as_fast_as_possible_plays_everything_in_order(one_second):
    path, msgs = one_second
    t = time.monotonic()
    assert replay_to_list(path) == expected(msgs)
    assert time.monotonic() - t < 5.0


@pytest.mark.parametrize('rate, duration', [(1.0, 0.5), (4.0, 1.0), (0.5, 0.2)])
def test_rate_factor_scales_the_recorded_timing(one_second, rate, duration):
    path, _ = one_second
    walls, bags = [], []

    def publish(topic, data):
        walls.append(time.monotonic())
        bags.append(r.stats.position_ns)

    with BagReplayer(path, topics=[C.ENCODERS.name], rate_factor=rate, duration=duration) as r:
        t0 = time.monotonic()
        r.run(publish)
        wall = time.monotonic() - t0
    assert len(bags) == int(duration * 1000)
    span = (bags[-1] - bags[0]) * 1e-9 / rate
    assert span * 0.95 - 0.02 <= wall <= span + 0.5
    # each message at its due time: wall offset vs scaled bag offset (median, robust to a loaded machine)
    lag = np.array(walls) - walls[0] - (np.array(bags) - bags[0]) * 1e-9 / rate
    assert np.median(np.abs(lag)) < 0.01
    assert lag.min() > -0.002  # never early


def test_start_offset_and_duration_select_a_window(one_second):
    path, msgs = one_second
    got = replay_to_list(path, start_offset=0.25, duration=0.1)
    assert got == expected(msgs, T0 + 250_000_000, T0 + 350_000_000)
    assert len(got) == 400


def test_loop_starts_again(one_second):
    path, msgs = one_second
    seen = []
    r = BagReplayer(path, topics=[C.INCLINOMETER.bag_name], rate_factor=0, loop=True, duration=0.05)
    r.start(lambda topic, data: seen.append(data))
    S.wait_for(lambda: r.stats.loops >= 3, 10, 'three passes')
    r.stop()
    one_pass = [d for t, _, s, d in msgs if t == C.INCLINOMETER.bag_name and s < T0 + 50_000_000]
    assert seen[: 3 * len(one_pass)] == one_pass * 3
    assert r.stats.finished and not r.running


def test_pause_holds_playback_and_resume_continues(one_second):
    path, _ = one_second
    pause_s = 0.4  # how long the test keeps playback paused
    r = BagReplayer(path, topics=[C.ENCODERS.name], rate_factor=1.0, duration=0.6)
    times = []
    r.start(lambda topic, data: times.append(time.monotonic()))
    S.wait_for(lambda: len(times) > 50, 10, 'playback to run')
    r.pause()
    S.wait_for(lambda: r.pause_held, 5, 'the replay thread to hold')
    n = len(times)
    paused_at = time.monotonic()
    time.sleep(pause_s)
    assert len(times) == n and r.paused and r.pause_held
    r.resume()
    assert r.wait(5)
    assert len(times) == 600 and r.stats.error is None
    assert times[n] - paused_at >= pause_s  # nothing during the pause
    assert times[-1] - times[0] >= 0.6 + pause_s - 0.05  # the pause is not made up by playing faster


def test_rate_change_and_stop_take_effect_at_once(one_second):
    path, _ = one_second
    r = BagReplayer(path, topics=[C.ENCODERS.name], rate_factor=0.1)
    walls = []
    r.start(lambda topic, data: walls.append(time.monotonic()))
    S.wait_for(lambda: len(walls) > 20, 10, '21 messages at 0.1x')
    assert walls[20] - walls[0] >= 20 * 0.010 - 0.004  # 0.1x: 1 ms of the bag in 10 ms, never early
    r.set_rate_factor(0)  # as fast as possible
    assert r.wait(5) and len(walls) == 1000
    r2 = BagReplayer(path, rate_factor=0.01)
    r2.start(lambda topic, data: None)
    t = time.monotonic()
    r2.stop()
    assert time.monotonic() - t < 1.0 and r2.stats.finished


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
    last_clock = None
    for kind, t in events:
        if kind == 'clock':
            last_clock = t
        else:
            assert last_clock is not None and t - 10**6 < last_clock <= t  # the clock never runs ahead


def test_clock_ticks_during_gaps(tmp_path):
    msgs = S.sensor_stream(2, t0_ns=T0, rate=5.0, topics=[C.ENCODERS.bag_name])  # 200 ms apart
    S.write_bag(tmp_path / 'bag', msgs)
    clocks = []
    with BagReplayer(tmp_path / 'bag', rate_factor=1.0, clock_period=0.02) as r:
        r.run(lambda topic, data: None, clock=clocks.append)
    assert 8 <= len(clocks) <= 12 and clocks == sorted(clocks)
    assert clocks[0] == T0 and clocks[-1] == T0 + 200_000_000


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


@pytest.mark.slow
def test_publish_table_and_errors(one_second):
    path, msgs = one_second
    got = []
    with BagReplayer(path) as r:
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

    r = BagReplayer(path)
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
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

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
                'rate_factor:=0.5',
                'topics:=[%s]' % C.ENCODERS.name,
                'wait_for_subscribers:=20.0',
                ns=ns,
            ),
            name='replay',
        )
        play.wait_for_output('replaying', timeout=30, stream='stderr')
        resume = node.create_client(Trigger, 'walker_replay/resume')
        pause = node.create_client(Trigger, 'walker_replay/pause')
        assert resume.wait_for_service(timeout_sec=20) and pause.wait_for_service(timeout_sec=20)
        # the node's own count (its diagnostics, 1 Hz): nothing published while it starts paused
        S.wait_for(lambda: replay.last()[2].get('state') == 'paused', 10, 'the replay to report paused')
        assert replay.last()[2]['messages_published'] == '0' and got == []
        assert resume.call(Trigger.Request(), timeout_sec=10).message == 'playing'
        S.wait_for(lambda: len(got) > 50, 10, 'messages after resume')
        assert pause.call(Trigger.Request(), timeout_sec=10).message == 'paused'  # answered once it holds
        reports = len(replay.statuses)
        S.wait_for(lambda: len(replay.statuses) > reports, 10, 'a report after the pause')
        n = int(replay.last()[2]['messages_published'])
        S.wait_for(lambda: len(got) == n, 10, 'the messages published before the pause')
        time.sleep(0.4)  # stay paused: nothing more may come
        assert len(got) == n < 1000 and replay.last()[2]['messages_published'] == str(n)
        resume.call(Trigger.Request(), timeout_sec=10)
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
