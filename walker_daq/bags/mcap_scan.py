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
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO, Protocol

from ..errors import WalkerDaqError

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 1, 2, 3, 4, 5, 6, 7
OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA = 8, 9, 10, 11, 12
OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 13, 14, 15
MAX_RECORD = 1 << 34  # larger length fields are corruption


class TailFile(Protocol):
    """What :func:`write_tail` writes to: a binary file, or the recorder's CRC-counting one."""

    def write(self, data: bytes, /) -> int: ...

    def tell(self) -> int: ...


class McapError(WalkerDaqError, ValueError):
    """The file is not an mcap file, or not a usable one (the message names the file)."""


@dataclass
class Chunk:
    offset: int  # file offset of the chunk record (its opcode byte)
    length: int  # whole record length (opcode + length field + body)
    start_time: int
    end_time: int
    uncompressed_size: int
    crc: int  # CRC32 of the uncompressed records (0: none; -1: not read yet)
    compression: str
    compressed_size: int
    data_offset: int  # file offset of the compressed bytes
    counts: dict[int, int] = field(default_factory=dict)  # channel id -> messages
    index_offsets: dict[int, int] = field(default_factory=dict)  # channel id -> message index record offset
    index_length: int = 0  # bytes of the message index records after the chunk
    indexed: bool = False  # message indexes complete


@dataclass
class Scan:
    path: Path
    size: int
    profile: str = ""
    library: str = ""
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)  # id -> (name, encoding, data)
    channels: dict[int, tuple[int, str, str, dict[str, str]]] = field(default_factory=dict)
    # ^ id -> (schema id, topic, message encoding, metadata)
    chunks: list[Chunk] = field(default_factory=list)
    loose: list[tuple[int, int, int, int]] = field(default_factory=list)  # unchunked: (log_time, offset, length, cid)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    good_end: int = 0  # end of the last complete record of the data section
    complete: bool = False  # data-end record found (the writer finished the data section)
    problem: str = ""  # why the scan stopped before the end of the file ("" = clean)
    losses: list[Loss] = field(default_factory=list)  # spans skipped while scanning (damage, tail)
    duplicates: list[str] = field(default_factory=list)  # repeated chunks that were skipped
    data_crc: int = 0  # the data-end record's data section CRC (0: none written)
    data_end: int | None = None  # offset of the data-end record
    stat_counts: dict[int, int] | None = None  # the statistics record's per-channel counts (summary only)
    stat_times: tuple[int, int] | None = None

    @property
    def counts(self) -> dict[int, int]:
        if self.stat_counts is not None:
            return {**{cid: 0 for cid in self.channels}, **self.stat_counts}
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
        if self.stat_times is not None:
            return self.stat_times[0] if self.message_count else 0
        times = [c.start_time for c in self.chunks if sum(c.counts.values())] + [m[0] for m in self.loose]
        return min(times) if times else 0

    @property
    def end_time(self) -> int:
        if self.stat_times is not None:
            return self.stat_times[1] if self.message_count else 0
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
    return b[o + 4 : o + 4 + n].decode("utf-8"), o + 4 + n


def _bytes32(b: bytes, o: int) -> tuple[bytes, int]:
    n = _u32(b, o)
    if o + 4 + n > len(b):
        raise struct.error("byte array exceeds record")
    return b[o + 4 : o + 4 + n], o + 4 + n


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


def _add_definition(result: Scan, op: int, body: bytes) -> bool:
    """A schema or channel record into ``result``; False for any other record."""
    if op == OP_SCHEMA:
        sid, schema = parse_schema(body)
        result.schemas[sid] = schema
    elif op == OP_CHANNEL:
        cid, channel = parse_channel(body)
        result.channels[cid] = channel
    else:
        return False
    return True


def decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from compression import zstd  # Python >= 3.14
        except ImportError:
            from backports import zstd
        return zstd.decompress(data)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise McapError(f"unsupported chunk compression {compression!r}")


def iter_records(buf: bytes) -> Iterator[tuple[int, int, bytes]]:
    """(opcode, offset in buf, body) of the records in a chunk's record data."""
    o, n = 0, len(buf)
    while o < n:
        if o + 9 > n:
            raise McapError(f"record header truncated at chunk offset {o}")
        op, length = buf[o], _u64(buf, o + 1)
        if o + 9 + length > n:
            raise McapError(f"record at chunk offset {o} exceeds the chunk")
        yield op, o, buf[o + 9 : o + 9 + length]
        o += 9 + length


# --- damage -------------------------------------------------------------------------------------------
class ChunkDamage(McapError):
    """A chunk (or another span of the data section) cannot be trusted: CRC, structure or index mismatch."""


