"""Study runner speed-up: the momentum sweep (8 CoM positions of Table 5.6, real evaluations) on 1 worker
(in-process: the baseline) vs a local pool of 2 processes, and optionally a dask.distributed LocalCluster of
2 worker processes (--dask). Each run uses a fresh store, so every evaluation really runs.

    python bench/bench_runner.py [--settle-steps 600] [--dask]

Last line: ``baseline_1_worker_s=... pool_2_workers_s=... speedup=...`` (and ``dask_2_workers_s=...``).
The pool's time includes starting its worker processes (forkserver, imports, numba cache loads).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from walker_analysis.stability.momentum.angular import com_sweep_tasks, evaluate_momentum
from walker_analysis.stability.runner import run_study
from walker_sim.params import basin_com_distances


def timed(label: str, tasks, **kwargs) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        results = run_study(
            evaluate_momentum, tasks, Path(tmp) / "store.jsonl", progress=False, study="bench", **kwargs
        )
        wall = time.perf_counter() - start
    outcomes = sorted({r["outcome"] for r in results.values()})
    per_eval = sum(r.get("wall_s", 0.0) for r in results.values()) / len(results)
    print(
        f"{label:>22}: {wall:7.2f} s for {len(tasks)} evaluations (mean {per_eval:.2f} s each; outcomes {outcomes})",
        flush=True,
    )
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--settle-steps", type=int, default=600, help="steps walked per evaluation (its cost)")
    ap.add_argument("--dask", action="store_true", help="also a dask.distributed LocalCluster of 2 processes")
    args = ap.parse_args()
    tasks = com_sweep_tasks("table5_5", basin_com_distances(), settle_steps=args.settle_steps)
    evaluate_momentum(tasks[4].payload)  # warm the numba cache of this process (not timed)
    base = timed("1 worker (in-process)", tasks, workers=1)
    pool = timed("local pool, 2 workers", tasks, workers=2)
    line = f"baseline_1_worker_s={base:.2f} pool_2_workers_s={pool:.2f} speedup={base / pool:.2f}"
    if args.dask:
        from distributed import Client, LocalCluster

        with (
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
            Client(cluster) as client,
        ):
            client.run(evaluate_momentum, tasks[4].payload)  # warm each worker (not timed)
            dask_s = timed("Dask LocalCluster, 2", tasks, scheduler=client)
        line += f" dask_2_workers_s={dask_s:.2f} dask_speedup={base / dask_s:.2f}"
    print(line)


if __name__ == "__main__":
    main()
