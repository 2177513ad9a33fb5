"""Every valid MCAP opens, whatever the writer's options; every damaged one is noticed, never handed on altered.

Three sources of files:

* the mcap library's own `Writer`, over every option it has that changes the file's layout;
* `conformance_file`: the variants of the mcap conformance suite (foxglove/mcap
  `tests/conformance`, MIT), rebuilt here record by record as its `generate-inputs.ts` builds
  them -- the suite's `.mcap` files are Git LFS objects, not in the repository's tree -- with
  ten point clouds in place of its ten 3-byte messages, so that frames can be compared;
* damaged copies of both: bytes flipped in a chunk, in the summary, in a record's framing, a
  file cut inside a chunk.
"""

from __future__ import annotations

import functools
import io
import itertools
import struct
import warnings
import zlib
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pytest
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer

from rrtrack.cli.main import main
from rrtrack.errors import CorruptInputError, InputWarning, TopicError
from rrtrack.io import open_source
from rrtrack.io.mcap import MAGIC, McapReader
from rrtrack.io.write import POINTCLOUD2_MSGDEF, pointcloud2_cdr
from rrtrack.types import Frame

from conftest import assert_same_frame, unorganized_frame

SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "case1_os1-32_0.7s.mcap"
TOPIC = "/points"


@functools.cache
def _store() -> object:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


_CDR: dict[int, tuple[Frame, bytes]] = {}  # serialising is the slow part of these tests: once per frame


def cdr(frame: Frame) -> bytes:
    """The frame as PointCloud2 CDR bytes (cached; the frame is kept so its id stays its own)."""
    if id(frame) not in _CDR:
        _CDR[id(frame)] = (frame, pointcloud2_cdr(frame, _store()))
    return _CDR[id(frame)][1]


def clouds(n: int = 10, *, points: int = 40, seed: int = 3) -> list[Frame]:
    rng = np.random.default_rng(seed)
    return [unorganized_frame(rng, index=i, n=points) for i in range(n)]


def write(path: Path, frames: list[Frame], **options: object) -> Path:
    """The frames as PointCloud2 on /points, a JSON side topic, an attachment and a metadata record."""
    with path.open("wb") as f:
        w = Writer(f, **options)  # type: ignore[arg-type]
        w.start("ros2", "rrtrack-test")
        sid = w.register_schema("sensor_msgs/msg/PointCloud2", "ros2msg", POINTCLOUD2_MSGDEF.encode())
        cid = w.register_channel(TOPIC, "cdr", sid)
        jid = w.register_channel("/status", "json", w.register_schema("status", "jsonschema", b"{}"))
        w.add_metadata("rrtrack.test", {"k": "v"})
        for fr in frames:
            w.add_message(cid, fr.stamp_ns, cdr(fr), fr.stamp_ns)
            w.add_message(jid, fr.stamp_ns, b'{"ok": true}', fr.stamp_ns)
        w.add_attachment(1, 2, "calibration.json", "application/json", b"{}")
        w.finish()
    return path


