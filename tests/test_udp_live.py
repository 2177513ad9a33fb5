"""The live UDP source and the replayer, over 127.0.0.1 only: whole turns, junk, busy ports, drops."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from rrtrack.cli.main import main
from rrtrack.errors import ConfigError, InputNotFoundError, UnknownFormatError
from rrtrack.io import velodyne  # noqa: E402
from rrtrack.io.udp import PortInUseError, VelodyneUdpSource, parse_destination, parse_udp_url, send_capture
from rrtrack.sim.cases import build_case
from rrtrack.sim.packets import write_packets
from rrtrack.sim.sensors import vlp_16

LOOPBACK = "127.0.0.1"
WATCHDOG_S = 20.0  # no test here may run longer: the source is stopped, the sender told to stop


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    """A 1 s simulated VLP-16 capture (10 sweeps) and its frames read offline."""
    path = tmp_path_factory.mktemp("udp") / "case1.pcap"
    write_packets(build_case("case1", vlp_16(), seed=0, duration_s=1.0), path, truth=False)
    return path, list(velodyne.VelodynePcapReader(path).frames())


def _live(source: VelodyneUdpSource, send: callable, *, consume_s: float | Callable[[], float] = 0.0) -> tuple[list, dict]:
    """Run `send()` on a thread while taking the source's frames (sleeping `consume_s`, or what it returns, after each)."""
    out: dict = {}
    stop = threading.Event()
    watchdog = threading.Timer(WATCHDOG_S, lambda: (stop.set(), source.stop()))
    watchdog.start()
    sender = threading.Thread(target=lambda: out.update(report=send(stop)))
    frames = []
    try:
        sender.start()
        for frame in source.frames():
            frames.append((frame, time.monotonic_ns() - source.received_ns.pop(frame.index)))
            time.sleep(consume_s() if callable(consume_s) else consume_s)
    finally:
        stop.set()
        sender.join(timeout=5.0)
        watchdog.cancel()
    assert not sender.is_alive()
    return frames, out


@pytest.fixture
def source() -> Iterator[VelodyneUdpSource]:
    src = VelodyneUdpSource(f"udp://{LOOPBACK}:0", idle_timeout_s=0.6)
    yield src
    src.close()
    assert src._thread is None or not src._thread.is_alive()


def test_recorded_pace_delivers_every_sweep(capture: tuple, source: VelodyneUdpSource) -> None:
    """At 1x pace every whole turn arrives, equal to the offline reader's frames, with low latency."""
    path, offline = capture
    frames, out = _live(source, lambda stop: send_capture(path, LOOPBACK, source.port, rate=1.0, stop=stop))
    report = out["report"]
    assert report.packets > 700 and 0.9 < report.pace < 1.1
    assert [f.index for f, _ in frames] == [f.index for f in offline] == list(range(10))
    for (live, _), ref in zip(frames, offline):
        np.testing.assert_array_equal(live.points_xyz, ref.points_xyz)
        np.testing.assert_array_equal(live.ring, ref.ring)
    c = source.counters()
    assert (c.dropped_scans, c.lost_packets, c.junk_packets, c.scans_received, c.frames) == (0, 0, 0, 10, 10)
    assert c.partial_turns == 1 and not source.received_ns  # the turn before sweep 0; every stamp popped
    assert c.packets == c.data_packets == report.packets
    latency_ms = np.array([lat for _, lat in frames]) / 1e6
    assert latency_ms.max() < 500  # decoded and handed over right after the turn's last packet


def test_junk_datagrams_are_counted_and_skipped(capture: tuple, source: VelodyneUdpSource) -> None:
    """A short datagram and a 1206-byte one without block flags are counted; the turns still come."""
    path, offline = capture

    def send(stop: threading.Event) -> object:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b"hello", (LOOPBACK, source.port))
            s.sendto(bytes(1206), (LOOPBACK, source.port))
        return send_capture(path, LOOPBACK, source.port, rate=2.0, stop=stop)

    frames, _ = _live(source, send)
    assert source.junk_packets == 2
    assert len(frames) == len(offline), source.counters()


