"""Archive -> FrameResults: read back what `McapArchiveSink` wrote, exactly as the pipeline made it.

`read_archive` rebuilds each frame from its messages (the format: `rrtrack.archive.format`): the
`Frame` from the cloud, `foreground` / `roi_index` / `Objects.point_object` (svm method:
`SvmRecords.kept`, `Clusters.labels`, and `Clusters.point_index` from them) from the cloud's
per-point `stage` and `object` fields, the stage records (the svm method's learning step too)
from the `rrtrack.*` JSON channels, the warnings from the foxglove.Log channel, background
learning, floor_from_sensor and per-stage stats from the frame record.

A stages archive (`rrtrack run --archive stages`) holds no cloud: each `Frame` is read from the
recording its metadata names (`rrtrack.archive.source.Source`: found where the run found it or
where the caller says, content hash checked first, re-opened with the run's reader, topic and
sensor model), taken in step with the frame records by index, stamp and sensor frame; the
per-point records are packed in the frame record. Everything else is read as from a full one.

The records come back typed: `SvmRecords` (method "svm") when the frame has the svm method's
records, else `VotingRecords` (method "voting": an archive does not say whether the voting or
the hybrid method wrote them), and None for a frame whose frame record lists no stage record
(the method was waiting for the floor). Values and dtypes come back equal, so a sink draws a
replayed run exactly as the live one. A frame is delivered when its frame record (written last) has been read, so an
archive cut short by a crash yields every complete frame, then an `InputWarning`. Every chunk is checked against its
CRC: a frame with any message in a damaged chunk is dropped whole (its messages share its log time), with one
`InputWarning` naming the chunk, and the frames after it come back as written.
"""

from __future__ import annotations

import io
import json
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.records import Channel, Metadata, Schema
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
from rrtrack.archive.source import Source
from rrtrack.errors import ConfigError, CorruptInputError, EmptyInputError, InputNotFoundError, InputWarning
from rrtrack.io import open_source
from rrtrack.io.mcap import MAGIC, ROS_CLOUD_SCHEMAS, Damage, Lost, McapFile, read_layout
from rrtrack.io.pointcloud2 import cloud_from_ros, decode_cloud
from rrtrack.types import Frame, FrameResult, StageStats, SvmRecords, VotingRecords

# Errors the mcap library raises on a damaged first record (archive_metadata).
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


def read_archive(path: str | Path, *, source: str | Path | None = None) -> Iterator[FrameResult]:
    """The FrameResults an archive holds, in the order they were written.

    A full archive holds its input clouds; a stages archive names its source instead, and the
    frames are read from that recording (`source` when it was moved; see `open_archive`).

    Every chunk is checked against its CRC (`rrtrack.io.mcap.McapFile`): the frames a damaged
    chunk held are dropped with one `InputWarning` naming the chunk, never rebuilt from what is
    left of them, and reading goes on with the next intact frame.

    Raises:
        InputNotFoundError: no such file; a stages archive's source is missing.
        CorruptInputError: not an rrtrack archive, written without the input cloud and naming no
            source (`keep_input=False`: there are no points to rebuild frames from), a source
            whose content changed or whose frames do not line up with the archive's.
        ConfigError: `source` given for a full archive.
        EmptyInputError: an intact archive without frames.
    """
    yield from open_archive(path, source=source)


