"""Benchmark: sweep throughput on 1 and 2 workers, and a dask.distributed LocalCluster of 2 worker processes.

A reduced sweep (default: the stance-leg POIs 5-8 at b/l = 0.35, Table 5.5, resolution 1e-2, arm 0.2) through
the study runner, each run into a fresh store so every basin really runs:
(a) baseline: 1 worker (in-process);
(b) a local process pool of 2 workers: wall time, basins per minute, speed-up over (a);
(c) a LocalCluster of 2 worker processes: wall time, speed-up, and whether its results are identical to (b)'s
    (all fields but wall times).

    nice -n 10 python bench/bench_sweep.py [--pois 5 6 7 8] [--com 0.1422] [--resolution 1e-2] [--skip-dask]

Ends with one line: sweep_1_worker_s=<a> sweep_2_workers_s=<b> speedup_2_workers=<a/b> dask_2_workers_s=<c>
dask_identical=<0|1> basins_per_min_2_workers=<n>.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from machine_info import describe  # noqa: E402

from walker_analysis.stability.basin.study import STUDY, basin_payload, evaluate_basin  # noqa: E402
from walker_analysis.stability.runner import Task, run_study, to_json  # noqa: E402


def timed(label: str, tasks: list[Task], **kwargs) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        results = run_study(evaluate_basin, tasks, Path(tmp) / "store.jsonl", progress=False, study=STUDY, **kwargs)
        wall = time.perf_counter() - t0
    evaluations = sum(int(r.get("evaluations", 0)) for r in results.values())
    outcomes = sorted(r.get("outcome", "?") for r in results.values())
    print(
        f"{label:>26}: {wall:7.1f} s for {len(tasks)} basins, {evaluations} evaluations "
        f"({60 * len(tasks) / wall:.2f} basins/min; outcomes {outcomes})",
        flush=True,
    )
    return wall, results


def _comparable(results: dict) -> str:
    # JSON text: an open edge's area is NaN, and NaN != NaN
    return to_json({k: {f: v for f, v in sorted(r.items()) if f != "wall_s"} for k, r in sorted(results.items())})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pois", type=int, nargs="*", default=[5, 6, 7, 8])
    ap.add_argument("--com", type=float, nargs="*", default=[0.1422])
    ap.add_argument("--resolution", type=float, default=1e-2)
    ap.add_argument("--arm-radius", type=float, default=0.2)
    ap.add_argument("--skip-dask", action="store_true")
    args = ap.parse_args()
    print(f"{describe()}; load average {os.getloadavg()[0]:.1f}", flush=True)
    tasks = [
        Task(
            f"poi{k}/b{b:.4f}", basin_payload("table5_5", b, k, resolution=args.resolution, arm_radius=args.arm_radius)
        )
        for b in args.com
        for k in args.pois
    ]
    one, _ = timed("(a) 1 worker (in-process)", tasks, workers=1)
    two, pool = timed("(b) local pool, 2 workers", tasks, workers=2)
    dask_s, identical = float("nan"), -1
    if not args.skip_dask:
        from distributed import Client, LocalCluster

        with (
            LocalCluster(
                n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1"
            ) as cluster,
            Client(cluster) as client,
        ):
            dask_s, dask = timed("(c) Dask LocalCluster, 2", tasks, scheduler=client)
        identical = int(_comparable(dask) == _comparable(pool))
        print(f"    Dask results identical to the local pool's: {bool(identical)}")
    print(f"speed-up 1 -> 2 workers: {one / two:.2f}x (pool), {one / dask_s:.2f}x (Dask)")
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(
        f"sweep_1_worker_s={one:.1f} sweep_2_workers_s={two:.1f} speedup_2_workers={one / two:.2f} "
        f"dask_2_workers_s={dask_s:.1f} dask_identical={identical} basins_per_min_2_workers={60 * len(tasks) / two:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
