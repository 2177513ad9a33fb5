"""MCAP recordings: ROS 2 (and ROS 1) `PointCloud2`, and `foxglove.PointCloud` (protobuf or JSON).

A file is read by what it holds (`McapFile.layout`):

* a summary that passes its CRC and is complete -- a chunk index entry for every chunk, every
  channel and schema repeated -- is read chunk by chunk through the chunk index, in log-time
  order (what `mcap.reader.SeekingReader` does);
* every other layout the MCAP spec allows (no summary, no chunk index, channels, schemas or
  statistics left out of the summary, messages outside chunks) and a file whose end is missing
  or damaged is read in one linear pass over its records, in file order.

Every chunk is checked against its CRC (`breakup_chunk(chunk, validate_crc=True)`: a crc32
over the decompressed records) before any of its messages is used. A damaged chunk's messages
are never handed on: the scan yields one `Damage` for it, preceded by a `Lost` for each message
its message index says it held, and goes on with the next intact chunk -- through the chunk
index, by the record's own length in a linear pass, or, when the record framing itself is
broken, at the next chunk record found after it. `McapReader.frames` turns each `Damage` into
one `InputWarning` line naming the file, the chunk and the frames lost. A lost frame keeps its
index, so the frames after it keep theirs. A file cut short (a recorder killed mid-run) gives
every frame before the cut and one warning saying how many were recovered.
"""

from __future__ import annotations

import base64
import heapq
import io
import json
import mmap
import struct
import warnings
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Message,
    MessageIndex,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import CRCValidationError, breakup_chunk
from mcap.summary import Summary

from rrtrack.errors import CorruptInputError, EmptyInputError, InputWarning, RrtrackError, TopicError
from rrtrack.io.pointcloud2 import FOXGLOVE_DATATYPES, CloudBuffer, PointField, cloud_from_ros, decode_cloud
from rrtrack.io.registry import Reader, SourceInfo, TopicInfo, choose_topic, register
from rrtrack.types import Frame

MAGIC = b"\x89MCAP0\r\n"
ROS_CLOUD_SCHEMAS = frozenset({"sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2"})
FOXGLOVE_CLOUD_SCHEMA = "foxglove.PointCloud"
# Raw-packet message types users often record instead of clouds ("it runs but nothing shows").
PACKET_HINTS = {
    "velodyne_msgs": "raw Velodyne packets: read this topic with `--format velodyne-mcap --topic T`",
    "ouster_sensor_msgs": "raw Ouster packets, not points: record the driver's /ouster/points instead",
    "ouster_msgs": "raw Ouster packets, not points: record the driver's /ouster/points instead",
    "pandar_msgs": "raw Hesai packets, not points: convert them with the driver",
    "nebula_msgs": "raw sensor packets, not points: convert them with nebula",
}

# Record framing (MCAP spec, "Records"): opcode u8, length u64, then `length` bytes.
_HEAD = struct.Struct("<BQ")
_FOOTER_TAIL = _HEAD.size + 8 + 8 + 4 + len(MAGIC)  # Footer record + closing magic
_DATA_END_SIZE = _HEAD.size + 4
_COMPRESSIONS = frozenset({"", "zstd", "lz4"})  # the spec's well-known chunk compressions
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)
_NO_POSITION = 1 << 64  # sorts a chunk's Damage after every Lost of that chunk
_WARNED_LOST = 8  # frames named one by one in a warning line; the rest are counted


@dataclass(slots=True, eq=False)
class Damage:
    """A part of an MCAP that cannot be read intact; none of its messages is handed on.

    Attributes:
        where: the part, e.g. "chunk 4 of 20 (byte 91234)".
        why: what is wrong with it ("CRC mismatch: stored 0x..., computed 0x...").
        lost: (channel id, log time ns) of every message it held, from the message index the
            writer put beside it; None when no index says.
        span_ns: the log-time range of its messages as its header states, when readable.
        final: nothing after it could be read (file cut short, framing lost for good).
        orphans: the messages in `lost` were read but cannot be used: their channel record
            was in a damaged part (and no summary repeats it).
    """

    where: str
    why: str
    lost: tuple[tuple[int, int], ...] | None = None
    span_ns: tuple[int, int] | None = None
    final: bool = False
    orphans: bool = False


@dataclass(frozen=True, slots=True)
class Lost:
    """A message of a wanted topic that its index places in a damaged part (yielded in order)."""

    channel_id: int
    log_time: int
    damage: Damage


MessageTuple = tuple[Schema | None, Channel, Message]
ScanItem = MessageTuple | Lost | Damage


class _Bad(Exception):
    """A chunk (or record) that fails a check; the message says which."""


@dataclass(slots=True)
class McapLayout:
    """What an MCAP file holds, read from its end (footer, summary) without touching its data.

    Attributes:
        size: file size in bytes.
        summary: the summary section's records when they pass the summary CRC (possibly an
            incomplete summary: no channels, no statistics...), else None.
        indexed: the summary is complete, so messages are read through the chunk index.
        linear_because: why a linear pass is needed ("" when indexed).
        problem: damage found at the file's end (no footer, summary failing its CRC).
        data_end: offset of the DataEnd record and its data-section CRC (0: none written),
            when the footer is intact.
    """

    size: int
    summary: Summary | None = None
    indexed: bool = False
    linear_because: str = ""
    problem: Damage | None = None
    data_end: tuple[int, int] | None = None
    chunk_numbers: dict[int, int] = field(default_factory=dict)


def _records(buf: bytes, start: int = 0) -> Iterator[tuple[int, int, ReadDataStream, int]]:
    """(offset, opcode, body stream, body length) of each record in `buf`; padding is skipped."""
    pos = start
    while pos + _HEAD.size <= len(buf):
        opcode, length = _HEAD.unpack_from(buf, pos)
        body = pos + _HEAD.size
        if body + length > len(buf):
            raise _Bad(f"the record at byte {pos} runs past the end of its section")
        yield pos, opcode, ReadDataStream(io.BytesIO(buf[body : body + length])), length
        pos = body + length
    if pos != len(buf):
        raise _Bad(f"{len(buf) - pos} stray byte(s) at the end of the section")


