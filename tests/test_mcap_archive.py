"""The MCAP archive sink and its reader: exact round trip, a valid input, other tools, crashes."""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader

from rrtrack import config
from rrtrack.archive.codec import decode_array, encode_array, pack_array
from rrtrack.archive.format import FOREGROUND, FRAME_TOPIC, IN_ROI, LOG_TOPIC, ON_PERSON
from rrtrack.errors import CorruptInputError, InputWarning, TopicError
from rrtrack.io import open_source
from rrtrack.methods import make_method
from rrtrack.replay import is_archive, read_archive
from rrtrack.runner import run
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import write_recording
from rrtrack.sim.sensors import os1_32
from rrtrack.sinks.archive import McapArchiveSink
from rrtrack.types import Boxes, Frame, FrameResult, StageStats, SvmRecords, Tracks, VotingRecords

TOPIC = os1_32().topic
FRAMES = 40  # case4, 4 s at 10 Hz


def assert_same(a: object, b: object, path: str = "result") -> None:
    """Recursive equality: same types, arrays equal with the same dtype and shape, None where None."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray), path
        assert a.dtype == b.dtype, f"{path}: dtype {a.dtype} != {b.dtype}"
        assert a.shape == b.shape, f"{path}: shape {a.shape} != {b.shape}"
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), path
    elif dataclasses.is_dataclass(a):
        assert type(a) is type(b), f"{path}: {type(a).__name__} != {type(b).__name__}"
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), f"{path}: {a!r} != {b!r}"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    else:
        assert type(a) is type(b) and a == b, f"{path}: {a!r} != {b!r}"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("archive") / "case4.mcap"
    write_recording(build_case("case4", os1_32(), seed=2, duration_s=4.0), path)
    return path


@pytest.fixture(scope="module")
def live(recording: Path) -> list[FrameResult]:
    method = make_method("voting", config.load())
    return [method.process(f) for f in open_source(recording).frames()]


@pytest.fixture(scope="module")
def archive(recording: Path, live: list[FrameResult]) -> tuple[Path, McapArchiveSink]:
    path = recording.with_name("archive.mcap")
    with McapArchiveSink(path, input_topic=TOPIC) as sink:
        for result in live:
            sink.write(result)
    return path, sink


def test_replay_equals_live_field_by_field(archive: tuple[Path, McapArchiveSink], live: list[FrameResult]) -> None:
    """read_archive rebuilds every FrameResult of a 40-frame run exactly: values, dtypes, None where None."""
    back = list(read_archive(archive[0]))
    assert len(back) == len(live) == FRAMES
    for a, b in zip(live, back):
        assert_same(a, b, f"frame {a.frame.index}")
    # The run exercised what the archive must carry: learning scans, foreground, people, warnings.
    assert sum(r.voting.foreground is None for r in back) == 4 and sum(len(r.tracks) > 0 for r in back) >= 30
    assert [w for r in back for w in r.warnings] == ["background learned from 4 scans"]


def test_stage_bits_of_the_cloud(archive: tuple[Path, McapArchiveSink], live: list[FrameResult]) -> None:
    """The cloud's per-point stage bits and object ids are the pipeline's membership (frame 20)."""
    from mcap_ros2.decoder import DecoderFactory

    from rrtrack.io.pointcloud2 import cloud_from_ros, decode_cloud, structured_dtype

    r = live[20].voting
    with open(archive[0], "rb") as f:
        decoded = make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=[TOPIC])
        msg = [m.decoded_message for _, m in zip(range(21), decoded)][20]
    cloud = cloud_from_ros(msg, where="test")
    frame = decode_cloud(cloud, index=20, where="test")
    grid = np.frombuffer(cloud.data, np.uint8).view(structured_dtype(cloud.fields, cloud.point_step, bigendian=False, where="test"))
    pixel = frame.row.astype(np.int64) * cloud.width + frame.col
    stage, obj = grid["stage"][pixel], grid["object"][pixel]
    assert grid["stage"].dtype == np.uint8 and grid["object"].dtype == np.int16
    assert np.array_equal((stage & FOREGROUND) != 0, r.foreground)
    assert np.array_equal(np.flatnonzero(stage & IN_ROI), r.roi_index)
    po = r.objects.point_object
    assert np.array_equal(obj[r.roi_index], po) and int((obj >= 0).sum()) == int((po >= 0).sum())
    person_points = r.roi_index[(po >= 0) & r.association.person[np.maximum(po, 0)]]
    assert np.array_equal(np.flatnonzero(stage & ON_PERSON), np.sort(person_points)) and person_points.size > 50
    assert set(np.unique(stage).tolist()) <= {0, 1, 2, 3, 6, 7}


def test_archive_is_a_valid_rrtrack_input(archive: tuple[Path, McapArchiveSink], recording: Path, tmp_path: Path) -> None:
    """open_source(archive) yields the recording's frames exactly and `rrtrack run` gives the same tracks.csv."""
    src = open_source(archive[0])
    assert src.info().topic == TOPIC
    original = list(open_source(recording).frames())
    again = list(src.frames())
    assert len(again) == len(original) == FRAMES
    for a, b in zip(original, again):
        assert_same(a, b, f"frame {a.index}")
    s1 = run(str(recording), tmp_path / "orig", quiet=True, prefetch_depth=0)
    s2 = run(str(archive[0]), tmp_path / "arch", quiet=True, prefetch_depth=0)
    csv1, csv2 = (tmp_path / "orig" / "tracks.csv").read_text(), (tmp_path / "arch" / "tracks.csv").read_text()
    assert csv1 == csv2 and csv1.count("\n") > 60
    assert s1["frames"] == s2["frames"] == FRAMES and s1["tracks_total"] == s2["tracks_total"]


