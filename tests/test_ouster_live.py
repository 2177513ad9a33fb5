"""The live Ouster source on replayed captures: packets sent over loopback give the file reader's frames.

Every packet goes to 127.0.0.1 only, a few hundred per test at most; every socket is closed and
every thread joined before a test returns.
"""

from __future__ import annotations

import functools
import socket
import threading
import time
from collections.abc import Iterable, Iterator
from contextlib import closing, contextmanager
from pathlib import Path

import numpy as np
import pytest

from rrtrack.errors import ConfigError, CorruptInputError, InputNotFoundError, TopicError
from rrtrack.io.ouster import OusterReader
from rrtrack.io.ouster_live import DEFAULT_LIDAR_PORT, OusterLiveSource, parse_url
from rrtrack.types import Frame

from conftest import assert_same_frame, shared_data

LOOPBACK = "127.0.0.1"
CAPTURES = {
    # OS1-32 gen2, LEGACY profile, 1 scan of 64 packets; its flat json names no UDP ports.
    "os1-32": ("OS-1-32-G_v2.1.1_1024x10.pcap", "OS-1-32-G_v2.1.1_1024x10.json"),
    # OS1-128 low-bandwidth profile (init_id and serial in every packet), 3 scans of 64 packets.
    "os1-128-lb": ("OS-1-128_v2.3.0_1024x10_lb_n3.pcap", "OS-1-128_v2.3.0_1024x10.json"),
}
WATCHDOG_S = 5.0


@pytest.fixture
def sdk():
    return pytest.importorskip("ouster.sdk")


@functools.cache
def _capture(name: str) -> tuple[Path, Path, tuple[tuple[int, bytes], ...], tuple[Frame, ...]]:
    """pcap, json, the lidar-port datagrams (stamp_ns, payload) and the file reader's frames."""
    read_udp = pytest.importorskip("rrtrack.io.pcap").read_udp
    folder = shared_data("ouster-sdk-test-captures")
    pcap_name, json_name = CAPTURES[name]
    pcap = folder / pcap_name
    packets = tuple((p.stamp_ns, p.payload) for p in read_udp(pcap) if p.dst_port == DEFAULT_LIDAR_PORT)
    return pcap, folder / json_name, packets, tuple(OusterReader(pcap).frames())


