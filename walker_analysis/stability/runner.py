"""Independent evaluations of a study on a local process pool or a Dask cluster, stored as they finish.

A study is a set of :class:`Task` s (one initial condition or parameter point each) and a module-level
``evaluate(payload) -> dict``. :func:`run_study` runs every task not yet in the study's store and returns
``{key: result}`` for all tasks, so an interrupted study resumes where it stopped.

The store is a JSON-lines file: a header line ``{"format": "walker_study/1", "study", "version"}``, then one
line per finished task ``{"key", "payload_sha1", "result", "wall_s", "worker", "finished"}`` written, flushed
and fsync'ed as the task finishes. A stored key with a different payload, or a store of another study,
version or format, is a :class:`StudyStoreError`: results are never silently mixed.

Where it runs: ``scheduler=None`` is a local process pool (``workers`` processes, default all cores;
``workers=1`` runs in this process, for debugging); ``scheduler="tcp://host:8786"`` connects a
``dask.distributed`` Client to that scheduler; a ``distributed.Client`` is used as it is.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import hashlib
import json
import math
import multiprocessing
import os
import socket
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from .errors import WalkerStabilityError

STORE_FORMAT = "walker_study/1"

Evaluate = Callable[[dict], dict]
ProgressCallback = Callable[[int, int], None]


class StudyStoreError(WalkerStabilityError, ValueError):
    """The study store cannot be used for this study (another study/version/format, payload changed, corrupt)."""


class StudyRunError(WalkerStabilityError, RuntimeError):
    """The study could not run to its end (a worker process died, scheduler unreachable); finished tasks are stored."""


@dataclass(frozen=True)
class Task:
    key: str  # unique within a study, e.g. "poi3/b0.120/arm017/r0.0123"
    payload: dict  # JSON-able arguments of the evaluation


@dataclass(frozen=True)
class StoredResult:
    key: str
    payload_sha1: str
    result: dict
    wall_s: float  # wall time of the evaluation [s]
    worker: str  # host:pid or the Dask worker's address
    finished: str  # ISO 8601 UTC time the task finished


# ---------------------------------------------------------------------------------------------------------
# JSON helpers


def _json_default(obj: Any) -> Any:
    # numpy scalars/arrays are common in results; store them as plain JSON numbers/lists
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON-able")


def to_json(obj: Any) -> str:
    """One-line JSON of ``obj`` (numpy values as numbers/lists; NaN/inf allowed as in Python's json)."""
    return json.dumps(obj, default=_json_default, separators=(",", ":"))


def payload_sha1(payload: Mapping[str, Any]) -> str:
    """SHA-1 of the canonical JSON (sorted keys) of a payload: a stored result belongs to this payload."""
    text = json.dumps(payload, default=_json_default, sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()


# ---------------------------------------------------------------------------------------------------------
# the store


def read_store(store: str | Path) -> tuple[dict[str, Any] | None, dict[str, StoredResult]]:
    """The header and the finished tasks of a store (``(None, {})`` for a missing or empty file).

    A last line cut off by an interruption (no newline, not JSON) is ignored; any other bad line is an error.
    """
    path = Path(store)
    if not path.exists() or path.stat().st_size == 0:
        return None, {}
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    complete = text.endswith("\n")
    records: dict[str, StoredResult] = {}
    header: dict[str, Any] | None = None
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        last = number == len(lines) and not complete
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as exc:
            if last:
                break  # interrupted while writing this line: the task runs again
            raise StudyStoreError(
                f"{path}:{number}: not a JSON line ({exc}): the store is corrupt; remove it to start the study again"
            ) from exc
        if header is None:
            header = _check_header_line(path, entry)
            continue
        try:
            rec = StoredResult(
                str(entry["key"]),
                str(entry["payload_sha1"]),
                dict(entry["result"]),
                float(entry.get("wall_s", math.nan)),
                str(entry.get("worker", "")),
                str(entry.get("finished", "")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise StudyStoreError(
                f"{path}:{number}: not a task record (needs key, payload_sha1, result): {exc!r}"
            ) from exc
        if rec.key in records and records[rec.key].payload_sha1 != rec.payload_sha1:
            raise StudyStoreError(f"{path}:{number}: key {rec.key!r} is stored twice with different payloads")
        records[rec.key] = rec
    return header, records


def _check_header_line(path: Path, entry: Any) -> dict[str, Any]:
    if not isinstance(entry, dict) or "format" not in entry:
        raise StudyStoreError(
            f"{path}: first line is not a study header with a 'format' key; not a {STORE_FORMAT} store"
        )
    if entry["format"] != STORE_FORMAT:
        raise StudyStoreError(
            f"{path}: store format {entry['format']!r} is not {STORE_FORMAT!r} (a store written "
            f"by another version of walker_analysis): rerun the study into a new store"
        )
    return entry


def _check_header(path: Path, header: Mapping[str, Any], study: str, version: int) -> None:
    if header.get("study") != study or header.get("version") != version:
        raise StudyStoreError(
            f"{path}: store holds study {header.get('study')!r} version {header.get('version')!r}, this is study "
            f"{study!r} version {version}: results of another study or an older version are not mixed in; "
            f"use another store (--out) or remove this one"
        )


def _open_for_append(path: Path, header_needed: bool, study: str, version: int) -> TextIO:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists() and path.stat().st_size > 0:
        # drop a last line cut off by an interruption so that appended lines start on a fresh line
        data = path.read_bytes()
        if not data.endswith(b"\n"):
            with open(path, "r+b") as raw:
                raw.truncate(data.rfind(b"\n") + 1)
    fh = open(path, "a", encoding="utf-8")
    if header_needed:
        fh.write(to_json({"format": STORE_FORMAT, "study": study, "version": version, "created": _now()}) + "\n")
        _sync(fh)
    return fh


def _sync(fh: TextIO) -> None:
    fh.flush()
    os.fsync(fh.fileno())


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


# ---------------------------------------------------------------------------------------------------------
# one evaluation (runs in the worker)


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def call_evaluation(evaluate: Evaluate, payload: dict) -> tuple[dict, float, str]:
    """Run ``evaluate(payload)``; an exception or a non-dict/non-JSON result becomes an "error" outcome.

    Returns ``(result, wall_s, worker)``.
    """
    start = time.perf_counter()
    try:
        result = evaluate(payload)
        if not isinstance(result, dict):
            raise TypeError(f"evaluate returned {type(result).__name__}, not a dict")
        to_json(result)  # not JSON-able: an error here rather than when storing
    except Exception as exc:  # noqa: BLE001 - an evaluation's failure is data, the study goes on
        result = {
            "outcome": "error",
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=8),
        }
    return result, time.perf_counter() - start, _worker_name()


# ---------------------------------------------------------------------------------------------------------
# progress


class _Progress:
    """A line per ~1 s on stderr: a bar, done/total, rate and ETA (or a user callback per finished task)."""

    def __init__(self, progress: bool | ProgressCallback, study: str, total: int, already: int) -> None:
        self.callback = progress if callable(progress) else None
        self.enabled = bool(progress)
        self.study, self.total, self.already = study or "study", total, already
        self.start = time.monotonic()
        self.last_print = -math.inf

    def update(self, done: int, final: bool = False) -> None:
        if self.callback is not None:
            self.callback(done, self.total)
            return
        if not self.enabled:
            return
        now = time.monotonic()
        if not final and now - self.last_print < 1.0:
            return
        self.last_print = now
        elapsed = now - self.start
        new = done - self.already
        rate = new / elapsed if elapsed > 0 else 0.0
        left = self.total - done
        eta = f"{left / rate:.0f} s" if rate > 0 else "?"
        width = 24
        filled = int(width * done / self.total) if self.total else width
        sys.stderr.write(
            f"{self.study}: [{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} "
            f"({self.already} stored before) {rate:.2f}/s ETA {eta} elapsed {elapsed:.0f} s\n"
        )
        sys.stderr.flush()


# ---------------------------------------------------------------------------------------------------------
# executors: each yields (task, result, wall_s, worker) as tasks finish


def _run_in_process(evaluate: Evaluate, tasks: Sequence[Task]) -> Iterator[tuple[Task, dict, float, str]]:
    for task in tasks:
        yield (task, *call_evaluation(evaluate, task.payload))


def _run_local_pool(evaluate: Evaluate, tasks: Sequence[Task], workers: int) -> Iterator[tuple[Task, dict, float, str]]:
    # forkserver: workers start from a clean process, not a fork of a parent that may hold threads (Dask, BLAS);
    # the server preloads the physics core and the evaluation's module once, so workers fork with them imported
    context = multiprocessing.get_context("forkserver")
    preload = ["numpy", "walker_sim.simulation"]
    if getattr(evaluate, "__module__", "__main__") not in ("__main__", None):
        preload.append(evaluate.__module__)
    context.set_forkserver_preload(preload)
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=context)
    futures = {pool.submit(call_evaluation, evaluate, t.payload): t for t in tasks}
    try:
        for future in cf.as_completed(futures):
            try:
                yield (futures[future], *future.result())
            except cf.process.BrokenProcessPool as exc:
                raise StudyRunError(
                    f"a worker process died ({exc}); the finished evaluations are stored: run the study again to resume"
                ) from exc
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run_dask(evaluate: Evaluate, tasks: Sequence[Task], scheduler: Any) -> Iterator[tuple[Task, dict, float, str]]:
    try:
        import distributed
    except ImportError as exc:
        raise StudyRunError("a Dask scheduler was given but dask.distributed is not installed") from exc
    own_client = isinstance(scheduler, str)
    if own_client:
        try:
            client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise StudyRunError(f"cannot connect to the Dask scheduler {scheduler}: {exc}") from exc
    else:
        client = scheduler
    futures = {client.submit(call_evaluation, evaluate, t.payload, pure=False): t for t in tasks}
    try:
        for future in distributed.as_completed(futures):
            task = futures[future]
            try:
                result: tuple[dict, float, str] = future.result()  # call_evaluation's
                yield (task, *result)
            except Exception as exc:  # noqa: BLE001 - a lost worker: not stored, the resume retries it
                yield task, {"outcome": "error", "error": f"{type(exc).__name__}: {exc}", "stored": False}, math.nan, ""
    finally:
        client.cancel(list(futures))
        if own_client:
            client.close()


# ---------------------------------------------------------------------------------------------------------


def run_study(
    evaluate: Evaluate,
    tasks: Sequence[Task],
    store: str | Path,
    *,
    scheduler: Any = None,
    workers: int | None = None,
    progress: bool | ProgressCallback = True,
    study: str = "",
    version: int = 1,
) -> dict[str, dict]:
    """Run evaluate(task.payload) for every task not yet in `store`; return {key: result} for all tasks.

    ``evaluate`` is a picklable module-level function returning a JSON-able dict; it enforces its own
    simulated-time and wall-time limits (from the payload). An exception in it is stored as
    ``{"outcome": "error", "error": ...}`` and the study goes on. ``scheduler``: None (local process pool of
    ``workers`` processes, default all cores; 1 = in this process), a Dask scheduler address
    ``"tcp://host:8786"`` or a ``distributed.Client``. ``workers`` is ignored with a Dask scheduler.
    ``progress``: True = a line per ~1 s on stderr, False = quiet, a callable gets (done, total).
    Raises StudyStoreError for a store of another study/version/format or a key whose payload changed.
    """
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})[:5]
        raise ValueError(f"task keys must be unique within a study; repeated: {dup}")
    digests: dict[str, str] = {}
    for t in tasks:
        try:
            digests[t.key] = payload_sha1(t.payload)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"task {t.key!r}: payload is not JSON-able: {exc}") from exc
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")

    path = Path(store)
    header, stored = read_store(path)
    if header is not None:
        _check_header(path, header, study, version)
    for key, rec in stored.items():
        if key in digests and rec.payload_sha1 != digests[key]:
            raise StudyStoreError(
                f"{path}: task {key!r} is stored with another payload (sha1 {rec.payload_sha1[:10]} "
                f"vs {digests[key][:10]}): the study's settings changed; use another store"
            )

    results: dict[str, dict] = {k: stored[k].result for k in keys if k in stored}
    pending = [t for t in tasks if t.key not in stored]
    meter = _Progress(progress, study, len(tasks), len(results))
    fh = _open_for_append(path, header is None, study, version)
    try:
        if not pending:
            meter.update(len(results), final=True)
            return {k: results[k] for k in keys}
        if scheduler is not None:
            finished = _run_dask(evaluate, pending, scheduler)
        else:
            n = workers or os.cpu_count() or 1
            finished = (
                _run_in_process(evaluate, pending)
                if n == 1 or len(pending) == 1
                else _run_local_pool(evaluate, pending, min(n, len(pending)))
            )
        for task, result, wall_s, worker in finished:
            results[task.key] = result
            if result.get("stored") is not False:
                fh.write(
                    to_json(
                        {
                            "key": task.key,
                            "payload_sha1": digests[task.key],
                            "result": result,
                            "wall_s": wall_s,
                            "worker": worker,
                            "finished": _now(),
                        }
                    )
                    + "\n"
                )
                _sync(fh)
            meter.update(len(results))
        meter.update(len(results), final=True)
    finally:
        fh.close()
    return {k: results[k] for k in keys}


