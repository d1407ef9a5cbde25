"""A repaired bag keeps the record of its losses (walker_daq/bags/repair.py, custom_data walker_repair):
``info`` says it was repaired from a damaged bag, with the spans, and post-processing carries them as damage.
Case: 4 KiB inverted in the middle of a recorded mcap file, then repair (twice: the record accumulates)."""

import subprocess
import sys
from pathlib import Path

import bag_helpers as S
import pytest

from walker_daq.bags.reader import open_bag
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
        assert record["messages_lost"] == report.messages_lost and record["spans"] == report.lost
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