def read(path: Path) -> tuple[list[Frame], list[str]]:
    """Frames and the InputWarning lines of reading them."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames = list(open_source(path).frames())
    return frames, [str(w.message) for w in caught if issubclass(w.category, InputWarning)]


def assert_never_altered(originals: list[Frame], back: list[Frame], *, same_index: bool = True) -> None:
    """Every frame read back is an original (found by its stamp), in order, at its index unless a loss was uncounted."""
    by_stamp = {f.stamp_ns: f for f in originals}
    assert [f.stamp_ns for f in back] == sorted(f.stamp_ns for f in back)
    for frame in back:
        assert_same_frame(by_stamp[frame.stamp_ns], frame)
        if same_index:
            assert frame.index == by_stamp[frame.stamp_ns].index


# -- the mcap Writer's options ---------------------------------------------------------------

LAYOUTS = {
    "unchunked": {"use_chunking": False},
    **{f"chunk-per-message-{c.name.lower()}": {"chunk_size": 1, "compression": c} for c in CompressionType},
    **{f"chunks-of-3-frames-{c.name.lower()}": {"chunk_size": 3000, "compression": c} for c in CompressionType},
}
INDEXES = {"all-indexes": IndexType.ALL, "no-index": IndexType.NONE, "chunk-index-only": IndexType.CHUNK,
           "no-chunk-index": IndexType.MESSAGE | IndexType.ATTACHMENT | IndexType.METADATA}
SUMMARY_FLAGS = ("repeat_channels", "repeat_schemas", "use_statistics", "use_summary_offsets")


@pytest.mark.parametrize("index", INDEXES)
@pytest.mark.parametrize("layout", LAYOUTS)
def test_every_writer_option_reads_back_the_same_frames(tmp_path: Path, layout: str, index: str) -> None:
    """Chunked or not, zstd / lz4 / none, each index set and each summary flag: same frames, no warning, indexed when it can be."""
    frames = clouds(6)
    chunked = layout != "unchunked"
    for k, flags in enumerate(itertools.product((True, False), repeat=len(SUMMARY_FLAGS))):
        options = dict(zip(SUMMARY_FLAGS, flags, strict=True))
        path = write(tmp_path / f"{k}.mcap", frames, index_types=INDEXES[index], **LAYOUTS[layout], **options)
        reader = open_source(path)
        label = f"{layout} {index} {options}"
        with warnings.catch_warnings():
            warnings.simplefilter("error", InputWarning)
            info = reader.info()
            back = list(reader.frames())
        assert {t.name: t.count for t in info.topics} == {TOPIC: 6, "/status": 6}, label
        assert info.topic == TOPIC and not info.notes, label
        assert len(back) == len(frames), label
        for a, b in zip(frames, back, strict=True):
            assert_same_frame(a, b)
        # The chunk index is used whenever the summary allows it (the fast path: topic filter, log-time order).
        can_index = chunked and bool(INDEXES[index] & IndexType.CHUNK) and options["repeat_channels"] and options["repeat_schemas"]
        assert isinstance(reader, McapReader) and reader._mcap().layout.indexed == can_index, label  # noqa: SLF001


@pytest.mark.parametrize("crcs", [(True, True), (False, False), (False, True)], ids=["all-crcs", "no-crcs", "data-crc-only"])
@pytest.mark.parametrize("layout", ["unchunked", "chunk-per-message-zstd"])
def test_crc_options_read_back(tmp_path: Path, layout: str, crcs: tuple[bool, bool]) -> None:
    """enable_crcs / enable_data_crcs on or off: all frames, no warning."""
    frames = clouds(4)
    path = write(tmp_path / "c.mcap", frames, enable_crcs=crcs[0], enable_data_crcs=crcs[1], **LAYOUTS[layout])
    back, said = read(path)
    assert said == [] and len(back) == 4
    for a, b in zip(frames, back, strict=True):
        assert_same_frame(a, b)


def rewrite(src: Path, dst: Path, **options: object) -> Path:
    """Every schema, channel and message of `src` written again with the given Writer options."""
    with src.open("rb") as f, dst.open("wb") as out:
        w = Writer(out, **options)  # type: ignore[arg-type]
        w.start("ros2", "rrtrack-test")
        schemas: dict[int, int] = {}
        chans: dict[int, int] = {}
        for schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
            if channel.id not in chans:
                if schema is not None and schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                chans[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                       schemas[schema.id] if schema else 0, dict(channel.metadata))
            w.add_message(chans[channel.id], message.log_time, message.data, message.publish_time)
        w.finish()
    return dst


BARE = {"repeat_channels": False, "repeat_schemas": False, "use_statistics": False, "use_summary_offsets": False,
        "index_types": IndexType.NONE}


@pytest.mark.parametrize("options", [
    {"repeat_channels": False},  # was: "no point-cloud topic (topics: none)"
    {"use_statistics": False, "use_chunking": False},  # was: "damaged file"
    {**BARE, "compression": CompressionType.LZ4, "chunk_size": 1},
], ids=["no-repeated-channels", "unchunked-no-statistics", "bare-lz4"])
def test_cli_info_and_run_on_writer_variants(tmp_path: Path, capsys: pytest.CaptureFixture[str], options: dict[str, object]) -> None:
    """`rrtrack info` and `rrtrack run` exit 0 on the sample recording rewritten with other options, and say nothing is wrong."""
    path = rewrite(SAMPLE, tmp_path / "variant.mcap", **options)
    assert main(["info", str(path)]) == 0
    out, err = capsys.readouterr()
    assert "/ouster/points" in out and "frames    7" in out and "note" not in out and err == ""
    assert main(["run", str(path), "-o", str(tmp_path / "out"), "--quiet", "--no-rrd", "--no-archive"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert (tmp_path / "out" / "tracks.csv").exists()


# -- the conformance suite's variants --------------------------------------------------------

# foxglove/mcap tests/conformance/variants/types.ts: feature -> the suffix in the file name.
FEATURES = {"ch": "UseChunks", "mx": "UseMessageIndex", "st": "UseStatistics", "rsh": "UseRepeatedSchemas",
            "rch": "UseRepeatedChannelInfos", "chx": "UseChunkIndex", "sum": "UseSummaryOffset", "pad": "AddExtraDataToRecords"}
# TenMessages' log times (inputs.ts): out of order, with a tie.
TEN_LOG_TIMES = (0, 2, 1, 3, 3, 5, 4, 7, 8, 9)
T0 = 1_700_000_000_000_000_000


def variants() -> Iterable[frozenset[str]]:
    """generateTestVariants.ts's rules for an input with schema, channel and messages (no attachment or metadata)."""
    for bits in itertools.product((False, True), repeat=len(FEATURES)):
        f = frozenset(name for name, on in zip(FEATURES, bits, strict=True) if on)
        if "sum" in f and not f & {"chx", "rsh", "rch", "st"}:
            continue
        if f & {"chx", "mx"} and "ch" not in f:
            continue
        yield f