def test_port_in_use_is_one_clear_error() -> None:
    """Listening on a port another socket holds fails at once, naming the address and why."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind((LOOPBACK, 0))
        port = holder.getsockname()[1]
        with pytest.raises(PortInUseError, match=rf"udp://127\.0\.0\.1:{port}: UDP port already in use \(another program"):
            VelodyneUdpSource(f"udp://{LOOPBACK}:{port}")


def test_slow_consumer_drops_whole_scans(capture: tuple) -> None:
    """A consumer that sleeps gets whole turns only; the rest are dropped at the input and counted."""
    path, offline = capture
    with VelodyneUdpSource(f"udp://{LOOPBACK}:0", idle_timeout_s=0.6, queue_scans=1) as src:
        frames, _ = _live(src, lambda stop: send_capture(path, LOOPBACK, src.port, rate=4.0, stop=stop), consume_s=0.25)
        c = src.counters()
    assert c.scans_received == 10 and c.dropped_scans > 0 and c.frames + c.dropped_scans == c.scans_received
    assert c.lost_packets == 0
    for frame, _ in frames:  # each delivered frame is its turn, whole
        ref = offline[frame.index]
        np.testing.assert_array_equal(frame.points_xyz, ref.points_xyz)
    indexes = [f.index for f, _ in frames]
    assert indexes == sorted(indexes) and len(indexes) < 10


def test_a_hiccup_shorter_than_the_queue_bound_costs_no_turn(capture: tuple) -> None:
    """A consumer that stalls 0.5 s on its first turn (a cache load) loses nothing under the 1 s bound, and drops under 0.15 s."""
    path, offline = capture
    counts = {}
    for queue_s in (None, 0.15):  # None: the default bound
        kwargs = {} if queue_s is None else {"queue_s": queue_s}
        with VelodyneUdpSource(f"udp://{LOOPBACK}:0", idle_timeout_s=0.6, **kwargs) as src:
            stalls = iter([0.5])
            consumer = _live(src, lambda stop: send_capture(path, LOOPBACK, src.port, rate=1.0, stop=stop),
                             consume_s=lambda: next(stalls, 0.0))
            frames, _ = consumer
            counts[queue_s] = (len(frames), src.dropped_scans)
    assert counts[None] == (len(offline), 0)
    assert counts[0.15][1] >= 2 and sum(counts[0.15]) == len(offline), counts


def test_lost_packets_are_counted(capture: tuple, tmp_path: Path, source: VelodyneUdpSource) -> None:
    """Five data packets missing from the middle of a turn are counted as five lost; the turn still comes."""
    from rrtrack.io.pcap import read_udp, write_pcap

    path, offline = capture
    kept = [(p.stamp_ns, p.payload) for k, p in enumerate(read_udp(path, dst_port=2368)) if not 400 <= k < 405]
    write_pcap(tmp_path / "lossy.pcap", kept)
    frames, _ = _live(source, lambda stop: send_capture(tmp_path / "lossy.pcap", LOOPBACK, source.port, rate=4.0, stop=stop))
    assert source.lost_packets == 5 and len(frames) == len(offline)


def test_stop_ends_the_iteration(capture: tuple, source: VelodyneUdpSource) -> None:
    """stop() from another thread ends frames() although packets keep coming."""
    path, _ = capture

    def send(stop: threading.Event) -> object:
        return send_capture(path, LOOPBACK, source.port, rate=1.0, loops=3, stop=stop)

    stopper = threading.Timer(0.5, source.stop)
    stopper.start()
    t0 = time.monotonic()
    frames, _ = _live(source, send)
    got = [f.index for f, _ in frames]
    assert time.monotonic() - t0 < 2.0 and len(got) < 10


def test_addresses() -> None:
    """udp:// defaults to 127.0.0.1:2368; --to needs HOST:PORT."""
    assert parse_udp_url("udp://") == ("127.0.0.1", 2368)
    assert parse_udp_url("udp://:2369") == ("127.0.0.1", 2369)
    assert parse_udp_url("udp://0.0.0.0:2368") == ("0.0.0.0", 2368)
    assert parse_udp_url("udp://192.168.1.77") == ("192.168.1.77", 2368)
    with pytest.raises(ConfigError, match="port 'x' is not a number"):
        parse_udp_url("udp://127.0.0.1:x")
    assert parse_destination("127.0.0.1:2368") == ("127.0.0.1", 2368)
    for bad in ("127.0.0.1", ":2368", "127.0.0.1:0", "127.0.0.1:http"):
        with pytest.raises(ConfigError):
            parse_destination(bad)


def test_send_command(capture: tuple, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`rrtrack send` sends the data port's packets and reports them; bad input is one line, exit 1."""
    path, _ = capture
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind((LOOPBACK, 0))
        rx.settimeout(2.0)
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        port = rx.getsockname()[1]
        assert main(["send", str(path), "--to", f"{LOOPBACK}:{port}", "--rate", "max"]) == 0
        received = 0
        rx.settimeout(0.3)
        try:
            while True:
                assert len(rx.recv(2048)) == 1206
                received += 1
        except TimeoutError:
            pass
    out = capsys.readouterr().out
    sent = int(out.split()[1])
    assert out.startswith("sent ") and "captured port 2368" in out and received == sent > 700
    (tmp_path / "x.txt").write_text("not a capture")
    for argv, message in ((["send", str(tmp_path / "none.pcap"), "--to", "127.0.0.1:9"], "no such file"),
                          (["send", str(tmp_path / "x.txt"), "--to", "127.0.0.1:9"], "not a packet capture"),
                          (["send", str(path), "--to", "127.0.0.1"], "is not HOST:PORT"),
                          (["send", str(path), "--to", "127.0.0.1:9", "--rate", "-1"], "not a positive number")):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
    with pytest.raises(InputNotFoundError):
        send_capture(tmp_path / "none.pcap", LOOPBACK, 9)
    with pytest.raises(UnknownFormatError):
        send_capture(tmp_path / "x.txt", LOOPBACK, 9)
