"""Raw Velodyne packets as input: pcap captures, MCAP files and (through `rosbag.py`) ROS bags.

The packets are decoded by velodyne-decoder (models, calibrations, dual returns and firing times
are its business); this module batches packets into scans, stamps them and turns the decoder's
output into `Frame`s.

Conventions, as the ROS velodyne driver has them (ros-drivers/velodyne, ROS 2 `driver.cpp`):

* **A scan is one full turn**, cut at azimuth 0 (the driver's default `cut_angle` of 2π). The
  packet whose last firing crosses the cut ends the scan, as velodyne-decoder's own batcher cuts
  (nebula's bags are cut the same way, so a pcap of a bag's packets gives the bag's scans).
  A VelodyneScan message of a bag is taken as the scan the driver made of it, like
  velodyne_pointcloud does. In a capture, a first or last turn that does not cover the whole
  circle (the capture started or ended mid-turn) is dropped and counted.
* **The stamp is the time of the last packet of the scan** (`scan->header.stamp =
  scan->packets.back().stamp`; the driver's packet stamps are the host's arrival times unless
  `gps_time` is set). The stamps come from the packets themselves (the capture's record times, a
  bag's packet stamps), never from the VelodyneScan header, which other drivers (nebula) set to
  the first packet.
* **Per-point time** (`Frame.point_time_s`) is the firing time relative to that stamp, so it is
  negative and ends near 0 (velodyne-decoder measures it from the last packet's own clock, the
  same instant).
* Clouds are unorganized, in firing order, no-returns (and returns outside 0.1–200 m, the
  decoder's defaults) dropped. With dual returns both are kept; a return that is both the last
  and the strongest comes once.

The model comes from the packets' factory bytes (byte 1205, the product id; byte 1204 the return
mode: VLP-16 manual, "Factory Bytes"); `sensor=` (the CLI's `--sensor`) overrides it, by naming the
packets as that model for the decoder.

Pieces the live UDP source reuses: `decoder_config`, `ScanBatcher` (packets -> turns), `ScanDecoder`
(one turn of packets -> `Frame`), `frame_from_scan` (velodyne-decoder's array -> `Frame`).
"""

from __future__ import annotations

import statistics
import struct
import warnings
from collections import Counter, deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from rrtrack.errors import (
    ConfigError,
    CorruptInputError,
    EmptyInputError,
    InputWarning,
    RrtrackError,
    TopicError,
    UnknownFormatError,
)
from rrtrack.io.registry import Reader, SourceInfo, TopicInfo, choose_topic, register
from rrtrack.types import Frame

if TYPE_CHECKING:
    import velodyne_decoder as vd

# velodyne-decoder (which imports numba and dpkt) is imported where packets are decoded, not with
# this module: sniffing an MCAP or pcap, or reading an MCAP of PointCloud2, goes without it.

#: UDP ports a Velodyne sends to by default: data (1206-byte packets) and position (512 bytes).
DATA_PORT = 2368
POSITION_PORT = 8308
PACKET_BYTES = 1206  # velodyne_decoder.PACKET_SIZE
POSITION_PACKET_BYTES = 512  # velodyne_decoder.TELEMETRY_PACKET_SIZE
#: The ROS driver's default frame id.
FRAME_ID = "velodyne"
#: Message type names of a scan of packets (ROS 2 and ROS 1 spellings).
VELODYNE_SCAN = "velodyne_msgs/msg/VelodyneScan"
VELODYNE_SCAN_TYPES = frozenset({VELODYNE_SCAN, "velodyne_msgs/VelodyneScan"})
#: The message definitions (velodyne_msgs), for typestores that do not carry them.
VELODYNE_MSG_DEFS = {
    "velodyne_msgs/msg/VelodynePacket": "builtin_interfaces/Time stamp\nuint8[1206] data",
    "velodyne_msgs/msg/VelodyneScan": "std_msgs/Header header\nvelodyne_msgs/VelodynePacket[] packets",
}

# Packet layout (VLP-16 manual, "Data Packet Structure"): 12 blocks of 100 bytes, each a 0xFFEE
# flag (0xDDFF.. for the other banks of an HDL-64E), an azimuth in 0.01 deg and 32 returns;
# then a 4-byte timestamp (us since the top of the hour) and the two factory bytes.
_BLOCK_BYTES = 100
_BLOCKS = 12
_BANK_FLAGS = (b"\xff\xee", b"\xff\xdd", b"\xff\xcc", b"\xff\xbb")
_RETURN_MODE_BYTE = 1204
_PRODUCT_BYTE = 1205
_FULL_TURN = 36000  # azimuth units per turn (0.01 deg)
_OUSTER_PORTS = (7502, 7503)  # an Ouster's lidar and IMU ports: such a capture is the Ouster reader's



class _Models(Mapping[str, "vd.Model"]):
    """--sensor name -> `velodyne_decoder.Model`: names listed and tested without the decoder, which is
    imported when a model is looked up."""

    def __init__(self, members: dict[str, str]) -> None:
        self._members = members  # name -> member of velodyne_decoder.Model

    def __getitem__(self, name: str) -> vd.Model:
        member = self._members[name]
        import velodyne_decoder as vd

        return getattr(vd.Model, member)

    def __contains__(self, name: object) -> bool:
        return name in self._members

    def __iter__(self) -> Iterator[str]:
        return iter(self._members)

    def __len__(self) -> int:
        return len(self._members)


