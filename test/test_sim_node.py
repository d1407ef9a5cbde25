"""The simulator node (walker_sim.nodes.sim_node) over real DDS, the way the rig's consumers see it.

Every test starts the node as a subprocess (``python -m walker_sim.nodes.sim_node``) on the
test's own ROS_DOMAIN_ID, in a namespace of its own (``-r __ns:=/<unique>``, so the
relative topic names of the contract are checked too), and watches its topics from an
rclpy Context of this process (``rclpy_context``; ``ros_helpers.TopicCollector``).
See README.md, "Topic contract".
"""

import math
import statistics
import sys
import time

import pytest
import ros_helpers

from walker_ros import contract as C
from walker_ros.contract import parse_event_detail

ENCODER_STEP = 2.0 * math.pi / 7200  # rad per count at the default encoder_counts_per_rev
DIAG_NAME = 'walker_sim: simulation'
# An initial state of the proposed model off the gait (5.1) with theta1_dot = 5 rad/s instead of
# 2.8056: `walker simulate --initial-state=0.0,0.4114,-0.1399,0.0512,0.1708,0.0048,5.0,-0.4126,3.0e-6,0.493e-6`
# falls at t = 0.62 s with no step.
FALLING_STATE = [0.0, 0.4114, -0.1399, 0.0512, 0.1708, 0.0048, 5.0, -0.4126, 3.0e-6, 0.493e-6]


# --------------------------------------------------------------------------- helpers


