"""A repaired bag keeps the record of its losses (walker_daq/bags/repair.py, custom_data walker_repair):
``info`` says it was repaired from a damaged bag, with the spans, and post-processing carries them as damage.

* mcap: 4 KiB inverted in the middle of a recorded file, then repair (twice: the record accumulates); the
  corruption fuzz (test_bag_corruption.py) checks the same for every case it makes.
* sqlite3: each damage repair handles (a malformed page, a file cut short, with and without metadata.yaml,
  a row that does not deserialize; a single .db3 file) keeps the same record; a file whose header is
  destroyed is refused with one line.
"""

import subprocess
import sys
from pathlib import Path

import bag_helpers as S
import pytest

from walker_daq import bag_cli
from walker_daq.bags.reader import BagError, open_bag
from walker_daq.bags.repair import repair_bag


def _write_in_chunks(path, messages, per_chunk=1000):
    """A bag of many mcap chunks (one flush per ``per_chunk`` messages), as a recorder writes them."""
    from walker_daq.bags.writer import BagWriter, default_qos

    w = BagWriter(path, compression="none", flush_period=1e9)
    for i, (topic, msgtype, stamp, data) in enumerate(messages):
        if topic not in w.topics:
            w.add_topic(topic, msgtype, qos=default_qos())
        w.write(topic, stamp, data)
        if i % per_chunk == per_chunk - 1:
            w.flush()
    w.close()


def _damage(bag_dir: Path) -> None:
    f = next(bag_dir.glob("*.mcap"))
    data = bytearray(f.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 4096] = bytes(b ^ 0xFF for b in data[mid : mid + 4096])
    f.write_bytes(bytes(data))


@pytest.mark.slow
def test_repair_keeps_the_record_of_what_it_left_out(tmp_path):
    bag = tmp_path / "bag"
    _write_in_chunks(bag, S.sensor_stream(3000))
    _damage(bag)
    report = repair_bag(bag, quiet=True)
    assert report.lost and report.messages_lost, str(report)
    with open_bag(bag) as b:
        record = b.repair_record()
        assert record["messages_lost"] == report.messages_lost
        assert [span["text"] for span in record["spans"]] == report.lost
        assert record["repairs"] == 1
        assert all(line.startswith("repaired from a damaged bag, lost: ") for line in b.described_losses())
    info = subprocess.run(
        [sys.executable, "-m", "walker_daq.bag_cli", "info", str(bag)], capture_output=True, text=True, timeout=120
    )
    assert info.returncode == 0, info.stderr
    assert f"warning: repaired from a damaged bag: {report.messages_lost} messages lost" in info.stdout
    _damage(bag)  # damaged again: both repairs' losses are kept
    second = repair_bag(bag, quiet=True)
    with open_bag(bag) as b:
        record = b.repair_record()
        assert record["repairs"] == 2 and len(record["spans"]) == len(report.lost) + len(second.lost)
        assert record["messages_lost"] == report.messages_lost + second.messages_lost


