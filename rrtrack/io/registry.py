"""One registry that maps an input path to the reader that understands it.

A reader is picked by `--format` when given, otherwise by asking each registered reader, in
registration order, whether it recognises the path (suffix, folder layout or first bytes).
Readers yield `Frame`s lazily so a long recording streams in bounded memory.
"""

from __future__ import annotations

import importlib
import itertools
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from rrtrack.errors import ConfigError, EmptyInputError, InputNotFoundError, TopicError, UnknownFormatError
from rrtrack.types import Frame


@dataclass(frozen=True, slots=True)
class TopicInfo:
    """A stream inside a recording.

    Attributes:
        name: topic (or file group) name.
        msgtype: message type as the recording names it.
        count: number of messages.
        is_cloud: whether rrtrack can decode it into point clouds.
        note: a hint for the user, e.g. that a topic holds raw packets rather than points.
    """

    name: str
    msgtype: str
    count: int
    is_cloud: bool
    note: str = ""


@dataclass(slots=True)
class SourceInfo:
    """Cheap facts about an input, known before its frames are decoded."""

    path: Path
    format: str
    topics: list[TopicInfo] = field(default_factory=list)
    topic: str | None = None
    notes: list[str] = field(default_factory=list)


class Reader(ABC):
    """Base of every reader: `info()` for metadata, `frames()` for the lazy frame stream."""

    format_name: ClassVar[str]
    #: Whether the reader decodes raw packets and takes `sensor=` (a model overriding the packets').
    takes_sensor: ClassVar[bool] = False
    #: Whether `rrtrack run` may decode in a forked process once the reader is open.
    fork_safe: ClassVar[bool] = True
    description: ClassVar[str]

    def __init__(self, path: Path, *, topic: str | None = None) -> None:
        self.path = path
        self.requested_topic = topic

    @classmethod
    @abstractmethod
    def sniff(cls, path: Path) -> bool:
        """True when this reader recognises `path` (cheap: suffix, layout, magic bytes)."""

    @abstractmethod
    def info(self) -> SourceInfo:
        """Format, topics and message counts, without decoding every frame."""

    @abstractmethod
    def frames(self) -> Iterator[Frame]:
        """Decode the input's frames one at a time, in recording order, index from 0."""

    def frames_from(self, start: int) -> Iterator[Frame]:
        """The frames after the first `start` that `frames()` yields: `islice(frames(), start, None)`,
        same frames, same `index` values. Readers that can pass over frames without decoding
        them override this (`rrtrack.runner.frames_of` calls it for `--frames A:B`)."""
        return itertools.islice(self.frames(), start, None)

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()


_READERS: dict[str, type[Reader]] = {}
# Detection order, independent of import order: specific containers before generic folders
# (a ROS 2 bag folder is a folder with files in it, and so is a folder of .pcd files). The
# Velodyne packet readers look at content: an MCAP of VelodyneScan only, a pcap of Velodyne
# data packets; other MCAPs and pcaps go on to the PointCloud2 and Ouster readers.
_SNIFF_ORDER = ("velodyne-mcap", "mcap", "rosbag", "velodyne-pcap", "ouster", "pcd", "arrays")
# The built-in readers and the module each registers in (@register, on import), in the order
# messages list them. A reader's module is imported when its format is detected or asked for,
# so that reading an MCAP imports neither rosbags nor velodyne-decoder.
_BUILTIN_READERS = {
    "velodyne-pcap": "rrtrack.io.velodyne",
    "velodyne-mcap": "rrtrack.io.velodyne",
    "arrays": "rrtrack.io.arrays",
    "mcap": "rrtrack.io.mcap",
    "ouster": "rrtrack.io.ouster",
    "pcd": "rrtrack.io.pcd",
    "rosbag": "rrtrack.io.rosbag",
}


def register(cls: type[Reader]) -> type[Reader]:
    """Class decorator adding a reader to the registry under its `format_name`."""
    _READERS[cls.format_name] = cls
    return cls


def formats() -> dict[str, str]:
    """Registered format names with their one-line descriptions."""
    return {name: _READERS[name].description for name in _names()}


def description(format_name: str) -> str:
    """The one-line description of one registered format, `formats()[format_name]`, importing only its reader.

    Raises:
        KeyError: no reader of that name.
    """
    cls = _reader(format_name)
    if cls is None:
        raise KeyError(format_name)
    return cls.description


def _reader(name: str) -> type[Reader] | None:
    """The reader registered as `name` (its module imported first if it is a built-in one), or None."""
    if name not in _READERS and name in _BUILTIN_READERS:
        importlib.import_module(_BUILTIN_READERS[name])
    return _READERS.get(name)


def _names() -> list[str]:
    """Every registered format name: the built-in ones in listing order, then the others as registered."""
    _load_builtin_readers()
    return [*_BUILTIN_READERS, *(name for name in _READERS if name not in _BUILTIN_READERS)]


def _load_builtin_readers() -> None:
    # Imported for their @register side effect; deferred so `rrtrack.io.registry` stays light.
    for module in dict.fromkeys(_BUILTIN_READERS.values()):
        importlib.import_module(module)


#: URL schemes of the live sources `open_source` knows.
LIVE_SCHEMES = ("udp://", "ouster://")


def is_live(path: str | Path) -> bool:
    """True for a live source's address (`udp://...`, `ouster://...`), not a file."""
    return str(path).startswith(LIVE_SCHEMES)


