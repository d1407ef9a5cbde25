"""Helpers of the bag tests (test_bag_*.py, test_recording.py); no tests here (hence not a test_*.py module).

Synthetic sensor messages (serialized with the walker typestore), bags written with BagWriter, the
recorder / replay node command lines, and an in-process rclpy node spinning in a thread (on the test's
own context and domain id).
"""

import math
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from walker_ros import contract as C  # noqa: E402

# the 1 kHz topics of a simulated trial (bag names) and the types of the topics the bag tests write
SENSOR_TOPICS = [t.bag_name for t in (C.ENCODERS, C.ACCELEROMETER, C.INCLINOMETER, C.GROUND_TRUTH_STATE)]
TYPES = {
    t.bag_name: t.msgtype
    for t in (C.ENCODERS, C.ACCELEROMETER, C.INCLINOMETER, C.GROUND_TRUTH_STATE, C.EVENTS, C.GROUND_TRUTH_STEPS)
}


def store():
    from walker_daq.bags.typestore import walker_typestore

    return walker_typestore()


def sensor_message(ts, topic, k, stamp_ns):
    """Message k of a sensor topic (rosbags object) with header.stamp = stamp_ns; values depend on k."""
    T = ts.types
    header = T['std_msgs/msg/Header'](
        stamp=T['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=C.by_name(topic).frame_id,
    )
    x = math.sin(k * 0.01)
    if topic == C.ENCODERS.bag_name:
        return T['sensor_msgs/msg/JointState'](
            header=header, name=['leg1', 'leg2'], position=np.array([x, -x]), velocity=np.zeros(0), effort=np.zeros(0)
        )
    if topic == C.ACCELEROMETER.bag_name:
        V, Q = T['geometry_msgs/msg/Vector3'], T['geometry_msgs/msg/Quaternion']
        cov = np.array([-1.0] + [0.0] * 8)
        return T['sensor_msgs/msg/Imu'](
            header=header,
            orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=cov,
            angular_velocity=V(x=0.0, y=0.0, z=0.0),
            angular_velocity_covariance=cov,
            linear_acceleration=V(x=x, y=9.81, z=0.5 * x),
            linear_acceleration_covariance=np.eye(3).ravel() * 0.0025,
        )
    if topic == C.INCLINOMETER.bag_name:
        return T['walker_msgs/msg/Inclination'](header=header, angle=0.1 * x, angle_variance=3e-6)
    if topic == C.GROUND_TRUTH_STATE.bag_name:
        return T['walker_msgs/msg/ModelState'](
            header=header,
            model='hunt_crossley',
            x_hip=0.001 * k,
            y_hip=0.41,
            theta1=x,
            theta2=-x,
            x_hip_dot=0.4,
            y_hip_dot=0.0,
            theta1_dot=0.0,
            theta2_dot=0.0,
            z1=0.0,
            z2=0.0,
            normal_force=np.array([60.0, 0.0]),
            friction_force=np.array([1.0, 0.0]),
            stance_leg=1,
            double_support=False,
        )
    raise KeyError(topic)


def sensor_stream(n, t0_ns=1_700_000_000 * 10**9, rate=1000.0, topics=SENSOR_TOPICS, ts=None):
    """[(topic, msgtype, stamp_ns, cdr bytes)] for n samples of each topic, in time order."""
    ts = ts or store()
    out = []
    period = int(round(1e9 / rate))
    for k in range(n):
        stamp = t0_ns + k * period
        for topic in topics:
            msg = sensor_message(ts, topic, k, stamp)
            out.append((topic, TYPES[topic], stamp, bytes(ts.serialize_cdr(msg, TYPES[topic]))))
    return out


def to_plain(obj):
    """A rosbags message as nested dicts/lists (what mcap_ros2's writer takes)."""
    if hasattr(obj, '__dataclass_fields__'):
        return {k: to_plain(getattr(obj, k)) for k in obj.__dataclass_fields__ if not k.startswith('_')}
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (list, tuple)):
        return [to_plain(x) for x in obj]
    return obj


