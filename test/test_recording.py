"""RecordingSession (walker_daq/bags/recording.py): the recorder's logic without ROS or DDS.

The bag is written with the real BagWriter and read back with the reader; the clock is a fake one, so the
stamps are exact.
"""

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip('rosbags')
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bag_helpers as S  # noqa: E402

from walker_daq.bags.metadata import CUSTOM_DATA_KEY, TOPIC_STATS_KEY, TrialMetadata  # noqa: E402
from walker_daq.bags.reader import open_bag  # noqa: E402
from walker_daq.bags.recording import (  # noqa: E402
    CLOCK_SKEW_LIMIT_NS,
    PENDING_LIMIT_S,
    RecordingSession,
    default_output,
    header_stamp_ns,
    initial_metadata,
)
from walker_daq.bags.writer import BagWriteError, BagWriter  # noqa: E402
from walker_ros import contract as C  # noqa: E402

T0 = 1_700_000_000 * 10**9  # stamps of the synthetic sensor stream (ns)


class FakeClock:
    def __init__(self, ns):
        self.ns = ns
        self.mono = 0.0

    def __call__(self):
        return self.ns


class Log:
    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(('info', text))

    def warning(self, text):
        self.lines.append(('warning', text))

    def error(self, text):
        self.lines.append(('error', text))


def diag_bytes(ts):
    """A DiagnosticArray (receive-stamped: not a header-stamped topic of the contract)."""
    T = ts.types
    msg = T['diagnostic_msgs/msg/DiagnosticArray'](
        header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=1, nanosec=0), frame_id=''),
        status=[],
    )
    return bytes(ts.serialize_cdr(msg, C.DIAGNOSTICS.msgtype))


def event_bytes(ts, stamp, event, detail):
    T = ts.types
    msg = T['walker_msgs/msg/TrialEvent'](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id='ramp'
        ),
        event=event,
        detail=detail,
        step_index=0,
    )
    return bytes(ts.serialize_cdr(msg, C.EVENTS.msgtype))


def session(tmp_path, clock, **kwargs):
    meta, user_set = initial_metadata(recorder={'node': '/walker_record', 'instance': 'me'}, **kwargs.pop('meta', {}))
    writer = BagWriter(tmp_path / 'bag', flush_period=1e9)
    log = Log()
    published = []
    failed = []
    s = RecordingSession(
        writer,
        meta,
        clock_ns=clock,
        user_set=user_set,
        log=log,
        on_metadata=published.append,
        on_fail=failed.append,
        monotonic=lambda: clock.mono,
        **kwargs,
    )
    for topic in (C.ENCODERS, C.DIAGNOSTICS, C.EVENTS):
        s.add_topic(topic.bag_name, topic.bag_name, topic.msgtype, topic.qos, header_stamped=topic in C.HEADER_STAMPED)
    return s, log, published, failed


def test_header_stamp_is_read_from_the_cdr_bytes():
    ts = S.store()
    ((_, _, stamp, data),) = S.sensor_stream(1, t0_ns=T0 + 123_456_789, topics=[C.ENCODERS.bag_name], ts=ts)
    assert header_stamp_ns(data) == T0 + 123_456_789
    assert header_stamp_ns(b'\x00\x01') is None


def test_header_stamps_and_the_time_base_of_receive_stamped_topics(tmp_path):
    """Sensor messages get their header.stamp; /diagnostics the recorder clock. A diagnostics message that
    comes before any header stamp waits for the time base; the data and the clock agree (within the skew
    limit), so the offset is 0."""
    ts = S.store()
    clock = FakeClock(T0 + 5 * 10**8)
    s, log, _, _ = session(tmp_path, clock)
    s.on_message(C.DIAGNOSTICS.bag_name, diag_bytes(ts))  # before the time base: pending
    stream = S.sensor_stream(3, t0_ns=T0, topics=[C.ENCODERS.bag_name], ts=ts)
    for topic, _, _, data in stream:
        s.on_message(topic, data)
    clock.ns += 10**9
    s.on_message(C.DIAGNOSTICS.bag_name, diag_bytes(ts))
    assert s.close() == tmp_path / 'bag'
    with open_bag(tmp_path / 'bag') as bag:
        enc = [m.timestamp for m in bag.messages([C.ENCODERS.name])]
        diag = [m.timestamp for m in bag.messages([C.DIAGNOSTICS.name])]
        stats = json.loads(bag.custom_data[TOPIC_STATS_KEY])
    assert enc == [stamp for _, _, stamp, _ in stream]
    assert diag == [T0 + 5 * 10**8, T0 + 15 * 10**8]
    assert stats[C.ENCODERS.bag_name] == {'first_ns': T0, 'last_ns': T0 + 2 * 10**6, 'count': 3, 'lost': 0}
    assert not [line for line in log.lines if line[0] == 'warning']


