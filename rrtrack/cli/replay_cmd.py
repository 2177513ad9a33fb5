"""`rrtrack replay FILE.mcap|FILE.rrd [--web] [--save OUT.rrd]`: open a run in the Rerun viewer.

* an rrtrack archive (`run.mcap`): read back into FrameResults and drawn through the same Rerun
  sink as a live run (one code path draws both); a stages archive's clouds are read from the
  recording it names (`--source PATH` when it moved; its content hash is checked first);
* any other recording rrtrack reads (a raw sensor MCAP, a bag ...): run through a method
  (`--method voting|svm|hybrid`, the library's run loop `rrtrack.runner.track`) as it is drawn;
* an `.rrd`: opened in the viewer as it is.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from rrtrack.cli.common import METHODS
from rrtrack.errors import ConfigError, InputNotFoundError, RrtrackError

if TYPE_CHECKING:
    from rrtrack.types import FrameResult


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("replay", help="open a run (archive .mcap, raw recording or .rrd) in the Rerun viewer")
    p.add_argument("input", metavar="FILE", help="run.mcap archive, a raw recording, or an .rrd")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead of opening a window")
    p.add_argument("--save", metavar="OUT.rrd", help="write an .rrd instead of opening a viewer")
    p.add_argument("--method", choices=METHODS, default="voting",
                   help="method a raw recording is run through (voting, svm or hybrid; default voting)")
    p.add_argument("--config", metavar="FILE", help="TOML config for running a raw recording through the method")
    p.add_argument("--topic", help="point-cloud topic of a raw recording")
    p.add_argument("--frames", metavar="A:B", help="replay frames A (inclusive) to B (exclusive) only")
    p.add_argument("--source", metavar="PATH", help="a stages archive's input recording, when it is no longer where "
                   "the run read it (its content hash is checked all the same)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def results(path: Path, *, config: str | None, topic: str | None, method: str = "voting",
            frames: str | None = None, source: str | None = None) -> Iterator[FrameResult]:
    """FrameResults of an archive, or of a raw recording run through `method`, frames A:B.

    An archive is checked now (a stages archive's source found and its hash checked), a raw
    recording when its first frame is asked for.
    """
    import itertools

    from rrtrack.replay import is_archive, open_archive
    from rrtrack.runner import frame_range, track

    start, stop = frame_range(frames)
    if path.suffix.lower() == ".mcap" and is_archive(path):
        return itertools.islice(open_archive(path, source=source), start, stop)
    if source is not None:
        raise ConfigError("--source", f"{path} is not an rrtrack archive", "--source is for a stages archive's input")
    return track(path, method, config=config, topic=topic, frames=(start, stop))


def _viewer_binary() -> str:
    from rrtrack.sinks.rerun import rerun_binary

    return str(rerun_binary())


def _no_display() -> bool:
    return sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run(args: argparse.Namespace) -> int:
    from rrtrack.runner import frame_range

    path = Path(args.input)
    frame_range(args.frames)  # a bad range is refused before a viewer opens
    if not path.exists():
        raise InputNotFoundError(path, "no such file")
    if not args.save and not args.web and _no_display():
        raise RrtrackError(path, "no display to open a viewer on", "use --web to serve it on 127.0.0.1, or --save OUT.rrd")
    if path.suffix.lower() == ".rrd":
        import shutil
        import subprocess

        if args.save:
            shutil.copyfile(path, args.save)
            print(f"wrote {args.save}")
            return 0
        cmd = [_viewer_binary(), str(path)]
        if args.web:
            cmd[1:1] = ["--serve-web", "--bind", "127.0.0.1"]
            print("serving the web viewer on http://127.0.0.1:9090 (Ctrl-C to stop)", file=sys.stderr)
        return subprocess.call(cmd)

    from tqdm import tqdm

    from rrtrack.replay import archive_metadata
    from rrtrack.sinks.rerun import RerunSink

    meta = archive_metadata(path) if path.suffix.lower() == ".mcap" else None
    recording_id = (meta or {}).get("recording_id") or None  # the live run's: same record again
    # Before the sink: a stages archive whose source is missing or changed writes nothing.
    frames = results(path, config=args.config, topic=args.topic, method=args.method, frames=args.frames, source=args.source)
    sink = RerunSink(args.save, spawn=not args.save and not args.web, serve_web=bool(args.web), recording_id=recording_id)
    if sink.web_url:
        print(f"Rerun web viewer: {sink.web_url}", file=sys.stderr)
    n = 0
    with sink:
        for result in tqdm(frames, unit="frame", desc="rrtrack replay",
                           disable=True if args.quiet else None, leave=False):
            sink.write(result)
            n += 1
    print(f"replayed {n} frames" + (f" into {args.save}" if args.save else ""))
    if args.web:
        print("the web viewer keeps serving; Ctrl-C to stop", file=sys.stderr)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            sink.stop_server()
    return 0
