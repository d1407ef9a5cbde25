"""A rosbag2 sqlite3 file checked row by row, and a damaged one copied into a new file as far as it can be read.

rosbag2 writers number the rows of ``messages`` 1, 2, 3, ... (SQLite's rowid; a bag's rows are never
deleted), so in a damaged file the ids that cannot be read are the lost rows, and the rows around them bound
their bag times. Damage is

* a page SQLite reports as malformed (``PRAGMA quick_check``, or a read that fails): its rows are lost;
* a file cut short (fewer pages than its header counts; opened with ``writable_schema``, which lets SQLite
  read the pages that are there): the rows of the missing pages are lost, as many as the timestamp index or
  the bag's metadata.yaml still count, else an unknown number;
* a row that does not deserialize as its topic's type, names no topic of the ``topics`` table, or lacks a
  column: that row is lost (its topic and time are known);
* fewer rows than the bag's metadata.yaml counts.

A sound file with gaps in its ids is not damaged (nothing is counted). Values that deserialize but are wrong
(a flipped bit inside a float) cannot be found: sqlite3 keeps no checksum of the data.
"""

from __future__ import annotations

import bisect
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .lost_spans import LostSpan
from .typestore import register_bag_types, walker_typestore

BATCH = 1000  # rows per range query; a range that fails is read one row at a time
IDLE_BATCHES = 4  # past the last id known, reading stops after this many batches without a row
_RANGE = "SELECT id, topic_id, timestamp, data FROM messages WHERE id BETWEEN ? AND ? ORDER BY id"
_ONE = "SELECT id, topic_id, timestamp, data FROM messages WHERE id = ?"
_INDEX = "SELECT id, timestamp FROM messages INDEXED BY timestamp_idx WHERE timestamp >= -9223372036854775808"
SMALL_TABLES = ("schema", "metadata", "topics", "message_definitions")


@dataclass
class Expected:
    """What the bag's metadata.yaml counts: messages in all, per topic, and the last bag time (ns)."""

    total: int
    topics: dict[str, int] = field(default_factory=dict)
    end_ns: int | None = None

    @classmethod
    def from_info(cls, info: Any) -> Expected | None:
        """From ``rosbag2_bagfile_information`` (a mapping), None when it holds no usable counts."""
        try:
            topics = {
                str(e["topic_metadata"]["name"]): int(e["message_count"])
                for e in info.get("topics_with_message_count") or []
            }
            total = int(info["message_count"])
            start = int(info["starting_time"]["nanoseconds_since_epoch"])
            end = start + int(info["duration"]["nanoseconds"]) if total else None
        except (AttributeError, KeyError, TypeError, ValueError):
            return None
        return cls(total, topics, end)


@dataclass
class _Run:
    """Consecutive ids left out: unreadable (topic unknown) or readable but invalid (topic and time known)."""

    first: int
    last: int
    before_ns: int | None  # bag time of the row written right before
    causes: list[str]
    unknown: int = 0  # rows whose topic is unknown
    topics: dict[str, int] = field(default_factory=dict)
    known_ns: list[int] = field(default_factory=list)  # bag times of the rows known (invalid rows, the index)
    after_ns: int | None = None
    count_known: bool = True

    def add_cause(self, cause: str) -> None:
        if cause not in self.causes:
            self.causes.append(cause)


@dataclass
class Inspection:
    """What :func:`inspect` found. ``problems`` empty: the file is sound."""

    path: Path
    problems: list[str] = field(default_factory=list)
    spans: list[LostSpan] = field(default_factory=list)
    rows: int = 0  # rows that are kept
    bad_ids: set[int] = field(default_factory=set)  # readable rows that are left out
    last_id: int = 0  # the last id that was read

    @property
    def damaged(self) -> bool:
        return bool(self.problems)


def connect(f: Path, readonly: bool = True) -> sqlite3.Connection:
    """A connection that reads a file cut short, too (``writable_schema``: SQLite then trusts the file's size
    rather than the page count of its header). ``readonly=False`` rolls back a hot journal when it opens."""
    con = sqlite3.connect(f"file:{f}?mode=ro" if readonly else str(f), uri=readonly)
    con.execute("PRAGMA writable_schema=ON")
    return con


