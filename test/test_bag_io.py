"""Bag writing, reading, interoperability, crash safety and bad input (no DDS).

* BagWriter bags (mcap, sqlite3) read back byte for byte by this package, by plain rosbags, and (mcap)
  by the `mcap` + `mcap-ros2-support` readers with zero decode errors; the type hashes are rosidl's.
* A writer that is never closed (what SIGKILL leaves) keeps everything up to its last flush; the
  reader reads it as it is, repair makes it a complete bag for every tool.
* Truncated files at many offsets, corrupted records, non-bags, unknown types, out-of-order
  timestamps, disk full (RLIMIT_FSIZE and a simulated ENOSPC), unwritable paths: clear errors that
  name the file and the problem; a corrupted tail is skipped with a warning.
"""

import errno
import json
import shutil
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bag_helpers as S  # noqa: E402

from walker_daq.bags import mcap_scan  # noqa: E402
from walker_daq.bags.metadata import CUSTOM_DATA_KEY, TrialMetadata, parse_started_detail  # noqa: E402
from walker_daq.bags.reader import BagError, open_bag  # noqa: E402
from walker_daq.bags.repair import repair_bag  # noqa: E402
from walker_daq.bags.writer import BagWriteError, BagWriter  # noqa: E402
from walker_ros import contract as C  # noqa: E402
from walker_ros.contract import event_detail  # noqa: E402

VENV_SHARE = Path(sys.prefix) / 'share'


def expected(messages):
    return [(t, s, b) for t, _, s, b in messages]