def _record(record: object, *, pad: bool) -> bytes:
    """One record's bytes; padded records carry extra bytes after their fields (readers must skip them)."""
    b = RecordBuilder()
    record.write(b)  # type: ignore[attr-defined]
    data = bytearray(b.end())
    if pad:
        data += b"\x01\x02\x03"
        struct.pack_into("<Q", data, 1, len(data) - 9)
    return bytes(data)


def conformance_file(features: frozenset[str], records: list[Schema | Channel | Message]) -> bytes:
    """A conformance variant, built as foxglove/mcap tests/conformance/scripts/generate-inputs.ts does."""
    pad = "pad" in features
    out = bytearray(MAGIC)
    out += _record(Header(profile="", library=""), pad=pad)
    inner = bytearray()
    indexes: dict[int, list[tuple[int, int]]] = {}
    messages = [r for r in records if isinstance(r, Message)]
    for r in records:
        if "ch" in features:
            if isinstance(r, Message) and "mx" in features:
                indexes.setdefault(r.channel_id, []).append((r.log_time, len(inner)))
            inner += _record(r, pad=False)  # the chunk builder never pads
        else:
            out += _record(r, pad=pad and not isinstance(r, Message))
    chunk_indexes = []
    if "ch" in features:
        start, end = min(m.log_time for m in messages), max(m.log_time for m in messages)
        offset = len(out)
        out += _record(Chunk(compression="", data=bytes(inner), message_start_time=start, message_end_time=end,
                             uncompressed_crc=zlib.crc32(inner), uncompressed_size=len(inner)), pad=False)
        length = len(out) - offset
        offsets, mi_start = {}, len(out)
        for cid, entries in indexes.items():
            offsets[cid] = len(out)
            out += _record(MessageIndex(channel_id=cid, records=entries), pad=pad)
        if "chx" in features:
            chunk_indexes.append(ChunkIndex(message_start_time=start, message_end_time=end, chunk_start_offset=offset,
                                            chunk_length=length, message_index_offsets=offsets,
                                            message_index_length=len(out) - mi_start, compression="",
                                            compressed_size=len(inner), uncompressed_size=len(inner)))
    out += _record(DataEnd(data_section_crc=zlib.crc32(out)), pad=False)
    summary_start = len(out)
    groups = []
    for feature, opcode, kind in (("rsh", Opcode.SCHEMA, Schema), ("rch", Opcode.CHANNEL, Channel)):
        if feature in features:
            at = len(out)
            for r in records:
                if isinstance(r, kind):
                    out += _record(r, pad=pad)
            groups.append((opcode, at, len(out) - at))
    if "st" in features:
        at = len(out)
        counts: dict[int, int] = {}
        for m in messages:
            counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
        out += _record(Statistics(message_count=len(messages), schema_count=sum(isinstance(r, Schema) for r in records),
                                  channel_count=sum(isinstance(r, Channel) for r in records), attachment_count=0,
                                  metadata_count=0, chunk_count=int("ch" in features),
                                  message_start_time=min(m.log_time for m in messages),
                                  message_end_time=max(m.log_time for m in messages), channel_message_counts=counts), pad=pad)
        groups.append((Opcode.STATISTICS, at, len(out) - at))
    at = len(out)
    for index in chunk_indexes:
        out += _record(index, pad=pad)
    if chunk_indexes:
        groups.append((Opcode.CHUNK_INDEX, at, len(out) - at))
    has_summary = len(out) != summary_start
    offset_start = 0
    if "sum" in features:
        offset_start = len(out)
        for opcode, at, length in groups:
            out += _record(SummaryOffset(group_opcode=opcode, group_start=at, group_length=length), pad=pad)
    footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start if has_summary else 0, offset_start)
    crc = zlib.crc32(footer_head, zlib.crc32(out[summary_start:]))
    out += _record(Footer(summary_start=summary_start if has_summary else 0, summary_offset_start=offset_start,
                          summary_crc=crc), pad=False)
    return bytes(out + MAGIC)