def _parse_summary(raw: bytes) -> Summary:
    """The summary section's records (the parts `mcap.reader` collects into a `Summary`)."""
    summary = Summary()
    for _, opcode, body, _ in _records(raw):
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(body)
            summary.schemas[schema.id] = schema
        elif opcode == Opcode.CHANNEL:
            channel = Channel.read(body)
            summary.channels[channel.id] = channel
        elif opcode == Opcode.STATISTICS:
            summary.statistics = Statistics.read(body)
        elif opcode == Opcode.CHUNK_INDEX:
            summary.chunk_indexes.append(ChunkIndex.read(body))
        elif opcode == Opcode.ATTACHMENT_INDEX:
            summary.attachment_indexes.append(AttachmentIndex.read(body))
        elif opcode == Opcode.METADATA_INDEX:
            summary.metadata_indexes.append(MetadataIndex.read(body))
    return summary


def _incomplete(summary: Summary, summary_start: int) -> str:
    """Why the summary cannot drive an indexed read ("" when it can)."""
    stats, chunks = summary.statistics, summary.chunk_indexes
    if stats is not None and stats.message_count == 0:
        return ""
    if not chunks:
        return "no chunk index in the summary"
    if stats is not None and stats.chunk_count != len(chunks):
        return f"the chunk index lists {len(chunks)} of {stats.chunk_count} chunks"
    if any(not 8 <= c.chunk_start_offset < c.chunk_start_offset + c.chunk_length <= summary_start for c in chunks):
        return "a chunk index entry points outside the data section"
    used = set().union(*(c.message_index_offsets.keys() for c in chunks))
    if not summary.channels or used - summary.channels.keys():
        return "channels not repeated in the summary"
    if stats is not None and len(summary.channels) < stats.channel_count:
        return "channels not all repeated in the summary"
    if any(c.schema_id and c.schema_id not in summary.schemas for c in summary.channels.values()):
        return "schemas not repeated in the summary"
    return ""


def read_layout(f: BinaryIO, size: int) -> McapLayout:
    """The layout of an MCAP open in `f` (its magic already checked), from the footer backwards."""
    layout = McapLayout(size)
    unfinished = Damage(f"byte {size}", "no footer: cut short, or its writer never finished", final=True)
    if size < len(MAGIC) + _FOOTER_TAIL:
        layout.problem, layout.linear_because = unfinished, "no footer"
        return layout
    f.seek(size - _FOOTER_TAIL)
    tail = f.read(_FOOTER_TAIL)
    opcode, length = _HEAD.unpack_from(tail)
    if tail[-len(MAGIC) :] != MAGIC or opcode != Opcode.FOOTER or length != 20:
        layout.problem, layout.linear_because = unfinished, "no footer"
        return layout
    summary_start, _, summary_crc = struct.unpack_from("<QQI", tail, _HEAD.size)
    footer_start = size - _FOOTER_TAIL
    data_end = (summary_start or footer_start) - _DATA_END_SIZE
    if len(MAGIC) <= data_end:
        f.seek(data_end)
        record = f.read(_DATA_END_SIZE)
        if _HEAD.unpack_from(record) == (Opcode.DATA_END, 4):
            layout.data_end = (data_end, DataEnd.read(ReadDataStream(io.BytesIO(record[_HEAD.size :]))).data_section_crc)
    if summary_start == 0:
        layout.linear_because = "no summary section"
        return layout
    if not len(MAGIC) < summary_start <= footer_start:
        layout.problem = Damage("the footer", f"points the summary at byte {summary_start}, outside the file")
        layout.linear_because = "damaged footer"
        return layout
    f.seek(summary_start)
    raw = f.read(footer_start - summary_start)
    # Footer.summary_crc covers the summary section and the footer up to that field (spec).
    if summary_crc and (actual := zlib.crc32(tail[:25], zlib.crc32(raw))) != summary_crc:
        layout.problem = Damage("the summary section", f"CRC mismatch: stored 0x{summary_crc:08x}, computed 0x{actual:08x}")
        layout.linear_because = "damaged summary"
        return layout
    try:
        layout.summary = _parse_summary(raw)
    except Exception as exc:  # noqa: BLE001 -- a summary without CRC can fail in any record parser
        layout.problem = Damage("the summary section", f"does not parse ({type(exc).__name__}: {exc})")
        layout.linear_because = "damaged summary"
        return layout
    layout.linear_because = _incomplete(layout.summary, summary_start)
    layout.indexed = not layout.linear_because
    offsets = sorted(c.chunk_start_offset for c in layout.summary.chunk_indexes)
    layout.chunk_numbers = {offset: k for k, offset in enumerate(offsets, 1)}
    return layout


def _chunk_records(chunk: Chunk) -> list[Any]:
    """The records of a chunk, after checking its CRC; `_Bad` says what is wrong."""
    if chunk.compression not in _COMPRESSIONS:
        raise _Bad(f"unknown compression {chunk.compression[:16]!r}")
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except CRCValidationError as exc:
        raise _Bad(f"CRC mismatch: stored 0x{exc.expected:08x}, computed 0x{exc.actual:08x}") from None
    except Exception as exc:  # noqa: BLE001 -- zstd, lz4 and the record parsers each fail their own way
        raise _Bad(f"its data does not decode ({type(exc).__name__}: {exc})") from None


_CHUNK_FIELDS = struct.Struct("<QQQII")  # start, end, uncompressed size, uncompressed crc, compression length