def _header(f: Path) -> bytes:
    with open(f, "rb") as fh:
        head = fh.read(100)
    return head if len(head) == 100 and head.startswith(b"SQLite format 3\x00") else b""


def page_size(f: Path) -> int:
    """The file's page size in bytes (its header), 0 when the header cannot be read."""
    head = _header(f)
    page = int.from_bytes(head[16:18], "big") if head else 0
    return 65536 if page == 1 else page


def header_pages(f: Path) -> tuple[int, int]:
    """(pages the header counts, whole pages in the file); (0, 0) when the header cannot be read."""
    head, page = _header(f), page_size(f)
    if not head or not page:
        return 0, 0
    return int.from_bytes(head[28:32], "big"), f.stat().st_size // page


def _rows(con: sqlite3.Connection, top: int, errors: list[str]) -> Iterator[tuple[Any, ...]]:
    """Every readable row in id order: ranges of :data:`BATCH` ids, one id at a time where a range fails;
    past ``top`` (the last id known) until :data:`IDLE_BATCHES` batches in a row hold nothing."""
    lo, idle = 1, 0
    while idle < IDLE_BATCHES:
        hi = lo + BATCH - 1
        try:
            rows = con.execute(_RANGE, (lo, hi)).fetchall()
        except sqlite3.DatabaseError as exc:
            errors.append(str(exc))
            rows = []
            for i in range(lo, hi + 1):
                try:
                    rows += con.execute(_ONE, (i,)).fetchall()
                except sqlite3.DatabaseError:
                    pass
        yield from rows
        if rows:
            top = max(top, int(rows[-1][0] or 0))
        if hi >= top:
            idle = 0 if rows else idle + 1
        lo = hi + 1


def _try(con: sqlite3.Connection, sql: str) -> list[tuple[Any, ...]] | None:
    try:
        return con.execute(sql).fetchall()
    except sqlite3.DatabaseError:
        return None


def _topics(con: sqlite3.Connection, f: Path) -> dict[int, tuple[str, str]]:
    """topic id -> (name, type); BagError (from repair's caller) when the table cannot be read."""
    from .storage import BagError

    rows = _try(con, "SELECT id, name, type FROM topics")
    if rows is None:
        raise BagError(f, "the topics table is unreadable: the messages' topics cannot be told, nothing to salvage")
    return {int(tid): (str(name), str(typ)) for tid, name, typ in rows}


def _store(con: sqlite3.Connection) -> Any:
    """The walker typestore plus the message definitions stored in the file (where readable)."""

    class _Def:
        def __init__(self, msgtype: str, text: str) -> None:
            self.msgtype = msgtype
            self.msgdef = type("D", (), {"data": text, "format": type("F", (), {"name": "MSG"})()})()

    store = walker_typestore()
    defs = _try(
        con, "SELECT topic_type, encoded_message_definition FROM message_definitions WHERE encoding = 'ros2msg'"
    )
    register_bag_types(store, [_Def(t, text) for t, text in defs or [] if text])
    return store


def _invalid(row: tuple[Any, ...], topics: dict[int, tuple[str, str]], store: Any) -> str:
    """Why a readable row cannot be kept ("" when it can)."""
    _rid, tid, stamp, data = row
    if tid not in topics:
        return f"topic id {tid} is not in the topics table"
    if not isinstance(stamp, int) or not isinstance(data, bytes):
        return "a column is missing or of the wrong type"
    msgtype = topics[tid][1]
    if msgtype in store.fielddefs:
        try:
            store.deserialize_cdr(data, msgtype)
        except Exception:  # noqa: BLE001 - any failure: the bytes are not a message of this type
            return f"does not deserialize as {msgtype}"
    return ""