def _qos(sensor=True, best_effort=False):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if sensor:  # reliable, volatile like the node's sensor profile (or best effort), but with a long
        # queue: a subscriber starved of CPU for a while catches up instead of losing samples
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=20000,
            reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def _t(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def _start_sim(ros_node, ns, *params, remaps=()):
    """walker_sim.nodes.sim_node in namespace /ns with ``-p name:=value`` for each of ``params``."""
    cmd = [sys.executable, '-m', 'walker_sim.nodes.sim_node', '--ros-args', '-r', '__ns:=/' + ns]
    for remap in remaps:
        cmd += ['-r', remap]
    for p in params:
        cmd += ['-p', p]
    return ros_node(cmd, name='walker_sim')


class _Sim:
    """A running sim node and a collector subscribed to (some of) its topics.

    The collector subscribes before the node starts; under load DDS discovery can still
    take a second or two, so tests never assume that they got the first samples (the
    transient_local topics, walker/events and walker/ground_truth/steps, they always get).
    ``private_globals``: remap /diagnostics and /clock into the test's namespace, for tests
    that check what arrives there (another test run on the same domain id would mix in).
    """

    TOPICS = {
        'encoders': ('sensor_msgs.msg', 'JointState', C.ENCODERS.name, True),
        'accel': ('sensor_msgs.msg', 'Imu', C.ACCELEROMETER.name, True),
        'incl': ('walker_msgs.msg', 'Inclination', C.INCLINOMETER.name, True),
        'state': ('walker_msgs.msg', 'ModelState', C.GROUND_TRUTH_STATE.name, True),
        'steps': ('walker_msgs.msg', 'GaitStep', C.GROUND_TRUTH_STEPS.name, False),
        'events': ('walker_msgs.msg', 'TrialEvent', C.EVENTS.name, False),
    }

    def __init__(
        self,
        ros_node,
        context,
        ns,
        topics,
        params=(),
        diagnostics=False,
        clock=False,
        private_globals=False,
        use_sim_time=False,
        best_effort=False,
    ):
        import importlib

        from rclpy.parameter import Parameter

        self.ns = ns
        remaps = ['%s:=/%s%s' % (t.name, ns, t.name) for t in (C.DIAGNOSTICS, C.CLOCK)] if private_globals else []
        overrides = [Parameter('use_sim_time', Parameter.Type.BOOL, True)] if use_sim_time else None
        self.col = ros_helpers.TopicCollector(context, 'probe_' + ns, overrides, remaps)
        for key in topics:
            module, cls, topic, sensor = self.TOPICS[key]
            self.col.subscribe(
                key, getattr(importlib.import_module(module), cls), self.topic(topic), _qos(sensor, best_effort)
            )
        if diagnostics:
            from diagnostic_msgs.msg import DiagnosticArray

            self.col.subscribe('diag', DiagnosticArray, C.DIAGNOSTICS.name, 10)
        if clock:
            from rosgraph_msgs.msg import Clock

            self.col.subscribe('clock', Clock, C.CLOCK.name, _qos(True, best_effort))
        self.proc = _start_sim(ros_node, ns, *params, remaps=remaps)

    def topic(self, rel):
        return '/%s/%s' % (self.ns, rel)

    def msgs(self, key):
        return self.col.messages(key)

    def count(self, key):
        return self.col.count(key)

    def until(self, predicate, timeout, what):
        try:
            self.col.spin_until(predicate, timeout, self.proc, what)
        except AssertionError as exc:
            counts = ', '.join('%s %d' % (k, len(v)) for k, v in self.col.records.items())
            raise AssertionError('%s\nreceived: %s; events %s' % (exc, counts, self.events())) from None

    def spin(self, seconds):
        self.col.spin_for(seconds, self.proc)

    def events(self):
        return [m.event for m in self.msgs('events')]

    def event(self, name):
        return self.msgs('events')[self.events().index(name)]

    def sim_status(self):
        """The node's diagnostic statuses, in order of arrival."""
        return [s for m in self.msgs('diag') for s in m.status if s.name == DIAG_NAME and s.hardware_id == 'walker_sim']

    def close(self):
        self.col.close()


@pytest.fixture
def sim(ros_node, rclpy_context, unique_name):
    """Factory: sim(topics, params=(), ...) -> _Sim (closed at teardown, node stopped by ros_node)."""
    made = []

    def make(topics, params=(), **kwargs):
        s = _Sim(ros_node, rclpy_context, unique_name, topics, params, **kwargs)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def _header_t(msg):
    return _t(msg.header.stamp)


def _after_last_restart(records, stamp_of):
    """(stamps, arrival times) of the (arrival, message) records after the last backward jump of the
    stamps, i.e. of the last trial (a reset restarts the stamps)."""
    stamps = [stamp_of(m) for _, m in records]
    start = max((i for i in range(1, len(stamps)) if stamps[i] < stamps[i - 1]), default=0)
    return stamps[start:], [t for t, _ in records[start:]]


def _by_stamp(msgs):
    return sorted(msgs, key=lambda m: _t(m.header.stamp))


def _accel_norm(msg):
    a = msg.linear_acceleration
    return math.sqrt(a.x * a.x + a.y * a.y + a.z * a.z)


def _sign_changes(times, values, max_gap=0.005):
    """Times (linearly interpolated) where ``values`` changes sign, exact zeros skipped; a gap in the
    data of more than ``max_gap`` s (samples lost in transport) ends a segment: None is put there."""
    out = []
    prev_t = prev_v = None
    for t, v in zip(times, values):
        if prev_t is not None and t - prev_t > max_gap:
            out.append(None)
            prev_t = prev_v = None
        if v == 0.0:
            continue
        if prev_v is not None and (v > 0) != (prev_v > 0):
            out.append(prev_t + (t - prev_t) * prev_v / (prev_v - v))
        prev_t, prev_v = t, v
    return out


def _assert_quantised(position, step=ENCODER_STEP):
    for p in position:
        counts = p / step
        assert abs(counts - round(counts)) < 1e-6, 'encoder reading %r is not a multiple of 2*pi/7200' % p


def _check_heel_strike_spikes(accel, steps, factor=3.0, half_window=0.020):
    norms = [(_t(m.header.stamp), _accel_norm(m)) for m in accel]
    median = statistics.median(a for _, a in norms)
    assert 8.0 < median < 12.0, median
    checked = 0
    for step in steps:
        t_hs = _t(step.heel_strike_time)
        window = [a for t, a in norms if abs(t - t_hs) <= half_window]
        if len(window) < 2 * half_window * 1000 * 0.9:  # strike too close to the end of the data
            continue
        checked += 1
        assert max(window) > factor * median, (
            'no accelerometer spike at the heel strike of step %d (t=%.4f): max |a| %.1f, median %.1f m/s^2'
            % (step.step_index, t_hs, max(window), median)
        )
    assert checked >= 2, 'too few heel strikes inside the accelerometer data (%d)' % checked
    return median


# --------------------------------------------------------------------------- a. types, frames, units


@pytest.mark.timeout(90)
def test_topics_types_frames_and_units(sim):
    import numpy as np
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from walker_msgs.msg import TrialEvent

    s = sim(['encoders', 'accel', 'incl', 'state', 'steps'], ['duration:=60.0'], diagnostics=True)
    s.until(
        lambda: s.count('encoders') >= 1500 and s.count('steps') >= 3 and s.sim_status(),
        30.0,
        '1.5 s of samples, 3 steps and a diagnostics status',
    )

    # the graph: every topic of the contract, published by this node, with its type and QoS
    types = dict(s.col.node.get_topic_names_and_types())
    expected = {
        s.topic(C.ENCODERS.name): ('sensor_msgs/msg/JointState', DurabilityPolicy.VOLATILE),
        s.topic(C.ACCELEROMETER.name): ('sensor_msgs/msg/Imu', DurabilityPolicy.VOLATILE),
        s.topic(C.INCLINOMETER.name): ('walker_msgs/msg/Inclination', DurabilityPolicy.VOLATILE),
        s.topic(C.GROUND_TRUTH_STATE.name): ('walker_msgs/msg/ModelState', DurabilityPolicy.VOLATILE),
        s.topic(C.GROUND_TRUTH_STEPS.name): ('walker_msgs/msg/GaitStep', DurabilityPolicy.TRANSIENT_LOCAL),
        s.topic(C.EVENTS.name): ('walker_msgs/msg/TrialEvent', DurabilityPolicy.TRANSIENT_LOCAL),
        C.DIAGNOSTICS.name: ('diagnostic_msgs/msg/DiagnosticArray', DurabilityPolicy.VOLATILE),
        C.CLOCK.name: ('rosgraph_msgs/msg/Clock', DurabilityPolicy.VOLATILE),
    }
    for topic, (type_name, durability) in expected.items():
        assert types.get(topic) == [type_name], (topic, types.get(topic))
        pubs = [
            p
            for p in s.col.node.get_publishers_info_by_topic(topic)
            if p.node_name == 'walker_sim' and p.node_namespace == '/' + s.ns
        ]
        assert len(pubs) == 1, (topic, pubs)
        assert pubs[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE, topic
        assert pubs[0].qos_profile.durability == durability, topic
    services = dict(s.col.node.get_service_names_and_types())
    assert services.get(s.topic(C.RESET.name)) == ['walker_msgs/srv/ResetSimulation']
    assert services.get(s.topic('walker_sim/set_parameters')) == ['rcl_interfaces/srv/SetParameters']

    enc = _by_stamp(s.msgs('encoders'))
    for m in enc:
        assert list(m.name) == ['leg1', 'leg2'] and m.header.frame_id == 'hip'
        assert len(m.position) == 2 and not m.velocity and not m.effort
        _assert_quantised(m.position)
    # encoders = ground-truth leg angles, quantised (zero offsets 0): |reading - theta| <= half a count
    truth = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in s.msgs('state')}
    matched = 0
    for m in enc:
        gt = truth.get((m.header.stamp.sec, m.header.stamp.nanosec))
        if gt is not None:
            matched += 1
            assert abs(m.position[0] - gt.theta1) <= ENCODER_STEP / 2 + 1e-9
            assert abs(m.position[1] - gt.theta2) <= ENCODER_STEP / 2 + 1e-9
    assert matched >= 1000, matched
    alpha = [m.position[0] - m.position[1] for m in enc]
    assert 0.2 < max(alpha) < 1.0 and -1.0 < min(alpha) < -0.2, 'alpha is not a gait in rad'

    accel = s.msgs('accel')
    for m in accel:
        assert m.header.frame_id == 'accelerometer'
        assert m.orientation_covariance[0] == -1.0 and m.angular_velocity_covariance[0] == -1.0
        assert m.linear_acceleration_covariance[0] == pytest.approx(0.05**2)
    median = statistics.median(_accel_norm(m) for m in accel)
    assert 8.0 < median < 12.0, 'accelerometer not in m/s^2: median |a| %.3f' % median
    assert max(abs(c) for m in accel for c in (m.linear_acceleration.x, m.linear_acceleration.y)) <= 50 * 9.80665
    assert statistics.median(m.linear_acceleration.y for m in accel) > 7.0  # y up the leg: gravity reads +g

    incl = s.msgs('incl')
    pairs = []
    for m in incl:
        assert m.header.frame_id == 'inclinometer'
        assert abs(m.angle) < 1.0, 'inclination %r rad' % m.angle
        assert m.angle_variance == pytest.approx(math.radians(0.1) ** 2)
        gt = truth.get((m.header.stamp.sec, m.header.stamp.nanosec))
        if gt is not None:
            pairs.append((m.angle, gt.theta1, gt.theta2))
    # it follows leg 1 (an accelerometer-based reading: corrupted by the leg's own motion), not leg 2
    a, th1, th2 = np.array(pairs).T
    assert np.corrcoef(a, th1)[0, 1] > 0.5 and abs(np.corrcoef(a, th2)[0, 1]) < 0.3
    assert 0.05 < np.std(a) < 0.6

    for m in s.msgs('state'):
        assert m.header.frame_id == 'ramp' and m.model == 'hunt_crossley'
        assert m.stance_leg in (0, 1, 2)
        assert 0.3 < m.y_hip < 0.45 and abs(m.theta1) < 1.0 and abs(m.theta2) < 1.0
        assert all(math.isfinite(f) and f >= 0.0 for f in m.normal_force)

    steps = s.msgs('steps')
    for prev, m in zip(steps, steps[1:]):
        assert m.step_index == prev.step_index + 1
        assert {m.stance_leg, prev.stance_leg} == {1, 2}
        assert _t(m.heel_strike_time) - _t(prev.heel_strike_time) == pytest.approx(m.step_period, abs=2e-6)
    for m in steps:
        assert m.header.frame_id == 'ramp'
        assert 0.3 < m.step_period < 0.7 and 0.1 < m.step_length < 0.25 and 0.2 < m.hip_velocity < 0.7
        assert 0.1 < m.lead_angle < 0.5 and -0.5 < m.trail_angle < -0.1

    status = s.sim_status()[0]
    assert status.level == DiagnosticStatus.OK, status
    values = {kv.key: kv.value for kv in status.values}
    assert {'simulated_time_s', 'steps', 'samples_published', 'mean_sample_rate_hz', 'model', 'params'} <= values.keys()
    assert any({kv.key: kv.value for kv in st.values}.get('model') == 'hunt_crossley' for st in s.sim_status())

    # walker/events is transient_local: a subscriber created now still gets "started"
    s.col.subscribe('events', TrialEvent, s.topic(C.EVENTS.name), _qos(sensor=False))
    s.until(lambda: 'started' in s.events(), 10.0, 'the "started" event for a late subscriber')
    started = s.event('started')
    assert started.header.frame_id == 'ramp' and 'model hunt_crossley, parameters table5_1' in started.detail
    assert started.step_index == 0


# --------------------------------------------------------------------------- b. real-time rate


@pytest.mark.timeout(90)
def test_real_time_rate_and_stamps(sim):
    s = sim(['encoders'], ['duration:=60.0', 'publish_ground_truth:=false'])
    clock_offset = time.time() - time.monotonic()  # arrival times are time.monotonic()
    s.until(lambda: s.count('encoders') > 0, 30.0, 'the first encoder sample')
    first = s.col.arrivals('encoders')[0]
    s.until(lambda: time.monotonic() > first + 4.55, 10.0, 'the end of the window')
    arrivals = s.col.arrivals('encoders')
    stamps = [_t(m.header.stamp) for m in s.msgs('encoders')]

    # Rate in wall time over >= 2 s that start >= 1 s after the first sample. Counting arrivals
    # in a fixed window is off by whatever backlog this (possibly starved) subscriber drains inside
    # it; so each end of the window is put, within 0.75 s, on the sample that came in with the
    # least delay after its stamp (= its due time in real-time mode), i.e. when it was published.
    def prompt(lo, hi):
        idx = [i for i, t in enumerate(arrivals) if first + lo <= t < first + hi]
        assert idx, 'no samples between %.2f and %.2f s after the first one' % (lo, hi)
        best = min(idx, key=lambda i: arrivals[i] + clock_offset - stamps[i])
        delay = arrivals[best] + clock_offset - stamps[best]
        assert delay < 0.1, (
            'between %.2f and %.2f s after the first sample every sample came in '
            '>= %.3f s after its stamp: the node (or this process) is starved of CPU' % (lo, hi, delay)
        )
        return best

    i, j = prompt(1.0, 1.75), prompt(3.75, 4.5)
    window = arrivals[j] - arrivals[i]
    assert window >= 2.0
    rate = (j - i) / window
    plain = sum(1 for t in arrivals if first + 1.0 <= t < first + 4.0) / 3.0
    assert rate == pytest.approx(1000.0, rel=0.02), (
        'encoder rate %.1f Hz over %.2f s of wall time (plain count over 3 s: %.1f Hz)' % (rate, window, plain)
    )

    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert all(abs(g - 1e-3) < 2e-6 for g in gaps), 'stamps not 1 ms apart: min %.7f max %.7f s' % (
        min(gaps),
        max(gaps),
    )
    # real-time mode stamps the samples in wall-clock (ROS) time, and keeps up with it: the promptest sample at
    # the window's end came in within 0.1 s of its stamp (prompt), and not before it. (The last sample this
    # subscriber has taken says more about its own backlog: a fresh-clone CI run had it 0.59 s behind.)
    lag = arrivals[j] + clock_offset - stamps[j]
    assert -0.05 < lag < 0.1, 'the promptest sample at 3.75-4.5 s came %.3f s after its stamp' % lag


# --------------------------------------------------------------------------- c. physics over DDS


@pytest.mark.timeout(90)
def test_gait_seen_in_encoders_and_accelerometer(sim):
    # twice real time: 4 s of samples in 2 s (the sample rate, which shapes the spikes, stays 1 kHz)
    s = sim(['encoders', 'accel', 'steps'], ['duration:=60.0', 'publish_ground_truth:=false', 'rate_factor:=2.0'])

    def steps_in_data():
        enc = s.msgs('encoders')
        return [m for m in s.msgs('steps') if enc and _header_t(enc[0]) <= _t(m.heel_strike_time) <= _header_t(enc[-1])]

    # (the steps topic may be matched later than the sensor topics; it is transient_local)
    try:
        s.until(
            lambda: s.count('encoders') >= 4000 and s.count('accel') >= 4000 and len(steps_in_data()) >= 6,
            30.0,
            '4 s of samples and the steps in them',
        )
    except AssertionError as exc:
        enc = s.msgs('encoders')
        raise AssertionError(
            '%s\nencoder stamps %.3f .. %.3f, heel strikes %s'
            % (
                exc,
                _header_t(enc[0]) if enc else math.nan,
                _header_t(enc[-1]) if enc else math.nan,
                ['%.3f' % _t(m.heel_strike_time) for m in s.msgs('steps')],
            )
        ) from None
    steps = steps_in_data()
    enc = _by_stamp(s.msgs('encoders'))
    times = [_t(m.header.stamp) for m in enc]
    crossings = _sign_changes(times, [m.position[0] - m.position[1] for m in enc])
    intervals = [(a, b) for a, b in zip(crossings, crossings[1:]) if a is not None and b is not None]
    assert len(steps) >= 6 and len(intervals) >= 5, (len(steps), crossings)
    mean_step = statistics.mean(m.step_period for m in steps)
    mean_half_cycle = statistics.mean(b - a for a, b in intervals)
    assert mean_half_cycle == pytest.approx(mean_step, rel=0.10), (mean_half_cycle, mean_step)
    # alpha changes sign once per step: exactly one heel strike between consecutive sign changes
    strikes = [_t(m.heel_strike_time) for m in steps]
    inner = [(a, b) for a, b in intervals if strikes[0] < a and b < strikes[-1]]
    assert len(inner) >= 3
    for a, b in inner:
        assert sum(1 for t in strikes if a < t < b) == 1, (a, b, strikes)
    _check_heel_strike_spikes(s.msgs('accel'), steps)


# --------------------------------------------------------------------------- d. as fast as possible


@pytest.mark.timeout(90)
def test_as_fast_as_possible_with_clock(sim):
    from walker_msgs.srv import ResetSimulation

    duration, rate = 3.0, 200.0
    # best effort: the burst of the sensor topics is not slowed down by acknowledgements. 200 Hz: the test is
    # about the clock, not the rate; at 1 kHz publishing alone took most of the 2.4 s allowed below on a loaded
    # machine (a fresh-clone CI run: 2.94 s of wall time for the 3 s trial)
    s = sim(
        ['encoders', 'events'],
        [
            'real_time:=false',
            'duration:=%r' % duration,
            'publish_ground_truth:=false',
            'sample_rate:=%r' % rate,
            'exit_on_end:=false',
        ],  # stays for the reset
        clock=True,
        private_globals=True,
        use_sim_time=True,
        best_effort=True,
    )
    client = s.col.node.create_client(ResetSimulation, s.topic(C.RESET.name))
    # The first trial (~0.3 s of wall time) may well be over before discovery has matched the
    # sensor topics; the events are transient_local. Then a reset runs the trial again, now in
    # full view.
    s.until(
        lambda: 'finished' in s.events() and client.service_is_ready(),
        30.0,
        'the first trial to finish and the reset service',
    )
    assert _t(s.event('started').header.stamp) == 0.0  # sim time starts at 0
    assert _t(s.event('finished').header.stamp) == pytest.approx(duration, abs=1e-9)
    s.spin(0.3)
    n_enc, n_clock, n_events = s.count('encoders'), s.count('clock'), s.count('events')
    t0 = time.monotonic()
    assert s.col.wait_future(client.call_async(ResetSimulation.Request()), 10.0, s.proc, 'the reset').success
    s.until(lambda: 'finished' in s.events()[n_events:], 20.0, 'the second trial to finish')

    def second_trial(key, n, stamp_of):
        return _after_last_restart(s.col.records[key][n:], stamp_of)

    wall = s.col.arrivals('events')[-1] - t0  # reset request .. "finished" event of the second trial
    # the end of the burst may still be on its way
    s.until(
        lambda: (
            second_trial('encoders', n_enc, _header_t)[0][-1:] == [duration]
            or time.monotonic() > s.col.arrivals('encoders')[-1] + 0.5
        ),
        10.0,
        'the end of the second trial',
    )
    stamps, arrivals = second_trial('encoders', n_enc, _header_t)
    # best effort may lose a few samples, even the first or the last ones
    assert stamps[0] < 0.1, 'sim-time stamps do not start near 0: %.4f s' % stamps[0]
    assert duration - 0.1 < stamps[-1] <= duration + 1e-9, 'last stamp %.4f s' % stamps[-1]
    assert len(stamps) > 0.1 * duration * rate, 'only %d samples of the second trial' % len(stamps)
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert wall < 0.8 * duration, '%.1f s of simulated data took %.2f s of wall time' % (duration, wall)
    clocks, _ = second_trial('clock', n_clock, lambda m: _t(m.clock))
    assert clocks and clocks[0] < 0.1 and duration - 0.1 < max(clocks) <= duration + 1e-9
    assert all(b >= a for a, b in zip(clocks, clocks[1:])), '/clock went backwards'
    assert set(stamps) & set(clocks), '/clock does not carry the sample stamps'
    # a node with use_sim_time follows /clock (its time source subscribes best effort, depth 1)
    now = s.col.node.get_clock().now().nanoseconds * 1e-9
    assert duration / 2 < now <= duration + 1e-9, 'use_sim_time clock at %.3f s' % now


# --------------------------------------------------------------------------- e. bad input at start


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    'param,words',
    [
        ('params:=nope', ('params', 'nope')),
        ('walker.leg_mass:=-1.0', ('leg_mass',)),
        ('walker.com_distance:=0.5', ('com_distance',)),
        ('walker.foot_radius:=0.0', ('foot_radius',)),
        ('initial_state:=[1.0,2.0]', ('initial_state',)),
        ('sample_rate:=-5.0', ('sample_rate',)),
    ],
    ids=['params', 'leg_mass', 'com_distance', 'foot_radius', 'initial_state', 'sample_rate'],
)
def test_bad_parameter_refused_at_start(ros_node, unique_name, param, words):
    proc = _start_sim(ros_node, unique_name, param)
    rc = proc.wait(timeout=30.0)
    err = proc.stderr_text()
    assert rc != 0, proc.describe()
    for word in words:
        assert word in err, 'stderr does not name %r\n%s' % (word, proc.describe())
    assert 'refusing to start' in err and 'Traceback' not in err, proc.describe()


