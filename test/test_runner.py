"""The study runner: in-process, local process pool and a real dask.distributed LocalCluster; resume; store errors."""

import json
import math
import os

import pytest

from walker_analysis.stability.runner import (
    STORE_FORMAT,
    StudyStoreError,
    Task,
    call_evaluation,
    payload_sha1,
    read_store,
    run_study,
    write_results,
)

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each

CALLS: list[str] = []


def square(payload: dict) -> dict:
    """A module-level (picklable) evaluation: x^2, or an exception for x < 0."""
    CALLS.append(payload["name"])
    if payload["x"] < 0:
        raise ValueError("negative x")
    return {"outcome": "ok", "square": payload["x"] ** 2, "pid": os.getpid()}


def _tasks(n: int = 6) -> list[Task]:
    return [Task(f"t{i:02d}", {"name": f"t{i:02d}", "x": i}) for i in range(n)]


def test_in_process_results_store_and_error_outcome(tmp_path):
    store = tmp_path / "s.jsonl"
    tasks = _tasks(4) + [Task("bad", {"name": "bad", "x": -1})]
    out = run_study(square, tasks, store, workers=1, progress=False, study="sq", version=3)
    assert list(out) == [t.key for t in tasks]
    assert [out[f"t{i:02d}"]["square"] for i in range(4)] == [0, 1, 4, 9]
    assert out["bad"]["outcome"] == "error" and "negative x" in out["bad"]["error"]
    lines = store.read_text().splitlines()
    header = json.loads(lines[0])
    assert header["format"] == STORE_FORMAT and header["study"] == "sq" and header["version"] == 3
    records = [json.loads(line) for line in lines[1:]]
    assert {r["key"] for r in records} == set(out)
    assert all(r["payload_sha1"] == payload_sha1(t.payload) for r, t in zip(records, tasks))
    assert all(r["wall_s"] >= 0 and r["worker"] and r["finished"] for r in records)


def test_resume_after_interruption_runs_only_the_missing_tasks(tmp_path):
    store = tmp_path / "s.jsonl"
    tasks = _tasks(6)

    def stop_after_two(done, total):
        if done == 2:
            raise KeyboardInterrupt

    CALLS.clear()
    with pytest.raises(KeyboardInterrupt):
        run_study(square, tasks, store, workers=1, progress=stop_after_two, study="sq")
    assert CALLS == ["t00", "t01"]
    _, stored = read_store(store)
    assert set(stored) == {"t00", "t01"}
    # an interruption while writing leaves a cut-off last line: it is ignored and that task runs again
    with open(store, "a") as fh:
        fh.write('{"key": "t02", "payload_sha1": "ab')
    CALLS.clear()
    seen = []
    out = run_study(square, tasks, store, workers=1, progress=lambda d, n: seen.append((d, n)), study="sq")
    assert CALLS == ["t02", "t03", "t04", "t05"]
    assert seen[-1] == (6, 6) and seen[0] == (3, 6)
    assert [out[t.key]["square"] for t in tasks] == [i * i for i in range(6)]
    _, stored = read_store(store)
    assert set(stored) == {t.key for t in tasks}
    CALLS.clear()
    run_study(square, tasks, store, workers=1, progress=False, study="sq")
    assert CALLS == []  # everything stored: nothing runs


def test_store_mismatches_are_clear_errors(tmp_path):
    store = tmp_path / "s.jsonl"
    run_study(square, _tasks(2), store, workers=1, progress=False, study="sq", version=1)
    changed = [Task("t00", {"name": "t00", "x": 5})]
    with pytest.raises(StudyStoreError, match="another payload"):
        run_study(square, changed, store, workers=1, progress=False, study="sq", version=1)
    with pytest.raises(StudyStoreError, match="older version"):
        run_study(square, _tasks(2), store, workers=1, progress=False, study="sq", version=2)
    with pytest.raises(StudyStoreError, match="another study"):
        run_study(square, _tasks(2), store, workers=1, progress=False, study="other", version=1)
    old = tmp_path / "old.jsonl"
    old.write_text('{"format": "walker_study/0", "study": "sq", "version": 1}\n')
    with pytest.raises(StudyStoreError, match="another version of walker_analysis"):
        run_study(square, _tasks(2), old, workers=1, progress=False, study="sq")
    junk = tmp_path / "junk.jsonl"
    junk.write_text('{"format": "walker_study/1", "study": "sq", "version": 1}\nnot json\n{"key": 1}\n')
    with pytest.raises(StudyStoreError, match="corrupt"):
        run_study(square, _tasks(2), junk, workers=1, progress=False, study="sq")
    with pytest.raises(ValueError, match="unique"):
        run_study(square, _tasks(2) * 2, tmp_path / "dup.jsonl", workers=1, progress=False)
    with pytest.raises(ValueError, match="JSON-able"):
        run_study(square, [Task("a", {"x": object()})], tmp_path / "obj.jsonl", workers=1, progress=False)


def test_local_process_pool(tmp_path, capsys):
    store = tmp_path / "pool.jsonl"
    out = run_study(square, _tasks(5), store, workers=2, progress=True, study="pool")
    assert [out[f"t{i:02d}"]["square"] for i in range(5)] == [i * i for i in range(5)]
    assert all(r["pid"] != os.getpid() for r in out.values())  # ran in worker processes
    err = capsys.readouterr().err
    assert "5/5" in err and "/s" in err and "ETA" in err


def test_non_dict_result_is_an_error_outcome():
    result, wall_s, worker = call_evaluation(len, {"a": 1})
    assert result["outcome"] == "error" and "not a dict" in result["error"]
    assert wall_s >= 0 and worker


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", dashboard_address=None, host="127.0.0.1"
    )
    client = distributed.Client(cluster)
    yield cluster, client
    client.close()
    cluster.close()


def test_dask_client_and_scheduler_address(tmp_path, dask_cluster):
    cluster, client = dask_cluster
    store = tmp_path / "dask.jsonl"
    tasks = _tasks(4) + [Task("bad", {"name": "bad", "x": -2})]
    out = run_study(square, tasks, store, scheduler=client, progress=False, study="dask")
    assert [out[f"t{i:02d}"]["square"] for i in range(4)] == [0, 1, 4, 9]
    assert out["bad"]["outcome"] == "error"
    _, stored = read_store(store)
    assert all(rec.worker.startswith(("tcp://", "inproc://")) for rec in stored.values())
    # the same study through the scheduler's address, with two more tasks: only those run
    more = tasks + [Task("t10", {"name": "t10", "x": 10}), Task("t11", {"name": "t11", "x": 11})]
    out2 = run_study(square, more, store, scheduler=cluster.scheduler_address, progress=False, study="dask")
    assert out2["t10"]["square"] == 100 and out2["t11"]["square"] == 121
    assert out2["t03"] == out["t03"]
    _, stored = read_store(store)
    assert len(stored) == 7


def test_write_results_json_and_csv(tmp_path):
    results = {"a": {"outcome": "ok", "h": {"max": 1.5}, "v": [1, 2], "long": list(range(50)), "nan": math.nan}}
    write_results(results, tmp_path / "r.json", tmp_path / "r.csv", extra={"study": "x"})
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["study"] == "x" and doc["results"]["a"]["h"]["max"] == 1.5
    header, row = (tmp_path / "r.csv").read_text().splitlines()
    assert header.split(",") == ["key", "outcome", "h.max", "v[0]", "v[1]", "nan"]
    assert row.startswith("a,ok,1.5,1,2")