def test_other_time_base_shifts_receive_stamped_topics(tmp_path):
    """Header stamps from 0 (a simulation with real_time:=false) against a wall clock: the receive-stamped
    topics are moved into the data's time base by the offset at the first header stamp."""
    ts = S.store()
    wall = T0
    clock = FakeClock(wall)
    s, log, _, _ = session(tmp_path, clock)
    ((topic, _, stamp, data),) = S.sensor_stream(1, t0_ns=2 * 10**9, topics=[C.ENCODERS.bag_name], ts=ts)
    assert abs(stamp - wall) > CLOCK_SKEW_LIMIT_NS
    s.on_message(topic, data)
    clock.ns = wall + 250 * 10**6
    s.on_message(C.DIAGNOSTICS.bag_name, diag_bytes(ts))
    s.close()
    with open_bag(tmp_path / 'bag') as bag:
        assert [m.timestamp for m in bag.messages([C.DIAGNOSTICS.name])] == [stamp + 250 * 10**6]
    assert any(level == 'warning' and 'away from the recorder clock' in text for level, text in log.lines)


def test_without_header_stamps_the_recorder_clock_is_the_time_base(tmp_path):
    ts = S.store()
    clock = FakeClock(T0)
    s, _, _, _ = session(tmp_path, clock)
    s.on_message(C.DIAGNOSTICS.bag_name, diag_bytes(ts))
    s.tick()
    clock.mono = PENDING_LIMIT_S / 2
    s.tick()
    assert s.spans == {}  # still waiting for a header stamp
    clock.mono = PENDING_LIMIT_S * 1.5
    clock.ns = T0 + 7
    s.tick()  # none came: the recorder clock, offset 0
    assert s.spans[C.DIAGNOSTICS.bag_name] == [T0, T0, 1]


def test_receive_mode_stamps_everything_with_the_clock(tmp_path):
    ts = S.store()
    clock = FakeClock(42 * 10**9)
    s, _, _, _ = session(tmp_path, clock, header_time_base=False)
    ((topic, _, stamp, data),) = S.sensor_stream(1, t0_ns=T0, topics=[C.ENCODERS.bag_name], ts=ts)
    s.on_message(topic, data)
    assert s.spans[C.ENCODERS.bag_name][:2] == [42 * 10**9, 42 * 10**9] != [stamp, stamp]


def test_lost_messages_are_the_gaps_in_each_publishers_sequence(tmp_path):
    ts = S.store()
    s, _, _, _ = session(tmp_path, FakeClock(T0))
    stream = S.sensor_stream(6, t0_ns=T0, topics=[C.ENCODERS.bag_name], ts=ts)
    a, b = {'data': [1] * 16}, {'data': [2] * 16}
    # publisher a: 1 2 _ _ 5 (2 lost); publisher b: 1 2 (none lost); sequence numbers are per publisher
    for (topic, _, _, data), (gid, seq) in zip(stream, [(a, 1), (b, 1), (a, 2), (b, 2), (a, 5)]):
        s.on_message(topic, data, {'publication_sequence_number': seq, 'publisher_gid': gid})
    stats = s.stats[C.ENCODERS.bag_name]
    assert (stats.count, stats.seq_lost, stats.lost) == (5, 2, 2)
    stats.event_lost = 3  # the middleware reported more: that counts
    assert s.messages_lost == 3 and s.messages_recorded == 5