@dataclass
class Loss:
    """A span of a file that was skipped: ``[start, end)`` bytes, why, and what it held where known."""

    file: Path
    start: int
    end: int
    reason: str
    counts: dict[int, int] | None = None  # channel id -> messages lost (None: not known)
    start_time: int | None = None  # ns, log time span of the lost messages (None: not known)
    end_time: int | None = None

    @property
    def message_count(self) -> int | None:
        return sum(self.counts.values()) if self.counts is not None else None

    def describe(self, topics: dict[int, str]) -> str:
        """One line: file, byte range, reason, topics, time span, messages lost (``topics``: channel id -> name)."""
        if self.counts is None:
            what = "an unknown number of messages"
        else:
            per = ", ".join(f"{topics.get(c, f'channel {c}')} {n}" for c, n in sorted(self.counts.items()) if n)
            what = f"{self.message_count} messages" + (f" ({per})" if per else "")
        span = ""
        if self.start_time is not None and self.end_time is not None:
            span = f" logged {self.start_time} .. {self.end_time} ns ({(self.end_time - self.start_time) * 1e-9:.3f} s)"
        return f"{self.file}: bytes {self.start}..{self.end} skipped ({self.reason}): lost {what}{span}"


# --- scanning -------------------------------------------------------------------------------------------
_COMPRESSIONS = ("", "zstd", "lz4")


def _plausible_chunk(buf: bytes, o: int, pos: int, size: int) -> int:
    """Length of a well-formed chunk record header at ``buf[o:]`` (file offset ``pos``), else 0."""
    if len(buf) - o < 9 + 36:
        return 0
    length = _u64(buf, o + 1)
    if length < 36 or pos + 9 + length > size:
        return 0
    start_t, end_t, usize, _crc = struct.unpack_from("<QQQI", buf, o + 9)
    n = _u32(buf, o + 9 + 28)
    if n > 8 or len(buf) - o < 9 + 32 + n + 8:
        return 0
    comp = bytes(buf[o + 9 + 32 : o + 9 + 32 + n])
    csize = _u64(buf, o + 9 + 32 + n)
    if comp.decode("latin-1") not in _COMPRESSIONS or 8 + 8 + 8 + 4 + 4 + n + 8 + csize != length:
        return 0
    if start_t > end_t and not (start_t == 2**63 - 1 and end_t == 0) or usize > MAX_RECORD:
        return 0
    return 9 + length


def _find_next_record(f: BinaryIO, start: int, size: int) -> int | None:
    """File offset of the next chunk or data-end record at or after ``start`` (resynchronising after damage)."""
    block = 1 << 20
    pos = start
    data_end = struct.pack("<BQI", OP_DATA_END, 4, 0)[:9]
    while pos < size:
        f.seek(pos)
        buf = f.read(block + 64)
        if not buf:
            return None
        limit = min(len(buf), block)
        o = 0
        while True:
            i6 = buf.find(b"\x06", o, limit)
            i15 = buf.find(data_end, o, limit)
            cands = [i for i in (i6, i15) if i >= 0]
            if not cands:
                break
            i = min(cands)
            if i == i15 and pos + i + 13 <= size:
                return pos + i
            if i == i6:
                if len(buf) - i < 64 and pos + i + 64 <= size:  # header crosses the block: re-read from here
                    f.seek(pos + i)
                    tmp = f.read(64 + 16)
                    if _plausible_chunk(tmp, 0, pos + i, size):
                        return pos + i
                elif _plausible_chunk(buf, i, pos + i, size):
                    return pos + i
            o = i + 1
        pos += block
    return None