def write_bag(path, messages, storage='mcap', close=True, metadata=None, **kwargs):
    """Write [(topic, msgtype, stamp, data)] with BagWriter; close=False leaves it as a crash would (flushed)."""
    from walker_daq.bags.metadata import CUSTOM_DATA_KEY
    from walker_daq.bags.writer import BagWriter, default_qos

    custom = {CUSTOM_DATA_KEY: metadata.to_json()} if metadata is not None else None
    w = BagWriter(path, storage=storage, custom_data=custom, **kwargs)
    for topic, msgtype, stamp, data in messages:
        if topic not in w.topics:
            w.add_topic(topic, msgtype, qos=default_qos(transient_local=topic == C.EVENTS.bag_name))
        w.write(topic, stamp, data)
    if close:
        w.close()
    else:
        w.flush()
    return w


def trial_stream(stream):
    """The sensor stream after a walker/trial_metadata message (params trial_L4): a trial post-processing loads."""
    from walker_daq.bags.metadata import METADATA_TOPIC, METADATA_TYPE, TrialMetadata

    meta = TrialMetadata(trial_label="fuzz", source="simulation")
    meta.set_params("trial_L4")
    ts = store()
    data = bytes(ts.serialize_cdr(ts.types[METADATA_TYPE](data=meta.to_json()), METADATA_TYPE))
    return meta, [("/" + METADATA_TOPIC, METADATA_TYPE, stream[0][2], data)] + list(stream)


def check_repair_record(d, before, name, capsys, out_dir, cli_path=False):
    """repair -> info -> process: the repaired bag's record lists every lost span (topic, count, time range,
    cause), never 0 lost when messages are missing; info says "repaired from a damaged bag" with the spans;
    process carries the DAMAGED note with them. ``before``: the messages of the undamaged bag. Returns the
    messages of the repaired bag."""
    from walker_analysis.postprocess import cli as pp_cli
    from walker_analysis.postprocess.batch import process_batch
    from walker_daq import bag_cli
    from walker_daq.bags.reader import open_bag

    with open_bag(d) as bag:
        bag.verify()
        counts = {t: i.count for t, i in bag.topics.items()}
        after = [(m.topic, m.timestamp, m.data) for m in bag.messages()]
        assert not bag.damaged and sum(counts.values()) == len(after), (name, bag.warnings)
        record, topics = bag.repair_record(), set(bag.topics)
    missing = sorted(set(before) - set(after), key=lambda m: m[1])
    if not missing:
        assert record is None or record["messages_lost"] in (0, None), (name, record)
    else:
        assert record is not None, f"{name}: {len(missing)} messages missing, no record of them"
        assert record["from"] == "a damaged bag" and record["repairs"] == 1, name
        assert record["messages_lost"] is None or record["messages_lost"] == len(missing), (name, record)
        spans = record["spans"]
        assert spans and all(sp["cause"] and sp["where"] and sp["text"] for sp in spans), (name, spans)
        assert all(sp["count"] is None or sp["count"] > 0 for sp in spans), (name, spans)
        assert all(set(sp["topics"]) <= topics and sum(sp["topics"].values()) <= (sp["count"] or 2**62) for sp in spans)
        per_topic = {}
        for topic, _, _ in missing:
            per_topic[topic] = per_topic.get(topic, 0) + 1
        named = {t: sum(sp["topics"].get(t, 0) for sp in spans) for t in topics}
        assert all(n <= per_topic.get(t, 0) for t, n in named.items()), (name, named, per_topic)
        if record["messages_lost"] is not None and all(sum(sp["topics"].values()) == sp["count"] for sp in spans):
            assert {t: n for t, n in named.items() if n} == per_topic, name  # every topic known

        def covers(sp, t):
            a, b = sp["from_ns"], sp["to_ns"]
            return (a is None or a <= t) and (b is None or t <= b)

        stray = [m for m in missing if not any(covers(sp, m[1]) for sp in spans)]
        assert not stray, f"{name}: lost at {stray[0][1]} ns, outside every span's time range: {spans}"
    assert bag_cli.main(["info", str(d)]) == 0
    out = capsys.readouterr().out
    if record is None:
        assert "repaired from a damaged bag" not in out, name
    else:
        n = record["messages_lost"]
        assert f"warning: repaired from a damaged bag: {'an unknown number of' if n is None else n} messages" in out
        assert all(sp["text"] in out for sp in record["spans"]), name
    pp = out_dir / f"pp_{d.name}"
    if cli_path:
        pp_cli.main(["process", str(d), "--out", str(pp), "--no-figures", "-q"])
        notes = [ln for ln in capsys.readouterr().out.splitlines() if " DAMAGED: " in ln]
    else:
        notes = [message for _, message in process_batch([d], pp, figures=False).damaged]
    if record is None:
        assert not notes, (name, notes)
    else:
        assert len(notes) == 1 and all(sp["text"] in notes[0] for sp in record["spans"]), (name, notes)
    return after