def test_started_event_fields_describe_the_trial(tmp_path):
    """The simulator's started event (JSON fields) sets model, parameters and initial state; what the
    operator set (here the source) is not overwritten; free text is not parsed."""
    ts = S.store()
    s, _, published, _ = session(tmp_path, FakeClock(T0), meta={'source': 'rig-test'})
    s.on_message(C.EVENTS.bag_name, event_bytes(ts, T0, 'started', 'model impact, parameters trial_L2, ...'))
    assert s.meta.simulation is None and not published
    state = [0.2, -0.2, -1.7, -0.7]
    event = s.on_message(
        C.EVENTS.bag_name,
        event_bytes(
            ts,
            T0 + 1,
            'started',
            C.event_detail('model impact, parameters trial_L2', model='impact', params='trial_L2', initial_state=state),
        ),
    )
    assert event.event == 'started'
    assert s.meta.simulation == {'model': 'impact', 'params': 'trial_L2', 'initial_state': state}
    assert s.meta.params_name == 'trial_L2' and s.meta.walker_params and s.meta.source == 'rig-test'
    assert TrialMetadata.from_json(published[-1]).params_name == 'trial_L2'
    s.close()
    with open_bag(tmp_path / 'bag') as bag:
        meta = bag.trial_metadata()
        assert meta.simulation['model'] == 'impact' and meta.recorder['topics'] == sorted(
            [C.ENCODERS.bag_name, C.DIAGNOSTICS.bag_name, C.EVENTS.bag_name]
        )
        assert TrialMetadata.from_json(bag.custom_data[CUSTOM_DATA_KEY]).params_name == 'trial_L2'


def test_sim_parameters_and_upstream_metadata_respect_the_operator(tmp_path):
    s, _, _, _ = session(tmp_path, FakeClock(T0), meta={'trial_label': 'L#9', 'params': 'trial_L4'})
    assert s.adopt_sim_parameters(
        {'params': 'trial_L2', 'model': 'hunt_crossley', 'walker.leg_length': 0.5, 'seed': None}
    )
    assert s.meta.params_name == 'trial_L4' and s.meta.trial_label == 'L#9'  # the operator's
    assert s.meta.simulation['walker_overrides'] == {'leg_length': 0.5} and 'seed' not in s.meta.simulation
    # the default initial state of the set when the simulator has none of its own
    assert s.meta.simulation['initial_state'] == s.meta.walker_params['initial_state_hunt_crossley']
    assert not s.adopt_sim_parameters({'seed': None})
    own = {'recorder': {'instance': 'me'}, 'operator_notes': 'mine'}
    assert not s.adopt_upstream(own) and s.meta.operator_notes == ''
    assert s.adopt_upstream(
        {
            'recorder': {'instance': 'other', 'node': '/walker_record'},
            'operator_notes': 'from the replayed trial',
            'trial_label': 'L#1',
        }
    )
    assert s.meta.operator_notes == 'from the replayed trial' and s.meta.trial_label == 'L#9'
    assert s.meta.extra['upstream_recorder']['instance'] == 'other'
    s.close()


def test_a_storage_error_stops_recording_and_keeps_the_bag(tmp_path, monkeypatch):
    ts = S.store()
    s, log, _, failed = session(tmp_path, FakeClock(T0))
    stream = S.sensor_stream(4, t0_ns=T0, topics=[C.ENCODERS.bag_name], ts=ts)
    s.on_message(stream[0][0], stream[0][3])

    def full(*args, **kwargs):
        raise BagWriteError(tmp_path / 'bag', 'no space left on device')

    monkeypatch.setattr(s.writer, 'write', full)
    s.on_message(stream[1][0], stream[1][3])
    s.on_message(stream[2][0], stream[2][3])  # not recording any more: not even counted
    assert s.state == 'error' and 'no space left' in s.error and failed == [s.error]
    assert s.stats[C.ENCODERS.bag_name].count == 2
    assert [lvl for lvl, _ in log.lines].count('error') == 1
    monkeypatch.undo()
    s.close()
    with open_bag(tmp_path / 'bag') as bag:
        assert [m.timestamp for m in bag.messages([C.ENCODERS.name])] == [T0]


