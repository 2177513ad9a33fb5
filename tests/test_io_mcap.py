"""MCAP reading: ROS 2 PointCloud2, foxglove.PointCloud, topic choice and damaged files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from rrtrack.errors import CorruptInputError, EmptyInputError, InputWarning, MalformedCloudError, TopicError, UnknownFormatError
from rrtrack.io import open_source
from rrtrack.io.write import POINTCLOUD2_MSGDEF, CloudMcapWriter, pointcloud2_cdr, write_foxglove_mcap, write_mcap

from conftest import assert_same_frame, organized_frame, unorganized_frame


def test_ros2_pointcloud2_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    """Organized and unorganized frames written as PointCloud2 come back identical, in order."""
    frames = [organized_frame(rng, index=i) for i in range(5)]
    write_mcap(tmp_path / "o.mcap", frames, topic="/ouster/points")
    back = list(open_source(tmp_path / "o.mcap").frames())
    assert [f.index for f in back] == list(range(5))
    for a, b in zip(frames, back):
        assert_same_frame(a, b)
    vframes = [unorganized_frame(rng, index=i) for i in range(3)]
    write_mcap(tmp_path / "v.mcap", vframes, topic="/velodyne_points")
    for a, b in zip(vframes, open_source(tmp_path / "v.mcap").frames()):
        assert_same_frame(a, b)


@pytest.mark.parametrize("encoding", ["protobuf", "json"])
def test_foxglove_pointcloud_round_trip(tmp_path: Path, rng: np.random.Generator, encoding: str) -> None:
    """foxglove.PointCloud in protobuf and JSON encodings decodes to the written points."""
    frames = [unorganized_frame(rng, index=i, n=300) for i in range(3)]
    write_foxglove_mcap(tmp_path / "f.mcap", frames, encoding=encoding)  # type: ignore[arg-type]
    reader = open_source(tmp_path / "f.mcap")
    assert reader.info().topics[0].msgtype == "foxglove.PointCloud"
    for a, b in zip(frames, reader.frames(), strict=True):
        assert_same_frame(a, b)


def test_foxglove_pose_is_applied(tmp_path: Path, rng: np.random.Generator) -> None:
    """A foxglove.PointCloud pose (translation + yaw) moves the decoded points."""
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from mcap_protobuf.writer import Writer as ProtoWriter

    msg = PointCloud(frame_id="lidar", point_stride=12, data=np.array([[1.0, 0.0, 0.0]], np.float32).tobytes())
    for name, off in (("x", 0), ("y", 4), ("z", 8)):
        msg.fields.add(name=name, offset=off, type=7)
    msg.pose.position.x, msg.pose.position.z = 10.0, 1.0
    msg.pose.orientation.z, msg.pose.orientation.w = np.sin(np.pi / 4), np.cos(np.pi / 4)  # 90 deg yaw
    with (tmp_path / "p.mcap").open("wb") as f:
        w = ProtoWriter(f)
        w.write_message("/cloud", msg, log_time=5, publish_time=5)
        w.finish()
    frame = next(open_source(tmp_path / "p.mcap").frames())
    np.testing.assert_allclose(frame.points_xyz, [[10.0, 1.0, 1.0]], atol=1e-5)
    assert frame.stamp_ns == 5  # no header stamp: log time is used


def test_ros1_pointcloud2_inside_mcap(tmp_path: Path, rng: np.random.Generator) -> None:
    """ROS 1 serialised PointCloud2 inside an MCAP is decoded too."""
    from rosbags.typesys import Stores, get_typestore

    frame = unorganized_frame(rng, n=50)
    store2, store1 = get_typestore(Stores.ROS2_HUMBLE), get_typestore(Stores.ROS1_NOETIC)
    msg = store2.deserialize_cdr(pointcloud2_cdr(frame, store2), "sensor_msgs/msg/PointCloud2")
    raw = bytes(store1.serialize_ros1(store1.types["sensor_msgs/msg/PointCloud2"](
        header=store1.types["std_msgs/msg/Header"](seq=0, stamp=store1.types["builtin_interfaces/msg/Time"](sec=msg.header.stamp.sec, nanosec=msg.header.stamp.nanosec), frame_id=msg.header.frame_id),
        height=msg.height, width=msg.width, fields=[store1.types["sensor_msgs/msg/PointField"](name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in msg.fields],
        is_bigendian=False, point_step=msg.point_step, row_step=msg.row_step, data=msg.data, is_dense=False), "sensor_msgs/msg/PointCloud2"))
    with (tmp_path / "r1.mcap").open("wb") as f:
        w = Writer(f)
        w.start("ros1", "test")
        sid = w.register_schema("sensor_msgs/PointCloud2", "ros1msg", b"")
        cid = w.register_channel("/velodyne_points", "ros1", sid)
        w.add_message(cid, frame.stamp_ns, raw, frame.stamp_ns)
        w.finish()
    assert_same_frame(frame, next(open_source(tmp_path / "r1.mcap").frames()))


def _two_topics(path: Path, rng: np.random.Generator) -> None:
    with CloudMcapWriter(path, topic="/front/points") as w:
        for i in range(3):
            w.write(unorganized_frame(rng, index=i, n=20))
            w.write_json("/status", {"i": i}, log_time_ns=i)
    # a second cloud topic, appended through a second file is not possible; write both in one
    frames = [unorganized_frame(rng, index=i, n=20) for i in range(3)]
    with path.open("wb") as f:
        w2 = Writer(f)
        w2.start("ros2", "test")
        sid = w2.register_schema("sensor_msgs/msg/PointCloud2", "ros2msg", POINTCLOUD2_MSGDEF.encode())
        js = w2.register_schema("status", "jsonschema", b"{}")
        c1, c2 = w2.register_channel("/front/points", "cdr", sid), w2.register_channel("/rear/points", "cdr", sid)
        c3 = w2.register_channel("/status", "json", js)
        for fr in frames:
            w2.add_message(c1, fr.stamp_ns, pointcloud2_cdr(fr), fr.stamp_ns)
            w2.add_message(c2, fr.stamp_ns, pointcloud2_cdr(fr), fr.stamp_ns)
            w2.add_message(c3, fr.stamp_ns, json.dumps({"ok": True}).encode(), fr.stamp_ns)
        w2.finish()


def test_several_cloud_topics_need_topic_choice(tmp_path: Path, rng: np.random.Generator) -> None:
    """Two cloud topics: an error lists both; topic= picks one; a JSON topic is refused."""
    path = tmp_path / "two.mcap"
    _two_topics(path, rng)
    with pytest.raises(TopicError, match=r"2 point-cloud topics: /front/points \(3 msgs\), /rear/points \(3 msgs\).*--topic"):
        list(open_source(path).frames())
    assert len(list(open_source(path, topic="/rear/points").frames())) == 3
    with pytest.raises(TopicError, match=r"topic '/status' is a status, not a point cloud"):
        list(open_source(path, topic="/status").frames())
    with pytest.raises(TopicError, match=r"topic '/nope' is not in the recording.*/front/points"):
        list(open_source(path, topic="/nope").frames())
    info = open_source(path).info()
    assert {t.name: t.count for t in info.topics} == {"/front/points": 3, "/rear/points": 3, "/status": 3}


def test_truncated_mcap_delivers_frames_before_the_damage(tmp_path: Path, rng: np.random.Generator) -> None:
    """A file cut mid-way yields the frames of its intact chunks and warns how many."""
    path = tmp_path / "full.mcap"
    frames = [organized_frame(rng, index=i, rows=16, cols=128, drop=0.0) for i in range(20)]
    with CloudMcapWriter(path, chunk_size=30_000, compression="none") as w:  # about one frame per chunk
        for fr in frames:
            w.write(fr)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.55)])
    with pytest.warns(InputWarning, match=r"cut\.mcap: file is damaged .*recovered (\d+) frame\(s\) on /points before the damage") as rec:
        back = list(open_source(cut).frames())
    assert 8 <= len(back) <= 11, len(back)
    assert f"recovered {len(back)} frame" in str(rec[0].message)
    for a, b in zip(frames, back):
        assert_same_frame(a, b)


def test_mcap_without_summary_streams_all_frames(tmp_path: Path, rng: np.random.Generator) -> None:
    """A recorder killed before writing the summary still gives every complete frame."""
    path = tmp_path / "nosummary.mcap"
    f = path.open("wb")
    w = Writer(f, chunk_size=100)  # every message closes its chunk, as a recorder's flush would
    w.start("ros2", "test")
    sid = w.register_schema("sensor_msgs/msg/PointCloud2", "ros2msg", POINTCLOUD2_MSGDEF.encode())
    cid = w.register_channel("/points", "cdr", sid)
    frames = [unorganized_frame(rng, index=i, n=30) for i in range(4)]
    for fr in frames:
        w.add_message(cid, fr.stamp_ns, pointcloud2_cdr(fr), fr.stamp_ns)
    f.close()  # never finish(): no summary section, no footer
    with pytest.warns(InputWarning, match=r"recovered 4 frame"):
        back = list(open_source(path).frames())
    assert len(back) == 4


def test_bad_message_size_names_topic_and_message(tmp_path: Path, rng: np.random.Generator) -> None:
    """A PointCloud2 whose data disagrees with width x height x point_step raises with its place."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    good = [unorganized_frame(rng, index=i, n=10) for i in range(2)]
    msg = store.deserialize_cdr(pointcloud2_cdr(good[1], store), "sensor_msgs/msg/PointCloud2")
    msg.width = 11  # header says 11 points, data holds 10
    msg.row_step = 11 * msg.point_step
    bad = bytes(store.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))
    with (tmp_path / "bad.mcap").open("wb") as f:
        w = Writer(f)
        w.start("ros2", "t")
        sid = w.register_schema("sensor_msgs/msg/PointCloud2", "ros2msg", POINTCLOUD2_MSGDEF.encode())
        cid = w.register_channel("/points", "cdr", sid)
        w.add_message(cid, 1, pointcloud2_cdr(good[0], store), 1)
        w.add_message(cid, 2, bad, 2)
        w.finish()
    frames = open_source(tmp_path / "bad.mcap").frames()
    assert len(next(frames)) == 10
    with pytest.raises(MalformedCloudError, match=r"bad\.mcap:/points#1: data holds 220 bytes but height 1 x row_step 242"):
        next(frames)