def scan(path: Path | str, progress: Callable[[int], None] | None = None) -> Scan:
    """Walk an mcap file's data section; at a malformed record, skip to the next well-formed chunk (the
    skipped bytes go to :attr:`Scan.losses`); stop at the data end or at an incomplete tail."""
    path = Path(path)
    size = path.stat().st_size
    result = Scan(path, size)
    with open(path, "rb") as f:
        magic = f.read(8)
        if magic != MAGIC:
            raise McapError(f"{path}: not an mcap file (bad magic {magic[:8]!r})" if magic else f"{path}: empty file")
        head = f.read(9)
        if len(head) < 9 or head[0] != OP_HEADER or _u64(head, 1) > min(size, 1 << 20):
            raise McapError(f"{path}: mcap header record missing or truncated")
        body = f.read(_u64(head, 1))
        try:
            result.profile, o = _str(body, 0)
            result.library, _ = _str(body, o)
        except (struct.error, UnicodeDecodeError):
            raise McapError(f"{path}: mcap header record truncated") from None
        pos = f.tell()
        result.good_end = pos
        last_chunk: Chunk | None = None
        seen: dict[tuple, Chunk] = {}
        while True:
            if progress is not None:
                progress(pos)
            f.seek(pos)
            head = f.read(9)
            if not head:
                break
            problem = ""
            if len(head) < 9:
                problem = f"record header truncated at byte {pos}"
            else:
                op, length = head[0], _u64(head, 1)
                if op == 0 or length > MAX_RECORD or pos + 9 + length > size:
                    problem = (
                        f"record at byte {pos} (opcode 0x{op:02x}, length {length}) is truncated"
                        if op != 0 and pos + 9 + length > size and length <= MAX_RECORD
                        else f"invalid record at byte {pos} (opcode 0x{op:02x}, length {length})"
                    )
            if not problem:
                end = pos + 9 + length
                try:
                    if op == OP_CHUNK:
                        hdr = f.read(min(length, 4096))
                        if not _plausible_chunk(head + hdr, 0, pos, size):
                            raise struct.error("malformed chunk header")
                        start_t, end_t, usize, crc = struct.unpack_from("<QQQI", hdr, 0)
                        comp, o = _str(hdr, 28)
                        csize = _u64(hdr, o)
                        data_offset = pos + 9 + o + 8
                        chunk = Chunk(pos, 9 + length, start_t, end_t, usize, crc, comp, csize, data_offset)
                        key = (start_t, end_t, usize, crc, comp, csize)
                        twin = seen.get(key)
                        if twin is not None and _same_data(f, twin, chunk):
                            result.duplicates.append(
                                f"{path}: the chunk at byte {pos} repeats the chunk at byte {twin.offset}: skipped"
                            )
                            last_chunk = None
                        else:
                            seen[key] = chunk
                            last_chunk = chunk
                            result.chunks.append(chunk)
                    elif op == OP_MESSAGE_INDEX:
                        body = f.read(length)
                        cid = _u16(body, 0)
                        n = _u32(body, 2)
                        if 6 + n != len(body) or n % 16:
                            raise struct.error("message index entries do not fill the record")
                        if last_chunk is not None:
                            last_chunk.index_offsets[cid] = pos
                            last_chunk.counts[cid] = n // 16
                            last_chunk.index_length = end - (last_chunk.offset + last_chunk.length)
                    elif op in (OP_SCHEMA, OP_CHANNEL, OP_METADATA):
                        body = f.read(length)
                        if not _add_definition(result, op, body):
                            name, o = _str(body, 0)
                            result.metadata[name], _ = _map(body, o)
                        last_chunk = None if op == OP_METADATA else last_chunk
                    elif op == OP_MESSAGE:
                        body = f.read(22)
                        cid, _seq, log_time = struct.unpack_from("<HIQ", body, 0)
                        result.loose.append((log_time, pos, 9 + length, cid))
                        last_chunk = None
                    elif op in (OP_DATA_END, OP_FOOTER):
                        result.complete = op == OP_DATA_END
                        if op == OP_DATA_END:
                            result.data_crc = _u32(f.read(4), 0)
                            result.data_end = pos
                        result.good_end = pos
                        break
                    elif op in (
                        OP_CHUNK_INDEX,
                        OP_STATISTICS,
                        OP_SUMMARY_OFFSET,
                        OP_METADATA_INDEX,
                        OP_ATTACHMENT_INDEX,
                    ):
                        # summary records without a data-end record: the data section ended here
                        result.good_end = pos
                        break
                    elif op in (OP_HEADER, OP_ATTACHMENT) or op >= 0x80:  # attachments, user records
                        last_chunk = None
                    else:
                        raise struct.error(f"unknown opcode 0x{op:02x}")
                except (struct.error, UnicodeDecodeError, McapError) as exc:
                    problem = f"malformed record at byte {pos} (opcode 0x{op:02x}): {exc}"
            if problem:
                nxt = _find_next_record(f, pos + 1, size)
                if nxt is None:  # nothing usable after: the (truncated or damaged) tail is cut
                    result.problem = problem
                    if size > pos:
                        result.losses.append(Loss(path, pos, size, problem))
                    break
                result.losses.append(Loss(path, pos, nxt, problem))
                if last_chunk is not None:  # its message indexes may be part of the damage: count its content
                    last_chunk.index_offsets, last_chunk.counts, last_chunk.index_length = {}, {}, 0
                last_chunk = None
                pos = nxt
                continue
            pos = end
            result.good_end = pos
        # A chunk's message indexes are complete when another record follows them; after the last chunk
        # of an unfinished file they may be cut short, so that chunk is always indexed from its content.
        kept = []
        for i, chunk in enumerate(result.chunks):
            expected_end = chunk.offset + chunk.length + chunk.index_length
            chunk.indexed = (
                bool(chunk.index_offsets)
                and expected_end <= result.good_end
                and (result.complete or i < len(result.chunks) - 1)
            )
            # rosbags (like most writers) puts schema and channel records inside chunks: read a chunk's
            # records only when it is unindexed or carries a channel not seen yet (cheap otherwise)
            if not chunk.indexed or not chunk.counts or set(chunk.counts) - set(result.channels):
                try:
                    _index_chunk(f, chunk, result, recount=not chunk.indexed)
                except (McapError, struct.error) as exc:  # unreadable chunk: skip it, keep the rest
                    result.losses.append(_chunk_loss(path, chunk, f"chunk unreadable: {exc}"))
                    continue
            kept.append(chunk)
        result.chunks = kept
    return result