def test_initial_metadata_and_output_name():
    meta, user_set = initial_metadata(
        trial_label='L#4', params='trial_L4', ramp_angle=0.03, metadata_json='{"operator_notes": "x", "weather": "dry"}'
    )
    assert meta.params_name == 'trial_L4' and meta.trial_label == 'L#4' and meta.ramp_angle == 0.03
    assert meta.operator_notes == 'x' and meta.extra == {'weather': 'dry'}
    assert user_set == {'trial_label', 'params_name', 'walker_params', 'ramp_angle'}
    with pytest.raises(ValueError, match='metadata_json'):
        initial_metadata(metadata_json='[1, 2]')
    with pytest.raises(ValueError, match='metadata_json'):
        initial_metadata(metadata_json='{not json')
    import datetime

    assert default_output('L#4 x/y', datetime.datetime(2025, 1, 2, 3, 4, 5)) == 'walker_L4xy_20250102-030405'
    assert default_output('').startswith('walker_trial_')


@pytest.mark.parametrize('late_ms', [0, 1, 730])
def test_a_recorder_that_joined_late_counts_the_missing_start(tmp_path, late_ms):
    """The started event is latched (a late recorder still gets it), the sensor topics are not: the samples
    between the trial's start and the first one recorded are lost, and the bag says so."""
    ts = S.store()
    s, log, _, _ = session(tmp_path, FakeClock(T0))
    s.on_message(
        C.EVENTS.bag_name,
        event_bytes(
            ts,
            T0,
            'started',
            C.event_detail('model hunt_crossley', model='hunt_crossley', params='table5_1', sample_rate_hz=1000.0),
        ),
    )
    start = T0 + late_ms * 1_000_000
    for topic, _, _stamp, data in S.sensor_stream(200, t0_ns=start, topics=[C.ENCODERS.bag_name], ts=ts):
        s.on_message(topic, data)
    s.close()
    expected = late_ms if late_ms > 1 else 0
    assert s.messages_lost == expected
    with open_bag(tmp_path / 'bag') as bag:
        lost, missing = bag.recording_losses()
        assert json.loads(bag.custom_data[TOPIC_STATS_KEY])[C.ENCODERS.bag_name]['lost'] == expected
    if expected:
        assert lost == {C.ENCODERS.bag_name: expected}
        span = missing[C.ENCODERS.bag_name]
        assert (span['from_ns'], span['to_ns'], span['count']) == (T0, start, expected)
        assert any(level == 'warning' and 'before the recorder joined' in text for level, text in log.lines)
    else:
        assert lost == {} and missing == {}


@pytest.mark.parametrize('late_ms', [0, 500])
def test_the_rig_stream_starts_at_its_first_sample_event(tmp_path, late_ms):
    """The DAQ's started event is stamped with the board's sample 0, but it publishes from its first complete
    PWM decode window on (0.23 s later), which its first_sample event marks: only samples after that one and
    before the first recorded count as a missing start."""
    ts = S.store()
    s, log, _, _ = session(tmp_path, FakeClock(T0))
    detail = C.event_detail('source emulated, board q8 0', sample_rate_hz=1000.0, first_sample_event=True)
    first = T0 + 230_000_000
    s.on_message(C.EVENTS.bag_name, event_bytes(ts, T0, 'started', detail))
    start = first + late_ms * 1_000_000
    stream = S.sensor_stream(200, t0_ns=start, topics=[C.ENCODERS.bag_name], ts=ts)
    s.on_message(C.EVENTS.bag_name, event_bytes(ts, first, 'first_sample', 'first sample published'))
    for topic, _, _stamp, data in stream:
        s.on_message(topic, data)
    s.close()
    assert s.messages_lost == late_ms
    with open_bag(tmp_path / 'bag') as bag:
        lost, missing = bag.recording_losses()
    if late_ms:
        assert (missing[C.ENCODERS.bag_name]['from_ns'], missing[C.ENCODERS.bag_name]['count']) == (first, late_ms)
    else:
        assert lost == {} and missing == {}
        assert not any('before the recorder joined' in text for _, text in log.lines)
