"""Velodyne packets over UDP: a live source (`udp://[HOST]:PORT`) and a capture replayer.

Live source: `VelodyneUdpSource` binds a UDP socket (127.0.0.1:2368 unless told otherwise; a
sensor that broadcasts is heard on `udp://0.0.0.0:2368`), receives on its own thread, cuts the
packet stream into whole turns and decodes them exactly as the capture reader does
(`rrtrack.io.velodyne`: `ScanBatcher` cut at azimuth 0, `ScanDecoder` on velodyne-decoder),
and hands the turns to the consumer through a bounded queue (decoded on the consumer's side).
The queue is bounded in seconds: when the consumer falls behind, a turn that has waited longer
than `queue_s` (1 s) is dropped whole and counted, and so is the oldest when `queue_scans` (64)
wait at once: memory and latency stay flat, and a frame is never made of half a turn. A bound in
seconds rather than in a couple of scans lets a hiccup of the consumer pass without a loss (the
first scan of a run loads the numba cache: 0.2-0.6 s on a 2-core machine, up to six VLP-16
turns). A frame's `index` is the turn's position in the stream, dropped turns included, so
dropped scans leave gaps in the indexes (the ground truth of a replayed simulation lines up by
index). Its `stamp_ns` is the host's arrival time of the turn's last packet (the ROS driver's
stamp); the monotonic arrival time is kept per frame for latency (`received_ns`).

Datagrams that are not Velodyne data packets (wrong size, no 0xFFEE block flags) are counted
and skipped; lost packets are counted from azimuth gaps (`ScanBatcher`).

Replayer: `send_capture` sends the UDP payloads of a capture to one address at their recorded
pace (or `rate` times it), for `rrtrack send`.
"""

from __future__ import annotations

import collections
import dataclasses
import errno
import ipaddress
import socket
import threading
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from rrtrack.errors import ConfigError, RrtrackError
from rrtrack.io.registry import Reader, SourceInfo, TopicInfo
from rrtrack.types import Frame

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 2368
URL_SCHEME = "udp://"
_DATAGRAM_BYTES = 65535
# About 4 s of VLP-16 packets: the kernel holds them while the receiver decodes a turn.
_RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024
_POLL_S = 0.05  # how often the receiver and the consumer look at the stop flag
#: Longest a turn waits for the consumer before it is dropped (`queue_s`).
DEFAULT_QUEUE_S = 1.0
#: Most turns waiting at once, whatever their age (`queue_scans`): about 6 MB of VLP-16 packets.
DEFAULT_QUEUE_SCANS = 64
#: Entries of `received_ns` kept when nobody pops them (about 7 min at 10 Hz).
RECEIVED_NS_KEPT = 4096


class _DeviceClock:
    """A data packet's own timestamp (µs past the hour, bytes 1200..1203) as a running ns count.

    The hour is unknown and irrelevant: the count starts in the hour of the first packet and
    steps an hour on when the timestamp falls back by more than half of one.
    """

    _HOUR_US = 3_600_000_000

    def __init__(self) -> None:
        self._hours = 0
        self._last_us: int | None = None

    def ns(self, payload: bytes) -> int:
        tod_us = int.from_bytes(payload[1200:1204], "little")
        if self._last_us is not None and tod_us < self._last_us - self._HOUR_US // 2:
            self._hours += 1
        self._last_us = tod_us
        return (self._hours * self._HOUR_US + tod_us) * 1000


class PortInUseError(RrtrackError):
    """The UDP port to listen on is taken by another program (or cannot be bound)."""


def parse_udp_url(url: str) -> tuple[str, int]:
    """(host, port) of `udp://[HOST][:PORT]`; host 127.0.0.1 and port 2368 when left out.

    Raises:
        ConfigError: not a udp:// address, or a bad port.
    """
    text = str(url)
    if not text.startswith(URL_SCHEME):
        raise ConfigError(text, "not a UDP source", "expected udp://[HOST][:PORT], e.g. udp://127.0.0.1:2368")
    rest = text[len(URL_SCHEME):].rstrip("/")
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        host, port_text = rest, ""
    host = host.strip("[]") or DEFAULT_HOST
    if not port_text:
        return host, DEFAULT_PORT
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(text, f"port {port_text!r} is not a number", "expected udp://[HOST][:PORT]") from None
    if not 0 <= port <= 65535:
        raise ConfigError(text, f"port {port} is outside 0..65535")
    return host, port


