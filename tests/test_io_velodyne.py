"""Raw Velodyne packets (pcap, ROS 1 / ROS 2 bags, MCAP) decoded by velodyne-decoder into Frames."""

from __future__ import annotations

import json
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader as Bag2Reader
from rosbags.typesys import Stores, get_typestore
from scipy.spatial import cKDTree

from rrtrack.cli.main import main
from rrtrack.errors import ConfigError, CorruptInputError, InputWarning, TopicError, UnknownFormatError
from rrtrack.io import open_source
from rrtrack.io.pcap import LINKTYPE_ETHERNET, MAGIC_NS, udp_frame, write_pcap
from rrtrack.io.rosbag import RosbagReader, RosbagWriter
from rrtrack.io.velodyne import (
    VELODYNE_SCAN,
    ScanBatcher,
    ScanDecoder,
    VelodyneMcapReader,
    VelodynePcapReader,
    azimuths,
    frame_from_scan,
    register_velodyne_types,
)
from rrtrack.types import Frame

from conftest import assert_same_frame, shared_data

NEBULA = "nebula-velodyne-packet-bags"
VLP16_BAG = (NEBULA, "vlp16", "1673400471837873222")
VLP16_PCD = (NEBULA, "vlp16", "1673400472138016708.pcd")
VLP32_BAG = (NEBULA, "vlp32", "1713492677464078412")
VLP32_PCD = (NEBULA, "vlp32", "1713492677464078412.pcd")


def _bag_scans(parts: tuple[str, ...]) -> list[tuple[str, list[tuple[int, bytes]]]]:
    """(frame_id, [(stamp_ns, payload)]) of every VelodyneScan message of a nebula bag, read apart from rrtrack."""
    store = register_velodyne_types(get_typestore(Stores.ROS2_HUMBLE))
    out = []
    with Bag2Reader(shared_data(*parts)) as bag:
        for connection, _, raw in bag.messages():
            scan = store.deserialize_cdr(raw, connection.msgtype)
            packets = [(p.stamp.sec * 1_000_000_000 + p.stamp.nanosec, p.data.tobytes()) for p in scan.packets]
            out.append((scan.header.frame_id, packets))
    return out


def _packets(parts: tuple[str, ...]) -> list[tuple[int, bytes]]:
    return [p for _, packets in _bag_scans(parts) for p in packets]


def _reference_xyz(parts: tuple[str, ...]) -> np.ndarray:
    return next(open_source(shared_data(*parts)).frames()).points_xyz