def _same_data(f: BinaryIO, a: Chunk, b: Chunk) -> bool:
    here = f.tell()
    try:
        f.seek(a.data_offset)
        da = f.read(a.compressed_size)
        f.seek(b.data_offset)
        return da == f.read(b.compressed_size)
    finally:
        f.seek(here)


def _chunk_loss(path: Path, chunk: Chunk, reason: str) -> Loss:
    counts = dict(chunk.counts) if chunk.indexed and chunk.counts else None
    times = (chunk.start_time, chunk.end_time) if chunk.start_time <= chunk.end_time else (None, None)
    return Loss(path, chunk.offset, chunk.offset + chunk.length, reason, counts, *times)


# --- the summary of a closed file ------------------------------------------------------------------------
def read_summary(path: Path | str) -> tuple[Scan | None, str]:
    """The file described by its summary section (fast: no pass over the data), or (None, why not).

    Checks: footer and magic, the summary CRC (when the writer wrote one), every record of the summary,
    the data-end record right before the summary, and that every chunk index points at a chunk record of
    its length -- a file whose chunks moved (inserted, duplicated, reordered bytes) is scanned instead."""
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        if size < 8 + 9 + 13 + 29 + 8:
            return None, "file too short for a summary"
        f.seek(0)
        if f.read(8) != MAGIC:
            return None, "bad magic"
        f.seek(size - 8 - 29)
        foot = f.read(29 + 8)
        if foot[-8:] != MAGIC or foot[0] != OP_FOOTER or _u64(foot, 1) != 20:
            return None, "no footer (the file was not closed)"
        summary_start, summary_offset_start, summary_crc = struct.unpack_from("<QQI", foot, 9)
        footer_pos = size - 8 - 29
        if (
            summary_start == 0
            or not 8 < summary_start <= footer_pos
            or not (summary_offset_start == 0 or summary_start <= summary_offset_start <= footer_pos)
        ):
            return None, "footer without a usable summary"
        f.seek(summary_start)
        summary = f.read(footer_pos - summary_start)
        if summary_crc and zlib.crc32(foot[:25], zlib.crc32(summary)) != summary_crc:
            return None, "summary CRC mismatch"
        result = Scan(path, size, complete=True)
        stats: dict[int, int] | None = None
        meta_index: list[tuple[int, int]] = []
        try:
            f.seek(8)
            head = f.read(9)
            if head[0] != OP_HEADER:
                return None, "header record missing"
            body = f.read(_u64(head, 1))
            result.profile, o = _str(body, 0)
            result.library, _ = _str(body, o)
            for op, _o, body in iter_records(summary):
                if _add_definition(result, op, body):
                    continue
                if op == OP_CHUNK_INDEX:
                    start_t, end_t, off, length = struct.unpack_from("<QQQQ", body, 0)
                    n = _u32(body, 32)
                    if n % 10 or 36 + n > len(body):
                        raise struct.error("chunk index offsets exceed the record")
                    index_offsets = {_u16(body, 36 + k): _u64(body, 38 + k) for k in range(0, n, 10)}
                    o = 36 + n
                    index_length = _u64(body, o)
                    comp, o = _str(body, o + 8)
                    csize, usize = struct.unpack_from("<QQ", body, o)
                    if not 8 < off < off + length <= summary_start or comp not in _COMPRESSIONS:
                        raise struct.error(f"chunk index entry at byte {off} outside the data section")
                    chunk = Chunk(
                        off,
                        length,
                        start_t,
                        end_t,
                        usize,
                        -1,
                        comp,
                        csize,
                        off + 9 + 8 + 8 + 8 + 4 + 4 + len(comp) + 8,
                        {},
                        index_offsets,
                        index_length,
                        indexed=True,
                    )
                    result.chunks.append(chunk)
                elif op == OP_STATISTICS:
                    n = _u32(body, 42)
                    if n % 10 or 46 + n > len(body):
                        raise struct.error("statistics channel counts exceed the record")
                    stats = {_u16(body, 46 + k): _u64(body, 48 + k) for k in range(0, n, 10)}
                    result.stat_times = struct.unpack_from("<QQ", body, 26)
                elif op == OP_METADATA_INDEX:
                    off, length = struct.unpack_from("<QQ", body, 0)
                    meta_index.append((off, length))
            # the data-end record closes the data section, right before the summary
            f.seek(summary_start - 13)
            de = f.read(13)
            if len(de) != 13 or de[0] != OP_DATA_END or _u64(de, 1) != 4:
                return None, "no data-end record before the summary (the file was changed after closing?)"
            result.data_end = summary_start - 13
            result.data_crc = _u32(de, 9)
            result.good_end = result.data_end
            for chunk in result.chunks:
                f.seek(chunk.offset)
                h = f.read(9)
                if len(h) != 9 or h[0] != OP_CHUNK or 9 + _u64(h, 1) != chunk.length:
                    return None, f"the chunk index points at byte {chunk.offset}, where no such chunk is"
            for off, length in meta_index:
                f.seek(off)
                rec = f.read(length)
                if len(rec) == length and rec[:1] == bytes([OP_METADATA]):
                    name, o = _str(rec, 9)
                    result.metadata[name], _ = _map(rec, o)
        except (struct.error, UnicodeDecodeError, McapError, IndexError) as exc:
            return None, f"summary unreadable ({exc})"
        result.stat_counts = stats
        if stats is None:  # no statistics record: the counts from the message indexes
            for chunk in result.chunks:
                counts = _index_counts(f, chunk)
                if counts is None:
                    return None, f"no statistics and the message index of the chunk at byte {chunk.offset} unreadable"
                chunk.counts = counts
    result.chunks.sort(key=lambda c: c.offset)
    return result, ""