def is_udp_url(path: object) -> bool:
    """True for a `udp://` source address (given as a string: `Path` would fold the `//`)."""
    return isinstance(path, str) and path.startswith(URL_SCHEME)


@dataclass(frozen=True, slots=True)
class LiveCounters:
    """A snapshot of what a live source has seen so far (for summary.json).

    Attributes:
        packets: datagrams received on the port.
        data_packets: Velodyne data packets among them.
        junk_packets: datagrams that were not data packets (wrong size or no block flags).
        lost_packets: data packets missing, from gaps in the azimuth and in the packets' clock.
        scans_received: whole turns assembled (delivered or dropped).
        dropped_scans: whole turns dropped because the consumer's queue was full.
        partial_turns: turns dropped for not covering the circle (the first one, one cut by silence).
        frames: frames handed to the consumer.
    """

    packets: int
    data_packets: int
    junk_packets: int
    lost_packets: int
    scans_received: int
    dropped_scans: int
    partial_turns: int
    frames: int

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}  # type: ignore[attr-defined]


class VelodyneUdpSource(Reader):
    """Live Velodyne packets on a UDP port, as `Frame`s of whole turns.

    Use as a context manager (or call `close()`): the socket is bound when the source is made
    (a port in use fails there), the receiver thread starts with `frames()`, and `stop()` (from
    any thread or a signal handler) ends the iteration within about 0.05 s.

    The receiver thread only batches packets into turns; the turns wait, undecoded, in a queue
    bounded in time and count: each new turn first drops (`dropped_scans`) the waiting turns
    that arrived more than `queue_s` before it, and the oldest one when `queue_scans` wait, so
    memory and latency stay flat. The consumer's thread decodes the turn it takes.

    Args:
        url: `udp://[HOST][:PORT]` (127.0.0.1:2368 by default; port 0 picks a free port, see `port`).
        sensor: a Velodyne model name overriding the packets' factory bytes (`--sensor`).
        queue_scans: turns waiting for the consumer at most (>= 1).
        queue_s: a waiting turn is dropped once a turn arrives this much later (> 0; None: by
            count only). 1 s outlasts the first scan's cache load; a consumer that stays behind
            then works on turns about this old.
        idle_timeout_s: end the iteration after this long without a datagram (None: never).
        calibration: a calibration YAML for velodyne-decoder (None: the model's bundled one).

    Attributes:
        host, port: the address bound (`port` is the real one when 0 was asked for).
        packets, data_packets, junk_packets, lost_packets, scans_received, dropped_scans,
            partial_turns, frames_delivered: counters (see `LiveCounters`), readable from any thread.
        received_ns: frame index -> `time.monotonic_ns()` when the turn's last packet arrived
            (the caller pops it to measure latency; the last `RECEIVED_NS_KEPT` are kept).

    Raises:
        ConfigError: a bad address. PortInUseError: the port cannot be bound.
    """

    format_name = "velodyne-udp"
    description = "live Velodyne packets on a UDP port (udp://[HOST][:PORT]), decoded by velodyne-decoder"
    live: ClassVar[bool] = True
    fork_safe: ClassVar[bool] = False  # a socket and a thread: decode in this process
    takes_sensor: ClassVar[bool] = True

    def __init__(self, url: str = f"{URL_SCHEME}{DEFAULT_HOST}:{DEFAULT_PORT}", *, topic: str | None = None,
                 sensor: str | None = None, queue_scans: int = DEFAULT_QUEUE_SCANS,
                 queue_s: float | None = DEFAULT_QUEUE_S, idle_timeout_s: float | None = None,
                 calibration: str | Path | None = None) -> None:
        from rrtrack.io.velodyne import ScanBatcher, ScanDecoder

        self.url = str(url)
        super().__init__(Path(self.url), topic=topic)
        if queue_scans < 1:
            raise ConfigError("queue_scans", f"must be >= 1, not {queue_scans}")
        if queue_s is not None and not queue_s > 0:
            raise ConfigError("queue_s", f"must be > 0 s, not {queue_s}")
        self.host, port = parse_udp_url(self.url)
        self.sensor = sensor
        self.queue_scans = queue_scans
        self.queue_s = queue_s
        self.idle_timeout_s = idle_timeout_s
        self._decoder = ScanDecoder(sensor, calibration=calibration, where=self.url)
        self._batcher = ScanBatcher(cut_angle_deg=0.0)
        self._clock = _DeviceClock()
        # (index, packets, arrival monotonic ns, arrival wall ns), oldest first; guarded by _ready.
        self._waiting: collections.deque[tuple[int, list[tuple[int, bytes]], int, int]] = collections.deque()
        self._ready = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._last_datagram_ns = time.monotonic_ns()
        self.received_ns: dict[int, int] = {}
        self.packets = self.data_packets = self.junk_packets = 0
        self.scans_received = self.dropped_scans = self.partial_turns = self.frames_delivered = 0
        self._sock = self._bind(self.host, port)
        self.port = int(self._sock.getsockname()[1])

    def _bind(self, host: str, port: int) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            # No SO_REUSEADDR: on Linux it would let two UDP sockets share the port silently.
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RECEIVE_BUFFER_BYTES)
            sock.bind((host, port))
        except OSError as err:
            sock.close()
            where = f"{URL_SCHEME}{host}:{port}"
            if err.errno == errno.EADDRINUSE:
                raise PortInUseError(where, "UDP port already in use",
                                     "another program listens on it (a ROS driver, VeloView, another rrtrack): stop it "
                                     "or listen on another port") from None
            if isinstance(err, socket.gaierror) or err.errno == errno.EADDRNOTAVAIL:
                raise PortInUseError(where, "cannot listen on this address",
                                     f"{host} is not an address of this machine ({err.strerror}); udp://0.0.0.0:{port} "
                                     "listens on all of them") from None
            raise PortInUseError(where, "cannot listen on this UDP port", err.strerror or str(err)) from None
        sock.settimeout(_POLL_S)
        return sock

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return is_udp_url(path) if isinstance(path, str) else False

    # ---------------------------------------------------------------- the consumer's side

    def info(self) -> SourceInfo:
        """The address and what is known before any packet arrives (no frame count: live)."""
        topic = f"udp:{self.port}"
        kind = "Velodyne data packets (live" + (f", decoded as {self.sensor})" if self.sensor else ")")
        bound = (f"turns wait at most {self.queue_s:g} s (and {self.queue_scans} at once)" if self.queue_s is not None
                 else f"at most {self.queue_scans} turn(s) queued")
        notes = [f"listening on UDP {self.host}:{self.port}",
                 f"live: runs until stopped; {bound}, older whole turns dropped when behind"]
        return SourceInfo(path=self.path, format=self.format_name, notes=notes, topic=topic,
                          topics=[TopicInfo(topic, kind, 0, True, "live: the number of scans is not known in advance")])

    def frames(self) -> Iterator[Frame]:
        """Frames of whole turns as they arrive, until `stop()`, `close()` or the idle timeout.

        Raises:
            CorruptInputError: the packets name no model velodyne-decoder decodes (give `sensor`).
        """
        self.start()
        while not self._stop.is_set():
            item = self._take(_POLL_S)
            if item is None:
                if self._error is not None:
                    raise self._error
                if self._thread is not None and not self._thread.is_alive():
                    return
                continue
            index, packets, arrival_mono_ns, arrival_wall_ns = item
            frame = self._decoder.decode(packets, index=index)
            # Stamped with the last packet's arrival on this host (the ROS driver's stamp; point
            # times are relative to that packet, whichever clock stamps it).
            frame = dataclasses.replace(frame, stamp_ns=arrival_wall_ns)
            self.received_ns[index] = arrival_mono_ns
            if len(self.received_ns) > RECEIVED_NS_KEPT:
                for old in list(self.received_ns)[: len(self.received_ns) - RECEIVED_NS_KEPT]:
                    self.received_ns.pop(old, None)
            self.frames_delivered += 1
            yield frame
        if self._error is not None:
            raise self._error

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    @property
    def lost_packets(self) -> int:
        return self._batcher.packets_lost

    def counters(self) -> LiveCounters:
        """The counters now."""
        return LiveCounters(self.packets, self.data_packets, self.junk_packets, self.lost_packets, self.scans_received,
                            self.dropped_scans, self.partial_turns, self.frames_delivered)

    def start(self) -> None:
        """Start receiving (idempotent; `frames()` calls it)."""
        if self._thread is None and not self._stop.is_set():
            self._last_datagram_ns = time.monotonic_ns()
            self._thread = threading.Thread(target=self._receive, name=f"rrtrack {self.url}", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """End the iteration (safe from any thread or a signal handler, and twice)."""
        self._stop.set()

    def close(self) -> None:
        """Stop, join the receiver thread and close the socket."""
        self.stop()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)
        self._sock.close()

    def __enter__(self) -> VelodyneUdpSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- the receiver thread

    def _receive(self) -> None:
        from rrtrack.io.velodyne import is_data_packet

        buffer = bytearray(_DATAGRAM_BYTES)
        view = memoryview(buffer)
        try:
            while not self._stop.is_set():
                try:
                    size = self._sock.recv_into(buffer)
                except TimeoutError:
                    idle_ns = time.monotonic_ns() - self._last_datagram_ns
                    if self.idle_timeout_s is not None and idle_ns > self.idle_timeout_s * 1e9:
                        return
                    continue
                except OSError:
                    if self._stop.is_set():
                        return  # closed under us
                    raise
                arrival_mono = self._last_datagram_ns = time.monotonic_ns()
                arrival_wall = time.time_ns()
                self.packets += 1
                payload = bytes(view[:size])
                if not is_data_packet(payload):
                    self.junk_packets += 1
                    continue
                self.data_packets += 1
                # The batcher sees the sensor's own clock: gaps in it are packets lost, whatever
                # the delays of this thread or the network (arrival times bunch after a stall).
                scan = self._batcher.push(self._clock.ns(payload), payload)
                if scan is None:
                    continue
                if not scan.complete:  # the turn under way when listening began, or one cut short by silence
                    self.partial_turns += 1
                    continue
                self._offer((self.scans_received, scan.packets, arrival_mono, arrival_wall))
                self.scans_received += 1
        except BaseException as err:  # handed to the consumer, raised from frames()
            self._error = err

    def _offer(self, item: tuple[int, list[tuple[int, bytes]], int, int]) -> None:
        """Queue a turn; waiting turns older than `queue_s` before it, or the oldest of `queue_scans`, are dropped whole."""
        too_old_ns = item[2] - self.queue_s * 1e9 if self.queue_s is not None else None
        with self._ready:
            waiting = self._waiting
            while waiting and (len(waiting) >= self.queue_scans or (too_old_ns is not None and waiting[0][2] < too_old_ns)):
                waiting.popleft()
                self.dropped_scans += 1
            waiting.append(item)
            self._ready.notify()

    def _take(self, timeout_s: float) -> tuple[int, list[tuple[int, bytes]], int, int] | None:
        """The oldest waiting turn, or None after `timeout_s`."""
        with self._ready:
            if not self._waiting:
                self._ready.wait(timeout_s)
            return self._waiting.popleft() if self._waiting else None


