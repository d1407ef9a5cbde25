"""``walker-bag repair``: make a bag that was not closed (SIGKILL, power loss, disk full) well-formed again.

* **mcap**: the file is scanned from the start (:mod:`walker_daq.bags.mcap_scan`); an incomplete
  last record is cut off, the message indexes of the last chunk are regenerated if they are missing,
  and a data-end record, the rosbag2 metadata record, the summary and the footer are appended
  (the equivalent of ``ros2 bag reindex`` plus mcap's ``recover``).
* **sqlite3**: the database is opened read-write, so SQLite rolls back a half-written transaction
  from its hot journal; then every row is read and deserialized (:mod:`.sqlite_salvage`): a damaged file
  is written anew from its good rows, the original kept as ``*.db3.corrupt``.
* Then ``metadata.yaml`` is rebuilt from the storage: topics, types, QoS, RIHS01 type hashes, counts,
  times, and ``custom_data`` (the old metadata.yaml's, the trial metadata of the ``walker/trial_metadata``
  topic, and the record of what this and earlier repairs left out, :mod:`.lost_spans`).

An intact bag is left untouched (``RepairReport.actions`` is empty).
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from io import StringIO
from operator import attrgetter
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from ruamel.yaml import YAML

from . import mcap_scan, sqlite_salvage
from .lost_spans import LostSpan, merged_record, total_lost
from .metadata import CUSTOM_DATA_KEY, METADATA_TOPIC, REPAIR_KEY
from .storage import BagError
from .storage_sqlite3 import hot_journal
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
    spans: list[LostSpan] = field(default_factory=list)  # what this repair left out (the bag's record gets them)
    backup: Path | None = None  # the original file, kept when it was rewritten

    @property
    def repaired(self) -> bool:
        return bool(self.actions)

    @property
    def lost(self) -> list[str]:
        """One line per lost span: where, why, messages per topic, time span."""
        return [s.text() for s in self.spans]

    @property
    def messages_lost(self) -> int | None:
        """Messages this repair left out (None: damage of unknown extent)."""
        return total_lost(self.spans)

    def __str__(self) -> str:
        if not self.actions:
            return f"{self.path}: intact ({self.storage}, {self.message_count} messages): nothing to repair"
        text = f"{self.path}: repaired ({self.storage}, {self.message_count} messages): " + "; ".join(self.actions)
        if self.spans:
            n = "an unknown number of" if self.messages_lost is None else str(self.messages_lost)
            text += f"\nlost {n} messages:\n" + "\n".join(f"  {line}" for line in self.lost)
        if self.backup is not None:
            text += f"\nthe original is kept as {self.backup}"
        return text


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
        previous = _previous_info(path)
        if reserve.exists() and not dry_run:
            reserve.unlink()
            report.actions.append(f"removed the stale {RESERVE_NAME}")
    else:
        if path.suffix not in (".mcap", ".db3"):
            raise BagError(path, "not a rosbag2 bag (expected a bag directory, a .mcap or a .db3 file)")
        storage_file, meta_ok, previous = path, False, {}
    if storage_file.suffix == ".mcap":
        _repair_mcap(
            storage_file,
            report,
            progress,
            dry_run,
            write_yaml=path.is_dir(),
            yaml_ok=path.is_dir() and meta_ok,
            previous=previous,
        )
    else:
        _repair_sqlite(storage_file, report, dry_run, write_yaml=path.is_dir(), yaml_ok=meta_ok, previous=previous)
    return report


def _previous_info(bag_dir: Path) -> dict[str, Any]:
    """The bag's metadata.yaml as it is before the repair (``rosbag2_bagfile_information``; {} if unreadable):
    its counts say what a damaged file lost, its custom_data is kept."""
    try:
        info = (YAML(typ="safe").load((bag_dir / "metadata.yaml").read_text(encoding="utf-8")) or {}).get(
            "rosbag2_bagfile_information"
        )
    except Exception:  # noqa: BLE001 - missing or damaged: nothing to go by
        return {}
    return info if isinstance(info, dict) else {}


def _previous_custom(previous: dict[str, Any]) -> dict[str, str]:
    custom = previous.get("custom_data")
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def _mcap_span(loss: mcap_scan.Loss, names: dict[int, str], read: list[tuple[int, int, int]], size: int) -> LostSpan:
    """The record of one skipped span of an mcap file. Where its messages' times are unknown (the bytes are
    unreadable), the bounds: the last message read before it and the first after it; at the file's end the
    span runs on (a file cut inside a record lost what followed the cut as well)."""
    tail = loss.end >= size
    span = LostSpan(
        f"{loss.file}: bytes {loss.start}..{loss.end} skipped",
        loss.reason + ("; the file ends inside it: what followed is not in the file" if tail else ""),
        None if tail else loss.message_count,
        {names.get(c, f"channel {c}"): n for c, n in (loss.counts or {}).items() if n},
    )
    if loss.start_time is not None and loss.end_time is not None and not tail:
        span.from_ns, span.to_ns = loss.start_time, loss.end_time
    else:
        span.times = "bounds"
        span.from_ns = max((last for off, _first, last in read if off < loss.start), default=None)
        span.to_ns = None if tail else min((first for off, first, _last in read if off >= loss.end), default=None)
    return span


def _repair_mcap(
    f: Path,
    report: RepairReport,
    progress: Callable[[int, int], None] | None,
    dry_run: bool,
    write_yaml: bool,
    yaml_ok: bool = False,
    previous: dict[str, Any] | None = None,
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
    read: list[tuple[int, int, int]] = []  # (file offset, first, last log time ns) of every chunk read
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
            if msgs:
                read.append((chunk.offset, min(m[0] for m in msgs), max(m[0] for m in msgs)))
        losses = list(s.losses) + [mcap_scan.damaged_chunk_loss(fh, f, c, why) for c, why in damaged]
    for t, off, _len, cid in s.loose:
        delivered[cid] = delivered.get(cid, 0) + 1
        t0, t1 = min(t0, t), max(t1, t)
        read.append((off, t, t))
    tail_only = all(x.end >= size and x is s.losses[-1] for x in s.losses)
    crc_bad = mcap_scan.data_crc_matches(s) is False
    rewrite = bool(damaged) or not tail_only or bool(s.duplicates) or crc_bad
    # what is left out: every damaged span; a file cut inside a record also loses whatever followed the cut
    report.spans = [
        _mcap_span(x, names, read, size) for x in sorted(losses if rewrite else s.losses, key=attrgetter("start"))
    ]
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
    custom = {**_previous_custom(previous or {}), **dict(rosbag2_meta.get("custom_data") or {})}
    meta_cids = [cid for cid, c in s.channels.items() if c[1] == "/" + METADATA_TOPIC]
    if meta_cids:
        trial = _trial_json([d for _, _, d in mcap_scan.iter_messages(s, meta_cids)])
        if trial:
            custom[CUSTOM_DATA_KEY] = trial
    report.message_count = sum(delivered.values())
    if report.spans:
        custom[REPAIR_KEY] = merged_record(custom.get(REPAIR_KEY), report.spans)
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


def _repair_sqlite(
    f: Path,
    report: RepairReport,
    dry_run: bool,
    write_yaml: bool,
    yaml_ok: bool = False,
    previous: dict[str, Any] | None = None,
) -> None:
    """Roll back a hot journal; read and check every row (:mod:`.sqlite_salvage`); a damaged file is written
    anew from its good rows (original kept as ``*.db3.corrupt``) and what was lost goes into the record."""
    report.storage = "sqlite3"
    previous = previous or {}
    journal = f.with_name(f.name + "-journal")
    work = f
    tmp: Any = None
    hot = hot_journal(f)
    if hot:
        report.actions.append(
            ("would roll back" if dry_run else "rolled back") + " the unfinished transaction (hot journal)"
        )
    elif journal.is_file():  # a transaction that had not changed the file yet: nothing to roll back
        if not dry_run:
            journal.unlink()
        report.actions.append(f"removed {journal.name} (a transaction that had not written to the file)")
    page = sqlite_salvage.page_size(f)
    if (hot and dry_run) or (page and f.stat().st_size % page):
        # on a copy, the bag left as it is: the dry run's roll-back; and a file cut inside a page loses that
        # page (SQLite would read its missing part as zeros, and a row of zeros can deserialize)
        tmp = tempfile.TemporaryDirectory(prefix="walker_repair_")
        work = Path(tmp.name) / f.name
        with open(f, "rb") as src, open(work, "wb") as dst:
            shutil.copyfileobj(src, dst)
        if page:
            os.truncate(work, f.stat().st_size // page * page)
        if hot:
            shutil.copy2(journal, work.with_name(work.name + "-journal"))
    try:
        _repair_sqlite_file(f, work, report, dry_run, write_yaml, yaml_ok, previous)
    finally:
        if tmp is not None:
            tmp.cleanup()


def _repair_sqlite_file(
    f: Path,
    work: Path,
    report: RepairReport,
    dry_run: bool,
    write_yaml: bool,
    yaml_ok: bool,
    previous: dict[str, Any],
) -> None:
    """Repair ``f`` from ``work`` (``f`` itself, or a copy of it)."""
    journal = f.with_name(f.name + "-journal")
    try:
        rw = sqlite_salvage.connect(work, readonly=False)  # opening rolls back a hot journal
        try:
            tables = {r[0] for r in rw.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        finally:
            rw.close()
    except sqlite3.DatabaseError as exc:
        raise BagError(f, f"not a readable sqlite3 database ({exc}): repair cannot salvage it") from None
    if not {"topics", "messages"} <= tables:
        raise BagError(f, "not a rosbag2 sqlite3 file (no topics/messages tables)")
    con = sqlite_salvage.connect(work)
    try:
        found = sqlite_salvage.inspect(con, work, sqlite_salvage.Expected.from_info(previous))
        for span in found.spans:
            span.where = span.where.replace(str(work), str(f), 1)
        report.spans = found.spans
        if found.damaged and dry_run:
            report.actions.append(
                f"found {', '.join(found.problems)}: would write {f.name} anew from its {found.rows} good messages"
            )
            report.message_count = found.rows
            return
        if found.damaged:
            salvage = f.with_name(f.name + ".salvage")
            if salvage.exists():
                salvage.unlink()
            written = sqlite_salvage.copy_rows(con, f, salvage, found)
    finally:
        con.close()
    if found.damaged:
        backup, n = f.with_name(f.name + ".corrupt"), 1
        while backup.exists():
            backup, n = f.with_name(f"{f.name}.corrupt.{n}"), n + 1
        os.replace(f, backup)
        if journal.exists():  # rolled back on a copy: the journal belongs to the original
            os.replace(journal, backup.with_name(backup.name + "-journal"))
        os.replace(salvage, f)
        report.backup = backup
        report.actions.append(
            f"found {', '.join(found.problems)}: wrote {f.name} anew from its {written} good messages"
        )
    info = _sqlite_info(f, previous, report)
    if found.damaged:
        sqlite_salvage.set_metadata(f, _yaml_text(info).strip())
    if write_yaml and (report.actions or not yaml_ok):
        if not dry_run:
            _write_yaml(f.parent, info)
        report.actions.append("rebuilt metadata.yaml")


def _sqlite_info(f: Path, previous: dict[str, Any], report: RepairReport) -> dict[str, Any]:
    """metadata.yaml's information from a sound sqlite3 file, with the custom_data kept and the record."""
    con = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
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
        custom.update(_previous_custom(previous))  # metadata.yaml: at least as new as the file's own copy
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
    if report.spans:
        custom[REPAIR_KEY] = merged_record(custom.get(REPAIR_KEY), report.spans)
    return _bag_info("sqlite3", f.name, topics, min(starts) if starts else 0, max(ends) if ends else 0, custom)
