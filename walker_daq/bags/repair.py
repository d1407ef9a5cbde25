"""``walker-bag repair``: make a bag that was not closed (SIGKILL, power loss, disk full) well-formed again.

* **mcap**: the file is scanned from the start (:mod:`walker_daq.bags.mcap_scan`); an incomplete
  last record is cut off, the message indexes of the last chunk are regenerated if they are missing,
  and a data-end record, the rosbag2 metadata record, the summary and the footer are appended
  (the equivalent of ``ros2 bag reindex`` plus mcap's ``recover``).
* **sqlite3**: the database is opened read-write, so SQLite rolls back a half-written transaction
  from its hot journal; an integrity check follows (a malformed database is copied row by row into a
  new file as far as it is readable, the original kept as ``*.db3.corrupt``).
* Then ``metadata.yaml`` is rebuilt from the storage: topics, types, QoS, RIHS01 type hashes, counts,
  times, and ``custom_data`` (the trial metadata of the ``walker/trial_metadata`` topic).

An intact bag is left untouched (``RepairReport.actions`` is empty).
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
from collections.abc import Callable
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from ruamel.yaml import YAML

from . import mcap_scan
from .metadata import CUSTOM_DATA_KEY, METADATA_TOPIC, REPAIR_KEY
from .storage import BagError
from .typestore import register_bag_types, walker_typestore

# The writer's disk-space reserve (BagWriter, released when the disk fills up); a bag that was not closed
# may still hold it, and repair removes it. Defined here, below the writer (writer -> repair, never back).
RESERVE_NAME = ".space_reserve"


@dataclass
class RepairReport:
    path: Path
    storage: str = ""
    actions: list[str] = field(default_factory=list)
    message_count: int = 0
    bytes_cut: int = 0
    lost: list[str] = field(default_factory=list)  # one line per damaged span (file, bytes, topics, time)
    messages_lost: int | None = 0  # None: damage of unknown extent
    backup: Path | None = None  # the original file, kept when it was rewritten

    @property
    def repaired(self) -> bool:
        return bool(self.actions)

    def __str__(self) -> str:
        if not self.actions:
            return f"{self.path}: intact ({self.storage}, {self.message_count} messages): nothing to repair"
        text = f"{self.path}: repaired ({self.storage}, {self.message_count} messages): " + "; ".join(self.actions)
        if self.lost:
            n = "an unknown number of" if self.messages_lost is None else str(self.messages_lost)
            text += f"\nlost {n} messages:\n" + "\n".join(f"  {line}" for line in self.lost)
        if self.backup is not None:
            text += f"\nthe original is kept as {self.backup}"
        return text


def repair_record(previous: str | None, report: RepairReport) -> str:
    """The bag's record of what repairs left out (custom_data ``walker_repair``, JSON): the earlier repairs'
    and this one's lost spans, so that a repaired bag never reads as undamaged with 0 lost."""
    try:
        record = json.loads(previous) if previous else {}
    except ValueError:
        record = {}
    spans = list(record.get("spans") or []) + list(report.lost)
    before = record.get("messages_lost", 0) if record else 0
    total = None if before is None or report.messages_lost is None else int(before) + int(report.messages_lost)
    return json.dumps(
        {"from": "a damaged bag", "repairs": int(record.get("repairs", 0)) + 1, "messages_lost": total, "spans": spans},
        sort_keys=True,
    )


def _yaml_text(data: Any) -> str:
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    out = StringIO()
    yaml.dump(data, out)
    return out.getvalue()


@dataclass
class _Topic:
    name: str
    msgtype: str
    fmt: str
    qos: list[Qos]
    digest: str
    count: int
    msgdef: str = ""


def _bag_info(
    storage: str, file_name: str, topics: list[_Topic], start: int, end: int, custom: dict[str, str]
) -> dict[str, Any]:
    count = sum(t.count for t in topics)
    duration = max(0, end - start) if count else 0
    return {
        "version": 9,
        "storage_identifier": storage,
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start if count else 0},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.msgtype,
                    "serialization_format": t.fmt,
                    "offered_qos_profiles": dump_qos_v9(t.qos),
                    "type_description_hash": t.digest,
                },
                "message_count": t.count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start if count else 0},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
        ],
        "custom_data": custom or None,
        "ros_distro": "rosbags",
    }