def test_mcap_library_validates_the_archive(archive: tuple[Path, McapArchiveSink]) -> None:
    """mcap's reader: CRCs valid, a summary with statistics, every channel has a schema, the well-known names."""
    with open(archive[0], "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert all(c.schema_id in summary.schemas for c in summary.channels.values())
        counts: dict[str, int] = {}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        assert sum(counts.values()) == summary.statistics.message_count
        assert len(summary.chunk_indexes) == FRAMES  # one chunk per frame: a crash loses at most one
    assert counts[TOPIC] == counts[FRAME_TOPIC] == counts["/rrtrack/scene/tracks"] == FRAMES and counts[LOG_TOPIC] == 1
    names = {(s.name, s.encoding) for s in summary.schemas.values()}
    assert {("sensor_msgs/msg/PointCloud2", "ros2msg"), ("foxglove.SceneUpdate", "protobuf"),
            ("foxglove.FrameTransform", "protobuf"), ("foxglove.Log", "protobuf"), ("rrtrack.Votes", "jsonschema")} <= names
    with open(archive[0], "rb") as f:  # the linear reader checks every chunk CRC too
        assert sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False)) == sum(counts.values())


def test_every_message_carries_its_frames_sensor_time(archive: tuple[Path, McapArchiveSink], live: list[FrameResult]) -> None:
    """log time = publish time = the frame's stamp, for every message of every frame."""
    stamps = {r.frame.stamp_ns for r in live}
    with open(archive[0], "rb") as f:
        times = [(m.log_time, m.publish_time) for _, _, m in make_reader(f).iter_messages()]
    assert len(times) > 10 * FRAMES and all(lt == pt and lt in stamps for lt, pt in times)


