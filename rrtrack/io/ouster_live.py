"""Live Ouster lidar as a source: `ouster://HOSTNAME[:LIDAR_PORT]`, a sensor or a packet replayer.

Two ways in, one way out:

* **Without metadata** (`meta=None`) it is ouster-sdk's live client, `sensor.SensorPacketSource(HOSTNAME,
  lidar_port=...)`: the SDK configures the sensor over HTTP (udp_dest set to this machine, the
  lidar port if one is given, operating mode NORMAL), fetches its metadata and listens on the
  lidar and IMU ports it configured.
* **With a metadata json** (`meta=`) no sensor is contacted: rrtrack binds its own UDP socket on
  HOSTNAME:LIDAR_PORT (127.0.0.1 for a replayer on this machine, 0.0.0.0 for a sensor sending
  here) and reads datagrams from any sender. Its own socket rather than the SDK's (which can do
  this too, `receiver="sdk"`: SensorPacketSource with `sensor_info=` makes no HTTP call, read in
  ouster-sdk 1.0.1 `sensor_packet_source.cpp: calculate_sensors`) because the SDK binds every
  interface, accepts packets only from HOSTNAME's address and drops datagrams of a wrong size
  without a word, so junk could not be counted.

Either way every lidar packet is checked against the metadata (`Packet.validate`: size, and the
init_id / serial of non-legacy profiles), batched by the SDK's own `core.FrameBatcher` into a
`LidarFrame` and decoded by the file reader's `_ScanDecoder`, so a replayed capture gives the
frames `OusterReader` gives for the same capture.

A receiving thread reads packets; complete scans go through a bounded queue to `frames()`. When
the consumer falls behind, the oldest queued *whole* scan is dropped (`dropped_scans`), so memory
and latency stay flat and no half scan is ever handed on. Frame `index` counts every scan the
receiver completed, so a dropped scan leaves a gap in the indices.

Counters (read them from any thread): `dropped_scans`, `lost_packets` (lidar packets missing
from scans, counted from the columns never measured, plus whole scans the frame ids skip),
`incomplete_scans`, `junk_packets` (datagrams that are no lidar or IMU packet of this sensor),
`stale_packets` (packets of a scan already delivered, which FrameBatcher drops: late ones, or a
capture replayed a second time without a new sensor start), `lidar_packets`, `scans_received`; `received_ns[index]` is the `time.monotonic_ns()` at which the
scan's last packet arrived (the runner pops it to measure latency; at most
`RECEIVED_NS_KEPT` entries are kept).
"""

from __future__ import annotations

import errno
import json
import socket
import threading
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np

from rrtrack.errors import (
    ConfigError,
    CorruptInputError,
    InputNotFoundError,
    MissingDependencyError,
    RrtrackError,
)
from rrtrack.io.ouster import (
    _COLUMN_VALID_BIT,
    _INSTALL_HINT,
    _enum_name,
    _intensity_field,
    _one_line,
    _ScanDecoder,
    _topic_names,
)
from rrtrack.io.registry import SourceInfo, TopicInfo, choose_topic
from rrtrack.types import Frame

SCHEME = "ouster://"
#: The lidar port an Ouster sends to out of the box (sensor manual, `udp_port_lidar`).
DEFAULT_LIDAR_PORT = 7502
#: Entries of `received_ns` kept when nobody pops them (about 100 s at 10 Hz).
RECEIVED_NS_KEPT = 1024
# How long a blocked receive or queue wait lasts before it looks at the stop flag again: the
# bound on how long `stop()` takes to end `frames()` and the receiving thread.
_POLL_S = 0.05
# Asked for, the kernel caps it at net.core.rmem_max: 4 MiB is ~0.8 s of a 1024x10 OS1-32.
_RCVBUF_BYTES = 4 * 1024 * 1024
# A frame-id jump larger than this is a restart or a resync, not lost scans (100 s at 20 Hz).
_MAX_SCAN_GAP = 2000

Receiver = Literal["socket", "sdk"]