#: --sensor names and the velodyne-decoder model each stands for.
SENSORS: Mapping[str, vd.Model] = _Models({
    "vlp-16": "VLP16",
    "puck-lite": "VLP16",
    "puck-hi-res": "PuckHiRes",
    "vlp-32a": "VLP32A",
    "vlp-32b": "VLP32B",
    "vlp-32c": "VLP32C",
    "hdl-32e": "HDL32E",
    "hdl-64e-s1": "HDL64E_S1",
    "hdl-64e-s2": "HDL64E_S2",
    "hdl-64e-s3": "HDL64E_S3",
    "vls-128": "VLS128",
})
# Product id (factory byte 1205) of each model; the HDL-64E writes none.
_PRODUCT_IDS: dict[int, str] = {0x21: "hdl-32e", 0x22: "vlp-16", 0x23: "vlp-32a/b", 0x24: "puck-hi-res", 0x28: "vlp-32c",
                                0x31: "velarray", 0xA1: "vls-128"}
_PRODUCT_OF_MODEL: dict[str, int] = {"vlp-16": 0x22, "puck-lite": 0x22, "puck-hi-res": 0x24, "vlp-32a": 0x23, "vlp-32b": 0x23,
                                     "vlp-32c": 0x28, "hdl-32e": 0x21, "vls-128": 0xA1}
_RETURN_MODES: dict[int, str] = {0x37: "strongest", 0x38: "last", 0x39: "dual"}
_DECODABLE_PRODUCTS = {"hdl-32e", "vlp-16", "puck-hi-res", "vlp-32c", "vls-128"}
_SENSOR_HINT = "give the model with --sensor (" + ", ".join(SENSORS) + ")"

Returns = Literal["all", "strongest", "last"]
# velodyne-decoder's `return_type` of a point: bit 1 strongest, bit 2 last (3: both; its ReturnMode).
_RETURN_FLAGS = {"strongest": 1, "last": 2}


# ------------------------------------------------------------------------------------ the decoder


def sensor_model(name: str) -> vd.Model:
    """The velodyne-decoder model of a `--sensor` name ("vlp-16", "vlp-32c", ...; case and "_" free).

    Raises:
        ConfigError: not a Velodyne model velodyne-decoder knows.
    """
    key = name.strip().lower().replace("_", "-")
    if key not in SENSORS:
        raise ConfigError("--sensor", f"unknown Velodyne model {name!r}", "known: " + ", ".join(SENSORS))
    return SENSORS[key]


def decoder_config(sensor: str | None = None, *, calibration: str | Path | None = None) -> vd.Config:
    """velodyne-decoder's configuration for one sensor.

    Args:
        sensor: a `SENSORS` name, or None to take the model from the packets' factory bytes.
        calibration: a calibration YAML (the ROS driver's format, velodyne-decoder reads it), or
            None for the model's bundled calibration (per-unit for none but the HDL-64E, whose
            bundled ones are examples: give yours).

    Returns:
        The config: decoder's default ranges (0.1–200 m), all azimuths, stamps from the last
        packet (`timestamp_first_packet=False`, as the ROS driver). Scans are batched by
        `ScanBatcher`, so `cut_angle` is unused here.

    Raises:
        ConfigError: an unknown sensor name or a calibration file velodyne-decoder cannot read.
    """
    import velodyne_decoder as vd

    config = vd.Config(timestamp_first_packet=False)
    if sensor is not None:
        config.model = sensor_model(sensor)
    if calibration is not None:
        try:
            config.calibration = vd.Calibration.read(str(calibration))
        except Exception as err:  # velodyne-decoder raises RuntimeError / yaml errors alike
            raise ConfigError(calibration, "velodyne-decoder cannot read this calibration", " ".join(str(err).split())) from err
    return config


def frame_from_scan(stamp_ns: int, points: np.ndarray, index: int, *, frame_id: str = FRAME_ID,
                    returns: Returns = "all") -> Frame:
    """One scan decoded by velodyne-decoder as a `Frame`.

    Args:
        stamp_ns: the scan's stamp, ns (the last packet's time: see the module docstring).
        points: velodyne-decoder's output for the scan: the float32 (N, 8) array of
            `ScanDecoder.decode` / `StreamDecoder.decode` (columns x y z intensity time column
            ring return_type, `vd.PointField`) or the structured array of `as_pcl_structs=True`.
            Its `time` must be relative to the packet `stamp_ns` is taken from (true for
            velodyne-decoder's own stamp with `timestamp_first_packet=False`).
        index: the frame's position in its recording.
        frame_id: the sensor frame.
        returns: "all" (both returns of a dual-return scan), or only the "strongest" / "last".

    Returns:
        An unorganized Frame with intensity (float32, the sensor's 0–255 reflectivity), ring
        (uint16, 0 = lowest beam, as the ROS driver numbers them) and point_time_s (float32 s).
    """
    if points.dtype.names is not None:
        xyz = np.stack([points["x"], points["y"], points["z"]], axis=1)
        intensity, time_s, ring, kind = points["intensity"], points["time"], points["ring"], points["return_type"]
    else:
        if points.ndim != 2 or points.shape[1] != 8:
            raise ValueError(f"expected velodyne-decoder's (N, 8) points, got shape {points.shape}")
        xyz, intensity, time_s = points[:, :3], points[:, 3], points[:, 4]
        ring, kind = points[:, 6], points[:, 7]
    keep = np.isfinite(xyz).all(axis=1)
    if returns != "all":
        flag = _RETURN_FLAGS[returns]
        keep &= (np.asarray(kind).astype(np.uint8) & flag) != 0
    return Frame(
        stamp_ns=int(stamp_ns),
        frame_id=frame_id,
        index=int(index),
        points_xyz=np.ascontiguousarray(xyz[keep], dtype=np.float32),
        intensity=np.ascontiguousarray(intensity[keep], dtype=np.float32),
        ring=np.asarray(ring[keep]).astype(np.uint16),
        point_time_s=np.ascontiguousarray(time_s[keep], dtype=np.float32),
    )


