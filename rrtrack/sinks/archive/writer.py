"""`McapArchiveSink`: writes every stage of every frame to an MCAP archive (`rrtrack.archive.format`)."""

from __future__ import annotations

import array
import struct
import time
import types
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import mcap.writer as mcap_writer
import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from rrtrack.archive.codec import encode_message, encode_record, record_jsonschema, record_types
from rrtrack.archive.format import (
    ARCHIVE_METADATA,
    FLOOR_FRAME,
    FORMAT_VERSION,
    FRAME_SCHEMA,
    FRAME_TOPIC,
    LOG_TOPIC,
    SCENE_OBJECTS_TOPIC,
    SCENE_ROIS_TOPIC,
    SCENE_TRACKS_TOPIC,
    STAGE_BITS,
    STAGE_OF_TOPIC,
    SVM_STAGE_OF_TOPIC,
    TRACKS,
    TRANSFORM_TOPIC,
    VOTING_CHANNELS,
    RecordChannel,
    cloud_with_membership,
    encode_frame_record,
    frame_jsonschema,
    frame_records,
    membership,
    packed_membership,
    record_kind,
)
from rrtrack.archive.source import Source
from rrtrack.io.pointcloud2 import CloudBuffer, PointField
from rrtrack.io.write import POINTCLOUD2_MSGDEF, _typestore
from rrtrack.sinks.archive.scene import Scene, frame_views
from rrtrack.sinks.files import WholeFile
from rrtrack.types import FrameResult

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_ROS_CODE = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}
#: zstd of the archive's chunks: level 3's strategy (double fast) with smaller tables (hash 2^12,
#: chain 2^15 entries: they stay in cache), 5-byte matches and a 1 MiB window (a chunk is a frame).
#: On the chunks of six recordings (simulated OS1-32 and VLP-16; real VLP-16 seq C, OS1-128, OS0-32,
#: VLP-32C) it takes 0.73x the time of level 3 (median) for 1.002x its size (at most 1.005x):
#: ~1.7 ms a frame less on OS1-32. Levels 1 and 2 are faster still but 5-7 % larger on VLP-16
#: frames. `zstd_level=N` compresses at level N instead (level 3 writes the mcap library's own
#: bytes); benchmarks/bench_logging.py prints these options' time and size on its chunks.
ZSTD_PARAMS = {"strategy": 2, "window_log": 20, "chain_log": 15, "hash_log": 12, "search_log": 1, "min_match": 5,
               "target_length": 0}
# bytes_per_stage names the scene topics by the view drawn: the svm method's object boxes are clusters.
_STAGE_OF_TOPIC = {"voting": STAGE_OF_TOPIC, "svm": SVM_STAGE_OF_TOPIC}


