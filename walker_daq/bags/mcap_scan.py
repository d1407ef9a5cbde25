"""Tolerant MCAP scanner and summary writer: read and repair mcap files that were never closed.

An mcap file whose writer was killed has a valid beginning (magic, header, complete chunks with their
message indexes) and then, possibly, half a record -- but no data-end record, summary or footer, so
strict readers refuse it. :func:`scan` walks the records from the start and stops at the first one
that is incomplete or malformed (that offset and the reason are reported), collecting schemas,
channels, chunk positions, per-channel counts and metadata records. :func:`iter_messages` reads the
messages of a scan in time order (chunks are loaded lazily, like an indexed reader does), and
:func:`write_summary` truncates the file after the last good record and appends a data-end record,
an optional metadata record, the summary (schemas, channels, chunk indexes, metadata index,
statistics, summary offsets) and the footer, which makes the file a complete, indexed mcap again.

Record layout: https://mcap.dev/spec (opcode u8, length u64, body; strings u32-prefixed).
"""

from __future__ import annotations

import heapq
import os
import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterable, Iterator

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 1, 2, 3, 4, 5, 6, 7
OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA = 8, 9, 10, 11, 12
OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 13, 14, 15
MAX_RECORD = 1 << 34   # larger length fields are corruption


class McapError(ValueError):
    """The file is not an mcap file, or not a usable one (the message names the file)."""


@dataclass
class Chunk:
    offset: int                 # file offset of the chunk record (its opcode byte)
    length: int                 # whole record length (opcode + length field + body)
    start_time: int
    end_time: int
    uncompressed_size: int
    crc: int
    compression: str
    compressed_size: int
    data_offset: int            # file offset of the compressed bytes
    counts: dict[int, int] = field(default_factory=dict)          # channel id -> messages
    index_offsets: dict[int, int] = field(default_factory=dict)   # channel id -> message index record offset
    index_length: int = 0       # bytes of the message index records after the chunk
    indexed: bool = False       # message indexes complete


@dataclass
class Scan:
    path: Path
    size: int
    profile: str = ""
    library: str = ""
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)       # id -> (name, encoding, data)
    channels: dict[int, tuple[int, str, str, dict[str, str]]] = field(default_factory=dict)
    # ^ id -> (schema id, topic, message encoding, metadata)
    chunks: list[Chunk] = field(default_factory=list)
    loose: list[tuple[int, int, int, int]] = field(default_factory=list)   # unchunked: (log_time, offset, length, cid)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    good_end: int = 0           # end of the last complete record of the data section
    complete: bool = False      # data-end record found (the writer finished the data section)
    problem: str = ""           # why the scan stopped before the end of the file ("" = clean)

    @property
    def counts(self) -> dict[int, int]:
        out: dict[int, int] = {cid: 0 for cid in self.channels}
        for chunk in self.chunks:
            for cid, n in chunk.counts.items():
                out[cid] = out.get(cid, 0) + n
        for _, _, _, cid in self.loose:
            out[cid] = out.get(cid, 0) + 1
        return out

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    @property
    def start_time(self) -> int:
        times = [c.start_time for c in self.chunks if sum(c.counts.values())] + [m[0] for m in self.loose]
        return min(times) if times else 0

    @property
    def end_time(self) -> int:
        times = [c.end_time for c in self.chunks if sum(c.counts.values())] + [m[0] for m in self.loose]
        return max(times) if times else 0


# --- low level -----------------------------------------------------------------------------------------
def _u16(b: bytes, o: int) -> int:
    return struct.unpack_from("<H", b, o)[0]


def _u32(b: bytes, o: int) -> int:
    return struct.unpack_from("<I", b, o)[0]


def _u64(b: bytes, o: int) -> int:
    return struct.unpack_from("<Q", b, o)[0]


def _str(b: bytes, o: int) -> tuple[str, int]:
    n = _u32(b, o)
    if o + 4 + n > len(b):
        raise struct.error("string exceeds record")
    return b[o + 4:o + 4 + n].decode("utf-8"), o + 4 + n


def _bytes32(b: bytes, o: int) -> tuple[bytes, int]:
    n = _u32(b, o)
    if o + 4 + n > len(b):
        raise struct.error("byte array exceeds record")
    return b[o + 4:o + 4 + n], o + 4 + n