def is_data_packet(payload: bytes) -> bool:
    """True for a 1206-byte Velodyne data packet (every block starts with a bank flag)."""
    if len(payload) != PACKET_BYTES:
        return False
    return all(payload[k * _BLOCK_BYTES : k * _BLOCK_BYTES + 2] in _BANK_FLAGS for k in range(_BLOCKS))


def factory_bytes(payload: bytes) -> tuple[str | None, str | None]:
    """(model, return mode) a data packet's factory bytes name, None for what they do not name.

    The model is a `SENSORS` name, "vlp-32a/b" (the two share a product id) or "velarray";
    the return mode "strongest", "last" or "dual".
    """
    return _PRODUCT_IDS.get(payload[_PRODUCT_BYTE]), _RETURN_MODES.get(payload[_RETURN_MODE_BYTE])


def azimuths(payload: bytes) -> tuple[int, int]:
    """Azimuth of a data packet's first and last block, 0.01 deg."""
    first = struct.unpack_from("<H", payload, 2)[0]
    last = struct.unpack_from("<H", payload, (_BLOCKS - 1) * _BLOCK_BYTES + 2)[0]
    return first, last


@dataclass(slots=True)
class PacketStats:
    """What decoding a stream of Velodyne packets found (for `rrtrack info`).

    Attributes:
        model: the model decoded as (a `SENSORS` name).
        packet_model: what the packets' factory bytes say ("" when they name none).
        overridden: the model was given (`--sensor`), not taken from the packets.
        return_modes: packets per return mode ("strongest", "last", "dual").
        packets: data packets decoded.
        packets_lost: packets missing, from gaps in the azimuth (and time) sequence.
        partial_turns: first / last turns of a capture dropped for not covering the circle.
        port: the UDP port read (pcap), or None.
    """

    model: str = ""
    packet_model: str = ""
    overridden: bool = False
    return_modes: Counter[str] = field(default_factory=Counter)
    packets: int = 0
    packets_lost: int = 0
    partial_turns: int = 0
    port: int | None = None

    @property
    def return_mode(self) -> str:
        """The return mode of most packets ("a+b" when it changed during the recording)."""
        return "+".join(m for m, _ in self.return_modes.most_common()) or "unknown"

    def as_dict(self) -> dict[str, object]:
        out: dict[str, object] = {"model": self.model, "return_mode": self.return_mode, "packets": self.packets,
                                  "packets_lost": self.packets_lost, "partial_turns_dropped": self.partial_turns}
        if self.overridden:
            out["packets_say"] = self.packet_model or "nothing"
        if self.port is not None:
            out["port"] = self.port
        return out