def _nebula_firing_positions(
    reference: np.ndarray, pcd: tuple[str, ...], scans: list[tuple[str, list[tuple[int, bytes]]]], tree: cKDTree,
) -> np.ndarray:
    """Distance to our points of each reference point moved from nebula's block azimuth to its firing's.

    A reference point at a dual-return packet's raw pair azimuth A may be (a) block 10/11 at A, fired
    (seq x 55.296 + order x 2.304) us after the pair's start, or (b) the second block of the previous
    pair, fired that long after the previous pair's azimuth; its ring gives the firing order (VLP-16
    fires rings 0, 2, .., 14, 1, 3, .., 15). inf where neither applies.
    """
    raw = open(shared_data(*pcd), "rb").read()
    ring = np.frombuffer(raw[raw.index(b"DATA binary\n") + 12:], np.dtype([("pad", "V14"), ("channel", "<u2"), ("rest", "V16")]))["channel"]
    order = np.where(ring % 2 == 0, ring // 2, ring // 2 + 8).astype(float)
    pairs: dict[int, tuple[int, float, int | None]] = {}  # raw azimuth -> (pair, step per pair, previous pair's azimuth)
    for _, packets in scans:
        for _, payload in packets:
            rotation = [struct.unpack_from("<H", payload, 100 * b + 2)[0] for b in range(0, 12, 2)]
            step = ((rotation[-1] - rotation[0]) % 36000) / 5
            for k, a in enumerate(rotation):
                pairs[a] = (k, step, rotation[k - 1] if k else None)
    ref_az = np.round(np.degrees(np.arctan2(-reference[:, 1], reference[:, 0])) % 360 * 100).astype(int) % 36000
    xy = np.hypot(reference[:, 0], reference[:, 1])
    best = np.full(len(reference), np.inf)
    for seq in (0, 1):
        fraction = (seq * 55.296 + order * 2.304) / 110.592
        for case in ("last pair", "second block"):
            azimuth = np.full(len(reference), np.nan)
            for i, a in enumerate(ref_az):
                k, step, previous = pairs.get(int(a), (-1, 0.0, None))
                start = a if case == "last pair" and k == 5 else previous if case == "second block" else None
                if start is not None:
                    azimuth[i] = np.radians((start + step * fraction[i]) / 100)
            moved = np.stack([xy * np.cos(azimuth), -xy * np.sin(azimuth), reference[:, 2]], axis=1)
            valid = ~np.isnan(azimuth)
            best[valid] = np.minimum(best[valid], tree.query(moved[valid])[0])
    return best


def _pcap_records(path: Path, records: list[tuple[int, bytes]]) -> None:
    """A nanosecond pcap of raw Ethernet frames (for traffic write_pcap does not make)."""
    with open(path, "wb") as f:
        f.write(struct.pack("<IHHiIII", MAGIC_NS, 2, 4, 0, 0, 65535, LINKTYPE_ETHERNET))
        for stamp_ns, frame in records:
            f.write(struct.pack("<IIII", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000, len(frame), len(frame)))
            f.write(frame)


def _udp(payload: bytes, port: int) -> bytes:
    return udp_frame(payload, src="192.168.1.201", dst="255.255.255.255", src_port=port, dst_port=port)


# ----------------------------------------------------------------------------- the pieces


def test_frame_from_scan_fields_and_dtypes() -> None:
    """velodyne-decoder's (N, 8) array becomes a Frame: float32 xyz / intensity / time, uint16 ring; returns filter."""
    points = np.array([[1, 2, 3, 10, -0.05, 0, 4, 1], [4, 5, 6, 20, -0.01, 1, 15, 2], [7, 8, 9, 30, 0.0, 2, 0, 3]], np.float32)
    frame = frame_from_scan(1_700_000_000_123_456_789, points, 7, frame_id="lidar")
    assert (frame.stamp_ns, frame.frame_id, frame.index, len(frame)) == (1_700_000_000_123_456_789, "lidar", 7, 3)
    assert frame.points_xyz.dtype == np.float32 and frame.intensity.dtype == np.float32
    assert frame.ring.dtype == np.uint16 and frame.point_time_s.dtype == np.float32
    assert frame.shape is None and frame.fields == ("x", "y", "z", "intensity", "ring", "point_time_s")
    np.testing.assert_array_equal(frame.ring, [4, 15, 0])
    np.testing.assert_array_equal(frame.point_time_s, np.float32([-0.05, -0.01, 0.0]))
    # return_type flags: 1 strongest, 2 last, 3 both (velodyne_decoder.ReturnMode)
    assert len(frame_from_scan(0, points, 0, returns="strongest")) == 2
    np.testing.assert_array_equal(frame_from_scan(0, points, 0, returns="last").intensity, [20, 30])


def test_batcher_cuts_at_zero_and_counts_lost_packets() -> None:
    """Synthetic packets 2.4 deg apart: turns end on the packet crossing 0 deg; a 3-packet hole counts 3 lost."""
    def packet(first_az: int) -> bytes:
        data = bytearray(1206)
        for b in range(12):
            struct.pack_into("<HH", data, 100 * b, 0xEEFF, (first_az + 20 * b) % 36000)
        data[1204], data[1205] = 0x37, 0x22
        return bytes(data)

    batcher = ScanBatcher()
    turns = []
    stamps = iter(range(0, 10**10, 1_327_000))
    for k in range(400):
        if 160 <= k < 163:
            next(stamps)
            continue  # lost packets
        scan = batcher.push(next(stamps), packet(100 + 240 * k))
        if scan is not None:
            turns.append(scan)
    assert [len(t.packets) for t in turns] == [150, 147]
    assert [t.complete for t in turns] == [True, True]
    assert [t.packets_lost for t in turns] == [0, 3] and batcher.packets_lost == 3
    for t in turns:
        assert azimuths(t.packets[-1][1])[1] < azimuths(t.packets[-1][1])[0]  # the last packet straddles 0 deg


# ------------------------------------------------------------------------- the nebula bags


@pytest.mark.real_data
def test_vlp16_bag_matches_nebula_reference() -> None:
    """The VLP-16 bag's last scan against nebula's decode: every point within 2 cm, bar nebula's un-interpolated azimuths."""
    bag = shared_data(*VLP16_BAG)
    reader = open_source(bag)
    assert isinstance(reader, RosbagReader)
    frames = list(reader.frames())
    assert len(frames) == 4
    assert reader.packet_stats is not None
    assert (reader.packet_stats.model, reader.packet_stats.return_mode, reader.packet_stats.packets) == ("vlp-16", "dual", 603)
    assert reader.packet_stats.packets_lost == 0
    reference = _reference_xyz(VLP16_PCD)
    assert len(reference) == 14831
    distance, _ = cKDTree(frames[3].points_xyz).query(reference)
    assert np.mean(distance <= 0.02) > 0.985 and np.median(distance) < 0.006
    # nebula cuts its turn at 0 deg point by point, our turns end with the packet that straddles 0
    # deg: the reference's first degrees are in our previous turn.
    tree = cKDTree(np.concatenate([frames[2].points_xyz, frames[3].points_xyz]))
    distance, _ = tree.query(reference)
    assert distance.max() < 0.05
    # The rest is nebula's azimuths in dual-return packets, not its points: its decoder carries
    # `azimuth = azimuth_next` from block to block, so (a) the second block of a pair (the distinct
    # strongest return) sits at the next pair's raw azimuth, and (b) the last pair (blocks 10, 11)
    # gets an azimuth step of 0, its raw azimuth with no firing-time interpolation. Put those points
    # where their firing puts them (range, ring and height are nebula's own) and every reference
    # point has a decoded point within 2 cm.
    unexplained = distance > 0.02
    distance = np.minimum(distance, _nebula_firing_positions(reference, VLP16_PCD, _bag_scans(VLP16_BAG)[2:], tree))
    assert unexplained.sum() == 137 and distance.max() <= 0.02 and np.median(distance) < 0.006


@pytest.mark.real_data
def test_vlp16_frames_fields_and_stamps() -> None:
    """Frames carry ring, intensity and point time; stamped with the last packet; times end at that stamp."""
    scans = _bag_scans(VLP16_BAG)
    frames = list(open_source(shared_data(*VLP16_BAG)).frames())
    for k, (frame, (frame_id, packets)) in enumerate(zip(frames, scans, strict=True)):
        assert frame.index == k and frame.frame_id == frame_id == "velodyne"
        assert frame.stamp_ns == packets[-1][0]  # the ROS driver's stamp: the scan's last packet
        assert frame.shape is None and frame.fields == ("x", "y", "z", "intensity", "ring", "point_time_s")
        assert 14_000 < len(frame) < 15_000
        assert frame.ring.dtype == np.uint16 and set(np.unique(frame.ring)) <= set(range(16))
        assert frame.intensity.dtype == np.float32 and 0 <= frame.intensity.min() and frame.intensity.max() <= 255
        span_s = (packets[-1][0] - packets[0][0]) * 1e-9
        assert frame.point_time_s.min() == pytest.approx(-span_s, abs=2e-3)
        assert -1e-3 < frame.point_time_s.max() < 1e-3
        ranges = np.linalg.norm(frame.points_xyz, axis=1)
        assert ranges.min() >= 0.1  # no-returns (range 0) dropped
    assert np.diff([f.stamp_ns for f in frames]).mean() == pytest.approx(1e8, rel=0.01)


@pytest.mark.real_data
def test_vlp32c_bag_decodes() -> None:
    """The VLP-32C bag (restricted field of view, half a turn per message) decodes; nebula's reference matched."""
    reader = open_source(shared_data(*VLP32_BAG))
    frames = list(reader.frames())
    assert len(frames) == 5 and all(25_000 < len(f) < 27_000 for f in frames)
    assert all(f.frame_id == "velodyne_front" for f in frames)
    assert len(np.unique(frames[0].ring)) == 32
    stats = reader.packet_stats
    assert (stats.model, stats.return_mode, stats.packets, stats.packets_lost) == ("vlp-32c", "strongest", 379, 0)
    reference = _reference_xyz(VLP32_PCD)
    distance, _ = cKDTree(frames[0].points_xyz).query(reference)
    assert np.mean(distance <= 0.02) > 0.97 and np.median(distance) < 0.01
    assert distance.max() < 0.15


# ------------------------------------------------------------------------------------ pcap


@pytest.mark.real_data
@pytest.mark.parametrize("nanosecond", [True, False], ids=["ns", "us"])
def test_pcap_of_bag_packets_gives_the_bag_frames(tmp_path: Path, nanosecond: bool) -> None:
    """A pcap written from the bag's packets (write_pcap) gives the bag's frames: points, times, stamps."""
    bag_frames = list(open_source(shared_data(*VLP16_BAG)).frames())
    path = tmp_path / "vlp16.pcap"
    write_pcap(path, _packets(VLP16_BAG), nanosecond=nanosecond)
    reader = open_source(path)
    assert isinstance(reader, VelodynePcapReader)
    info = reader.info()
    assert info.topic == "udp:2368" and [(t.name, t.count, t.is_cloud) for t in info.topics] == [("udp:2368", 4, True)]
    frames = list(reader.frames())
    assert len(frames) == 4
    for got, want in zip(frames, bag_frames, strict=True):
        if nanosecond:
            assert_same_frame(got, want)
        else:  # microsecond records: stamps truncated to the microsecond, points identical
            assert abs(got.stamp_ns - want.stamp_ns) < 1000
            np.testing.assert_array_equal(got.points_xyz, want.points_xyz)
            np.testing.assert_allclose(got.point_time_s, want.point_time_s, atol=1e-6)
    assert reader.packet_stats.port == 2368 and reader.packet_stats.partial_turns == 0


@pytest.mark.real_data
def test_pcap_with_other_traffic_and_position_packets(tmp_path: Path) -> None:
    """Position packets (8308), other UDP, a junk 1206-byte datagram and ARP are skipped; frames unchanged."""
    packets = _packets(VLP16_BAG)
    records = []
    for k, (stamp, payload) in enumerate(packets):
        records.append((stamp, _udp(payload, 2368)))
        if k % 20 == 0:
            records.append((stamp + 1, _udp(bytes(512), 8308)))
        if k % 50 == 0:
            records.append((stamp + 2, _udp(b"\x01" * 1206, 9999)))
            records.append((stamp + 3, _udp(b"hello", 5353)))
            records.append((stamp + 4, b"\xff" * 6 + b"\x02" * 6 + b"\x08\x06" + bytes(28)))  # ARP
    path = tmp_path / "mixed.pcap"
    _pcap_records(path, records)
    reader = open_source(path)
    info = reader.info()
    assert info.topic == "udp:2368"
    assert {t.name: t.is_cloud for t in info.topics} == {"udp:2368": True, "udp:5353": False, "udp:8308": False, "udp:9999": False}
    assert "position" in next(t.msgtype for t in info.topics if t.name == "udp:8308")
    clean = tmp_path / "clean.pcap"
    write_pcap(clean, packets, nanosecond=True)
    for got, want in zip(reader.frames(), open_source(clean).frames(), strict=True):
        assert_same_frame(got, want)


@pytest.mark.real_data
def test_pcap_data_port_choice(tmp_path: Path) -> None:
    """Two data ports: 2368 is read; --topic udp:2369 picks the other; without 2368 a choice is asked for."""
    packets = _packets(VLP16_BAG)[:200]
    shifted = [(s, p) for s, p in packets[100:]]
    records = sorted([(s, _udp(p, 2368)) for s, p in packets] + [(s + 5, _udp(p, 2369)) for s, p in shifted])
    path = tmp_path / "two.pcap"
    _pcap_records(path, records)
    assert open_source(path).info().topic == "udp:2368"
    assert open_source(path, topic="udp:2369").info().topic == "udp:2369"
    assert open_source(path, topic="2369").info().topic == "udp:2369"
    other = tmp_path / "other.pcap"
    _pcap_records(other, sorted([(s, _udp(p, 2370)) for s, p in packets] + [(s + 5, _udp(p, 2369)) for s, p in shifted]))
    with pytest.raises(TopicError, match="2 point-cloud topics.*--topic"):
        open_source(other).frames()


@pytest.mark.real_data
def test_pcap_truncated_gives_frames_before_damage_and_warns(tmp_path: Path) -> None:
    """A capture cut mid-record: the full turns before the cut, then one InputWarning."""
    packets = _packets(VLP16_BAG)
    path = tmp_path / "cut.pcap"
    write_pcap(path, packets, nanosecond=True)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.6)])  # inside the third turn
    bag_frames = list(open_source(shared_data(*VLP16_BAG)).frames())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames = list(open_source(path).frames())
    assert len(frames) == 2
    for got, want in zip(frames, bag_frames[:2]):
        assert_same_frame(got, want)
    messages = [str(w.message) for w in caught if issubclass(w.category, InputWarning)]
    assert len(messages) == 1 and "truncated" in messages[0] and "2 full turn(s) decoded before the damage" in messages[0]