def _map(b: bytes, o: int) -> tuple[dict[str, str], int]:
    n = _u32(b, o)
    end = o + 4 + n
    if end > len(b):
        raise struct.error("map exceeds record")
    o += 4
    out = {}
    while o < end:
        k, o = _str(b, o)
        v, o = _str(b, o)
        out[k] = v
    return out, end


def parse_schema(body: bytes) -> tuple[int, tuple[str, str, bytes]]:
    sid = _u16(body, 0)
    name, o = _str(body, 2)
    enc, o = _str(body, o)
    data, o = _bytes32(body, o)
    return sid, (name, enc, data)


def parse_channel(body: bytes) -> tuple[int, tuple[int, str, str, dict[str, str]]]:
    cid, sid = _u16(body, 0), _u16(body, 2)
    topic, o = _str(body, 4)
    enc, o = _str(body, o)
    meta, o = _map(body, o)
    return cid, (sid, topic, enc, meta)


def decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from compression import zstd  # type: ignore[import-not-found]  # Python >= 3.14
        except ImportError:
            from backports import zstd  # type: ignore[no-redef]
        return zstd.decompress(data)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    raise McapError(f"unsupported chunk compression {compression!r}")


def read_chunk_records(f: BinaryIO, chunk: Chunk) -> bytes:
    f.seek(chunk.data_offset)
    data = f.read(chunk.compressed_size)
    if len(data) != chunk.compressed_size:
        raise McapError("chunk data truncated")
    raw = decompress(data, chunk.compression, chunk.uncompressed_size)
    if len(raw) != chunk.uncompressed_size:
        raise McapError("chunk size mismatch after decompression")
    if chunk.crc and zlib.crc32(raw) != chunk.crc:
        raise McapError("chunk CRC mismatch")
    return raw


def iter_records(buf: bytes) -> Iterator[tuple[int, int, bytes]]:
    """(opcode, offset in buf, body) of the records in a chunk's record data."""
    o, n = 0, len(buf)
    while o < n:
        if o + 9 > n:
            raise McapError(f"record header truncated at chunk offset {o}")
        op, length = buf[o], _u64(buf, o + 1)
        if o + 9 + length > n:
            raise McapError(f"record at chunk offset {o} exceeds the chunk")
        yield op, o, buf[o + 9:o + 9 + length]
        o += 9 + length


