"""Packet captures: write_pcap / read_udp round trips, both magics and byte orders, pcapng, damage."""

from __future__ import annotations

import struct
import warnings
from pathlib import Path

import numpy as np
import pytest

from rrtrack.errors import ConfigError, CorruptInputError, EmptyInputError, InputNotFoundError, InputWarning, UnknownFormatError
from rrtrack.io.pcap import _ones_complement_sum, read_udp, sniff_pcap, udp_frame, write_pcap

from conftest import shared_data


def _packets(rng: np.random.Generator, n: int = 20) -> list[tuple[int, bytes]]:
    stamps = 1_700_000_000_000_000_000 + np.cumsum(rng.integers(1, 2_000_000, n))
    return [(int(s) + 789, rng.bytes(int(rng.integers(0, 1300)))) for s in stamps]  # odd sizes and 0 bytes too


@pytest.mark.parametrize("nanosecond", [False, True])
@pytest.mark.parametrize("big_endian", [False, True])
def test_round_trip(tmp_path: Path, rng: np.random.Generator, nanosecond: bool, big_endian: bool) -> None:
    """Payloads, ports and addresses come back; stamps to the file's resolution (µs truncates)."""
    packets = _packets(rng)
    path = tmp_path / "x.pcap"
    assert write_pcap(path, packets, port=2368, src="192.168.1.201", nanosecond=nanosecond, big_endian=big_endian) == len(packets)
    head = path.read_bytes()[:4]
    assert head == struct.pack(">I" if big_endian else "<I", 0xA1B23C4D if nanosecond else 0xA1B2C3D4)
    assert sniff_pcap(path)
    back = list(read_udp(path))
    assert [p.payload for p in back] == [p for _, p in packets]
    unit = 1 if nanosecond else 1000
    assert [p.stamp_ns for p in back] == [s // unit * unit for s, _ in packets]
    assert {(p.src, p.src_port, p.dst_port) for p in back} == {("192.168.1.201", 2368, 2368)}


def test_headers_are_valid() -> None:
    """The frame's IPv4 header checksum verifies, lengths agree, the UDP checksum verifies."""
    payload = bytes(range(256)) * 4 + b"\x07"
    frame = udp_frame(payload, src="192.168.1.201", dst="255.255.255.255", src_port=2368, dst_port=2368)
    assert frame[:6] == b"\xff" * 6 and frame[12:14] == b"\x08\x00"
    ip = frame[14:34]
    assert _ones_complement_sum(ip) == 0xFFFF  # a valid header sums to all ones
    assert struct.unpack("!H", ip[2:4])[0] == 20 + 8 + len(payload) == len(frame) - 14
    udp = frame[34:]
    assert struct.unpack("!H", udp[4:6])[0] == 8 + len(payload)
    pseudo = ip[12:20] + struct.pack("!BBH", 0, 17, len(udp))
    assert _ones_complement_sum(pseudo + udp) == 0xFFFF


def test_dst_port_filter_and_other_traffic(tmp_path: Path) -> None:
    """A port filter keeps one port; TCP, ARP and IP fragments in the capture are skipped."""
    path = tmp_path / "mixed.pcap"
    write_pcap(path, [(1000, b"a"), (2000, b"b")], port=2368)
    data = bytearray(path.read_bytes())
    good = udp_frame(b"position", src="192.168.1.201", dst="255.255.255.255", src_port=8308, dst_port=8308)
    tcp = bytearray(good)
    tcp[14 + 9] = 6
    frag = bytearray(good)
    frag[14 + 6] = 0x20  # more fragments
    arp = good[:12] + b"\x08\x06" + good[14:]
    for frame in (good, bytes(tcp), bytes(frag), arp):
        data += struct.pack("<IIII", 0, 3, len(frame), len(frame)) + frame
    path.write_bytes(bytes(data))
    assert [p.payload for p in read_udp(path)] == [b"a", b"b", b"position"]
    assert [p.payload for p in read_udp(path, dst_port=2368)] == [b"a", b"b"]


def test_truncated_file_yields_packets_before_damage(tmp_path: Path, rng: np.random.Generator) -> None:
    """A capture cut inside a record gives every whole packet before it and one InputWarning."""
    packets = _packets(rng, 10)
    path = tmp_path / "t.pcap"
    write_pcap(path, packets)
    data = path.read_bytes()
    for cut in (len(data) - 5, len(data) - len(packets[-1][1]) - 14 - 28 - 10):  # inside the data, inside the header
        (tmp_path / "cut.pcap").write_bytes(data[:cut])
        with pytest.warns(InputWarning, match=r"truncated after 9 UDP packets"):
            back = list(read_udp(tmp_path / "cut.pcap"))
        assert [p.payload for p in back] == [p for _, p in packets[:9]]


def test_garbage_record_length_is_damage(tmp_path: Path) -> None:
    """A record claiming megabytes ends the read with a warning, not a memory blow-up."""
    path = tmp_path / "g.pcap"
    write_pcap(path, [(0, b"ok")])
    path.write_bytes(path.read_bytes() + struct.pack("<IIII", 0, 0, 50_000_000, 50_000_000) + b"x" * 100)
    with pytest.warns(InputWarning, match="truncated after 1 UDP packets"):
        assert [p.payload for p in read_udp(path)] == [b"ok"]


def test_bad_inputs_are_one_line_errors(tmp_path: Path) -> None:
    """Missing, empty, not-a-capture and a cut file header raise rrtrack errors naming the file."""
    with pytest.raises(InputNotFoundError, match="nope.pcap: no such file"):
        list(read_udp(tmp_path / "nope.pcap"))
    (tmp_path / "empty.pcap").write_bytes(b"")
    with pytest.raises(EmptyInputError, match="empty"):
        list(read_udp(tmp_path / "empty.pcap"))
    (tmp_path / "text.pcap").write_text("hello, this is not a capture\n")
    with pytest.raises(UnknownFormatError, match=r"text.pcap: not a packet capture \(starts with bytes 68656c6c"):
        list(read_udp(tmp_path / "text.pcap"))
    assert not sniff_pcap(tmp_path / "text.pcap")
    write_pcap(tmp_path / "h.pcap", [])
    (tmp_path / "h.pcap").write_bytes((tmp_path / "h.pcap").read_bytes()[:10])
    with pytest.raises(CorruptInputError, match="truncated inside its 24-byte file header"):
        list(read_udp(tmp_path / "h.pcap"))
    with pytest.raises(ConfigError, match="not an IPv4 address"):
        write_pcap(tmp_path / "a.pcap", [(0, b"")], src="localhost")


def _pcapng(packets: list[tuple[int, bytes]], *, order: str, tsresol: int | None) -> bytes:
    """A minimal pcapng file: section header, one Ethernet interface, enhanced packet blocks."""

    def block(btype: int, body: bytes) -> bytes:
        body += b"\x00" * (-len(body) % 4)
        length = 12 + len(body)
        return struct.pack(order + "II", btype, length) + body + struct.pack(order + "I", length)

    out = block(0x0A0D0D0A, struct.pack(order + "IHHq", 0x1A2B3C4D, 1, 0, -1))
    options = b"" if tsresol is None else struct.pack(order + "HH", 9, 1) + bytes([tsresol, 0, 0, 0]) + b"\x00" * 4
    out += block(1, struct.pack(order + "HHI", 1, 0, 65535) + options)
    out += block(4, b"\x00" * 4)  # a name resolution block: no packets, skipped
    per_s = 10**6 if tsresol is None else 10**tsresol
    for stamp_ns, payload in packets:
        frame = udp_frame(payload, src="10.0.0.2", dst="10.0.0.1", src_port=2368, dst_port=2368)
        ts = stamp_ns * per_s // 10**9
        out += block(6, struct.pack(order + "IIIII", 0, ts >> 32, ts & 0xFFFFFFFF, len(frame), len(frame)) + frame)
    return out


@pytest.mark.parametrize(("order", "tsresol"), [("<", None), (">", 9)])
def test_pcapng(tmp_path: Path, rng: np.random.Generator, order: str, tsresol: int | None) -> None:
    """pcapng in both byte orders, µs default and ns if_tsresol, reads like the classic file."""
    packets = _packets(rng, 8)
    path = tmp_path / "x.pcapng"
    path.write_bytes(_pcapng(packets, order=order, tsresol=tsresol))
    assert sniff_pcap(path)
    back = list(read_udp(path))
    assert [p.payload for p in back] == [p for _, p in packets]
    unit = 1000 if tsresol is None else 1
    assert [p.stamp_ns for p in back] == [s // unit * unit for s, _ in packets]
    assert back[0].src == "10.0.0.2"
    path.write_bytes(path.read_bytes()[:-7])
    with pytest.warns(InputWarning, match="truncated after 7"):
        assert len(list(read_udp(path))) == 7


def test_reads_real_ouster_capture() -> None:
    """A real capture (Ouster OS-0, tcpdump) gives its lidar and IMU datagrams by port."""
    path = shared_data("ouster-sdk-test-captures", "OS-0-32-U1_v2.2.0_1024x10.pcap")
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        packets = list(read_udp(path))
    sizes = {(p.dst_port, len(p.payload)) for p in packets}
    assert sizes == {(7502, 8448), (7503, 48)}
    assert sum(p.dst_port == 7502 for p in packets) == 64
    stamps = [p.stamp_ns for p in packets]
    assert stamps == sorted(stamps) and stamps[0] > 1_600_000_000 * 10**9