@pytest.mark.real_data
def test_pcap_partial_first_turn_and_lost_packets(tmp_path: Path) -> None:
    """A capture starting mid-turn drops that partial turn; packets missing inside a turn are counted."""
    packets = _packets(VLP16_BAG)
    kept = packets[60:200] + packets[205:]  # starts 60 packets into the first turn; 5 lost in the second
    path = tmp_path / "late.pcap"
    write_pcap(path, kept, nanosecond=True)
    reader = open_source(path)
    frames = list(reader.frames())
    bag_frames = list(open_source(shared_data(*VLP16_BAG)).frames())
    assert len(frames) == 3
    assert reader.packet_stats.partial_turns == 1 and reader.packet_stats.packets_lost == 5
    assert frames[0].stamp_ns == bag_frames[1].stamp_ns and len(frames[0]) < len(bag_frames[1])
    for got, want in zip(frames[1:], bag_frames[2:]):
        assert_same_frame(got, want)


@pytest.mark.real_data
def test_pcap_of_ouster_packets_is_refused_in_one_line() -> None:
    """An Ouster pcap read as Velodyne: one line saying no Velodyne data packets, where, and what was found."""
    path = shared_data("ouster-sdk-test-captures", "OS-1-32-G_v2.1.1_1024x10.pcap")
    assert not VelodynePcapReader.sniff(path)  # goes to the Ouster reader by itself (its json is beside it)
    with pytest.raises(UnknownFormatError, match=r"^.*OS-1-32-G_v2\.1\.1_1024x10\.pcap: no Velodyne data packets in this capture "
                                                 r"\(found port 7502: UDP \(\d+ B") as caught:
        open_source(path, format="velodyne-pcap").frames()
    assert "\n" not in str(caught.value)