def detect(path: str | Path) -> str | None:
    """The format name of the reader `open_source` would pick for `path`, or None (cheap: sniffing only)."""
    path = Path(path)
    if not path.exists() or (path.is_dir() and not any(path.iterdir())):
        return None
    cls = _sniff(path)
    return None if cls is None else cls.format_name


def _sniff(path: Path) -> type[Reader] | None:
    """The first reader, in detection order, that recognises `path` (importing readers only as they are asked)."""
    for name in _SNIFF_ORDER:
        cls = _reader(name)
        if cls is not None and cls.sniff(path):
            return cls
    others = [cls for name, cls in _READERS.items() if name not in _SNIFF_ORDER]
    return next((cls for cls in others if cls.sniff(path)), None)


def open_source(path: str | Path, *, format: str | None = None, topic: str | None = None,
                sensor: str | None = None, meta: str | Path | None = None) -> Reader:
    """The reader for `path`: a recording, or a live source.

    Args:
        path: a file or folder; or a live source: `udp://[HOST][:PORT]` (Velodyne packets,
            `rrtrack.io.udp`), `ouster://HOSTNAME[:PORT]` (an Ouster sensor, `rrtrack.io.ouster_live`).
        format: a registered format name, overriding detection.
        topic: the point-cloud topic to read when the recording has several.
        sensor: the model of a raw-packet recording (`rrtrack.io.velodyne.SENSORS`: "vlp-16",
            ...), overriding what the packets say; only packet readers take it.
        meta: `ouster://` only: the sensor's metadata json; the source then only listens on
            the lidar port and never contacts the sensor.

    Raises:
        InputNotFoundError: `path` does not exist.
        EmptyInputError: `path` is an empty file or a folder with nothing in it.
        UnknownFormatError: no reader recognises `path`, or `format` is not a known name.
        ConfigError: `sensor` is given for a reader of decoded clouds, or names no known model.
    """
    url = str(path)
    if is_live(url):  # before Path(), which folds the //
        if format is not None:
            raise ConfigError("--format", f"not used with a live source ({url})")
        if url.startswith("udp://"):
            if meta is not None:
                raise ConfigError("--meta", f"only used by ouster:// sources, not {url}")
            from rrtrack.io.udp import VelodyneUdpSource

            return VelodyneUdpSource(url, topic=topic, sensor=sensor)
        if sensor is not None:
            raise ConfigError("--sensor", f"an Ouster sensor describes itself (its metadata), not used with {url}")
        from rrtrack.io.ouster_live import OusterLiveSource

        return OusterLiveSource(url, meta=meta, topic=topic)
    if meta is not None:
        raise ConfigError("--meta", f"only used by ouster:// sources, not {url}")
    path = Path(path)
    if not path.exists():
        raise InputNotFoundError(path, "no such file or folder")
    if path.is_file() and path.stat().st_size == 0:
        raise EmptyInputError(path, "file is empty (0 bytes)")
    if path.is_dir() and not any(path.iterdir()):
        raise EmptyInputError(path, "folder is empty")
    if format is not None:
        if (chosen := _reader(format)) is None:
            raise UnknownFormatError(path, f"unknown --format {format!r}", "known: " + ", ".join(_names()))
        return _make(chosen, path, topic=topic, sensor=sensor)
    if (cls := _sniff(path)) is not None:
        return _make(cls, path, topic=topic, sensor=sensor)
    kind = "folder" if path.is_dir() else "file"
    raise UnknownFormatError(
        path,
        f"no reader recognises this {kind}",
        "known formats: " + ", ".join(_names()) + "; use --format to choose one",
    )


def _make(cls: type[Reader], path: Path, *, topic: str | None, sensor: str | None) -> Reader:
    if sensor is None:
        return cls(path, topic=topic)
    if not cls.takes_sensor:
        raise ConfigError("--sensor", f"applies to raw sensor packets; {path} is read as {cls.format_name} (decoded points)")
    return cls(path, topic=topic, sensor=sensor)  # type: ignore[call-arg]  # packet readers take it


def choose_topic(topics: Sequence[TopicInfo], requested: str | None, *, where: str | Path) -> str:
    """Pick the point-cloud topic: the requested one, or the only one there is.

    Raises:
        TopicError: the requested topic is missing or not a point cloud; there is no point-cloud
            topic; or there are several and none was requested.
    """
    listing = ", ".join(f"{t.name} [{t.msgtype}, {t.count} msgs]" for t in topics) or "none"
    if requested is not None:
        match = [t for t in topics if t.name == requested]
        if not match:
            raise TopicError(where, f"topic {requested!r} is not in the recording", f"topics: {listing}")
        if not match[0].is_cloud:
            hint = match[0].note or "pick a sensor_msgs/PointCloud2 or foxglove.PointCloud topic"
            raise TopicError(where, f"topic {requested!r} is a {match[0].msgtype}, not a point cloud", hint)
        return requested
    clouds = [t for t in topics if t.is_cloud]
    if len(clouds) == 1:
        return clouds[0].name
    if not clouds:
        notes = "; ".join(t.note for t in topics if t.note)
        raise TopicError(where, "no point-cloud topic in the recording", notes or f"topics: {listing}")
    names = ", ".join(f"{t.name} ({t.count} msgs)" for t in clouds)
    raise TopicError(where, f"{len(clouds)} point-cloud topics: {names}", "choose one with --topic")