def inspect(con: sqlite3.Connection, f: Path, expected: Expected | None = None) -> Inspection:
    """Read every row of ``messages`` once (and deserialize it): what is damaged, and what is lost."""
    result = Inspection(f)
    quick = _try(con, "PRAGMA quick_check")
    if quick is None or [r[0] for r in quick] != ["ok"]:
        first = "unreadable" if quick is None else str(quick[0][0]).splitlines()[-1]
        result.problems.append(f"malformed database (quick_check: {first})")
    counted, present = header_pages(f)
    if counted > present:
        result.problems.append(f"the file is cut short: {present} of its {counted} pages")
    topics = _topics(con, f)
    store = _store(con)
    top_rows = _try(con, "SELECT MAX(id) FROM messages")
    top = int(top_rows[0][0] or 0) if top_rows else 0
    errors: list[str] = []
    runs: list[_Run] = []
    last_id, last_ns = 0, None
    kept: dict[str, int] = {}

    def extend(first: int, last: int, cause: str) -> _Run:
        """The run that ids ``first..last`` join (the open one when it ends right before ``first``)."""
        if not runs or runs[-1].last != first - 1 or runs[-1].after_ns is not None:
            runs.append(_Run(first, last, last_ns, []))
        runs[-1].last = last
        runs[-1].add_cause(cause)
        return runs[-1]

    for row in _rows(con, max(top, expected.total if expected else 0), errors):
        rid = int(row[0])
        if rid <= last_id:
            continue
        if rid > last_id + 1:  # ids that could not be read
            run = extend(last_id + 1, rid - 1, "unreadable rows" + (f" ({errors[-1]})" if errors else ""))
            run.unknown += rid - 1 - last_id
        why = _invalid(row, topics, store)
        if why:
            run = extend(rid, rid, why)
            result.bad_ids.add(rid)
            name = topics.get(row[1], ("", ""))[0]
            if name:
                run.topics[name] = run.topics.get(name, 0) + 1
            else:
                run.unknown += 1
            if isinstance(row[2], int):
                run.known_ns.append(row[2])
        else:
            if runs and runs[-1].after_ns is None and runs[-1].last == rid - 1:
                runs[-1].after_ns = row[2]
            name = topics[row[1]][0]
            kept[name] = kept.get(name, 0) + 1
            result.rows += 1
            last_ns = row[2]
        last_id = rid
    result.last_id = last_id
    if errors and not any(p.startswith("malformed") for p in result.problems):
        result.problems.append(f"malformed database ({errors[0]})")
    if result.bad_ids:
        result.problems.append(f"{len(result.bad_ids)} row(s) that cannot be read as messages")
    # the timestamp index (its own pages): the times of the rows that are unreadable, and how far the ids go
    index_top, index_complete, index_ns = 0, False, {}
    firsts = [r.first for r in runs]
    try:
        for rid, stamp in con.execute(_INDEX):
            index_top = max(index_top, rid)
            k = bisect.bisect_right(firsts, rid) - 1
            if rid > last_id or (k >= 0 and rid <= runs[k].last and rid not in result.bad_ids):
                index_ns[rid] = stamp
        index_complete = True
    except sqlite3.DatabaseError:
        pass
    for k, rid in sorted((bisect.bisect_right(firsts, rid) - 1, rid) for rid in index_ns if rid <= last_id):
        if k >= 0:
            runs[k].known_ns.append(index_ns[rid])
    end = max(top, index_top, expected.total if expected is not None else 0)
    if end > last_id:
        where = "on the pages past the end of the file" if counted > present else "unreadable"
        run = _Run(last_id + 1, end, last_ns, [f"the last rows: {where}"], unknown=end - last_id)
        run.known_ns = [t for rid, t in index_ns.items() if rid > last_id]
        run.count_known = index_complete or bool(top_rows) or (expected is not None and expected.total >= end)
        runs.append(run)
        how_many = f"{end - last_id}" if run.count_known else "an unknown number of"
        result.problems.append(f"{how_many} row(s) after id {last_id} {where}")
    elif counted > present:  # cut short, and nothing tells how many rows the missing pages held
        run = _Run(last_id + 1, last_id, last_ns, ["the last rows: on the pages past the end of the file"])
        run.count_known = False
        runs.append(run)
    if result.damaged:  # (a sound file with gaps in its ids lost nothing)
        _attribute(runs, expected, kept)
        result.spans = [_span(f, run) for run in runs]
    return result


