"""RosbagReader and the bag writers: round trips, topic choice, packet topics, damaged bags."""

from __future__ import annotations

import shutil
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import get_types_from_msg

from rrtrack.errors import ConfigError, CorruptInputError, EmptyInputError, InputWarning, TopicError
from rrtrack.io import open_source
from rrtrack.io.rosbag import RosbagReader, RosbagWriter, topic_note, write_rosbag1, write_rosbag2
from rrtrack.types import Frame

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "nebula-velodyne-packet-bags"
T0_NS = 1_700_000_000_123_456_789
PERIOD_NS = 100_000_000
BAG_KINDS = ("ros1", "sqlite3", "mcap")


def organized_frames(seed: int, n: int = 3, shape: tuple[int, int] = (4, 16)) -> list[Frame]:
    """Organized frames on a `shape` grid with about a quarter of the pixels missing (no return)."""
    rng = np.random.default_rng(seed)
    rows, cols = shape
    out = []
    for i in range(n):
        keep = np.flatnonzero(rng.random(rows * cols) > 0.25)  # row-major order, as decoded
        row, col = (keep // cols).astype(np.uint16), (keep % cols).astype(np.uint16)
        m = keep.size
        out.append(
            Frame(
                stamp_ns=T0_NS + i * PERIOD_NS,
                frame_id="os_sensor",
                index=i,
                points_xyz=rng.uniform(0.5, 20.0, (m, 3)).astype(np.float32) * rng.choice([-1, 1], (m, 3)).astype(np.float32),
                intensity=rng.uniform(0, 1000, m).astype(np.float32),
                ring=row.copy(),
                point_time_s=(col.astype(np.float32) * np.float32(0.1 / cols)).astype(np.float32),
                shape=shape,
                row=row,
                col=col,
            )
        )
    return out


def unorganized_frames(seed: int, n: int = 3, points: int = 500) -> list[Frame]:
    """Unorganized frames with intensity, ring and per-point time (Velodyne-style layout)."""
    rng = np.random.default_rng(seed)
    return [
        Frame(
            stamp_ns=T0_NS + i * PERIOD_NS,
            frame_id="velodyne",
            index=i,
            points_xyz=rng.uniform(0.5, 30.0, (points, 3)).astype(np.float32),
            intensity=rng.uniform(0, 255, points).astype(np.float32),
            ring=rng.integers(0, 16, points).astype(np.uint16),
            point_time_s=np.sort(rng.uniform(0, 0.1, points)).astype(np.float32),
        )
        for i in range(n)
    ]


def write(kind: str, base: Path, frames: object, *, name: str = "rec") -> Path:
    """Write `frames` (list or topic mapping) as a bag of `kind`; the path to open."""
    if kind == "ros1":
        path = base / f"{name}.bag"
        write_rosbag1(path, frames)
    else:
        path = base / name
        write_rosbag2(path, frames, storage=kind)
    return path


def assert_same(got: list[Frame], want: list[Frame]) -> None:
    assert len(got) == len(want)
    for k, (g, w) in enumerate(zip(got, want)):
        assert g.index == k
        assert g.stamp_ns == w.stamp_ns
        assert g.frame_id == w.frame_id
        assert len(g) == len(w)
        np.testing.assert_array_equal(g.points_xyz, w.points_xyz)
        np.testing.assert_array_equal(g.intensity, w.intensity)
        np.testing.assert_array_equal(g.ring, w.ring)
        # Organized clouds carry time as uint32 ns (Ouster layout): exact to float32 + 1 ns.
        np.testing.assert_allclose(g.point_time_s, w.point_time_s, rtol=0, atol=2e-8)
        assert g.shape == w.shape
        if w.is_organized:
            np.testing.assert_array_equal(g.row, w.row)
            np.testing.assert_array_equal(g.col, w.col)
        else:
            assert g.row is None and g.col is None


@pytest.mark.parametrize("kind", BAG_KINDS)
@pytest.mark.parametrize("make", [organized_frames, unorganized_frames], ids=["organized", "unorganized"])
def test_round_trip(tmp_path: Path, kind: str, make: Callable[..., list[Frame]]) -> None:
    """Frames written to a bag come back with equal points, attributes, stamps and pixels."""
    frames = make(seed=7)
    path = write(kind, tmp_path, frames)
    reader = open_source(path)
    assert isinstance(reader, RosbagReader)
    info = reader.info()
    assert info.format == "rosbag"
    assert info.topic == "/points"
    assert [(t.name, t.msgtype, t.count, t.is_cloud) for t in info.topics] == [
        ("/points", "sensor_msgs/msg/PointCloud2", 3, True)
    ]
    assert info.notes == []
    assert_same(list(reader.frames()), frames)


@pytest.mark.parametrize("kind", ["sqlite3", "mcap"])
def test_ros2_storage_file_or_metadata_opens_its_folder(tmp_path: Path, kind: str) -> None:
    """A ROS 2 bag named by its .db3 file or metadata.yaml is read through its folder."""
    frames = unorganized_frames(seed=3, n=2)
    folder = write(kind, tmp_path, frames)
    targets = [folder / "metadata.yaml"] + ([folder / "rec.db3"] if kind == "sqlite3" else [])
    for target in targets:
        assert target.is_file()
        reader = open_source(target)
        assert isinstance(reader, RosbagReader)
        assert reader.bag_path == folder
        assert_same(list(reader.frames()), frames)


def test_sniff(tmp_path: Path) -> None:
    """sniff claims .bag, .db3, metadata.yaml and bag folders, but not a bare .mcap or a plain folder."""
    folder = write("mcap", tmp_path, unorganized_frames(seed=1, n=1))
    (tmp_path / "x.bag").write_bytes(b"#ROSBAG V2.0\n")
    (tmp_path / "y.db3").write_bytes(b"SQLite format 3\x00")
    bare = tmp_path / "bare.mcap"
    shutil.copy(folder / "rec.mcap", bare)
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "a.txt").write_text("x")
    claimed = {p.name: RosbagReader.sniff(p) for p in [folder, folder / "metadata.yaml", tmp_path / "x.bag", tmp_path / "y.db3", bare, tmp_path / "plain"]}
    assert claimed == {"rec": True, "metadata.yaml": True, "x.bag": True, "y.db3": True, "bare.mcap": False, "plain": False}