def parse_url(url: str) -> tuple[str, int | None]:
    """HOSTNAME and LIDAR_PORT (None when not given) of `ouster://HOSTNAME[:LIDAR_PORT]`.

    IPv6 addresses go in brackets: `ouster://[::1]:7502`.

    Raises:
        ConfigError: not an `ouster://` URL, no hostname, or a port outside 1-65535.
    """
    hint = "expected ouster://HOSTNAME or ouster://HOSTNAME:LIDAR_PORT (e.g. ouster://os-122201000998.local, ouster://127.0.0.1:7502)"
    if not url.startswith(SCHEME):
        raise ConfigError(url, "not an ouster:// address", hint)
    rest = url[len(SCHEME):].rstrip("/")
    if rest.startswith("["):
        host, sep, tail = rest[1:].partition("]")
        if not sep or (tail and not tail.startswith(":")):
            raise ConfigError(url, "unbalanced [ ] around an IPv6 address", hint)
        port_text = tail[1:] if tail else None
    elif rest.count(":") == 1:
        host, port_text = rest.split(":")
    else:
        host, port_text = rest, None
    if not host or "/" in host:
        raise ConfigError(url, "no sensor hostname", hint)
    if port_text is None:
        return host, None
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise ConfigError(url, f"lidar port {port_text!r} is not a number in 1-65535", hint)
    return host, int(port_text)


def _import_sdk(where: str) -> tuple[Any, Any, str]:
    """`ouster.sdk.core`, `ouster.sdk.sensor` and the SDK's version."""
    try:
        import ouster.sdk as sdk
        from ouster.sdk import core, sensor
    except ImportError as exc:
        raise MissingDependencyError(where, "a live Ouster source needs ouster-sdk", _INSTALL_HINT) from exc
    missing = [n for n in ("FrameBatcher", "LidarFrame", "LidarPacket", "PacketFormat", "XYZLut") if not hasattr(core, n)]
    missing += [n for n in ("SensorPacketSource",) if not hasattr(sensor, n)]
    version = str(getattr(sdk, "__version__", "unknown"))
    if missing:
        raise MissingDependencyError(where, f"ouster-sdk {version} lacks {', '.join(missing)}",
                                     f"the live source is written against ouster-sdk 1.0: {_INSTALL_HINT}")
    return core, sensor, version


def load_metadata(meta: str | Path, core: Any) -> Any:
    """The `SensorInfo` of a metadata json (as written by the sensor, ouster-cli or a recorder).

    Raises:
        InputNotFoundError: the file does not exist.
        CorruptInputError: unreadable, not JSON, or ouster-sdk rejects it.
    """
    path = Path(meta)
    hint = "give the metadata json the sensor (or ouster-cli) wrote for the packets it sends"
    if not path.is_file():
        raise InputNotFoundError(path, "no such metadata file")
    try:
        text = path.read_text(encoding="utf-8")
        json.loads(text)
    except json.JSONDecodeError as exc:
        raise CorruptInputError(path, f"metadata is not valid JSON (line {exc.lineno}: {exc.msg})", hint) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise CorruptInputError(path, f"metadata cannot be read: {exc}", hint) from exc
    parsed, issues = core.parse_and_validate_metadata(text)
    critical = [" ".join(str(e).split()) for e in getattr(issues, "critical", [])]
    if parsed is None or critical:
        raise CorruptInputError(path, f"ouster-sdk rejects the metadata: {'; '.join(critical[:3]) or 'unparseable'}", hint)
    return parsed


class _ScanQueue:
    """Complete scans from the receiving thread to `frames()`; full means the oldest is dropped."""

    def __init__(self, maxlen: int) -> None:
        self._items: deque[Any] = deque()
        self._maxlen = maxlen
        self._cond = threading.Condition()
        self._closed = False

    def put(self, item: Any) -> bool:
        """Queue one scan; True when the oldest queued scan was dropped to make room."""
        with self._cond:
            dropped = len(self._items) >= self._maxlen
            if dropped:
                self._items.popleft()
            self._items.append(item)
            self._cond.notify()
            return dropped

    def get(self, timeout_s: float) -> Any | None:
        """The oldest scan, or None after `timeout_s` or once closed."""
        with self._cond:
            if not self._items and not self._closed:
                self._cond.wait(timeout_s)
            return self._items.popleft() if self._items and not self._closed else None

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._items.clear()
            self._cond.notify_all()