# --- scanning -------------------------------------------------------------------------------------------
def scan(path: Path | str, progress: Callable[[int], None] | None = None) -> Scan:
    """Walk an mcap file's data section; stop at its end or at the first incomplete/malformed record."""
    path = Path(path)
    size = path.stat().st_size
    result = Scan(path, size)
    with open(path, "rb") as f:
        magic = f.read(8)
        if magic != MAGIC:
            raise McapError(f"{path}: not an mcap file (bad magic {magic[:8]!r})" if magic
                            else f"{path}: empty file")
        head = f.read(9)
        if len(head) < 9 or head[0] != OP_HEADER:
            raise McapError(f"{path}: mcap header record missing or truncated")
        body = f.read(_u64(head, 1))
        try:
            result.profile, o = _str(body, 0)
            result.library, _ = _str(body, o)
        except struct.error:
            raise McapError(f"{path}: mcap header record truncated") from None
        pos = f.tell()
        result.good_end = pos
        last_chunk: Chunk | None = None
        while True:
            if progress is not None:
                progress(pos)
            head = f.read(9)
            if not head:
                break
            if len(head) < 9:
                result.problem = f"record header truncated at byte {pos}"
                break
            op, length = head[0], _u64(head, 1)
            if op == 0 or length > MAX_RECORD or pos + 9 + length > size:
                result.problem = (f"record at byte {pos} (opcode 0x{op:02x}, length {length}) is truncated"
                                  if op != 0 and pos + 9 + length > size and length <= MAX_RECORD
                                  else f"invalid record at byte {pos} (opcode 0x{op:02x}, length {length})")
                break
            end = pos + 9 + length
            try:
                if op == OP_CHUNK:
                    hdr = f.read(min(length, 4096))
                    start_t, end_t, usize, crc = struct.unpack_from("<QQQI", hdr, 0)
                    comp, o = _str(hdr, 28)
                    csize = _u64(hdr, o)
                    data_offset = pos + 9 + o + 8
                    if data_offset + csize > end:
                        raise struct.error("chunk data exceeds its record")
                    last_chunk = Chunk(pos, 9 + length, start_t, end_t, usize, crc, comp, csize, data_offset)
                    result.chunks.append(last_chunk)
                    f.seek(end)
                elif op == OP_MESSAGE_INDEX:
                    body = f.read(length)
                    cid = _u16(body, 0)
                    n = _u32(body, 2)
                    if 6 + n > len(body) or n % 16:
                        raise struct.error("message index entries exceed the record")
                    if last_chunk is not None:
                        last_chunk.index_offsets[cid] = pos
                        last_chunk.counts[cid] = n // 16
                        last_chunk.index_length = end - (last_chunk.offset + last_chunk.length)
                elif op in (OP_SCHEMA, OP_CHANNEL, OP_METADATA):
                    body = f.read(length)
                    if op == OP_SCHEMA:
                        sid, schema = parse_schema(body)
                        result.schemas[sid] = schema
                    elif op == OP_CHANNEL:
                        cid, channel = parse_channel(body)
                        result.channels[cid] = channel
                    else:
                        name, o = _str(body, 0)
                        result.metadata[name], _ = _map(body, o)
                    last_chunk = None if op == OP_METADATA else last_chunk
                elif op == OP_MESSAGE:
                    body = f.read(22)
                    cid, _seq, log_time = struct.unpack_from("<HIQ", body, 0)
                    result.loose.append((log_time, pos, 9 + length, cid))
                    f.seek(end)
                    last_chunk = None
                elif op in (OP_DATA_END, OP_FOOTER):
                    result.complete = op == OP_DATA_END
                    result.good_end = pos
                    break
                elif op in (OP_CHUNK_INDEX, OP_STATISTICS, OP_SUMMARY_OFFSET, OP_METADATA_INDEX, OP_ATTACHMENT_INDEX):
                    # summary records without a data-end record: the data section ended here
                    result.good_end = pos
                    break
                else:   # attachments, user records
                    f.seek(end)
                    last_chunk = None
            except (struct.error, UnicodeDecodeError, McapError) as exc:
                result.problem = f"malformed record at byte {pos} (opcode 0x{op:02x}): {exc}"
                break
            pos = end
            result.good_end = pos
        # chunks whose message indexes are missing (the writer died right after the chunk): count from content
        # A chunk's message indexes are complete when another record follows them; after the last chunk
        # of an unfinished file they may be cut short, so that chunk is always indexed from its content.
        for i, chunk in enumerate(result.chunks):
            expected_end = chunk.offset + chunk.length + chunk.index_length
            chunk.indexed = bool(chunk.index_offsets) and expected_end <= result.good_end \
                and (result.complete or i < len(result.chunks) - 1)
            # rosbags (like most writers) puts schema and channel records inside chunks: read a chunk's
            # records only when it is unindexed or carries a channel not seen yet (cheap otherwise)
            if not chunk.indexed or not chunk.counts or set(chunk.counts) - set(result.channels):
                try:
                    _index_chunk(f, chunk, result, recount=not chunk.indexed)
                except (McapError, struct.error) as exc:   # unreadable chunk: drop it and everything after
                    if not result.problem:
                        result.problem = f"chunk at byte {chunk.offset} unreadable: {exc}"
                    idx = result.chunks.index(chunk)
                    result.good_end = min(result.good_end, chunk.offset)
                    del result.chunks[idx:]
                    result.loose = [m for m in result.loose if m[1] < chunk.offset]
                    break
    return result


def _index_chunk(f: BinaryIO, chunk: Chunk, result: Scan, recount: bool = True) -> None:
    raw = read_chunk_records(f, chunk)
    counts: dict[int, int] = {}
    for op, _o, body in iter_records(raw):
        if op == OP_MESSAGE:
            cid = _u16(body, 0)
            counts[cid] = counts.get(cid, 0) + 1
        elif op == OP_SCHEMA:
            sid, schema = parse_schema(body)
            result.schemas[sid] = schema
        elif op == OP_CHANNEL:
            cid, channel = parse_channel(body)
            result.channels[cid] = channel
    if recount:
        chunk.counts = counts
        chunk.index_offsets = {}
        chunk.index_length = 0