def ten_clouds(frames: list[Frame]) -> list[Schema | Channel | Message]:
    """inputs.ts's TenMessages, each message a point cloud logged at T0 + its log time (ms)."""
    return [Schema(id=1, name="sensor_msgs/msg/PointCloud2", encoding="ros2msg", data=POINTCLOUD2_MSGDEF.encode()),
            Channel(id=1, topic=TOPIC, message_encoding="cdr", schema_id=1, metadata={"foo": "bar"}),
            *(Message(channel_id=1, log_time=T0 + t * 1_000_000, publish_time=T0 + t * 1_000_000,
                      data=cdr(fr), sequence=seq) for seq, (t, fr) in enumerate(zip(TEN_LOG_TIMES, frames, strict=True)))]


def test_conformance_variants_read_as_the_mcap_library_reads_them(tmp_path: Path) -> None:
    """All 154 TenMessages variants: the frames the mcap library's own reader gives, in its order, no warning."""
    # Header stamps equal the log times, so frame order can be checked on stamps.
    frames = [_restamp(fr, T0 + t * 1_000_000) for fr, t in zip(clouds(10), TEN_LOG_TIMES, strict=True)]
    all_variants = list(variants())
    assert len(all_variants) == 154  # as many TenMessages files as the suite has
    for features in all_variants:
        name = "-".join(["TenClouds", *sorted(features)])
        path = tmp_path / f"{name}.mcap"
        path.write_bytes(conformance_file(features, ten_clouds(frames)))
        indexed = {"ch", "chx", "rch", "rsh"} <= features
        with path.open("rb") as f:  # the mcap library: the seeking reader where the summary allows it
            reader = SeekingReader(f) if indexed else NonSeekingReader(f)
            expected = [m.log_time for _, _, m in reader.iter_messages(log_time_order=indexed)]
        with warnings.catch_warnings():
            warnings.simplefilter("error", InputWarning)
            source = open_source(path)
            info = source.info()
            back = list(source.frames())
        assert [(t.name, t.count) for t in info.topics] == [(TOPIC, 10)] and not info.notes, name
        assert [f.stamp_ns for f in back] == expected, name
        by_stamp = {f.stamp_ns: f for f in frames if f.stamp_ns != T0 + 3_000_000}
        for f in back:
            if f.stamp_ns in by_stamp:  # the tie at 3 ms: two clouds, either order is the library's
                assert_same_frame(by_stamp[f.stamp_ns], f)


