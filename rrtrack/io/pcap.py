"""UDP datagrams in and out of packet captures (libpcap `.pcap` and simple `.pcapng`), stdlib only.

Writing: `write_pcap` wraps each payload in Ethernet / IPv4 / UDP headers with correct lengths,
the IPv4 header checksum and the UDP checksum, as a VLP-16 puts them on the wire (it broadcasts
from 192.168.1.201 to port 2368). The addresses are header fields of the file; nothing is sent.

Reading: `read_udp` yields the UDP datagrams of a capture in file order. Classic pcap in both
timestamp resolutions (magic 0xA1B2C3D4 microseconds, 0xA1B23C4D nanoseconds) and both byte
orders; pcapng with Section Header, Interface Description and Enhanced / Simple Packet blocks
(any `if_tsresol`). Link types: Ethernet (with 802.1Q tags), raw IP, BSD loopback and Linux
cooked capture v1/v2. Frames that are not IPv4 / UDP (ARP, IPv6, TCP), IP fragments and
datagrams cut short by the snap length are skipped. A file cut off mid-record (a capture killed
mid-write) yields the datagrams before the damage and warns with `InputWarning`.

Formats: https://www.tcpdump.org/manpages/pcap-savefile.5.html and
https://www.ietf.org/archive/id/draft-ietf-opsawg-pcapng-02.html (blocks 1, 3, 6, 0x0A0D0D0A).
"""

from __future__ import annotations

import ipaddress
import struct
import sys
import warnings
from array import array
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from rrtrack.errors import ConfigError, CorruptInputError, EmptyInputError, InputNotFoundError, InputWarning, UnknownFormatError

MAGIC_US = 0xA1B2C3D4
MAGIC_NS = 0xA1B23C4D
_PCAPNG_SHB = 0x0A0D0D0A
_PCAPNG_BOM = 0x1A2B3C4D

LINKTYPE_NULL = 0
LINKTYPE_ETHERNET = 1
LINKTYPE_RAW = 101
LINKTYPE_LINUX_SLL = 113
LINKTYPE_IPV4 = 228
LINKTYPE_LINUX_SLL2 = 276
_RAW_LINKTYPES = (LINKTYPE_RAW, 12, 14, LINKTYPE_IPV4)  # 12 / 14: DLT_RAW on some BSDs

_ETHERTYPE_IPV4 = 0x0800
_ETHERTYPE_VLAN = (0x8100, 0x88A8)
_IPPROTO_UDP = 17
_SNAPLEN = 65535
# A record longer than this is not a packet but damage (the largest snap length tools use).
_MAX_RECORD_BYTES = 262144
# Velodyne's IEEE OUI (60:76:88) in the source MAC address of the frames we write.
_VELODYNE_MAC = bytes.fromhex("607688000001")
_BROADCAST_MAC = b"\xff" * 6


@dataclass(frozen=True, slots=True)
class UdpPacket:
    """One UDP datagram of a capture.

    Attributes:
        stamp_ns: capture time, ns since the epoch (the capture's clock).
        src: source IPv4 address, dotted.
        src_port: UDP source port.
        dst_port: UDP destination port.
        payload: the UDP payload.
    """

    stamp_ns: int
    src: str
    src_port: int
    dst_port: int
    payload: bytes


# ----------------------------------------------------------------------------------------- write


def _ones_complement_sum(data: bytes) -> int:
    """The 16-bit one's-complement sum of `data` (RFC 1071), big-endian words."""
    if len(data) % 2:
        data += b"\x00"
    words = array("H", data)
    if sys.byteorder == "little":
        words.byteswap()
    total = sum(words)
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return total


def _checksum(data: bytes) -> int:
    return ~_ones_complement_sum(data) & 0xFFFF


def _ipv4(address: str, option: str) -> bytes:
    try:
        return ipaddress.IPv4Address(address).packed
    except ValueError:
        raise ConfigError(option, f"{address!r} is not an IPv4 address") from None


