"""Arguments several subcommands share."""

from __future__ import annotations

import argparse

from rrtrack.types import METHOD_NAMES as METHODS  # noqa: F401  (the --method choices)


def add_input_arguments(parser: argparse.ArgumentParser) -> None:
    """INPUT plus --format, --topic and --sensor, as every command that reads a recording takes them."""
    from rrtrack.io import formats
    from rrtrack.io.velodyne import SENSORS

    parser.add_argument("input", metavar="INPUT", help="recording: .mcap, .bag, ROS 2 bag folder, .pcd(s), .npy/.bin(s), "
                        ".pcap/.osf; or a live sensor: udp://[HOST][:PORT] (Velodyne), ouster://HOSTNAME[:PORT]")
    parser.add_argument(
        "--format",
        choices=sorted(formats()),
        help="reader to use instead of guessing from the path",
    )
    parser.add_argument("--topic", help="point-cloud topic, when the recording has several (a pcap's: udp:PORT)")
    parser.add_argument(
        "--sensor",
        metavar="MODEL",
        choices=sorted(SENSORS),
        help="model of raw Velodyne packets, overriding their factory bytes: " + ", ".join(SENSORS),
    )
    parser.add_argument("--meta", metavar="FILE.json",
                        help="ouster:// only: the sensor's metadata json; then only listen, never contact the sensor")