def _index_counts(f: BinaryIO, chunk: Chunk) -> dict[int, int] | None:
    """Messages per channel of a chunk from its message index records (None: missing or malformed)."""
    if not chunk.index_offsets:
        return None
    counts = {}
    try:
        for cid, off in chunk.index_offsets.items():
            f.seek(off)
            h = f.read(15)
            if len(h) != 15 or h[0] != OP_MESSAGE_INDEX or _u16(h, 9) != cid:
                return None
            n = _u32(h, 11)
            if n % 16 or _u64(h, 1) != 6 + n:
                return None
            counts[cid] = n // 16
    except (OSError, struct.error):
        return None
    return counts


def _index_chunk(f: BinaryIO, chunk: Chunk, result: Scan, recount: bool = True) -> None:
    raw = read_chunk_records(f, chunk)
    counts: dict[int, int] = {}
    for op, _o, body in iter_records(raw):
        if op == OP_MESSAGE:
            if len(body) < 22:
                raise McapError("message record too short")
            cid = _u16(body, 0)
            counts[cid] = counts.get(cid, 0) + 1
        else:
            _add_definition(result, op, body)
    if recount:
        chunk.counts = counts
        chunk.index_offsets = {}
        chunk.index_length = 0


# --- reading verified chunks ------------------------------------------------------------------------------
def load_chunk(f: BinaryIO, chunk: Chunk, channels: dict[int, Any] | None = None) -> list[tuple[int, int, bytes]]:
    """(log_time, channel id, data) of every message of a chunk, sorted by log time -- or ChunkDamage.

    Verified: the chunk record header (against the chunk index), the CRC of the uncompressed records
    (when the writer wrote one), decompression, every record's framing, known channels, log times within
    the chunk's span, and the message count per channel against the message index."""
    try:
        f.seek(chunk.offset)
        hdr = f.read(9 + 32 + 8 + 8)
        if len(hdr) < 9 + 36 or hdr[0] != OP_CHUNK or 9 + _u64(hdr, 1) != chunk.length:
            raise ChunkDamage("chunk record header damaged")
        start_t, end_t, usize, crc = struct.unpack_from("<QQQI", hdr, 9)
        comp, o = _str(hdr, 9 + 28)
        csize = _u64(hdr, o)
        if (start_t, end_t, usize, comp, csize) != (
            chunk.start_time,
            chunk.end_time,
            chunk.uncompressed_size,
            chunk.compression,
            chunk.compressed_size,
        ) or (chunk.crc >= 0 and crc != chunk.crc):
            raise ChunkDamage("chunk header does not match the chunk index")
        f.seek(chunk.data_offset)
        data = f.read(csize)
        if len(data) != csize:
            raise ChunkDamage("chunk data truncated")
        try:
            raw = decompress(data, comp, usize)
        except McapError:
            raise
        except Exception as exc:  # noqa: BLE001 - any decompressor error is damage
            raise ChunkDamage(f"cannot decompress the {comp} chunk ({type(exc).__name__})") from None
        if len(raw) != usize:
            raise ChunkDamage("chunk size mismatch after decompression")
        if crc and zlib.crc32(raw) != crc:
            raise ChunkDamage("chunk CRC mismatch")
        out = []
        counts: dict[int, int] = {}
        known = set(channels) if channels is not None else None
        for op, _o, body in iter_records(raw):
            if op == OP_MESSAGE:
                if len(body) < 22:
                    raise ChunkDamage("message record too short")
                cid = _u16(body, 0)
                t = _u64(body, 6)
                if known is not None and cid not in known:
                    raise ChunkDamage(f"message of unknown channel {cid}")
                if not start_t <= t <= end_t:
                    raise ChunkDamage(f"message log time {t} outside the chunk's span")
                counts[cid] = counts.get(cid, 0) + 1
                out.append((t, cid, body[22:]))
            elif op == OP_CHANNEL and known is not None:
                known.add(_u16(body, 0))
            elif op not in (OP_SCHEMA, OP_CHANNEL):
                raise ChunkDamage(f"record of opcode 0x{op:02x} inside a chunk")
        if not crc and not chunk.counts and chunk.index_offsets:
            chunk.counts = _index_counts(f, chunk) or {}  # no CRC: the message index is the check
        if chunk.indexed and chunk.counts and counts != {c: n for c, n in chunk.counts.items() if n}:
            raise ChunkDamage(
                f"the chunk holds {sum(counts.values())} messages, its message index {sum(chunk.counts.values())}"
            )
    except ChunkDamage:
        raise
    except (McapError, struct.error, UnicodeDecodeError) as exc:
        raise ChunkDamage(str(exc)) from None
    if not chunk.counts:
        chunk.counts = counts
    out.sort(key=lambda m: m[0])
    return out