def _restamp(frame: Frame, stamp_ns: int) -> Frame:
    return Frame(stamp_ns=stamp_ns, frame_id=frame.frame_id, index=frame.index, points_xyz=frame.points_xyz,
                 intensity=frame.intensity, ring=frame.ring, point_time_s=frame.point_time_s)


def test_conformance_schemaless_and_empty_variants(tmp_path: Path) -> None:
    """OneSchemalessMessage (schema id 0) is listed as what it is; NoData has no topic: clear TopicErrors, no crash."""
    schemaless = [Channel(id=1, topic="example", message_encoding="text", schema_id=0, metadata={}),
                  Message(channel_id=1, log_time=2, publish_time=1, data=b"\x01\x02\x03", sequence=10)]
    for features in variants():
        if "rsh" in features:
            continue  # no schema to repeat (generateTestVariants.ts)
        path = tmp_path / "one.mcap"
        path.write_bytes(conformance_file(features, schemaless))
        info = open_source(path).info()
        assert [(t.name, t.msgtype, t.count, t.is_cloud) for t in info.topics] == [("example", "(no schema, text)", 1, False)]
        with pytest.raises(TopicError, match=r"no point-cloud topic in the recording \(topics: example"):
            list(open_source(path).frames())


# -- damaged files ---------------------------------------------------------------------------


def flip(path: Path, start: int, n: int = 64) -> Path:
    data = bytearray(path.read_bytes())
    data[start : start + n] = bytes(b ^ 0xFF for b in data[start : start + n])
    out = path.with_name(f"flipped-{start}.mcap")
    out.write_bytes(bytes(data))
    return out