def open_archive(path: str | Path, *, source: str | Path | None = None) -> Iterator[FrameResult]:
    """`read_archive`, with every check that needs no frame made now (not on the first `next`).

    For a stages archive that is finding its source (`source`, else where the run found it)
    and checking its content hash (the whole recording is read once), then opening it with the
    reader, topic and sensor model the run used: a caller can refuse a replay before it writes
    anything. Raises what `read_archive` does.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(path, "no such file")
    meta = archive_metadata(path)
    if meta is None:
        raise CorruptInputError(path, "not an rrtrack archive (no rrtrack.archive metadata record)",
                                "run a raw recording through `rrtrack run` first")
    named = Source.from_metadata(meta)
    if meta.get("keep_input") == "false" and named is None:
        raise CorruptInputError(path, "archive written without the input cloud (keep_input=False)", "replay needs the points")
    if named is None:
        if source is not None:
            raise ConfigError("--source", f"{path} is a full archive: it holds its input clouds and names no source")
        return _read(path, None)
    return _read(path, _SourceFrames(named, named.locate(archive=path, override=source), archive=path))


class _SourceFrames:
    """The frames of a stages archive's source, taken in step with the archive's frame records."""

    def __init__(self, named: Source, found: Path, *, archive: Path) -> None:
        self.where = found
        self.reader = open_source(found, format=named.format or None, topic=named.topic or None,
                                  sensor=named.sensor or None)
        chosen = self.reader.info().topic
        if named.chosen_topic and chosen != named.chosen_topic:
            raise CorruptInputError(found, f"is read on topic {chosen!r}, the run that wrote {archive} read "
                                           f"{named.chosen_topic!r}")
        self._frames = self.reader.frames()

    def take(self, record: dict[str, Any], *, where: str) -> Frame:
        """The source's frame the frame record `record` was made from (earlier ones are skipped:
        a run over frames A:B, or frames lost in a damaged chunk).

        Raises:
            CorruptInputError: the source has no such frame, or its stamp or sensor frame differ.
        """
        index, stamp_ns = int(record["index"]), int(record["stamp_ns"])
        for frame in self._frames:
            if frame.index < index:
                continue
            if frame.index == index and frame.stamp_ns == stamp_ns and frame.frame_id == record["frame_id"]:
                return frame
            raise CorruptInputError(where, f"frame #{index} (stamp {stamp_ns} ns, {record['frame_id']!r}) does not line up "
                                           f"with the source's frame #{frame.index} (stamp {frame.stamp_ns} ns, "
                                           f"{frame.frame_id!r}) in {self.where}",
                                    "the source is not read as when the archive was written")
        raise CorruptInputError(where, f"the source {self.where} ends before frame #{index}")

    def close(self) -> None:
        close = getattr(self._frames, "close", None)
        if callable(close):
            close()
        close = getattr(self.reader, "close", None)
        if callable(close):
            close()


def _read(path: Path, source: _SourceFrames | None) -> Iterator[FrameResult]:
    try:
        yield from _read_frames(path, source)
    finally:
        if source is not None:
            source.close()


def _read_frames(path: Path, source: _SourceFrames | None) -> Iterator[FrameResult]:
    types = record_types()
    factories = (Ros2DecoderFactory(), ProtobufDecoderFactory(), JsonDecoderFactory())
    decoders: dict[int, Callable[[bytes], Any]] = {}
    final: Damage | None = None
    count = dropped = 0
    with path.open("rb") as f:
        mcap = McapFile(path, read_layout(f, f.seek(0, io.SEEK_END)))
        problem = mcap.layout.problem
        if problem is not None and not problem.final:
            warnings.warn(f"{path}: {problem.where} is damaged ({problem.why}); read by a linear pass instead, "
                          "every chunk checked against its CRC", InputWarning, stacklevel=2)
        pending = _Pending()
        # Every message of a frame carries the frame's sensor time as its log time (archive
        # format), so a damaged part's lost messages name the frames it cut into: those are
        # dropped whole, wherever their other messages are.
        lost_stamps: set[int] = set()
        lost_spans: list[tuple[int, int]] = []
        check_next = False  # a damage that says nothing of what it held: the next frame is checked

        def is_lost(stamp: int) -> bool:
            return stamp in lost_stamps or any(a <= stamp <= b for a, b in lost_spans)

        # File order, not log-time order: a frame's messages end with its frame record.
        for item in mcap.scan(f, log_time_order=False):
            if isinstance(item, Lost):
                continue
            if isinstance(item, Damage):
                if item.final:
                    final = item
                    continue
                stamps = sorted({t for _, t in item.lost or ()})
                if item.lost is not None:
                    lost_stamps.update(stamps)
                elif item.span_ns is not None:
                    lost_spans.append(item.span_ns)
                else:
                    check_next = True
                if pending.started and not is_lost(min(pending.times)):
                    stamps.append(min(pending.times))  # cut into by a damage that does not name it
                pending = _Pending()
                dropped += len(stamps)
                warnings.warn(_archive_damage_line(path, item, stamps, count), InputWarning, stacklevel=2)
                continue
            schema, channel, message = item
            topic = channel.topic
            cloud = schema is not None and schema.name in ROS_CLOUD_SCHEMAS
            if not (cloud or topic in _RECORD_TOPICS or topic in (LOG_TOPIC, FRAME_TOPIC)):
                continue  # foxglove views: for other tools, not needed to rebuild the results
            if is_lost(message.log_time):
                continue  # a message of a frame that lost others in a damaged part
            decode = decoders.get(channel.id) or decoders.setdefault(channel.id, _decoder(factories, schema, channel, path))
            decoded = decode(message.data)
            pending.times.add(message.log_time)
            if cloud:
                pending.messages["cloud"] = (decoded, message.log_time, topic)
            elif topic in _RECORD_TOPICS:
                pending.messages[topic] = decoded
            elif topic == LOG_TOPIC:
                pending.logs.append(decoded.message)
            else:
                where = f"{path}#{count}"
                if check_next:  # a frame that may have begun in the damaged part: all its messages must be here
                    check_next = False
                    try:
                        if pending.times != {message.log_time}:
                            raise CorruptInputError(where, "frame begun in a damaged chunk")
                        result = _frame_result(decoded, pending, types, where=where, source=source)
                    except CorruptInputError:
                        dropped += 1
                        warnings.warn(f"{path}: dropped the frame at log time {message.log_time / 1e9:.3f} s: its first "
                                      "messages were in the damaged part before it", InputWarning, stacklevel=2)
                        pending = _Pending()
                        continue
                else:
                    result = _frame_result(decoded, pending, types, where=where, source=source)
                yield result
                count += 1
                pending = _Pending()
    if final is not None:
        warnings.warn(f"{path}: archive is damaged at {final.where} ({final.why}); recovered {count} frame(s) before "
                      "the damage" + (f", {dropped} dropped in damaged chunks" if dropped else ""), InputWarning, stacklevel=2)
    elif count == 0 and dropped:
        raise CorruptInputError(path, "no frame of the archive could be read intact", "see the warnings above")
    elif count == 0:
        raise EmptyInputError(path, "archive holds no frames")


class _Pending:
    """The messages of the frame being read, until its frame record closes it."""

    __slots__ = ("logs", "messages", "times")

    def __init__(self) -> None:
        self.messages: dict[str, Any] = {}
        self.logs: list[str] = []
        self.times: set[int] = set()

    @property
    def started(self) -> bool:
        return bool(self.times)


def _decoder(factories: tuple[DecoderFactory, ...], schema: Schema | None, channel: Channel, path: Path) -> Callable[[bytes], Any]:
    for factory in factories:
        decoder = factory.decoder_for(channel.message_encoding, schema)
        if decoder is not None:
            return decoder
    raise CorruptInputError(path, f"no decoder for channel {channel.topic!r} ({channel.message_encoding})")


def _archive_damage_line(path: Path, damage: Damage, stamps: list[int], count: int) -> str:
    line = f"{path}: {damage.where} is damaged ({damage.why})"
    after = f"after frame #{count - 1}" if count else "before the first frame"
    if damage.lost is None and damage.span_ns is not None:
        a, b = damage.span_ns
        extra = f" and {len(stamps)} cut into" if stamps else ""
        return f"{line}; dropped every frame logged from {a / 1e9:.3f} s to {b / 1e9:.3f} s{extra} (no message index says more)"
    if damage.lost is None and not stamps:
        return f"{line}; dropped an unknown number of frames {after} (no message index says how many)"
    if not stamps:
        return f"{line}; it held no frame, none lost"
    named = ", ".join(f"{t / 1e9:.3f} s" for t in stamps[:8]) + (" and more" if len(stamps) > 8 else "")
    return f"{line}; dropped {len(stamps)} frame(s) {after} (log time {named})"


def _frame_result(record: dict[str, Any], frame_messages: _Pending, types: dict[str, type], *, where: str,
                  source: _SourceFrames | None) -> FrameResult:
    pending, logs = frame_messages.messages, frame_messages.logs
    stage: np.ndarray | None
    obj: np.ndarray | None
    if source is not None:  # a stages archive: the frame from its source, the per-point records packed
        if "cloud" in record["membership"].values():
            raise CorruptInputError(where, "per-point records said to be in a cloud a stages archive does not hold")
        frame, stage, obj = source.take(record, where=where), None, None
    else:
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
    if len(logs) != int(record["warnings"]):
        raise CorruptInputError(where, f"frame record says {record['warnings']} warning(s), found {len(logs)}")
    ffs = record["floor_from_sensor"]
    return FrameResult(
        frame=frame, method=kind if records is not None else "voting", records=records,  # type: ignore[arg-type]
        tracks=decode_record(tracks, types) if tracks is not None else types["Tracks"].empty(),
        floor_from_sensor=None if ffs is None else decode_array(ffs),
        stages=tuple(StageStats(s["name"], float(s["ms"]), int(s["output_bytes"])) for s in record["stages"]),
        warnings=tuple(logs),
    )


def _records(kind: str, messages: dict[RecordChannel, dict[str, Any]], record: dict[str, Any], stage: np.ndarray | None,
             obj: np.ndarray | None, types: dict[str, type], *, where: str) -> VotingRecords | SvmRecords:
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
