"""`rrtrack demo`: the main job on an embedded default recording (`rrtrack.demo`).

Makes (or reuses) a simulated case-1 OS1-32 recording in the cache folder, describes it, runs
the voting method on it and scores the tracks against the recording's ground truth.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def default_dir() -> Path:
    """`rrtrack.demo.default_dir()` (`$XDG_CACHE_HOME/rrtrack/demo`, or `~/.cache/rrtrack/demo`), for the help
    text without importing the simulator; `tests/test_startup.py` checks that the two agree."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rrtrack" / "demo"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("demo", help="the main job on an embedded default (a simulated case-1 recording)")
    p.add_argument("--out", metavar="DIR", help=f"folder for the demo files (default {default_dir()})")
    p.add_argument("--force", action="store_true", help="make the recording again even if it exists")
    return p


def run(args: argparse.Namespace) -> int:
    from rrtrack import demo
    from rrtrack.cli import info_cmd
    from rrtrack.cli.sim_cmd import progress_bar
    from rrtrack.io import open_source
    from rrtrack.sim.record import truth_csv_path

    out_dir = Path(args.out) if args.out else demo.default_dir()
    update, close = progress_bar("demo recording")
    try:
        path, made = demo.ensure_recording(out_dir, force=args.force, progress=update)
    finally:
        close()
    print(f"{'made' if made else 'reusing'} {path}")
    print(f"ground truth {truth_csv_path(path)}")
    reader = open_source(path)
    print(info_cmd.render(info_cmd.describe(reader.info(), info_cmd.gather(reader), None)))
    summary = demo.run_demo(path, out_dir)
    sc = summary["score"]
    assert isinstance(sc, dict)
    run_dir = out_dir / "run"
    print(f"ran the voting pipeline: {summary['frames']} frames at {summary['hz']} Hz, "
          f"{summary['tracks_total']} people tracked")
    print(f"against the ground truth (centre distance <= {sc['gate_m']} m): precision {sc['precision']:.3f}, "
          f"recall {sc['recall']:.3f}, F1 {sc['f1']:.3f}, identity switches {sc['id_switches']}")
    print(f"outputs: {run_dir / 'tracks.csv'}, {run_dir / 'summary.json'}, {run_dir / 'config.toml'}, "
          f"{run_dir / 'run.rrd'}, {run_dir / 'run.mcap'}")
    print(f"look at every stage, frame by frame: rrtrack replay {run_dir / 'run.mcap'}   (add --web on a machine without a display)")
    return 0