def _read_chunk(body: bytes) -> Chunk:
    """A Chunk record's fields from its body, every length checked against the body's own.

    Like `Chunk.read`, but the data is a view into `body` (no second copy of a chunk) and a
    damaged length cannot make it read past the record.
    """
    if len(body) < _CHUNK_FIELDS.size:
        raise _Bad("its header does not fit in the record")
    start, end, size, crc, name_len = _CHUNK_FIELDS.unpack_from(body)
    at = _CHUNK_FIELDS.size + name_len
    if at + 8 > len(body):
        raise _Bad(f"its compression name's length ({name_len}) runs past the record")
    (data_len,) = struct.unpack_from("<Q", body, at)
    if at + 8 + data_len > len(body):
        raise _Bad(f"its data length ({data_len}) runs past the record")
    name = bytes(body[_CHUNK_FIELDS.size : at]).decode("utf-8", "replace")
    data = memoryview(body)[at + 8 : at + 8 + data_len]
    return Chunk(compression=name, data=data, message_end_time=end, message_start_time=start,  # type: ignore[arg-type]
                 uncompressed_crc=crc, uncompressed_size=size)


def _span(buf: mmap.mmap, pos: int) -> tuple[int, int] | None:
    """The log-time range a chunk header at `pos` states (its first two fields), if it fits."""
    if pos + _HEAD.size + 16 > len(buf):
        return None
    start, end = struct.unpack_from("<QQ", buf, pos + _HEAD.size)
    return (start, end) if start <= end else None


def _chunk_at(buf: mmap.mmap | bytes, pos: int, size: int) -> bool:
    """Whether a well-formed Chunk record header starts at `pos` (the linear pass's resync test)."""
    # Chunk: start u64, end u64, uncompressed size u64, crc u32, compression (u32 + str), data (u64 + bytes).
    if buf[pos] != Opcode.CHUNK or pos + _HEAD.size + 32 + 4 + 8 > size:
        return False
    (length,) = struct.unpack_from("<Q", buf, pos + 1)
    start, end, _, _, name_len = struct.unpack_from("<QQQII", buf, pos + _HEAD.size)
    if name_len > 4 or pos + _HEAD.size + length > size or start > end:
        return False
    name = bytes(buf[pos + 41 : pos + 41 + name_len])
    if name.decode("latin-1") not in _COMPRESSIONS:
        return False
    (data_len,) = struct.unpack_from("<Q", buf, pos + 41 + name_len)
    return length == 8 + 8 + 8 + 4 + 4 + name_len + 8 + data_len


def _message_index_at(buf: mmap.mmap, pos: int, size: int) -> bool:
    """Whether a well-formed MessageIndex record starts at `pos`, followed by a well-formed record head."""
    if buf[pos] != Opcode.MESSAGE_INDEX or pos + _HEAD.size + 6 > size:
        return False
    (length,) = struct.unpack_from("<Q", buf, pos + 1)
    _, entries = struct.unpack_from("<HI", buf, pos + _HEAD.size)
    after = pos + _HEAD.size + length
    if length != 6 + entries or not entries or entries % 16 or after + _HEAD.size > size:
        return False
    opcode, next_length = _HEAD.unpack_from(buf, after)
    return opcode in _KNOWN_OPCODES and after + _HEAD.size + next_length <= size


_RESYNC_AT = {Opcode.CHUNK: _chunk_at, Opcode.MESSAGE_INDEX: _message_index_at}


def _resync(buf: mmap.mmap, start: int, size: int) -> int | None:
    """Offset of the next well-formed chunk or message index record at or after `start`, or None.

    Either record's fields must agree with its length, so a hit by chance in damaged bytes is
    unlikely, and a chunk found is then checked against its CRC like any other.
    """
    found = {op: buf.find(bytes([op]), start, size) for op in _RESYNC_AT}
    while True:
        live = [(at, op) for op, at in found.items() if at >= 0]
        if not live:
            return None
        at, op = min(live)
        if _RESYNC_AT[op](buf, at, size):
            return at
        found[op] = buf.find(bytes([op]), at + 1, size)