def mcap_decode_all(path):
    """Every message of an mcap file through mcap + mcap_ros2 (raises on any decode error)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        decoded = [(ch.topic, msg.log_time, obj) for _, ch, msg, obj in reader.iter_decoded_messages()]
    return summary, decoded


def rosbags_read(path):
    from rosbags.rosbag2 import Reader

    with Reader(path) as r:
        return [(c.topic, t, bytes(d)) for c, t, d in r.messages()], dict(r.storage.metadata.custom or {})


@pytest.fixture(scope='module')
def stream():
    return S.sensor_stream(300)


# --- round trips and interoperability ------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_round_trip_is_byte_identical_in_every_reader(tmp_path, stream, storage):
    meta = TrialMetadata(trial_label='L#4', source='simulation', operator_notes='round trip')
    meta.set_params('trial_L4')
    S.write_bag(tmp_path / 'bag', stream, storage=storage, metadata=meta)
    assert S.read_all(tmp_path / 'bag') == expected(stream)
    plain, custom = rosbags_read(tmp_path / 'bag')
    assert plain == expected(stream)
    assert TrialMetadata.from_json(custom[CUSTOM_DATA_KEY]).trial_label == 'L#4'
    with open_bag(tmp_path / 'bag') as bag:
        assert not bag.damaged and bag.warnings == []
        assert bag.storage == storage
        assert {t: i.count for t, i in bag.topics.items()} == {t: 300 for t in S.SENSOR_TOPICS}
        assert bag.duration_ns == 299 * 10**6
        got = bag.trial_metadata()
        assert got.trial_label == 'L#4' and got.params_name == 'trial_L4'
        assert got.walker_params['com_distance'] == pytest.approx(0.193)
    if storage == 'mcap':
        summary, decoded = mcap_decode_all(tmp_path / 'bag' / 'bag.mcap')
        assert summary.statistics.message_count == len(stream) == len(decoded)
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        enc = [obj for topic, _, obj in decoded if topic == C.ENCODERS.bag_name]
        assert list(enc[5].position) == pytest.approx([0.049979169, -0.049979169])
        assert enc[5].header.stamp.nanosec == 5_000_000


def test_type_hashes_are_those_of_rosidl(tmp_path, stream):
    """metadata.yaml carries the RIHS01 hashes the rosidl generators computed (what `ros2 bag` checks)."""
    from ruamel.yaml import YAML

    S.write_bag(tmp_path / 'bag', stream)
    info = YAML(typ='safe').load((tmp_path / 'bag' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    hashes = {
        t['topic_metadata']['type']: t['topic_metadata']['type_description_hash']
        for t in info['topics_with_message_count']
    }
    for msgtype, digest in hashes.items():
        pkg, _, name = msgtype.split('/')
        ref = json.loads((VENV_SHARE / pkg / 'msg' / ('%s.json' % name)).read_text())['type_hashes'][0]
        assert ref['type_name'] == msgtype
        assert digest == ref['hash_string'], msgtype
    assert info['storage_identifier'] == 'mcap' and info['version'] == 9


def test_trial_metadata_topic_wins_over_custom_data(tmp_path):
    ts = S.store()
    first = TrialMetadata(trial_label='first')
    last = TrialMetadata(trial_label='updated', operator_notes='after the started event')
    msgs = [
        (
            C.TRIAL_METADATA.bag_name,
            'std_msgs/msg/String',
            10 + i,
            bytes(ts.serialize_cdr(ts.types['std_msgs/msg/String'](data=m.to_json()), 'std_msgs/msg/String')),
        )
        for i, m in enumerate([first, last])
    ]
    S.write_bag(tmp_path / 'bag', msgs, metadata=first)
    with open_bag(tmp_path / 'bag') as bag:
        assert bag.trial_metadata().trial_label == 'updated'
        assert TrialMetadata.from_json(bag.custom_data[CUSTOM_DATA_KEY]).trial_label == 'first'


def test_started_event_detail_of_the_simulator_is_parsed():
    state = [0, 0.4114, -0.1399, 0.0512, 0.1708, 0.0048, 2.8056, -0.4126, 3e-06, 4.93e-07]
    detail = event_detail(
        'model hunt_crossley, parameters trial_L4', model='hunt_crossley', params='trial_L4', initial_state=state
    )
    got = parse_started_detail(detail)
    assert got == {'model': 'hunt_crossley', 'params': 'trial_L4', 'initial_state': [float(v) for v in state]}
    # free text is never parsed back: no fields, no metadata
    assert parse_started_detail('model hunt_crossley, parameters trial_L4, initial state [0, 1]') == {}
    assert parse_started_detail(event_detail('trial restarted')) == {}


def test_bags_of_other_writers_are_read(tmp_path, stream):
    """Foxglove's mcap_ros2 writer (ROS-1 style type names, no metadata.yaml) and a stock rosbags sqlite3 bag."""
    from mcap_ros2.writer import Writer as McapRos2Writer
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = S.store()
    part = stream[:80]
    with open(tmp_path / 'foxglove.mcap', 'wb') as f:
        w = McapRos2Writer(f)
        schemas = {}
        for topic, typ, stamp, data in part:
            if typ not in schemas:
                schemas[typ] = w.register_msgdef(typ.replace('/msg/', '/'), ts.generate_msgdef(typ, ros_version=2)[0])
            w.write_message(
                topic, schemas[typ], S.to_plain(ts.deserialize_cdr(data, typ)), log_time=stamp, publish_time=stamp
            )
        w.finish()
    with open_bag(tmp_path / 'foxglove.mcap') as bag:
        assert bag.topics[C.ENCODERS.bag_name].msgtype == 'sensor_msgs/msg/JointState'
        assert [(m.topic, m.timestamp, m.data) for m in bag.messages()] == expected(part)
    with Writer(tmp_path / 'stock', version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {}
        for topic, typ, stamp, data in part:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], stamp, data)
    assert S.read_all(tmp_path / 'stock') == expected(part)


# --- crash safety ---------------------------------------------------------------------------------------
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_unclosed_bag_keeps_everything_flushed_and_repairs(tmp_path, stream, storage):
    w = S.write_bag(tmp_path / 'live', stream, storage=storage, close=False)
    w.write(C.ENCODERS.bag_name, stream[-1][2] + 10**6, stream[0][3])  # after the flush: may be lost
    crashed = tmp_path / 'crashed'
    shutil.copytree(tmp_path / 'live', crashed)  # the files as a SIGKILL would leave them
    w.abort()
    assert not (crashed / 'metadata.yaml').exists()
    with open_bag(crashed) as bag:
        assert bag.damaged and any('metadata.yaml is missing' in x for x in bag.warnings)
        got = [(m.topic, m.timestamp, m.data) for m in bag.messages()]
    assert got[: len(stream)] == expected(stream)
    report = repair_bag(crashed)
    assert report.repaired and 'rebuilt metadata.yaml' in str(report)
    assert report.message_count in (len(stream), len(stream) + 1)
    plain, _ = rosbags_read(crashed)
    assert plain[: len(stream)] == expected(stream)
    assert not repair_bag(crashed).repaired  # a second repair finds nothing to do
    if storage == 'mcap':
        summary, decoded = mcap_decode_all(crashed / 'live.mcap')
        assert len(decoded) == summary.statistics.message_count == report.message_count