def test_foxglove_views_hold_the_boxes_and_the_transform(archive: tuple[Path, McapArchiveSink], live: list[FrameResult]) -> None:
    """SceneUpdates have one cube per ROI, object and track (ids as text); the FrameTransform is floor_from_sensor."""
    from mcap_protobuf.decoder import DecoderFactory

    from rrtrack.sinks.archive.scene import quaternion_xyzw

    topics = ["/rrtrack/scene/rois", "/rrtrack/scene/objects", "/rrtrack/scene/tracks", "/tf"]
    with open(archive[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = [(c.topic, d) for _, c, _, d in reader.iter_decoded_messages(topics=topics, log_time_order=False)]
    by_topic = {t: [d for tt, d in msgs if tt == t] for t in topics}
    assert all(len(v) == FRAMES for v in by_topic.values())
    for r, rois, objects, tracks, tf in zip(live, *by_topic.values()):
        motion, predicted = rois.entities
        assert (len(motion.cubes), len(predicted.cubes)) == (len(r.voting.rois.motion), len(r.voting.rois.predicted))
        assert motion.frame_id == "floor" and motion.timestamp.ToNanoseconds() == r.frame.stamp_ns
        assert len(objects.entities[0].cubes) == len(r.voting.objects)
        (ent,) = tracks.entities
        assert ent.frame_id == r.frame.frame_id and [t.text for t in ent.texts] == [f"id {i}" for i in r.tracks.ids]
        cubes = np.array([[c.pose.position.x, c.pose.position.y, c.pose.position.z] for c in ent.cubes]).reshape(-1, 3)
        np.testing.assert_allclose(cubes, r.tracks.centers, atol=1e-6)
        assert (tf.parent_frame_id, tf.child_frame_id) == ("floor", r.frame.frame_id)
        np.testing.assert_allclose([tf.translation.x, tf.translation.y, tf.translation.z], r.floor_from_sensor[:3, 3], atol=1e-12)
        q = np.array([tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w])
        np.testing.assert_allclose(q, quaternion_xyzw(r.floor_from_sensor[:3, :3]))
    # The quaternion is the matrix's: rebuild the rotation from it for random rotations.
    rng = np.random.default_rng(4)
    for _ in range(50):
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        rot *= np.sign(np.linalg.det(rot))
        x, y, z, w = quaternion_xyzw(rot)
        back = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(back, rot, atol=1e-12)


def _rerun() -> str:
    exe = Path(sys.executable).with_name("rerun")
    found = str(exe) if exe.exists() else shutil.which("rerun")
    if found is None:
        pytest.fail("rerun CLI not found beside the interpreter or on PATH; it ships with rerun-sdk, a core dependency")
    return found


def test_rerun_mcap_convert_shows_points_and_logs(
    archive: tuple[Path, McapArchiveSink], live: list[FrameResult], tmp_path: Path
) -> None:
    """`rerun mcap convert` exits 0; rerun's RrdReader finds 40 clouds of 32x1024 points, the log and the transforms."""
    rerun = _rerun()
    rrd = tmp_path / "archive.rrd"
    done = subprocess.run([rerun, "mcap", "convert", str(archive[0]), "-o", str(rrd)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    verify = subprocess.run([rerun, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=300)
    assert verify.returncode == 0, verify.stderr
    from rerun.chunk import RrdReader

    positions, texts, transforms = [], [], 0
    for chunk in RrdReader(rrd).stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.entity_path == TOPIC and "Points3D:positions" in batch.schema.names:
            positions += [len(p) for p in batch.column("Points3D:positions").to_pylist()]
        if chunk.entity_path == LOG_TOPIC and "TextLog:text" in batch.schema.names:
            texts += [t for row in batch.column("TextLog:text").to_pylist() for t in row]
        if chunk.entity_path == "/tf" and "Transform3D:translation" in batch.schema.names:
            transforms += chunk.num_rows
    assert positions == [32 * 1024] * FRAMES  # the organized grid, no-return pixels included
    assert texts == [w for r in live for w in r.warnings] == ["background learned from 4 scans"]
    assert transforms == FRAMES


def test_archive_size_and_bandwidth(archive: tuple[Path, McapArchiveSink], recording: Path) -> None:
    """The archive is <= 1.5x the recording; bytes_per_stage holds one entry per frame, 'input' the driver's own message size."""
    path, sink = archive
    ratio = path.stat().st_size / recording.stat().st_size
    assert ratio <= 1.5, ratio  # measured 1.08 (21.1 MB vs 19.5 MB incl. the recording's ground truth)
    with open(recording, "rb") as f:
        raw = [len(m.data) for _, _, m in make_reader(f).iter_messages(topics=[TOPIC])]
    assert sink.bytes_per_stage["input"] == raw  # the cloud as the driver published it, byte for byte
    assert all(3 * 32 * 1024 <= b <= 3 * 32 * 1024 + 64 for b in sink.bytes_per_stage["membership"])
    assert {"roi", "voxels", "segments", "classify", "tracker", "floor", "frame", "log"} <= set(sink.bytes_per_stage)
    assert all(len(v) == FRAMES for v in sink.bytes_per_stage.values()) and len(sink.write_ms) == FRAMES
    assert sum(sink.bytes_per_stage["log"]) > 0 and sink.bytes_per_stage["log"].count(0) == FRAMES - 1
    assert np.mean(sink.bytes_per_stage["tracker"]) < np.mean(sink.bytes_per_stage["voxels"]) < np.mean(raw) / 10


def test_is_archive_tells_archives_from_recordings(archive: tuple[Path, McapArchiveSink], recording: Path, tmp_path: Path) -> None:
    """is_archive: True for an archive (also cut short), False for a raw recording and for other files."""
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(archive[0].read_bytes()[: archive[0].stat().st_size // 3])
    other = tmp_path / "x.mcap"
    other.write_bytes(b"not an mcap at all")
    assert is_archive(archive[0]) and is_archive(cut)
    assert not is_archive(recording) and not is_archive(other) and not is_archive(tmp_path / "missing.mcap")
    with pytest.raises(CorruptInputError, match="not an rrtrack archive"):
        next(read_archive(recording))


def test_cut_archive_yields_every_complete_frame(
    archive: tuple[Path, McapArchiveSink], live: list[FrameResult], tmp_path: Path
) -> None:
    """An archive cut inside frame k's chunk gives frames 0..k-1 exactly, through both readers, with an InputWarning."""
    with open(archive[0], "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    data = archive[0].read_bytes()
    for k in (1, 17, 39):
        cut = tmp_path / f"cut{k}.mcap"
        cut.write_bytes(data[: chunks[k].chunk_start_offset + chunks[k].chunk_length // 2])
        with pytest.warns(InputWarning, match=f"recovered {k} frame"):
            back = list(read_archive(cut))
        assert len(back) == k
        for a, b in zip(live, back):
            assert_same(a, b)
        with pytest.warns(InputWarning, match=f"recovered {k} frame"):
            assert len(list(open_source(cut).frames())) == k


_CHILD = """
import sys, time
from rrtrack import config
from rrtrack.io import open_source
from rrtrack.methods import make_method
from rrtrack.sinks.archive import McapArchiveSink
method = make_method("voting", config.load())
with McapArchiveSink(sys.argv[2], input_topic=sys.argv[3]) as sink:
    for frame in open_source(sys.argv[1]).frames():
        sink.write(method.process(frame))
        print(frame.index + 1, flush=True)
        time.sleep(0.05)
"""


def test_sigkill_mid_run_leaves_every_written_frame(recording: Path, live: list[FrameResult], tmp_path: Path) -> None:
    """SIGKILL after 12 acknowledged frames: open_source, read_archive and mcap's reader get all of them (100 %)."""
    out = tmp_path / "killed.mcap"
    script = tmp_path / "child.py"
    script.write_text(_CHILD)
    proc = subprocess.Popen([sys.executable, str(script), str(recording), str(out), TOPIC], stdout=subprocess.PIPE, text=True)
    acknowledged = 0
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            acknowledged = int(line)
            if acknowledged >= 12:
                os.kill(proc.pid, signal.SIGKILL)
                break
    finally:
        proc.kill()
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL and acknowledged == 12
    with pytest.warns(InputWarning, match="recovered"):
        frames = list(open_source(out).frames())
    assert acknowledged <= len(frames) <= acknowledged + 2  # every acknowledged frame; at most the ones in flight
    for a, b in zip(live, frames):
        assert_same(a.frame, b)
    with pytest.warns(InputWarning, match="recovered"):
        back = list(read_archive(out))
    assert len(back) == len(frames)
    for a, b in zip(live, back):  # the same pipeline in the child: same records (stage times differ)
        assert_same(dataclasses.replace(a, stages=()), dataclasses.replace(b, stages=()))
    records = 0
    with open(out, "rb") as f:  # mcap's own linear reader, up to the damage
        try:
            for _, channel, _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                records += channel.topic == FRAME_TOPIC
        except Exception:  # noqa: BLE001 -- the truncated tail; everything before it was read
            pass
    assert records == len(frames)


def test_exception_in_the_with_block_finishes_the_file(live: list[FrameResult], tmp_path: Path) -> None:
    """Ctrl-C (KeyboardInterrupt) inside `with` still writes the summary: 3 frames, no damage warning."""
    out = tmp_path / "interrupted.mcap"
    with pytest.raises(KeyboardInterrupt):
        with McapArchiveSink(out, input_topic=TOPIC) as sink:
            for r in live[:3]:
                sink.write(r)
            raise KeyboardInterrupt
    with open(out, "rb") as f:
        assert make_reader(f).get_summary().statistics.channel_message_counts  # type: ignore[union-attr]
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        assert len(list(read_archive(out))) == 3


def _frame(n: int = 6, *, organized: bool = False) -> Frame:
    # Organized points in row-major pixel order, as every reader delivers them (the grid keeps no other order).
    rng = np.random.default_rng(3)
    xyz = rng.uniform(1, 5, (n, 3)).astype(np.float32)
    if organized:
        return Frame(5_000, "lidar", 7, xyz, intensity=rng.uniform(0, 9, n).astype(np.float32),
                     point_time_s=np.linspace(0, 0.1, n, dtype=np.float32),
                     shape=(2, 4), row=np.array([0, 0, 0, 1, 1, 1][:n], np.uint16), col=np.array([0, 1, 3, 0, 2, 3][:n], np.uint16))
    return Frame(5_000, "lidar", 7, xyz, ring=np.arange(n, dtype=np.uint16), point_time_s=np.linspace(0, 0.1, n, dtype=np.float32))


def test_sparse_and_unusual_results_round_trip(tmp_path: Path) -> None:
    """A frame without records (no floor yet), an unsorted roi_index and NaN numbers come back as they went in."""
    from rrtrack.stages.classify import Votes
    from rrtrack.stages.roi import Rois
    from rrtrack.stages.segments import Objects
    from rrtrack.stages.voxels import Voxels
    from rrtrack.tracking.tracker import Association

    light = FrameResult(frame=_frame(organized=True), method="voting", records=None, stages=(StageStats("floor", 0.25, 0),),
                        warnings=("a", "b"))
    f = np.float32
    votes = Votes(*(np.array(v, dt) for v, dt in [([1, 0], np.int8), ([1, 1], np.int8), ([-1, 0], np.int8), ([True, False], bool)]),
                  *(np.array([np.nan, 1.5], f) for _ in range(5)), np.array([False, True]), np.array([True, False]),
                  *(np.array([np.inf, -0.0], f) for _ in range(7)), reasons=("", "top 0.7 m below 1.20"))
    z3 = np.zeros((0, 3), f)
    voxels = Voxels(np.zeros((0, 3), np.int32), np.zeros(0, np.int32), z3, z3, z3, z3, np.zeros(0, bool), None, None,
                    np.full(3, -1, np.int32))
    objects = Objects(np.zeros(0, np.int32), np.array([1, -1, 0], np.int32), np.zeros((2, 3), f), np.ones((2, 3), f),
                      np.full((2, 3), 0.5, f), np.array([1, 1], np.int32), np.zeros(2, np.int32), np.ones(2, f), np.ones(2, f),
                      np.zeros(2, f), np.array([2.0, np.nan], f), np.zeros((2, 3, 3), f))
    odd = FrameResult(frame=_frame(), method="voting", records=VotingRecords(
        background_learning=False, foreground=np.array([1, 0, 1, 0, 0, 1], bool), roi_index=np.array([5, 0, 2], np.int32),
        rois=Rois(Boxes.empty(), Boxes(np.ones((1, 3), f), np.ones((1, 3), f)), np.zeros(0, np.int32)), voxels=voxels,
        objects=objects, votes=votes, association=Association(np.array([3, -1], np.int32), np.zeros(2, bool), np.array([True, False]))),
                      tracks=Tracks(np.array([9], np.int32), np.ones((1, 3), f), np.ones((1, 3), f), np.zeros((1, 2), f),
                                    np.zeros(1, np.int32), np.ones(1, f), (np.zeros((0, 3), f),)),
                      floor_from_sensor=np.eye(4))
    out = tmp_path / "odd.mcap"
    with McapArchiveSink(out, input_topic="/points") as sink:
        sink.write(light)
        sink.write(odd)
    back = list(read_archive(out))
    assert len(back) == 2
    assert_same(light, back[0])
    assert_same(odd, back[1])
    assert back[0].records is None and back[1].voting.roi_index.tolist() == [5, 0, 2]
    assert back[1].voting.objects.point_object.tolist() == [1, -1, 0]  # packed with the unsorted roi_index


def test_array_codec_is_exact_and_compact() -> None:
    """Both array forms restore dtype, shape and bits (NaN, -0.0, int64 extremes); packed ints are narrowed."""
    rng = np.random.default_rng(1)
    arrays = [rng.normal(size=(5, 3)).astype(np.float32), np.array([np.nan, -0.0, np.inf], np.float64),
              np.array([-1, 7, 300], np.int32), np.array([2**62, -(2**62)], np.int64), rng.random(37) > 0.5,
              np.zeros((0, 3), np.float32), rng.integers(0, 9, (4, 3, 3)).astype(np.uint16)]
    for a in arrays:
        for packed in (False, True):
            b = decode_array(encode_array(a, packed=packed))
            assert b.dtype == a.dtype and b.shape == a.shape and a.tobytes() == b.tobytes()
    assert pack_array(np.array([-1, 7, 300], np.int32))["stored"] == "<i2"
    assert pack_array(np.ones(800, bool))["base64"].__len__() == 136  # 100 bytes of bits


def test_organized_time_is_float32_seconds(archive: tuple[Path, McapArchiveSink], live: list[FrameResult]) -> None:
    """Organized clouds carry float32 `time`: Ouster's uint32 ns `t` would not decode back bit for bit."""
    seconds = live[0].frame.point_time_s
    ns = np.round(seconds.astype(np.float64) * 1e9).astype(np.uint32)
    assert (ns.astype(np.float32) * np.float32(1e-9) != seconds).mean() > 0.05  # why: measured 17 %
    with open(archive[0], "rb") as f:
        schema_msg = next(make_reader(f).iter_messages(topics=[TOPIC]))[2]
    assert b"time" in schema_msg.data[:400] and b"stage" in schema_msg.data[:400]


def test_without_input_cloud(archive: tuple[Path, McapArchiveSink], live: list[FrameResult], tmp_path: Path) -> None:
    """keep_input=False: no cloud channel, so `rrtrack run` finds no cloud topic and replay says why."""
    out = tmp_path / "slim.mcap"
    with McapArchiveSink(out, keep_input=False) as sink:
        for r in live[:10]:
            sink.write(r)
    assert "input" not in sink.bytes_per_stage and len(sink.bytes_per_stage["voxels"]) == 10
    assert sink.file_bytes[-1] < 0.3 * archive[1].file_bytes[9]  # measured 0.20: the 4 learning scans' voxels dominate
    with pytest.raises(TopicError, match="no point-cloud topic"):
        next(iter(open_source(out).frames()))
    with pytest.raises(CorruptInputError, match="keep_input=False"):
        next(read_archive(out))


def test_mcap_without_writer_flush_still_closes_every_frame(
    live: list[FrameResult], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With an mcap whose Writer has no flush() (< 1.6), every message is its own chunk: 3 frames round-trip, a cut keeps 2."""
    import rrtrack.sinks.archive.writer as archive_mod

    class OldWriter(archive_mod.Writer):  # type: ignore[misc, valid-type]
        flush = None

    monkeypatch.setattr(archive_mod, "Writer", OldWriter)
    out = tmp_path / "old.mcap"
    with McapArchiveSink(out, input_topic=TOPIC) as sink:
        for r in live[4:7]:
            sink.write(r)
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) == summary.statistics.message_count
    for a, b in zip(live[4:7], read_archive(out)):
        assert_same(a, b)
    starts = sorted(c.chunk_start_offset for c in summary.chunk_indexes)
    cut = tmp_path / "old_cut.mcap"
    cut.write_bytes(out.read_bytes()[: starts[-3]])  # inside frame 3: its last messages are gone
    with pytest.warns(InputWarning, match="recovered 2 frame"):
        assert len(list(read_archive(cut))) == 2


def _flipped(path: Path, at: int, out: Path, n: int = 64) -> Path:
    data = bytearray(path.read_bytes())
    data[at : at + n] = bytes(b ^ 0xFF for b in data[at : at + n])
    out.write_bytes(bytes(data))
    return out


def _caught(fn):  # type: ignore[no-untyped-def]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        value = fn()
    return value, [str(w.message) for w in caught if issubclass(w.category, InputWarning)]


def test_damaged_chunk_drops_its_frame_and_nothing_else(
    archive: tuple[Path, McapArchiveSink], live: list[FrameResult], tmp_path: Path
) -> None:
    """64 bytes flipped inside frame 17's chunk: both readers drop frame 17 with one warning naming the chunk; every other frame exact."""
    with open(archive[0], "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    hit = chunks[17]
    bad = _flipped(archive[0], hit.chunk_start_offset + hit.chunk_length // 2, tmp_path / "bad.mcap")
    back, said = _caught(lambda: list(read_archive(bad)))
    assert len(back) == FRAMES - 1
    for a, b in zip(live[:17] + live[18:], back, strict=True):
        assert_same(a, b)
    assert len(said) == 1
    assert said[0].startswith(f"{bad}: chunk 18 of {len(chunks)} (byte {hit.chunk_start_offset}) is damaged (")
    assert said[0].endswith(f"dropped 1 frame(s) after frame #16 (log time {live[17].frame.stamp_ns / 1e9:.3f} s)")
    frames, said = _caught(lambda: list(open_source(bad).frames()))
    assert [f.index for f in frames] == [i for i in range(FRAMES) if i != 17]  # the lost frame keeps its index
    for f in frames:
        assert_same(live[f.index].frame, f)
    assert len(said) == 1 and said[0].endswith(f"dropped 1 frame(s) on {TOPIC}: #17 ({live[17].frame.stamp_ns / 1e9:.3f} s)")


@pytest.mark.parametrize("message", ["first", "middle", "last"])
def test_damaged_message_chunk_of_a_chunk_per_message_archive(
    live: list[FrameResult], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, message: str
) -> None:
    """Every message its own chunk (mcap < 1.6): a damaged chunk in frame 1's messages drops frame 1 only, never a mix of two frames."""
    import rrtrack.sinks.archive.writer as archive_mod

    class OldWriter(archive_mod.Writer):  # type: ignore[misc, valid-type]
        flush = None

    monkeypatch.setattr(archive_mod, "Writer", OldWriter)
    out = tmp_path / "old.mcap"
    with McapArchiveSink(out, input_topic=TOPIC) as sink:
        for r in live[4:7]:
            sink.write(r)
    with open(out, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    per_frame = len(chunks) // 3
    hit = chunks[per_frame + {"first": 0, "middle": per_frame // 2, "last": per_frame - 1}[message]]
    bad = _flipped(out, hit.chunk_start_offset + hit.chunk_length // 2, tmp_path / "bad.mcap", n=8)
    back, said = _caught(lambda: list(read_archive(bad)))
    assert len(back) == 2
    for a, b in zip([live[4], live[6]], back, strict=True):
        assert_same(a, b)
    assert len(said) == 1 and f"{bad}: chunk " in said[0]
    assert said[0].endswith(f"dropped 1 frame(s) after frame #0 (log time {live[5].frame.stamp_ns / 1e9:.3f} s)")


def test_replayed_archive_gives_the_live_rrd(archive: tuple[Path, McapArchiveSink], live: list[FrameResult], tmp_path: Path) -> None:
    """The Rerun sink fed the replayed archive writes the live run's .rrd (`rerun rrd compare` 0); one changed frame is caught."""
    rerun = _rerun()
    from rrtrack.sinks.rerun import RerunSink

    def record(results: list[FrameResult], name: str) -> Path:
        path = tmp_path / name
        with RerunSink(path, recording_id="archive-round-trip") as sink:
            for r in results:
                sink.write(r)
        return path

    replayed = list(read_archive(archive[0]))
    live_rrd, replay_rrd = record(live, "live.rrd"), record(replayed, "replay.rrd")
    changed = list(replayed)
    changed[20] = dataclasses.replace(changed[20], tracks=Tracks.empty())
    changed_rrd = record(changed, "changed.rrd")

    def compare(a: Path, b: Path) -> int:
        return subprocess.run([rerun, "rrd", "compare", str(a), str(b)], capture_output=True, timeout=300).returncode

    assert compare(live_rrd, replay_rrd) == 0
    assert compare(live_rrd, changed_rrd) != 0  # the comparison does look at the data


# -- the online-SVM method ---------------------------------------------------------------------------

SVM_OVERRIDES = {"learning": {"round_positives": 2, "round_negatives": 2},
                 "experts": {"human_min_path_m": 1.0, "human_max_mean_speed_mps": 1.5}}


@pytest.fixture(scope="module")
def svm_live(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[FrameResult]]:
    path = tmp_path_factory.mktemp("svm_archive") / "case1.mcap"
    write_recording(build_case("case1", os1_32(), seed=1, duration_s=4.0), path)
    method = make_method("svm", config.load(overrides=SVM_OVERRIDES))
    return path, [method.process(f) for f in open_source(path).frames()]


@pytest.fixture(scope="module")
def svm_archive(svm_live: tuple[Path, list[FrameResult]]) -> tuple[Path, McapArchiveSink]:
    path = svm_live[0].with_name("svm_archive.mcap")
    with McapArchiveSink(path, input_topic=TOPIC) as sink:
        for result in svm_live[1]:
            sink.write(result)
    return path, sink


def test_svm_replay_equals_live_field_by_field(svm_archive: tuple[Path, McapArchiveSink],
                                               svm_live: tuple[Path, list[FrameResult]]) -> None:
    """Clusters, SvmDecisions (NaN P), ClusterAssociation and LearnerStep (nested decisions, a retraining) come back exactly."""
    from rrtrack.stages.clustering import Clusters
    from rrtrack.stages.svm import SvmDecisions
    from rrtrack.tracking.experts import LearnerStep, TrainingRound
    from rrtrack.tracking.ukf import ClusterAssociation

    live = svm_live[1]
    back = list(read_archive(svm_archive[0]))
    assert len(back) == len(live) == FRAMES
    for a, b in zip(live, back):
        assert_same(a, b, f"frame {a.frame.index}")
    r = back[20]
    assert r.method == "svm" and r.voting is None
    assert (type(r.svm.clusters), type(r.svm.decisions), type(r.svm.association), type(r.svm.learning)) == (
        Clusters, SvmDecisions, ClusterAssociation, LearnerStep)
    # The run exercised what the archive must carry: unclassified clusters, tracks, expert verdicts, a retraining.
    assert any(np.isnan(x.svm.decisions.probability).any() and np.isfinite(x.svm.decisions.probability).any() for x in back)
    assert any(len(x.svm.learning.decisions) for x in back) and sum(len(x.tracks) > 0 for x in back) > 20
    # the seed training on the first scan's record, then one retraining from the experts
    assert [type(x.svm.learning.training) for x in back if x.svm.learning.training is not None] == [TrainingRound] * 2
    assert back[0].svm.learning.training is not None and back[0].svm.learning.training.total_samples == 10


def test_svm_archive_channels_and_cloud_labels(svm_archive: tuple[Path, McapArchiveSink],
                                               svm_live: tuple[Path, list[FrameResult]]) -> None:
    """The svm records have their own channels (no ROI or voxel messages); cluster labels ride in the cloud's object field."""
    from rrtrack.archive.format import CLUSTERS_TOPIC, LEARNING_TOPIC, membership

    with open(svm_archive[0], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = summary.statistics.channel_message_counts
        topics = {c.id: c.topic for c in summary.channels.values()}
        by_topic = {topics[k]: v for k, v in counts.items()}
        clusters_msg = next(m for _, c, m in reader.iter_messages(topics=[CLUSTERS_TOPIC]))
    names = {s.name for s in summary.schemas.values()}
    assert {"rrtrack.Clusters", "rrtrack.SvmDecisions", "rrtrack.ClusterAssociation", "rrtrack.LearnerStep"} <= names
    assert by_topic[CLUSTERS_TOPIC] == by_topic[LEARNING_TOPIC] == by_topic[TOPIC] == FRAMES
    assert by_topic.get("/rrtrack/rois", 0) == by_topic.get("/rrtrack/voxels", 0) == 0
    assert "/rrtrack/scene/rois" not in by_topic
    assert b'"labels"' not in clusters_msg.data and b'"point_index"' not in clusters_msg.data  # rebuilt, not stored
    r = svm_live[1][20]
    stage, obj, how = membership(r)
    assert how == {"foreground": None, "roi_index": "cloud", "labels": "cloud", "point_index": "labels"}
    s = r.svm
    assert np.array_equal(obj[s.kept], s.clusters.labels) and np.array_equal(np.flatnonzero(stage & IN_ROI), s.kept)
    on = s.clusters.labels >= 0
    assert np.array_equal(np.flatnonzero(stage & ON_PERSON), np.sort(s.kept[on][s.association.person[s.clusters.labels[on]]]))


def test_svm_bandwidth_per_stage(svm_archive: tuple[Path, McapArchiveSink]) -> None:
    """bytes_per_stage names the svm stages (clusters, classify, tracker, learning), one entry per frame, no voting stages."""
    sink = svm_archive[1]
    assert {"input", "membership", "clusters", "classify", "tracker", "learning", "floor", "frame"} <= set(sink.bytes_per_stage)
    assert not {"roi", "voxels", "segments"} & set(sink.bytes_per_stage)
    assert all(len(v) == FRAMES for v in sink.bytes_per_stage.values())
    assert 0 < np.mean(sink.bytes_per_stage["learning"]) < np.mean(sink.bytes_per_stage["clusters"])
    assert np.mean(sink.bytes_per_stage["clusters"]) < np.mean(sink.bytes_per_stage["input"]) / 20


def test_voting_archive_has_no_svm_channels(archive: tuple[Path, McapArchiveSink]) -> None:
    """A voting run's archive registers none of the svm channels (they come with the first svm frame)."""
    with open(archive[0], "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert not topics & {"/rrtrack/clusters", "/rrtrack/svm_decisions", "/rrtrack/cluster_association", "/rrtrack/learning"}


def test_svm_unusual_clusters_round_trip(tmp_path: Path) -> None:
    """A point_index that does not follow from the labels is stored packed; no clusters and an untrained step come back too."""
    from rrtrack.stages.clustering import Clusters
    from rrtrack.stages.svm import SvmDecisions
    from rrtrack.tracking.experts import ExpertDecision, LearnerStep, TrainingRound
    from rrtrack.tracking.ukf import ClusterAssociation

    f = np.float32
    frame = _frame()
    edges, tol = np.array([5.0, 40.0]), np.array([0.1, 0.2])
    # Cluster 0 holds points 2 and 0 in that (descending) order: not the order `cluster()` gives.
    clusters = Clusters(np.array([0, 1, 0, -1], np.int32), np.array([2, 0, 1], np.int32), np.array([0, 2, 3], np.int64),
                        np.ones((2, 3), f), np.zeros((2, 3), f), np.ones((2, 3), f), np.array([0, 1], np.int16),
                        np.array([True, False]), edges, tol)
    step = LearnerStep(5_000, (ExpertDecision(5_000, 4, "n_expert", 0, 3, 1),),
                       TrainingRound(2, 5_000, 0, 1, 0, 1, 0, 7, 8, 15), dropped=2, expired=1)
    odd = FrameResult(frame=frame, method="svm", records=SvmRecords(
        kept=np.array([0, 2, 3, 5], np.int32), clusters=clusters,
        decisions=SvmDecisions(np.array([0.75, np.nan], f), np.array([True, False]), 0.5, True),
        association=ClusterAssociation(np.array([4, -1], np.int32), np.array([True, False]), np.array([0.5, np.nan], f)),
        learning=step), floor_from_sensor=np.eye(4))
    empty = FrameResult(frame=dataclasses.replace(frame, index=8, stamp_ns=6_000), method="svm", records=SvmRecords(
        kept=np.zeros(0, np.int32), clusters=Clusters.empty(0, edges, tol),
        decisions=SvmDecisions(np.zeros(0, f), np.zeros(0, bool), 0.5, False),
        association=ClusterAssociation(np.zeros(0, np.int32), np.zeros(0, bool), np.zeros(0, f)),
        learning=LearnerStep(6_000, (), None, 0, 0)), floor_from_sensor=np.eye(4))
    out = tmp_path / "svm_odd.mcap"
    for keep_input in (True, False):
        with McapArchiveSink(out, input_topic="/points", keep_input=keep_input) as sink:
            sink.write(odd)
            sink.write(empty)
        if keep_input:
            back = list(read_archive(out))
            assert len(back) == 2
            assert_same(odd, back[0])
            assert_same(empty, back[1])
            assert back[0].svm.clusters.point_index.tolist() == [2, 0, 1]
        else:  # no cloud: the labels and the odd point_index go packed into the frame record
            import json

            with open(out, "rb") as fh:
                record = json.loads(next(make_reader(fh).iter_messages(topics=[FRAME_TOPIC]))[2].data)
            how = record["membership"]
            assert decode_array(how["labels"]).tolist() == [0, 1, 0, -1]
            assert decode_array(how["point_index"]).tolist() == [2, 0, 1]