def _attribute(runs: list[_Run], expected: Expected | None, kept: dict[str, int]) -> None:
    """The topics of the unreadable rows, where metadata.yaml's counts tell them: the one run with rows of
    unknown topic gets what the topics lack."""
    vague = [r for r in runs if r.unknown and r.count_known]
    if expected is None or len(vague) != 1 or any(r.unknown and not r.count_known for r in runs):
        return
    known = {t: kept.get(t, 0) + sum(r.topics.get(t, 0) for r in runs) for t in expected.topics}
    lack = {t: n - known[t] for t, n in expected.topics.items() if n > known[t]}
    if sum(lack.values()) == vague[0].unknown and all(n >= known[t] for t, n in expected.topics.items()):
        for t, n in lack.items():
            vague[0].topics[t] = vague[0].topics.get(t, 0) + n
        vague[0].unknown = 0


def _span(f: Path, run: _Run) -> LostSpan:
    n = run.last - run.first + 1
    where = (
        f"{f}: rows {run.first}..{run.last} left out" if run.count_known else f"{f}: rows after {run.first - 1} lost"
    )
    span = LostSpan(where, "; ".join(run.causes), n if run.count_known else None, dict(run.topics))
    if run.count_known and len(run.known_ns) == n and n > 0:
        span.from_ns, span.to_ns = min(run.known_ns), max(run.known_ns)
    else:
        span.times = "bounds"
        span.from_ns, span.to_ns = run.before_ns, run.after_ns
    return span


def copy_rows(con: sqlite3.Connection, src: Path, dst: Path, inspection: Inspection) -> int:
    """A new file ``dst`` with the schema, the small tables and every row :func:`inspect` kept, renumbered
    1, 2, 3, ... in their order (so that the repaired file has no gaps). Returns the rows written."""
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

    out = sqlite3.connect(str(dst))
    try:
        schema = _try(con, "SELECT name, sql FROM sqlite_master WHERE type IN ('table','index') AND sql IS NOT NULL")
        if schema and {"messages", "topics"} <= {name for name, _ in schema}:
            for _, sql in schema:
                out.execute(sql)
        else:
            out.executescript(Sqlite3Writer.SQLITE_SCHEMA)
        for table in SMALL_TABLES:
            rows = _try(con, f"SELECT * FROM {table}")
            if rows:
                out.executemany(f"INSERT OR IGNORE INTO {table} VALUES ({','.join('?' * len(rows[0]))})", rows)
        columns = {r[1] for r in out.execute("PRAGMA table_info(topics)")}
        has_schema = _try(out, "SELECT COUNT(*) FROM schema")
        if has_schema == [(0,)] and "type_description_hash" in columns:  # its row was lost: readers need it
            out.execute("INSERT INTO schema (schema_version, ros_distro) VALUES (4, 'rosbags')")
        topics = _topics(con, src)
        written = 0
        for rid, tid, stamp, data in _rows(con, inspection.last_id, []):
            if rid > inspection.last_id or rid in inspection.bad_ids or tid not in topics:
                continue
            if not isinstance(stamp, int) or not isinstance(data, bytes):
                continue
            written += 1
            out.execute(
                "INSERT INTO messages (id, topic_id, timestamp, data) VALUES (?,?,?,?)", (written, tid, stamp, data)
            )
        out.commit()
    finally:
        out.close()
    return written


def set_metadata(f: Path, text: str, version: int = 9) -> None:
    """The file's own copy of the bag's metadata (table ``metadata``, where the file has one): one row."""
    con = sqlite3.connect(str(f))
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "metadata" in tables:
            con.execute("DELETE FROM metadata")
            con.execute("INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)", (version, text))
            con.commit()
    finally:
        con.close()