# ------------------------------------------------------------------------------------ replayer


@dataclass(frozen=True, slots=True)
class SendReport:
    """What `send_capture` did.

    Attributes:
        packets: datagrams sent.
        bytes: payload bytes sent.
        duration_s: wall time from the first send to the last.
        capture_s: the capture time those packets spanned (all loops).
        port: the captured UDP destination port that was replayed.
    """

    packets: int
    bytes: int
    duration_s: float
    capture_s: float
    port: int

    @property
    def packets_per_s(self) -> float:
        return self.packets / self.duration_s if self.duration_s > 0 else float("inf")

    @property
    def pace(self) -> float:
        """Achieved speed relative to the recording (1.0: recorded pace)."""
        return self.capture_s / self.duration_s if self.duration_s > 0 else float("inf")


def parse_destination(text: str) -> tuple[str, int]:
    """(host, port) of `HOST:PORT` (an IPv4 address or a host name, and a port 1..65535).

    Raises:
        ConfigError: anything else.
    """
    host, sep, port_text = str(text).rpartition(":")
    if not sep or not host or not port_text:
        raise ConfigError("--to", f"{text!r} is not HOST:PORT", "e.g. --to 127.0.0.1:2368")
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError("--to", f"port {port_text!r} in {text!r} is not a number") from None
    if not 1 <= port <= 65535:
        raise ConfigError("--to", f"port {port} is outside 1..65535")
    try:
        ipaddress.IPv4Address(host)
    except ValueError:
        try:
            host = socket.gethostbyname(host)
        except OSError:
            raise ConfigError("--to", f"unknown host {host!r}", "give an IPv4 address or a resolvable host name") from None
    return host, port