def _digests(topics: list[_Topic]) -> None:
    store = walker_typestore()

    class _C:
        def __init__(self, t: _Topic):
            self.msgtype = t.msgtype
            self.msgdef = type("D", (), {"data": t.msgdef, "format": type("F", (), {"name": "MSG"})()})()

    register_bag_types(store, [_C(t) for t in topics if t.msgdef])
    for t in topics:
        if not t.digest and t.msgtype in store.fielddefs:
            try:
                t.digest = store.hash_rihs01(t.msgtype)
            except Exception:  # noqa: BLE001
                pass


def _trial_json(messages: list[bytes]) -> str | None:
    if not messages:
        return None
    store = walker_typestore()
    try:
        msg: Any = store.deserialize_cdr(messages[-1], "std_msgs/msg/String")
        return msg.data
    except Exception:  # noqa: BLE001
        return None


def _intact(path: Path) -> bool:
    """metadata.yaml readable by rosbags, every mcap file with a usable summary (see _repair_mcap for the rest)."""
    try:
        with Reader(path) as r:
            _ = r.message_count
    except Exception:  # noqa: BLE001
        return False
    return all(mcap_scan.read_summary(f)[0] is not None for f in path.glob("*.mcap"))


def repair_bag(
    path: Path | str,
    *,
    quiet: bool = False,
    progress: Callable[[int, int], None] | None = None,
    dry_run: bool = False,
    output: Path | str | None = None,
) -> RepairReport:
    """Repair the bag at ``path`` (bag directory, or a single .mcap/.db3 file). See the module docstring.

    ``output``: repair a copy at this new path and leave ``path`` as it is."""
    path = Path(path)
    if not path.exists():
        raise BagError(path, "does not exist")
    if output is not None and not dry_run:
        output = Path(output)
        if output.exists():
            raise BagError(output, "exists already (repair --output writes a new bag)")
        if path.is_dir():
            shutil.copytree(path, output)
            for f in output.iterdir():  # a rosbag2 bag's files are named after its directory
                if f.suffix in (".mcap", ".db3") and f.stem == path.name:
                    f.rename(output / f"{output.name}{f.suffix}")
        else:
            shutil.copy2(path, output)
        path = output
    report = RepairReport(path)
    if path.is_dir():
        reserve = path / RESERVE_NAME
        files = sorted(f for f in path.iterdir() if f.is_file() and f.suffix in (".mcap", ".db3"))
        if not files:
            raise BagError(path, "not a rosbag2 bag (no .mcap or .db3 file)")
        if len(files) > 1:
            raise BagError(
                path,
                f"{len(files)} storage files ({', '.join(f.name for f in files)}): "
                "repair handles single-file bags only",
            )
        storage_file = files[0]
        meta_ok = (path / "metadata.yaml").is_file() and _intact(path)
        if meta_ok and not reserve.exists() and storage_file.suffix != ".mcap":
            report.storage = "sqlite3"
            with Reader(path) as r:
                report.message_count = r.message_count
            return report
        if reserve.exists() and not dry_run:
            reserve.unlink()
            report.actions.append(f"removed the stale {RESERVE_NAME}")
    else:
        if path.suffix not in (".mcap", ".db3"):
            raise BagError(path, "not a rosbag2 bag (expected a bag directory, a .mcap or a .db3 file)")
        storage_file = path
    if storage_file.suffix == ".mcap":
        _repair_mcap(
            storage_file, report, progress, dry_run, write_yaml=path.is_dir(), yaml_ok=path.is_dir() and meta_ok
        )
    else:
        _repair_sqlite(storage_file, report, dry_run, write_yaml=path.is_dir())
    return report


