"""Storage back-end: a rosbag2 sqlite3 file read directly (no usable ``metadata.yaml``, or a hot journal).

A hot journal (the writer died inside a transaction) must be rolled back before reading, which needs write
access: that is done on a temporary copy, the bag is left as it is.
"""

from __future__ import annotations

import logging
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rosbags.rosbag2.metadata import parse_qos

from .storage import BagError, BagMessage, Storage, TopicInfo, load_yaml, normalize_type

log = logging.getLogger("walker_daq.bags")


JOURNAL_MAGIC = bytes.fromhex("d9d505f920a163d7")  # a rollback journal's header, written once it is synced


def hot_journal(f: Path) -> bool:
    """Whether ``f`` has a hot journal: a transaction that changed the file and must be rolled back. (A journal
    whose header is not written yet changed nothing: SQLite ignores it.)"""
    journal = f.with_name(f.name + "-journal")
    try:
        with open(journal, "rb") as fh:
            return fh.read(8) == JOURNAL_MAGIC
    except OSError:
        return False


def _custom_data(con: sqlite3.Connection) -> dict[str, str]:
    out: dict[str, str] = {}
    try:
        for (text,) in con.execute("SELECT metadata FROM metadata"):
            try:
                out.update((load_yaml(text) or {}).get("custom_data") or {})
            except Exception:  # noqa: BLE001 - a damaged copy: the next row, or nothing
                pass
    except sqlite3.DatabaseError:
        pass
    return out


def file_custom_data(f: Path) -> dict[str, str]:
    """custom_data of the file's own copy of the bag's metadata (table ``metadata``; {} when it has none)."""
    try:
        con = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
    except sqlite3.DatabaseError:
        return {}
    try:
        return _custom_data(con)
    finally:
        con.close()


class Sqlite3Storage(Storage):
    def __init__(self, f: Path, warnings: list[str]):
        super().__init__(warnings)
        self.storage = "sqlite3"
        self.storage_files = [f]
        self.db = f
        self.ids: dict[str, list[int]] = {}  # bag topic -> topic ids
        self._tmp: Any = None
        journal = f.with_name(f.name + "-journal")
        if hot_journal(f):
            f = self.db = self._rolled_back_copy(f, journal)
        try:
            con = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
            con.execute("PRAGMA writable_schema=ON")  # a file cut short: read the pages that are there
            try:
                self._describe(f, con)
            finally:
                con.close()
        except sqlite3.DatabaseError as exc:
            raise BagError(f, f"not a readable sqlite3 database ({exc})") from None

    def _rolled_back_copy(self, f: Path, journal: Path) -> Path:
        import shutil
        import tempfile

        self._tmp = tempfile.TemporaryDirectory(prefix="walker_bag_")
        copy = Path(self._tmp.name) / f.name
        shutil.copy2(f, copy)
        shutil.copy2(journal, copy.with_name(copy.name + "-journal"))
        sqlite3.connect(str(copy)).execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
        self.warnings.append(
            f"{f}: unfinished transaction (hot journal): reading the committed data; "
            "`walker-bag repair` makes the roll-back permanent"
        )
        return copy

    def _describe(self, f: Path, con: sqlite3.Connection) -> None:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"topics", "messages"} <= tables:
            raise BagError(f, "not a rosbag2 sqlite3 file (no topics/messages tables)")
        cols = [r[1] for r in con.execute("PRAGMA table_info(topics)")]
        defs: dict[str, tuple[str, str, str]] = {}
        if "message_definitions" in tables:
            for typ, enc, text, digest in con.execute(
                "SELECT topic_type, encoding, encoded_message_definition, type_description_hash "
                "FROM message_definitions"
            ):
                defs[typ] = (enc, text, digest)
        for row in con.execute("SELECT * FROM topics").fetchall():
            r = dict(zip(cols, row))
            enc, text, digest = defs.get(r["type"], ("ros2msg", "", ""))
            qos = []
            try:
                qos = parse_qos(r.get("offered_qos_profiles") or "")
            except Exception:  # noqa: BLE001
                pass
            self.topics[r["name"]] = TopicInfo(
                r["name"],
                normalize_type(r["type"]),
                0,
                qos,
                text,
                enc or "ros2msg",
                r.get("type_description_hash") or digest,
                r.get("serialization_format") or "cdr",
            )
            self.ids.setdefault(r["name"], []).append(r["id"])
        try:
            for tid, n, t0, t1 in con.execute(
                "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages GROUP BY topic_id"
            ):
                for t in self.topics.values():
                    if tid in self.ids[t.name]:
                        t.count += n
                self.start_ns = t0 if not self.message_count else min(self.start_ns, t0)
                self.end_ns = max(self.end_ns, t1)
                self.message_count += n
        except sqlite3.DatabaseError as exc:
            self.warnings.append(f"{f}: damaged database ({exc}): counts unknown; run walker-bag repair")
        if "metadata" in tables:
            self.custom_data.update(_custom_data(con))

    def messages(self, types: dict[str, str], start_ns: int | None, stop_ns: int | None) -> Iterator[BagMessage]:
        ids = {i: t for t in types for i in self.ids.get(t, [])}
        if not ids:
            return
        con = sqlite3.connect(f"file:{self.db}?mode=ro", uri=True)
        con.execute("PRAGMA writable_schema=ON")
        try:
            q = f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({','.join('?' * len(ids))})"
            args: list[Any] = list(ids)
            if start_ns is not None:
                q += " AND timestamp >= ?"
                args.append(start_ns)
            if stop_ns is not None:
                q += " AND timestamp < ?"
                args.append(stop_ns)
            try:
                for tid, t, data in con.execute(q + " ORDER BY timestamp, id", args):
                    topic = ids[tid]
                    yield BagMessage(topic, types[topic], t, bytes(data))
            except sqlite3.DatabaseError as exc:
                msg = f"{self.db}: damaged database ({exc}): the rest is skipped"
                self.warnings.append(msg)
                log.warning(msg)
        finally:
            con.close()

    def close(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