def test_sigusr1_prints_the_stacks_and_the_node_goes_on(ros_node, unique_name):
    """``kill -USR1`` (how the tests look into a node that does not exit) dumps every thread's stack."""
    proc = _start_sim(ros_node, unique_name, 'duration:=60.0')
    proc.wait_for_output('started:', timeout=60.0, stream='stderr')
    proc.dump_stacks(settle=1.0)
    err = proc.stderr_text()
    assert 'Current thread' in err or 'Thread 0x' in err, proc.describe()
    assert 'sim_node.py' in err and proc.running(), proc.describe()
    assert proc.stop(timeout=20.0) == 0 and not proc.killed, proc.describe()


# --------------------------------------------------------------------------- f. bad input at run time


@pytest.mark.timeout(90)
def test_bad_input_refused_at_run_time(sim):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from walker_msgs.srv import ResetSimulation

    s = sim(['encoders', 'accel', 'events'], ['duration:=60.0', 'publish_ground_truth:=false'])
    client = AsyncParameterClient(s.col.node, '/%s/walker_sim' % s.ns)
    reset = s.col.node.create_client(ResetSimulation, s.topic(C.RESET.name))
    s.until(
        lambda: client.services_are_ready() and reset.service_is_ready() and s.count('accel') > 0,
        30.0,
        'the parameter and reset services and the first samples',
    )

    def set_parameter(name, value):
        future = client.set_parameters([Parameter(name, Parameter.Type.DOUBLE, value)])
        [result] = s.col.wait_future(future, 10.0, s.proc, 'set_parameters %s' % name).results
        return result

    result = set_parameter('walker.leg_mass', -1.0)
    assert result.successful is False and 'leg_mass' in result.reason, result
    got = s.col.wait_future(client.get_parameters(['walker.leg_mass']), 10.0, s.proc, 'get_parameters')
    # still unset: NaN, the empty value of a double (walker_ros.params.fill_unset, so that a dump round-trips)
    assert [(v.type, math.isnan(v.double_value)) for v in got.values] == [(3, True)], (
        'the refused value was stored: %s' % got.values
    )
    before = s.count('encoders')
    s.until(lambda: s.count('encoders') > before + 300, 10.0, 'samples after the refused parameter')

    result = set_parameter('accel_noise_std', 0.2)
    assert result.successful is True, result
    n = s.count('accel')
    s.until(lambda: s.count('accel') > n + 300, 10.0, 'samples after the change')
    assert all(m.linear_acceleration_covariance[0] == pytest.approx(0.2**2) for m in s.msgs('accel')[-100:])

    # reset requests that do not fit are refused, and the trial goes on
    for state, model, word in (
        ([0.1] * 4, '', 'initial_state'),  # hunt_crossley: 10 states
        ([0.1] * 10, 'impact', 'initial_state'),  # impact: 4 states
        ([], 'bogus', 'model'),
    ):
        r = s.col.wait_future(
            reset.call_async(ResetSimulation.Request(initial_state=state, model=model)),
            10.0,
            s.proc,
            'the reset response',
        )
        assert r.success is False and word in r.message, (state, model, r)
    n = s.count('encoders')
    s.until(lambda: s.count('encoders') > n + 200, 10.0, 'samples after the refused resets')
    assert 'reset' not in s.events() and s.events().count('started') == 1


