"""Reading trial bags: rosbag2 directories (mcap or sqlite3), single ``.mcap``/``.db3`` files, damaged bags.

>>> with open_bag("walker_L4_20250101-120000") as bag:
...     bag.topics["/walker/encoders"].count, bag.duration_ns, bag.trial_metadata()
...     for m in bag.messages(["walker/encoders"]):          # time order; raw CDR bytes
...         js = bag.decode(m)                                 # rosbags message object

Well-formed bags are read with ``rosbags`` (every rosbag2 variant it supports: mcap, sqlite3, split
files, compression). A bag that ``rosbags`` refuses because its writer never closed it (no
``metadata.yaml``, an mcap file without summary/footer, a truncated tail) is read with the tolerant
scanner of :mod:`walker_analysis.bags.mcap_scan` (sqlite3: directly): everything up to the damage is
read, and :attr:`BagReader.warnings` (also logged) says what was skipped. ``walker-bag repair`` makes
such a bag well-formed for every tool.

Errors are :class:`BagError` with the file and the problem in the message.
"""

from __future__ import annotations

import json
import logging
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.rosbag2.metadata import parse_qos

from . import mcap_scan
from .metadata import CUSTOM_DATA_KEY, METADATA_TOPIC, TOPIC_STATS_KEY, TrialMetadata
from .typestore import register_bag_types, walker_typestore

log = logging.getLogger("walker_analysis.bags")


class BagError(Exception):
    """A bag cannot be read (or not as asked). The message names the file and the problem."""

    def __init__(self, path: Path | str, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)
        self.problem = problem


class BagMessage(NamedTuple):
    topic: str
    msgtype: str
    timestamp: int     # bag timestamp, ns
    data: bytes        # serialized (CDR) message


@dataclass
class TopicInfo:
    name: str
    msgtype: str
    count: int = 0
    qos: list[Qos] = field(default_factory=list)
    msgdef: str = ""
    msgdef_format: str = "ros2msg"
    digest: str = ""
    serialization_format: str = "cdr"