def read_all(path, topics=None):
    from walker_daq.bags.reader import open_bag

    with open_bag(path) as bag:
        return [(m.topic, m.timestamp, m.data) for m in bag.messages(topics)]


def node_cmd(module, *params, ns=None, ros_args=()):
    """Command line of a node module; ``ns``: its namespace (tests run their nodes in a namespace of their
    own, so that another test run that happens to share the domain id cannot interfere)."""
    cmd = [sys.executable, '-m', module, '--ros-args']
    for p in params:
        cmd += ['-p', p]
    if ns:
        cmd += ['-r', '__ns:=%s' % ns]
    return cmd + list(ros_args)


def recorder_cmd(output, *params, ns=None):
    return node_cmd('walker_daq.nodes.recorder_node', 'output:=%s' % output, "sim_node:=''", *params, ns=ns)


def replay_cmd(bag, *params, ns=None):
    return node_cmd('walker_daq.nodes.replay_node', 'bag:=%s' % bag, *params, ns=ns)


class SpinningNode:
    """An rclpy node on ``context``, spun by a SingleThreadedExecutor in a daemon thread."""

    def __init__(self, context, name, **kwargs):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy.create_node(name, context=context, **kwargs)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self._stop and self.executor.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - context shut down under us
                break

    def close(self):
        self._stop = True
        self.thread.join(timeout=5)
        self.executor.shutdown(timeout_sec=1)
        self.node.destroy_node()


class VirtualClock:
    """The replay engine's pacing clock in virtual time (walker_daq.bags.replay.PacingClock): a wait jumps to
    the time waited for, so playback runs at once and every message is released at its exact virtual time.
    Time passes otherwise only by ``advance(dt)`` (a test holding playback paused, a slow publisher)."""

    def __init__(self, start=1000.0):
        self.t = float(start)

    def now(self):
        return self.t

    def wait_until(self, cond, t):
        self.t = max(self.t, float(t))

    def advance(self, dt):
        self.t += float(dt)


def wait_for(predicate, timeout, what, interval=0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(interval)
    raise AssertionError('timed out after %.0f s waiting for %s' % (timeout, what))


def wait_matched(publishers, timeout=15.0):
    wait_for(lambda: all(p.get_subscription_count() >= 1 for p in publishers), timeout, 'subscribers to match')


class DiagnosticsWatch:
    """Collects the DiagnosticStatus messages of one node (default: the recorder) in namespace ``ns``."""

    def __init__(self, node, ns=None, name='walker_record: recorder'):
        from diagnostic_msgs.msg import DiagnosticArray

        self.name = ('%s/%s' % (ns.strip('/'), name)) if ns else name
        self.statuses = []
        self.stamps = []
        node.create_subscription(DiagnosticArray, C.DIAGNOSTICS.name, self._on, 50)

    def _on(self, msg):
        for s in msg.status:
            if s.name == self.name:
                level = s.level if isinstance(s.level, int) else ord(s.level)
                self.statuses.append((level, s.message, {kv.key: kv.value for kv in s.values}))
                self.stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)

    def last(self):
        return self.statuses[-1] if self.statuses else (None, '', {})
