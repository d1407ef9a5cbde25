"""Bags: corruption is detected, reported and contained.

The bags are written with the project's writer (BagWriter: chunk, data and summary CRCs, zstd), and, for the
defects the issue found, with plain rosbags as the recorder wrote them before (uncompressed, every CRC 0).
Invariant for every damage: no exception but BagError; the counts of a verified reader (what `walker-bag info`
prints) equal the messages the readers deliver; and either every message is delivered intact, or the bag is
marked damaged and the loss is reported.
"""

import random
import shutil
import struct
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bag_helpers as S  # noqa: E402

from walker_daq import bag_cli  # noqa: E402
from walker_daq.bags import mcap_scan  # noqa: E402
from walker_daq.bags.reader import BagError, open_bag  # noqa: E402
from walker_daq.bags.repair import repair_bag  # noqa: E402

N_SAMPLES = 600  # x 4 topics at 1 kHz; a flush every 50 samples: 12 chunks


def _write(path, msgs, plain_rosbags=False, compression="zstd", custom_data=None):
    if plain_rosbags:  # a plain rosbags writer (other tools' bags): no CRCs, uncompressed
        from rosbags.rosbag2 import StoragePlugin, Writer

        from walker_daq.bags.typestore import walker_typestore

        ts = walker_typestore()
        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conns = {}
            for i, (topic, typ, stamp, data) in enumerate(msgs):
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, typ, typestore=ts)
                w.write(conns[topic], stamp, data)
                if i % 200 == 199:
                    w.storage.close_chunk()
        return path
    from walker_daq.bags.writer import BagWriter

    w = BagWriter(path, flush_period=1e9, compression=compression, custom_data=custom_data)
    for i, (topic, typ, stamp, data) in enumerate(msgs):
        if topic not in w.topics:
            w.add_topic(topic, typ)
        w.write(topic, stamp, data)
        if i % 200 == 199:
            w.flush()
    w.close()
    return path


@pytest.fixture(scope="module")
def stream():
    return S.sensor_stream(N_SAMPLES)


@pytest.fixture(scope="module")
def crc_bag(tmp_path_factory, stream):
    return _write(tmp_path_factory.mktemp("crc") / "bag", stream)


@pytest.fixture(scope="module")
def old_bag(tmp_path_factory, stream):
    return _write(tmp_path_factory.mktemp("old") / "bag", stream, plain_rosbags=True)


def _expected(msgs):
    return sorted(((t, s, d) for t, _, s, d in msgs), key=lambda m: m[1])


def _damaged_copy(src, dst, mutate):
    shutil.copytree(src, dst)
    f = dst / "bag.mcap"
    data = bytearray(f.read_bytes())
    data = mutate(data) or data
    f.write_bytes(bytes(data))
    return dst


def _read_verified(path):
    """(verified counts per topic, delivered messages, reader) -- the reader closed."""
    with open_bag(path) as bag:
        bag.verify()
        counts = {t: i.count for t, i in bag.topics.items()}
        got = [(m.topic, m.timestamp, m.data) for m in bag.messages()]
    return counts, got, bag


def _check_invariant(path, msgs, where=""):
    counts, got, bag = _read_verified(path)
    delivered = {}
    for topic, _, _ in got:
        delivered[topic] = delivered.get(topic, 0) + 1
    assert {t: n for t, n in counts.items() if n} == delivered, where
    assert got == sorted(got, key=lambda m: m[1]), where
    expected = _expected(msgs)
    if got != expected:
        assert bag.damaged and (bag.losses or bag.warnings), where
        assert set(got) <= set(expected), where  # nothing invented
        lost = bag.messages_lost
        if lost is not None and not [w for w in bag.warnings if "repeats the chunk" in w]:
            assert lost >= len(expected) - len(got), where
    return bag, got