def test_mcap_with_no_cloud_topic_is_a_clear_error(tmp_path: Path) -> None:
    """An MCAP holding only a JSON topic: frames() says there is no point-cloud topic."""
    with CloudMcapWriter(tmp_path / "j.mcap") as w:
        w.write_json("/other", {"a": 1}, log_time_ns=1)
    # the cloud channel exists but has no messages; a file with just JSON:
    with (tmp_path / "only.mcap").open("wb") as f:
        w2 = Writer(f)
        w2.start("", "t")
        cid = w2.register_channel("/other", "json", w2.register_schema("other", "jsonschema", b"{}"))
        w2.add_message(cid, 1, b"{}", 1)
        w2.finish()
    with pytest.raises(TopicError, match=r"no point-cloud topic in the recording.*/other"):
        list(open_source(tmp_path / "only.mcap").frames())
    with pytest.raises(EmptyInputError, match="topic '/points' has no messages"):
        list(open_source(tmp_path / "j.mcap").frames())


def test_not_an_mcap_file(tmp_path: Path) -> None:
    """A .mcap file with the wrong magic bytes is refused as corrupt."""
    (tmp_path / "x.mcap").write_bytes(b"hello world, not an mcap")
    with pytest.raises(CorruptInputError, match=r"x\.mcap: not an MCAP file \(bad magic bytes\)"):
        list(open_source(tmp_path / "x.mcap").frames())


def test_missing_empty_and_unknown_inputs(tmp_path: Path) -> None:
    """Missing path, empty file and an unknown suffix each raise their own error."""
    from rrtrack.errors import InputNotFoundError

    with pytest.raises(InputNotFoundError, match=r"nope\.mcap: no such file or folder"):
        open_source(tmp_path / "nope.mcap")
    (tmp_path / "e.mcap").write_bytes(b"")
    with pytest.raises(EmptyInputError, match=r"e\.mcap: file is empty"):
        open_source(tmp_path / "e.mcap")
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(UnknownFormatError, match=r"x\.txt: no reader recognises this file.*--format"):
        open_source(tmp_path / "x.txt")
    with pytest.raises(UnknownFormatError, match=r"unknown --format 'foo'"):
        open_source(tmp_path / "x.txt", format="foo")