@pytest.mark.parametrize("kind", BAG_KINDS)
def test_two_cloud_topics_need_a_topic(tmp_path: Path, kind: str) -> None:
    """Two PointCloud2 topics: frames() refuses and names both, topic= picks one."""
    front, rear = unorganized_frames(seed=11, n=3), organized_frames(seed=12, n=2)
    path = write(kind, tmp_path, {"/front": front, "/rear": rear})
    info = RosbagReader(path).info()
    assert [(t.name, t.count, t.is_cloud) for t in info.topics] == [("/front", 3, True), ("/rear", 2, True)]
    assert info.topic is None
    assert len(info.notes) == 1 and "/front" in info.notes[0] and "/rear" in info.notes[0]
    with pytest.raises(TopicError, match=r"2 point-cloud topics: /front \(3 msgs\), /rear \(2 msgs\)"):
        RosbagReader(path).frames()
    assert_same(list(RosbagReader(path, topic="/rear").frames()), rear)
    assert_same(list(open_source(path, topic="/front").frames()), front)


@pytest.mark.parametrize("kind", BAG_KINDS)
def test_non_cloud_topic_requested(tmp_path: Path, kind: str) -> None:
    """topic= naming a non-cloud topic raises TopicError; without it the only cloud topic is read."""
    path = tmp_path / ("rec.bag" if kind == "ros1" else "rec")
    frames = unorganized_frames(seed=5, n=2)
    with RosbagWriter(path, ros_version=1 if kind == "ros1" else 2, storage="mcap" if kind == "mcap" else "sqlite3") as writer:
        writer.add_topic("/chatter", "std_msgs/msg/String")
        string = writer.typestore.types["std_msgs/msg/String"]
        for k, frame in enumerate(frames):
            writer.write("/chatter", string(data=f"hello {k}"), log_time_ns=frame.stamp_ns - 1)
            writer.write_frame("/points", frame)
    info = RosbagReader(path).info()
    assert [(t.name, t.msgtype, t.count, t.is_cloud) for t in info.topics] == [
        ("/chatter", "std_msgs/msg/String", 2, False),
        ("/points", "sensor_msgs/msg/PointCloud2", 2, True),
    ]
    assert info.topic == "/points"
    with pytest.raises(TopicError, match=r"'/chatter' is a std_msgs/msg/String, not a point cloud"):
        RosbagReader(path, topic="/chatter").frames()
    with pytest.raises(TopicError, match=r"'/nope' is not in the recording"):
        RosbagReader(path, topic="/nope").frames()
    assert_same(list(RosbagReader(path).frames()), frames)


