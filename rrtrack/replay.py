"""Archive -> FrameResults: read back what `McapArchiveSink` wrote, exactly as the pipeline made it.

`read_archive` rebuilds each frame from its messages (the format: `rrtrack.archive.format`): the
`Frame` from the cloud, `foreground` / `roi_index` / `Objects.point_object` (svm method:
`SvmRecords.kept`, `Clusters.labels`, and `Clusters.point_index` from them) from the cloud's
per-point `stage` and `object` fields, the stage records (the svm method's learning step too)
from the `rrtrack.*` JSON channels, the warnings from the foxglove.Log channel, background
learning, floor_from_sensor and per-stage stats from the frame record.

The records come back typed: `SvmRecords` (method "svm") when the frame has the svm method's
records, else `VotingRecords` (method "voting": an archive does not say whether the voting or
the hybrid method wrote them), and None for a frame whose frame record lists no stage record
(the method was waiting for the floor). Values and dtypes come back equal, so a sink draws a
replayed run exactly as the live one. A frame is delivered when its frame record (written last) has been read, so an
archive cut short by a crash yields every complete frame, then an `InputWarning`.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from rrtrack.archive.codec import decode_array, decode_record, record_types
from rrtrack.archive.format import (
    ARCHIVE_METADATA,
    FRAME_RECORDS,
    FRAME_TOPIC,
    LOG_TOPIC,
    SVM_CHANNELS,
    TRACKS,
    RecordChannel,
    decode_membership,
    point_fields,
)
from rrtrack.errors import CorruptInputError, EmptyInputError, InputNotFoundError, InputWarning
from rrtrack.io.mcap import MAGIC, ROS_CLOUD_SCHEMAS
from rrtrack.io.pointcloud2 import cloud_from_ros, decode_cloud
from rrtrack.types import FrameResult, StageStats, SvmRecords, VotingRecords

# Errors the mcap library raises on damaged data (as in rrtrack.io.mcap).
_DAMAGE = (McapError, EOFError, ValueError, KeyError, IndexError, OSError, RuntimeError, AssertionError)
_RECORD_TOPICS = {channel.topic for table in FRAME_RECORDS.values() for _, channel in table if channel is not None}
_SVM_TOPICS = {channel.topic for channel in SVM_CHANNELS}


class JsonDecoderFactory(DecoderFactory):
    """Decodes `json`-encoded channels (the mcap library ships none)."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        return json.loads if message_encoding == "json" else None


def archive_metadata(path: str | Path) -> dict[str, str] | None:
    """The `rrtrack.archive` metadata record of an MCAP, or None when it has none.

    The sink writes it right after the header, so only the first records are read (a cut or
    killed archive is recognised too).
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                return None
            f.seek(0)
            for i, record in enumerate(StreamReader(f, skip_magic=False, record_size_limit=1 << 30).records):
                if isinstance(record, Metadata):
                    if record.name == ARCHIVE_METADATA:
                        return dict(record.metadata)
                elif i > 0:  # anything but metadata after the header: not an archive
                    return None
    except (OSError, *_DAMAGE):
        return None
    return None


def is_archive(path: str | Path) -> bool:
    """True for an MCAP written by `McapArchiveSink` (not a raw sensor recording)."""
    return Path(path).is_file() and archive_metadata(path) is not None


def _summary_ok(f: BinaryIO) -> bool:
    try:
        summary = make_reader(f).get_summary()
    except _DAMAGE:
        return False
    return summary is not None and bool(summary.chunk_indexes)


def read_archive(path: str | Path) -> Iterator[FrameResult]:
    """The FrameResults an archive holds, in the order they were written.

    Raises:
        InputNotFoundError: no such file.
        CorruptInputError: not an rrtrack archive, or written without the input cloud
            (`keep_input=False`: there are no points to rebuild frames from).
        EmptyInputError: an intact archive without frames.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(path, "no such file")
    meta = archive_metadata(path)
    if meta is None:
        raise CorruptInputError(path, "not an rrtrack archive (no rrtrack.archive metadata record)",
                                "run a raw recording through `rrtrack run` first")
    if meta.get("keep_input") == "false":
        raise CorruptInputError(path, "archive written without the input cloud (keep_input=False)", "replay needs the points")
    types = record_types()
    factories = [Ros2DecoderFactory(), ProtobufDecoderFactory(), JsonDecoderFactory()]
    damage: str | None = None
    count = 0
    with path.open("rb") as f:
        intact = _summary_ok(f)
        f.seek(0)
        reader = make_reader(f, decoder_factories=factories) if intact else NonSeekingReader(
            f, decoder_factories=factories, record_size_limit=1 << 30)
        # File order, not log-time order: a frame's messages end with its frame record.
        messages = reader.iter_decoded_messages(log_time_order=False)
        pending: dict[str, Any] = {"logs": []}
        while True:
            try:
                schema, channel, message, decoded = next(messages)
            except StopIteration:
                break
            except _DAMAGE as exc:
                damage = f"{type(exc).__name__}: {exc}"
                break
            topic = channel.topic
            if schema is not None and schema.name in ROS_CLOUD_SCHEMAS:
                pending["cloud"] = (decoded, message.log_time, topic)
            elif topic in _RECORD_TOPICS:
                pending[topic] = decoded
            elif topic == LOG_TOPIC:
                pending["logs"].append(decoded.message)
            elif topic == FRAME_TOPIC:
                yield _frame_result(decoded, pending, types, where=f"{path}#{count}")
                count += 1
                pending = {"logs": []}
    if damage is not None or not intact:
        warnings.warn(f"{path}: archive is damaged ({damage or 'no summary'}); recovered {count} frame(s) before the damage",
                      InputWarning, stacklevel=2)
    elif count == 0:
        raise EmptyInputError(path, "archive holds no frames")


