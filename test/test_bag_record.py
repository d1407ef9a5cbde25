"""The recorder node over real DDS: clean stops, SIGKILL, disk full, unwritable output, wrong types.

The recorder runs as a subprocess (walker_daq.nodes.recorder_node) on the test's domain id; the test
publishes from an in-process rclpy node: the CDR bytes serialized here are published raw, so the bag
must hold exactly them (plus the padding to a multiple of 4 bytes that DDS adds on the wire), with
header.stamp as the bag timestamp.
"""

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bag_helpers as S  # noqa: E402

from walker_daq.bags.metadata import CUSTOM_DATA_KEY, TrialMetadata  # noqa: E402
from walker_daq.bags.reader import open_bag  # noqa: E402
from walker_daq.bags.repair import repair_bag  # noqa: E402
from walker_ros import contract as C  # noqa: E402

pytestmark = pytest.mark.timeout(120)


def make_publishers(node, topics):
    """Publishers of the (bag) topics, relative: in the node's namespace."""
    from walker_ros.messages import msg_class
    from walker_ros.qos import to_profile

    return {t: node.create_publisher(msg_class(S.TYPES[t]), t.lstrip('/'), to_profile(C.by_name(t))) for t in topics}


@pytest.fixture
def ns(unique_name):
    return '/' + unique_name


def started_event(ts, stamp):
    T = ts.types
    msg = T['walker_msgs/msg/TrialEvent'](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id='ramp'
        ),
        event='started',
        step_index=0,
        detail=C.event_detail(
            'model impact, parameters trial_L2',
            model='impact',
            params='trial_L2',
            initial_state=[0.2, -0.2, -1.7, -0.7],
        ),
    )
    return bytes(ts.serialize_cdr(msg, 'walker_msgs/msg/TrialEvent'))


@pytest.mark.parametrize('storage, sig', [('mcap', signal.SIGINT), ('sqlite3', signal.SIGTERM)])
def test_recorder_records_exact_bytes_and_closes_cleanly(tmp_path, ros_node, rclpy_context, ns, storage, sig):
    bag = tmp_path / 'trial'
    rec = ros_node(
        S.recorder_cmd(
            bag,
            'storage:=%s' % storage,
            "trial_label:='L#4'",
            'params:=trial_L4',
            "operator_notes:='slope re-levelled'",
            'calibration:=\'{"enc1_offset": 0.0012}\'',
            ns=ns,
        ),
        name='recorder',
    )
    rec.wait_for_output('recording /diagnostics', timeout=30, stream='stderr')
    ts = S.store()
    host = S.SpinningNode(rclpy_context, 'test_publisher', namespace=ns)
    try:
        topics = S.SENSOR_TOPICS + [C.EVENTS.bag_name]
        pubs = make_publishers(host.node, topics)
        diag = S.DiagnosticsWatch(host.node, ns)
        S.wait_matched(pubs.values())
        stream = S.sensor_stream(400, t0_ns=time.time_ns())
        event = started_event(ts, stream[0][2])
        pubs[C.EVENTS.bag_name].publish(event)
        for i, (topic, _, _, data) in enumerate(stream):
            pubs[topic].publish(data)
            if i % 40 == 39:
                time.sleep(0.01)
        S.wait_for(
            lambda: int(diag.last()[2].get('messages_recorded', 0)) >= len(stream) + 1,
            20,
            'the recorder to report all messages',
        )
        assert diag.last()[2]['messages_lost'] == '0'
        assert diag.last()[0] == 0
    finally:
        host.close()
    rec._signal(sig)
    rec.wait(timeout=20)
    assert rec.proc.returncode == 0, rec.describe()
    assert (bag / 'metadata.yaml').exists() and not (bag / '.space_reserve').exists()
    with open_bag(bag) as reader:
        assert not reader.damaged, reader.warnings
        assert reader.storage == storage
        for topic in S.SENSOR_TOPICS:
            got = [(m.timestamp, m.data) for m in reader.messages([topic])]
            # DDS pads every serialized payload to a multiple of 4 bytes (RTPS alignment)
            assert got == [(s, d + b'\0' * (-len(d) % 4)) for t, _, s, d in stream if t == topic], topic
        events = [reader.decode(m) for m in reader.messages([C.EVENTS.bag_name])]
        assert [e.event for e in events] == ['started']
        meta = reader.trial_metadata()
        assert meta.trial_label == 'L#4' and meta.params_name == 'trial_L4' and meta.source == 'simulation'
        assert meta.operator_notes == 'slope re-levelled' and meta.calibration == {'enc1_offset': 0.0012}
        assert meta.ramp_angle == pytest.approx(0.0357792, rel=1e-5)
        assert meta.simulation['model'] == 'impact' and meta.simulation['initial_state'] == [0.2, -0.2, -1.7, -0.7]
        assert meta.software['rosbags'] and meta.software['walker_testbed']
        assert TrialMetadata.from_json(reader.custom_data[CUSTOM_DATA_KEY]).to_dict() == meta.to_dict()
        spans = json.loads(reader.custom_data['walker_topic_stats'])
        assert spans[C.ENCODERS.bag_name]['count'] == 400 and spans[C.ENCODERS.bag_name]['lost'] == 0
        diags = [reader.decode(m) for m in reader.messages([C.DIAGNOSTICS.name])]
        assert any(s.name == '%s/walker_record: recorder' % ns.strip('/') for d in diags for s in d.status)


