"""Read and write ROS bags: ROS 1 `.bag` files and ROS 2 bag folders (sqlite3 or mcap storage).

Reading goes through `rosbags.highlevel.AnyReader`; `sensor_msgs/PointCloud2` messages are
deserialised by rosbags and decoded by `rrtrack.io.pointcloud2` (the one PointCloud2 decoder).
`velodyne_msgs/VelodyneScan` messages (raw Velodyne packets, one turn per message) are decoded
by velodyne-decoder through `rrtrack.io.velodyne` (stamps and conventions: see there); when a
bag holds both, the PointCloud2 topic is read unless `topic` names the packets. Topics holding
other raw sensor packets (Ouster, Hesai, ...) are listed with a note saying how to turn them
into points.

Two rosbags lines are supported, 0.9.x (what ouster-sdk pins) and 0.11.x. Where they differ:

* `AnyReader` needs `default_typestore` for ROS 2 bags without embedded definitions (Humble
  and older): 0.11 refuses to open them without it, 0.9 falls back to Foxy with a warning.
* `AnyReader` tells ROS 1 from ROS 2 by `metadata.yaml` (0.9) or by the `.bag` suffix (0.11),
  so a ROS 2 bag is always opened by its folder.
* The ROS 2 `Writer` takes `version=` and `storage_plugin=` in 0.11 only; 0.9 writes version 8
  sqlite3 and cannot write mcap storage, which is then written here with the `mcap` library.
  Bags are written as version 8 because the 0.9 reader rejects version 9.
* Typestores expose `fielddefs` (0.11) or `FIELDDEFS` (0.9); message classes are dataclasses in
  both, so header fields are found with `dataclasses.fields`.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
import inspect
import json
import re
import warnings
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager, suppress
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from rrtrack.errors import ConfigError, CorruptInputError, EmptyInputError, InputNotFoundError, InputWarning, TopicError
from rrtrack.io import velodyne
from rrtrack.io.pointcloud2 import ROS_DATATYPES, cloud_from_ros, decode_cloud, encode_cloud
from rrtrack.io.registry import Reader, SourceInfo, TopicInfo, choose_topic, register
from rrtrack.types import Frame

if TYPE_CHECKING:
    from rosbags.highlevel import AnyReader

# rosbags is imported where a bag is opened or written, not with this module (which the registry
# imports to ask whether a path is a bag).

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
# rosbags normalises ROS 1 names to the ROS 2 form; the bare ROS 1 name is accepted as well.
CLOUD_MSGTYPES = frozenset({POINTCLOUD2, "sensor_msgs/PointCloud2"})
PACKET_MSGTYPES = velodyne.VELODYNE_SCAN_TYPES
_PACKET_NOTE = "raw Velodyne packets, decoded by velodyne-decoder"

_TO_POINTCLOUD2 = "rrtrack reads sensor_msgs/PointCloud2"
# (pattern on the message type, note shown to the user), first match wins.
_NON_CLOUD_NOTES: tuple[tuple[re.Pattern[str], str], ...] = (
    (
        re.compile(r"^velodyne_msgs/"),
        "raw Velodyne packets, not points, and not the velodyne_msgs/VelodyneScan rrtrack decodes: "
        "convert with the driver (velodyne_pointcloud / nebula) to sensor_msgs/PointCloud2",
    ),
    (
        re.compile(r"^(ouster_ros|ouster_sensor_msgs|ouster_msgs)/(msg/)?\w*Packet"),
        "raw Ouster packets, not points: convert with ouster-ros (os_cloud) to "
        "sensor_msgs/PointCloud2, or read the sensor's pcap + json with the ouster reader",
    ),
    (
        re.compile(r"^(pandar_msgs|hesai_msgs|hesai_ros_driver|hesai_lidar)/"),
        "raw Hesai/Pandar packets, not points: convert with the driver (HesaiLidar_ROS_2.0 / "
        "nebula) to sensor_msgs/PointCloud2",
    ),
    (
        re.compile(r"^(rslidar_msgs|rslidar_msg|robosense_msgs)/"),
        "raw RoboSense packets, not points: convert with rslidar_sdk to sensor_msgs/PointCloud2",
    ),
    (
        re.compile(r"^nebula_msgs/"),
        "raw lidar packets (nebula_msgs), not points: convert with the nebula driver to "
        "sensor_msgs/PointCloud2",
    ),
    (
        re.compile(r"^(livox_ros_driver2?|livox_interfaces)/(msg/)?CustomMsg$"),
        "Livox driver packets (CustomMsg), not sensor_msgs/PointCloud2: record with "
        "livox_ros_driver2 xfer_format 0 to get PointCloud2",
    ),
    (
        re.compile(r"Packet"),
        "raw sensor packets, not points: convert with the sensor's driver to sensor_msgs/PointCloud2",
    ),
    (
        re.compile(r"^sensor_msgs/(msg/)?PointCloud$"),
        "the old sensor_msgs/PointCloud, not PointCloud2: convert with point_cloud_converter",
    ),
    (
        re.compile(r"^sensor_msgs/(msg/)?LaserScan$"),
        "a 2D laser scan, not a 3D point cloud",
    ),
)

# ROS 2 bags without embedded definitions were recorded by Humble or older; their PointCloud2
# layout is the same in every distribution, so Humble's types read them.
_ROS2_DEFAULT_STORE = "ROS2_HUMBLE"  # the member of rosbags.typesys.Stores
# ROS 2 bag format written here: the rosbags 0.9 reader accepts versions up to 8 only.
_ROS2_BAG_VERSION = 8


@functools.cache
def _ros2_default_typestore() -> Any:
    """Humble's types plus velodyne_msgs, built once (AnyReader only reads its definitions)."""
    from rosbags.typesys import Stores, get_typestore

    return velodyne.register_velodyne_types(get_typestore(Stores[_ROS2_DEFAULT_STORE]))


