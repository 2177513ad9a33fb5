"""Arguments several subcommands share.

The parsers are built for every command, `--help` included, so this module and the
`add_parser` functions import nothing beyond argparse: the choice lists below are literal copies
of the real ones, which `tests/test_startup.py` checks against their sources.
"""

from __future__ import annotations

import argparse

#: The --method choices: `rrtrack.types.METHOD_NAMES`.
METHODS: tuple[str, ...] = ("voting", "svm", "hybrid")
#: The --format choices: the names of `rrtrack.io.formats()`, the built-in readers.
FORMATS: tuple[str, ...] = ("arrays", "mcap", "ouster", "pcd", "rosbag", "velodyne-mcap", "velodyne-pcap")
#: The --sensor choices (raw Velodyne packets): `rrtrack.io.velodyne.SENSORS`, in its order.
VELODYNE_SENSORS: tuple[str, ...] = ("vlp-16", "puck-lite", "puck-hi-res", "vlp-32a", "vlp-32b", "vlp-32c", "hdl-32e",
                                     "hdl-64e-s1", "hdl-64e-s2", "hdl-64e-s3", "vls-128")


def add_input_arguments(parser: argparse.ArgumentParser) -> None:
    """INPUT plus --format, --topic and --sensor, as every command that reads a recording takes them."""
    parser.add_argument("input", metavar="INPUT", help="recording: .mcap, .bag, ROS 2 bag folder, .pcd(s), .npy/.bin(s), "
                        ".pcap/.osf; or a live sensor: udp://[HOST][:PORT] (Velodyne), ouster://HOSTNAME[:PORT]")
    parser.add_argument(
        "--format",
        choices=sorted(FORMATS),
        help="reader to use instead of guessing from the path",
    )
    parser.add_argument("--topic", help="point-cloud topic, when the recording has several (a pcap's: udp:PORT)")
    parser.add_argument(
        "--sensor",
        metavar="MODEL",
        choices=sorted(VELODYNE_SENSORS),
        help="model of raw Velodyne packets, overriding their factory bytes: " + ", ".join(VELODYNE_SENSORS),
    )
    parser.add_argument("--meta", metavar="FILE.json",
                        help="ouster:// only: the sensor's metadata json; then only listen, never contact the sensor")