def _write_packet_bag(path: Path, *, data: np.ndarray, with_cloud: bool = False) -> None:
    """A ROS 2 bag of three VelodyneScan messages of two packets each (and a PointCloud2 topic)."""
    with RosbagWriter(path, ros_version=2) as writer:
        ts = writer.typestore
        ts.register(get_types_from_msg("builtin_interfaces/Time stamp\nuint8[1206] data", "velodyne_msgs/msg/VelodynePacket"))
        ts.register(get_types_from_msg("std_msgs/Header header\nvelodyne_msgs/VelodynePacket[] packets", "velodyne_msgs/msg/VelodyneScan"))
        writer.add_topic("/velodyne_packets", "velodyne_msgs/msg/VelodyneScan")
        time, header = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
        packet, scan = ts.types["velodyne_msgs/msg/VelodynePacket"], ts.types["velodyne_msgs/msg/VelodyneScan"]
        for k in range(3):
            stamp = time(sec=1_700_000_000 + k, nanosec=0)
            message = scan(header=header(stamp=stamp, frame_id="velodyne"), packets=[packet(stamp=stamp, data=data)] * 2)
            writer.write("/velodyne_packets", message, log_time_ns=(1_700_000_000 + k) * 1_000_000_000)
        if with_cloud:
            for frame in unorganized_frames(seed=5, n=2, points=50):
                writer.write_frame("/velodyne_points", frame)


def test_packet_topic_that_is_not_velodyne_data(tmp_path: Path) -> None:
    """VelodyneScan topics are read as packets; packets that are not Velodyne data are refused in one line."""
    path = tmp_path / "packets"
    _write_packet_bag(path, data=np.zeros(1206, np.uint8))
    info = RosbagReader(path).info()
    assert [(t.name, t.count, t.is_cloud) for t in info.topics] == [("/velodyne_packets", 3, True)]
    assert info.topics[0].note == "raw Velodyne packets, decoded by velodyne-decoder"
    assert info.topic == "/velodyne_packets" and info.notes == []
    with pytest.raises(CorruptInputError, match=r"packets:/velodyne_packets#0: packet 0 of the VelodyneScan is not a "
                                                r"Velodyne data packet \(1206 bytes, first bytes 00000000\)$"):
        list(RosbagReader(path).frames())


def test_clouds_win_over_the_packets_they_came_from(tmp_path: Path) -> None:
    """A bag with PointCloud2 and VelodyneScan topics reads the clouds; --topic picks the packets; --sensor needs them."""
    path = tmp_path / "both"
    _write_packet_bag(path, data=np.zeros(1206, np.uint8), with_cloud=True)
    assert RosbagReader(path).info().topic == "/velodyne_points"
    assert len(list(RosbagReader(path).frames())) == 2
    assert RosbagReader(path, topic="/velodyne_packets").info().topic == "/velodyne_packets"
    with pytest.raises(ConfigError, match=r"--sensor: applies to raw sensor packets; topic '/velodyne_points'"):
        RosbagReader(path, sensor="vlp-16").frames()


@pytest.mark.parametrize(
    ("msgtype", "expected"),
    [
        ("velodyne_msgs/msg/VelodynePacket", "raw Velodyne packets, not points, and not the velodyne_msgs/VelodyneScan"),
        ("ouster_sensor_msgs/msg/PacketMsg", "raw Ouster packets, not points"),
        ("ouster_ros/msg/PacketMsg", "raw Ouster packets, not points"),
        ("pandar_msgs/msg/PandarScan", "raw Hesai/Pandar packets, not points"),
        ("hesai_ros_driver/msg/UdpFrame", "raw Hesai/Pandar packets, not points"),
        ("livox_ros_driver2/msg/CustomMsg", "Livox driver packets (CustomMsg), not sensor_msgs/PointCloud2"),
        ("nebula_msgs/msg/NebulaPackets", "raw lidar packets (nebula_msgs), not points"),
        ("acme_msgs/msg/LidarPacket", "raw sensor packets, not points"),
        ("sensor_msgs/msg/PointCloud", "old sensor_msgs/PointCloud"),
        ("std_msgs/msg/String", ""),
    ],
)
def test_topic_note(msgtype: str, expected: str) -> None:
    """Packet and other non-cloud message types get a note saying what to convert them with."""
    note = topic_note(msgtype)
    assert (expected in note) if expected else note == ""


def test_header_stamp_zero_falls_back_to_log_time(tmp_path: Path) -> None:
    """A cloud whose header stamp is 0 gets its log time; frames come in log-time order."""
    path = tmp_path / "rec.bag"
    base = unorganized_frames(seed=9, n=1, points=20)[0]
    log_times_ns = [30, 10, 20]
    with RosbagWriter(path, ros_version=1) as writer:
        for k, t in enumerate(log_times_ns):
            frame = Frame(stamp_ns=0, frame_id="f", index=k, points_xyz=base.points_xyz + np.float32(k))
            writer.write_frame("/points", frame, log_time_ns=t)
    got = list(RosbagReader(path).frames())
    assert [f.stamp_ns for f in got] == [10, 20, 30]
    assert [f.index for f in got] == [0, 1, 2]
    np.testing.assert_array_equal(got[0].points_xyz, base.points_xyz + np.float32(1))