def damaged_chunk_loss(f: BinaryIO, path: Path, chunk: Chunk, reason: str) -> Loss:
    """The Loss of a chunk that failed :func:`load_chunk`: its counts from the message index when readable."""
    counts = dict(chunk.counts) if chunk.counts else _index_counts(f, chunk)
    loss = _chunk_loss(path, chunk, reason)
    loss.counts = counts
    return loss


def read_chunk_records(f: BinaryIO, chunk: Chunk) -> bytes:
    f.seek(chunk.data_offset)
    data = f.read(chunk.compressed_size)
    if len(data) != chunk.compressed_size:
        raise McapError("chunk data truncated")
    try:
        raw = decompress(data, chunk.compression, chunk.uncompressed_size)
    except McapError:
        raise
    except Exception as exc:  # noqa: BLE001 - any decompressor error is damage
        raise McapError(f"cannot decompress the chunk ({type(exc).__name__})") from None
    if len(raw) != chunk.uncompressed_size:
        raise McapError("chunk size mismatch after decompression")
    if chunk.crc > 0 and zlib.crc32(raw) != chunk.crc:
        raise McapError("chunk CRC mismatch")
    return raw


def iter_messages(
    scan_: Scan,
    wanted: Iterable[int] | None = None,
    start: int | None = None,
    stop: int | None = None,
    on_damage: Callable[[Chunk, str], None] | None = None,
) -> Iterator[tuple[int, int, bytes]]:
    """(log_time, channel id, data) of a scanned file in time order; chunks are read lazily and verified
    (:func:`load_chunk`); a damaged chunk is skipped and passed to ``on_damage(chunk, reason)``."""
    wanted_set = set(wanted) if wanted is not None else None
    f = open(scan_.path, "rb")
    try:

        def chunk_source(seq: int, chunk: Chunk) -> Iterator[tuple[int, int, int, int, bytes]]:
            yield chunk.start_time, 0, seq, -1, b""  # sentinel: load only when its time comes
            try:
                msgs = load_chunk(f, chunk, scan_.channels)
            except ChunkDamage as exc:
                if on_damage is not None:
                    on_damage(chunk, str(exc))
                return
            for t, cid, data in msgs:
                if (
                    (wanted_set is None or cid in wanted_set)
                    and (start is None or t >= start)
                    and (stop is None or t < stop)
                ):
                    yield t, 1, seq, cid, data

        sources: list[Iterator[Any]] = []
        selected: list[Chunk] = []
        for seq, chunk in enumerate(scan_.chunks):
            present = set(chunk.counts) if chunk.counts else set(chunk.index_offsets)
            if wanted_set is not None and present and not present & wanted_set:
                continue
            if (start is not None and chunk.end_time < start) or (stop is not None and chunk.start_time >= stop):
                continue
            selected.append(chunk)
            sources.append(chunk_source(seq, chunk))
        spans = sorted((c.start_time, c.end_time) for c in selected if c.start_time <= c.end_time)
        if not scan_.loose and all(a[1] < b[0] for a, b in zip(spans, spans[1:])):
            # the usual case, chunks one after the other in time: no merge per message
            for source in sorted(sources, key=lambda src: next(src)[0]):
                for t, _kind, _seq, cid, data in source:
                    yield t, cid, data
            return
        if scan_.loose:

            def loose_source() -> Iterator[tuple[int, int, int, int, bytes]]:
                for t, off, length, cid in sorted(scan_.loose):
                    if (
                        (wanted_set is None or cid in wanted_set)
                        and (start is None or t >= start)
                        and (stop is None or t < stop)
                    ):
                        f.seek(off + 9)
                        body = f.read(length - 9)
                        yield t, 1, len(scan_.chunks), cid, body[22:]

            sources.append(loose_source())
        for t, kind, _seq, cid, data in heapq.merge(*sources, key=lambda m: (m[0], m[1], m[2])):
            if kind:
                yield t, cid, data
    finally:
        f.close()


