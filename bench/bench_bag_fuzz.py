"""Benchmark: the bag corruption fuzz of test/test_bag_corruption.py, longer (many seeds, a bigger bag).

A bag of ``--samples`` samples of the four 1 kHz sensor topics is written with the project's writer (chunk,
data and summary CRCs, zstd); each seed damages a copy by truncation at random offsets, 4 KiB of random bytes
at 10/30/50 %, bit flips, a duplicated chunk and two swapped chunks. For every case: no exception but
BagError (and that only for a destroyed mcap header), the verified counts equal the delivered messages,
either every message intact or the loss reported, and `repair` gives a bag whose count is what it delivers.

    python bench/bench_bag_fuzz.py [--seeds 50] [--samples 3000] [--compression zstd|lz4|none]

Last line: ``cases=<n> intact=<n> damaged_reported=<n> unreadable_header=<n> failures=<n> seconds=<x>``.
"""

from __future__ import annotations

import argparse
import random
import shutil
import struct
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    args = ap.parse_args()
    import bag_helpers as S
    import test_bag_corruption as T

    from walker_daq.bags import mcap_scan
    from walker_daq.bags.reader import BagError
    from walker_daq.bags.repair import repair_bag

    root = Path(tempfile.mkdtemp(prefix="bench_bag_fuzz_"))
    start = time.monotonic()
    counts = {"cases": 0, "intact": 0, "damaged_reported": 0, "unreadable_header": 0, "failures": 0}
    try:
        stream = S.sensor_stream(args.samples)
        bag = T._write(root / "bag", stream, compression=args.compression)
        data = (bag / "bag.mcap").read_bytes()
        summary, why = mcap_scan.read_summary(bag / "bag.mcap")
        assert summary is not None, why  # written just now, with its summary
        chunks = summary.chunks
        header_end = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
        expected = T._expected(stream)
        for seed in range(args.seeds):
            for k, (name, mutate) in enumerate(T._cases(data, chunks, random.Random(seed))):
                counts["cases"] += 1
                d = root / f"s{seed}_{k}"
                d.mkdir()
                damaged = bytes(mutate(data))
                (d / "bag.mcap").write_bytes(damaged)
                try:
                    _, got = T._check_invariant(d, stream, name)
                    counts["intact" if got == expected else "damaged_reported"] += 1
                    report = repair_bag(d)
                    _, after, _ = T._read_verified(d)
                    assert report.message_count == len(after), f"{name}: repair count"
                except BagError as exc:
                    first = next(
                        (i for i in range(min(len(data), len(damaged))) if data[i] != damaged[i]), len(damaged)
                    )
                    if first < header_end or len(damaged) < header_end:
                        counts["unreadable_header"] += 1
                    else:
                        counts["failures"] += 1
                        print(f"seed {seed} {name}: BagError {exc}", file=sys.stderr)
                except Exception:  # noqa: BLE001 - a failure of the invariant: report and go on
                    counts["failures"] += 1
                    print(f"seed {seed} {name}:\n{traceback.format_exc()}", file=sys.stderr)
                shutil.rmtree(d)
            print(f"seed {seed + 1}/{args.seeds}: {counts}", file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(" ".join(f"{k}={v}" for k, v in counts.items()) + f" seconds={time.monotonic() - start:.1f}")
    return 1 if counts["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
