"""Arguments several subcommands share."""

from __future__ import annotations

import argparse

from rrtrack.types import METHOD_NAMES as METHODS  # noqa: F401  (the --method choices)


def add_input_arguments(parser: argparse.ArgumentParser) -> None:
    """INPUT plus --format and --topic, as every command that reads a recording takes them."""
    from rrtrack.io import formats

    parser.add_argument("input", metavar="INPUT", help="recording: .mcap, .bag, ROS 2 bag folder, .pcd(s), .npy/.bin(s), .pcap/.osf")
    parser.add_argument(
        "--format",
        choices=sorted(formats()),
        help="reader to use instead of guessing from the path",
    )
    parser.add_argument("--topic", help="point-cloud topic, when the recording has several")