def udp_frame(payload: bytes, *, src: str, dst: str, src_port: int, dst_port: int, ident: int = 0) -> bytes:
    """An Ethernet II frame carrying `payload` in IPv4 / UDP with correct lengths and checksums."""
    src_ip, dst_ip = _ipv4(src, "src"), _ipv4(dst, "dst")
    udp_len = 8 + len(payload)
    total_len = 20 + udp_len
    if total_len > 0xFFFF:
        raise ValueError(f"UDP payload of {len(payload)} bytes does not fit one IPv4 datagram")
    # IPv4: version 4, IHL 5, no DSCP, don't-fragment, TTL 64, protocol UDP.
    ip = bytearray(struct.pack("!BBHHHBBH4s4s", 0x45, 0, total_len, ident & 0xFFFF, 0x4000, 64, _IPPROTO_UDP, 0, src_ip, dst_ip))
    struct.pack_into("!H", ip, 10, _checksum(bytes(ip)))
    udp = struct.pack("!HHHH", src_port, dst_port, udp_len, 0)
    pseudo = src_ip + dst_ip + struct.pack("!BBH", 0, _IPPROTO_UDP, udp_len)
    udp_sum = _checksum(pseudo + udp + payload) or 0xFFFF  # 0 means "no checksum" in UDP/IPv4
    udp = udp[:6] + struct.pack("!H", udp_sum)
    dst_mac = _BROADCAST_MAC if dst == "255.255.255.255" else b"\x02" + dst_ip + b"\x01"
    return dst_mac + _VELODYNE_MAC + struct.pack("!H", _ETHERTYPE_IPV4) + bytes(ip) + udp + payload


def write_pcap(
    path: str | Path,
    packets: Iterable[tuple[int, bytes] | tuple[int, bytes, int]],
    *,
    port: int = 2368,
    src_port: int | None = None,
    src: str = "192.168.1.201",
    dst: str = "255.255.255.255",
    nanosecond: bool = False,
    big_endian: bool = False,
) -> int:
    """Write UDP payloads as a classic pcap file of Ethernet frames.

    Args:
        path: the file to write (overwritten).
        packets: `(stamp_ns, payload)` pairs in capture order; a third item, when given, is that
            packet's own UDP port (a Velodyne sends its position packets to 8308).
        port: UDP destination port (a Velodyne's data port: 2368).
        src_port: UDP source port (default: the destination port, as a Velodyne sends).
        src, dst: IPv4 addresses written into the headers (only header fields: nothing is sent).
        nanosecond: write the nanosecond-resolution magic (else microseconds, truncated).
        big_endian: write the file in big-endian byte order (as some capture tools do).

    Returns:
        The number of packets written.
    """
    order = ">" if big_endian else "<"
    magic = MAGIC_NS if nanosecond else MAGIC_US
    count = 0
    with open(path, "wb") as f:
        f.write(struct.pack(order + "IHHiIII", magic, 2, 4, 0, 0, _SNAPLEN, LINKTYPE_ETHERNET))
        record = struct.Struct(order + "IIII")
        for item in packets:
            stamp_ns, payload = item[0], item[1]
            dport = item[2] if len(item) > 2 else port  # type: ignore[misc]
            sport = dport if src_port is None else src_port
            frame = udp_frame(bytes(payload), src=src, dst=dst, src_port=sport, dst_port=dport, ident=count)
            sec, frac_ns = divmod(int(stamp_ns), 1_000_000_000)
            frac = frac_ns if nanosecond else frac_ns // 1000
            f.write(record.pack(sec, frac, len(frame), len(frame)))
            f.write(frame)
            count += 1
    return count


# ------------------------------------------------------------------------------------------ read


class _Truncated(Exception):
    """The file ends inside a record (internal: turned into a warning by `read_udp`)."""


def _read_exact(f: BinaryIO, n: int) -> bytes:
    data = f.read(n)
    if len(data) != n:
        raise _Truncated
    return data