def _frame_result(record: dict[str, Any], pending: dict[str, Any], types: dict[str, type], *, where: str) -> FrameResult:
    if "cloud" not in pending:
        raise CorruptInputError(where, "frame record without its cloud")
    msg, log_time, topic = pending["cloud"]
    cloud = cloud_from_ros(msg, where=f"{where}:{topic}")
    frame = decode_cloud(cloud, index=int(record["index"]), where=f"{where}:{topic}", fallback_stamp_ns=log_time)
    stage, obj = point_fields(cloud, frame, where=where)
    listed = {name for name, present in record["records"].items() if present}
    kind = "svm" if _SVM_TOPICS & pending.keys() else "voting"
    messages: dict[RecordChannel, dict[str, Any]] = {}
    for name, channel in FRAME_RECORDS[kind]:
        if name in listed:
            if channel is None or channel.topic not in pending:
                raise CorruptInputError(where, f"frame record lists {name} but its message is missing")
            messages[channel] = pending[channel.topic]
    tracks = messages.pop(TRACKS, None)
    # Stage records when the method had the floor; none while it waited for it.
    records = _records(kind, messages, record, stage, obj, types, where=where) if messages else None
    if len(pending["logs"]) != int(record["warnings"]):
        raise CorruptInputError(where, f"frame record says {record['warnings']} warning(s), found {len(pending['logs'])}")
    ffs = record["floor_from_sensor"]
    return FrameResult(
        frame=frame, method=kind if records is not None else "voting", records=records,  # type: ignore[arg-type]
        tracks=decode_record(tracks, types) if tracks is not None else types["Tracks"].empty(),
        floor_from_sensor=None if ffs is None else decode_array(ffs),
        stages=tuple(StageStats(s["name"], float(s["ms"]), int(s["output_bytes"])) for s in record["stages"]),
        warnings=tuple(pending["logs"]),
    )


def _records(kind: str, messages: dict[RecordChannel, dict[str, Any]], record: dict[str, Any], stage: np.ndarray,
             obj: np.ndarray, types: dict[str, type], *, where: str) -> VotingRecords | SvmRecords:
    """The frame's typed records: every record of its kind, the per-point ones from the membership."""
    points = decode_membership(record["membership"], kind, stage, obj, where=where)
    fields = {}
    for name, channel in FRAME_RECORDS[kind]:
        if channel is None or channel is TRACKS:
            continue
        if channel not in messages:
            raise CorruptInputError(where, f"frame record lacks {name}, which {kind} records always have")
        fields[channel.field] = decode_record(messages[channel], types, **(points.objects if channel.per_point else {}))
    if kind == "svm":
        return SvmRecords(kept=_required(points.roi_index, "kept", where), **fields)
    return VotingRecords(background_learning=bool(record["learning"]), foreground=points.foreground,
                         roi_index=_required(points.roi_index, "roi_index", where), **fields)


def _required(array: np.ndarray | None, name: str, where: str) -> np.ndarray:
    if array is None:
        raise CorruptInputError(where, f"the frame's records have no {name}")
    return array
