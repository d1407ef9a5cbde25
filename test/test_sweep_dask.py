"""A reduced basin sweep (resolution 1e-2) through a dask.distributed LocalCluster of 2 worker
processes gives the same results as the local process pool (the evaluation is deterministic: same points, same
verdicts, same edge); the store written through Dask resumes like the pool's."""

from __future__ import annotations

import pytest

from walker_analysis.stability.basin.study import basin_payload, evaluate_basin
from walker_analysis.stability.runner import Task, read_store, run_study, to_json

pytestmark = pytest.mark.slow

# wall times and the worker's name differ between runs; everything else must be identical
_VOLATILE = ("wall_s",)


def _tasks() -> list[Task]:
    # two stance-leg basins at b/l = 0.35, cut short by the evaluation budget (the edge so far is compared)
    return [
        Task(
            f"poi{k}/b0.1422",
            basin_payload(
                "table5_5", 0.1422, k, resolution=1e-2, arm_radius=0.2, max_evaluations=150, wall_time_limit=600.0
            ),
        )
        for k in (5, 6)
    ]


def _stable(results: dict) -> str:
    # as JSON text: an open edge's area is NaN, and NaN != NaN
    return to_json({k: {f: v for f, v in sorted(r.items()) if f not in _VOLATILE} for k, r in sorted(results.items())})


def test_dask_local_cluster_matches_the_local_pool(tmp_path):
    distributed = pytest.importorskip("distributed")
    tasks = _tasks()
    pool = run_study(evaluate_basin, tasks, tmp_path / "pool.jsonl", workers=2, progress=False, study="basin")
    assert all(r["outcome"] in ("ok", "edge_open") and r["evaluations"] > 0 for r in pool.values())
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1"
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        dask = run_study(
            evaluate_basin, tasks, tmp_path / "dask.jsonl", scheduler=client, progress=False, study="basin"
        )
        _, stored = read_store(tmp_path / "dask.jsonl")
        assert {rec.worker for rec in stored.values()} <= set(cluster.scheduler_info["workers"])
        # resumption through the scheduler's address: nothing runs again, the stored results come back
        again = run_study(
            evaluate_basin,
            tasks,
            tmp_path / "dask.jsonl",
            scheduler=cluster.scheduler_address,
            progress=False,
            study="basin",
        )
    assert _stable(dask) == _stable(pool)
    assert to_json(again) == to_json(dask)
