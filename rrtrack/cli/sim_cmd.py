"""`rrtrack sim CASE -o FILE.mcap`: a simulated recording with person ground truth.

    rrtrack sim --list                                  the cases
    rrtrack sim case2 -o case2.mcap [--sensor vlp-16] [--seed 3] [--duration 10]
    rrtrack sim case2 --picture case2.png [--picture-time 4.5]   one sweep as a picture
    rrtrack sim case2 --sensor vlp-16 --packets case2.pcap      raw VLP-16 UDP packets (+ case2.gt.csv)
    rrtrack sim all -o DIR [--picture DIR]              every case for both sensors
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from rrtrack.errors import ConfigError

if TYPE_CHECKING:
    from rrtrack.sim.record import RecordingSummary
    from rrtrack.sim.scene import Scenario


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "sim",
        help="synthetic recording with person ground truth (the paper's cases and more)",
        description="Simulate a LiDAR recording of a case: MCAP with PointCloud2 + ground truth, and FILE.gt.csv.",
    )
    p.add_argument("case", nargs="?", metavar="CASE", help="case name (see --list), or 'all' for every case")
    p.add_argument("-o", "--output", metavar="OUT", help="MCAP file to write (a folder for 'all')")
    p.add_argument("--sensor", default=None, help="os1-32 (default) or vlp-16; for CASE 'all': both, unless one is given")
    p.add_argument("--seed", type=int, default=0, help="random seed (people, paths, noise); default 0")
    p.add_argument("--duration", default=None, metavar="S", help="seconds to record (default: the case's length)")
    p.add_argument("--height", default="1.2", metavar="M", help="sensor height above the floor, metres (default 1.2)")
    p.add_argument("--picture", metavar="PNG", help="also draw one sweep (a folder for 'all')")
    p.add_argument("--picture-time", metavar="S", default=None, help="time of the pictured sweep (default: the case's highlight)")
    p.add_argument("--packets", metavar="PCAP", help="also (or only) write the raw VLP-16 UDP packets as a pcap "
                   "(needs --sensor vlp-16; same scene, same ground truth)")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    return p


def _number(text: str | None, option: str) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(option, f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise ConfigError(option, f"{text!r} is not a finite number")
    return value


def progress_bar(label: str) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    """A tqdm bar on stderr (silent when stderr is not a terminal)."""
    from tqdm import tqdm

    bar = tqdm(desc=label, unit="frame", file=sys.stderr, disable=None, leave=False)

    def update(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    return update, bar.close


def _record(scenario: Scenario, out: Path) -> RecordingSummary:
    from rrtrack.sim.record import write_recording

    if not out.parent.is_dir():
        raise ConfigError(out, "output folder does not exist")
    update, close = progress_bar(f"{scenario.case} {scenario.sensor.name}")
    try:
        summary = write_recording(scenario, out, progress=update)
    finally:
        close()
    print(f"wrote {summary.mcap_path} ({summary.frames} frames, {scenario.sensor.name} on {scenario.sensor.topic}, "
          f"{summary.points / max(summary.frames, 1):.0f} points/frame) and {summary.csv_path}")
    return summary


def _packets(scenario: Scenario, pcap: Path, *, truth: bool) -> None:
    from rrtrack.sim.packets import write_packets

    if not pcap.parent.is_dir():
        raise ConfigError(pcap, "output folder does not exist")
    update, close = progress_bar(f"{scenario.case} packets")
    try:
        summary = write_packets(scenario, pcap, truth=truth, progress=update)
    finally:
        close()
    csv = f" and {summary.csv_path}" if summary.csv_path is not None else ""
    print(f"wrote {summary.pcap_path} ({summary.data_packets} VLP-16 data packets to port 2368, "
          f"{summary.position_packets} position packets to port 8308, {summary.turns} turns){csv}")


def _picture(scenario: Scenario, png: Path, time_s: float | None) -> None:
    from rrtrack.sim.render import draw_frame
    from rrtrack.sim.simulate import render_frame

    t = scenario.highlight_s if time_s is None else time_s
    index = min(max(int(round(t * scenario.sensor.rate_hz)), 0), scenario.frame_count - 1)
    if not png.parent.is_dir():
        raise ConfigError(png, "picture folder does not exist")
    draw_frame(scenario, render_frame(scenario, index), png)
    print(f"wrote {png} (frame {index})")


def run(args: argparse.Namespace) -> int:
    from rrtrack.sim.cases import CASES, build_case
    from rrtrack.sim.sensors import SENSORS, sensor_by_name

    if args.list:
        width = max(len(n) for n in CASES)
        for name, spec in CASES.items():
            print(f"{name:<{width}}  {spec.default_duration_s:4.0f} s  {spec.description}")
        return 0
    if args.case is None:
        raise ConfigError("CASE", "no case given", "known cases: " + ", ".join(CASES) + ", all; see rrtrack sim --list")
    duration = _number(args.duration, "--duration")
    height = _number(args.height, "--height")
    picture_time = _number(args.picture_time, "--picture-time")
    if args.case == "all":
        if args.packets is not None:
            raise ConfigError("--packets", "packets are written for one case at a time", "name the case instead of 'all'")
        if args.output is None:
            raise ConfigError("-o", "'rrtrack sim all' needs -o DIR, the folder to write into")
        out_dir = Path(args.output)
        out_dir.mkdir(parents=True, exist_ok=True)
        pic_dir = Path(args.picture) if args.picture else None
        if pic_dir is not None:
            pic_dir.mkdir(parents=True, exist_ok=True)
        sensors = [args.sensor] if args.sensor not in (None, "all") else list(SENSORS)
        for sensor_name in sensors:
            sensor = sensor_by_name(sensor_name, height or 1.2)
            for name in CASES:
                scenario = build_case(name, sensor, seed=args.seed, duration_s=duration)
                _record(scenario, out_dir / f"{name}_{sensor.name}.mcap")
                if pic_dir is not None:
                    _picture(scenario, pic_dir / f"{name}_{sensor.name}.png", picture_time)
        return 0
    if args.sensor == "all":
        raise ConfigError("--sensor", "'all' makes both sensors' recordings of every case (rrtrack sim all -o DIR)",
                          f"for {args.case}, name one sensor: " + " or ".join(SENSORS))
    sensor = sensor_by_name(args.sensor or "os1-32", height or 1.2)
    scenario = build_case(args.case, sensor, seed=args.seed, duration_s=duration)
    if args.packets is not None and sensor.name != "vlp-16":
        raise ConfigError("--packets", f"raw packets are simulated for the vlp-16 only, not the {sensor.name}",
                          "add --sensor vlp-16")
    if args.output is None and args.picture is None and args.packets is None:
        raise ConfigError("-o", "nothing to write", "give -o FILE.mcap, --packets FILE.pcap and/or --picture PNG")
    if args.output is not None:
        _record(scenario, Path(args.output))
    if args.packets is not None:
        from rrtrack.sim.record import truth_csv_path

        pcap = Path(args.packets)
        # The cloud recording already wrote this very CSV when both share a stem.
        same_csv = args.output is not None and truth_csv_path(args.output).resolve() == truth_csv_path(pcap).resolve()
        _packets(scenario, pcap, truth=not same_csv)
    if args.picture is not None:
        _picture(scenario, Path(args.picture), picture_time)
    return 0
