"""`rrtrack batch INPUT... -o OUTDIR`: many recordings (and long ones in segments) on Dask workers."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rrtrack.cli.common import METHODS


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "batch", help="run many recordings on Dask workers (resumable); OUTDIR/<name>/ each, OUTDIR/batch.csv",
        description="Run every recording the INPUTs name, one Dask task each, into OUTDIR/<name>/ (what `rrtrack run` "
                    "writes). INPUTs are recordings, folders (searched), globs, or .txt lists of them. A rerun skips "
                    "recordings whose outputs are complete and whose input, configuration and rrtrack version are "
                    "unchanged. OUTDIR/batch.csv has one row per recording; people_over_time.png and occupancy.png "
                    "are beside it. Exit code 1 when any recording failed.")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="recording, folder, glob ('day*/*.mcap') or a .txt list")
    p.add_argument("-o", "--out", metavar="OUTDIR", required=True, help="output folder")
    p.add_argument("--method", choices=METHODS, default="voting", help="method, as for rrtrack run (default voting)")
    p.add_argument("--config", metavar="FILE", help="TOML file overriding any configuration field (every recording)")
    p.add_argument("--topic", help="point-cloud topic, when the recordings have several")
    p.add_argument("--format", help="reader to use instead of guessing from each path")
    p.add_argument("--sensor", metavar="MODEL", help="model of raw Velodyne packets, as for rrtrack run")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="an existing Dask scheduler (tcp://host:8786); its workers must see INPUTs and OUTDIR "
                            "at the same paths")
    p.add_argument("--archive", choices=("none", "stages", "full"), default="stages",
                   help="per-recording archive: stages (default: every stage's records, the input named, not copied), "
                        "full (with a copy of every input cloud) or none")
    p.add_argument("--rrd", action="store_true", help="also write each recording's run.rrd (Rerun record)")
    p.add_argument("--split-s", type=float, metavar="S",
                   help="cut each recording in segments of S seconds run in parallel (tracks joined across the cuts)")
    p.add_argument("--warmup-s", type=float, metavar="S",
                   help="--split-s: seconds run before each segment to learn the background and confirm tracks")
    p.add_argument("--force", action="store_true", help="redo recordings whose outputs are complete and current")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def run(args: argparse.Namespace) -> int:
    from rrtrack.batch.engine import run_batch
    from rrtrack.batch.inputs import find_recordings
    from rrtrack.batch.job import JobSpec
    from rrtrack.errors import ConfigError

    if args.split_s is not None and not args.split_s > 0:
        raise ConfigError("--split-s", f"{args.split_s} is not a positive number of seconds")
    if args.warmup_s is not None and not args.warmup_s >= 0:
        raise ConfigError("--warmup-s", f"{args.warmup_s} is not a number of seconds >= 0")
    if args.config is not None:  # checked once here, not failed N times on the workers
        from rrtrack import config as config_mod

        config_mod.load(args.config)
    recordings = find_recordings(args.inputs)
    out = Path(args.out)
    template = JobSpec(name="", input="", outdir="", method=args.method,
                       config_path=str(Path(args.config).resolve()) if args.config else None, archive=args.archive,
                       rrd=args.rrd, topic=args.topic, fmt=args.format, sensor=args.sensor, force=args.force,
                       split_s=args.split_s, warmup_s=args.warmup_s)
    print(f"{len(recordings)} recording(s) -> {out}/", file=sys.stderr)
    rows = run_batch(recordings, out, template=template, workers=args.workers, scheduler=args.scheduler, quiet=args.quiet,
                     say=lambda line: print(line, file=sys.stderr))
    counts = {k: sum(r["status"] == k for r in rows) for k in ("done", "skipped", "failed")}
    for r in rows:
        if r["status"] == "failed":
            print(f"failed: {r['recording']}: {r['reason']}", file=sys.stderr)
    print(f"{counts['done']} done, {counts['skipped']} skipped (finished before), {counts['failed']} failed; "
          f"summary {out / 'batch.csv'}", file=sys.stderr)
    return 1 if counts["failed"] else 0