def chunk_messages(f: BinaryIO, chunk: Chunk, wanted: set[int] | None, start: int | None,
                   stop: int | None) -> list[tuple[int, int, bytes]]:
    """(log_time, channel id, data) of one chunk, sorted by log_time (stable)."""
    raw = read_chunk_records(f, chunk)
    out = []
    for op, _o, body in iter_records(raw):
        if op != OP_MESSAGE:
            continue
        cid = _u16(body, 0)
        t = _u64(body, 6)
        if (wanted is None or cid in wanted) and (start is None or t >= start) and (stop is None or t < stop):
            out.append((t, cid, body[22:]))
    out.sort(key=lambda m: m[0])
    return out


def iter_messages(scan_: Scan, wanted: Iterable[int] | None = None, start: int | None = None,
                  stop: int | None = None) -> Iterator[tuple[int, int, bytes]]:
    """(log_time, channel id, data) of a scanned file in time order; chunks are read lazily."""
    wanted_set = set(wanted) if wanted is not None else None
    f = open(scan_.path, "rb")
    try:
        def chunk_source(seq: int, chunk: Chunk) -> Iterator[tuple[int, int, int, int, bytes]]:
            yield chunk.start_time, 0, seq, -1, b""          # sentinel: load only when its time comes
            for i, (t, cid, data) in enumerate(chunk_messages(f, chunk, wanted_set, start, stop)):
                yield t, 1, seq, cid, data

        sources: list[Iterator[Any]] = []
        for seq, chunk in enumerate(scan_.chunks):
            if wanted_set is not None and not any(chunk.counts.get(c, 0) for c in wanted_set):
                continue
            if (start is not None and chunk.end_time < start) or (stop is not None and chunk.start_time >= stop):
                continue
            sources.append(chunk_source(seq, chunk))
        if scan_.loose:
            def loose_source() -> Iterator[tuple[int, int, int, int, bytes]]:
                for t, off, length, cid in sorted(scan_.loose):
                    if (wanted_set is None or cid in wanted_set) and (start is None or t >= start) \
                            and (stop is None or t < stop):
                        f.seek(off + 9)
                        body = f.read(length - 9)
                        yield t, 1, len(scan_.chunks), cid, body[22:]
            sources.append(loose_source())
        for t, kind, _seq, cid, data in heapq.merge(*sources, key=lambda m: (m[0], m[1], m[2])):
            if kind:
                yield t, cid, data
    finally:
        f.close()


# --- writing the summary ---------------------------------------------------------------------------------
def _w_str(bio: BytesIO, s: str) -> None:
    b = s.encode("utf-8")
    bio.write(struct.pack("<I", len(b)))
    bio.write(b)


def _w_map(bio: BytesIO, m: dict[str, str]) -> None:
    sub = BytesIO()
    for k, v in m.items():
        _w_str(sub, k)
        _w_str(sub, v)
    bio.write(struct.pack("<I", sub.tell()))
    bio.write(sub.getvalue())


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _schema_record(sid: int, schema: tuple[str, str, bytes]) -> bytes:
    bio = BytesIO()
    bio.write(struct.pack("<H", sid))
    _w_str(bio, schema[0])
    _w_str(bio, schema[1])
    bio.write(struct.pack("<I", len(schema[2])))
    bio.write(schema[2])
    return _record(OP_SCHEMA, bio.getvalue())


def _channel_record(cid: int, channel: tuple[int, str, str, dict[str, str]]) -> bytes:
    bio = BytesIO()
    bio.write(struct.pack("<HH", cid, channel[0]))
    _w_str(bio, channel[1])
    _w_str(bio, channel[2])
    _w_map(bio, channel[3])
    return _record(OP_CHANNEL, bio.getvalue())