def topic_note(msgtype: str) -> str:
    """Why a topic of this message type is not read as points, and how to get points ("" if none)."""
    for pattern, note in _NON_CLOUD_NOTES:
        if pattern.search(msgtype):
            return note
    return ""


def _one_line(err: BaseException) -> str:
    """rosbags' reason for a failure on one line, prefixed by the exception type."""
    text = " ".join(str(err).split()) or "no message"
    return f"{type(err).__name__}: {text}"


@register
class RosbagReader(Reader, velodyne.PacketSource):
    """ROS 1 `.bag` files and ROS 2 bag folders (`metadata.yaml` + `.db3` or `.mcap` storage).

    A ROS 2 bag may also be named by its `.db3` file or its `metadata.yaml`; its folder is read.
    A bare `.mcap` file belongs to the mcap reader.
    """

    format_name = "rosbag"
    description = ("ROS 1 .bag files and ROS 2 bag folders (.db3 / mcap storage) with sensor_msgs/PointCloud2 "
                   "or velodyne_msgs/VelodyneScan")
    takes_sensor = True

    def __init__(self, path: Path, *, topic: str | None = None, sensor: str | None = None) -> None:
        super().__init__(path, topic=topic)
        self.sensor = sensor
        if sensor is not None:
            velodyne.sensor_model(sensor)  # an unknown name fails before the bag is opened
        #: What decoding VelodyneScan packets found (None until a packet topic is read).
        self.packet_stats: velodyne.PacketStats | None = None

    @classmethod
    def sniff(cls, path: Path) -> bool:
        """True for a `.bag` or `.db3` file, a `metadata.yaml`, or a folder holding one."""
        if path.is_dir():
            return (path / "metadata.yaml").is_file()
        return path.is_file() and (path.suffix.lower() in (".bag", ".db3") or path.name == "metadata.yaml")

    @property
    def bag_path(self) -> Path:
        """What rosbags opens: the `.bag` file, or the ROS 2 bag folder."""
        path = Path(self.path)
        if path.is_file() and (path.suffix.lower() == ".db3" or path.name == "metadata.yaml"):
            return path.parent
        return path

    @contextmanager
    def _open(self) -> Iterator[AnyReader]:
        bag = self.bag_path
        if not bag.exists():
            raise InputNotFoundError(self.path, "no such file or folder")
        is_ros2 = bag.is_dir()
        if is_ros2 and not (bag / "metadata.yaml").is_file():
            raise CorruptInputError(
                self.path, "ROS 2 bag folder has no metadata.yaml", "rosbags needs it to open the bag"
            )
        from rosbags.highlevel import AnyReader

        reader: AnyReader | None = None
        try:
            reader = AnyReader([bag], default_typestore=_ros2_default_typestore() if is_ros2 else None)
            reader.open()
        except Exception as err:  # rosbags raises many kinds on damaged input; all mean "cannot open"
            # rosbags 0.9 leaves the file of a storage that failed to open unclosed.
            for sub in getattr(reader, "readers", ()):
                with suppress(Exception):
                    sub.close()
            raise CorruptInputError(self.path, "rosbags cannot open this bag", _one_line(err)) from err
        try:
            yield reader
        finally:
            with suppress(Exception):
                reader.close()

    @staticmethod
    def _topics(reader: AnyReader) -> list[TopicInfo]:
        topics = []
        for name, info in sorted(reader.topics.items()):
            # rosbags reports msgtype None when connections of one topic disagree.
            msgtype = info.msgtype or " | ".join(sorted({c.msgtype for c in info.connections}))
            is_cloud = msgtype in CLOUD_MSGTYPES or msgtype in PACKET_MSGTYPES
            note = _PACKET_NOTE if msgtype in PACKET_MSGTYPES else "" if is_cloud else topic_note(msgtype)
            topics.append(TopicInfo(name=name, msgtype=msgtype, count=int(info.msgcount), is_cloud=is_cloud, note=note))
        return topics

    def info(self) -> SourceInfo:
        """Every topic with its type and message count, read from the bag's index or metadata.

        Nothing is deserialised, so message types the bag does not define still count. A bag
        without (or with several) point-cloud topics is reported, not refused: the reason is
        in `notes` and `topic` is None.

        Raises:
            CorruptInputError: rosbags cannot open the bag.
        """
        with self._open() as reader:
            topics = self._topics(reader)
        notes = []
        try:
            topic = self._choose(topics)
        except TopicError as err:
            topic = None
            notes.append(err.what + (f" ({err.why})" if err.why else ""))
        return SourceInfo(path=Path(self.path), format=self.format_name, topics=topics, topic=topic, notes=notes)

    def frames(self) -> Iterator[Frame]:
        """The chosen PointCloud2 topic's messages as Frames, in log-time order.

        The topic is checked now; messages are read one at a time as the iterator is consumed.
        If the bag breaks after some frames were read, an `InputWarning` is issued and the
        stream ends there.

        Raises:
            TopicError: no point-cloud topic, several and none requested, or the requested one
                is missing or not a point cloud.
            EmptyInputError: the chosen topic has no messages.
            CorruptInputError: rosbags cannot open the bag, or the first message is unreadable.
        """
        with self._open() as reader:
            topics = self._topics(reader)
        topic = self._choose(topics)
        chosen = next(t for t in topics if t.name == topic)
        if self.sensor is not None and chosen.msgtype not in PACKET_MSGTYPES:
            raise ConfigError("--sensor", f"applies to raw sensor packets; topic {topic!r} of {self.path} is a {chosen.msgtype}")
        if chosen.count == 0:
            raise EmptyInputError(self.path, f"topic {topic!r} has no messages")
        return self._stream(topic)

    def _choose(self, topics: list[TopicInfo]) -> str:
        """The topic to read; decoded clouds win over the packets they were made from."""
        if self.requested_topic is None and any(t.msgtype in CLOUD_MSGTYPES for t in topics):
            topics = [dataclasses.replace(t, is_cloud=False) if t.msgtype in PACKET_MSGTYPES else t for t in topics]
        return choose_topic(topics, self.requested_topic, where=self.path)

    def _stream(self, topic: str) -> Iterator[Frame]:
        with self._open() as reader:
            connections = [c for c in reader.connections if c.topic == topic]
            messages = reader.messages(connections=connections)
            decoder: velodyne.ScanDecoder | None = None
            losses = velodyne.ScanLossCounter()
            index = 0
            while True:
                where = f"{self.path}:{topic}#{index}"
                try:
                    item = next(messages, None)
                except Exception as err:  # damaged chunk, page or record inside the bag
                    if index == 0:
                        raise CorruptInputError(where, "rosbags cannot read the first message", _one_line(err)) from err
                    warnings.warn(
                        f"{where}: stopped after {index} frames, rosbags cannot read further ({_one_line(err)})",
                        InputWarning,
                        stacklevel=2,
                    )
                    return
                if item is None:
                    return
                connection, log_time_ns, raw = item
                try:
                    message = reader.deserialize(raw, connection.msgtype)
                except Exception as err:
                    what = f"cannot deserialise the {connection.msgtype} message"
                    raise CorruptInputError(where, what, _one_line(err)) from err
                if connection.msgtype in PACKET_MSGTYPES:
                    if decoder is None:
                        decoder = velodyne.ScanDecoder(self.sensor, where=f"{self.path}:{topic}")
                        self.packet_stats = decoder.stats
                    packets = velodyne.packets_of_scan(message)
                    frame = velodyne.frame_of_packets(packets, message, decoder, index=index, where=where)
                    decoder.stats.packets_lost = losses.add(packets)
                    yield frame
                else:
                    cloud = cloud_from_ros(message, where=where)
                    yield decode_cloud(cloud, index=index, where=where, fallback_stamp_ns=int(log_time_ns))
                index += 1