class ScanDecoder:
    """One turn of packets -> one `Frame`, through velodyne-decoder's `ScanDecoder`.

    Args:
        sensor: a `SENSORS` name overriding the packets' factory bytes, or None.
        calibration: a calibration YAML, or None for the bundled one (`decoder_config`).
        where: the input, for error messages.
        returns: which returns to keep (`frame_from_scan`).

    Attributes:
        stats: model, return modes and packet counts so far (`packets_lost` is the caller's).
    """

    def __init__(self, sensor: str | None = None, *, calibration: str | Path | None = None, where: str | Path = "",
                 returns: Returns = "all") -> None:
        self.where = str(where)
        self.returns = returns
        import velodyne_decoder as vd

        self._sensor = None if sensor is None else sensor.strip().lower().replace("_", "-")
        self._decoder = vd.ScanDecoder(decoder_config(self._sensor, calibration=calibration))
        self._product = _PRODUCT_OF_MODEL.get(self._sensor or "")
        self.stats = PacketStats(model=self._sensor or "", overridden=self._sensor is not None)

    def _check_model(self, payload: bytes) -> None:
        model, _ = factory_bytes(payload)
        self.stats.packet_model = model or f"product id 0x{payload[_PRODUCT_BYTE]:02x}"
        if self._sensor is not None:
            return
        if model not in _DECODABLE_PRODUCTS:
            what = {"vlp-32a/b": "the packets' factory bytes say VLP-32A or VLP-32B (one product id for both)",
                    "velarray": "the packets are from a Velodyne Velarray, which velodyne-decoder does not decode"}.get(
                model or "", f"the packets' factory bytes name no model (product id 0x{payload[_PRODUCT_BYTE]:02x}; "
                             "an HDL-64E writes none)")
            raise CorruptInputError(self.where, what, _SENSOR_HINT)
        self.stats.model = model or ""

    def decode(self, packets: Sequence[tuple[int, bytes]], *, index: int, frame_id: str = FRAME_ID) -> Frame:
        """The Frame of one turn: `(stamp_ns, payload)` packets in order, stamped with the last one's.

        Raises:
            CorruptInputError: the packets name no model velodyne-decoder can decode (and no
                `sensor` was given), or velodyne-decoder refuses them.
        """
        if not packets:
            raise ValueError("a scan needs at least one packet")
        if self.stats.packets == 0:
            self._check_model(packets[0][1])
        import velodyne_decoder as vd

        vector = vd.PacketVector()
        for stamp_ns, payload in packets:
            mode = _RETURN_MODES.get(payload[_RETURN_MODE_BYTE])
            if mode is not None:
                self.stats.return_modes[mode] += 1
            if self._product is not None and payload[_PRODUCT_BYTE] != self._product:
                # --sensor overrides the factory bytes: velodyne-decoder checks them against its model.
                patched = bytearray(payload)
                patched[_PRODUCT_BYTE] = self._product
                payload = bytes(patched)
            vector.append(vd.VelodynePacket(stamp_ns * 1e-9, payload))
        self.stats.packets += len(packets)
        try:
            _, points = self._decoder.decode(vector)
        except RuntimeError as err:
            raise CorruptInputError(self.where, "velodyne-decoder cannot decode the packets",
                                    " ".join(str(err).split()) + f"; {_SENSOR_HINT}") from err
        return frame_from_scan(packets[-1][0], points, index, frame_id=frame_id, returns=self.returns)


# ------------------------------------------------------------------------------------- batching


@dataclass(slots=True)
class Scan:
    """The packets of one turn.

    Attributes:
        packets: `(stamp_ns, payload)` in arrival order.
        complete: the turn covers the circle from the cut angle round to it again.
        packets_lost: packets missing inside the turn (and just before it).
    """

    packets: list[tuple[int, bytes]]
    complete: bool
    packets_lost: int = 0


class ScanBatcher:
    """Cut a stream of data packets into turns at a fixed azimuth.

    velodyne-decoder's batcher with a cut angle, plus loss counting: a turn ends with the packet
    whose last block passes `cut_angle_deg`; a time gap over `max_gap_s` also ends it (a turn cut
    short). A turn is `complete` when it started within two packets after the cut and ended by
    crossing it. Lost packets are counted from azimuth gaps between a packet's last block and
    the next one's first (half a packet's advance more than usual), or from the time gap when
    it exceeds one and a half turns.

    Args:
        cut_angle_deg: azimuth where turns start, degrees (0: the ROS driver's default).
        max_gap_s: silence that ends a turn.
    """

    def __init__(self, *, cut_angle_deg: float = 0.0, max_gap_s: float = 0.25) -> None:
        self.cut = int(round(cut_angle_deg * 100)) % _FULL_TURN
        self.max_gap_ns = int(max_gap_s * 1e9)
        self._packets: list[tuple[int, bytes]] = []
        self._coverage = 0
        self._starts_at_cut = False
        self._lost = 0
        self._last: tuple[int, int] | None = None  # stamp and last-block azimuth of the previous packet
        # Recent usual steps between packets: last block to next first block, last block to next
        # last block (0.01 deg), and ns.
        self._gaps: deque[int] = deque(maxlen=64)
        self._advances: deque[int] = deque(maxlen=64)
        self._periods: deque[int] = deque(maxlen=64)
        self.packets_lost = 0

    def _count_lost(self, stamp_ns: int, first_az: int, last_az: int) -> int:
        if self._last is None:
            return 0
        prev_stamp, prev_az = self._last
        # From the previous packet's last block to this one's first: one firing step when nothing
        # is missing, even across the edge of a restricted field of view (the sensor's FOV
        # setting), where the jump is inside a packet, between its blocks.
        gap = (first_az - prev_az) % _FULL_TURN
        advance = (last_az - prev_az) % _FULL_TURN
        period = stamp_ns - prev_stamp
        lost = 0
        if len(self._gaps) >= 8:
            usual_gap = statistics.median(self._gaps)
            usual_advance = max(statistics.median(self._advances), 1)
            usual_period = max(statistics.median(self._periods), 1)
            turn_ns = usual_period * _FULL_TURN / usual_advance
            if period > 1.5 * turn_ns:  # whole turns may be missing: the clock counts them
                lost = max(int(round(period / usual_period)) - 1, 0)
            elif usual_gap + usual_advance / 2 < gap < _FULL_TURN - usual_advance:  # not a repeat or reordering
                lost = int(round((gap - usual_gap) / usual_advance))
            if lost:
                return lost
        if gap < _FULL_TURN // 8 and 0 < advance < _FULL_TURN // 8:  # a usual step, to learn from
            self._gaps.append(gap)
            self._advances.append(advance)
            self._periods.append(max(period, 0))
        return 0

    def push(self, stamp_ns: int, payload: bytes) -> Scan | None:
        """Add one data packet; returns the turn it completes (or that a time gap ended), else None."""
        first_az, last_az = azimuths(payload)
        done: Scan | None = None
        if self._packets and stamp_ns - self._packets[-1][0] > self.max_gap_ns:
            done = self._close(complete=False)
        lost = self._count_lost(stamp_ns, first_az, last_az)
        self._last = (stamp_ns, last_az)
        self._lost += lost
        self.packets_lost += lost
        if not self._packets:
            self._coverage = 0
            span = (last_az - first_az) % _FULL_TURN
            self._starts_at_cut = (first_az - self.cut) % _FULL_TURN <= 2 * max(span, 1) + 1
        self._packets.append((stamp_ns, payload))
        coverage = (last_az - self.cut) % _FULL_TURN
        crossed = self._coverage > _FULL_TURN // 2 and coverage < self._coverage
        self._coverage = coverage
        if crossed:  # never on the packet that follows a gap: it starts a turn with coverage 0
            return self._close(complete=self._starts_at_cut)
        return done

    def finish(self) -> Scan | None:
        """The turn in progress at the end of the stream (never complete), or None."""
        return self._close(complete=False) if self._packets else None

    def _close(self, *, complete: bool) -> Scan:
        scan = Scan(self._packets, complete, self._lost)
        self._packets, self._lost, self._coverage = [], 0, 0
        return scan