def _message_index_records(f: BinaryIO, chunk: Chunk, base: int) -> bytes:
    """Message index records for a chunk (regenerated from its content); sets chunk.index_* (at ``base``)."""
    raw = read_chunk_records(f, chunk)
    per: dict[int, list[tuple[int, int]]] = {}
    for op, o, body in iter_records(raw):
        if op == OP_MESSAGE:
            per.setdefault(_u16(body, 0), []).append((_u64(body, 6), o))
    out = BytesIO()
    chunk.index_offsets, chunk.counts = {}, {}
    for cid, entries in per.items():
        chunk.index_offsets[cid] = base + out.tell()
        chunk.counts[cid] = len(entries)
        body = struct.pack("<HI", cid, 16 * len(entries)) + b"".join(struct.pack("<QQ", t, o) for t, o in entries)
        out.write(_record(OP_MESSAGE_INDEX, body))
    chunk.index_length = out.tell()
    chunk.indexed = True
    return out.getvalue()


def write_summary(scan_: Scan, metadata: dict[str, dict[str, str]] | None = None) -> int:
    """Make ``scan_.path`` a complete mcap file: cut after the last good record, append the summary.

    ``metadata``: metadata records to write (name -> map), e.g. rosbag2's ``serialized_metadata``;
    replaces those found by the scan. Returns the number of bytes cut off the end.
    """
    path = scan_.path
    cut = scan_.size - scan_.good_end
    with open(path, "r+b") as f:
        end = scan_.good_end
        tail = b""
        if scan_.chunks and not scan_.chunks[-1].indexed:
            last = scan_.chunks[-1]
            end = last.offset + last.length
            tail = _message_index_records(f, last, end)
        f.seek(end)
        f.truncate()
        if tail:
            f.write(tail)
        f.write(_record(OP_DATA_END, struct.pack("<I", 0)))
        meta_entries = []
        for name, values in (metadata if metadata is not None else scan_.metadata).items():
            off = f.tell()
            bio = BytesIO()
            _w_str(bio, name)
            _w_map(bio, values)
            f.write(_record(OP_METADATA, bio.getvalue()))
            meta_entries.append((off, f.tell() - off, name))
        groups: list[tuple[int, int, int]] = []
        summary_start = f.tell()

        def group(op: int, records: list[bytes]) -> None:
            if records:
                start = f.tell()
                for r in records:
                    f.write(r)
                groups.append((op, start, f.tell() - start))

        group(OP_SCHEMA, [_schema_record(sid, s) for sid, s in sorted(scan_.schemas.items())])
        group(OP_CHANNEL, [_channel_record(cid, c) for cid, c in sorted(scan_.channels.items())])
        chunk_records = []
        for c in scan_.chunks:
            bio = BytesIO()
            bio.write(struct.pack("<QQQQ", c.start_time, c.end_time, c.offset, c.length))
            offsets = b"".join(struct.pack("<HQ", cid, off) for cid, off in sorted(c.index_offsets.items()))
            bio.write(struct.pack("<I", len(offsets)))
            bio.write(offsets)
            bio.write(struct.pack("<Q", c.index_length))
            _w_str(bio, c.compression)
            bio.write(struct.pack("<QQ", c.compressed_size, c.uncompressed_size))
            chunk_records.append(_record(OP_CHUNK_INDEX, bio.getvalue()))
        group(OP_CHUNK_INDEX, chunk_records)
        meta_index = []
        for off, length, name in meta_entries:
            bio = BytesIO()
            bio.write(struct.pack("<QQ", off, length))
            _w_str(bio, name)
            meta_index.append(_record(OP_METADATA_INDEX, bio.getvalue()))
        group(OP_METADATA_INDEX, meta_index)
        counts = scan_.counts
        stats = BytesIO()
        stats.write(struct.pack("<QHIIII", sum(counts.values()), len(scan_.schemas), len(scan_.channels), 0,
                                len(meta_entries), len(scan_.chunks)))
        stats.write(struct.pack("<QQ", scan_.start_time, scan_.end_time))
        cm = b"".join(struct.pack("<HQ", cid, n) for cid, n in sorted(counts.items()))
        stats.write(struct.pack("<I", len(cm)))
        stats.write(cm)
        group(OP_STATISTICS, [_record(OP_STATISTICS, stats.getvalue())])
        summary_offset_start = f.tell()
        for op, start, length in groups:
            f.write(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, start, length)))
        f.write(_record(OP_FOOTER, struct.pack("<QQI", summary_start, summary_offset_start, 0)))
        f.write(MAGIC)
        f.flush()
        os.fsync(f.fileno())
    return cut