class McapFile:
    """An MCAP file's messages, every chunk CRC-checked, damaged parts reported, never handed on.

    Args:
        path: the file.
        layout: its `McapLayout` (read once by the caller: `read_layout`).
    """

    def __init__(self, path: Path, layout: McapLayout) -> None:
        self.path = path
        self.layout = layout

    def scan(self, f: BinaryIO, *, topics: frozenset[str] | None = None, log_time_order: bool = True,
             leave_out: frozenset[int] = frozenset()) -> Iterator[ScanItem]:
        """Messages of `topics` (all when None) as (schema, channel, message), with `Lost` and `Damage` items.

        Log-time order applies to an indexed read; a linear pass is always in file order.
        `leave_out`: start offsets of chunks an indexed read passes over unread (`chunks_before`).
        """
        if self.layout.indexed:
            return self._indexed(f, topics, log_time_order=log_time_order, leave_out=leave_out)
        return self._linear(f, topics)

    def topic_messages(self, f: BinaryIO, topic: str) -> list[tuple[int, int, int]] | None:
        """(log time, chunk offset, offset in chunk) of every message on `topic`, in the order an
        indexed read yields them, from the message indexes (no chunk decompressed); None when
        the file is not indexed or a chunk holding the topic has no readable message index."""
        summary = self.layout.summary
        if not self.layout.indexed or summary is None:
            return None
        wanted = {cid for cid, c in summary.channels.items() if c.topic == topic}
        out: list[tuple[int, int, int]] = []
        for index in summary.chunk_indexes:
            if index.message_index_offsets and not wanted & index.message_index_offsets.keys():
                continue  # none of the topic's messages
            entries = self._message_index(f, index)
            if entries is None:
                return None
            out.extend((t, index.chunk_start_offset, at) for t, cid, at in entries if cid in wanted)
        # The indexed read's heap order: log time, then chunk offset, then place in the chunk.
        return sorted(out)

    def chunks_before(self, f: BinaryIO, topic: str, skip: int) -> tuple[frozenset[int], int]:
        """The chunks whose every `topic` message is among the first `skip` an indexed read yields
        (start offsets), and how many `topic` messages they hold: what a reader may pass over
        without decompressing. Leaving them out keeps every later message's place, since the
        read's order is a merge sorted on keys the message indexes give. Empty when they do not
        say (not indexed, no message index)."""
        order = self.topic_messages(f, topic) if skip > 0 else None
        if not order:
            return frozenset(), 0
        first = Counter(chunk for _, chunk, _ in order[:skip])
        every = Counter(chunk for _, chunk, _ in order)
        whole = frozenset(c for c, n in first.items() if n == every[c])
        return whole, sum(every[c] for c in whole)

    # -- through the chunk index ----------------------------------------------------------

    def _chunk_name(self, offset: int) -> str:
        number = self.layout.chunk_numbers.get(offset)
        total = len(self.layout.chunk_numbers)
        return f"chunk {number} of {total} (byte {offset})" if number else f"the chunk at byte {offset}"

    def _read_indexed_chunk(self, f: BinaryIO, index: ChunkIndex) -> list[Any]:
        f.seek(index.chunk_start_offset)
        head = f.read(_HEAD.size)
        if len(head) < _HEAD.size:
            raise _Bad("the file ends before it")
        opcode, length = _HEAD.unpack(head)
        if opcode != Opcode.CHUNK:
            raise _Bad(f"the chunk index points at a record of opcode 0x{opcode:02x}, not a chunk")
        if index.chunk_start_offset + _HEAD.size + length > self.layout.size:
            raise _Bad("its length runs past the end of the file")
        # Read within the record's own length, so a damaged inner length cannot read on past it.
        return _chunk_records(_read_chunk(f.read(length)))

    def _message_index(self, f: BinaryIO, index: ChunkIndex) -> tuple[tuple[int, int, int], ...] | None:
        """(log time, channel id, offset in chunk) of the chunk's messages from its message indexes."""
        if not index.message_index_offsets:
            return None
        entries = []
        try:
            for channel_id, offset in index.message_index_offsets.items():
                f.seek(offset)
                opcode, length = _HEAD.unpack(f.read(_HEAD.size))
                if opcode != Opcode.MESSAGE_INDEX or length > index.message_index_length:
                    return None
                record = MessageIndex.read(ReadDataStream(io.BytesIO(f.read(length))))
                if record.channel_id != channel_id:
                    return None
                entries.extend((t, channel_id, at) for t, at in record.records)
        except Exception:  # noqa: BLE001 -- message indexes carry no CRC; a bad one just says nothing
            return None
        if any(not index.message_start_time <= t <= index.message_end_time for t, _, _ in entries):
            return None
        return tuple(sorted(entries, key=lambda e: e[2]))

    def _indexed(self, f: BinaryIO, topics: frozenset[str] | None, *, log_time_order: bool,
                 leave_out: frozenset[int] = frozenset()) -> Iterator[ScanItem]:
        summary = self.layout.summary
        assert summary is not None
        channels, schemas = dict(summary.channels), dict(summary.schemas)
        wanted = None if topics is None else {cid for cid, c in channels.items() if c.topic in topics}
        chunks = [c for c in summary.chunk_indexes if c.chunk_start_offset not in leave_out
                  and (wanted is None or not c.message_index_offsets or wanted & c.message_index_offsets.keys())]
        # A heap of (log time, chunk offset, position in chunk, tie, item): the order of mcap's
        # LogTimeOrderQueue, with Lost and Damage items of damaged chunks slotted in.
        heap: list[tuple[int, int, int, int, Any]] = []
        tie = 0
        if log_time_order:
            heap = [(c.message_start_time, c.chunk_start_offset, -1, k, c) for k, c in enumerate(chunks)]
            heapq.heapify(heap)
            tie = len(heap)
        else:
            chunks.sort(key=lambda c: c.chunk_start_offset)
        pending = iter(chunks)

        def push(entry: tuple[int, int, int, Any]) -> None:
            nonlocal tie
            tie += 1
            heapq.heappush(heap, (entry[0], entry[1], entry[2], tie, entry[3]))

        while True:
            if log_time_order:
                if not heap:
                    return
                *_, item = heapq.heappop(heap)
                if not isinstance(item, ChunkIndex):
                    yield item
                    continue
                index = item
            else:
                index = next(pending, None)  # type: ignore[assignment]
                if index is None:
                    return
            out: list[tuple[int, int, int, Any]] = []
            try:
                records = self._read_indexed_chunk(f, index)
            except _Bad as exc:
                entries = self._message_index(f, index)
                damage = Damage(self._chunk_name(index.chunk_start_offset), str(exc),
                                None if entries is None else tuple((cid, t) for t, cid, _ in entries),
                                (index.message_start_time, index.message_end_time))
                last = index.message_start_time
                for t, cid, at in entries or ():
                    if wanted is None or cid in wanted:
                        out.append((t, index.chunk_start_offset, at, Lost(cid, t, damage)))
                        last = max(last, t)
                out.append((last, index.chunk_start_offset, _NO_POSITION, damage))
            else:
                for position, record in enumerate(records):
                    if isinstance(record, Message):
                        if wanted is not None and record.channel_id not in wanted:
                            continue
                        channel = channels.get(record.channel_id)
                        if channel is None:
                            raise CorruptInputError(self.path, f"{self._chunk_name(index.chunk_start_offset)}: a message "
                                                    f"on channel {record.channel_id}, which no channel record defines")
                        schema = schemas.get(channel.schema_id) if channel.schema_id else None
                        out.append((record.log_time, index.chunk_start_offset, position, (schema, channel, record)))
                    elif isinstance(record, Channel):
                        channels.setdefault(record.id, record)
                        if wanted is not None and topics is not None and record.topic in topics:
                            wanted.add(record.id)
                    elif isinstance(record, Schema):
                        schemas.setdefault(record.id, record)
            records = []  # release the chunk's records before its messages are handed on
            if log_time_order:
                for entry in out:
                    push(entry)
                out = []
            else:
                out.sort(key=lambda e: e[2])
                for entry in out:
                    yield entry[3]

    # -- one linear pass ------------------------------------------------------------------

    def _data_section_damaged(self, f: BinaryIO) -> Damage | None:
        """The data section checked against DataEnd's CRC (covers messages outside chunks)."""
        if self.layout.data_end is None or self.layout.data_end[1] == 0:
            return None
        end, stored = self.layout.data_end
        f.seek(0)
        crc, left = 0, end
        while left > 0:
            block = f.read(min(left, 1 << 24))
            if not block:
                break
            crc, left = zlib.crc32(block, crc), left - len(block)
        if crc == stored:
            return None
        return Damage("the data section", f"CRC mismatch: stored 0x{stored:08x}, computed 0x{crc:08x}")

    def _linear(self, f: BinaryIO, topics: frozenset[str] | None) -> Iterator[ScanItem]:
        """Every record in file order; damaged chunks skipped by their length, broken framing resynced."""
        size = self.layout.size
        seed = self.layout.summary
        channels: dict[int, Channel] = dict(seed.channels) if seed else {}
        schemas: dict[int, Schema] = dict(seed.schemas) if seed else {}
        data_damage = self._data_section_damaged(f)
        loose_lost: list[tuple[int, int]] = []  # messages outside chunks, dropped for a failed data CRC
        if data_damage is not None:
            data_damage.lost = ()  # filled in at the end; its Lost items go out in file order
        orphans: list[tuple[int, int]] = []  # messages whose channel record was in a damaged part
        damaged_before = False
        chunk_number = 0
        held: tuple[Damage, list[tuple[int, int, int]] | None] | None = None  # damaged chunk + its message indexes
        buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)

        def wanted(channel_id: int) -> bool:
            channel = channels.get(channel_id)
            return topics is None or (channel is not None and channel.topic in topics)

        def release() -> Iterator[ScanItem]:
            nonlocal held
            if held is None:
                return
            damage, entries = held
            held = None
            lost = None if entries is None else tuple((cid, t) for _, cid, t in sorted(entries))
            damage = Damage(damage.where, damage.why, lost, damage.span_ns, damage.final)
            for cid, t in lost or ():
                if wanted(cid):
                    yield Lost(cid, t, damage)
            yield damage

        def message(record: Message) -> Iterator[ScanItem]:
            channel = channels.get(record.channel_id)
            if channel is None:
                if not damaged_before:
                    raise CorruptInputError(self.path, f"a message on channel {record.channel_id}, which no channel record defines")
                orphans.append((record.channel_id, record.log_time))
                return
            if topics is None or channel.topic in topics:
                schema = schemas.get(channel.schema_id) if channel.schema_id else None
                if channel.schema_id and schema is None:
                    if not damaged_before:
                        raise CorruptInputError(self.path, f"channel {channel.topic!r} names schema {channel.schema_id}, "
                                                "which no schema record defines")
                    orphans.append((record.channel_id, record.log_time))
                    return
                yield schema, channel, record

        try:
            pos = len(MAGIC)
            while True:
                if pos + _HEAD.size > size:
                    yield from release()
                    if self.layout.problem is not None and self.layout.problem.final:
                        yield Damage(f"byte {size}", "no footer: cut short, or its writer never finished", final=True)
                    else:
                        yield Damage(f"byte {pos}", "the data section ends without a DataEnd record", final=True)
                    break
                opcode, length = _HEAD.unpack_from(buf, pos)
                body = pos + _HEAD.size
                if opcode == 0 or body + length > size:
                    yield from release()
                    damaged_before = True
                    resync = _resync(buf, pos + 1, size)
                    cut = self.layout.problem is not None and self.layout.problem.final
                    name = Opcode(opcode).name.lower() if opcode in _KNOWN_OPCODES else f"opcode 0x{opcode:02x}"
                    if resync is None:
                        why = (f"cut short inside a {name} record" if cut and opcode in _KNOWN_OPCODES
                               else "the record framing is broken and no intact chunk follows")
                        yield Damage(f"byte {pos}", why, final=True)
                        break
                    # Held like a damaged chunk: a message index found next says what it held.
                    held = (Damage(f"the data at bytes {pos}-{resync}", f"the record framing is broken: a {name} "
                                   f"record of {length} bytes; read on at the next intact record"), None)
                    pos = resync
                    continue
                if held is not None and opcode != Opcode.MESSAGE_INDEX:
                    yield from release()
                if opcode == Opcode.CHUNK:
                    chunk_number += 1
                    where = f"chunk {chunk_number} (byte {pos})"
                    try:
                        records = _chunk_records(_read_chunk(buf[body : body + length]))
                    except _Bad as exc:
                        damaged_before = True
                        held = (Damage(where, str(exc), None, _span(buf, pos)), None)
                    else:
                        for record in records:
                            if isinstance(record, Message):
                                yield from message(record)
                            elif isinstance(record, Channel):
                                channels[record.id] = record
                            elif isinstance(record, Schema):
                                schemas[record.id] = record
                    pos = body + length
                    continue
                stream = ReadDataStream(io.BytesIO(buf[body : body + length]))
                if opcode == Opcode.MESSAGE_INDEX and held is not None:
                    try:
                        record = MessageIndex.read(stream)
                        entries = held[1] or []
                        entries.extend((at, record.channel_id, t) for t, at in record.records)
                        held = (held[0], entries)
                    except Exception:  # noqa: BLE001 -- no CRC on message indexes: a bad one says nothing
                        pass
                elif opcode in (Opcode.MESSAGE, Opcode.CHANNEL, Opcode.SCHEMA):
                    try:
                        record = Message.read(stream, length) if opcode == Opcode.MESSAGE else \
                            Channel.read(stream) if opcode == Opcode.CHANNEL else Schema.read(stream)
                    except Exception as exc:  # noqa: BLE001 -- records outside chunks have no CRC of their own
                        damaged_before = True
                        yield Damage(f"the {Opcode(opcode).name.lower()} record at byte {pos}",
                                     f"does not parse ({type(exc).__name__}: {exc})")
                    else:
                        if isinstance(record, Channel):
                            channels[record.id] = record
                        elif isinstance(record, Schema):
                            schemas[record.id] = record
                        elif data_damage is not None:
                            loose_lost.append((record.channel_id, record.log_time))
                            if wanted(record.channel_id):
                                yield Lost(record.channel_id, record.log_time, data_damage)
                        else:
                            yield from message(record)
                elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
                    break
                pos = body + length
        finally:
            buf.close()
        yield from release()
        if data_damage is not None:
            # Messages outside chunks carry no CRC of their own: with the data section's failing,
            # none of them can be told intact (chunked messages were checked chunk by chunk).
            data_damage.lost = tuple(loose_lost)
            yield data_damage
        if orphans:
            ids = sorted({cid for cid, _ in orphans})
            yield Damage(f"channel(s) {', '.join(map(str, ids))}",
                         f"{len(orphans)} message(s) whose channel record was in a damaged part", tuple(orphans), orphans=True)