def frames_from_packets(packets: Iterable[tuple[int, bytes]], decoder: ScanDecoder, *, frame_id: str = FRAME_ID,
                        cut_angle_deg: float = 0.0) -> Iterator[Frame]:
    """Frames of a stream of data packets: full turns only (see `ScanBatcher`).

    Partial turns are dropped where the stream starts or ends mid-turn (counted in
    `decoder.stats.partial_turns`); turns inside the stream are kept even when packets are
    missing (counted in `decoder.stats.packets_lost`).
    """
    batcher = ScanBatcher(cut_angle_deg=cut_angle_deg)
    index = 0
    first = True
    pending: Scan | None = None  # a turn is delivered once the next one shows it was not the last

    def deliver(scan: Scan) -> Frame:
        nonlocal index
        frame = decoder.decode(scan.packets, index=index, frame_id=frame_id)
        index += 1
        return frame

    def turns() -> Iterator[Scan]:
        for stamp_ns, payload in packets:
            scan = batcher.push(stamp_ns, payload)
            if scan is not None:
                yield scan
        tail = batcher.finish()
        if tail is not None:
            yield tail

    for scan in turns():
        decoder.stats.packets_lost = batcher.packets_lost
        if first and not scan.complete:
            decoder.stats.partial_turns += 1
            first = False
            continue
        first = False
        if pending is not None:
            yield deliver(pending)
        pending = scan
    decoder.stats.packets_lost = batcher.packets_lost
    if pending is not None:
        if pending.complete:
            yield deliver(pending)
        else:
            decoder.stats.partial_turns += 1


class PacketSource:
    """Mixin of readers of raw packets: what decoding them found, once `frames()` has run."""

    #: Statistics of the last `frames()` pass (None before it).
    packet_stats: PacketStats | None = None


# -------------------------------------------------------------------------------------- pcap


def _port_of(topic: str) -> int | None:
    text = topic.removeprefix("udp:")
    return int(text) if text.isdigit() else None


@dataclass(slots=True)
class _PortSurvey:
    packets: int = 0
    data: int = 0
    position: int = 0
    sizes: Counter[int] = field(default_factory=Counter)
    models: Counter[str] = field(default_factory=Counter)
    modes: Counter[str] = field(default_factory=Counter)
    turns: int = 0