# --------------------------------------------------------------------------------------------
# Writing


def _supports_storage_plugin() -> bool:
    """Whether this rosbags' ROS 2 Writer takes `storage_plugin=` and `version=` (0.11 does, 0.9 not)."""
    from rosbags.rosbag2 import Writer as Writer2

    return "storage_plugin" in inspect.signature(Writer2.__init__).parameters


class RosbagWriter:
    """Write messages (PointCloud2 from Frames, or any typestore message) to a new bag.

    Works the same under rosbags 0.9 and 0.11. Use as a context manager; the bag is complete
    (index, metadata.yaml) only after the `with` block ends without error.

    Args:
        path: the `.bag` file (ROS 1) or the bag folder (ROS 2) to create; must not exist.
        ros_version: 1 for a ROS 1 bag, 2 for a ROS 2 bag.
        storage: ROS 2 storage, "sqlite3" (`.db3`) or "mcap".

    Raises:
        FileExistsError: `path` exists already (rosbags never overwrites).
        ValueError: unknown `ros_version` or `storage`.
    """

    def __init__(
        self, path: str | Path, *, ros_version: Literal[1, 2], storage: Literal["sqlite3", "mcap"] = "sqlite3"
    ) -> None:
        self.path = Path(path)
        if ros_version not in (1, 2):
            raise ValueError(f"{self.path}: ros_version must be 1 or 2, got {ros_version!r}")
        if storage not in ("sqlite3", "mcap"):
            raise ValueError(f"{self.path}: storage must be 'sqlite3' or 'mcap', got {storage!r}")
        if self.path.exists():
            raise FileExistsError(f"{self.path}: exists already; bags are only written to a new path")
        self.ros_version = ros_version
        self.storage = storage
        from rosbags.typesys import Stores, get_typestore

        self.typestore = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores[_ROS2_DEFAULT_STORE])
        self._backend: Any = None
        self._connections: dict[str, Any] = {}
        self._msgtypes: dict[str, str] = {}
        self._seq: dict[str, int] = {}

    def __enter__(self) -> RosbagWriter:
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.rosbag2 import Writer as Writer2

        if self.ros_version == 1:
            self._backend = Writer1(self.path)
        elif _supports_storage_plugin():
            from rosbags.rosbag2 import StoragePlugin  # rosbags >= 0.10

            plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
            self._backend = Writer2(self.path, version=_ROS2_BAG_VERSION, storage_plugin=plugin)
        elif self.storage == "sqlite3":
            self._backend = Writer2(self.path)  # rosbags 0.9: version 8, sqlite3 only
        else:
            self._backend = _McapBagWriter(self.path)
        self._backend.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        backend, self._backend = self._backend, None
        if backend is None:
            return
        if exc_type is None:
            backend.close()
        else:  # keep the original error; the bag is incomplete anyway
            with suppress(Exception):
                backend.close()

    def add_topic(self, topic: str, msgtype: str = POINTCLOUD2) -> None:
        """Declare a topic; `msgtype` must be known to the writer's typestore."""
        if self._backend is None:
            raise RuntimeError(f"{self.path}: add_topic() called outside the writer's `with` block")
        if topic in self._connections:
            raise ValueError(f"{self.path}: topic {topic!r} is already declared")
        self._connections[topic] = self._backend.add_connection(topic, msgtype, typestore=self.typestore)
        self._msgtypes[topic] = msgtype
        self._seq[topic] = 0

    def write(self, topic: str, message: object, *, log_time_ns: int) -> None:
        """Serialise `message` (a typestore message object) and write it to a declared topic."""
        if topic not in self._connections:
            raise KeyError(f"{self.path}: topic {topic!r} was not declared with add_topic()")
        msgtype = self._msgtypes[topic]
        if self.ros_version == 1:
            data = self.typestore.serialize_ros1(message, msgtype)
        else:
            data = self.typestore.serialize_cdr(message, msgtype)
        self._backend.write(self._connections[topic], int(log_time_ns), bytes(data))
        self._seq[topic] += 1

    def write_frame(self, topic: str, frame: Frame, *, log_time_ns: int | None = None) -> None:
        """Write one Frame as a PointCloud2, logged at its stamp unless `log_time_ns` is given."""
        if topic not in self._connections:
            self.add_topic(topic, POINTCLOUD2)
        message = self.cloud_message(frame, seq=self._seq[topic])
        self.write(topic, message, log_time_ns=frame.stamp_ns if log_time_ns is None else log_time_ns)

    def cloud_message(self, frame: Frame, *, seq: int = 0) -> object:
        """The typestore's sensor_msgs/PointCloud2 object for `frame` (layout from `encode_cloud`)."""
        types = self.typestore.types
        cloud = encode_cloud(frame)
        time_cls = types["builtin_interfaces/msg/Time"]
        header_cls = types["std_msgs/msg/Header"]
        field_cls = types["sensor_msgs/msg/PointField"]
        header_kwargs: dict[str, object] = {
            "stamp": time_cls(sec=cloud.stamp_ns // 1_000_000_000, nanosec=cloud.stamp_ns % 1_000_000_000),
            "frame_id": cloud.frame_id,
        }
        if "seq" in {f.name for f in dataclasses.fields(header_cls)}:  # ROS 1 header
            header_kwargs["seq"] = seq
        datatype = {code: number for number, code in ROS_DATATYPES.items()}
        fields = [
            field_cls(name=f.name, offset=f.offset, datatype=datatype[f.dtype], count=f.count) for f in cloud.fields
        ]
        return types[POINTCLOUD2](
            header=header_cls(**header_kwargs),
            height=cloud.height,
            width=cloud.width,
            fields=fields,
            is_bigendian=cloud.is_bigendian,
            point_step=cloud.point_step,
            row_step=cloud.row_step,
            data=np.frombuffer(bytes(cloud.data), dtype=np.uint8),
            is_dense=False,
        )


def _write_streams(writer: RosbagWriter, frames: Iterable[Frame] | Mapping[str, Iterable[Frame]], topic: str) -> int:
    streams = dict(frames) if isinstance(frames, Mapping) else {topic: frames}
    for name in streams:
        writer.add_topic(name, POINTCLOUD2)

    def tagged(rank: int, name: str, stream: Iterable[Frame]) -> Iterator[tuple[int, int, str, Frame]]:
        for frame in stream:
            yield frame.stamp_ns, rank, name, frame

    # Each stream is in time order; merging keeps the whole bag in log-time order, lazily.
    merged = heapq.merge(*(tagged(k, name, s) for k, (name, s) in enumerate(streams.items())), key=lambda t: t[:2])
    count = 0
    for _, _, name, frame in merged:
        writer.write_frame(name, frame)
        count += 1
    return count


def write_rosbag1(
    path: str | Path, frames: Iterable[Frame] | Mapping[str, Iterable[Frame]], *, topic: str = "/points"
) -> int:
    """Write Frames as sensor_msgs/PointCloud2 messages to a new ROS 1 `.bag` file.

    Args:
        path: the `.bag` file to create; must not exist.
        frames: Frames in time order, or a mapping of topic name to such Frames.
        topic: the topic when `frames` is not a mapping.

    Returns:
        The number of messages written.
    """
    with RosbagWriter(path, ros_version=1) as writer:
        return _write_streams(writer, frames, topic)


def write_rosbag2(
    folder: str | Path,
    frames: Iterable[Frame] | Mapping[str, Iterable[Frame]],
    *,
    topic: str = "/points",
    storage: Literal["sqlite3", "mcap"] = "sqlite3",
) -> int:
    """Write Frames as sensor_msgs/PointCloud2 messages to a new ROS 2 bag folder.

    Args:
        folder: the bag folder to create; must not exist.
        frames: Frames in time order, or a mapping of topic name to such Frames.
        topic: the topic when `frames` is not a mapping.
        storage: "sqlite3" (`<folder>/<name>.db3`) or "mcap" (`<folder>/<name>.mcap`).

    Returns:
        The number of messages written.
    """
    with RosbagWriter(folder, ros_version=2, storage=storage) as writer:
        return _write_streams(writer, frames, topic)


class _McapBagWriter:
    """ROS 2 bag with mcap storage for rosbags 0.9, whose Writer has no mcap plugin.

    Mirrors what rosbags 0.11 writes: profile "ros2", "ros2msg" schemas, "cdr" channels with
    `offered_qos_profiles` metadata, and a version 8 `metadata.yaml` (written as JSON, which is
    valid YAML).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.storage_path = path / f"{path.name}.mcap"
        self._stream: Any = None
        self._mcap: Any = None
        self._schemas: dict[str, int] = {}
        self._topics: list[dict[str, Any]] = []
        self._start_ns = 2**63 - 1
        self._end_ns = 0

    def open(self) -> None:
        from mcap.writer import CompressionType, Writer

        self.path.mkdir(mode=0o755, parents=True)
        self._stream = self.storage_path.open("xb")
        self._mcap = Writer(self._stream, compression=CompressionType.NONE)
        self._mcap.start(profile="ros2", library="rrtrack")

    def add_connection(self, topic: str, msgtype: str, *, typestore: Any) -> int:
        if msgtype not in self._schemas:
            msgdef, _ = typestore.generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = self._mcap.register_schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())
        channel = self._mcap.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[msgtype], metadata={"offered_qos_profiles": ""}
        )
        self._topics.append(
            {
                "channel": channel,
                "topic_metadata": {
                    "name": topic,
                    "type": msgtype,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": "",
                    "type_description_hash": typestore.hash_rihs01(msgtype),
                },
                "message_count": 0,
            }
        )
        return len(self._topics) - 1

    def write(self, connection: int, timestamp_ns: int, data: bytes) -> None:
        entry = self._topics[connection]
        self._mcap.add_message(
            entry["channel"],
            log_time=timestamp_ns,
            data=data,
            publish_time=timestamp_ns,
            sequence=entry["message_count"],
        )
        entry["message_count"] += 1
        self._start_ns = min(self._start_ns, timestamp_ns)
        self._end_ns = max(self._end_ns, timestamp_ns)

    def close(self) -> None:
        self._mcap.finish()
        self._stream.close()
        count = sum(t["message_count"] for t in self._topics)
        start = self._start_ns if count else 0
        duration = self._end_ns - self._start_ns if count else 0
        info = {
            "version": _ROS2_BAG_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [self.storage_path.name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": t["topic_metadata"], "message_count": t["message_count"]} for t in self._topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": self.storage_path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": {},
            "ros_distro": "rosbags",
        }
        text = json.dumps({"rosbag2_bagfile_information": info}, indent=2)
        (self.path / "metadata.yaml").write_text(text + "\n", encoding="utf-8")