class McapArchiveSink:
    """Writes every stage of every frame to an MCAP archive (see `rrtrack.archive.format`).

    Use as a context manager: `finish()` (summary, indexes, footer) runs on exit, also after an
    error or Ctrl-C; a killed process leaves every frame up to the last one written readable.

    The channels of the voting records are registered up front, those of the svm records on the
    first frame that has them. The views follow the records' kind; a frame without records
    (waiting for the floor) gets the views of the kind seen last, the voting ones before any.

    Args:
        path: output `.mcap` file.
        keep_input: write the input cloud (with per-point membership) on `input_topic`, which
            makes the archive a valid input to `rrtrack run` and is what `rrtrack replay` draws
            (a full archive). Without it the per-point records go packed into the frame record,
            and replay needs `source` to find the clouds.
        input_topic: topic of the input cloud (keep the recording's own, e.g. `/ouster/points`).
        compression: chunk compression, "zstd", "lz4" or "none".
        zstd_level: a zstd level instead of `ZSTD_PARAMS` (3: the mcap library's own compression).
        frames_per_chunk: frames per chunk; the chunk is closed and the file flushed after that
            many frames (1: a crash loses at most the frame being written).
        recording_id: the Rerun recording id of the live run, stored so a replay can write the
            same record.
        source: with `keep_input=False`, the recording the run read (`rrtrack.archive.source`),
            named in the metadata so `rrtrack replay` can join the stage records with its clouds
            (a stages archive, `rrtrack run --archive stages`).

    Attributes:
        bytes_per_stage: stage name -> serialized message bytes per frame (one entry per frame, a list-like array;
            0 where the stage wrote nothing): "input" is the cloud as the driver published it,
            "membership" the two per-point fields, then the method's stages (`STAGE_OF_TOPIC`).
        bytes_per_topic: the same per topic.
        write_ms: wall time of each `write`, ms.
        file_bytes: size of the file after each flush.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        keep_input: bool = True,
        input_topic: str = "/points",
        compression: Literal["zstd", "lz4", "none"] = "zstd",
        zstd_level: int | None = None,
        frames_per_chunk: int = 1,
        recording_id: str = "",
        source: Source | None = None,
    ) -> None:
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
        from foxglove_schemas_protobuf.Log_pb2 import Log
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
        from mcap_protobuf.schema import build_file_descriptor_set

        if keep_input and source is not None:
            raise ValueError("an archive that keeps the input clouds names no source (source needs keep_input=False)")
        self.path = Path(path)
        self.keep_input = keep_input
        self.input_topic = input_topic
        self.frames_per_chunk = max(1, int(frames_per_chunk))
        self._file = WholeFile(self.path)
        self._good_bytes = 0  # the file's size after its last complete frame (0: none yet)
        # Chunks are closed at frame boundaries by Writer.flush() (mcap >= 1.6), so chunk_size is
        # set far above a frame. Older mcap has no flush(): a chunk per message, closed at once.
        self._can_flush = callable(getattr(Writer, "flush", None))
        self._writer = Writer(self._file, chunk_size=1 << 30 if self._can_flush else 1, compression=_COMPRESSION[compression])
        _keep_chunk_indexes_packed(self._writer)
        self._zstd = _zstd_module(zstd_level)
        self._writer.start(profile="ros2" if keep_input else "", library="rrtrack")
        self._writer.add_metadata(ARCHIVE_METADATA, {
            "format_version": FORMAT_VERSION, "input_topic": input_topic if keep_input else "",
            "keep_input": str(keep_input).lower(), "stage_bits": STAGE_BITS, "floor_frame": FLOOR_FRAME,
            # The Rerun recording id of the live run, so a replay can write the same record.
            "recording_id": recording_id,
            **(source.metadata() if source is not None else {}),
        })
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = defaultdict(int)
        if keep_input:
            schema = self._writer.register_schema("sensor_msgs/msg/PointCloud2", "ros2msg", POINTCLOUD2_MSGDEF.encode())
            self._channels[input_topic] = self._writer.register_channel(input_topic, "cdr", schema)
        for cls, topics in ((SceneUpdate, (SCENE_ROIS_TOPIC, SCENE_OBJECTS_TOPIC, SCENE_TRACKS_TOPIC)),
                            (FrameTransform, (TRANSFORM_TOPIC,)), (Log, (LOG_TOPIC,))):
            schema = self._writer.register_schema(cls.DESCRIPTOR.full_name, "protobuf",
                                                  build_file_descriptor_set(cls).SerializeToString())
            for topic in topics:
                self._channels[topic] = self._writer.register_channel(topic, "protobuf", schema)
        self._types = record_types()
        for channel in (*VOTING_CHANNELS, TRACKS):
            self._register_record(channel)
        frame_schema = self._writer.register_schema(FRAME_SCHEMA, "jsonschema", frame_jsonschema())
        self._channels[FRAME_TOPIC] = self._writer.register_channel(FRAME_TOPIC, "json", frame_schema)
        self._Log, self._FrameTransform = Log, FrameTransform
        self._scene = Scene()
        self._store = _typestore() if keep_input else None
        self._empty_cloud_bytes: dict[tuple[Any, ...], int] = {}
        self._kind = "voting"  # the records kind seen last: the views of a frame without records
        self._pending = 0
        self._closed = False
        self.frames = 0
        # One number a frame each, kept for the whole run: in arrays (8 bytes a number, where a list
        # of ints took ~36: ~1 kB a frame over the stages and topics; 10,000 frames, 10 MB).
        self.bytes_per_stage: dict[str, list[int]] = defaultdict(_Column)
        self.bytes_per_topic: dict[str, list[int]] = defaultdict(_Column)
        self.write_ms: list[float] = _Column("d")
        self.file_bytes: list[int] = _Column()

    # -- writing -----------------------------------------------------------------------------------

    def _register_record(self, channel: RecordChannel) -> None:
        """A json channel for one record type (its JSON schema lists the record's fields)."""
        schema = self._writer.register_schema(channel.schema, "jsonschema",
                                              record_jsonschema(channel.schema, self._types[channel.type_name]))
        self._channels[channel.topic] = self._writer.register_channel(channel.topic, "json", schema)

    def _add(self, topic: str, data: bytes, stamp_ns: int, sizes: dict[str, int]) -> None:
        self._writer.add_message(self._channels[topic], stamp_ns, data, stamp_ns, self._sequence[topic])
        self._sequence[topic] += 1
        sizes[topic] = sizes.get(topic, 0) + len(data)

    def write(self, result: FrameResult) -> None:
        """Append one frame's record; the chunk is closed and flushed every `frames_per_chunk` frames."""
        t0 = time.perf_counter()
        frame = result.frame
        t = int(frame.stamp_ns)
        sizes: dict[str, int] = {}
        stage_bytes: dict[str, int] = defaultdict(int)
        if self.keep_input:
            stage, obj, how = membership(result)
            cloud = cloud_with_membership(frame, stage, obj)
            data = _cloud_cdr(cloud, self._store)
            self._add(self.input_topic, data, t, sizes)
            raw = self._raw_cloud_bytes(cloud)
            stage_bytes["input"] += raw
            stage_bytes["membership"] += len(data) - raw
        else:  # no cloud to carry the per-point records: they go into the frame record
            how = packed_membership(result)
        self._kind = record_kind(result) or self._kind
        present = {}
        for name, channel, record in frame_records(result):
            present[name] = record is not None
            if channel is None or record is None:
                continue
            if channel.topic not in self._channels:
                self._register_record(channel)
            # Per-point fields are in the cloud (or the frame record), see `membership`.
            self._add(channel.topic, encode_message(encode_record(record, packed=channel.packed, exclude=channel.per_point)),
                      t, sizes)
        for topic, msg in frame_views(self._scene, self._FrameTransform, result, self._kind):
            self._add(topic, msg.SerializeToString(), t, sizes)
        for text in result.warnings:
            log = self._Log(level=self._Log.WARNING, message=text, name="rrtrack")
            log.timestamp.FromNanoseconds(t)
            self._add(LOG_TOPIC, log.SerializeToString(), t, sizes)
        self._add(FRAME_TOPIC, encode_message(encode_frame_record(result, present, how)), t, sizes)
        self.frames += 1
        self._pending += 1
        if self._pending >= self.frames_per_chunk:
            self.flush()
        stage_of = _STAGE_OF_TOPIC[self._kind]
        for topic, n in sizes.items():
            if topic != self.input_topic:
                stage_bytes[stage_of[topic]] += n
        _append_row(self.bytes_per_stage, stage_bytes, self.frames)
        _append_row(self.bytes_per_topic, sizes, self.frames)
        self.write_ms.append((time.perf_counter() - t0) * 1e3)

    def _raw_cloud_bytes(self, cloud: CloudBuffer) -> int:
        """Bytes of the cloud message without the membership fields, as the driver published it.

        `data` is the last variable-length field of a PointCloud2 (only a bool follows), so the
        size is that of the same message with empty data plus the data's length (cached per layout).
        """
        # The driver's layout (`encode_cloud`): organized clouds carry uint32 `t`, not float32 `time`.
        fields = tuple(PointField("t", f.offset, "u4") if f.name == "time" and cloud.height > 1 else f for f in cloud.fields[:-2])
        key = (cloud.frame_id, cloud.height, fields)
        empty = self._empty_cloud_bytes.get(key)
        if empty is None:
            stub = CloudBuffer(fields, cloud.height, 0, 0, 0, b"", False, cloud.stamp_ns, cloud.frame_id)
            empty = self._empty_cloud_bytes[key] = len(_cloud_cdr(stub, self._store))
        step = cloud.point_step - 3  # without int16 `object` and uint8 `stage`
        return empty + cloud.height * cloud.width * step

    def flush(self) -> None:
        """Close the open chunk and push it to the OS: everything written so far survives a crash."""
        if self._pending and not self._closed:
            if self._can_flush:
                with _chunks_compressed_by(self._zstd):
                    self._writer.flush()
            else:
                self._file.flush()
            self._pending = 0
            self._good_bytes = self._file.tell()
            self.file_bytes.append(self._good_bytes)

    def stop_at_last_frame(self) -> None:
        """After a write error: cut the file back to its last complete frame and end it there.

        The frames before stay a valid MCAP: the file ends with DataEnd and a Footer without a
        summary (which every MCAP reader reads by a pass over the data; rrtrack's readers do). If
        even those few bytes cannot be written, the file is left cut at the frame boundary, which
        readers take as a truncated MCAP with every complete frame. Closes the sink.
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._file.cut(self._good_bytes)
            if self._good_bytes:
                tail = RecordBuilder()
                DataEnd(0).write(tail)
                Footer(0, 0, 0).write(tail)
                try:
                    self._file.write_at(self._good_bytes, tail.end() + MCAP0_MAGIC)
                except OSError:
                    self._file.cut(self._good_bytes)
        finally:
            self._file.close()

    def close(self) -> None:
        """Write the summary and footer and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            with _chunks_compressed_by(self._zstd):
                self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> McapArchiveSink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def _zstd_module(level: int | None) -> Any:
    """What the mcap writer takes for the `zstandard` module: `compress` at `level` (None: `ZSTD_PARAMS`), one context reused."""
    import zstandard

    if level is None:
        return types.SimpleNamespace(compress=zstandard.ZstdCompressor(
            compression_params=zstandard.ZstdCompressionParameters(**ZSTD_PARAMS)).compress)
    return types.SimpleNamespace(compress=zstandard.ZstdCompressor(level=level).compress)


@contextmanager
def _chunks_compressed_by(zstd: Any) -> Iterator[None]:
    """The mcap writer's chunks compressed by `zstd` while in the block (it has no level option).

    The writer looks up its module's `zstandard` when it closes a chunk, so it is swapped for the
    calls that close chunks (flush, finish) and put back; a run writes its archive from one thread.
    """
    real = mcap_writer.zstandard
    mcap_writer.zstandard = zstd
    try:
        yield
    finally:
        mcap_writer.zstandard = real


def _cloud_cdr(cloud: CloudBuffer, store: Any) -> bytes:
    """A CloudBuffer as ROS 2 PointCloud2 CDR bytes (like `rrtrack.io.write.pointcloud2_cdr`).

    rosbags serialises the message around empty data; the data goes in here. `data` is the last
    sequence of a PointCloud2 and only `is_dense` (a bool: no padding) follows it, so the message is
    the stub up to data's length, the length, the data and the stub's last byte -- one copy of the
    megabyte instead of three (rosbags' buffer, its bytes, the chunk's), the same bytes.
    """
    types = store.types
    msg = types["sensor_msgs/msg/PointCloud2"](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=cloud.stamp_ns // 1_000_000_000, nanosec=cloud.stamp_ns % 1_000_000_000),
            frame_id=cloud.frame_id,
        ),
        height=cloud.height, width=cloud.width,
        fields=[types["sensor_msgs/msg/PointField"](name=f.name, offset=f.offset, datatype=_ROS_CODE[f.dtype], count=f.count)
                for f in cloud.fields],
        is_bigendian=False, point_step=cloud.point_step, row_step=cloud.row_step,
        data=_NO_DATA, is_dense=False,
    )
    stub = bytes(store.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))
    data = memoryview(cloud.data).cast("B")
    return b"".join((stub[:-5], struct.pack("<I", data.nbytes), data, stub[-1:]))