def data_crc_matches(scan_: Scan, progress: Callable[[int], None] | None = None) -> bool | None:
    """The data section CRC of the data-end record checked against the file (None: the writer wrote none)."""
    if not scan_.data_crc or scan_.data_end is None:
        return None
    crc = 0
    with open(scan_.path, "rb") as f:
        pos = 0
        while pos < scan_.data_end:
            block = f.read(min(4 << 20, scan_.data_end - pos))
            if not block:
                return False
            crc = zlib.crc32(block, crc)
            pos += len(block)
            if progress is not None:
                progress(pos)
    return crc == scan_.data_crc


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


def _message_index_records(f: BinaryIO, chunk: Chunk, base: int, into: Chunk | None = None) -> bytes:
    """Message index records for a chunk (regenerated from its content); sets the index_* fields of
    ``into`` (default: the chunk itself) for records written at ``base``."""
    raw = read_chunk_records(f, chunk)
    chunk = into if into is not None else chunk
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


def write_tail(
    f: TailFile,
    *,
    schemas: dict[int, tuple[str, str, bytes]],
    channels: dict[int, tuple[int, str, str, dict[str, str]]],
    chunks: list[Chunk],
    counts: dict[int, int],
    start_time: int,
    end_time: int,
    metadata: dict[str, dict[str, str]],
    data_crc: int | None,
) -> None:
    """Write, at ``f``'s position (the end of the data records), the metadata records, the data-end record
    with the data section CRC, the summary (schemas, channels, chunk indexes, metadata indexes, statistics,
    summary offsets), the footer with the summary CRC, and the closing magic.

    ``data_crc``: CRC32 of every byte before ``f``'s position (None: write 0, "not computed")."""
    meta_entries = []
    for name, values in metadata.items():
        off = f.tell()
        bio = BytesIO()
        _w_str(bio, name)
        _w_map(bio, values)
        rec = _record(OP_METADATA, bio.getvalue())
        f.write(rec)
        if data_crc is not None:
            data_crc = zlib.crc32(rec, data_crc)
        meta_entries.append((off, len(rec), name))
    f.write(_record(OP_DATA_END, struct.pack("<I", data_crc or 0)))
    summary_start = f.tell()
    summary = BytesIO()
    groups: list[tuple[int, int, int]] = []

    def group(op: int, records: list[bytes]) -> None:
        if records:
            start = summary_start + summary.tell()
            for r in records:
                summary.write(r)
            groups.append((op, start, summary_start + summary.tell() - start))

    group(OP_SCHEMA, [_schema_record(sid, sc) for sid, sc in sorted(schemas.items())])
    group(OP_CHANNEL, [_channel_record(cid, c) for cid, c in sorted(channels.items())])
    chunk_records = []
    for c in chunks:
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
    stats = BytesIO()
    n_chunks = sum(1 for _ in chunks)
    stats.write(
        struct.pack("<QHIIII", sum(counts.values()), len(schemas), len(channels), 0, len(meta_entries), n_chunks)
    )
    stats.write(struct.pack("<QQ", start_time, end_time))
    cm = b"".join(struct.pack("<HQ", cid, n) for cid, n in sorted(counts.items()))
    stats.write(struct.pack("<I", len(cm)))
    stats.write(cm)
    group(OP_STATISTICS, [_record(OP_STATISTICS, stats.getvalue())])
    summary_offset_start = summary_start + summary.tell()
    for op, start, length in groups:
        summary.write(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, start, length)))
    footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
    summary_crc = zlib.crc32(footer_head, zlib.crc32(summary.getvalue()))
    f.write(summary.getvalue())
    f.write(footer_head + struct.pack("<I", summary_crc))
    f.write(MAGIC)