def _repair_mcap(
    f: Path,
    report: RepairReport,
    progress: Callable[[int, int], None] | None,
    dry_run: bool,
    write_yaml: bool,
    yaml_ok: bool = False,
) -> None:
    """Verify every chunk (as the readers do); then, as needed: rewrite the file around damage (original kept),
    or cut a crash's incomplete tail and append the summary, or only rebuild metadata.yaml."""
    report.storage = "mcap"
    size = f.stat().st_size
    try:
        s, _why = mcap_scan.read_summary(f)
        if s is None:
            s = mcap_scan.scan(f, (lambda pos: progress(pos, size)) if progress else None)
    except mcap_scan.McapError as exc:
        raise BagError(f, str(exc).split(": ", 1)[-1]) from None
    if s.profile != "ros2":
        raise BagError(f, f"mcap profile {s.profile!r} is not ros2")
    names = {cid: ch[1] for cid, ch in s.channels.items()}
    # the same verification as the readers' (mcap_scan.load_chunk): what fails here is what they skip
    damaged: list[tuple[mcap_scan.Chunk, str]] = []
    delivered: dict[int, int] = {}
    t0, t1 = 2**63 - 1, 0
    with open(f, "rb") as fh:
        for chunk in s.chunks:
            if progress:
                progress(chunk.offset, size)
            try:
                msgs = mcap_scan.load_chunk(fh, chunk, s.channels)
            except mcap_scan.ChunkDamage as exc:
                damaged.append((chunk, str(exc)))
                continue
            for t, cid, _ in msgs:
                delivered[cid] = delivered.get(cid, 0) + 1
                t0, t1 = min(t0, t), max(t1, t)
        losses = list(s.losses) + [mcap_scan.damaged_chunk_loss(fh, f, c, why) for c, why in damaged]
    for t, _off, _len, cid in s.loose:
        delivered[cid] = delivered.get(cid, 0) + 1
        t0, t1 = min(t0, t), max(t1, t)
    tail_only = all(x.end >= size and x is s.losses[-1] for x in s.losses)
    crc_bad = mcap_scan.data_crc_matches(s) is False
    rewrite = bool(damaged) or not tail_only or bool(s.duplicates) or crc_bad
    for x in losses if rewrite else []:
        report.lost.append(x.describe(names))
    counted = [x.message_count for x in losses] if rewrite else []
    report.messages_lost = None if any(c is None for c in counted) else sum(c for c in counted if c is not None)
    topics: list[_Topic] = []
    rosbag2_meta: dict[str, Any] = {}
    text = s.metadata.get("rosbag2", {}).get("serialized_metadata")
    if text:
        try:
            rosbag2_meta = YAML(typ="safe").load(text) or {}
        except Exception:  # noqa: BLE001
            rosbag2_meta = {}
    if not isinstance(rosbag2_meta, dict):
        rosbag2_meta = {}
    hashes = {
        e.get("topic_metadata", {}).get("name"): e.get("topic_metadata", {}).get("type_description_hash", "")
        for e in rosbag2_meta.get("topics_with_message_count") or []
        if isinstance(e, dict)
    }
    for cid, (sid, topic, enc, meta) in sorted(s.channels.items()):
        name, _senc, data = s.schemas.get(sid, ("", "", b""))
        try:
            qos = parse_qos(meta.get("offered_qos_profiles", "")) if meta.get("offered_qos_profiles") else []
        except Exception:  # noqa: BLE001
            qos = []
        topics.append(
            _Topic(
                topic,
                name,
                enc,
                qos,
                hashes.get(topic, "") or "",
                delivered.get(cid, 0),
                data.decode("utf-8", "replace"),
            )
        )
    _digests(topics)
    custom = dict(rosbag2_meta.get("custom_data") or {})
    meta_cids = [cid for cid, c in s.channels.items() if c[1] == "/" + METADATA_TOPIC]
    if meta_cids:
        trial = _trial_json([d for _, _, d in mcap_scan.iter_messages(s, meta_cids)])
        if trial:
            custom[CUSTOM_DATA_KEY] = trial
    report.message_count = sum(delivered.values())
    if rewrite and losses:
        custom[REPAIR_KEY] = repair_record(custom.get(REPAIR_KEY), report)
    info = _bag_info(
        "mcap", f.name, topics, t0 if report.message_count else 0, t1 if report.message_count else 0, custom
    )
    meta_records = {
        **{k: v for k, v in s.metadata.items() if k != "rosbag2"},
        "rosbag2": {"serialized_metadata": _yaml_text(info).strip()},
    }
    if rewrite:
        what = [
            f"{len(damaged)} damaged chunk(s)" if damaged else "",
            f"{len([x for x in s.losses if x.end < size or x is not s.losses[-1]])} unreadable span(s)"
            if not tail_only
            else "",
            f"{len(s.duplicates)} repeated chunk(s)" if s.duplicates else "",
            "a data section CRC mismatch" if crc_bad else "",
        ]
        found = ", ".join(w for w in what if w)
        backup = f.with_name(f.name + ".damaged")
        if not dry_run:
            tmp = f.with_name(f.name + ".salvage")
            if tmp.exists():
                tmp.unlink()
            written, _dropped = mcap_scan.write_salvaged(
                s, tmp, meta_records, (lambda pos: progress(pos, size)) if progress else None
            )
            report.message_count = written
            n = 1
            while backup.exists():
                backup, n = f.with_name(f"{f.name}.damaged.{n}"), n + 1
            os.replace(f, backup)
            os.replace(tmp, f)
            report.backup = backup
        report.actions.append(
            f"found {found}: wrote {f.name} anew from the {len(s.chunks) - len(damaged)} good "
            f"chunks ({report.message_count} messages)"
        )
    elif not s.complete or s.problem or not yaml_ok and mcap_scan.read_summary(f)[0] is None:
        lost = s.size - s.good_end
        if s.problem:
            report.actions.append(f"{s.problem}: cut {lost} bytes")
            if lost and not dry_run:  # keep the bytes cut (a half-written record) next to the bag
                with open(f, "rb") as src, open(f.with_name(f.name + ".cut"), "wb") as dst:
                    src.seek(s.good_end)
                    shutil.copyfileobj(src, dst)
                report.backup = f.with_name(f.name + ".cut")
        if not dry_run:
            report.bytes_cut = mcap_scan.write_summary(s, meta_records)
        else:
            report.bytes_cut = lost
        report.actions.append(
            f"rebuilt the mcap summary of {f.name} ({len(s.chunks)} chunks, {s.message_count} messages)"
        )
    if write_yaml and (report.actions or not yaml_ok):
        if not dry_run:
            _write_yaml(f.parent, info)
        report.actions.append("rebuilt metadata.yaml")