def chunk_indexes(path: Path) -> list[ChunkIndex]:
    with path.open("rb") as f:
        summary = SeekingReader(f).get_summary()
    assert summary is not None
    return sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_flipped_chunk_drops_its_frame_and_says_which(tmp_path: Path, compression: str) -> None:
    """64 bytes flipped in chunk 6's data: frame #5 dropped, named in one warning, every other frame intact at its index."""
    frames = clouds(12, points=300)
    path = write(tmp_path / "r.mcap", frames, chunk_size=1, compression=CompressionType[compression.upper()])
    chunks = [c for c in chunk_indexes(path) if 1 in c.message_index_offsets]  # the /points chunks
    hit = chunks[5]
    back, said = read(flip(path, hit.chunk_start_offset + hit.chunk_length // 2))
    assert [f.index for f in back] == [0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 11]
    assert_never_altered(frames, back)
    assert len(said) == 1, said
    number = chunk_indexes(path).index(hit) + 1
    assert said[0].startswith(f"{tmp_path}/flipped-")
    assert f"chunk {number} of 24 (byte {hit.chunk_start_offset}) is damaged (" in said[0]
    assert "CRC mismatch" in said[0] or "does not decode" in said[0]
    assert said[0].endswith(f"dropped 1 frame(s) on /points: #5 ({frames[5].stamp_ns / 1e9:.3f} s)")


def test_64_flipped_bytes_anywhere_never_alter_a_frame(tmp_path: Path) -> None:
    """The issue's case, at 40 places over the file, indexed and linear: never an altered frame, only hit chunks lost, always said."""
    frames = clouds(8, points=200)
    # The same data section twice: with a summary (read through the chunk index), and without (linear).
    linear = {**BARE, "index_types": IndexType.MESSAGE}
    for name, options in {"indexed": {"chunk_size": 1}, "linear": {"chunk_size": 1, **linear}}.items():
        path = write(tmp_path / f"{name}.mcap", frames, **options)
        size = path.stat().st_size
        chunks = chunk_indexes(write(tmp_path / "ref.mcap", frames, chunk_size=1))  # same data section as `path`
        for start in np.linspace(len(MAGIC) + 30, size - 64, 40).astype(int):
            try:
                back, said = read(flip(path, int(start)))
            except CorruptInputError as exc:  # the chunk holding the channel records, and no summary repeats them
                assert name == "linear" and "channel record" in str(exc), (name, start, exc)
                continue
            assert_never_altered(frames, back, same_index=False)
            cloud_chunks = [c for c in chunks if 1 in c.message_index_offsets]
            hit = [k for k, c in enumerate(cloud_chunks) if c.chunk_start_offset < start + 64 and start < c.chunk_start_offset + c.chunk_length]
            assert len(back) >= len(frames) - len(hit), (name, start, said)
            if len(back) < len(frames):
                assert said, (name, start)


def test_uncompressed_chunk_records_flipped(tmp_path: Path) -> None:
    """An uncompressed chunk holding several frames, 8 of its bytes flipped: all its frames dropped and named, CRC mismatch."""
    frames = clouds(9, points=300)
    path = write(tmp_path / "r.mcap", frames, chunk_size=3 * len(cdr(frames[0])), compression=CompressionType.NONE)
    chunks = chunk_indexes(path)
    assert len(chunks) >= 3
    with path.open("rb") as f:  # the frames in chunk 2, by the mcap library
        f.seek(chunks[1].chunk_start_offset + 9)
        held = [r.log_time for r in breakup_chunk(Chunk.read(ReadDataStream(f))) if isinstance(r, Message) and r.channel_id == 1]
    assert len(held) >= 2
    back, said = read(flip(path, chunks[1].chunk_start_offset + 200, 8))
    assert_never_altered(frames, back)
    lost = [f for f in frames if f.stamp_ns in held]
    assert [f.index for f in back] == [f.index for f in frames if f.stamp_ns not in held]
    assert len(said) == 1
    assert f"chunk 2 of {len(chunks)}" in said[0] and "CRC mismatch: stored 0x" in said[0]
    assert said[0].endswith(f"dropped {len(lost)} frame(s) on /points: " + ", ".join(f"#{f.index} ({f.stamp_ns / 1e9:.3f} s)" for f in lost))


def test_flipped_summary_reads_linearly_and_loses_nothing(tmp_path: Path) -> None:
    """The summary failing its CRC: one warning, a linear pass, every frame."""
    frames = clouds(5)
    path = write(tmp_path / "r.mcap", frames, chunk_size=1)
    with path.open("rb") as f:
        f.seek(-(29 + 8), io.SEEK_END)
        summary_start = struct.unpack("<Q", f.read(29)[9:17])[0]
    back, said = read(flip(path, summary_start + 20, 16))
    assert len(back) == 5 and [f.index for f in back] == list(range(5))
    assert_never_altered(frames, back)
    assert len(said) == 1 and "the summary section is damaged (CRC mismatch: stored 0x" in said[0]
    assert "read by a linear pass instead" in said[0]
    assert "damaged file: the summary section" in open_source(flip(path, summary_start + 20, 16)).info().notes[-1]


def test_cut_inside_a_chunk(tmp_path: Path) -> None:
    """Cut in the middle of chunk 4 (frame #3): frames #0-#2 exact, one warning naming the cut and the count."""
    frames = clouds(8, points=300)
    path = write(tmp_path / "r.mcap", frames, chunk_size=1, compression=CompressionType.NONE)
    chunks = [c for c in chunk_indexes(path) if 1 in c.message_index_offsets]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: chunks[3].chunk_start_offset + chunks[3].chunk_length // 2])
    back, said = read(cut)
    assert [f.index for f in back] == [0, 1, 2]
    assert_never_altered(frames, back)
    assert len(said) == 1
    assert said[0] == (f"{cut}: file is damaged at byte {chunks[3].chunk_start_offset} (cut short inside a chunk record); "
                       "recovered 3 frame(s) on /points before the damage")


def test_broken_framing_in_a_linear_pass_resyncs_at_the_next_chunk(tmp_path: Path) -> None:
    """No summary (a recorder killed), a chunk's record length flipped: that chunk lost, every later frame read."""
    frames = clouds(8, points=300)
    path = write(tmp_path / "r.mcap", frames, chunk_size=1)
    chunks = [c for c in chunk_indexes(path) if 1 in c.message_index_offsets]
    data = bytearray(path.read_bytes()[: chunks[-1].chunk_start_offset])  # killed before frame #7's chunk
    start = chunks[2].chunk_start_offset + 1
    data[start : start + 8] = bytes(b ^ 0xFF for b in data[start : start + 8])
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(data))
    back, said = read(broken)
    assert [f.index for f in back] == [0, 1, 3, 4, 5, 6]  # the message index after the broken chunk counts frame #2
    assert_never_altered(frames, back)
    assert len(said) == 2
    assert f"the data at bytes {chunks[2].chunk_start_offset}-" in said[0] and "the record framing is broken" in said[0]
    assert "dropped 1 frame(s) on /points: #2 " in said[0]
    assert said[1].endswith("recovered 6 frame(s) on /points before the damage, 1 dropped in damaged chunks")


def test_chunks_without_message_index_say_the_count_is_unknown(tmp_path: Path) -> None:
    """A damaged chunk with no message index beside it: dropped, 'an unknown number of frames', its time range."""
    frames = clouds(6, points=300)
    path = write(tmp_path / "r.mcap", frames, chunk_size=1, index_types=IndexType.CHUNK)
    chunks = chunk_indexes(path)
    back, said = read(flip(path, chunks[4].chunk_start_offset + chunks[4].chunk_length // 2))
    assert len(back) == 5 and len(said) == 1
    assert "dropped an unknown number of frame(s) on /points (no message index says how many, log time" in said[0]
    assert_never_altered(frames, back, same_index=False)  # nothing says a frame is missing: later ones are numbered on
    assert [f.index for f in back] == list(range(5))


def test_unchunked_file_with_data_crc_refuses_altered_messages(tmp_path: Path) -> None:
    """Unchunked messages carry no CRC of their own: with the data-section CRC failing none is handed on, one clear error."""
    frames = clouds(4, points=300)
    path = write(tmp_path / "r.mcap", frames, use_chunking=False, enable_data_crcs=True)
    with pytest.warns(InputWarning, match=r"the data section is damaged \(CRC mismatch: .*dropped 4 frame\(s\) on /points"):
        with pytest.raises(CorruptInputError, match=r"no frame on '/points' could be read intact"):
            list(open_source(flip(path, path.stat().st_size // 2, 4)).frames())


def test_cli_on_a_damaged_chunk(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`rrtrack info` on a file with a damaged chunk: exit 0, the frames that are left, one warning line naming the chunk."""
    frames = clouds(6, points=300)
    path = write(tmp_path / "r.mcap", frames, chunk_size=1)
    hit = [c for c in chunk_indexes(path) if 1 in c.message_index_offsets][2]
    damaged = flip(path, hit.chunk_start_offset + hit.chunk_length // 2)
    assert main(["info", str(damaged)]) == 0
    out, err = capsys.readouterr()
    assert "frames    5" in out
    assert err.count("\n") == 1 and err.startswith(f"warning: {damaged}: chunk ") and "dropped 1 frame(s) on /points: #2" in err