@register
class VelodynePcapReader(Reader, PacketSource):
    """Velodyne packets in a `.pcap` / `.pcapng` capture (VeloView, tcpdump, Wireshark).

    The topics are the UDP destination ports (`udp:2368`); a port carrying Velodyne data packets
    is a point-cloud topic, so one data port is read by itself, and `--topic udp:2369` picks one
    of several. Position packets (port 8308) and other traffic are listed and skipped.
    """

    format_name = "velodyne-pcap"
    description = "Velodyne packet capture (.pcap / .pcapng: VeloView, tcpdump), decoded by velodyne-decoder"
    takes_sensor = True
    _SNIFF_PACKETS = 400

    def __init__(self, path: Path, *, topic: str | None = None, sensor: str | None = None) -> None:
        super().__init__(path, topic=topic)
        self.sensor = sensor
        if sensor is not None:
            sensor_model(sensor)  # an unknown name fails now, not after a pass over the file
        self._survey: dict[int, _PortSurvey] | None = None
        self._truncated: str | None = None
        self.packet_stats = None

    @classmethod
    def sniff(cls, path: Path) -> bool:
        """A packet capture with Velodyne data packets among its first UDP datagrams; or one with
        neither Ouster metadata beside it nor Ouster's ports (7502/7503) in it, so that it is
        refused with what it holds rather than for a missing Ouster json."""
        from rrtrack.io import pcap

        if not path.is_file() or not pcap.sniff_pcap(path):
            return False
        ouster_ports = False
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                for k, packet in enumerate(pcap.read_udp(path)):
                    if is_data_packet(packet.payload):
                        return True
                    ouster_ports |= packet.dst_port in _OUSTER_PORTS
                    if k >= cls._SNIFF_PACKETS:
                        break
            except RrtrackError:
                return False
        if ouster_ports:
            return False
        from rrtrack.io.ouster import find_metadata

        try:
            find_metadata(path)
        except RrtrackError:
            return True
        return False

    def _read(self, port: int | None = None) -> Iterator[Any]:
        """The capture's UDP datagrams; a truncated capture ends the stream (noted, not warned)."""
        from rrtrack.io import pcap

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield from pcap.read_udp(self.path, dst_port=port)
        for w in caught:
            if issubclass(w.category, InputWarning) and "truncated" in str(w.message):
                self._truncated = str(w.message).removeprefix(f"{self.path}: ")
            else:
                warnings.warn(w.message, w.category, stacklevel=3)

    def survey(self) -> dict[int, _PortSurvey]:
        """One pass over the capture: datagrams per destination port, what they hold, turns."""
        if self._survey is not None:
            return self._survey
        ports: dict[int, _PortSurvey] = {}
        batchers: dict[int, ScanBatcher] = {}
        for packet in self._read():
            s = ports.setdefault(packet.dst_port, _PortSurvey())
            s.packets += 1
            s.sizes[len(packet.payload)] += 1
            if is_data_packet(packet.payload):
                s.data += 1
                model, mode = factory_bytes(packet.payload)
                s.models[model or f"0x{packet.payload[_PRODUCT_BYTE]:02x}"] += 1
                s.modes[mode or "unknown"] += 1
                scan = batchers.setdefault(packet.dst_port, ScanBatcher()).push(packet.stamp_ns, packet.payload)
                s.turns += scan is not None and scan.complete
            elif len(packet.payload) == POSITION_PACKET_BYTES:
                s.position += 1
        self._survey = ports
        return ports

    def _topics(self) -> list[TopicInfo]:
        topics = []
        for port, s in sorted(self.survey().items()):
            sizes = ", ".join(f"{n} B x{c}" for n, c in s.sizes.most_common(3))
            if s.data:
                model = "/".join(m.upper() for m, _ in s.models.most_common())
                mode = "+".join(m for m, _ in s.modes.most_common())
                extra = f" ({s.packets - s.data} other)" if s.packets > s.data else ""
                msgtype = f"Velodyne {model} data, {mode} returns, {s.data} packets{extra}"
                topics.append(TopicInfo(f"udp:{port}", msgtype, s.turns, True))
            elif s.position == s.packets:
                topics.append(TopicInfo(f"udp:{port}", f"Velodyne position packets, {s.packets} packets", s.packets, False,
                                        "GPS / IMU telemetry, not points: skipped"))
            else:
                topics.append(TopicInfo(f"udp:{port}", f"UDP ({sizes}), {s.packets} packets", s.packets, False,
                                        "not Velodyne data packets (1206-byte payloads): skipped"))
        return topics

    def _choose(self, topics: list[TopicInfo]) -> TopicInfo:
        requested = self.requested_topic
        if requested is not None and _port_of(requested) is not None:
            requested = f"udp:{_port_of(requested)}"
        if not any(t.is_cloud for t in topics):
            found = "; ".join(f"port {t.name[4:]}: {t.msgtype}" for t in topics) or "no UDP datagrams"
            raise UnknownFormatError(
                self.path, "no Velodyne data packets in this capture",
                f"found {found}; Velodyne data are 1206-byte UDP payloads (port {DATA_PORT} by default); "
                "an Ouster capture is read with its metadata .json beside it")
        data = [t for t in topics if t.is_cloud]
        if requested is None and len(data) > 1 and any(t.name == f"udp:{DATA_PORT}" for t in data):
            requested = f"udp:{DATA_PORT}"  # the default data port wins over others
        name = choose_topic(topics, requested, where=self.path)
        return next(t for t in topics if t.name == name)

    def info(self) -> SourceInfo:
        """Ports and their packets, from one pass over the capture (nothing is decoded).

        Raises:
            UnknownFormatError: no Velodyne data packets on any port.
        """
        topics = self._topics()
        info = SourceInfo(path=Path(self.path), format=self.format_name, topics=topics)
        try:
            info.topic = self._choose(topics).name
        except TopicError as err:
            info.notes.append(err.what + (f" ({err.why})" if err.why else ""))
        if self._truncated:
            info.notes.append(self._truncated)
        return info

    def frames(self) -> Iterator[Frame]:
        """The chosen port's full turns as Frames, stamped with their last packet's capture time.

        Raises:
            UnknownFormatError: the capture holds no Velodyne data packets.
            TopicError: the requested port is missing or carries no data packets, or several
                ports do and none of them is 2368.
            EmptyInputError: the port's packets make no full turn.
        """
        chosen = self._choose(self._topics())
        port = _port_of(chosen.name)
        if chosen.count == 0:
            raise EmptyInputError(self.path, f"the data packets on UDP port {port} make no full turn",
                                  f"{chosen.msgtype}; a scan is one turn of the sensor")
        return self._stream(port)

    def _stream(self, port: int | None) -> Iterator[Frame]:
        decoder = ScanDecoder(self.sensor, where=f"{self.path}:udp:{port}")
        decoder.stats.port = port
        self.packet_stats = decoder.stats
        self._truncated = None
        packets = ((p.stamp_ns, p.payload) for p in self._read(port) if is_data_packet(p.payload))
        count = 0
        for frame in frames_from_packets(packets, decoder):
            count += 1
            yield frame
        if self._truncated:
            warnings.warn(f"{self.path}: {self._truncated}; {count} full turn(s) decoded before the damage",
                          InputWarning, stacklevel=2)