# --- sqlite3 ------------------------------------------------------------------------------------------------
def _leaf_pages(f: Path) -> list[int]:
    """The table leaf pages of a sqlite3 file (page numbers from 1), page 1 (the schema) left out."""
    data = f.read_bytes()
    page = int.from_bytes(data[16:18], "big")
    return [k + 1 for k in range(1, len(data) // page) if data[k * page] == 0x0D]


def _bad_page(f: Path) -> None:
    data = bytearray(f.read_bytes())
    page = int.from_bytes(data[16:18], "big")
    k = _leaf_pages(f)[len(_leaf_pages(f)) // 2] - 1
    data[k * page : (k + 1) * page] = b"\xde\xad" * (page // 2)
    f.write_bytes(bytes(data))


def _cut_short(f: Path) -> None:
    import os

    os.truncate(f, int(f.stat().st_size * 0.7) + 123)  # inside a page


def _undecodable_row(f: Path) -> None:
    import sqlite3

    con = sqlite3.connect(str(f))
    con.execute("UPDATE messages SET data = substr(data, 1, 12) WHERE id = 777")
    con.commit()
    con.close()


SQLITE_DAMAGE = {  # name: (damage, keep metadata.yaml, lost messages known)
    "a malformed page": (_bad_page, True, True),
    "a malformed page, no metadata.yaml": (_bad_page, False, True),
    "cut short": (_cut_short, True, True),
    "cut short, no metadata.yaml": (_cut_short, False, False),
    "a row that does not deserialize": (_undecodable_row, True, True),
}


@pytest.fixture(scope="module")
def sqlite_trial(tmp_path_factory):
    meta, msgs = S.trial_stream(S.sensor_stream(600))
    bag = tmp_path_factory.mktemp("sqlite") / "trial"
    S.write_bag(bag, msgs, storage="sqlite3", metadata=meta)
    return bag, sorted(((t, s, d) for t, _, s, d in msgs), key=lambda m: m[1])


@pytest.mark.slow  # 0.5-1.5 s a case (info and process of each)
@pytest.mark.parametrize("name", list(SQLITE_DAMAGE))
def test_sqlite_repair_keeps_the_record(name, sqlite_trial, tmp_path, capsys):
    import shutil

    src, before = sqlite_trial
    damage, keep_yaml, known = SQLITE_DAMAGE[name]
    bag = tmp_path / "trial"
    shutil.copytree(src, bag)
    if not keep_yaml:
        (bag / "metadata.yaml").unlink()
    damage(bag / "trial.db3")
    cli_path = name == "a malformed page"
    if cli_path:
        assert bag_cli.main(["repair", str(bag)]) == 0
        out = capsys.readouterr().out
        assert "wrote trial.db3 anew" in out and "the original is kept as" in out, out
    else:
        report = repair_bag(bag)
        assert report.backup == bag / "trial.db3.corrupt" and report.backup.is_file()
    S.check_repair_record(bag, before, name, capsys, tmp_path, cli_path)
    with open_bag(bag) as b:
        record = b.repair_record()
    assert record is not None and record["spans"], name
    assert (record["messages_lost"] is not None) is known, record
    if name == "a row that does not deserialize":
        assert record["messages_lost"] == 1 and record["spans"][0]["topics"] == {before[776][0]: 1}
        assert record["spans"][0]["from_ns"] == record["spans"][0]["to_ns"] == before[776][1]
    if keep_yaml:  # metadata.yaml's counts tell the topics of the rows that cannot be read
        assert all(sum(sp["topics"].values()) == sp["count"] for sp in record["spans"]), record
    assert not repair_bag(bag).repaired  # intact now, and the record stays
    with open_bag(bag) as b:
        assert b.repair_record() == record


def test_a_lone_db3_file_keeps_the_record_in_the_file(sqlite_trial, tmp_path):
    src, before = sqlite_trial
    f = tmp_path / "lone.db3"
    f.write_bytes((src / "trial.db3").read_bytes())
    _bad_page(f)
    report = repair_bag(f)
    assert report.messages_lost and report.spans
    with open_bag(f) as b:
        record = b.repair_record()
        got = [(m.topic, m.timestamp, m.data) for m in b.messages()]
    assert record is not None and record["messages_lost"] == report.messages_lost == len(before) - len(got)
    assert set(got) <= set(before)


def test_sqlite_damage_repair_cannot_salvage_is_refused_in_one_line(sqlite_trial, tmp_path, capsys):
    import shutil

    src, _ = sqlite_trial
    bag = tmp_path / "trial"
    shutil.copytree(src, bag)
    f = bag / "trial.db3"
    data = bytearray(f.read_bytes())
    data[:100] = b"\x00" * 100  # the file header: not an sqlite3 database any more
    f.write_bytes(bytes(data))
    with pytest.raises(BagError, match="trial.db3: not a readable sqlite3 database"):
        repair_bag(bag)
    assert bag_cli.main(["repair", str(bag)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "repair cannot salvage it" in err[0] and "Traceback" not in err[0], err
    assert f.read_bytes() == bytes(data)  # left as it was