def test_pcap_of_junk_udp_is_refused_in_one_line(tmp_path: Path) -> None:
    """Junk UDP payloads (no Ouster json beside): the Velodyne reader takes it and refuses it in one line."""
    rng = np.random.default_rng(3)
    path = tmp_path / "junk.pcap"
    write_pcap(path, [(k * 1_000_000, rng.bytes(1206 if k % 2 else 700)) for k in range(50)], port=2368)
    reader = open_source(path)
    assert isinstance(reader, VelodynePcapReader)
    with pytest.raises(UnknownFormatError, match=r"junk\.pcap: no Velodyne data packets in this capture \(found port 2368: "
                                                 r"UDP \(.*1206-byte UDP payloads .*Ouster") as caught:
        reader.frames()
    assert "\n" not in str(caught.value)


# ------------------------------------------------------------------------------------- --sensor


@pytest.mark.real_data
def test_sensor_override(tmp_path: Path) -> None:
    """--sensor names the model: packets without a known product id decode with it; it beats the factory bytes."""
    packets = _packets(VLP16_BAG)
    anonymous = [(s, p[:1205] + b"\x00") for s, p in packets]  # product id wiped (as old firmware leaves it)
    path = tmp_path / "anon.pcap"
    write_pcap(path, anonymous, nanosecond=True)
    with pytest.raises(CorruptInputError, match=r"anon\.pcap:udp:2368: the packets' factory bytes name no model .*--sensor"):
        list(open_source(path).frames())
    reader = open_source(path, sensor="vlp-16")
    frames = list(reader.frames())
    want = list(open_source(shared_data(*VLP16_BAG)).frames())
    for got, ref in zip(frames, want, strict=True):
        assert_same_frame(got, ref)
    assert reader.packet_stats.as_dict()["packets_say"] == "product id 0x00"
    # Against the packets' own VLP-16: as a Puck Hi-Res (beams +-10 deg, not +-15 deg).
    hires = open_source(shared_data(*VLP16_BAG), sensor="puck-hi-res")
    frame = next(hires.frames())
    elevation = np.degrees(np.arcsin(frame.points_xyz[:, 2] / np.linalg.norm(frame.points_xyz, axis=1)))
    assert np.abs(elevation).max() < 10.5 and hires.packet_stats.model == "puck-hi-res"
    assert hires.packet_stats.overridden and hires.packet_stats.packet_model == "vlp-16"
    with pytest.raises(ConfigError, match="--sensor: unknown Velodyne model 'vlp-99'"):
        open_source(path, sensor="vlp-99")
    pcd = shared_data(*VLP16_PCD)
    with pytest.raises(ConfigError, match="--sensor: applies to raw sensor packets"):
        open_source(pcd, sensor="vlp-16")


