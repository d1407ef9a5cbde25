"""Post-processing speed: time to process a long trial bag against the trial's duration.

    python bench/bench_postprocess.py [--duration 3600] [--keep DIR]

Builds a trial of runs (30 s walking, 3 s carried back) with walker_analysis.testing.synthetic, then
measures, in the same run: the baseline = decoding every sensor message of the bag (the I/O floor), the
loading (decode into arrays), and the whole `process` (load + sections + heel strikes + steps + Fourier fit +
tables). Last line: ``duration_s=... decode_s=... process_s=... realtime_factor=...``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from walker_analysis.postprocess.process import process_trial
from walker_analysis.postprocess.tables import write_trial_tables
from walker_analysis.postprocess.trial import load_trial
from walker_analysis.testing.synthetic import Segment, make_messy_trial
from walker_daq.bags import open_bag
from walker_ros import contract


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="trial length, s (default 600)")
    ap.add_argument("--keep", type=Path, default=None, help="keep the bag in this directory")
    args = ap.parse_args()
    runs = max(1, int(args.duration // 33.0))
    one_run = (Segment("walk", 30.0), Segment("carry", 3.0))
    segments = [Segment("stand", 2.0)] + [s for _ in range(runs) for s in one_run]
    tmp = Path(tempfile.mkdtemp(prefix="bench_pp_"))
    bag = (args.keep or tmp) / "long_trial"
    try:
        t = time.perf_counter()
        trial = make_messy_trial(bag, "trial_L4", segments=segments)
        build = time.perf_counter() - t
        print(f"built {trial.duration:.0f} s trial ({runs} runs) in {build:.1f} s", flush=True)
        t = time.perf_counter()
        n = 0
        with open_bag(bag) as b:
            for _ in b.decoded([t.name for t in contract.SENSOR_TOPICS]):
                n += 1
        decode = time.perf_counter() - t
        print(f"baseline: decoding {n:,} messages: {decode:.1f} s", flush=True)
        t = time.perf_counter()
        loaded = load_trial(bag)
        load = time.perf_counter() - t
        t = time.perf_counter()
        result = process_trial(loaded)
        write_trial_tables(result, tmp / "out")
        rest = time.perf_counter() - t
        total = load + rest
        used = sum(len(r.used) for r in result.used_runs)
        print(
            f"load {load:.1f} s + analysis/tables {rest:.1f} s = {total:.1f} s; {len(result.used_runs)} runs, "
            f"{used} steps used"
        )
        print(
            f"duration_s={trial.duration:.0f} decode_s={decode:.1f} process_s={total:.1f} "
            f"realtime_factor={trial.duration / total:.0f}"
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
