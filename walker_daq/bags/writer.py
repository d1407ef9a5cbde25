"""Crash-safe rosbag2 writer (mcap or sqlite3) on top of ``rosbags``.

:class:`BagWriter` wraps :class:`rosbags.rosbag2.Writer` and adds what a long recording needs:

* **Periodic flush.** The rosbags mcap storage keeps a chunk in memory until it exceeds 1 MiB and its
  sqlite3 storage commits only at close, so a killed process would lose seconds (mcap) or everything
  (sqlite3). Here the pending mcap chunk is closed and written through to the OS, and the sqlite3
  transaction committed, every ``flush_period`` seconds (default 0.5 s) and at every
  :meth:`BagWriter.flush`. After a SIGKILL the file holds everything up to the last flush; the mcap
  file then lacks its summary/footer and the bag its ``metadata.yaml``: ``walker-bag repair`` (or
  :func:`walker_daq.bags.repair.repair_bag`) rebuilds both, and the readers of this package read
  such a bag without repair (with a warning).
* **Integrity.** Every mcap chunk carries the CRC32 of its records, the data-end record the CRC of the
  data section, the footer the CRC of the summary (rosbags writes 0, "none", everywhere); chunks are
  compressed with ``compression`` (:data:`COMPRESSIONS`, default zstd level 1: README.md of this package
  says why, with the measured cost). The readers verify them (:mod:`walker_daq.bags.storage_mcap`).
* **Write-through, bounded memory.** Nothing but the current chunk (< 1 MiB + one flush period) and
  one chunk-index entry per closed chunk is held in memory.
* **Storage errors** (disk full, I/O error, path not writable) raise :class:`BagWriteError` with the
  path and the reason; after a failed write the writer closes what it has as well as it can
  (a space reserve file kept in the bag directory is released to make room for the summary), so the
  data written before the failure stays readable.

Message definitions and RIHS01 type hashes of every topic go into the bag (mcap schemas, sqlite3
``message_definitions``, ``metadata.yaml``), from a typestore (:mod:`walker_daq.bags.typestore`).
Trial metadata goes into ``metadata.yaml`` ``custom_data`` (via ``Writer.set_custom_data``, rosbags
>= 0.10) -- see :mod:`walker_daq.bags.metadata` for the latched-topic copy.
"""

from __future__ import annotations

import errno
import os
import struct
import threading
import time
import zlib
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from io import BytesIO
from pathlib import Path
from typing import Any, Literal, NoReturn, cast

from rosbags.interfaces import Connection, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Writer, WriterError
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from walker_ros.contract import QosSpec

from ..errors import WalkerDaqError
from . import mcap_scan
from .repair import RESERVE_NAME, repair_bag
from .typestore import walker_typestore

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
# mcap chunk compression (rosbag2's mcap plugin: none by default; Foxglove's writers: zstd). The default and
# its measured cost: README.md of this package, bench/bench_record.py --compression.
COMPRESSIONS = ("none", "zstd", "lz4")
DEFAULT_COMPRESSION = "zstd"
ZSTD_LEVEL = 1  # zstd's fastest regular level: most of the size gain at the least CPU
RESERVE_BYTES = 4 << 20


class BagWriteError(WalkerDaqError, RuntimeError):
    """Writing the bag failed (disk full, I/O error, unwritable path, ...). ``str()`` names the file."""

    def __init__(self, path: Path | str, reason: str, errno_: int | None = None):
        super().__init__(f"{path}: {reason}")
        self.path = Path(path)
        self.reason = reason
        self.errno = errno_


def _reason(exc: BaseException) -> str:
    if isinstance(exc, OSError):
        if exc.errno == errno.ENOSPC:
            return "no space left on device"
        return exc.strerror or str(exc)
    return str(exc)


class _CrcFile:
    """The mcap file being written, with a running CRC32 of every byte (the data section CRC)."""

    def __init__(self, raw: Any, crc: int):
        self.raw = raw
        self.crc = crc

    def write(self, data: Any) -> int:
        self.crc = zlib.crc32(data, self.crc)
        return self.raw.write(data)

    def tell(self) -> int:
        return self.raw.tell()

    def flush(self) -> None:
        self.raw.flush()

    def close(self) -> None:
        self.raw.close()


def _compressor(name: str) -> Callable[[bytes], bytes]:
    if name == "zstd":
        try:
            from compression import zstd  # Python >= 3.14
        except ImportError:
            from backports import zstd
        return lambda data: zstd.compress(data, ZSTD_LEVEL)
    if name == "lz4":
        import lz4.frame

        return lz4.frame.compress
    return lambda data: data