def _write_yaml(bag_dir: Path, info: dict[str, Any]) -> None:
    tmp = bag_dir / "metadata.yaml.tmp"
    tmp.write_text(_yaml_text({"rosbag2_bagfile_information": info}), encoding="utf-8")
    os.replace(tmp, bag_dir / "metadata.yaml")


def _repair_sqlite(f: Path, report: RepairReport, dry_run: bool, write_yaml: bool) -> None:
    report.storage = "sqlite3"
    journal = f.with_name(f.name + "-journal")
    if journal.exists():
        report.actions.append("rolled back the unfinished transaction (hot journal)")
    try:
        con = sqlite3.connect(str(f) if not dry_run else f"file:{f}?mode=ro", uri=dry_run)
        con.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()  # (rolls back a hot journal)
    except sqlite3.DatabaseError as exc:
        raise BagError(f, f"not a readable sqlite3 database ({exc})") from None
    try:
        ok = con.execute("PRAGMA quick_check").fetchone()[0] == "ok"
    except sqlite3.DatabaseError:
        ok = False
    if not ok:
        con.close()
        if dry_run:
            report.actions.append("the database is malformed: would copy the readable rows into a new file")
            return
        _salvage_sqlite(f, report)
        con = sqlite3.connect(str(f))
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"topics", "messages"} <= tables:
            raise BagError(f, "not a rosbag2 sqlite3 file (no topics/messages tables)")
        cols = [r[1] for r in con.execute("PRAGMA table_info(topics)")]
        defs = {}
        if "message_definitions" in tables:
            defs = {
                typ: (text, digest)
                for typ, text, digest in con.execute(
                    "SELECT topic_type, encoded_message_definition, type_description_hash FROM message_definitions"
                )
            }
        stats = {
            tid: (n, t0, t1)
            for tid, n, t0, t1 in con.execute(
                "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages GROUP BY topic_id"
            )
        }
        topics = []
        ids = {}
        for row in con.execute("SELECT * FROM topics ORDER BY id"):
            r = dict(zip(cols, row))
            text, digest = defs.get(r["type"], ("", ""))
            try:
                qos = parse_qos(r.get("offered_qos_profiles") or "")
            except Exception:  # noqa: BLE001
                qos = []
            topics.append(
                _Topic(
                    r["name"],
                    r["type"],
                    r.get("serialization_format") or "cdr",
                    qos,
                    r.get("type_description_hash") or digest or "",
                    stats.get(r["id"], (0,))[0],
                    text,
                )
            )
            ids[r["name"]] = r["id"]
        _digests(topics)
        starts = [v[1] for v in stats.values() if v[0]]
        ends = [v[2] for v in stats.values() if v[0]]
        custom: dict[str, str] = {}
        if "metadata" in tables:
            for (text,) in con.execute("SELECT metadata FROM metadata"):
                try:
                    custom.update((YAML(typ="safe").load(text) or {}).get("custom_data") or {})
                except Exception:  # noqa: BLE001
                    pass
        if "/" + METADATA_TOPIC in ids:
            rows = con.execute(
                "SELECT data FROM messages WHERE topic_id = ? ORDER BY timestamp DESC, id DESC LIMIT 1",
                (ids["/" + METADATA_TOPIC],),
            ).fetchall()
            trial = _trial_json([bytes(r[0]) for r in rows])
            if trial:
                custom[CUSTOM_DATA_KEY] = trial
    finally:
        con.close()
    report.message_count = sum(t.count for t in topics)
    if write_yaml:
        info = _bag_info("sqlite3", f.name, topics, min(starts) if starts else 0, max(ends) if ends else 0, custom)
        if not dry_run:
            _write_yaml(f.parent, info)
        report.actions.append("rebuilt metadata.yaml")