_NO_DATA = np.zeros(0, np.uint8)


def _append_row(table: dict[str, list[int]], row: dict[str, int], frames: int) -> None:
    """Append this frame's sizes; a key seen for the first time is back-filled with zeros."""
    for key in set(table) | set(row):
        column = table[key]
        column.extend([0] * (frames - 1 - len(column)))
        column.append(row.get(key, 0))


class _Column(array.array):  # type: ignore[type-arg]
    """A list of numbers, one a frame, as an array (int64 by default): equal to the list of the same numbers."""

    def __new__(cls, typecode: str = "q", *args: Any) -> _Column:
        return super().__new__(cls, typecode, *args)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (list, tuple)):
            return self.tolist() == list(other)
        return super().__eq__(other)

    __hash__ = None  # type: ignore[assignment]


class _PackedChunkIndexes:
    """The mcap writer's chunk indexes (the summary's ChunkIndex records, one a chunk: a frame) kept as
    their record bytes, ~200 bytes a chunk, where the writer's own list of ChunkIndex objects with a dict
    of the channels' message-index offsets took ~1.3 kB (13 MB over 10,000 frames). The summary it
    writes at `finish` is the same bytes: each record is written by the ChunkIndex's own `write`."""

    def __init__(self) -> None:
        self._data = bytearray()
        self._ends = array.array("q")

    def append(self, index: Any) -> None:
        builder = RecordBuilder()
        index.write(builder)
        self._data += builder.end()
        self._ends.append(len(self._data))

    def __len__(self) -> int:
        return len(self._ends)

    def __iter__(self) -> Iterator[Any]:
        start = 0
        for end in self._ends:
            yield _Record(self._data[start:end])
            start = end


class _Record:
    """A record already serialized: written as it is."""

    __slots__ = ("data",)

    def __init__(self, data: bytes | bytearray) -> None:
        self.data = data

    def write(self, builder: RecordBuilder) -> None:
        builder.write(self.data)


def _keep_chunk_indexes_packed(writer: Writer) -> None:
    """Have the writer keep its chunk indexes packed (`_PackedChunkIndexes`), where its version keeps them in a list."""
    name = "_Writer__chunk_indices"
    if isinstance(getattr(writer, name, None), list) and not getattr(writer, name):
        setattr(writer, name, _PackedChunkIndexes())