def normalize_topic(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def normalize_type(msgtype: str) -> str:
    """``pkg/msg/Name`` (rosbag2) from ``pkg/Name`` (ROS 1 style, used by some mcap writers)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 and all(parts) else msgtype


@dataclass
class _Conn:        # connection-like object for register_bag_types
    msgtype: str
    msgdef: Any


@dataclass
class _Def:
    data: str
    format: Any


class _Fmt:
    def __init__(self, name: str):
        self.name = name


class BagReader:
    """An open bag. See the module docstring. ``typestore``: default ROS 2 Kilted + walker_msgs."""

    def __init__(self, path: Path | str, typestore: Any = None, progress: Any = None):
        self.path = Path(path)
        self._progress = progress          # callable(bytes_scanned, file_size) while scanning a damaged mcap
        self.typestore = typestore if typestore is not None else walker_typestore()
        self.warnings: list[str] = []
        self.damaged = False
        self.storage = ""
        self.storage_files: list[Path] = []
        self.topics: dict[str, TopicInfo] = {}
        self.custom_data: dict[str, str] = {}
        self.start_ns = 0
        self.end_ns = 0
        self.message_count = 0
        self.ros_distro = ""
        self._reader: Reader | None = None
        self._scan: mcap_scan.Scan | None = None
        self._db: Path | None = None
        self._tmp: Any = None
        self._conns: dict[str, list[Any]] = {}
        self.decode_errors = 0
        if not self.path.exists():
            raise BagError(self.path, "does not exist")
        self._open()
        self.unknown_types = register_bag_types(
            self.typestore, [_Conn(t.msgtype, _Def(t.msgdef, _Fmt("MSG" if t.msgdef_format == "ros2msg" else "IDL")))
                             for t in self.topics.values()])
        for w in self.warnings:
            log.warning(w)

    # --- opening ---------------------------------------------------------------------------------
    def _open(self) -> None:
        p = self.path
        if p.is_dir():
            if (p / "metadata.yaml").is_file():
                try:
                    self._open_rosbags(p)
                    return
                except (ReaderError, OSError, KeyError, ValueError, AssertionError) as exc:
                    problem = str(exc).strip() or type(exc).__name__
                    files = self._storage_files_in(p)
                    if not files:
                        raise BagError(p, f"unreadable bag: {problem}") from None
                    self._damaged(f"{p}: cannot be read as a complete bag ({problem})")
                    self._open_salvage(files)
                    return
            files = self._storage_files_in(p)
            if not files:
                raise BagError(p, "not a rosbag2 bag (no metadata.yaml, no .mcap or .db3 file)")
            self._damaged(f"{p}: metadata.yaml is missing (the recorder was not stopped cleanly?)")
            self._open_salvage(files)
            return
        if p.suffix not in (".mcap", ".db3"):
            raise BagError(p, "not a rosbag2 bag (expected a bag directory, a .mcap or a .db3 file)")
        try:
            self._open_rosbags(p)
        except (ReaderError, OSError, KeyError, ValueError, AssertionError) as exc:
            self._damaged(f"{p}: cannot be read as a complete file ({str(exc).strip() or type(exc).__name__})")
            self._open_salvage([p])

    @staticmethod
    def _storage_files_in(d: Path) -> list[Path]:
        return sorted(f for f in d.iterdir() if f.suffix in (".mcap", ".db3") and f.is_file())

    def _damaged(self, text: str) -> None:
        self.damaged = True
        self.warnings.append(text)

    def _open_rosbags(self, p: Path) -> None:
        reader = Reader(p)
        try:
            reader.open()
        except BaseException:
            self._reader = None
            raise
        self._reader = reader
        if p.is_dir():
            from ruamel.yaml import YAML
            info = (YAML(typ="safe").load((p / "metadata.yaml").read_text()) or {}).get(
                "rosbag2_bagfile_information", {})
            self.storage = str(info.get("storage_identifier", "")) or self._guess_storage(p)
            self.storage_files = [p / Path(f).name for f in info.get("relative_file_paths", [])] \
                or self._storage_files_in(p)
        else:
            self.storage = "mcap" if p.suffix == ".mcap" else "sqlite3"
            self.storage_files = [p]
        self.start_ns = reader.start_time if reader.message_count else 0
        self.end_ns = reader.end_time - 1 if reader.message_count else 0
        self.message_count = reader.message_count
        self.ros_distro = reader.ros_distro or ""
        self.custom_data = dict(getattr(reader.storage.metadata, "custom", None) or {})
        for conn in reader.connections:
            self._conns.setdefault(conn.topic, []).append(conn)
            fmt = getattr(conn.msgdef.format, "name", "MSG")
            info = self.topics.get(conn.topic)
            if info is None:
                self.topics[conn.topic] = TopicInfo(conn.topic, normalize_type(conn.msgtype), conn.msgcount,
                                                    list(conn.ext.offered_qos_profiles), conn.msgdef.data,
                                                    "ros2msg" if fmt == "MSG" else "ros2idl", conn.digest,
                                                    conn.ext.serialization_format)
            elif info.msgtype != normalize_type(conn.msgtype):
                raise BagError(p, f"topic {conn.topic} is recorded with two types ({info.msgtype} and {conn.msgtype})")
            else:
                info.count += conn.msgcount
        if self.storage == "mcap" and not self.custom_data:
            self._custom_from_mcap_metadata()

    @staticmethod
    def _guess_storage(p: Path) -> str:
        return "mcap" if any(p.glob("*.mcap")) else "sqlite3"

    def _custom_from_mcap_metadata(self) -> None:
        """custom_data of an mcap file read without metadata.yaml (rosbag2 stores it in a metadata record)."""
        for f in self.storage_files:
            try:
                s = mcap_scan.scan(f) if self._scan is None else self._scan
            except (mcap_scan.McapError, OSError):
                return
            self._apply_serialized_metadata(s)
            return

    def _apply_serialized_metadata(self, s: mcap_scan.Scan) -> None:
        text = s.metadata.get("rosbag2", {}).get("serialized_metadata")
        if not text:
            return
        try:
            from ruamel.yaml import YAML
            data = YAML(typ="safe").load(text) or {}
            info = data.get("rosbag2_bagfile_information", data)
            self.custom_data.update(info.get("custom_data") or {})
            for entry in info.get("topics_with_message_count") or []:
                tm = entry.get("topic_metadata", {})
                t = self.topics.get(tm.get("name"))
                if t is not None and not t.digest:
                    t.digest = tm.get("type_description_hash", "") or ""
        except Exception:  # noqa: BLE001 - best effort
            pass

    def _close_reader(self) -> None:
        if self._reader is not None:
            try:
                self._reader.close()
            except Exception:  # noqa: BLE001 - best effort: the storage may be damaged
                pass
            self._reader = None

    def _open_salvage(self, files: list[Path]) -> None:
        self._close_reader()
        mcaps = [f for f in files if f.suffix == ".mcap"]
        if mcaps:
            if len(mcaps) > 1:
                self.warnings.append(f"{self.path}: {len(mcaps)} mcap files without metadata.yaml: reading "
                                     f"{mcaps[0].name} only (repair the bag to read all)")
            self._open_mcap_scan(mcaps[0])
        else:
            self._open_sqlite(files[0])

    def _open_mcap_scan(self, f: Path) -> None:
        self.storage = "mcap"
        self.storage_files = [f]
        try:
            size = f.stat().st_size
            s = mcap_scan.scan(f, (lambda pos: self._progress(pos, size)) if self._progress else None)
        except mcap_scan.McapError as exc:
            raise BagError(f, str(exc).split(": ", 1)[-1]) from None
        except OSError as exc:
            raise BagError(f, exc.strerror or str(exc)) from None
        if s.profile != "ros2":
            raise BagError(f, f"mcap profile {s.profile!r} is not ros2 (not a ROS 2 bag)")
        self._scan = s
        if s.problem:
            lost = max(0, f.stat().st_size - s.good_end)
            self.warnings.append(f"{f}: {s.problem}: the last {lost} bytes are skipped, everything before is read"
                                 + (" (the file grows: still being recorded?)" if f.stat().st_size > s.size else ""))
        elif not s.complete:
            self.warnings.append(f"{f}: not closed (no summary): reading the {s.message_count} messages written before")
        counts = s.counts
        for cid, (sid, topic, enc, meta) in sorted(s.channels.items()):
            name, senc, data = s.schemas.get(sid, ("", "", b""))
            qos: list[Qos] = []
            if "offered_qos_profiles" in meta:
                try:
                    qos = parse_qos(meta["offered_qos_profiles"])
                except Exception:  # noqa: BLE001
                    qos = []
            if topic in self.topics:
                self.topics[topic].count += counts.get(cid, 0)
                continue
            self.topics[topic] = TopicInfo(topic, normalize_type(name), counts.get(cid, 0), qos,
                                           data.decode("utf-8", "replace"),
                                           senc or "ros2msg", "", enc)
            self._conns.setdefault(topic, []).append(cid)
        self.message_count = s.message_count
        self.start_ns, self.end_ns = (s.start_time, s.end_time) if s.message_count else (0, 0)
        self._apply_serialized_metadata(s)
        for t in self.topics.values():
            if not t.digest and t.msgtype in self.typestore.fielddefs:
                try:
                    t.digest = self.typestore.hash_rihs01(t.msgtype)
                except Exception:  # noqa: BLE001
                    pass

    def _open_sqlite(self, f: Path) -> None:
        self.storage = "sqlite3"
        self.storage_files = [f]
        self._db = f
        journal = f.with_name(f.name + "-journal")
        if journal.is_file() and journal.stat().st_size > 0:
            # a hot journal (the writer died inside a transaction): SQLite must roll it back before
            # reading, which needs write access -- do it on a temporary copy, leave the bag as it is
            import shutil
            import tempfile
            self._tmp = tempfile.TemporaryDirectory(prefix="walker_bag_")
            copy = Path(self._tmp.name) / f.name
            shutil.copy2(f, copy)
            shutil.copy2(journal, copy.with_name(copy.name + "-journal"))
            sqlite3.connect(str(copy)).execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
            self._db = copy
            self.warnings.append(f"{f}: unfinished transaction (hot journal): reading the committed data; "
                                 "`walker-bag repair` makes the roll-back permanent")
            f = copy
        try:
            con = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
            try:
                tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                if not {"topics", "messages"} <= tables:
                    raise BagError(f, "not a rosbag2 sqlite3 file (no topics/messages tables)")
                cols = [r[1] for r in con.execute("PRAGMA table_info(topics)")]
                defs: dict[str, tuple[str, str, str]] = {}
                if "message_definitions" in tables:
                    for typ, enc, text, digest in con.execute(
                            "SELECT topic_type, encoding, encoded_message_definition, type_description_hash "
                            "FROM message_definitions"):
                        defs[typ] = (enc, text, digest)
                rows = con.execute("SELECT * FROM topics").fetchall()
                for row in rows:
                    r = dict(zip(cols, row))
                    enc, text, digest = defs.get(r["type"], ("ros2msg", "", ""))
                    qos = []
                    try:
                        qos = parse_qos(r.get("offered_qos_profiles") or "")
                    except Exception:  # noqa: BLE001
                        pass
                    self.topics[r["name"]] = TopicInfo(r["name"], normalize_type(r["type"]), 0, qos, text,
                                                       enc or "ros2msg",
                                                       r.get("type_description_hash") or digest,
                                                       r.get("serialization_format") or "cdr")
                    self._conns.setdefault(r["name"], []).append(r["id"])
                try:
                    for tid, n, t0, t1 in con.execute(
                            "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages GROUP BY topic_id"):
                        for t in self.topics.values():
                            if tid in self._conns[t.name]:
                                t.count += n
                        self.start_ns = t0 if not self.message_count else min(self.start_ns, t0)
                        self.end_ns = max(self.end_ns, t1)
                        self.message_count += n
                except sqlite3.DatabaseError as exc:
                    self.warnings.append(f"{f}: damaged database ({exc}): counts unknown; run walker-bag repair")
                if "metadata" in tables:
                    for (text,) in con.execute("SELECT metadata FROM metadata"):
                        try:
                            from ruamel.yaml import YAML
                            data = YAML(typ="safe").load(text) or {}
                            self.custom_data.update(data.get("custom_data") or {})
                        except Exception:  # noqa: BLE001
                            pass
            finally:
                con.close()
        except sqlite3.DatabaseError as exc:
            raise BagError(f, f"not a readable sqlite3 database ({exc})") from None

    # --- reading ---------------------------------------------------------------------------------
    @property
    def duration_ns(self) -> int:
        return max(0, self.end_ns - self.start_ns) if self.message_count else 0

    def _select(self, topics: Iterable[str] | None) -> list[str]:
        if topics is None:
            return list(self.topics)
        chosen = []
        for t in topics:
            name = normalize_topic(t)
            if name not in self.topics:
                if t in self.topics:
                    name = t
                else:
                    raise BagError(self.path, f"no topic {t} in the bag (topics: {', '.join(sorted(self.topics))})")
            chosen.append(name)
        return chosen

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages of ``topics`` (None = all) with start_ns <= timestamp < stop_ns, in timestamp order."""
        chosen = self._select(topics)
        types = {t: self.topics[t].msgtype for t in chosen}
        if self._reader is not None:
            conns = [c for t in chosen for c in self._conns.get(t, [])]
            if not conns:
                return
            try:
                for conn, t, data in self._reader.messages(conns, start=start_ns, stop=stop_ns):
                    yield BagMessage(conn.topic, types[conn.topic], t, bytes(data))
            except ReaderError as exc:
                raise BagError(self.storage_files[0] if self.storage_files else self.path, str(exc)) from None
            return
        if self._scan is not None:
            cid_topic = {cid: self._scan.channels[cid][1] for cid in self._scan.channels}
            wanted = [cid for cid, topic in cid_topic.items() if topic in types]
            try:
                for t, cid, data in mcap_scan.iter_messages(self._scan, wanted, start_ns, stop_ns):
                    topic = cid_topic[cid]
                    yield BagMessage(topic, types[topic], t, data)
            except mcap_scan.McapError as exc:
                raise BagError(self._scan.path, str(exc)) from None
            return
        if self._db is not None:
            ids = {i: t for t in chosen for i in self._conns.get(t, [])}
            if not ids:
                return
            con = sqlite3.connect(f"file:{self._db}?mode=ro", uri=True)
            try:
                q = (f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN "
                     f"({','.join('?' * len(ids))})")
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
                    msg = f"{self._db}: damaged database ({exc}): the rest is skipped"
                    self.warnings.append(msg)
                    log.warning(msg)
            finally:
                con.close()

    def decode(self, message: BagMessage | bytes, msgtype: str | None = None) -> Any:
        """Deserialize a message (a rosbags message object). Raises BagError when that is impossible."""
        data = message.data if isinstance(message, BagMessage) else message
        typ = msgtype or (message.msgtype if isinstance(message, BagMessage) else "")
        if typ not in self.typestore.fielddefs:
            raise BagError(self.path, f"unknown message type {typ} (no definition in the bag or the typestore)")
        try:
            return self.typestore.deserialize_cdr(data, typ)
        except Exception as exc:  # noqa: BLE001
            where = f" on {message.topic} at {message.timestamp} ns" if isinstance(message, BagMessage) else ""
            raise BagError(self.path, f"cannot decode a {typ} message{where}: {exc}") from None

    def decoded(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                stop_ns: int | None = None) -> Iterator[tuple[BagMessage, Any]]:
        """(message, decoded) in time order; undecodable messages are skipped (counted, warned once per topic)."""
        warned: set[str] = set()
        for m in self.messages(topics, start_ns, stop_ns):
            try:
                yield m, self.decode(m)
            except BagError as exc:
                self.decode_errors += 1
                if m.topic not in warned:
                    warned.add(m.topic)
                    self.warnings.append(str(exc))
                    log.warning("%s (further errors on this topic are counted, not shown)", exc)

    def trial_metadata(self) -> TrialMetadata | None:
        """The trial metadata: the last walker/trial_metadata message, else metadata.yaml custom_data."""
        topic = "/" + METADATA_TOPIC
        text = None
        if topic in self.topics and self.topics[topic].count:
            try:
                for m in self.messages([topic]):
                    text = self.decode(m).data
            except BagError:
                text = None
        if text is None:
            text = self.custom_data.get(CUSTOM_DATA_KEY)
        if not text:
            return None
        try:
            return TrialMetadata.from_json(text)
        except (ValueError, TypeError):
            self.warnings.append(f"{self.path}: trial metadata is not valid JSON")
            return None

    def topic_spans(self, progress: Any = None) -> dict[str, tuple[int, int, int]]:
        """topic -> (first, last timestamp ns, count): from the recorder's stats when they match the bag,
        else from one pass over the timestamps (``progress``: a callable(n_messages_seen))."""
        stats_text = self.custom_data.get(TOPIC_STATS_KEY)
        if stats_text:
            try:
                stats = json.loads(stats_text)
                spans = {t: (int(v["first_ns"]), int(v["last_ns"]), int(v["count"])) for t, v in stats.items()}
                if all(spans.get(t, (0, 0, 0))[2] == info.count for t, info in self.topics.items() if info.count):
                    return spans
            except (ValueError, KeyError, TypeError):
                pass
        spans: dict[str, list[int]] = {}
        for i, m in enumerate(self.messages()):
            s = spans.get(m.topic)
            if s is None:
                spans[m.topic] = [m.timestamp, m.timestamp, 1]
            else:
                s[0], s[1], s[2] = min(s[0], m.timestamp), max(s[1], m.timestamp), s[2] + 1
            if progress is not None and i % 10000 == 0:
                progress(i)
        return {t: (a, b, n) for t, (a, b, n) in spans.items()}

    def close(self) -> None:
        self._close_reader()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def summary(self) -> dict[str, Any]:
        """JSON-friendly description (``walker-bag info --json``)."""
        dur = self.duration_ns * 1e-9
        meta = self.trial_metadata()
        spans = self.topic_spans()

        def rate(t: str, n: int) -> float:
            a, b, k = spans.get(t, (0, 0, n))
            return (k - 1) / ((b - a) * 1e-9) if k > 2 and b > a else 0.0

        return {
            "path": str(self.path), "storage": self.storage, "files": [str(f) for f in self.storage_files],
            "damaged": self.damaged, "warnings": list(self.warnings),
            "start_ns": self.start_ns, "end_ns": self.end_ns, "duration_s": dur, "message_count": self.message_count,
            "topics": {t.name: {"type": t.msgtype, "count": t.count,
                                "rate_hz": rate(t.name, t.count),
                                "first_ns": spans.get(t.name, (0, 0, 0))[0], "last_ns": spans.get(t.name, (0, 0, 0))[1],
                                "type_hash": t.digest, "qos": [q.durability.name.lower() for q in t.qos]}
                       for t in self.topics.values()},
            "trial_metadata": meta.to_dict() if meta else None,
            "unknown_types": list(self.unknown_types),
        }


def open_bag(path: Path | str, typestore: Any = None, progress: Any = None) -> BagReader:
    """Open a bag for reading (see :class:`BagReader`); ``progress(done, total)``: while scanning a damaged file."""
    return BagReader(path, typestore, progress)


def _json_default(o: Any) -> Any:  # pragma: no cover
    return str(o)


def dumps_summary(reader: BagReader) -> str:
    return json.dumps(reader.summary(), indent=2, sort_keys=True, default=_json_default)