def capture_port(path: str | Path, *, survey_packets: int = 2000) -> int:
    """The UDP destination port most of a capture's first datagrams go to (the sensor's data port).

    Raises:
        EmptyInputError: the capture holds no UDP datagram; the errors of `read_udp`.
    """
    from rrtrack.errors import EmptyInputError
    from rrtrack.io.pcap import read_udp

    counts: collections.Counter[int] = collections.Counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a truncated capture warns when it is sent
        for k, packet in enumerate(read_udp(path)):
            counts[packet.dst_port] += 1
            if k + 1 >= survey_packets:
                break
    if not counts:
        raise EmptyInputError(path, "no UDP datagrams in the capture")
    return counts.most_common(1)[0][0]


def send_capture(path: str | Path, host: str, port: int, *, rate: float = 1.0, loops: int = 1,
                 capture_port_: int | None = None, stop: threading.Event | None = None) -> SendReport:
    """Send a capture's UDP payloads to `host:port` at their recorded pace times `rate`.

    Only the datagrams the capture sent to one port are replayed (`capture_port_`, by default
    the port most of them go to: a Velodyne's data port rather than its position packets).
    The socket is an ordinary unicast one (no SO_BROADCAST: a broadcast address is refused by
    the system).

    Args:
        path: a pcap / pcapng file.
        host, port: the destination.
        rate: speed relative to the recording (2: twice as fast); `float("inf")` as fast as possible.
        loops: times to send the capture; each loop follows the previous one by one packet period.
        capture_port_: the captured destination port to replay.
        stop: set it to stop early.

    Raises:
        ConfigError: a rate or loop count that is not positive; a destination the socket refuses.
        The errors of `rrtrack.io.pcap.read_udp` (no such file, not a capture).
    """
    from rrtrack.io.pcap import read_udp

    if not rate > 0:
        raise ConfigError("--rate", f"rate {rate} is not positive")
    if loops < 1:
        raise ConfigError("--loop", f"{loops} loops", "send the capture at least once")
    wanted = capture_port(path) if capture_port_ is None else capture_port_
    sent = sent_bytes = 0
    first_send = last_send = None
    offset_ns = 0  # capture time of the loop's start, in the replayed timeline
    span_ns = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        start_mono = time.monotonic()
        for _ in range(loops):
            first_stamp = last_stamp = None
            step_ns = 0
            for packet in read_udp(path, dst_port=wanted):
                if stop is not None and stop.is_set():
                    break
                if first_stamp is None:
                    first_stamp = packet.stamp_ns
                elif last_stamp is not None:
                    step_ns = packet.stamp_ns - last_stamp
                last_stamp = packet.stamp_ns
                span_ns = offset_ns + (packet.stamp_ns - first_stamp)
                due = start_mono + span_ns * 1e-9 / rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                try:
                    sock.sendto(packet.payload, (host, port))
                except OSError as err:
                    raise ConfigError(f"{host}:{port}", "cannot send to this address", err.strerror or str(err)) from None
                now = time.monotonic()
                first_send = now if first_send is None else first_send
                last_send = now
                sent += 1
                sent_bytes += len(packet.payload)
            if first_stamp is None or (stop is not None and stop.is_set()):
                break
            offset_ns = span_ns + max(step_ns, 1)
    duration = (last_send - first_send) if first_send is not None and last_send is not None else 0.0
    return SendReport(sent, sent_bytes, duration, span_ns * 1e-9, wanted)