class _SocketPackets:
    """Datagrams of rrtrack's own UDP socket, typed by their size against the metadata's format."""

    def __init__(self, sock: socket.socket, pf: Any, core: Any) -> None:
        self.sock = sock
        self.pf = pf
        self.lidar = core.LidarPacket(pf)  # reused: FrameBatcher copies what it keeps
        self.imu = core.ImuPacket(pf)
        self._buf = bytearray(65536)
        self._view = np.frombuffer(self._buf, np.uint8)
        self.non_legacy = _enum_name(pf.udp_profile_lidar) != "LEGACY"

    def get(self) -> tuple[Any, int] | Literal["junk"] | None:
        """(packet, monotonic receive ns), "junk", or None when nothing came within the poll time."""
        try:
            n = self.sock.recv_into(self._buf)
        except TimeoutError:
            return None
        received_ns = time.monotonic_ns()
        if n == self.pf.lidar_packet_size and (not self.non_legacy or self.pf.packet_type(self._view[:n]) == 1):
            self.lidar.buf[:] = self._view[:n]
            return self.lidar, received_ns
        if n == self.pf.imu_packet_size:
            self.imu.buf[:] = self._view[:n]
            return self.imu, received_ns
        return "junk"

    def close(self) -> None:
        self.sock.close()