class _FlushingMcap(McapWriter):
    """rosbags' mcap storage with chunk CRCs, the data section and summary CRCs, chunk compression
    (:data:`COMPRESSIONS`), and an explicit flush (close the pending chunk, write it to the OS).

    rosbags writes CRC 0 ("none") everywhere and compresses only with zstd (its STORAGE mode): the chunk
    record, the summary and the footer are written here instead (:func:`mcap_scan.write_tail`)."""

    # the file behind a running CRC: McapWriter only writes, tells, flushes and closes it
    bio: _CrcFile  # type: ignore[assignment]  # McapWriter declares a BufferedWriter

    def __init__(self, path: Path, compression: Any) -> None:
        super().__init__(path, compression)
        self.bio.flush()
        self.bio = _CrcFile(self.bio, zlib.crc32(self.path.read_bytes()))  # magic + header, written by rosbags
        self.set_compression("none")
        self._chunk_index: list[mcap_scan.Chunk] = []
        self._channel_meta: dict[int, dict[str, str]] = {}

    def set_compression(self, name: str) -> None:
        if name not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {name!r}")
        self.compression = "" if name == "none" else name
        self.compressor = _compressor(self.compression)

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        super().add_connection(connection, offered_qos_profiles)
        self._channel_meta[connection.id] = {"offered_qos_profiles": offered_qos_profiles}

    def close_chunk(self) -> None:
        raw = self.chunk.bio.getvalue()
        comp = self.compression
        data = self.compressor(raw) if comp else raw
        if comp and len(data) >= len(raw):  # as mcap's writers: no gain, stored uncompressed
            comp, data = "", raw
        crc = zlib.crc32(raw)
        start_t, end_t = self.chunk.message_start_time, self.chunk.message_end_time
        header = (
            struct.pack("<QQQI", start_t, end_t, len(raw), crc)
            + struct.pack("<I", len(comp))
            + comp.encode()
            + struct.pack("<Q", len(data))
        )
        offset = self.bio.tell()
        self.bio.write(struct.pack("<BQ", 0x06, len(header) + len(data)))
        self.bio.write(header)
        self.bio.write(data)
        end = self.bio.tell()
        chunk = mcap_scan.Chunk(
            offset, end - offset, start_t, end_t, len(raw), crc, comp, len(data), offset + 9 + len(header)
        )
        for cid, msgs in self.chunk.msgs.items():
            chunk.index_offsets[cid] = self.bio.tell()
            chunk.counts[cid] = len(msgs)
            body = struct.pack("<HI", cid, len(msgs) * 16) + b"".join(struct.pack("<QQ", t, o) for t, o in msgs)
            self.bio.write(struct.pack("<BQ", 0x07, len(body)))
            self.bio.write(body)
        chunk.index_length = self.bio.tell() - end
        self._chunk_index.append(chunk)
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def close(self, version: int, metadata: str) -> None:
        _ = version
        if self.chunk.bio.tell():
            self.close_chunk()
        sids = {sc.name: sc.id for sc in self.schemas}
        schemas = {
            sc.id: (sc.name, sc.encoding, sc.data.encode() if isinstance(sc.data, str) else bytes(sc.data))
            for sc in self.schemas
        }
        channels = {
            ch.id: (sids[ch.schema], ch.topic, ch.message_encoding, self._channel_meta.get(ch.id, {}))
            for ch in self.channels
        }
        count = sum(self.channel_stats.values())
        mcap_scan.write_tail(
            self.bio,
            schemas=schemas,
            channels=channels,
            chunks=self._chunk_index,
            counts=dict(self.channel_stats),
            start_time=self.message_start_time if count else 0,
            end_time=self.message_end_time if count else 0,
            metadata={"rosbag2": {"serialized_metadata": metadata}},
            data_crc=self.bio.crc,
        )
        self.bio.close()

    def flush(self) -> None:
        if self.chunk.msgs:  # (schema/channel records alone stay pending until the first message)
            self.close_chunk()
        self.bio.flush()

    def abort(self) -> None:
        try:
            self.bio.close()
        except OSError:  # the buffer could not be written: drop it, the fd is closed anyway
            pass


class _FlushingSqlite(Sqlite3Writer):
    """rosbags' sqlite3 storage with a periodic commit (the original commits only at close)."""

    def flush(self) -> None:
        self.conn.commit()


# The subclasses use rosbags 0.11.x internals (McapWriter.close_chunk/.chunk/.bio, Sqlite3Writer.conn):
# fail loudly at import time if a rosbags upgrade removed them, instead of silently losing crash safety.
if not callable(getattr(McapWriter, "close_chunk", None)) or not hasattr(
    McapWriter, "add_connection"
):  # pragma: no cover
    raise ImportError(
        "walker_daq.bags.writer: the installed rosbags lacks McapWriter.close_chunk "
        "(tested with rosbags 0.11.9); pin rosbags as in requirements.txt"
    )