def _classic_records(f: BinaryIO, head: bytes, where: Path) -> Iterator[tuple[int, int, bytes, int]]:
    """(stamp_ns, linktype, frame, original length) of every record of a classic pcap."""
    magic_le = struct.unpack("<I", head[:4])[0]
    order = "<" if magic_le in (MAGIC_US, MAGIC_NS) else ">"
    magic = struct.unpack(order + "I", head[:4])[0]
    scale = 1 if magic == MAGIC_NS else 1000
    try:
        rest = _read_exact(f, 20)
    except _Truncated:
        raise CorruptInputError(where, "pcap file is truncated inside its 24-byte file header") from None
    _major, _minor, _zone, _sigfigs, _snaplen, network = struct.unpack(order + "HHiIII", rest)
    linktype = network & 0xFFFF  # upper bits: FCS length flags (pcap-savefile(5))
    header = struct.Struct(order + "IIII")
    while True:
        raw = f.read(16)
        if not raw:
            return
        if len(raw) < 16:
            raise _Truncated
        sec, frac, incl_len, orig_len = header.unpack(raw)
        if incl_len > _MAX_RECORD_BYTES:
            raise _Truncated  # a garbage length: the file is damaged from here on
        yield sec * 1_000_000_000 + frac * scale, linktype, _read_exact(f, incl_len), orig_len


def _tsresol(options: bytes, order: str) -> tuple[int, int]:
    """(numerator ns, denominator) of one timestamp unit from an IDB's options (default µs)."""
    pos = 0
    while pos + 4 <= len(options):
        code, length = struct.unpack(order + "HH", options[pos : pos + 4])
        if code == 0:
            break
        if code == 9 and length >= 1:
            value = options[pos + 4]
            if value & 0x80:
                return 1_000_000_000, 2 ** (value & 0x7F)
            return 1_000_000_000, 10 ** value
        pos += 4 + (length + 3) // 4 * 4
    return 1000, 1


def _pcapng_records(f: BinaryIO, head: bytes, where: Path) -> Iterator[tuple[int, int, bytes, int]]:
    """(stamp_ns, linktype, frame, original length) of every packet block of a pcapng file."""
    order = "<"
    interfaces: list[tuple[int, int, int]] = []  # linktype, ns numerator, denominator
    block = head
    while True:
        if block is None:
            raw = f.read(8)
            if not raw:
                return
            if len(raw) < 8:
                raise _Truncated
            block = raw
        else:
            block = block + _read_exact(f, 8 - len(block))
        if struct.unpack("<I", block[:4])[0] == _PCAPNG_SHB:
            bom = _read_exact(f, 4)
            order = "<" if struct.unpack("<I", bom)[0] == _PCAPNG_BOM else ">"
            if struct.unpack(order + "I", bom)[0] != _PCAPNG_BOM:
                raise CorruptInputError(where, "pcapng section header has no valid byte-order magic")
            length = struct.unpack(order + "I", block[4:8])[0]
            if length < 28 or length > _MAX_RECORD_BYTES:
                raise _Truncated
            _read_exact(f, length - 12)
            interfaces = []  # interface ids are per section
            block = None
            continue
        btype, length = struct.unpack(order + "II", block[:8])
        if length < 12 or length % 4 or length > _MAX_RECORD_BYTES:
            raise _Truncated
        body = _read_exact(f, length - 12)
        _read_exact(f, 4)  # trailing copy of the length
        block = None
        if btype == 1:  # Interface Description Block
            linktype = struct.unpack(order + "H", body[:2])[0]
            interfaces.append((linktype, *_tsresol(body[8:], order)))
        elif btype == 6:  # Enhanced Packet Block
            iface, high, low, cap_len, orig_len = struct.unpack(order + "IIIII", body[:20])
            if iface >= len(interfaces):
                raise CorruptInputError(where, f"pcapng packet names interface {iface}, which is not described")
            linktype, num, den = interfaces[iface]
            yield ((high << 32) | low) * num // den, linktype, body[20 : 20 + cap_len], orig_len
        elif btype == 3:  # Simple Packet Block: no timestamp, interface 0
            if not interfaces:
                raise CorruptInputError(where, "pcapng packet before any interface description")
            orig_len = struct.unpack(order + "I", body[:4])[0]
            yield 0, interfaces[0][0], body[4 : 4 + min(orig_len, len(body) - 4)], orig_len
        # other blocks (name resolution, statistics, custom) carry no packets