# ---------------------------------------------------------------------------------------------------------
# export


def flatten_result(result: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts as ``a.b`` columns; lists of up to 12 scalars as ``a[0]``...; longer lists are left out."""
    row: dict[str, Any] = {}
    for name, value in result.items():
        col = f"{prefix}{name}"
        if isinstance(value, Mapping):
            row.update(flatten_result(value, col + "."))
        elif isinstance(value, (list, tuple, np.ndarray)):
            if len(value) <= 12 and all(not isinstance(v, (list, tuple, dict)) for v in value):
                row.update({f"{col}[{i}]": v for i, v in enumerate(value)})
        elif col != "traceback":
            row[col] = value
    return row


def write_results(
    results: Mapping[str, Mapping[str, Any]],
    json_path: str | Path,
    csv_path: str | Path | None = None,
    extra: Mapping[str, Any] | None = None,
) -> None:
    """Write ``{key: result}`` as JSON (``{"results": ..., **extra}``) and optionally a flat CSV (one row/key)."""
    json_path = Path(json_path)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    document = dict(extra or {})
    document["results"] = dict(results)
    json_path.write_text(json.dumps(document, default=_json_default, indent=1) + "\n", encoding="utf-8")
    if csv_path is None:
        return
    rows = [{"key": k, **flatten_result(r)} for k, r in results.items()]
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns]
    with open(csv_path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