# --------------------------------------------------------------------------- g. fall and reset


@pytest.mark.timeout(90)
def test_fall_idle_and_reset(sim):
    from diagnostic_msgs.msg import DiagnosticStatus

    from walker_msgs.srv import ResetSimulation

    state = '[' + ','.join(repr(v) for v in FALLING_STATE) + ']'
    s = sim(
        ['encoders', 'steps', 'events'],
        ['initial_state:=' + state, 'publish_ground_truth:=false'],
        diagnostics=True,
        private_globals=True,
    )
    s.until(lambda: 'fell' in s.events(), 30.0, 'the "fell" event')
    fell = s.event('fell')
    assert (
        parse_event_detail(fell.detail)['reason'].startswith('fell') and fell.step_index == 0 and s.count('steps') == 0
    )
    n_diag = s.count('diag')
    s.until(
        lambda: any(st.level == DiagnosticStatus.ERROR for st in s.sim_status()[n_diag:]),
        5.0,
        'diagnostics level ERROR',
    )
    message = s.sim_status()[-1].message
    assert message.startswith('fell'), 'diagnostics after the fall: %r' % message
    # idle: no sensor data stamped after the fall (some stamped before may still be in flight)
    s.spin(1.0)
    t_fell = _t(fell.header.stamp)
    assert all(_header_t(m) <= t_fell + 1e-9 for m in s.msgs('encoders')), 'sensor data after the fall'
    assert s.proc.running()

    client = s.col.node.create_client(ResetSimulation, s.topic(C.RESET.name))
    s.until(client.service_is_ready, 10.0, 'the reset service')
    bad = s.col.wait_future(
        client.call_async(ResetSimulation.Request(initial_state=[1.0, 2.0, 3.0])), 10.0, s.proc, 'the reset response'
    )
    assert bad.success is False and 'initial_state' in bad.message, bad
    s.spin(0.5)
    assert 'reset' not in s.events(), 'a refused reset restarted the trial'
    assert all(_header_t(m) <= t_fell + 1e-9 for m in s.msgs('encoders')), 'sensor data after a refused reset'
    n = s.count('encoders')

    # the node was started with a falling initial_state parameter: reset to (5.1) explicitly (an empty request
    # would restart from the parameter again)
    from walker_sim.params import load_params

    ic = list(load_params('table5_1').initial_state_hunt_crossley)
    ok = s.col.wait_future(
        client.call_async(ResetSimulation.Request(initial_state=ic)), 10.0, s.proc, 'the reset response'
    )
    assert ok.success is True, ok
    s.until(lambda: 'reset' in s.events(), 5.0, 'the "reset" event')
    s.until(lambda: s.count('steps') >= 2 and s.count('encoders') > n + 1000, 10.0, 'samples and steps after the reset')
    assert all(_header_t(m) > t_fell for m in s.msgs('encoders')[n:])
    # the step counter restarts with the trial (GaitStep.msg says the first step is 0; the simulator
    # numbers it 1, as `walker simulate` does)
    first, second = s.msgs('steps')[:2]
    assert first.step_index in (0, 1) and second.step_index == first.step_index + 1
    n_diag = s.count('diag')
    s.until(lambda: s.sim_status()[n_diag:], 5.0, 'diagnostics after the reset')
    assert s.sim_status()[-1].level == DiagnosticStatus.OK