def _is_cloud(schema: Schema | None, channel: Channel) -> bool:
    if schema is None:
        return False
    if schema.name in ROS_CLOUD_SCHEMAS:
        return channel.message_encoding in ("cdr", "ros1")
    return schema.name == FOXGLOVE_CLOUD_SCHEMA and channel.message_encoding in ("protobuf", "json")


def _packet_note(msgtype: str) -> str:
    package = msgtype.split("/")[0].split(".")[0]
    return PACKET_HINTS.get(package, "")


def _seconds(stamp_ns: int) -> str:
    return f"{stamp_ns / 1e9:.3f} s"


def damage_line(path: Path, damage: Damage, lost: list[tuple[int, int]], *, what: str) -> str:
    """One warning line for a damaged part: the file, the part, why, and the `what` lost.

    Args:
        lost: (frame index, log time) of each frame the part held, from its message index.
        what: the lost things, e.g. "frame(s) on /points".
    """
    line = f"{path}: {damage.where} is damaged ({damage.why})"
    if damage.lost is None:
        span = ""
        if damage.span_ns is not None:
            a, b = damage.span_ns
            span = f", log time {_seconds(a)}" + (f" to {_seconds(b)}" if b != a else "")
        return f"{line}; dropped an unknown number of {what} (no message index says how many{span})"
    if not lost:
        return f"{line}; it held no {what}, none lost"
    named = ", ".join(f"#{i} ({_seconds(t)})" for i, t in lost[:_WARNED_LOST])
    more = f" and {len(lost) - _WARNED_LOST} more" if len(lost) > _WARNED_LOST else ""
    return f"{line}; dropped {len(lost)} {what}: {named}{more}"