# -------------------------------------------------------------------------------------- MCAP


def register_velodyne_types(typestore: Any) -> Any:
    """Add velodyne_msgs (VelodynePacket, VelodyneScan) to a rosbags typestore that lacks them."""
    from rosbags.typesys import get_types_from_msg

    if VELODYNE_SCAN not in typestore.types:
        types: dict[str, Any] = {}
        for name, text in VELODYNE_MSG_DEFS.items():
            types.update(get_types_from_msg(text, name))
        typestore.register(types)
    return typestore


def packets_of_scan(message: Any) -> list[tuple[int, bytes]]:
    """The `(stamp_ns, payload)` packets of a deserialised VelodyneScan (rosbags or mcap_ros2)."""
    out = []
    for packet in message.packets:
        stamp = packet.stamp
        sec = getattr(stamp, "sec", None)
        nsec = getattr(stamp, "nanosec", getattr(stamp, "nsec", 0))
        data = packet.data
        payload = data.tobytes() if hasattr(data, "tobytes") else bytes(data)
        out.append((int(sec) * 1_000_000_000 + int(nsec), payload))
    return out


def frame_of_packets(packets: list[tuple[int, bytes]], message: Any, decoder: ScanDecoder, *, index: int, where: str) -> Frame:
    """A VelodyneScan message (its `packets_of_scan`) as one Frame: the driver's turn, stamped
    with its last packet, in the message header's frame.

    Raises:
        CorruptInputError: the message holds no packets or packets that are not Velodyne data.
    """
    if not packets:
        raise CorruptInputError(where, "VelodyneScan message holds no packets")
    bad = next((k for k, (_, p) in enumerate(packets) if not is_data_packet(p)), None)
    if bad is not None:
        raise CorruptInputError(where, f"packet {bad} of the VelodyneScan is not a Velodyne data packet",
                                f"{len(packets[bad][1])} bytes, first bytes {packets[bad][1][:4].hex()}")
    frame_id = str(getattr(message.header, "frame_id", "") or FRAME_ID)
    return decoder.decode(packets, index=index, frame_id=frame_id)


class ScanLossCounter:
    """Lost packets across a sequence of VelodyneScan messages (azimuth gaps, `ScanBatcher`'s rule)."""

    def __init__(self) -> None:
        self._batcher = ScanBatcher(cut_angle_deg=0.0, max_gap_s=1e9)

    def add(self, packets: Iterable[tuple[int, bytes]]) -> int:
        for stamp_ns, payload in packets:
            self._batcher.push(stamp_ns, payload)
        return self._batcher.packets_lost