# --- the writer ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_writer_writes_chunk_data_and_summary_crcs(tmp_path, stream, compression):
    from mcap.records import Chunk, DataEnd, Footer
    from mcap.stream_reader import StreamReader

    path = _write(tmp_path / "bag", stream[:800], compression=compression)
    f = path / "bag.mcap"
    with open(f, "rb") as fh:  # mcap's own reader checks every chunk CRC and the data section CRC
        list(StreamReader(fh, validate_crcs=True).records)  # (chunks broken up: their CRCs checked)
        fh.seek(0)
        records = list(StreamReader(fh, emit_chunks=True, validate_crcs=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert chunks and all(c.uncompressed_crc != 0 for c in chunks)
    assert {c.compression for c in chunks if len(c.data) > 200} == {"" if compression == "none" else compression}
    assert [r for r in records if isinstance(r, DataEnd)][0].data_section_crc != 0
    assert [r for r in records if isinstance(r, Footer)][0].summary_crc != 0
    assert mcap_scan.data_crc_matches(mcap_scan.read_summary(f)[0]) is True
    from rosbags.rosbag2 import Reader

    with Reader(path) as r:
        assert sum(1 for _ in r.messages()) == 800


# --- the defects the issue found ------------------------------------------------------------------------------
def _chunk_message_offsets(path):
    """File offsets of the message records of the middle chunk of an uncompressed bag."""
    s = mcap_scan.read_summary(path / "bag.mcap")[0]
    chunk = s.chunks[len(s.chunks) // 2]
    raw = (path / "bag.mcap").read_bytes()[chunk.data_offset : chunk.data_offset + chunk.compressed_size]
    return chunk, [chunk.data_offset + o for op, o, _ in mcap_scan.iter_records(raw) if op == mcap_scan.OP_MESSAGE]


@pytest.mark.parametrize("which", ["old", "crc"])
def test_a_huge_record_length_is_no_overflow_error_anywhere(tmp_path, capsys, stream, old_bag, crc_bag, which):
    """(a) 4 KiB of random bytes gave a record length near 2**64: OverflowError in info/export/play/postprocess."""
    src = old_bag if which == "old" else _write(tmp_path / "src" / "bag", stream, compression="none")
    chunk, offsets = _chunk_message_offsets(src)
    bag = _damaged_copy(src, tmp_path / "bag", lambda b: struct.pack_into("<Q", b, offsets[10] + 1, 0xFFFFFFFFFFFFFF00))
    assert bag_cli.main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "DAMAGED" in out and f"bytes {chunk.offset}..{chunk.offset + chunk.length} skipped" in out
    assert bag_cli.main(["export", str(bag), "-o", str(tmp_path / "x.npz"), "-f", "npz"]) == 0
    assert "is damaged" in capsys.readouterr().err
    from walker_daq.bags.replay import BagReplayer

    with BagReplayer(bag, rate_factor=0) as replayer:  # the replay node's and the DAQ bag source's engine
        replayer.start(lambda topic, data: None)
        assert replayer.wait(timeout=60, raise_errors=True)
        played = sum(replayer.stats.published.values())
    counts, got, reader = _read_verified(bag)
    assert played == len(got) == sum(counts.values()) == len(stream) - sum(chunk.counts.values() or [200])
    assert reader.damaged and reader.messages_lost == len(stream) - len(got)


def test_b_dropped_records_inside_a_chunk_are_reported_not_silent(tmp_path, capsys, stream, old_bag):
    """(b) a record length that jumps over whole records: rosbags skipped 300 samples per topic silently,
    `info` said damaged: false with the full counts. Now: damaged, the chunk's loss named, counts = delivered."""
    chunk, offsets = _chunk_message_offsets(old_bag)
    a, b = offsets[5], offsets[5 + 150]
    bag = _damaged_copy(old_bag, tmp_path / "bag", lambda d: struct.pack_into("<Q", d, a + 1, b - a - 9))
    from rosbags.rosbag2 import Reader

    with Reader(bag) as r:  # what the readers did before: 149 messages fewer, no error at all
        assert sum(1 for _ in r.messages()) == len(stream) - 149
    assert bag_cli.main(["info", "--json", str(bag)]) == 0
    import json

    info = json.loads(capsys.readouterr().out)
    assert info["damaged"] is True and info["messages_lost"] == sum(chunk.counts.values()) if chunk.counts else True
    assert info["losses"] and info["losses"][0]["bytes"] == [chunk.offset, chunk.offset + chunk.length]
    assert set(info["losses"][0]["topics"]) == set(S.SENSOR_TOPICS)
    counts, got, _ = _read_verified(bag)
    assert {t: v["count"] for t, v in info["topics"].items()} == counts
    assert sum(counts.values()) == len(got) == len(stream) - info["messages_lost"]
    report = repair_bag(bag)  # repair finds the same damage, keeps the original, says what was lost
    assert report.repaired and report.messages_lost == info["messages_lost"] and report.backup.is_file()
    assert f"bytes {chunk.offset}..{chunk.offset + chunk.length}" in str(report)
    with Reader(bag) as r:
        assert sorted((c.topic, t, bytes(d)) for c, t, d in r.messages()) == sorted(got)
    assert not repair_bag(bag).repaired


# --- fuzz ---------------------------------------------------------------------------------------------------
def _cases(data, chunks, rng):
    size = len(data)
    for _ in range(6):
        cut = rng.randrange(60, size)
        yield f"truncate at {cut}", lambda d, cut=cut: d[:cut]
    for frac in (0.1, 0.3, 0.5):
        off = int(size * frac) + rng.randrange(-500, 500)
        noise = bytes(rng.getrandbits(8) for _ in range(4096))
        yield f"4 KiB at {frac:.0%}", lambda d, off=off, noise=noise: d[:off] + noise + d[off + 4096 :]
    for _ in range(8):
        pos, bit = rng.randrange(8, size - 8), rng.randrange(8)
        yield f"bit flip {pos}.{bit}", lambda d, pos=pos, bit=bit: d[:pos] + bytes([d[pos] ^ (1 << bit)]) + d[pos + 1 :]
    c = chunks[rng.randrange(1, len(chunks) - 1)]
    rec = data[c.offset : c.offset + c.length + c.index_length]
    yield (
        "duplicated chunk",
        lambda d, c=c, rec=rec: (
            d[: c.offset + c.length + c.index_length] + rec + d[c.offset + c.length + c.index_length :]
        ),
    )
    a, b = chunks[2], chunks[5]
    ra = data[a.offset : a.offset + a.length + a.index_length]
    rb = data[b.offset : b.offset + b.length + b.index_length]
    yield (
        "reordered chunks",
        lambda d: d[: a.offset] + rb + d[a.offset + len(ra) : b.offset] + ra + d[b.offset + len(rb) :],
    )


@pytest.fixture(scope="module")
def trial_bag(tmp_path_factory, stream):
    """crc_bag with the trial metadata (the topic's message first; metadata.yaml and the mcap metadata record)."""
    from walker_daq.bags.metadata import CUSTOM_DATA_KEY

    meta, msgs = S.trial_stream(stream)
    path = _write(tmp_path_factory.mktemp("trial") / "bag", msgs, custom_data={CUSTOM_DATA_KEY: meta.to_json()})
    return path, msgs


@pytest.mark.slow  # 6-8 s each on the 2-core machine (make test runs them; make test-unit does not)
@pytest.mark.parametrize("seed", [1, 2])
def test_fuzz_damage_is_reported_and_counts_equal_delivered(tmp_path, capsys, trial_bag, seed):
    """Every case: the invariant of the damaged bag; then repair -> info -> process keep the record of what was
    lost. Two cases run the commands' own main() (walker-bag repair, walker-postprocess process)."""
    src, msgs = trial_bag
    before = _expected(msgs)
    data = bytes((src / "bag.mcap").read_bytes())
    s = mcap_scan.read_summary(src / "bag.mcap")[0]
    header_end = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
    cases = list(_cases(data, s.chunks, random.Random(seed)))
    for k, (name, mutate) in enumerate(cases):
        d = tmp_path / f"case{k}"
        d.mkdir()
        damaged = bytes(mutate(data))
        (d / "bag.mcap").write_bytes(damaged)
        first = next((i for i in range(min(len(data), len(damaged))) if data[i] != damaged[i]), len(damaged))
        try:
            bag, got = _check_invariant(d, msgs, name)
        except BagError as exc:  # only a destroyed mcap header may make the file unreadable
            assert first < header_end or len(damaged) < header_end, (name, exc)
            assert str(d) in str(exc)
            continue
        cli_path = k in (0, len(cases) // 2)  # a truncation, a bit flip
        try:
            if cli_path:
                assert bag_cli.main(["repair", str(d)]) == 0, name
                capsys.readouterr()
            else:
                report = repair_bag(d)
        except BagError as exc:
            pytest.fail(f"{name}: repair: {exc}")
        after = S.check_repair_record(d, before, name, capsys, tmp_path, cli_path)
        if cli_path:
            assert not repair_bag(d).repaired, name  # the record is kept, nothing left to repair
        else:
            assert report.message_count == len(after), name
        assert set(after) >= set(got) or len(after) >= len(got), name


# --- batch post-processing past a bad trial ------------------------------------------------------------------
@pytest.mark.slow  # ~20 s: a simulated trial is built, processed and reported
def test_postprocess_goes_on_past_damaged_and_unreadable_trials(tmp_path, capsys):
    """`walker-postprocess process GOOD CORRUPT BROKEN --out pp`: the tables are written for the trials that can
    be read, the damaged one is processed without its lost chunk and named, exit status 1 (some skipped);
    `report CORRUPT` shows the DAMAGED note on the trial's page, in the index and in its output."""
    from walker_analysis.postprocess import cli
    from walker_analysis.testing.synthetic import Segment, make_messy_trial

    good = make_messy_trial(
        tmp_path / "good", "trial_L4", seed=0, segments=[Segment("stand", 1.5), Segment("walk", 8.0)]
    ).path
    s = mcap_scan.read_summary(good / "good.mcap")[0]
    # the chunk holding the log time 80 % into the recording: the writer's chunk boundaries vary between runs
    # (a fresh-clone CI run lost 4.8-6.7 s with "the middle chunk", leaving the damaged trial no usable run; a
    # local one 5.7-7.6 s), so the victim is chosen by time, late enough that the walk before it stays usable
    late = s.start_time + 0.8 * (s.end_time - s.start_time)
    victim = next(c for c in s.chunks if c.start_time <= late <= c.end_time)
    corrupt = tmp_path / "corrupt"
    shutil.copytree(good, corrupt)
    data = bytearray((corrupt / "good.mcap").read_bytes())
    off = victim.data_offset + victim.compressed_size // 2
    data[off : off + 4096] = random.Random(3).randbytes(4096)
    (corrupt / "good.mcap").write_bytes(bytes(data))
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\xff" * 100)
    rc = cli.main(
        ["process", str(broken), str(corrupt), str(good), "--out", str(tmp_path / "pp"), "--no-figures", "-q"]
    )
    out = capsys.readouterr().out
    assert rc == 1
    assert "broken" in out and "SKIPPED" in out
    assert "DAMAGED" in out and f"bytes {victim.offset}..{victim.offset + victim.length} skipped" in out
    import csv

    with open(tmp_path / "pp" / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2
    assert (tmp_path / "pp" / "selection.yaml").is_file()
    assert cli.main(["report", str(corrupt), "--out", str(tmp_path / "report"), "-q"]) == 0
    out = capsys.readouterr().out
    span = f"bytes {victim.offset}..{victim.offset + victim.length} skipped"
    assert [ln for ln in out.splitlines() if " DAMAGED: " in ln and span in ln], out
    pages = [f for f in (tmp_path / "report").glob("*.html") if f.name != "index.html"]
    assert len(pages) == 1 and "DAMAGED" in pages[0].read_text() and span in pages[0].read_text(), pages
    assert "DAMAGED" in (tmp_path / "report" / "index.html").read_text()
    from walker_analysis.stability.seed import seed_from_bag  # stability seeding reads the damaged bag too

    assert seed_from_bag(corrupt).params.name == seed_from_bag(good).params.name


def test_daq_bag_source_plays_a_damaged_bag_and_says_what_was_lost(tmp_path, crc_bag):
    """walker-daq -p source:=bag: a damaged chunk is skipped and logged, the rest published, diagnostics WARN."""
    from walker_daq.nodes.bag_source import BagSource
    from walker_daq.rig.health import WARN

    s = mcap_scan.read_summary(crc_bag / "bag.mcap")[0]
    victim = s.chunks[4]
    bag = _damaged_copy(
        crc_bag, tmp_path / "bag", lambda d: d.__setitem__(victim.data_offset + 40, d[victim.data_offset + 40] ^ 0x10)
    )
    published, logs, events = {}, [], []

    class Pub:
        def __init__(self, topic):
            self.topic = topic

        def publish(self, data):
            published[self.topic] = published.get(self.topic, 0) + 1

    topics = ["/" + t.lstrip("/") for t in S.SENSOR_TOPICS]
    source = BagSource(
        str(bag),
        {t: Pub(t) for t in topics},
        {},
        now=lambda: 0.0,
        on_event=lambda kind, text, t: events.append((kind, text)),
        log=lambda level, text: logs.append((level, text)),
        rate_factor=0.0,
        restamp=False,
    )
    source.run()
    counts, got, _ = _read_verified(bag)
    played = set(source.topics)
    assert published == {t: n for t, n in counts.items() if t in played}
    assert sum(published.values()) == sum(1 for m in got if m[0] in played) < N_SAMPLES * len(played)
    assert any(
        level == "warn"
        and f"bytes {victim.offset}..{victim.offset + victim.length} skipped" in text
        and "chunk CRC mismatch" in text
        for level, text in logs
    )
    assert events[-1][0] == "finished" and "the bag is damaged" in events[-1][1]
    assert source.items()[0].level == WARN