def _free_port() -> int:
    with closing(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


@contextmanager
def _replayer(payloads: Iterable[tuple[int, bytes]], port: int, *, paced: bool = True) -> Iterator[dict[str, int]]:
    """Send datagrams to 127.0.0.1:port from a thread, at their recorded pace; joined on exit."""
    todo = list(payloads)
    sent = {"count": 0, "start_ns": time.monotonic_ns()}

    def send() -> None:
        with closing(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) as tx:
            t0, s0 = time.monotonic(), todo[0][0] if todo else 0
            for stamp_ns, payload in todo:
                wait = t0 + (stamp_ns - s0) * 1e-9 - time.monotonic()
                if paced and wait > 0:
                    time.sleep(wait)
                tx.sendto(payload, (LOOPBACK, port))
                sent["count"] += 1

    thread = threading.Thread(target=send)
    thread.start()
    try:
        yield sent
    finally:
        thread.join(WATCHDOG_S)
        assert not thread.is_alive()


def _collect(source: OusterLiveSource, frames: Iterator[Frame], n: int) -> list[Frame]:
    """Up to n frames, the source stopped after them (or by a watchdog, so a test never hangs)."""
    watchdog = threading.Timer(WATCHDOG_S, source.stop)
    watchdog.start()
    got: list[Frame] = []
    try:
        for frame in frames:
            got.append(frame)
            if len(got) >= n:
                source.stop()
    finally:
        watchdog.cancel()
        source.close()
    return got


def _live(name: str, **kwargs: object) -> tuple[OusterLiveSource, int]:
    _, meta, _, _ = _capture(name)
    port = _free_port()
    return OusterLiveSource(f"ouster://{LOOPBACK}:{port}", meta=meta, **kwargs), port  # type: ignore[arg-type]


@pytest.mark.real_data
@pytest.mark.parametrize("receiver", ["socket", "sdk"])
@pytest.mark.parametrize("name", list(CAPTURES))
def test_replayed_capture_gives_the_file_readers_frames(sdk, name: str, receiver: str) -> None:
    """A capture replayed at its pace into the live source, with its json, gives OusterReader's frames."""
    _, _, packets, expected = _capture(name)
    source, port = _live(name, receiver=receiver)
    source.info()  # binds before the first packet is sent
    frames = source.frames()
    with _replayer(packets, port) as sent:
        got = _collect(source, frames, len(expected))
    assert len(got) == len(expected)
    for live, offline in zip(got, expected, strict=True):
        assert_same_frame(offline, live)
        assert live.index == offline.index and live.frame_id == offline.frame_id
    assert sent["count"] == len(packets) == source.lidar_packets
    assert (source.lost_packets, source.incomplete_scans, source.junk_packets, source.dropped_scans) == (0, 0, 0, 0)
    assert sorted(source.received_ns) == [f.index for f in got]
    assert all(sent["start_ns"] < t < time.monotonic_ns() for t in source.received_ns.values())


@pytest.mark.real_data
def test_without_meta_it_is_the_sdk_live_client(sdk, monkeypatch: pytest.MonkeyPatch) -> None:
    """No meta: ouster-sdk's SensorPacketSource is opened on HOSTNAME with the port, and its packets become frames.

    No sensor is here, so the SDK's client is called as a sensor would be, and answers with the
    SDK's client given the capture's metadata (which configures nothing): everything after
    the SDK's HTTP configuration is the code a sensor would run.
    """
    from ouster.sdk import core, sensor

    _, meta, packets, expected = _capture("os1-128-lb")
    port = _free_port()
    calls: list[tuple[str, dict[str, object]]] = []
    real_client = sensor.SensorPacketSource

    def fake_client(hostname: str, **kwargs: object):
        calls.append((hostname, kwargs))
        info = core.SensorInfo(meta.read_text())
        info.config.udp_port_lidar = info.config.udp_port_imu = port
        return real_client(LOOPBACK, sensor_info=[info], reuse_ports=False)

    monkeypatch.setattr(sensor, "SensorPacketSource", fake_client)
    source = OusterLiveSource(f"ouster://{LOOPBACK}:{port}", config_timeout_s=7.0)
    assert "configured sensor 127.0.0.1" in " ".join(source.info().notes)
    assert calls == [(LOOPBACK, {"reuse_ports": False, "config_timeout": 7.0, "lidar_port": port})]
    frames = source.frames()
    with _replayer(packets, port):
        got = _collect(source, frames, len(expected))
    assert len(got) == len(expected)
    for live, offline in zip(got, expected, strict=True):
        assert_same_frame(offline, live)


def test_without_meta_an_unreachable_sensor_is_one_line(sdk) -> None:
    """The real SDK client on a host with no sensor (loopback, nothing on HTTP port 80) fails with one clear line."""
    with closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as probe:
        probe.settimeout(0.5)
        if probe.connect_ex((LOOPBACK, 80)) == 0:
            pytest.skip("something answers on 127.0.0.1:80; it is no Ouster sensor to configure")
    source = OusterLiveSource(f"ouster://{LOOPBACK}", config_timeout_s=2.0)
    t0 = time.monotonic()
    with pytest.raises(InputNotFoundError, match=r"^ouster://127\.0\.0\.1: cannot reach or configure the Ouster sensor: .*--meta"):
        source.info()
    assert time.monotonic() - t0 < 10


@pytest.mark.real_data
@pytest.mark.parametrize("receiver", ["socket", "sdk"])
def test_stop_without_packets_ends_promptly(sdk, receiver: str) -> None:
    """stop() from another thread ends frames() within a fraction of a second when nothing is sent."""
    source, port = _live("os1-32", receiver=receiver)
    frames = source.frames()
    ended = threading.Event()
    got: list[Frame] = []

    def consume() -> None:
        got.extend(frames)
        ended.set()

    thread = threading.Thread(target=consume)
    thread.start()
    time.sleep(0.2)
    t0 = time.monotonic()
    source.stop()
    assert ended.wait(WATCHDOG_S)
    took_s = time.monotonic() - t0
    thread.join(WATCHDOG_S)
    assert not thread.is_alive() and got == []
    assert took_s < 0.5, f"stop() took {took_s:.3f} s"
    with closing(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) as again:  # the port was given back
        again.bind((LOOPBACK, port))


@pytest.mark.real_data
def test_junk_packets_are_counted_and_skipped(sdk) -> None:
    """Datagrams that are no packet of this sensor are counted as junk and change no frame."""
    _, _, packets, expected = _capture("os1-128-lb")
    other_serial = bytearray(packets[10][1])
    other_serial[7:12] = (123456789).to_bytes(5, "little")  # prod_sn of a non-legacy packet header
    not_lidar = bytearray(packets[10][1])
    not_lidar[0:2] = (7).to_bytes(2, "little")  # packet_type 7: no lidar packet
    rng = np.random.default_rng(12)
    junk = [b"hello", rng.integers(0, 256, 1000, dtype=np.uint8).tobytes(), bytes(other_serial), bytes(not_lidar), b""]
    mixed: list[tuple[int, bytes]] = []
    for i, (stamp_ns, payload) in enumerate(packets):
        if i % 40 == 5:
            mixed.extend((stamp_ns, j) for j in junk)
        mixed.append((stamp_ns, payload))
    n_junk = len(mixed) - len(packets)
    source, port = _live("os1-128-lb")
    frames = source.frames()
    with _replayer(mixed, port):
        got = _collect(source, frames, len(expected))
    assert source.junk_packets == n_junk == 5 * len(junk)
    assert len(got) == len(expected)
    for live, offline in zip(got, expected, strict=True):
        assert_same_frame(offline, live)
    assert (source.lost_packets, source.dropped_scans) == (0, 0)


@pytest.mark.real_data
@pytest.mark.parametrize(("dropped", "lost", "incomplete", "indices"), [
    (range(70, 73), 3, 1, [0, 1, 2]),  # three packets of scan 1 lost: scan 1 comes without their 48 columns
    (range(64, 128), 64, 0, [0, 1]),  # all of scan 1 lost: the frame ids skip one scan of 64 packets
])
def test_lost_packets_are_counted(sdk, dropped: range, lost: int, incomplete: int, indices: list[int]) -> None:
    """Packets that never arrive are counted, from unmeasured columns and from skipped frame ids."""
    _, _, packets, expected = _capture("os1-128-lb")
    kept = [p for i, p in enumerate(packets) if i not in dropped]
    source, port = _live("os1-128-lb")
    frames = source.frames()
    with _replayer(kept, port):
        got = _collect(source, frames, len(indices))
    assert [f.index for f in got] == indices
    assert (source.lost_packets, source.incomplete_scans, source.junk_packets) == (lost, incomplete, 0)
    assert_same_frame(expected[0], got[0])
    assert_same_frame(expected[2], got[-1])  # the scan after the loss is whole
    if incomplete:  # scan 1 is the file's scan 1 without the pixels of the lost packets' columns
        from ouster.sdk import core

        info = core.SensorInfo(_capture("os1-128-lb")[1].read_text())
        shape = expected[1].shape
        assert shape is not None and got[1].shape == shape

        def pixels(f: Frame) -> np.ndarray:
            image = np.zeros(shape, np.int16)
            image[f.row, f.col] = 1
            return image

        lost_image = np.asarray(core.destagger(info, pixels(expected[1]) - pixels(got[1]), inverse=True))
        assert lost_image.min() == 0 and lost_image.max() == 1  # every live pixel is a file pixel; some are lost
        lost_columns = np.flatnonzero(lost_image.any(axis=0))
        first = (dropped.start - 64) * 16  # 16 columns per packet; packet 64 is scan 1's first
        assert lost_columns.min() >= first and lost_columns.max() < first + 3 * 16
        keep = pixels(got[1]).astype(bool)
        file_index = [i for i, (r, c) in enumerate(zip(expected[1].row, expected[1].col, strict=True)) if keep[r, c]]
        assert len(file_index) == len(got[1])
        assert_same_frame(expected[1].select(np.asarray(file_index)), got[1])


@pytest.mark.real_data
def test_a_slow_consumer_gets_whole_scans_and_the_rest_are_dropped(sdk) -> None:
    """With one scan queued and nobody reading, older whole scans are dropped and counted; the newest is intact."""
    _, _, packets, expected = _capture("os1-128-lb")
    source, port = _live("os1-128-lb", queue_scans=1)
    frames = source.frames()  # the receiver runs; nobody iterates yet
    with _replayer(packets, port, paced=False):
        deadline = time.monotonic() + WATCHDOG_S
        while source.scans_received < len(expected) and time.monotonic() < deadline:
            time.sleep(0.01)
    got = _collect(source, frames, 1)
    assert source.scans_received == 3 and source.dropped_scans == 2
    assert [f.index for f in got] == [2]
    assert_same_frame(expected[2], got[0])


@pytest.mark.real_data
@pytest.mark.parametrize("receiver", ["socket", "sdk"])
def test_a_port_in_use_is_one_clear_line(sdk, receiver: str) -> None:
    """Listening on a UDP port another socket holds fails at info() with what, where and why."""
    _, meta, _, _ = _capture("os1-32")
    with closing(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) as holder:
        holder.bind((LOOPBACK, 0))
        port = holder.getsockname()[1]
        source = OusterLiveSource(f"ouster://{LOOPBACK}:{port}", meta=meta, receiver=receiver)  # type: ignore[arg-type]
        pattern = rf"^ouster://127\.0\.0\.1:{port} \(UDP (127\.0\.0\.1:)?(port )?{port}\): .*(already in use|cannot listen)"
        with pytest.raises(ConfigError, match=pattern) as err:
            source.info()
        assert "\n" not in str(err.value)
        source.close()


@pytest.mark.real_data
def test_idle_timeout_ends_frames_with_an_error(sdk) -> None:
    """With idle_timeout_s, no packets at all end the stream with an error naming the port."""
    source, port = _live("os1-32", idle_timeout_s=0.2)
    t0 = time.monotonic()
    with pytest.raises(InputNotFoundError, match=rf"no lidar packet for 0\.2 s on UDP port {port}"):
        _collect(source, source.frames(), 1)
    assert time.monotonic() - t0 < 2


@pytest.mark.real_data
def test_info_with_meta_names_the_sensor_and_contacts_none(sdk) -> None:
    """info() with a json describes the sensor from it, as a live topic of unknown length."""
    source, port = _live("os1-128-lb")
    with source:
        info = source.info()
    assert info.format == "ouster-live" and info.topic == "OS-1-128_122201000998"
    assert [(t.count, t.is_cloud) for t in info.topics] == [(0, True)]
    assert f"listening on UDP 127.0.0.1:{port}" in info.notes[1] and "no sensor contacted" in info.notes[1]
    assert source.lidar_port == port and source.live
    with _live("os1-128-lb", topic="OS-1-32_1")[0] as other, pytest.raises(TopicError, match="'OS-1-32_1' is not in the recording"):
        other.info()


@pytest.mark.real_data
def test_stopped_before_it_began_binds_nothing(sdk) -> None:
    """stop() before frames(): frames() yields nothing and the port stays free."""
    source, port = _live("os1-32")
    source.stop()
    assert list(source.frames()) == []
    with closing(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) as again:
        again.bind((LOOPBACK, port))


@pytest.mark.parametrize(("url", "host", "port"), [
    ("ouster://os-122201000998.local", "os-122201000998.local", None),
    ("ouster://127.0.0.1:7502", "127.0.0.1", 7502),
    ("ouster://192.168.1.20:7502/", "192.168.1.20", 7502),
    ("ouster://[::1]:7600", "::1", 7600),
    ("ouster://[fe80::1]", "fe80::1", None),
])
def test_parse_url(url: str, host: str, port: int | None) -> None:
    """ouster://HOSTNAME[:LIDAR_PORT], IPv6 in brackets."""
    assert parse_url(url) == (host, port)


@pytest.mark.parametrize(("url", "match"), [
    ("udp://127.0.0.1:7502", "not an ouster:// address"),
    ("ouster://", "no sensor hostname"),
    ("ouster://:7502", "no sensor hostname"),
    ("ouster://host:0", "not a number in 1-65535"),
    ("ouster://host:http", "not a number in 1-65535"),
    ("ouster://[::1", r"unbalanced \[ \]"),
])
def test_parse_url_rejects(url: str, match: str) -> None:
    """A malformed address is a ConfigError naming it."""
    with pytest.raises(ConfigError, match=match):
        parse_url(url)


def test_bad_meta_and_options_are_one_line(sdk, tmp_path: Path) -> None:
    """A missing or non-Ouster json, or listening without one, fail with what, where and why."""
    with pytest.raises(InputNotFoundError, match="no such metadata file"):
        OusterLiveSource("ouster://127.0.0.1:7502", meta=tmp_path / "none.json").info()
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(CorruptInputError, match="metadata is not valid JSON"):
        OusterLiveSource("ouster://127.0.0.1:7502", meta=bad).info()
    other = tmp_path / "other.json"
    other.write_text('{"hello": 1}')
    with pytest.raises(CorruptInputError, match="ouster-sdk rejects the metadata"):
        OusterLiveSource("ouster://127.0.0.1:7502", meta=other).info()
    with pytest.raises(ConfigError, match="needs its metadata json"):
        OusterLiveSource("ouster://127.0.0.1:7502", receiver="socket")
    with pytest.raises(ConfigError, match="queue_scans"):
        OusterLiveSource("ouster://127.0.0.1:7502", meta=other, queue_scans=0)
