"""`rrtrack send FILE.pcap --to HOST:PORT`: replay a capture's packets as a live sensor sends them.

    rrtrack send capture.pcap --to 127.0.0.1:2368              at the recorded pace
    rrtrack send capture.pcap --to 127.0.0.1:2368 --rate 4     four times as fast
    rrtrack send capture.pcap --to 127.0.0.1:2368 --loop 3     three times over
"""

from __future__ import annotations

import argparse
import math

from rrtrack.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "send",
        help="replay a packet capture's UDP payloads to HOST:PORT (a live sensor for `rrtrack run udp://...`)",
        description="Send the UDP payloads of a .pcap/.pcapng to one address at their recorded pace (or --rate "
                    "times it). Only the datagrams of one captured port are sent (--port; default: the port most "
                    "of them go to, a Velodyne's data port).",
    )
    p.add_argument("input", metavar="FILE", help="packet capture (.pcap or .pcapng)")
    p.add_argument("--to", required=True, metavar="HOST:PORT", help="destination, e.g. 127.0.0.1:2368 (required)")
    p.add_argument("--rate", default="1", metavar="R", help="speed relative to the recording (default 1; 'max': no pauses)")
    p.add_argument("--loop", default="1", metavar="N", help="send the capture N times (default 1)")
    p.add_argument("--port", default=None, metavar="P", help="captured UDP destination port to replay (default: the busiest)")
    return p


def _positive_int(text: str, option: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise ConfigError(option, f"{text!r} is not a whole number") from None
    if value < 1:
        raise ConfigError(option, f"{value} is not positive")
    return value


def _rate(text: str) -> float:
    if text.strip().lower() == "max":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise ConfigError("--rate", f"{text!r} is not a number", "e.g. --rate 2, or --rate max") from None
    if not (value > 0 and math.isfinite(value)):
        raise ConfigError("--rate", f"{text!r} is not a positive number")
    return value


def run(args: argparse.Namespace) -> int:
    from rrtrack.io.udp import parse_destination, send_capture

    host, port = parse_destination(args.to)
    rate = _rate(args.rate)
    loops = _positive_int(args.loop, "--loop")
    captured = _positive_int(args.port, "--port") if args.port is not None else None
    report = send_capture(args.input, host, port, rate=rate, loops=loops, capture_port_=captured)
    if report.packets == 0:
        raise ConfigError(args.input, f"no UDP datagrams to port {report.port} in the capture", "pick one with --port")
    print(f"sent {report.packets} packets ({report.bytes / 1e6:.2f} MB, captured port {report.port}) to {host}:{port} "
          f"in {report.duration_s:.2f} s: {report.packets_per_s:.0f} packets/s, {report.pace:.2f}x the recorded pace")
    return 0
