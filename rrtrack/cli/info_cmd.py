"""`rrtrack info INPUT`: what a recording holds, before anything is run on it."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from rrtrack.cli.common import add_input_arguments

if TYPE_CHECKING:
    from rrtrack.io import SourceInfo


@dataclass(slots=True)
class FrameStats:
    """Per-frame facts gathered in one streaming pass (constant memory per frame)."""

    points: list[int] = field(default_factory=list)
    stamps_ns: list[int] = field(default_factory=list)
    fields: tuple[str, ...] = ()
    shape: tuple[int, int] | None = None
    frame_id: str = ""
    #: What decoding raw packets found (model, return mode, packets lost ...), or None.
    packets: dict[str, object] | None = None


def gather(reader: object) -> FrameStats:
    from rrtrack.io.velodyne import PacketSource

    stats = FrameStats()
    for frame in reader.frames():  # type: ignore[attr-defined]
        stats.points.append(len(frame))
        stats.stamps_ns.append(frame.stamp_ns)
        if not stats.fields:
            stats.fields, stats.shape, stats.frame_id = frame.fields, frame.shape, frame.frame_id
    if isinstance(reader, PacketSource) and reader.packet_stats is not None:  # None: a bag's PointCloud2 topic
        stats.packets = reader.packet_stats.as_dict()
    return stats


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("info", help="topics, frames, points per frame, fields, duration and rate")
    add_input_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    return p


def describe(info: SourceInfo, stats: FrameStats | None, problem: str | None) -> dict[str, object]:
    out: dict[str, object] = {
        "input": str(info.path),
        "format": info.format,
        "topics": [
            {"name": t.name, "type": t.msgtype, "messages": t.count, "point_cloud": t.is_cloud, "note": t.note}
            for t in info.topics
        ],
        "topic": info.topic,
        "notes": list(info.notes),
    }
    if problem:
        out["problem"] = problem
        out["notes"] = [n for n in info.notes if n != problem]
    if stats is not None and stats.points:
        import numpy as np

        pts = np.asarray(stats.points)
        stamps = np.asarray(stats.stamps_ns, dtype=np.int64)
        duration_s = float(stamps.max() - stamps.min()) * 1e-9
        out.update(
            frames=len(pts),
            points_per_frame={"min": int(pts.min()), "median": float(np.median(pts)), "max": int(pts.max())},
            fields=list(stats.fields),
            organized=list(stats.shape) if stats.shape else None,
            frame_id=stats.frame_id,
            duration_s=round(duration_s, 3),
            rate_hz=round((len(pts) - 1) / duration_s, 3) if duration_s > 0 else None,
        )
        if stats.packets is not None:
            out["packets"] = stats.packets
    else:
        out["frames"] = 0
    return out


def render(d: dict[str, object]) -> str:
    from rrtrack.io.registry import description

    lines = [f"input     {d['input']}", f"format    {d['format']} ({description(str(d['format']))})"]
    topics = d["topics"]
    assert isinstance(topics, list)
    default_unit = {"pcd": "files", "arrays": "files", "ouster": "scans", "velodyne-pcap": "packets"}.get(str(d["format"]), "msgs")
    for i, t in enumerate(topics):
        # A pcap's data port counts full turns (its packets are in the type text).
        unit = "full turns" if d["format"] == "velodyne-pcap" and t["point_cloud"] else default_unit
        mark = "  <- read" if t["name"] == d.get("topic") else ""
        kind = "" if t["point_cloud"] else "  (not a point cloud)"
        lines.append(f"{'topics' if i == 0 else '':<10}{t['name']}  {t['type']}  {t['messages']} {unit}{kind}{mark}")
        if t["note"]:
            lines.append(f"{'':<12}{t['note']}")
    lines.append(f"frames    {d['frames']}")
    if d["frames"]:
        ppf = d["points_per_frame"]
        assert isinstance(ppf, dict)
        lines.append(f"points    min {ppf['min']}  median {ppf['median']:g}  max {ppf['max']} per frame")
        organized = d["organized"]
        shape = f"  (organized {organized[0]}x{organized[1]})" if organized else "  (unorganized)"  # type: ignore[index]
        lines.append(f"fields    {' '.join(d['fields'])}{shape}")  # type: ignore[arg-type]
        rate = f"{d['rate_hz']:.2f} Hz" if d["rate_hz"] else "n/a"
        lines.append(f"duration  {d['duration_s']:.2f} s   rate {rate}")
        packets = d.get("packets")
        if isinstance(packets, dict):
            said = f" (--sensor; the packets say {packets['packets_say']})" if "packets_say" in packets else ""
            lines.append(f"model     Velodyne {str(packets['model']).upper()}{said}   returns {packets['return_mode']}")
            port = f" on UDP port {packets['port']}" if "port" in packets else ""
            lines.append(f"packets   {packets['packets']} decoded{port}, {packets['packets_lost']} lost (azimuth gaps), "
                         f"{packets['partial_turns_dropped']} partial turn(s) dropped")
    if d.get("problem"):
        lines.append(f"problem   {d['problem']}")
    for note in d["notes"]:  # type: ignore[union-attr]
        lines.append(f"note      {note}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from rrtrack.errors import TopicError
    from rrtrack.io import open_source

    reader = open_source(args.input, format=args.format, topic=args.topic, sensor=args.sensor, meta=args.meta)
    info = reader.info()
    stats, problem = None, None
    try:
        stats = gather(reader)
    except TopicError as exc:
        if args.topic is not None:  # the user asked for something that is not there
            raise
        # No readable cloud topic: still describe what is there ("packets, not points").
        problem = exc.what + (f" ({exc.why})" if exc.why else "")
    d = describe(info, stats, problem)
    print(json.dumps(d, indent=2) if args.json else render(d))
    return 0