def crc_of(path: Path, end: int) -> int:
    """CRC32 of the first ``end`` bytes of a file."""
    crc = 0
    with open(path, "rb") as f:
        pos = 0
        while pos < end:
            block = f.read(min(4 << 20, end - pos))
            if not block:
                break
            crc = zlib.crc32(block, crc)
            pos += len(block)
    return crc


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
        f.flush()
        data_crc = crc_of(path, f.tell())
        f.seek(0, os.SEEK_END)
        write_tail(
            f,
            schemas=scan_.schemas,
            channels=scan_.channels,
            chunks=scan_.chunks,
            counts=scan_.counts,
            start_time=scan_.start_time,
            end_time=scan_.end_time,
            metadata=metadata if metadata is not None else scan_.metadata,
            data_crc=data_crc,
        )
        f.flush()
        os.fsync(f.fileno())
    return cut


def write_salvaged(
    scan_: Scan, dst: Path, metadata: dict[str, dict[str, str]], progress: Callable[[int], None] | None = None
) -> tuple[int, list[tuple[Chunk, str]]]:
    """Write a new, complete mcap file ``dst`` from the verified chunks of ``scan_``.

    The header, the schema and channel records (top level, so that they survive the loss of the chunk
    that held them), every chunk that passes :func:`load_chunk` copied byte for byte with regenerated
    message indexes, the loose messages, then the summary (:func:`write_tail`). Returns (messages written,
    [(chunk, reason)] of the chunks left out)."""
    dropped: list[tuple[Chunk, str]] = []
    written = 0
    counts: dict[int, int] = {}
    kept: list[Chunk] = []
    t0, t1 = 2**63 - 1, 0
    with open(scan_.path, "rb") as src, open(dst, "xb") as out:
        crc = 0

        def put(b: bytes) -> None:
            nonlocal crc
            out.write(b)
            crc = zlib.crc32(b, crc)

        src.seek(8)
        head = src.read(9)
        put(MAGIC + head + src.read(_u64(head, 1)))
        for sid, sc in sorted(scan_.schemas.items()):
            put(_schema_record(sid, sc))
        for cid, ch in sorted(scan_.channels.items()):
            put(_channel_record(cid, ch))
        for chunk in sorted(scan_.chunks, key=lambda c: c.offset):
            if progress is not None:
                progress(chunk.offset)
            try:
                msgs = load_chunk(src, chunk, scan_.channels)
            except ChunkDamage as exc:
                dropped.append((chunk, str(exc)))
                continue
            src.seek(chunk.offset)
            record = src.read(chunk.length)
            new = Chunk(
                out.tell(),
                chunk.length,
                chunk.start_time,
                chunk.end_time,
                chunk.uncompressed_size,
                chunk.crc,
                chunk.compression,
                chunk.compressed_size,
                out.tell() + (chunk.data_offset - chunk.offset),
            )
            put(record)
            put(_message_index_records(src, chunk, out.tell(), into=new))
            kept.append(new)
            for t, cid, _ in msgs:
                counts[cid] = counts.get(cid, 0) + 1
                t0, t1 = min(t0, t), max(t1, t)
            written += len(msgs)
        for t, off, length, cid in sorted(scan_.loose):
            src.seek(off)
            put(src.read(length))
            counts[cid] = counts.get(cid, 0) + 1
            t0, t1 = min(t0, t), max(t1, t)
            written += 1
        write_tail(
            out,
            schemas=scan_.schemas,
            channels=scan_.channels,
            chunks=kept,
            counts={**{c: 0 for c in scan_.channels}, **counts},
            start_time=t0 if written else 0,
            end_time=t1 if written else 0,
            metadata=metadata,
            data_crc=crc,
        )
        out.flush()
        os.fsync(out.fileno())
    return written, dropped