def test_empty_cloud_topic(tmp_path: Path) -> None:
    """A PointCloud2 topic with no messages: info() reports count 0, frames() raises EmptyInputError."""
    path = tmp_path / "empty"
    with RosbagWriter(path, ros_version=2) as writer:
        writer.add_topic("/points")
    info = RosbagReader(path).info()
    assert [(t.name, t.count) for t in info.topics] == [("/points", 0)]
    with pytest.raises(EmptyInputError, match="'/points' has no messages"):
        RosbagReader(path).frames()


def test_writer_refuses_existing_path(tmp_path: Path) -> None:
    """The writers never overwrite: an existing path raises FileExistsError."""
    path = tmp_path / "rec.bag"
    path.write_bytes(b"keep me")
    with pytest.raises(FileExistsError, match="exists already"):
        write_rosbag1(path, unorganized_frames(seed=1, n=1))
    assert path.read_bytes() == b"keep me"


@pytest.mark.parametrize("kind", BAG_KINDS)
def test_truncated_bag_is_corrupt(tmp_path: Path, kind: str) -> None:
    """A bag cut in half (ROS 1 file, .db3 or .mcap storage) raises CorruptInputError naming it."""
    original = write(kind, tmp_path, unorganized_frames(seed=2, n=10, points=2000))
    if kind == "ros1":
        cut = tmp_path / "half.bag"
        storage = original
    else:
        cut = tmp_path / "half"
        cut.mkdir()
        shutil.copy(original / "metadata.yaml", cut)
        storage = next(p for p in original.iterdir() if p.name != "metadata.yaml")
    data = storage.read_bytes()
    (cut / storage.name if kind != "ros1" else cut).write_bytes(data[: len(data) // 2])
    for call in (lambda r: r.info(), lambda r: r.frames()):
        with pytest.raises(CorruptInputError, match=rf"^{cut}: rosbags cannot open this bag \(\w+: .+\)$"):
            call(open_source(cut))


def test_damaged_middle_of_bag_warns_and_keeps_first_frames(tmp_path: Path) -> None:
    """Bytes overwritten mid-file: frames before the damage are yielded intact, then an InputWarning."""
    frames = unorganized_frames(seed=4, n=10, points=2000)
    path = write("ros1", tmp_path, frames)
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 5000] = b"\xff" * 5000
    path.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = list(RosbagReader(path).frames())
    # ROS 1 bags carry no checksums: the frame whose bytes were hit decodes with the 0xff
    # floats as NaN (dropped as no-return); the next record header is what rosbags trips on.
    assert 2 <= len(got) < len(frames)
    assert_same(got[:-1], frames[: len(got) - 1])
    assert len(got[-1]) < len(frames[len(got) - 1])
    messages = [str(w.message) for w in caught if issubclass(w.category, InputWarning)]
    assert len(messages) == 1
    assert f"{path}:/points#{len(got)}: stopped after {len(got)} frames" in messages[0]


def test_bad_metadata_yaml_is_corrupt(tmp_path: Path) -> None:
    """A ROS 2 folder whose metadata.yaml does not parse raises CorruptInputError."""
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    with pytest.raises(CorruptInputError, match="rosbags cannot open this bag.*YAML"):
        open_source(folder).info()


NEBULA = [
    ("vlp16/1673400471837873222", "/velodyne_packets", 4),
    ("vlp32/1713492677464078412", "/sensing/lidar/front/velodyne_packets", 5),
]


@pytest.mark.real_data
@pytest.mark.parametrize(("folder", "topic", "count"), NEBULA, ids=["vlp16", "vlp32"])
def test_nebula_velodyne_packet_bags(folder: str, topic: str, count: int) -> None:
    """Real nebula .db3 bags of VelodyneScan (no embedded definitions) are listed as packets and decoded."""
    bag = DATA / folder
    if not bag.is_dir():
        pytest.skip(f"real data not present: {bag}")
    db3 = next(bag.glob("*.db3"))
    for path in (bag, db3):
        reader = open_source(path)
        assert isinstance(reader, RosbagReader)
        info = reader.info()
        assert [(t.name, t.msgtype, t.count, t.is_cloud) for t in info.topics] == [
            (topic, "velodyne_msgs/msg/VelodyneScan", count, True)
        ]
        assert "decoded by velodyne-decoder" in info.topics[0].note
        assert info.topic == topic and info.notes == []
        frames = list(open_source(path, topic=topic).frames())
        assert len(frames) == count and all(len(f) > 10_000 for f in frames)
