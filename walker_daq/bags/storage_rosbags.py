"""Storage back-end: a well-formed bag, read with rosbags (every rosbag2 variant it supports: mcap, sqlite3,
split files, compression)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2 import Reader, ReaderError

from . import mcap_scan
from .storage import BagError, BagMessage, Storage, TopicInfo, load_yaml, normalize_type, storage_files_in
from .storage_mcap import apply_serialized_metadata
from .storage_sqlite3 import file_custom_data

# what rosbags raises for a bag it cannot read as complete (the reader then tries the tolerant back-ends)
OPEN_ERRORS = (ReaderError, OSError, KeyError, ValueError, AssertionError)


class RosbagsStorage(Storage):
    """Raises one of :data:`OPEN_ERRORS` when rosbags refuses the bag, BagError for a bag it cannot be."""

    def __init__(self, p: Path, warnings: list[str]):
        super().__init__(warnings)
        self.path = p
        reader = Reader(p)
        reader.open()
        self.reader: Reader | None = reader
        self.conns: dict[str, list] = {}
        try:
            self._describe(p)
        except BaseException:
            self.close()
            raise

    def _describe(self, p: Path) -> None:
        reader = self.reader
        assert reader is not None  # described right after opening
        if p.is_dir():
            info = (load_yaml((p / "metadata.yaml").read_text()) or {}).get("rosbag2_bagfile_information", {})
            self.storage = str(info.get("storage_identifier", "")) or ("mcap" if any(p.glob("*.mcap")) else "sqlite3")
            self.storage_files = [p / Path(f).name for f in info.get("relative_file_paths", [])] or storage_files_in(p)
        else:
            self.storage = "mcap" if p.suffix == ".mcap" else "sqlite3"
            self.storage_files = [p]
        self.start_ns = reader.start_time if reader.message_count else 0
        self.end_ns = reader.end_time - 1 if reader.message_count else 0
        self.message_count = reader.message_count
        self.ros_distro = reader.ros_distro or ""
        self.custom_data = dict(getattr(reader.storage.metadata, "custom", None) or {})
        for conn in reader.connections:
            self.conns.setdefault(conn.topic, []).append(conn)
            fmt = getattr(conn.msgdef.format, "name", "MSG")
            ext = conn.ext
            assert isinstance(ext, ConnectionExtRosbag2)  # rosbag2's Reader: rosbag2 connections
            info = self.topics.get(conn.topic)
            if info is None:
                self.topics[conn.topic] = TopicInfo(
                    conn.topic,
                    normalize_type(conn.msgtype),
                    conn.msgcount,
                    list(ext.offered_qos_profiles),
                    conn.msgdef.data,
                    "ros2msg" if fmt == "MSG" else "ros2idl",
                    conn.digest,
                    ext.serialization_format,
                )
            elif info.msgtype != normalize_type(conn.msgtype):
                raise BagError(p, f"topic {conn.topic} is recorded with two types ({info.msgtype} and {conn.msgtype})")
            else:
                info.count += conn.msgcount
        if self.storage == "sqlite3" and not self.custom_data and not p.is_dir():
            self.custom_data.update(file_custom_data(p))  # a .db3 file read without metadata.yaml
        if self.storage == "mcap" and not self.custom_data:
            # an mcap file read without metadata.yaml: rosbag2 stores custom_data in a metadata record
            for f in self.storage_files[:1]:
                try:
                    apply_serialized_metadata(mcap_scan.scan(f), self.topics, self.custom_data)
                except (mcap_scan.McapError, OSError):
                    pass

    def messages(self, types: dict[str, str], start_ns: int | None, stop_ns: int | None) -> Iterator[BagMessage]:
        conns = [c for t in types for c in self.conns.get(t, [])]
        if not conns or self.reader is None:
            return
        try:
            for conn, t, data in self.reader.messages(conns, start=start_ns, stop=stop_ns):
                yield BagMessage(conn.topic, types[conn.topic], t, bytes(data))
        except ReaderError as exc:
            raise BagError(self.storage_files[0] if self.storage_files else self.path, str(exc)) from None

    def close(self) -> None:
        if self.reader is not None:
            try:
                self.reader.close()
            except Exception:  # noqa: BLE001 - best effort: the storage may be damaged
                pass
            self.reader = None