def test_flush_period_bounds_what_a_crash_loses(tmp_path, stream):
    w = BagWriter(tmp_path / 'b', flush_period=0.0)  # flush after every message
    w.add_topic(C.ENCODERS.bag_name, 'sensor_msgs/msg/JointState')
    enc = [m for m in stream if m[0] == C.ENCODERS.bag_name][:50]
    for topic, _, stamp, data in enc:
        w.write(topic, stamp, data)
    shutil.copytree(tmp_path / 'b', tmp_path / 'copy')
    w.close()
    assert S.read_all(tmp_path / 'copy') == expected(enc)


@pytest.fixture(scope='module')
def closed_mcap(tmp_path_factory):
    """A closed mcap bag with many chunks (one flush every 40 messages)."""
    d = tmp_path_factory.mktemp('closed') / 'bag'
    msgs = S.sensor_stream(200)
    w = BagWriter(d, flush_period=1e9)
    for i, (topic, typ, stamp, data) in enumerate(msgs):
        if topic not in w.topics:
            w.add_topic(topic, typ)
        w.write(topic, stamp, data)
        if i % 40 == 39:
            w.flush()
    w.close()
    return d, msgs


@pytest.mark.slow
def test_truncated_mcap_reads_up_to_the_damage_at_any_offset(tmp_path, closed_mcap):
    bag, msgs = closed_mcap
    src = bag / 'bag.mcap'
    data = src.read_bytes()
    scan = mcap_scan.scan(src)
    assert scan.complete and not scan.problem and len(scan.chunks) == 20
    chunk_ends = [c.offset + c.length for c in scan.chunks]
    cuts = sorted(
        {
            30,
            60,
            scan.chunks[0].offset + 5,
            chunk_ends[3],
            chunk_ends[3] + 7,
            chunk_ends[10] - 1,
            scan.chunks[10].offset + 12,
            len(data) - 40,
            len(data) - 1,
        }
        | set(range(100, len(data), len(data) // 23))
    )
    previous = -1
    for cut in cuts:
        d = tmp_path / ('cut%d' % cut)
        d.mkdir()
        (d / 'cut.mcap').write_bytes(data[:cut])
        if cut < 17 + struct.unpack_from('<Q', data, 9)[0]:  # inside the header record: nothing to read
            with pytest.raises(BagError, match='cut.mcap: mcap header record truncated'):
                open_bag(d)
            continue
        with open_bag(d) as reader:
            assert reader.damaged and reader.warnings
            got = [(m.topic, m.timestamp, m.data) for m in reader.messages()]
        assert got == sorted(got, key=lambda m: m[1]), cut
        assert set(got) <= set(expected(msgs)), cut
        assert len(got) >= previous, cut  # more file, never fewer messages
        previous = len(got)
        report = repair_bag(d)
        assert report.message_count == len(got)
        plain, _ = rosbags_read(d)
        assert plain == got
        _, decoded = mcap_decode_all(d / 'cut.mcap')
        assert len(decoded) == len(got)
    assert previous == len(msgs)


def _without_summary(bag):
    """The data section of a closed bag, as an unclosed writer leaves it (no data-end, summary, footer)."""
    data = bytearray((bag / 'bag.mcap').read_bytes())
    scan = mcap_scan.scan(bag / 'bag.mcap')
    return data[: scan.good_end], scan


@pytest.mark.parametrize('damage', ['opcode', 'length'])
def test_corrupted_record_skips_that_chunk_with_a_warning(tmp_path, closed_mcap, damage):
    """The scanner resynchronises on the next well-formed chunk: only the damaged chunk is lost."""
    bag, msgs = closed_mcap
    data, scan = _without_summary(bag)
    victim = scan.chunks[12]
    if damage == 'opcode':
        data[victim.offset] = 0x00  # opcode 0: not a record
    else:
        struct.pack_into('<Q', data, victim.offset + 1, 2**40)  # absurd record length
    d = tmp_path / 'corrupt'
    d.mkdir()
    (d / 'bag.mcap').write_bytes(bytes(data))
    with open_bag(d) as reader:
        text = ' '.join(reader.warnings)
        assert 'bag.mcap' in text and ('invalid record at byte %d' % victim.offset) in text and 'skipped' in text
        got = [(m.topic, m.timestamp, m.data) for m in reader.messages()]
    assert got == expected(msgs)[: 12 * 40] + expected(msgs)[13 * 40 :]
    report = repair_bag(d)
    assert report.message_count == 19 * 40 and report.backup is not None and report.backup.is_file()
    assert rosbags_read(d)[0] == got


def test_damaged_summary_falls_back_to_the_data_section(tmp_path, closed_mcap):
    """metadata.yaml and data intact, summary/footer overwritten: everything is still read (with a warning)."""
    bag, msgs = closed_mcap
    data = bytearray((bag / 'bag.mcap').read_bytes())
    data[-60:] = b'\xff' * 60
    d = tmp_path / 'footer'
    d.mkdir()
    shutil.copy(bag / 'metadata.yaml', d / 'metadata.yaml')
    (d / 'bag.mcap').write_bytes(bytes(data))
    with open_bag(d) as reader:
        assert reader.damaged and any('cannot be read as a complete bag' in w for w in reader.warnings)
        assert [(m.topic, m.timestamp, m.data) for m in reader.messages()] == expected(msgs)
    assert repair_bag(d).repaired
    assert rosbags_read(d)[0] == expected(msgs)


@pytest.mark.parametrize(
    'make, problem',
    [
        (lambda p: p.mkdir(), 'not a rosbag2 bag'),
        (lambda p: p.write_text('hello'), 'not a rosbag2 bag'),
        (lambda p: (p.mkdir(), (p / 'x.mcap').write_bytes(b'')), 'empty file'),
        (lambda p: (p.mkdir(), (p / 'x.mcap').write_bytes(b'PK\x03\x04 not an mcap file at all')), 'not an mcap file'),
        (lambda p: (p.mkdir(), (p / 'x.db3').write_bytes(b'SQLite? no' * 100)), 'not a readable sqlite3 database'),
        (lambda p: (p.mkdir(), (p / 'metadata.yaml').write_text(': : :\n\t-')), 'unreadable bag'),
        (lambda p: None, 'does not exist'),
    ],
)
def test_not_a_bag_gives_a_clear_error(tmp_path, make, problem):
    path = tmp_path / 'input'
    make(path)
    with pytest.raises(BagError) as err:
        open_bag(path)
    assert problem in str(err.value)
    assert str(tmp_path) in str(err.value)


def test_mcap_of_another_profile_is_refused(tmp_path):
    from mcap.writer import Writer

    with open(tmp_path / 'json.mcap', 'wb') as f:
        w = Writer(f)
        w.start(profile='', library='test')
        w.finish()
    (tmp_path / 'd').mkdir()
    shutil.move(str(tmp_path / 'json.mcap'), str(tmp_path / 'd' / 'json.mcap'))
    with pytest.raises(BagError, match='not ros2'):
        open_bag(tmp_path / 'd')


def test_unknown_message_types(tmp_path):
    ts = S.store()
    w = BagWriter(tmp_path / 'bag', typestore=ts)
    # a type of another tool, with its definition in the bag: decodable
    w.add_topic(
        '/other/thing', 'other_msgs/msg/Thing', msgdef='float64 value\nstring label\n', rihs01='RIHS01_' + '0' * 64
    )
    from rosbags.typesys import get_types_from_msg

    ts.register(get_types_from_msg('float64 value\nstring label\n', 'other_msgs/msg/Thing'))
    thing = bytes(ts.serialize_cdr(ts.types['other_msgs/msg/Thing'](value=2.5, label='x'), 'other_msgs/msg/Thing'))
    w.write('/other/thing', 5, thing)
    # a type without a definition: not decodable
    w.add_topic('/mystery', 'mystery_msgs/msg/Blob', msgdef='', rihs01='RIHS01_' + '1' * 64)
    w.write('/mystery', 6, b'\x00\x01\x00\x00abcd')
    w.close()
    with open_bag(tmp_path / 'bag') as bag:
        assert bag.decode(next(bag.messages(['/other/thing']))).value == 2.5
        assert 'mystery_msgs/msg/Blob' in bag.unknown_types
        m = next(bag.messages(['/mystery']))
        assert m.data == b'\x00\x01\x00\x00abcd'  # still readable raw (replay works)
        with pytest.raises(BagError, match='unknown message type mystery_msgs/msg/Blob'):
            bag.decode(m)
        assert [x for x, _ in bag.decoded()] == [next(bag.messages(['/other/thing']))]
        assert bag.decode_errors == 1
        with pytest.raises(BagError, match=r'no topic nope in the bag \(topics: /mystery, /other/thing\)'):
            list(bag.messages(['nope']))
    with pytest.raises(ValueError, match='unknown message type'):
        BagWriter(tmp_path / 'b2').add_topic('/x', 'nope_msgs/msg/X')


def test_undecodable_bytes_name_topic_and_time(tmp_path):
    S.write_bag(tmp_path / 'bag', [(C.ENCODERS.bag_name, 'sensor_msgs/msg/JointState', 42, b'\x00\x01\x00\x00\x01')])
    with open_bag(tmp_path / 'bag') as bag:
        with pytest.raises(
            BagError, match='cannot decode a sensor_msgs/msg/JointState message on %s at 42' % C.ENCODERS.bag_name
        ):
            bag.decode(next(bag.messages()))


def test_out_of_order_timestamps_are_read_in_time_order(tmp_path):
    msgs = S.sensor_stream(30, topics=[C.ENCODERS.bag_name])
    shuffled = msgs[10:] + msgs[:10]
    w = S.write_bag(tmp_path / 'bag', shuffled)
    assert w.out_of_order == 10
    assert S.read_all(tmp_path / 'bag') == expected(msgs)


def test_existing_and_unwritable_paths(tmp_path):
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagWriteError, match='exists already'):
        BagWriter(tmp_path / 'exists')
    (tmp_path / 'file').write_text('x')
    with pytest.raises(BagWriteError) as err:
        BagWriter(tmp_path / 'file' / 'bag')
    assert str(tmp_path / 'file' / 'bag') in str(err.value) and 'cannot create the bag' in str(err.value)


def test_disk_full_stops_with_a_clear_error_and_keeps_the_bag(tmp_path, stream, monkeypatch):
    from walker_daq.bags import writer as writer_mod

    w = BagWriter(tmp_path / 'bag', flush_period=1e9)
    for topic, typ, stamp, data in stream[:400]:
        if topic not in w.topics:
            w.add_topic(topic, typ)
        w.write(topic, stamp, data)
    w.flush()

    def full(self):
        raise OSError(errno.ENOSPC, 'No space left on device')

    monkeypatch.setattr(writer_mod._FlushingMcap, 'flush', full)
    with pytest.raises(BagWriteError) as err:
        for topic, _typ, stamp, data in stream[400:]:
            w.write(topic, stamp, data)
        w.flush()
    text = str(err.value)
    assert str(tmp_path / 'bag') in text and 'no space left on device' in text and 'recording stopped' in text
    assert err.value.errno == errno.ENOSPC
    with pytest.raises(BagWriteError):
        w.write(*stream[0][::2][:1], 1, b'')  # stays failed
    monkeypatch.undo()
    plain, _ = rosbags_read(tmp_path / 'bag')  # closed by the failure path: a complete bag
    assert plain == expected(stream)[:400]
    assert not (tmp_path / 'bag' / '.space_reserve').exists()


@pytest.mark.slow
def test_file_size_limit_in_a_real_process(tmp_path):
    """RLIMIT_FSIZE: the kernel refuses writes past 1.5 MiB (EFBIG), as a full disk refuses them (ENOSPC)."""
    script = textwrap.dedent(
        '''
        import resource, signal, sys
        sys.path.insert(0, %r)
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (1_500_000, 1_500_000))
        import bag_helpers as S
        from walker_daq.bags.writer import BagWriter, BagWriteError
        w = BagWriter(sys.argv[1], flush_period=0.0)
        n = 0
        try:
            for topic, typ, stamp, data in S.sensor_stream(20000):
                if topic not in w.topics:
                    w.add_topic(topic, typ)
                w.write(topic, stamp, data)
                n += 1
        except BagWriteError as exc:
            print('WRITTEN', n)
            print('ERROR', exc)
            sys.exit(3)
    '''
        % str(Path(__file__).resolve().parent)
    )
    out = subprocess.run(
        [sys.executable, '-c', script, str(tmp_path / 'bag')], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 3, out.stdout + out.stderr
    written = int(out.stdout.split('WRITTEN')[1].split()[0])
    assert 'File too large' in out.stdout and str(tmp_path / 'bag') in out.stdout
    with open_bag(tmp_path / 'bag') as bag:
        n = bag.message_count
    assert written - 50 <= n <= written  # flush_period 0: at most the message being written is lost
    assert n > 1000


def test_sqlite_hot_journal_is_rolled_back_by_repair(tmp_path, stream):
    """A transaction cut short by a crash (journal left behind) is rolled back; committed data stays."""
    import sqlite3

    w = S.write_bag(tmp_path / 'bag', stream[:100], storage='sqlite3', close=False)
    w._writer.storage.conn.execute('PRAGMA cache_size=1')  # force pages out during the transaction
    for topic, _typ, stamp, data in stream[100:]:
        w._writer.storage.write(w._conns[topic], stamp, data * 20)
    copy = tmp_path / 'copy'
    shutil.copytree(tmp_path / 'bag', copy)  # with the hot journal
    w.abort()
    assert (copy / 'bag.db3-journal').exists()
    report = repair_bag(copy)
    assert 'rolled back' in str(report)
    assert S.read_all(copy) == expected(stream[:100])
    assert sqlite3.connect(str(copy / 'bag.db3')).execute('PRAGMA integrity_check').fetchone()[0] == 'ok'


def test_metadata_json_round_trip_keeps_unknown_fields():
    meta = TrialMetadata.from_dict({'trial_label': 'L#2', 'calibration': {'enc1_offset': 0.01}, 'future_field': 3})
    again = TrialMetadata.from_json(meta.to_json())
    assert again.trial_label == 'L#2' and again.calibration == {'enc1_offset': 0.01}
    assert again.extra == {'future_field': 3}


@pytest.mark.slow
def test_writer_memory_is_bounded(tmp_path):
    """Write-through: 24 MB of messages, but the writer never holds more than about a chunk (1 MiB)."""
    import tracemalloc

    ts = S.store()
    big = ts.types['std_msgs/msg/String'](data='x' * 1200)
    data = bytes(ts.serialize_cdr(big, 'std_msgs/msg/String'))
    w = BagWriter(tmp_path / 'big', flush_period=1e9)
    w.add_topic('/blob', 'std_msgs/msg/String')
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    for i in range(20000):
        w.write('/blob', i, data)
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    w.close()
    assert peak < 4 * 2**20, 'writer held %.1f MiB' % (peak / 2**20)
    with open_bag(tmp_path / 'big') as bag:
        assert bag.message_count == 20000


@pytest.mark.slow
def test_malformed_sqlite_is_read_with_a_warning_and_salvaged_by_repair(tmp_path):
    """A destroyed page of the messages: reading stops at it (warning naming the file), repair copies every
    readable row."""
    stream = S.sensor_stream(2000)
    S.write_bag(tmp_path / 'b', stream, storage='sqlite3')
    f = tmp_path / 'b' / 'b.db3'
    data = bytearray(f.read_bytes())
    off = len(data) * 3 // 4 // 4096 * 4096
    data[off : off + 4096] = b'\xde\xad' * 2048
    f.write_bytes(bytes(data))
    with open_bag(tmp_path / 'b') as bag:
        got = [(m.topic, m.timestamp, m.data) for m in bag.messages()]
        assert any('b.db3: damaged database' in w and 'malformed' in w for w in bag.warnings)
    assert set(got) <= set(expected(stream))
    report = repair_bag(tmp_path / 'b')
    assert 'found malformed database' in str(report) and (tmp_path / 'b' / 'b.db3.corrupt').exists()
    assert report.messages_lost == len(stream) - report.message_count > 0  # each lost row counted
    salvaged = S.read_all(tmp_path / 'b')
    assert set(salvaged) <= set(expected(stream)) and len(salvaged) >= 0.9 * len(stream)
    assert salvaged == sorted(salvaged, key=lambda m: m[1])
    assert rosbags_read(tmp_path / 'b')[0] == salvaged