@register
class VelodyneMcapReader(Reader, PacketSource):
    """An MCAP file whose lidar topics are `velodyne_msgs/msg/VelodyneScan` (CDR or ROS 1)."""

    format_name = "velodyne-mcap"
    description = "MCAP with velodyne_msgs/VelodyneScan packets (CDR or ROS 1), decoded by velodyne-decoder"
    takes_sensor = True

    def __init__(self, path: Path, *, topic: str | None = None, sensor: str | None = None) -> None:
        super().__init__(path, topic=topic)
        self.sensor = sensor
        if sensor is not None:
            sensor_model(sensor)
        self.packet_stats = None

    #: Messages a sniff streams through, at most, when the file has no summary.
    _SNIFF_MESSAGES = 50

    @staticmethod
    def _channels(path: Path, *, limit: int | None = None) -> list[tuple[str, str, str, int | None]]:
        """(topic, schema name, message encoding, message count or None) of every channel.

        From the summary when the file has one; otherwise from a streaming pass over the
        messages (up to `limit` of them: then the counts are None), which stops at damage.
        """
        from mcap.reader import NonSeekingReader, SeekingReader

        with path.open("rb") as f:
            try:
                summary = SeekingReader(f).get_summary()
            except Exception:  # no or damaged summary: the streaming pass below reads what is there
                summary = None
            if summary is not None and summary.channels:
                counts = summary.statistics.channel_message_counts if summary.statistics is not None else None
                if counts is not None or limit is not None:
                    return [(c.topic, summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "",
                             c.message_encoding, None if counts is None else counts.get(cid, 0))
                            for cid, c in sorted(summary.channels.items())]
            f.seek(0)
            seen: dict[int, tuple[str, str, str]] = {}
            tally: Counter[int] = Counter()
            complete = True
            try:
                for k, (schema, channel, _) in enumerate(NonSeekingReader(f, record_size_limit=1 << 30).iter_messages(log_time_order=False)):
                    if limit is not None and k >= limit:
                        complete = False
                        break
                    seen.setdefault(channel.id, (channel.topic, schema.name if schema else "", channel.message_encoding))
                    tally[channel.id] += 1
            except Exception:  # damage: the channels and messages before it (frames() warns)
                pass
            return [(*seen[c], tally[c] if complete else None) for c in sorted(seen)]

    @classmethod
    def sniff(cls, path: Path) -> bool:
        """An MCAP file with VelodyneScan channels and no point-cloud channel."""
        from rrtrack.io.mcap import FOXGLOVE_CLOUD_SCHEMA, MAGIC, ROS_CLOUD_SCHEMAS

        if not path.is_file():
            return False
        with path.open("rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                return False
        channels = cls._channels(path, limit=cls._SNIFF_MESSAGES)
        clouds = ROS_CLOUD_SCHEMAS | {FOXGLOVE_CLOUD_SCHEMA}
        return any(s in VELODYNE_SCAN_TYPES for _, s, _, _ in channels) and not any(s in clouds for _, s, _, _ in channels)

    def _topics(self) -> list[TopicInfo]:
        from rrtrack.io.rosbag import topic_note

        counts: Counter[str] = Counter()
        types: dict[str, str] = {}
        for topic, schema, _, count in self._channels(self.path):
            types[topic] = schema
            counts[topic] += count or 0
        return [TopicInfo(t, types[t], counts[t], types[t] in VELODYNE_SCAN_TYPES,
                          "" if types[t] in VELODYNE_SCAN_TYPES else topic_note(types[t])) for t in sorted(types)]

    def info(self) -> SourceInfo:
        """Topics and message counts from the summary (or a streaming pass when it has none)."""
        topics = self._topics()
        info = SourceInfo(path=Path(self.path), format=self.format_name, topics=topics)
        try:
            info.topic = choose_topic(topics, self.requested_topic, where=self.path)
        except TopicError as err:
            info.notes.append(err.what + (f" ({err.why})" if err.why else ""))
        return info

    def frames(self) -> Iterator[Frame]:
        """Every VelodyneScan message of the chosen topic as one Frame, in log-time order.

        Raises:
            TopicError: no VelodyneScan topic, several and none requested, or the requested one
                is missing or not VelodyneScan.
            EmptyInputError: the topic has no messages.
        """
        topics = self._topics()
        topic = choose_topic(topics, self.requested_topic, where=self.path)
        if next(t.count for t in topics if t.name == topic) == 0:
            raise EmptyInputError(self.path, f"topic {topic!r} has no messages")
        return self._stream(topic)

    def _stream(self, topic: str) -> Iterator[Frame]:
        from mcap.reader import NonSeekingReader, SeekingReader
        from rosbags.typesys import Stores, get_typestore

        decoder = ScanDecoder(self.sensor, where=f"{self.path}:{topic}")
        self.packet_stats = decoder.stats
        losses = ScanLossCounter()
        stores: dict[str, Any] = {}
        index = 0
        damage: str | None = None
        with self.path.open("rb") as f:
            try:
                summary = SeekingReader(f).get_summary()
            except Exception:
                summary = None
            f.seek(0)
            reader = SeekingReader(f, record_size_limit=1 << 30) if summary is not None else NonSeekingReader(f, record_size_limit=1 << 30)
            messages = reader.iter_messages(topics=[topic], log_time_order=summary is not None)
            while True:
                where = f"{self.path}:{topic}#{index}"
                try:
                    item = next(messages, None)
                except Exception as err:  # damaged chunk or record
                    damage = f"{type(err).__name__}: {' '.join(str(err).split())}"
                    break
                if item is None:
                    break
                _, channel, message = item
                encoding = channel.message_encoding
                if encoding not in stores:
                    if encoding not in ("cdr", "ros1"):
                        raise CorruptInputError(where, f"VelodyneScan in {encoding!r} encoding", "rrtrack reads cdr and ros1")
                    stores[encoding] = register_velodyne_types(
                        get_typestore(Stores.ROS2_HUMBLE if encoding == "cdr" else Stores.ROS1_NOETIC))
                store = stores[encoding]
                try:
                    if encoding == "cdr":
                        scan = store.deserialize_cdr(message.data, VELODYNE_SCAN)
                    else:
                        scan = store.deserialize_ros1(message.data, VELODYNE_SCAN)
                except Exception as err:
                    raise CorruptInputError(where, "cannot deserialise the VelodyneScan message", " ".join(str(err).split())) from err
                packets = packets_of_scan(scan)
                frame = frame_of_packets(packets, scan, decoder, index=index, where=where)
                decoder.stats.packets_lost = losses.add(packets)
                yield frame
                index += 1
        if damage is not None:
            if index == 0:
                raise CorruptInputError(self.path, "cannot read the first VelodyneScan message", damage)
            warnings.warn(f"{self.path}: file is damaged ({damage}); recovered {index} frame(s) on {topic} before the damage",
                          InputWarning, stacklevel=2)
