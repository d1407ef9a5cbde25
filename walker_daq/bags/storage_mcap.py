"""Storage back-end: mcap files, read with verified chunks (:mod:`walker_daq.bags.mcap_scan`).

Every mcap bag is read here, closed or not: a closed file through its summary (no pass over the data),
a file without a usable summary (never closed, truncated, summary damaged, chunks moved) by scanning its
data section, skipping what is damaged. Each chunk is verified when it is read (CRC, framing, index;
:func:`mcap_scan.load_chunk`): a bad chunk is skipped and becomes a :class:`~walker_daq.bags.mcap_scan.Loss`
in :attr:`McapStorage.losses` -- file, byte range, reason, topics, time span and messages lost -- and the
rest is read. :meth:`McapStorage.verify` reads every chunk once, so the counts it leaves in ``topics`` are
the messages the readers deliver.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import parse_qos

from . import mcap_scan
from .storage import BagError, BagMessage, Storage, TopicInfo, load_yaml, normalize_type


def apply_serialized_metadata(s: mcap_scan.Scan, topics: dict[str, TopicInfo], custom_data: dict[str, str]) -> None:
    """custom_data and type hashes from the ``rosbag2`` metadata record of an mcap file (best effort)."""
    text = s.metadata.get("rosbag2", {}).get("serialized_metadata")
    if text:
        apply_bag_info(text, topics, custom_data)


def apply_bag_info(text: str, topics: dict[str, TopicInfo], custom_data: dict[str, str]) -> None:
    """custom_data and type hashes from rosbag2 bag information (metadata.yaml text; best effort)."""
    try:
        data = load_yaml(text) or {}
        info = data.get("rosbag2_bagfile_information", data)
        if not custom_data:
            custom_data.update(info.get("custom_data") or {})
        for entry in info.get("topics_with_message_count") or []:
            tm = entry.get("topic_metadata", {})
            t = topics.get(tm.get("name"))
            if t is not None and not t.digest:
                t.digest = tm.get("type_description_hash", "") or ""
    except Exception:  # noqa: BLE001 - best effort
        pass


class McapStorage(Storage):
    """``files``: the bag's mcap files; ``info_text``: its metadata.yaml (or None); ``progress(bytes, size)``
    while scanning a file without summary; ``typestore``: for the RIHS01 hashes the file lacks."""

    def __init__(
        self,
        files: list[Path],
        warnings: list[str],
        typestore: Any,
        progress: Callable[[int, int], None] | None = None,
        info_text: str | None = None,
    ):
        super().__init__(warnings)
        self.storage = "mcap"
        self.storage_files = list(files)
        self.scans: list[mcap_scan.Scan] = []
        self.losses: list[mcap_scan.Loss] = []
        self.damaged = False
        self._damaged_chunks: set[tuple[Path, int]] = set()
        self.on_loss: Callable[[mcap_scan.Loss, str], None] | None = None
        self.verified = False
        for f in files:
            self.scans.append(self._open_file(f, progress))
        self._cid_topic: list[dict[int, str]] = [{cid: ch[1] for cid, ch in s.channels.items()} for s in self.scans]
        for s in self.scans:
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
                    if self.topics[topic].msgtype != normalize_type(name):
                        raise BagError(
                            s.path,
                            f"topic {topic} is recorded with two types "
                            f"({self.topics[topic].msgtype} and {normalize_type(name)})",
                        )
                    self.topics[topic].count += counts.get(cid, 0)
                    continue
                self.topics[topic] = TopicInfo(
                    topic,
                    normalize_type(name),
                    counts.get(cid, 0),
                    qos,
                    data.decode("utf-8", "replace"),
                    senc or "ros2msg",
                    "",
                    enc,
                )
        self.message_count = sum(s.message_count for s in self.scans)
        times = [(s.start_time, s.end_time) for s in self.scans if s.message_count]
        self.start_ns, self.end_ns = (min(a for a, _ in times), max(b for _, b in times)) if times else (0, 0)
        if info_text is not None:
            apply_bag_info(info_text, self.topics, self.custom_data)
        for s in self.scans:
            apply_serialized_metadata(s, self.topics, self.custom_data)
        for t in self.topics.values():
            if not t.digest and t.msgtype in typestore.fielddefs:
                try:
                    t.digest = typestore.hash_rihs01(t.msgtype)
                except Exception:  # noqa: BLE001
                    pass
        for k, s in enumerate(self.scans):
            for loss in s.losses:
                self._lost(k, loss)

    def _open_file(self, f: Path, progress: Callable[[int, int], None] | None) -> mcap_scan.Scan:
        try:
            s, why = mcap_scan.read_summary(f)
            if s is None:
                size = f.stat().st_size
                s = mcap_scan.scan(f, (lambda pos: progress(pos, size)) if progress else None)
                if why not in ("no footer (the file was not closed)",) or s.complete:
                    self._damage(
                        f"{f}: cannot be read as a complete bag ({why}): read by scanning its data "
                        "section (`walker-bag repair` rebuilds the summary)"
                    )
        except mcap_scan.McapError as exc:
            raise BagError(f, str(exc).split(": ", 1)[-1]) from None
        except OSError as exc:
            raise BagError(f, exc.strerror or str(exc)) from None
        if s.profile != "ros2":
            raise BagError(f, f"mcap profile {s.profile!r} is not ros2 (not a ROS 2 bag)")
        if s.problem:
            lost = max(0, f.stat().st_size - s.good_end)
            self._damage(
                f"{f}: {s.problem}: the last {lost} bytes are skipped, everything before is read"
                + (" (the file grows: still being recorded?)" if f.stat().st_size > s.size else "")
            )
        elif not s.complete:
            self._damage(f"{f}: not closed (no summary): reading the {s.message_count} messages written before")
        for text in s.duplicates:
            self._damage(text)
        return s

    def _damage(self, text: str) -> None:
        self.damaged = True
        self.warnings.append(text)

    def _lost(self, k: int, loss: mcap_scan.Loss) -> None:
        key = (loss.file, loss.start)
        if key in self._damaged_chunks:
            return
        self._damaged_chunks.add(key)
        self.losses.append(loss)
        text = loss.describe(self._cid_topic[k])
        self._damage(text)
        if self.on_loss is not None:
            self.on_loss(loss, text)

    def _on_damage(self, k: int) -> Callable[[mcap_scan.Chunk, str], None]:
        def report(chunk: mcap_scan.Chunk, reason: str) -> None:
            s = self.scans[k]
            if (s.path, chunk.offset) in self._damaged_chunks:
                return
            with open(s.path, "rb") as f:
                loss = mcap_scan.damaged_chunk_loss(f, s.path, chunk, reason)
            self._lost(k, loss)

        return report

    def messages(self, types: dict[str, str], start_ns: int | None, stop_ns: int | None) -> Iterator[BagMessage]:
        import heapq

        sources = []
        for k, s in enumerate(self.scans):
            cid_topic = self._cid_topic[k]
            wanted = [cid for cid, topic in cid_topic.items() if topic in types]
            if not wanted:
                continue
            sources.append(
                (
                    (t, k, cid_topic[cid], data)
                    for t, cid, data in mcap_scan.iter_messages(s, wanted, start_ns, stop_ns, self._on_damage(k))
                )
            )
        try:
            for t, _k, topic, data in (
                heapq.merge(*sources, key=lambda m: (m[0], m[1]))
                if len(sources) > 1
                else (sources[0] if sources else ())
            ):
                yield BagMessage(topic, types[topic], t, data)
        except OSError as exc:
            raise BagError(self.storage_files[0], exc.strerror or str(exc)) from None

    def verify(self, progress: Callable[[int, int], None] | None = None) -> dict[str, tuple[int, int, int]]:
        """Read and verify every chunk (and the data section CRCs): the damage found goes to ``losses`` and
        ``warnings``; ``topics[*].count``, ``message_count``, ``start_ns``/``end_ns`` become what the
        readers deliver. Returns topic -> (first, last log time ns, messages delivered)."""
        spans: dict[str, list[int]] = {}
        total = sum(s.size for s in self.scans)
        done = 0
        for k, s in enumerate(self.scans):
            cid_topic = self._cid_topic[k]
            report = self._on_damage(k)
            with open(s.path, "rb") as f:
                for chunk in s.chunks:
                    if progress is not None:
                        progress(done + chunk.offset, total)
                    try:
                        msgs = mcap_scan.load_chunk(f, chunk, s.channels)
                    except mcap_scan.ChunkDamage as exc:
                        report(chunk, str(exc))
                        continue
                    for t, cid, _ in msgs:
                        sp = spans.get(cid_topic[cid])
                        if sp is None:
                            spans[cid_topic[cid]] = [t, t, 1]
                        else:
                            sp[0], sp[1], sp[2] = min(sp[0], t), max(sp[1], t), sp[2] + 1
                for t, _off, _len, cid in s.loose:
                    sp = spans.setdefault(cid_topic[cid], [t, t, 0])
                    sp[0], sp[1], sp[2] = min(sp[0], t), max(sp[1], t), sp[2] + 1
            ok = mcap_scan.data_crc_matches(s, (lambda pos: progress(done + pos, total)) if progress else None)  # noqa: B023
            if ok is False:
                self._damage(
                    f"{s.path}: data section CRC mismatch: bytes outside the chunks (message indexes, "
                    "schema or metadata records) are damaged; the chunks were verified one by one"
                )
            done += s.size
        for name, info in self.topics.items():
            info.count = spans.get(name, (0, 0, 0))[2]
        self.message_count = sum(t.count for t in self.topics.values())
        firsts = [v[0] for v in spans.values()]
        lasts = [v[1] for v in spans.values()]
        self.start_ns, self.end_ns = (min(firsts), max(lasts)) if firsts else (0, 0)
        self.verified = True
        return {t: (a, b, n) for t, (a, b, n) in spans.items()}


McapScanStorage = McapStorage  # the name of the scanner-only back-end before every mcap file came here