class _SdkPackets:
    """Packets of ouster-sdk's `SensorPacketSource` (the SDK drops wrong-sized datagrams itself)."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def get(self) -> tuple[Any, int] | Literal["junk"] | None:
        event = self.client.get_packet(_POLL_S)  # releases the GIL while it waits
        if _enum_name(event.type) != "Packet":
            return None
        return event.packet(), time.monotonic_ns()  # the SDK's own buffer: batched before the next get

    def close(self) -> None:
        self.client.close()


class OusterLiveSource:
    """A live Ouster sensor (or a replayer of its packets) as a reader-like source of `Frame`s.

    Frames are made as `OusterReader` makes them from a pcap (sensor frame "os_sensor",
    destaggered `row`/`col`, SIGNAL or REFLECTIVITY as intensity, column timestamps on the
    sensor clock). `info()` opens the receiver (so a port in use or an unreachable sensor fails
    before a run starts), `frames()` yields until `stop()`; `close()` (or leaving `with`) frees
    the socket.

    Args:
        url: `ouster://HOSTNAME[:LIDAR_PORT]`.
        meta: the sensor's metadata json: listen on HOSTNAME:LIDAR_PORT without contacting any
            sensor (LIDAR_PORT defaults to the json's `udp_port_lidar`, else 7502). None: ouster-sdk's
            live client configures the sensor HOSTNAME (LIDAR_PORT, when given, is set on it).
        queue_scans: complete scans held for a consumer that falls behind (>= 1).
        receiver: "socket" (rrtrack's own socket; needs `meta`) or "sdk" (ouster-sdk's
            SensorPacketSource, with `meta` as `sensor_info=`: no HTTP, binds every interface,
            accepts only packets from HOSTNAME's address). Default: "socket" with meta, else "sdk".
        config_timeout_s: how long the SDK may take to configure the sensor (no-meta only).
        idle_timeout_s: end `frames()` with an error after this long without a lidar packet
            (None: wait until `stop()`).
    """

    format_name: ClassVar[str] = "ouster-live"
    description: ClassVar[str] = "live Ouster sensor or replayer: ouster://HOSTNAME[:LIDAR_PORT] (needs ouster-sdk)"
    live: ClassVar[bool] = True
    # Sockets and a receiving thread: never decoded in a forked process.
    fork_safe: ClassVar[bool] = False

    def __init__(self, url: str, *, meta: str | Path | None = None, topic: str | None = None, queue_scans: int = 2,
                 receiver: Receiver | None = None, config_timeout_s: float = 45.0,
                 idle_timeout_s: float | None = None) -> None:
        self.url = url
        self.host, self.requested_port = parse_url(url)
        self.meta = Path(meta) if meta is not None else None
        self.requested_topic = topic
        if queue_scans < 1:
            raise ConfigError("queue_scans", f"must be >= 1, not {queue_scans}")
        self.queue_scans = queue_scans
        self.receiver: Receiver = receiver or ("socket" if meta is not None else "sdk")
        if self.receiver not in ("socket", "sdk"):
            raise ConfigError("receiver", f"must be 'socket' or 'sdk', not {self.receiver!r}")
        if self.receiver == "socket" and meta is None:
            raise ConfigError(url, "listening without contacting the sensor needs its metadata json",
                              "give --meta FILE.json, or drop it to let ouster-sdk configure the sensor")
        self.config_timeout_s = config_timeout_s
        self.idle_timeout_s = idle_timeout_s
        self.lidar_port: int | None = None
        self.dropped_scans = 0
        self.lost_packets = 0
        self.incomplete_scans = 0
        self.junk_packets = 0
        self.lidar_packets = 0
        self.stale_packets = 0
        self.scans_received = 0
        self.received_ns: dict[int, int] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._packets: _SocketPackets | _SdkPackets | None = None
        self._sensor_info: Any = None
        self._sdk: tuple[Any, Any, str] | None = None
        self._queue = _ScanQueue(queue_scans)
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    # ------------------------------------------------------------------------------ lifecycle

    def open(self) -> None:
        """Bind the socket (or start the SDK's client) and learn the sensor; idempotent.

        Raises:
            MissingDependencyError: ouster-sdk is not installed.
            InputNotFoundError, CorruptInputError: `meta` is missing or not Ouster metadata.
            ConfigError: the port is in use, or HOSTNAME is no local address to listen on.
            InputNotFoundError: (no meta) the sensor cannot be reached or configured.
        """
        with self._lock:
            if self._packets is not None or (self._stop.is_set() and self._sensor_info is not None):
                return  # open, or stopped for good after it was open: nothing more to bind
            self._sdk = _import_sdk(self.url)
            core, sensor, _ = self._sdk
            if self.meta is not None:
                info = load_metadata(self.meta, core)
                port = self.requested_port or info.config.udp_port_lidar or DEFAULT_LIDAR_PORT
                if self.receiver == "socket":
                    self._packets = _SocketPackets(self._bind(port), core.PacketFormat(info), core)
                else:
                    # The SDK opens both ports of the metadata (legacy jsons carry none); IMU
                    # packets are not used, so one port is enough.
                    info.config.udp_port_lidar = port
                    info.config.udp_port_imu = port
                    client = self._sdk_client(sensor, port=port, sensor_info=[info])
                    self._packets = _SdkPackets(client)
            else:
                options: dict[str, Any] = {"config_timeout": float(self.config_timeout_s)}
                if self.requested_port is not None:
                    options["lidar_port"] = self.requested_port
                client = self._sdk_client(sensor, port=self.requested_port, **options)
                info = client.sensor_info[0]
                self._packets = _SdkPackets(client)
                port = int(info.config.udp_port_lidar or 0)
            self._sensor_info = info
            self.lidar_port = int(port)

    def _bind(self, port: int) -> socket.socket:
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            # No SO_REUSEADDR / SO_REUSEPORT: a second listener would silently share the packets.
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF_BYTES)
            except OSError:
                pass  # the default buffer still works, it just overflows sooner
            sock.bind((self.host, port))
            sock.settimeout(_POLL_S)
        except OSError as exc:
            sock.close()
            raise self._bind_error(port, exc) from exc
        return sock

    def _bind_error(self, port: int, exc: OSError) -> RrtrackError:
        where = f"{self.url} (UDP {self.host}:{port})"
        if exc.errno == errno.EADDRINUSE:
            return ConfigError(where, f"UDP port {port} is already in use",
                               "another program listens there (another rrtrack run, ouster-cli, a ROS driver): "
                               "stop it, or listen on another port with ouster://HOST:PORT")
        if exc.errno in (errno.EADDRNOTAVAIL, errno.EAFNOSUPPORT) or isinstance(exc, socket.gaierror):
            return ConfigError(where, f"cannot listen on {self.host}: {exc.strerror or exc}",
                               "with --meta, HOSTNAME is the local address to listen on: 127.0.0.1 for a replayer "
                               "on this machine, 0.0.0.0 for a sensor sending to this machine")
        if exc.errno == errno.EACCES:
            return ConfigError(where, f"not allowed to listen on UDP port {port}", "ports below 1024 need privileges")
        return ConfigError(where, f"cannot listen on UDP port {port}: {exc.strerror or exc}")

    def _sdk_client(self, sensor: Any, *, port: int | None, **options: Any) -> Any:
        try:
            # reuse_ports=False (the SDK's default, said here): a port in use fails instead of sharing.
            return sensor.SensorPacketSource(self.host, reuse_ports=False, **options)
        except Exception as exc:  # the SDK raises RuntimeError / ClientError / ValueError with a curl or socket message
            text = _one_line(exc)
            if "failed to obtain a UDP socket" in text:  # sensor_packet_source.cpp, when bind() fails
                raise ConfigError(f"{self.url} (UDP port {port or '?'})", f"ouster-sdk cannot listen: {text}",
                                  "another program may listen there: stop it, or choose another port with ouster://HOST:PORT") from exc
            if "sensor_info" in options:
                raise ConfigError(self.url, f"ouster-sdk cannot listen with this metadata: {text}") from exc
            raise InputNotFoundError(self.url, f"cannot reach or configure the Ouster sensor: {text}",
                                     "check the hostname, the network and that the sensor is powered; "
                                     "with no sensor, replay a capture and give its json with --meta") from exc

    def stop(self) -> None:
        """End `frames()` promptly (within about 0.05 s), from any thread; safe to call twice."""
        self._stop.set()
        self._queue.close()

    def close(self) -> None:
        """Stop, join the receiving thread and free the socket (or the SDK's client)."""
        self.stop()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join()
        with self._lock:
            if self._packets is not None:
                self._packets.close()
                self._packets = None

    def __enter__(self) -> OusterLiveSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -------------------------------------------------------------------------------- reader API

    def info(self) -> SourceInfo:
        """The sensor (from the metadata or the sensor itself) and where it is heard; opens the receiver."""
        self.open()
        info, version = self._sensor_info, self._sdk[2]  # type: ignore[index]  # set by open()
        name = _topic_names([info])[0]
        h, w = int(info.format.pixels_per_column), int(info.format.columns_per_frame)
        profile = _enum_name(info.format.udp_profile_lidar)
        how = (f"listening on UDP {self.host}:{self.lidar_port} with metadata {self.meta} (no sensor contacted)"
               if self.receiver == "socket" else
               f"ouster-sdk SensorPacketSource, lidar port {self.lidar_port}"
               + (f", metadata {self.meta} (no sensor contacted)" if self.meta else f", configured sensor {self.host}"))
        notes = [
            f"ouster-sdk {version}", how,
            f"{name}: firmware {info.fw_rev}, mode {_enum_name(info.config.lidar_mode)}, profile {profile}, "
            f"{h} beams x {w} columns",
            f"live: runs until stopped; at most {self.queue_scans} scan(s) queued, older whole scans dropped when behind",
        ]
        topic = TopicInfo(name=name, msgtype=f"ouster LidarScan {w}x{h} {profile} (live)", count=0, is_cloud=True,
                          note="live: the number of scans is not known in advance")
        chosen = choose_topic([topic], self.requested_topic, where=self.url)
        return SourceInfo(path=Path(self.url), format=self.format_name, topics=[topic], topic=chosen, notes=notes)

    def frames(self) -> Iterator[Frame]:
        """Scans as they come, until `stop()` (or `idle_timeout_s` without packets).

        Raises:
            the errors of `open()`; CorruptInputError when the packets do not fit the metadata
            (raised from the iteration).
        """
        if self._stop.is_set():
            return iter(())  # stopped before it began: bind nothing
        self.open()
        with self._lock:
            if self._stop.is_set():
                return iter(())
            if self._thread is not None:
                raise RuntimeError(f"{self.url}: frames() can be iterated once per live source")
            self._thread = threading.Thread(target=self._receive, name=f"rrtrack {self.url}", daemon=True)
            self._thread.start()
        return self._stream()

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def _stream(self) -> Iterator[Frame]:
        core = self._sdk[0]  # type: ignore[index]
        decoder = _ScanDecoder(self._sensor_info, core, where=self.url)  # type: ignore[arg-type]  # where is only printed
        intensity_field: str | None = None
        first = True
        try:
            while not self._stop.is_set():
                item = self._queue.get(_POLL_S)
                if item is None:
                    continue
                index, scan, received_ns = item
                if first:
                    intensity_field, first = _intensity_field(scan.fields), False
                frame = decoder.decode(scan, index=index, intensity_field=intensity_field)
                if frame is None:
                    continue
                self.received_ns[index] = received_ns
                while len(self.received_ns) > RECEIVED_NS_KEPT:
                    del self.received_ns[next(iter(self.received_ns))]
                yield frame
            if self._error is not None:
                raise self._error
        finally:
            self.close()

    # ------------------------------------------------------------------------ receiving thread

    def _receive(self) -> None:
        try:
            self._receive_loop()
        except RrtrackError as exc:
            self._error = exc
        except Exception as exc:  # the batcher rejects packets that contradict the metadata
            self._error = CorruptInputError(self.url, f"packets do not fit the metadata: {_one_line(exc)}")
        finally:
            if self._error is not None:
                self._stop.set()
                self._queue.close()

    def _receive_loop(self) -> None:
        core = self._sdk[0]  # type: ignore[index]
        info, packets = self._sensor_info, self._packets
        assert packets is not None
        pf = core.PacketFormat(info)
        fields = core.get_field_types(info)
        batcher = core.FrameBatcher(info)
        scan = core.LidarFrame(info, fields)
        start, end = (int(c) for c in info.format.column_window)
        width = int(info.format.columns_per_frame)
        window_columns = end - start + 1 if start <= end else width - start + end + 1
        columns_per_packet = int(pf.columns_per_packet)
        max_frame_id = int(pf.max_frame_id)
        last_ns_of: dict[int, int] = {}  # frame id -> monotonic ns of its latest packet
        last_frame_id: int | None = None
        latest_frame_id = -1
        ok = core.PacketValidationFailure.NONE
        idle_since = time.monotonic()
        while not self._stop.is_set():
            got = packets.get()
            if got is None:
                if self.idle_timeout_s is not None and time.monotonic() - idle_since > self.idle_timeout_s:
                    raise InputNotFoundError(self.url, f"no lidar packet for {self.idle_timeout_s:g} s on UDP port {self.lidar_port}",
                                             "is the sensor (or replayer) sending to this machine and port?")
                continue
            if isinstance(got, str):  # "junk"
                self.junk_packets += 1
                continue
            packet, received_ns = got
            if packet.validate(info, pf) != ok:  # size, or init_id / serial of another sensor
                self.junk_packets += 1
                continue
            if _enum_name(packet.type) == "Lidar":
                self.lidar_packets += 1
                idle_since = time.monotonic()
                latest_frame_id = int(pf.frame_id(packet.buf))
                last_ns_of[latest_frame_id] = received_ns
            # FrameBatcher counts a packet as arrived by its host timestamp being non-zero.
            packet.host_timestamp = time.time_ns()
            done = batcher.batch(packet, scan)
            self.stale_packets = int(batcher.dropped_packets())
            if not done:
                continue
            frame_id = int(scan.frame_id)
            done_ns = last_ns_of.pop(frame_id, received_ns)
            for stale in [f for f in last_ns_of if f != latest_frame_id]:  # keep the next scan's, if it began
                del last_ns_of[stale]
            measured = int(np.count_nonzero(np.asarray(scan.status) & _COLUMN_VALID_BIT))
            missing_packets = -(-max(0, window_columns - measured) // columns_per_packet)
            if last_frame_id is not None:
                gap = (frame_id - last_frame_id) % (max_frame_id + 1)
                if 1 < gap <= _MAX_SCAN_GAP:  # whole scans the sensor sent and none of whose packets came
                    missing_packets += (gap - 1) * -(-window_columns // columns_per_packet)
            last_frame_id = frame_id
            self.lost_packets += missing_packets
            self.incomplete_scans += measured < window_columns
            index = self.scans_received
            self.scans_received += 1
            if self._queue.put((index, scan, done_ns)):
                self.dropped_scans += 1
            scan = core.LidarFrame(info, fields)