def _ip_payload(linktype: int, frame: bytes) -> bytes | None:
    """The IPv4 datagram inside a link-layer frame, or None when it carries something else."""
    if linktype == LINKTYPE_ETHERNET:
        pos, ethertype = 14, struct.unpack("!H", frame[12:14])[0] if len(frame) >= 14 else 0
        while ethertype in _ETHERTYPE_VLAN and len(frame) >= pos + 4:
            ethertype = struct.unpack("!H", frame[pos + 2 : pos + 4])[0]
            pos += 4
        return frame[pos:] if ethertype == _ETHERTYPE_IPV4 else None
    if linktype in _RAW_LINKTYPES:
        return frame if frame[:1] and frame[0] >> 4 == 4 else None
    if linktype == LINKTYPE_NULL:  # 4-byte address family in the capturing host's byte order
        family = frame[:4]
        return frame[4:] if family in (b"\x02\x00\x00\x00", b"\x00\x00\x00\x02") else None
    if linktype == LINKTYPE_LINUX_SLL:
        return frame[16:] if frame[14:16] == b"\x08\x00" else None
    if linktype == LINKTYPE_LINUX_SLL2:
        return frame[20:] if frame[0:2] == b"\x08\x00" else None
    return None


def _udp(stamp_ns: int, ip: bytes) -> UdpPacket | None:
    """The UDP datagram of an IPv4 packet; None for other protocols and for fragments."""
    if len(ip) < 20 or ip[0] >> 4 != 4:
        return None
    ihl = (ip[0] & 0x0F) * 4
    total_len, flags_frag, proto = struct.unpack("!H", ip[2:4])[0], struct.unpack("!H", ip[6:8])[0], ip[9]
    if proto != _IPPROTO_UDP or flags_frag & 0x3FFF or ihl < 20 or len(ip) < ihl + 8:
        return None  # not UDP, or a fragment (more-fragments flag or an offset)
    ip = ip[: min(total_len, len(ip))] if total_len >= ihl + 8 else ip  # drop Ethernet padding
    src_port, dst_port, udp_len = struct.unpack("!HHH", ip[ihl : ihl + 6])
    payload = ip[ihl + 8 : ihl + max(udp_len, 8)]
    if udp_len < 8 or len(payload) != udp_len - 8:
        return None
    src = ".".join(str(b) for b in ip[12:16])
    return UdpPacket(stamp_ns, src, src_port, dst_port, bytes(payload))


def sniff_pcap(path: str | Path) -> bool:
    """True when the file starts with a pcap or pcapng magic number."""
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError:
        return False
    return len(head) == 4 and (
        struct.unpack("<I", head)[0] in (MAGIC_US, MAGIC_NS, _PCAPNG_SHB)
        or struct.unpack(">I", head)[0] in (MAGIC_US, MAGIC_NS)
    )


def read_udp(path: str | Path, *, dst_port: int | None = None) -> Iterator[UdpPacket]:
    """The UDP datagrams of a capture, in file order.

    Args:
        path: a `.pcap` (either magic, either byte order) or `.pcapng` file.
        dst_port: keep only datagrams sent to this port (default: all).

    Raises:
        InputNotFoundError: no such file.
        EmptyInputError: the file is empty.
        UnknownFormatError: the file is not a packet capture.
        CorruptInputError: its file header is cut short or inconsistent.

    Warns:
        InputWarning: the file ends inside a record; the datagrams before it were delivered.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(path, "no such file")
    count = snapped = 0
    with open(path, "rb") as f:
        head = f.read(4)
        if not head:
            raise EmptyInputError(path, "file is empty (0 bytes)")
        if struct.unpack("<I", head.ljust(4, b"\0"))[0] == _PCAPNG_SHB:
            records = _pcapng_records(f, head, path)
        elif len(head) == 4 and sniff_pcap(path):
            records = _classic_records(f, head, path)
        else:
            raise UnknownFormatError(path, "not a packet capture", f"starts with bytes {head.hex()}, not a pcap or pcapng magic number")
        try:
            for stamp_ns, linktype, frame, orig_len in records:
                ip = _ip_payload(linktype, frame)
                if ip is None:
                    continue
                packet = _udp(stamp_ns, ip)
                if packet is None:
                    snapped += len(frame) < orig_len
                    continue
                count += 1
                if dst_port is None or packet.dst_port == dst_port:
                    yield packet
        except _Truncated:
            warnings.warn(InputWarning(f"{path}: capture is truncated after {count} UDP packets (the file ends inside a "
                                       f"record); the packets before the damage were read"), stacklevel=2)
    if snapped:
        warnings.warn(InputWarning(f"{path}: {snapped} packets cut short by the capture's snap length were skipped"), stacklevel=2)
