"""Storage back-end: an mcap file that rosbags refuses (not closed, truncated tail), read with the tolerant
scanner of :mod:`walker_daq.bags.mcap_scan`: everything up to the damage is read."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterator

from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import parse_qos

from . import mcap_scan
from .storage import BagError, BagMessage, Storage, TopicInfo, load_yaml, normalize_type


def apply_serialized_metadata(s: mcap_scan.Scan, topics: dict[str, TopicInfo], custom_data: dict[str, str]) -> None:
    """custom_data and type hashes from the ``rosbag2`` metadata record of an mcap file (best effort)."""
    text = s.metadata.get("rosbag2", {}).get("serialized_metadata")
    if not text:
        return
    try:
        data = load_yaml(text) or {}
        info = data.get("rosbag2_bagfile_information", data)
        custom_data.update(info.get("custom_data") or {})
        for entry in info.get("topics_with_message_count") or []:
            tm = entry.get("topic_metadata", {})
            t = topics.get(tm.get("name"))
            if t is not None and not t.digest:
                t.digest = tm.get("type_description_hash", "") or ""
    except Exception:  # noqa: BLE001 - best effort
        pass


class McapScanStorage(Storage):
    """``progress(bytes_scanned, file_size)`` while scanning; ``typestore``: for the RIHS01 hashes the file lacks."""

    def __init__(self, f: Path, warnings: list[str], typestore: Any,
                 progress: Callable[[int, int], None] | None = None):
        super().__init__(warnings)
        self.storage = "mcap"
        self.storage_files = [f]
        try:
            size = f.stat().st_size
            s = mcap_scan.scan(f, (lambda pos: progress(pos, size)) if progress else None)
        except mcap_scan.McapError as exc:
            raise BagError(f, str(exc).split(": ", 1)[-1]) from None
        except OSError as exc:
            raise BagError(f, exc.strerror or str(exc)) from None
        if s.profile != "ros2":
            raise BagError(f, f"mcap profile {s.profile!r} is not ros2 (not a ROS 2 bag)")
        self.scan = s
        if s.problem:
            lost = max(0, f.stat().st_size - s.good_end)
            warnings.append(f"{f}: {s.problem}: the last {lost} bytes are skipped, everything before is read"
                            + (" (the file grows: still being recorded?)" if f.stat().st_size > s.size else ""))
        elif not s.complete:
            warnings.append(f"{f}: not closed (no summary): reading the {s.message_count} messages written before")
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
                                           data.decode("utf-8", "replace"), senc or "ros2msg", "", enc)
        self.message_count = s.message_count
        self.start_ns, self.end_ns = (s.start_time, s.end_time) if s.message_count else (0, 0)
        apply_serialized_metadata(s, self.topics, self.custom_data)
        for t in self.topics.values():
            if not t.digest and t.msgtype in typestore.fielddefs:
                try:
                    t.digest = typestore.hash_rihs01(t.msgtype)
                except Exception:  # noqa: BLE001
                    pass

    def messages(self, types: dict[str, str], start_ns: int | None, stop_ns: int | None) -> Iterator[BagMessage]:
        cid_topic = {cid: self.scan.channels[cid][1] for cid in self.scan.channels}
        wanted = [cid for cid, topic in cid_topic.items() if topic in types]
        try:
            for t, cid, data in mcap_scan.iter_messages(self.scan, wanted, start_ns, stop_ns):
                topic = cid_topic[cid]
                yield BagMessage(topic, types[topic], t, data)
        except mcap_scan.McapError as exc:
            raise BagError(self.scan.path, str(exc)) from None
