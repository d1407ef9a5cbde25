"""Benchmark: start-up time of the command lines (`--help`), next to `python -c pass` in the same run.

Goal: each of walker, walker-stability, walker-postprocess and walker-bag --help in
<= 0.5 s wall. Each command is run ``--repeat`` times in a fresh interpreter; the best and the median are
printed (the best is the figure: on a shared machine the others measure the load). Ends with one line:
cli_startup_max_s=<worst best> baseline_s=<python -c pass> goal_s=0.5.

    python bench/bench_cli.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import time

GOAL_S = 0.5
COMMANDS = ("walker", "walker-stability", "walker-postprocess", "walker-bag")


def timed(argv: list[str], repeat: int) -> tuple[float, float]:
    walls = []
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        walls.append(time.perf_counter() - start)
    return min(walls), statistics.median(walls)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {os.cpu_count()} cores, load average {load:.2f}; {args.repeat} runs each, best (median)")
    base, base_med = timed([sys.executable, "-c", "pass"], args.repeat)
    print(f"{'python -c pass (baseline)':32s} {base:6.3f} s ({base_med:.3f})")
    worst = 0.0
    for name in COMMANDS:
        exe = shutil.which(name)
        if exe is None:
            print(f"{name + ' --help':32s} not installed (make setup)")
            return 1
        best, med = timed([exe, "--help"], args.repeat)
        worst = max(worst, best)
        print(
            f"{name + ' --help':32s} {best:6.3f} s ({med:.3f})  goal <= {GOAL_S} s  "
            f"{'OK' if best <= GOAL_S else 'OVER'}"
        )
    print(f"cli_startup_max_s={worst:.3f} baseline_s={base:.3f} goal_s={GOAL_S}")
    return 0 if worst <= GOAL_S else 1


if __name__ == "__main__":
    raise SystemExit(main())