def _salvage_sqlite(f: Path, report: RepairReport) -> None:
    """Copy what can be read of a malformed database into a fresh one; keep the original."""
    corrupt = f.with_name(f.name + ".corrupt")
    shutil.move(str(f), str(corrupt))
    src = sqlite3.connect(str(corrupt))
    dst = sqlite3.connect(str(f))
    copied = 0
    try:
        for (sql,) in src.execute("SELECT sql FROM sqlite_master WHERE type IN ('table','index') AND sql IS NOT NULL"):
            dst.execute(sql)
        for table in ("schema", "metadata", "topics", "message_definitions"):
            try:
                rows = src.execute(f"SELECT * FROM {table}").fetchall()
            except sqlite3.DatabaseError:
                continue
            if rows:
                dst.executemany(f"INSERT INTO {table} VALUES ({','.join('?' * len(rows[0]))})", rows)
        # the rows of the messages table, as far as they can be read: rowid ranges (one row at a time
        # where a range fails), then a pass through the timestamp index for rows the table pages lost
        ins = "INSERT OR IGNORE INTO messages (id, topic_id, timestamp, data) VALUES (?,?,?,?)"
        top = 0
        for q in ("SELECT MAX(id) FROM messages", "SELECT id FROM messages ORDER BY timestamp DESC LIMIT 1"):
            try:
                top = max(top, src.execute(q).fetchone()[0] or 0)
            except sqlite3.DatabaseError:
                pass
        batch = 2000
        for lo in range(1, top + 1, batch):
            try:
                rows = src.execute(
                    "SELECT id, topic_id, timestamp, data FROM messages WHERE id BETWEEN ? AND ?", (lo, lo + batch - 1)
                ).fetchall()
            except sqlite3.DatabaseError:
                rows = []
                for i in range(lo, lo + batch):
                    try:
                        rows += src.execute(
                            "SELECT id, topic_id, timestamp, data FROM messages WHERE id = ?", (i,)
                        ).fetchall()
                    except sqlite3.DatabaseError:
                        continue
            dst.executemany(ins, rows)
        try:
            for row in src.execute("SELECT id, topic_id, timestamp, data FROM messages ORDER BY timestamp"):
                dst.execute(ins, row)
        except sqlite3.DatabaseError:
            pass
        copied = dst.execute("SELECT COUNT(*) FROM messages").fetchone()[0]
        dst.commit()
    finally:
        src.close()
        dst.close()
    report.actions.append(
        f"malformed database: copied {copied} readable messages into a new {f.name} (original kept as {corrupt.name})"
    )