@register
class McapReader(Reader):
    """Point clouds from an `.mcap` file."""

    format_name = "mcap"
    description = "MCAP with ROS 2/ROS 1 sensor_msgs/PointCloud2 or foxglove.PointCloud (protobuf, JSON)"
    #: Damage lines warned one by one; further damaged chunks are counted in one last line.
    max_damage_warnings = 10

    @classmethod
    def sniff(cls, path: Path) -> bool:
        if not path.is_file():
            return False
        if path.suffix.lower() == ".mcap":
            return True
        with path.open("rb") as f:
            return f.read(len(MAGIC)) == MAGIC

    def __init__(self, path: Path, *, topic: str | None = None) -> None:
        super().__init__(path, topic=topic)
        self._file: McapFile | None = None
        self._topic_list: list[TopicInfo] | None = None
        self._scan_notes: list[str] = []
        self._orphans: Damage | None = None
        self._final_note: str | None = None

    # -- metadata -------------------------------------------------------------------------

    def _open(self) -> BinaryIO:
        f = self.path.open("rb")
        if f.read(len(MAGIC)) != MAGIC:
            f.close()
            raise CorruptInputError(self.path, "not an MCAP file (bad magic bytes)")
        f.seek(0)
        return f

    def _mcap(self) -> McapFile:
        if self._file is None:
            with self._open() as f:
                size = f.seek(0, io.SEEK_END)
                self._file = McapFile(self.path, read_layout(f, size))
        return self._file

    def _topics(self) -> list[TopicInfo]:
        if self._topic_list is not None:
            return self._topic_list
        mcap = self._mcap()
        summary = mcap.layout.summary
        channels: dict[int, tuple[Schema | None, Channel]] = {}
        counts: Counter[int] = Counter()
        if summary is not None:
            for cid, channel in summary.channels.items():
                channels[cid] = (summary.schemas.get(channel.schema_id), channel)
        with self._open() as f:
            if mcap.layout.indexed and summary is not None and summary.statistics is not None:
                counts.update(summary.statistics.channel_message_counts)
            elif mcap.layout.indexed and summary is not None and (by_index := self._count_by_message_index(f)) is not None:
                counts = by_index
            else:  # a pass over the messages: linear files, or chunks without message indexes
                for item in mcap.scan(f, log_time_order=False):
                    if isinstance(item, tuple):
                        schema, channel, _ = item
                        channels[channel.id] = (schema, channel)
                        counts[channel.id] += 1
                    elif isinstance(item, Damage) and item.final:
                        self._final_note = f"at {item.where}, {item.why}"
                    elif isinstance(item, Damage):
                        self._scan_notes.append(f"damaged file: {item.where} is damaged ({item.why})")
                        self._orphans = item if item.orphans else self._orphans
        topics = []
        for cid, (schema, channel) in sorted(channels.items()):
            msgtype = schema.name if schema is not None else f"(no schema, {channel.message_encoding})"
            cloud = _is_cloud(schema, channel)
            note = "" if cloud else _packet_note(msgtype)
            topics.append(TopicInfo(channel.topic, msgtype, counts[cid], cloud, note))
        self._topic_list = topics
        return topics

    def _count_by_message_index(self, f: BinaryIO) -> Counter[int] | None:
        """Messages per channel from the message indexes beside each chunk (no decompression)."""
        mcap = self._mcap()
        assert mcap.layout.summary is not None
        counts: Counter[int] = Counter()
        for index in mcap.layout.summary.chunk_indexes:
            entries = mcap._message_index(f, index)  # noqa: SLF001 -- same module
            if entries is None:
                return None
            counts.update(cid for _, cid, _ in entries)
        return counts

    def info(self) -> SourceInfo:
        topics = self._topics()
        info = SourceInfo(self.path, self.format_name, topics)
        try:
            info.topic = choose_topic(topics, self.requested_topic, where=self.path)
        except RrtrackError as exc:
            info.notes.append(exc.what + (f" ({exc.why})" if exc.why else ""))
        problem = self._mcap().layout.problem
        if problem is not None and not problem.final:
            info.notes.append(f"damaged file: {problem.where} is damaged ({problem.why}); read by a linear pass instead")
        info.notes.extend(dict.fromkeys(self._scan_notes))
        if self._final_note is not None or (problem is not None and problem.final):
            info.notes.append(f"damaged file, read up to the damage: {self._final_note or problem.why}")  # type: ignore[union-attr]
        return info

    # -- frames ---------------------------------------------------------------------------

    def frames(self) -> Iterator[Frame]:
        """The topic's frames in log-time order (file order in a linear pass).

        A frame in a damaged chunk is dropped with an `InputWarning` and keeps its index (when
        the chunk's message index says where it was), so later frames keep theirs.
        """
        return self._frames(skip=0)

    def frames_from(self, start: int) -> Iterator[Frame]:
        """`islice(self.frames(), start, None)`, without decoding the `start` frames passed over.

        Through the chunk index (a complete summary), the chunks that hold only frames passed
        over are not read at all (decompressing them is most of the cost: about 2.4 ms a
        frame measured on OS1-32 recordings, the PointCloud2 decoding another 2); the frames
        passed over in the chunk where `start` falls, and every one in a linear pass, are read
        but never deserialised. The same frames come out with the same indexes. What differs,
        on damaged files only: a chunk left unread is not checked, so damage inside it is not
        warned of and its frames count as frames passed over (with `frames()` they would be
        dropped and not counted); and a skipped message that would not decode is not noticed.
        """
        if start < 0:
            raise ValueError(f"start must be >= 0, got {start}")
        return self._frames(skip=start)

    def time_span(self) -> tuple[int, int, int] | None:
        """(messages, first log time ns, last log time ns) of the point-cloud topic, from the
        chunks' message indexes (no chunk decompressed); None when the file is not indexed
        or its message indexes do not say."""
        topic = choose_topic(self._topics(), self.requested_topic, where=self.path)
        with self._open() as f:
            order = self._mcap().topic_messages(f, topic)
        if not order:
            return None
        return len(order), min(t for t, _, _ in order), max(t for t, _, _ in order)

    def _frames(self, *, skip: int) -> Iterator[Frame]:
        topics = self._topics()
        try:
            topic = choose_topic(topics, self.requested_topic, where=self.path)
        except TopicError:
            if self._orphans is None:
                raise
            raise CorruptInputError(self.path, "no point-cloud topic left: the channel records were in a damaged part of "
                                    "the file", f"{self._orphans.why} on {self._orphans.where}") from None
        mcap = self._mcap()
        problem = mcap.layout.problem
        if problem is not None and not problem.final:
            warnings.warn(f"{self.path}: {problem.where} is damaged ({problem.why}); read by a linear pass "
                          "instead, every chunk checked against its CRC", InputWarning, stacklevel=2)
        decoders: dict[int, Callable[[Message], CloudBuffer]] = {}
        what = f"frame(s) on {topic}"
        index = delivered = dropped = damaged = 0
        lost: dict[int, list[tuple[int, int]]] = {}
        final: Damage | None = None
        with self._open() as f:
            leave_out, passed = mcap.chunks_before(f, topic, skip)
            index = delivered = passed  # the frames in the chunks left unread, passed over
            for item in mcap.scan(f, topics=frozenset((topic,)), log_time_order=True, leave_out=leave_out):
                if isinstance(item, tuple) and delivered < skip:  # passed over, as islice would, undecoded
                    index += 1
                    delivered += 1
                elif isinstance(item, tuple):
                    schema, channel, message = item
                    decode = decoders.get(channel.id)
                    if decode is None:
                        decode = decoders[channel.id] = self._decoder(schema, channel)
                    where = f"{self.path}:{topic}#{index}"
                    try:
                        cloud = decode(message)
                    except RrtrackError:
                        raise
                    except Exception as exc:  # a decoder library's own error on a bad message
                        raise CorruptInputError(where, f"message does not decode as {schema.name if schema else '?'}",
                                                str(exc)) from exc
                    yield decode_cloud(cloud, index=index, where=where, fallback_stamp_ns=message.log_time)
                    index += 1
                    delivered += 1
                elif isinstance(item, Lost):
                    lost.setdefault(id(item.damage), []).append((index, item.log_time))
                    index += 1
                    dropped += 1
                elif item.final:
                    final = item
                else:
                    damaged += 1
                    if damaged <= self.max_damage_warnings:
                        warnings.warn(damage_line(self.path, item, lost.pop(id(item), []), what=what), InputWarning, stacklevel=2)
        if damaged > self.max_damage_warnings:
            warnings.warn(f"{self.path}: {damaged - self.max_damage_warnings} more damaged part(s); {dropped} {what} dropped "
                          "in all", InputWarning, stacklevel=2)
        if final is not None:
            warnings.warn(f"{self.path}: file is damaged at {final.where} ({final.why}); recovered {delivered} {what} "
                          "before the damage" + (f", {dropped} dropped in damaged chunks" if dropped else ""),
                          InputWarning, stacklevel=2)
        if delivered == 0 and (final is not None or damaged):
            raise CorruptInputError(self.path, f"no frame on {topic!r} could be read intact", "see the warnings above")
        if delivered == 0:
            raise EmptyInputError(self.path, f"topic {topic!r} has no messages")

    def _decoder(self, schema: Schema | None, channel: Channel) -> Callable[[Message], CloudBuffer]:
        assert schema is not None  # guaranteed by choose_topic: only cloud topics are chosen
        where = f"{self.path}:{channel.topic}"
        if schema.name in ROS_CLOUD_SCHEMAS and channel.message_encoding == "cdr":
            from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

            ros2 = Ros2DecoderFactory().decoder_for(channel.message_encoding, schema)
            if ros2 is None:
                raise CorruptInputError(where, f"cannot build a ROS 2 decoder for schema {schema.name}")
            return lambda m: cloud_from_ros(ros2(m.data), where=where)
        if schema.name in ROS_CLOUD_SCHEMAS:  # ROS 1 serialisation inside MCAP
            from rosbags.typesys import Stores, get_typestore

            store = get_typestore(Stores.ROS1_NOETIC)
            return lambda m: cloud_from_ros(store.deserialize_ros1(m.data, "sensor_msgs/msg/PointCloud2"), where=where)
        if channel.message_encoding == "protobuf":
            from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

            proto = ProtobufDecoderFactory().decoder_for(channel.message_encoding, schema)
            if proto is None:
                raise CorruptInputError(where, "foxglove.PointCloud channel has no protobuf schema")
            return lambda m: _foxglove_cloud(_proto_dict(proto(m.data)), where=where)
        return lambda m: _foxglove_cloud(json.loads(m.data), where=where)