# --------------------------------------------------------------------------- bags and MCAP


def _scan_message(store: object, frame_id: str, packets: list[tuple[int, bytes]]) -> object:
    types = store.types  # type: ignore[attr-defined]
    time, header = types["builtin_interfaces/msg/Time"], types["std_msgs/msg/Header"]
    packet, scan = types["velodyne_msgs/msg/VelodynePacket"], types[VELODYNE_SCAN]
    head = {"stamp": time(sec=packets[0][0] // 10**9, nanosec=packets[0][0] % 10**9), "frame_id": frame_id}
    if "seq" in header.__dataclass_fields__:
        head["seq"] = 0
    return scan(header=header(**head), packets=[packet(stamp=time(sec=s // 10**9, nanosec=s % 10**9),
                                                        data=np.frombuffer(p, np.uint8)) for s, p in packets])


@pytest.mark.real_data
@pytest.mark.parametrize(("ros_version", "storage"), [(1, "sqlite3"), (2, "sqlite3"), (2, "mcap")], ids=["ros1", "db3", "mcap-storage"])
def test_ros_bags_of_velodyne_scans(tmp_path: Path, ros_version: int, storage: str) -> None:
    """ROS 1 bags and ROS 2 bags (.db3, .mcap storage) of VelodyneScan written here give the nebula bag's frames."""
    scans = _bag_scans(VLP16_BAG)
    path = tmp_path / ("v.bag" if ros_version == 1 else "v")
    with RosbagWriter(path, ros_version=ros_version, storage=storage) as writer:  # type: ignore[arg-type]
        register_velodyne_types(writer.typestore)
        writer.add_topic("/velodyne_packets", VELODYNE_SCAN)
        for frame_id, packets in scans:
            writer.write("/velodyne_packets", _scan_message(writer.typestore, frame_id, packets), log_time_ns=packets[-1][0])
    reader = open_source(path)
    assert isinstance(reader, RosbagReader) and reader.info().topic == "/velodyne_packets"
    for got, want in zip(reader.frames(), open_source(shared_data(*VLP16_BAG)).frames(), strict=True):
        assert_same_frame(got, want)


def _write_scan_mcap(path: Path, scans: list[tuple[str, list[tuple[int, bytes]]]], *, extra_topic: bool = False) -> None:
    from mcap.writer import Writer

    store = register_velodyne_types(get_typestore(Stores.ROS2_HUMBLE))
    msgdef, _ = store.generate_msgdef(VELODYNE_SCAN, ros_version=2)
    with path.open("wb") as f:
        writer = Writer(f, chunk_size=100_000)  # about one scan per chunk: a cut file keeps whole chunks
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema(name=VELODYNE_SCAN, encoding="ros2msg", data=msgdef.encode())
        channel = writer.register_channel(topic="/velodyne_packets", message_encoding="cdr", schema_id=schema)
        if extra_topic:
            text = writer.register_schema(name="std_msgs/msg/String", encoding="ros2msg", data=b"string data")
            other = writer.register_channel(topic="/chatter", message_encoding="cdr", schema_id=text)
            writer.add_message(other, log_time=scans[0][1][0][0], data=bytes(store.serialize_cdr(
                store.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String")), publish_time=0)
        for k, (frame_id, packets) in enumerate(scans):
            data = bytes(store.serialize_cdr(_scan_message(store, frame_id, packets), VELODYNE_SCAN))
            writer.add_message(channel, log_time=packets[-1][0], data=data, publish_time=packets[-1][0], sequence=k)
        writer.finish()


@pytest.mark.real_data
def test_mcap_of_velodyne_scans(tmp_path: Path) -> None:
    """A plain MCAP of VelodyneScan (CDR) goes to the packet reader and gives the bag's frames; a cut one warns."""
    scans = _bag_scans(VLP16_BAG)
    path = tmp_path / "v.mcap"
    _write_scan_mcap(path, scans, extra_topic=True)
    reader = open_source(path)
    assert isinstance(reader, VelodyneMcapReader)
    info = reader.info()
    assert info.topic == "/velodyne_packets"
    assert [(t.name, t.count, t.is_cloud) for t in info.topics] == [("/chatter", 1, False), ("/velodyne_packets", 4, True)]
    want = list(open_source(shared_data(*VLP16_BAG)).frames())
    for got, ref in zip(reader.frames(), want, strict=True):
        assert_same_frame(got, ref)
    assert reader.packet_stats.model == "vlp-16"
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.7)])
    assert isinstance(open_source(cut), VelodyneMcapReader)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames = list(open_source(cut).frames())
    assert 1 <= len(frames) < 4
    for got, ref in zip(frames, want):
        assert_same_frame(got, ref)
    assert sum(issubclass(w.category, InputWarning) and "recovered" in str(w.message) for w in caught) == 1


def test_decoder_refuses_packets_without_model() -> None:
    """Packets whose factory bytes name no model: one CorruptInputError naming where and asking for --sensor."""
    data = bytearray(1206)
    for b in range(12):
        struct.pack_into("<HH", data, 100 * b, 0xEEFF, 20 * b)
    with pytest.raises(CorruptInputError, match=r"^here: the packets' factory bytes name no model \(product id 0x00.*--sensor"):
        ScanDecoder(where="here").decode([(0, bytes(data))], index=0)
    frame = ScanDecoder("vlp-16", where="here").decode([(0, bytes(data))], index=0)
    assert isinstance(frame, Frame) and len(frame) == 0  # all ranges 0: no returns


# ------------------------------------------------------------------------------------- CLI


@pytest.mark.real_data
def test_cli_info_and_run_on_the_vlp16_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """rrtrack info lists frames, points, model, return mode, packets lost; rrtrack run tracks the 4 scans."""
    bag = str(shared_data(*VLP16_BAG))
    assert main(["info", bag]) == 0
    text = capsys.readouterr().out
    assert "frames    4" in text and "model     Velodyne VLP-16   returns dual" in text
    assert "packets   603 decoded, 0 lost (azimuth gaps)" in text
    assert main(["info", bag, "--json", "--sensor", "vlp-16"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["frames"] == 4 and d["points_per_frame"]["min"] > 14_000
    assert d["packets"] == {"model": "vlp-16", "return_mode": "dual", "packets": 603, "packets_lost": 0,
                            "partial_turns_dropped": 0, "packets_say": "vlp-16"}
    out = tmp_path / "out"
    assert main(["run", bag, "-o", str(out), "--quiet", "--no-rrd", "--no-archive"]) == 0
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 4
    assert (out / "tracks.csv").read_text().startswith("frame,timestamp_ns,track_id")


@pytest.mark.real_data
def test_cli_info_on_a_pcap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """rrtrack info on a capture: the ports, full turns, the port read and the partial turn dropped."""
    path = tmp_path / "v.pcap"
    write_pcap(path, _packets(VLP16_BAG)[30:], nanosecond=True)
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "udp:2368  Velodyne VLP-16 data, dual returns, 573 packets  3 full turns  <- read" in text
    # 573 packets: 121 of a partial first turn (dropped), then three full turns of 452
    assert "frames    3" in text and "packets   452 decoded on UDP port 2368, 0 lost (azimuth gaps), 1 partial turn(s) dropped" in text
    junk = tmp_path / "junk.pcap"
    write_pcap(junk, [(k, b"x" * 100) for k in range(3)])
    assert main(["info", str(junk)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no Velodyne data packets in this capture" in err