# --------------------------------------------------------------------------- h. impact model


@pytest.mark.timeout(90)
def test_impact_model_over_dds(sim):
    s = sim(['encoders', 'accel', 'incl', 'state', 'steps', 'events'], ['model:=impact', 'duration:=60.0'])
    s.until(lambda: s.count('encoders') >= 1500 and s.count('steps') >= 5, 30.0, '1.5 s of samples and 5 steps')
    assert 'model impact' in s.event('started').detail
    for m in s.msgs('encoders'):
        assert list(m.name) == ['leg1', 'leg2']
        _assert_quantised(m.position)
    states = s.msgs('state')
    assert states and all(m.model == 'impact' and m.header.frame_id == 'ramp' for m in states)
    assert all(m.stance_leg in (1, 2) and not m.double_support for m in states)
    assert all(abs(m.angle) < 1.0 for m in s.msgs('incl'))
    steps = s.msgs('steps')
    for m in steps:
        assert 0.3 < m.step_period < 0.6 and m.stance_leg in (1, 2)
        assert m.lead_angle == pytest.approx(-m.trail_angle, abs=1e-6)  # level feet at heel strike
    for prev, m in zip(steps, steps[1:]):
        assert m.step_index == prev.step_index + 1 and m.stance_leg != prev.stance_leg
    _check_heel_strike_spikes(s.msgs('accel'), steps)