def _proto_dict(msg: Any) -> dict[str, Any]:
    """The fields of a foxglove.PointCloud protobuf message as the JSON encoding spells them."""
    pose = msg.pose if msg.HasField("pose") else None
    return {
        "timestamp": {"sec": msg.timestamp.seconds, "nsec": msg.timestamp.nanos},
        "frame_id": msg.frame_id,
        "pose": None
        if pose is None
        else {
            "position": {"x": pose.position.x, "y": pose.position.y, "z": pose.position.z},
            "orientation": {"x": pose.orientation.x, "y": pose.orientation.y, "z": pose.orientation.z, "w": pose.orientation.w},
        },
        "point_stride": msg.point_stride,
        "fields": [{"name": f.name, "offset": f.offset, "type": int(f.type)} for f in msg.fields],
        "data": msg.data,
    }


_FOXGLOVE_TYPE_NAMES = {"UINT8": 1, "INT8": 2, "UINT16": 3, "INT16": 4, "UINT32": 5, "INT32": 6, "FLOAT32": 7, "FLOAT64": 8}


def _foxglove_cloud(msg: dict[str, Any], *, where: str) -> CloudBuffer:
    """A foxglove.PointCloud (always unorganized) as a CloudBuffer, pose applied to the points."""
    fields = []
    for f in msg.get("fields", []):
        kind = f.get("type", 0)
        kind = _FOXGLOVE_TYPE_NAMES.get(kind, 0) if isinstance(kind, str) else int(kind)
        if kind not in FOXGLOVE_DATATYPES:
            raise CorruptInputError(where, f"field {f.get('name')!r} has unknown numeric type {f.get('type')!r}")
        fields.append(PointField(str(f["name"]), int(f.get("offset", 0)), FOXGLOVE_DATATYPES[kind]))
    data = msg.get("data", b"")
    if isinstance(data, str):  # JSON encoding carries bytes as base64
        data = base64.b64decode(data)
    stride = int(msg.get("point_stride", 0))
    if stride <= 0:
        raise CorruptInputError(where, f"point_stride is {stride}")
    if len(data) % stride:
        raise CorruptInputError(where, f"data holds {len(data)} bytes, not a multiple of point_stride {stride}")
    stamp = msg.get("timestamp") or {}
    stamp_ns = int(stamp.get("sec", 0)) * 1_000_000_000 + int(stamp.get("nsec", 0))
    width = len(data) // stride
    pose = msg.get("pose")
    if pose:
        data = _apply_pose(np.frombuffer(data, np.uint8).copy(), fields, stride, pose)
    return CloudBuffer(tuple(fields), 1, width, stride, stride * width, data, False, stamp_ns, str(msg.get("frame_id", "")))


def _apply_pose(raw: np.ndarray, fields: list[PointField], stride: int, pose: dict[str, Any]) -> np.ndarray:
    """Move x/y/z by the cloud's pose (foxglove puts points in the pose's frame)."""
    p, q = pose.get("position") or {}, pose.get("orientation") or {}
    t = np.array([p.get("x", 0.0), p.get("y", 0.0), p.get("z", 0.0)])
    x, y, z, w = (float(q.get(k, d)) for k, d in (("x", 0.0), ("y", 0.0), ("z", 0.0), ("w", 1.0)))
    if not t.any() and (x, y, z, w) == (0.0, 0.0, 0.0, 1.0):
        return raw
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    by_name = {f.name: f for f in fields}
    if not all(c in by_name for c in "xyz"):
        return raw
    dtype = np.dtype({"names": list("xyz"), "formats": ["<" + by_name[c].dtype for c in "xyz"],
                      "offsets": [by_name[c].offset for c in "xyz"], "itemsize": stride})
    view = raw.view(dtype)
    xyz = np.stack([view[c].astype(np.float64) for c in "xyz"], axis=1) @ rot.T + t
    for k, c in enumerate("xyz"):
        view[c] = xyz[:, k]
    return raw