class Streamer(threading.Thread):
    """Publishes the four sensor topics at ``rate`` Hz with header.stamp = wall time of publication."""

    def __init__(self, pubs, rate=1000.0):
        super().__init__(daemon=True)
        self.pubs, self.rate, self.stop = pubs, rate, threading.Event()
        self.sent = []  # stamps
        self.ts = S.store()

    def run(self):
        k = 0
        start = time.monotonic()
        while not self.stop.is_set():
            due = start + k / self.rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            stamp = time.time_ns()
            for topic in S.SENSOR_TOPICS:
                self.pubs[topic].publish(
                    bytes(self.ts.serialize_cdr(S.sensor_message(self.ts, topic, k, stamp), S.TYPES[topic]))
                )
            self.sent.append(stamp)
            k += 1


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkill_loses_at_most_the_last_second(tmp_path, ros_node, rclpy_context, ns, storage):
    """Everything the recorder had received 1 s before a SIGKILL is in the file.

    What it had received is what it reported on /diagnostics (per-topic counts, stamped with the wall
    clock): on a loaded machine the recorder may lag behind the publisher, and messages still queued in
    DDS are not the bag's to lose. Without lag (checked when the last report shows it), that is also
    every message published more than 1 s before the kill.
    """
    bag = tmp_path / 'killed'
    rec = ros_node(S.recorder_cmd(bag, 'storage:=%s' % storage, ns=ns), name='recorder')
    rec.wait_for_output('recording /diagnostics', timeout=30, stream='stderr')
    host = S.SpinningNode(rclpy_context, 'test_streamer', namespace=ns)
    try:
        pubs = make_publishers(host.node, S.SENSOR_TOPICS)
        diag = S.DiagnosticsWatch(host.node, ns)
        S.wait_matched(pubs.values())
        streamer = Streamer(pubs)
        streamer.start()
        S.wait_for(
            lambda: len([t for t in diag.stamps if t > streamer.sent[0] + 10**9]) >= 2 if streamer.sent else False,
            20,
            'two recorder reports while streaming',
        )
        time.sleep(1.2)
        kill_ns = time.time_ns()
        os.kill(rec.pid, signal.SIGKILL)
        rec.wait(timeout=10)
        streamer.stop.set()
        streamer.join(5)
    finally:
        host.close()
    assert rec.proc.returncode == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()
    reports = [(t, values) for t, (_, _, values) in zip(diag.stamps, diag.statuses) if t <= kill_ns - 10**9]
    assert reports, 'no recorder report older than 1 s before the kill'
    report_ns, report = reports[-1]
    with open_bag(bag) as reader:  # readable as it is, with a warning
        assert reader.damaged and reader.warnings
        stamps = {t: [m.timestamp for m in reader.messages([t])] for t in S.SENSOR_TOPICS}
    sent = streamer.sent
    for topic in S.SENSOR_TOPICS:
        received = int(report['%s%s: messages' % (ns, topic)])
        assert received > 50, 'the recorder was starved: %d messages of %s' % (received, topic)
        assert len(stamps[topic]) >= received, (
            '%s: %d messages in the bag, but %d were received %.2f s before the kill'
            % (topic, len(stamps[topic]), received, (kill_ns - report_ns) * 1e-9)
        )
        assert set(stamps[topic]) <= set(sent) and stamps[topic] == sorted(stamps[topic]), topic
        if report['%s%s: lost' % (ns, topic)] == '0':
            assert stamps[topic][:received] == sent[:received], topic  # in order, no gaps
    lag = (report_ns - sent[min(int(report['%s%s: messages' % (ns, C.ENCODERS.bag_name)]), len(sent)) - 1]) * 1e-9
    if lag < 0.2:  # the recorder kept up: every message published 1.2 s before the kill is there
        assert len(stamps[C.ENCODERS.bag_name]) >= len([s for s in sent if s <= kill_ns - 1.2e9])
    repaired = repair_bag(bag)
    assert repaired.repaired and (bag / 'metadata.yaml').exists()
    from rosbags.rosbag2 import Reader

    with Reader(bag) as r:
        assert r.message_count == repaired.message_count >= sum(len(v) for v in stamps.values())
    if storage == 'mcap':
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with open(next(bag.glob('*.mcap')), 'rb') as f:
            n = sum(1 for _ in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
        assert n == repaired.message_count


RLIMIT_WRAPPER = (
    'import resource, runpy, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); '
    'resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv.pop(1)),) * 2); '
    'sys.argv[0] = "walker-record"; runpy.run_module("walker_daq.nodes.recorder_node", run_name="__main__")'
)


def test_disk_full_stops_recording_but_not_the_node(tmp_path, ros_node, rclpy_context, ns):
    """The kernel refuses writes past 600 kB (RLIMIT_FSIZE, like a full disk): clear error, node alive, bag readable."""
    bag = tmp_path / 'full'
    cmd = S.recorder_cmd(bag, ns=ns)
    rec = ros_node([sys.executable, '-c', RLIMIT_WRAPPER, '600000'] + cmd[3:], name='recorder')
    rec.wait_for_output('recording /diagnostics', timeout=30, stream='stderr')
    host = S.SpinningNode(rclpy_context, 'test_streamer', namespace=ns)
    try:
        pubs = make_publishers(host.node, S.SENSOR_TOPICS)
        diag = S.DiagnosticsWatch(host.node, ns)
        S.wait_matched(pubs.values())
        streamer = Streamer(pubs)
        streamer.start()
        try:
            rec.wait_for_output('recording stopped', timeout=30, stream='stderr')
            S.wait_for(lambda: diag.last()[0] == 2, 10, 'diagnostics level ERROR')
        finally:
            streamer.stop.set()
            streamer.join(5)
        level, message, values = diag.last()
        assert values['state'] == 'error' and 'File too large' in message and str(bag) in message
        time.sleep(0.5)
        assert rec.running(), 'the recorder exited on a storage error'
    finally:
        host.close()
    err = rec.stderr_text()
    assert 'File too large' in err and str(bag) in err
    assert rec.stop() == 1  # exit status 1 after a recording error, on SIGINT
    with open_bag(bag) as reader:
        n = reader.message_count
        stamps = [m.timestamp for m in reader.messages([C.ENCODERS.bag_name])]
    assert n > 500
    assert stamps == sorted(stamps) and set(stamps) <= set(streamer.sent)


@pytest.mark.parametrize('case', ['exists', 'not a directory'])
def test_a_recorder_that_cannot_record_refuses_to_start(tmp_path, ros_node, case, ns):
    """The output exists, or cannot be created: exit 2 at once with the path and the reason, so that a launched
    trial cannot run unrecorded."""
    if case == 'exists':
        bag = tmp_path / 'bag'
        bag.mkdir()
        reason = 'exists already'
    else:
        (tmp_path / 'a_file').write_text('not a directory')
        bag = tmp_path / 'a_file' / 'bag'
        reason = 'cannot create the bag'
    rec = ros_node(S.recorder_cmd(bag, ns=ns), name='recorder')
    assert rec.wait(30.0) == 2
    err = rec.stderr_text()
    assert 'refusing to start: cannot record' in err and str(bag) in err and reason in err
    assert 'Traceback' not in err
    assert case == 'exists' or not bag.exists()


def test_wrong_topic_type_is_reported(tmp_path, ros_node, rclpy_context, ns):
    """walker/encoders published as std_msgs/String: not recorded, and the recorder says why."""
    from std_msgs.msg import String

    bag = tmp_path / 'bag'
    rec = ros_node(
        S.recorder_cmd(bag, 'topics:=[%s, %s]' % (C.ENCODERS.name, C.INCLINOMETER.name), ns=ns), name='recorder'
    )
    rec.wait_for_output('recording %s%s' % (ns, C.INCLINOMETER.bag_name), timeout=30, stream='stderr')
    host = S.SpinningNode(rclpy_context, 'test_wrong', namespace=ns)
    try:
        wrong = host.node.create_publisher(String, C.ENCODERS.name, 10)
        diag = S.DiagnosticsWatch(host.node, ns)
        S.wait_for(lambda: 'is published as std_msgs/msg/String' in rec.stderr_text(), 15, 'the type error')
        S.wait_for(lambda: diag.last()[0] == 1, 10, 'diagnostics level WARN')
        wrong.publish(String(data='x'))
    finally:
        host.close()
    assert (
        'recorded as sensor_msgs/msg/JointState' in rec.stderr_text()
        and ns + C.ENCODERS.bag_name + ' is' in rec.stderr_text()
    )
    assert rec.stop() == 0
    with open_bag(bag) as reader:
        assert reader.topics[C.ENCODERS.bag_name].msgtype == 'sensor_msgs/msg/JointState'
        assert reader.topics[C.ENCODERS.bag_name].count == 0


def test_walker_topics_are_discovered_in_the_recorders_namespace_only(tmp_path, ros_node, rclpy_context, ns):
    """A step-metric topic of the analysis node (any walker_msgs type) is found and recorded; the same names
    outside the recorder's namespace (another rig, another test run on the domain) are not mixed in."""
    from walker_msgs.msg import GaitStep, Inclination
    from walker_ros.qos import to_profile

    bag = tmp_path / 'bag'
    rec = ros_node(S.recorder_cmd(bag, ns=ns), name='recorder')
    rec.wait_for_output('recording /diagnostics', timeout=30, stream='stderr')
    ts = S.store()
    host = S.SpinningNode(rclpy_context, 'test_pub', namespace=ns)
    try:
        diag = S.DiagnosticsWatch(host.node, ns)
        ours = host.node.create_publisher(Inclination, C.INCLINOMETER.name, to_profile(C.INCLINOMETER))
        foreign = host.node.create_publisher(Inclination, C.INCLINOMETER.bag_name, to_profile(C.INCLINOMETER))
        steps = host.node.create_publisher(GaitStep, C.GAIT_STEPS.name, to_profile(C.GAIT_STEPS))
        S.wait_for(lambda: ('recording %s%s' % (ns, C.GAIT_STEPS.bag_name)) in rec.stderr_text(), 20, 'the step topic')
        S.wait_matched([ours, steps])
        mine = [d for _, _, _, d in S.sensor_stream(5, topics=[C.INCLINOMETER.bag_name], ts=ts)]
        other = [d for _, _, _, d in S.sensor_stream(5, t0_ns=10**18, topics=[C.INCLINOMETER.bag_name], ts=ts)]
        for a, b in zip(mine, other):
            ours.publish(a)
            foreign.publish(b)
        steps.publish(GaitStep(step_index=7, step_period=0.49))
        # the recorder's own count of what it took (its diagnostics), not a guess of how long that takes
        counts = lambda: diag.last()[2]  # noqa: E731
        S.wait_for(
            lambda: (
                counts().get('%s%s: messages' % (ns, C.INCLINOMETER.bag_name)) == str(len(mine))
                and counts().get('%s%s: messages' % (ns, C.GAIT_STEPS.bag_name)) == '1'
            ),
            20,
            'the recorder to take them',
        )
    finally:
        host.close()
    assert rec.stop() == 0
    with open_bag(bag) as reader:
        assert [m.data for m in reader.messages([C.INCLINOMETER.bag_name])] == mine
        assert [reader.decode(m).step_index for m in reader.messages([C.GAIT_STEPS.bag_name])] == [7]
        assert not any(t.startswith(C.INCLINOMETER.bag_name) and t != C.INCLINOMETER.bag_name for t in reader.topics)