class _Writer(Writer):
    STORAGE_PLUGINS = {StoragePlugin.SQLITE3: _FlushingSqlite, StoragePlugin.MCAP: _FlushingMcap}


def qos_from_profile(profile: Any) -> Qos:
    """rosbags Qos from a contract QosSpec, an rclpy QoSProfile, or a Qos (returned unchanged)."""
    if isinstance(profile, Qos):
        return profile
    never = QosTime(0, 0)
    if isinstance(profile, QosSpec):
        # as rclpy's QoSProfile of the same spec: deadline/lifespan/lease "never", liveliness system default
        return Qos(
            QosHistory.KEEP_LAST if profile.history == "keep_last" else QosHistory.KEEP_ALL,
            profile.depth,
            QosReliability.RELIABLE if profile.reliability == "reliable" else QosReliability.BEST_EFFORT,
            QosDurability.TRANSIENT_LOCAL if profile.latched else QosDurability.VOLATILE,
            never,
            never,
            QosLiveliness.SYSTEM_DEFAULT,
            never,
            False,
        )

    def dur(d: Any) -> QosTime:
        ns = int(getattr(d, "nanoseconds", 0) or 0)
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000) if ns else never

    hist = int(getattr(profile.history, "value", profile.history))
    rel = int(getattr(profile.reliability, "value", profile.reliability))
    durab = int(getattr(profile.durability, "value", profile.durability))
    live = int(getattr(profile.liveliness, "value", profile.liveliness))
    return Qos(
        QosHistory(hist),
        int(profile.depth),
        QosReliability(rel),
        QosDurability(durab),
        dur(profile.deadline),
        dur(profile.lifespan),
        QosLiveliness(live),
        dur(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


def default_qos(reliable: bool = True, transient_local: bool = False, depth: int = 1000) -> Qos:
    never = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        never,
        never,
        QosLiveliness.AUTOMATIC,
        never,
        False,
    )


class BagWriter:
    """Write a rosbag2 bag (directory ``path``, which must not exist) message by message.

    >>> w = BagWriter("trial_L4", storage="mcap", custom_data={"walker_trial": "{...}"})
    >>> w.add_topic("walker/encoders", "sensor_msgs/msg/JointState", qos=SENSOR_QOS)
    >>> w.write("walker/encoders", stamp_ns, cdr_bytes)
    >>> w.close()

    Thread-safe (one lock). ``flush_period``: seconds between automatic flushes (checked on every
    write and by :meth:`flush_if_due`; call that from a timer when messages may stop arriving).
    """

    def __init__(
        self,
        path: Path | str,
        *,
        storage: str = "mcap",
        typestore: Any = None,
        flush_period: float = 0.5,
        custom_data: Mapping[str, str] | None = None,
        version: Literal[8, 9] = 9,
        reserve_bytes: int = RESERVE_BYTES,
        compression: str = DEFAULT_COMPRESSION,
    ):
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}")
        self.compression = compression if storage == "mcap" else "none"
        self.path = Path(path)
        self.storage = storage
        self.typestore = typestore if typestore is not None else walker_typestore()
        self.flush_period = float(flush_period)
        self._lock = threading.RLock()
        self._conns: dict[str, Connection] = {}
        if self.path.exists():
            raise BagWriteError(self.path, "exists already (a bag is never overwritten)", errno.EEXIST)
        self._writer = _Writer(self.path, version=version, storage_plugin=STORAGES[storage])
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        try:
            self._writer.open()
        except (OSError, WriterError) as exc:
            raise BagWriteError(
                self.path, f"cannot create the bag: {_reason(exc)}", getattr(exc, "errno", None)
            ) from exc
        if storage == "mcap":
            cast(_FlushingMcap, self._writer.storage).set_compression(self.compression)
        self._reserve = self.path / RESERVE_NAME
        if reserve_bytes > 0:
            try:  # room to close the bag cleanly when the disk fills up
                with open(self._reserve, "wb") as f:
                    f.truncate(0)
                    f.write(b"\0" * reserve_bytes)
            except OSError:
                self._remove_reserve()
        self.failed: BagWriteError | None = None
        self.closed = False
        self.messages_written = 0
        self.bytes_written = 0
        self._last_flush = time.monotonic()
        self.last_timestamp = -1
        self.out_of_order = 0

    # ------------------------------------------------------------------------------------------
    @property
    def storage_file(self) -> Path:
        return self.path / f"{self.path.name}.{'mcap' if self.storage == 'mcap' else 'db3'}"

    @property
    def topics(self) -> dict[str, str]:
        return {t: c.msgtype for t, c in self._conns.items()}

    def set_custom_data(self, key: str, value: str) -> None:
        """Set ``metadata.yaml`` custom_data[key] (written at close)."""
        with self._lock:
            self._writer.set_custom_data(key, value)

    def add_topic(
        self, topic: str, msgtype: str, qos: Any = None, *, msgdef: str | None = None, rihs01: str | None = None
    ) -> Connection:
        """Register ``topic`` of ``msgtype`` (e.g. ``sensor_msgs/msg/Imu``); idempotent for the same type."""
        with self._lock:
            self._check()
            if topic in self._conns:
                if self._conns[topic].msgtype != msgtype:
                    raise ValueError(
                        f"{self.path}: topic {topic} already has type {self._conns[topic].msgtype}, not {msgtype}"
                    )
                return self._conns[topic]
            profiles: Sequence[Qos] = [qos_from_profile(qos)] if qos is not None else []
            kwargs: dict[str, Any] = {"offered_qos_profiles": profiles}
            if msgdef is not None and rihs01 is not None:
                kwargs.update(msgdef=msgdef, rihs01=rihs01)
            else:
                if msgtype not in self.typestore.fielddefs:
                    raise ValueError(
                        f"{self.path}: unknown message type {msgtype!r} for topic {topic} "
                        "(not in the ROS 2 Kilted + walker_msgs typestore)"
                    )
                kwargs["typestore"] = self.typestore
            try:
                conn = self._writer.add_connection(topic, msgtype, **kwargs)
            except OSError as exc:
                self._fail(exc)
            self._conns[topic] = conn
            return conn

    def write(self, topic: str | Connection, timestamp: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message with bag timestamp ``timestamp`` (ns)."""
        with self._lock:
            self._check()
            conn = topic if isinstance(topic, Connection) else self._conns[topic]
            if timestamp < self.last_timestamp:
                self.out_of_order += 1
            else:
                self.last_timestamp = timestamp
            try:
                self._writer.write(conn, int(timestamp), data)
                self.messages_written += 1
                self.bytes_written += len(data)
                if time.monotonic() - self._last_flush >= self.flush_period:
                    self._flush_locked()
            except OSError as exc:
                self._fail(exc)

    def flush(self) -> None:
        """Write everything received so far through to the OS (survives a SIGKILL of this process)."""
        with self._lock:
            self._check()
            try:
                self._flush_locked()
            except OSError as exc:
                self._fail(exc)

    def flush_if_due(self) -> None:
        with self._lock:
            if not self.closed and self.failed is None and time.monotonic() - self._last_flush >= self.flush_period:
                self.flush()

    def _flush_locked(self) -> None:
        cast("_FlushingMcap | _FlushingSqlite", self._writer.storage).flush()  # open (STORAGE_PLUGINS)
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Finish the bag: mcap summary/footer or sqlite3 commit, then ``metadata.yaml``."""
        with self._lock:
            if self.closed:
                return
            if self.failed is not None:
                self.closed = True
                return
            self._remove_reserve()
            try:
                self._writer.close()
            except OSError as exc:
                self._fail(exc)
            finally:
                self.closed = True

    def abort(self) -> None:
        """Stop without finishing (the bag then needs ``repair``)."""
        with self._lock:
            if not self.closed:
                self._writer.abort()
                self.closed = True
            self._remove_reserve()

    # ------------------------------------------------------------------------------------------
    def _check(self) -> None:
        if self.failed is not None:
            raise self.failed
        if self.closed:
            raise BagWriteError(self.path, "the bag is closed")

    def _remove_reserve(self) -> None:
        try:
            os.unlink(self._reserve)
        except OSError:
            pass

    def _fail(self, exc: BaseException) -> NoReturn:
        """A storage error: keep what was written readable, then raise BagWriteError."""
        error = BagWriteError(
            self.path,
            f"writing {self.storage_file.name} failed: {_reason(exc)}; recording stopped, "
            "the data written before stays readable",
            getattr(exc, "errno", None),
        )
        self.failed = error
        try:
            self._writer.abort()
        except Exception:  # noqa: BLE001 - already failing: the repair below works from the file
            pass
        self.closed = True
        self._remove_reserve()
        try:  # truncate the half-written tail, write the summary and metadata.yaml
            repair_bag(self.path, quiet=True)
        except Exception as repair_exc:  # noqa: BLE001
            error.reason += f" (closing it failed too: {repair_exc}; run `walker-bag repair {self.path}` later)"
            error.args = (f"{self.path}: {error.reason}",)
        raise error from exc

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            try:
                self.close()
            except Exception:  # noqa: BLE001
                pass
