"""Reading trial bags: rosbag2 directories (mcap or sqlite3), single ``.mcap``/``.db3`` files, damaged bags.

>>> with open_bag("walker_L4_20250101-120000") as bag:
...     bag.topics["/walker/encoders"].count, bag.duration_ns, bag.trial_metadata()
...     for m in bag.messages(["walker/encoders"]):          # time order; raw CDR bytes
...         js = bag.decode(m)                                 # rosbags message object

Every mcap file, closed or not, is read by :mod:`.storage_mcap`: through its summary when that is usable,
else by scanning its data section; each chunk is verified when it is read (CRC, framing, index), a damaged
one is skipped and reported (:attr:`BagReader.losses`, :attr:`BagReader.warnings`, the log,
:attr:`BagReader.on_loss`) and the rest read. :meth:`BagReader.verify` reads every chunk once: afterwards
the counts are what :meth:`BagReader.messages` delivers. sqlite3 bags are read with ``rosbags``
(:mod:`.storage_rosbags`) or, without a usable ``metadata.yaml``, directly (:mod:`.storage_sqlite3`).
``walker-bag repair`` makes a damaged or unclosed bag well-formed for every tool. This module picks the
back-end and holds what is the same for all of them (selection, decoding, the trial metadata, spans, the
summary, integrity).

Errors are :class:`BagError` with the file and the problem in the message.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Generator, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .lost_spans import span_text
from .metadata import CUSTOM_DATA_KEY, METADATA_TOPIC, MISSING_START_KEY, REPAIR_KEY, TOPIC_STATS_KEY, TrialMetadata
from .storage import (  # noqa: F401
    BagError,
    BagMessage,
    Storage,
    TopicInfo,
    load_yaml,
    normalize_topic,
    normalize_type,
    storage_files_in,
)
from .storage_mcap import McapStorage
from .storage_rosbags import OPEN_ERRORS, RosbagsStorage
from .storage_sqlite3 import Sqlite3Storage
from .typestore import register_bag_types, walker_typestore

__all__ = [
    "BagError",
    "BagMessage",
    "BagReader",
    "TopicInfo",
    "dumps_summary",
    "normalize_topic",
    "normalize_type",
    "open_bag",
]

log = logging.getLogger("walker_daq.bags")


@dataclass
class _Conn:  # connection-like object for register_bag_types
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
        self._progress = progress  # callable(bytes_scanned, file_size) while scanning a damaged mcap
        self.typestore = typestore if typestore is not None else walker_typestore()
        self.warnings: list[str] = []
        self.damaged = False
        self.decode_errors = 0
        if not self.path.exists():
            raise BagError(self.path, "does not exist")
        self._verified_spans: dict[str, tuple[int, int, int]] | None = None
        self.on_loss: Any = None  # callable(text) for each damaged span met while reading
        self._storage: Storage = self._open()
        st = self._storage
        self.damaged = self.damaged or bool(getattr(st, "damaged", False))
        if isinstance(st, McapStorage):
            st.on_loss = self._on_loss
        self.storage, self.storage_files, self.topics = st.storage, st.storage_files, st.topics
        self.custom_data, self.ros_distro = st.custom_data, st.ros_distro
        self.start_ns, self.end_ns, self.message_count = st.start_ns, st.end_ns, st.message_count
        self.unknown_types = register_bag_types(
            self.typestore,
            [
                _Conn(t.msgtype, _Def(t.msgdef, _Fmt("MSG" if t.msgdef_format == "ros2msg" else "IDL")))
                for t in self.topics.values()
            ],
        )
        for w in self.warnings:
            log.warning(w)

    # --- opening: which back-end ---------------------------------------------------------------------
    def _open(self) -> Storage:
        p = self.path
        if p.is_dir():
            files = storage_files_in(p)
            mcaps = [f for f in files if f.suffix == ".mcap"]
            if (p / "metadata.yaml").is_file():
                info_text, info, problem = None, {}, ""
                try:
                    info_text = (p / "metadata.yaml").read_text(encoding="utf-8")
                    info = (load_yaml(info_text) or {}).get("rosbag2_bagfile_information", {})
                    if not isinstance(info, dict):
                        raise ValueError("no rosbag2_bagfile_information")
                except Exception as exc:  # noqa: BLE001 - any YAML problem: the storage files may still be read
                    problem = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                    info_text = None
                if problem and not files:
                    raise BagError(p, f"unreadable bag: metadata.yaml: {problem}")
                storage_id = str(info.get("storage_identifier", "")) or ("mcap" if mcaps else "sqlite3")
                if storage_id == "mcap" and mcaps and info.get("compression_mode", "") != "file":
                    if problem:
                        self._damaged(f"{p}: metadata.yaml unreadable ({problem}): reading the mcap files")
                    listed = [p / Path(f).name for f in info.get("relative_file_paths", []) or []]
                    present = [f for f in listed if f.is_file()] or mcaps
                    missing = [f.name for f in listed if not f.is_file()]
                    if missing:
                        self._damaged(f"{p}: storage file(s) {', '.join(missing)} of metadata.yaml missing")
                    return McapStorage(present, self.warnings, self.typestore, self._progress, info_text)
                try:
                    return RosbagsStorage(p, self.warnings)
                except OPEN_ERRORS as exc:
                    problem = str(exc).strip() or type(exc).__name__
                    if not files:
                        raise BagError(p, f"unreadable bag: {problem}") from None
                    self._damaged(f"{p}: cannot be read as a complete bag ({problem})")
                    return self._open_salvage(files)
            if not files:
                raise BagError(p, "not a rosbag2 bag (no metadata.yaml, no .mcap or .db3 file)")
            self._damaged(f"{p}: metadata.yaml is missing (the recorder was not stopped cleanly?)")
            return self._open_salvage(files)
        if p.suffix not in (".mcap", ".db3"):
            raise BagError(p, "not a rosbag2 bag (expected a bag directory, a .mcap or a .db3 file)")
        if p.suffix == ".mcap":
            return McapStorage([p], self.warnings, self.typestore, self._progress)
        try:
            return RosbagsStorage(p, self.warnings)
        except OPEN_ERRORS as exc:
            self._damaged(f"{p}: cannot be read as a complete file ({str(exc).strip() or type(exc).__name__})")
            return self._open_salvage([p])

    def _damaged(self, text: str) -> None:
        self.damaged = True
        self.warnings.append(text)

    def _open_salvage(self, files: list[Path]) -> Storage:
        mcaps = [f for f in files if f.suffix == ".mcap"]
        if not mcaps:
            return Sqlite3Storage(files[0], self.warnings)
        return McapStorage(mcaps, self.warnings, self.typestore, self._progress)

    # --- integrity ---------------------------------------------------------------------------------
    @property
    def losses(self) -> list[Any]:
        """What was skipped as damaged so far (:class:`walker_daq.bags.mcap_scan.Loss`: file, byte range,
        reason, messages per channel, time span); grows while messages are read, complete after :meth:`verify`."""
        return list(getattr(self._storage, "losses", []))

    @property
    def messages_lost(self) -> int | None:
        """Messages known lost in the damage found so far (None: some damage of unknown extent)."""
        counts = [loss.message_count for loss in self.losses]
        return None if any(c is None for c in counts) else sum(counts)

    def verify(self, progress: Any = None) -> BagReader:
        """Read and verify every chunk once (CRCs, structure, indexes). Afterwards ``topics[*].count``,
        ``message_count``, ``start_ns``/``end_ns`` are what :meth:`messages` delivers, ``losses``/``warnings``
        say what was skipped, and ``damaged`` is set when anything was. ``progress(done, total)``: bytes.
        (sqlite3 bags: nothing to verify beyond what opening checked.)"""
        st = self._storage
        if isinstance(st, McapStorage) and not st.verified:
            self._verified_spans = st.verify(progress)
            self.start_ns, self.end_ns, self.message_count = st.start_ns, st.end_ns, st.message_count
        self.damaged = self.damaged or bool(getattr(st, "damaged", False))
        return self

    def _on_loss(self, loss: Any, text: str) -> None:
        """A damaged chunk met while reading: logged once (the storage has added it to ``warnings``) and passed
        to :attr:`on_loss` (e.g. a node's logger)."""
        self.damaged = True
        log.warning(text)
        if self.on_loss is not None:
            self.on_loss(text)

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

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Generator[BagMessage, None, None]:
        """Messages of ``topics`` (None = all) with start_ns <= timestamp < stop_ns, in timestamp order."""
        chosen = self._select(topics)
        yield from self._storage.messages({t: self.topics[t].msgtype for t in chosen}, start_ns, stop_ns)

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

    def decoded(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[BagMessage, Any]]:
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
        if self._verified_spans is not None:
            return dict(self._verified_spans)
        stats_text = self.custom_data.get(TOPIC_STATS_KEY)
        if stats_text and not self.damaged:
            try:
                stats = json.loads(stats_text)
                spans = {t: (int(v["first_ns"]), int(v["last_ns"]), int(v["count"])) for t, v in stats.items()}
                if all(spans.get(t, (0, 0, 0))[2] == info.count for t, info in self.topics.items() if info.count):
                    return spans
            except (ValueError, KeyError, TypeError):
                pass
        counted: dict[str, list[int]] = {}
        for i, m in enumerate(self.messages()):
            s = counted.get(m.topic)
            if s is None:
                counted[m.topic] = [m.timestamp, m.timestamp, 1]
            else:
                s[0], s[1], s[2] = min(s[0], m.timestamp), max(s[1], m.timestamp), s[2] + 1
            if progress is not None and i % 10000 == 0:
                progress(i)
        return {t: (a, b, n) for t, (a, b, n) in counted.items()}

    def recording_losses(self) -> tuple[dict[str, int], dict[str, dict[str, Any]]]:
        """What the recorder counted as lost while recording: topic -> messages (sequence gaps, the trial's start
        before it joined), and topic -> the missing start span {from_ns, to_ns, count, cause}."""
        lost: dict[str, int] = {}
        missing: dict[str, dict[str, Any]] = {}
        try:
            stats = json.loads(self.custom_data.get(TOPIC_STATS_KEY) or "{}")
            lost = {t: int(v.get("lost", 0)) for t, v in stats.items() if int(v.get("lost", 0))}
            missing = json.loads(self.custom_data.get(MISSING_START_KEY) or "{}")
        except (ValueError, TypeError, AttributeError):
            pass
        return lost, missing if isinstance(missing, dict) else {}

    def repair_record(self) -> dict[str, Any] | None:
        """What ``walker-bag repair`` left out of this bag ({messages_lost, spans, repairs}; see
        :mod:`walker_daq.bags.lost_spans`), None if never repaired from damage."""
        try:
            record = json.loads(self.custom_data.get(REPAIR_KEY) or "null")
        except (ValueError, TypeError):
            return None
        return record if isinstance(record, dict) else None

    def described_losses(self) -> list[str]:
        """Every loss the bag knows of: the damage met now (:meth:`describe_losses`) and what earlier repairs
        left out (``repaired: ...``)."""
        record = self.repair_record()
        earlier = [f"repaired from a damaged bag, lost: {span_text(span)}" for span in (record or {}).get("spans", [])]
        return earlier + self.describe_losses()

    def describe_losses(self) -> list[str]:
        """One line per damaged span skipped so far: file, byte range, reason, messages per topic, time span."""
        st = self._storage
        if not isinstance(st, McapStorage):  # the only storage that skips damage
            return []
        out = []
        for loss in self.losses:
            k = next((i for i, sc in enumerate(st.scans) if sc.path == loss.file), 0)
            out.append(loss.describe({cid: ch[1] for cid, ch in st.scans[k].channels.items()}))
        return out

    def _loss_topics(self, loss: Any) -> dict[str, int] | None:
        st = self._storage
        if loss.counts is None or not isinstance(st, McapStorage):
            return None
        k = next((i for i, sc in enumerate(st.scans) if sc.path == loss.file), 0)
        names = {cid: ch[1] for cid, ch in st.scans[k].channels.items()}
        return {names.get(c, f"channel {c}"): n for c, n in loss.counts.items() if n}

    def close(self) -> None:
        self._storage.close()

    def __enter__(self) -> BagReader:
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
            "path": str(self.path),
            "storage": self.storage,
            "files": [str(f) for f in self.storage_files],
            "damaged": self.damaged,
            "warnings": list(self.warnings),
            "losses": [
                {
                    "file": str(x.file),
                    "bytes": [x.start, x.end],
                    "reason": x.reason,
                    "messages": x.message_count,
                    "start_ns": x.start_time,
                    "end_ns": x.end_time,
                    "topics": self._loss_topics(x),
                }
                for x in self.losses
            ],
            "messages_lost": self.messages_lost,
            "repair": self.repair_record(),  # what earlier repairs left out (None: never repaired from damage)
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": dur,
            "message_count": self.message_count,
            "topics": {
                t.name: {
                    "type": t.msgtype,
                    "count": t.count,
                    "rate_hz": rate(t.name, t.count),
                    "first_ns": spans.get(t.name, (0, 0, 0))[0],
                    "last_ns": spans.get(t.name, (0, 0, 0))[1],
                    "type_hash": t.digest,
                    "qos": [q.durability.name.lower() for q in t.qos],
                }
                for t in self.topics.values()
            },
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
