"""`rrtrack run INPUT -o OUTDIR`: detect and track people; write tracks.csv, summary.json, config.toml."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rrtrack.cli.common import METHODS, add_input_arguments


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("run", help="detect and track people; write tracks.csv, summary.json, config.toml")
    add_input_arguments(p)
    p.add_argument("-o", "--out", metavar="OUTDIR", default="rrtrack-out", help="output folder (default ./rrtrack-out)")
    p.add_argument("--method", choices=METHODS, default="voting",
                   help="voting (Gomez et al. 2023, default), svm (online SVM, Yan et al. 2017) or hybrid "
                        "(adaptive-clustering ROIs into the voting classifiers)")
    p.add_argument("--svm-model", metavar="FILE", help="--method svm: start from this saved classifier "
                   "(OUTDIR/svm_model.npz of an earlier run) instead of the bundled seed")
    p.add_argument("--config", metavar="FILE", help="TOML file overriding any configuration field")
    p.add_argument("--frames", metavar="A:B", help="process input frames A (inclusive) to B (exclusive)")
    p.add_argument("--duration", metavar="S", type=float,
                   help="stop after S seconds (a live source runs until Ctrl-C, SIGTERM, --duration or --frames)")
    view = p.add_mutually_exclusive_group()
    view.add_argument("--viewer", action="store_true", help="stream to a live Rerun viewer while running")
    view.add_argument("--web", action="store_true", help="serve the Rerun web viewer on 127.0.0.1 while running")
    kept = p.add_mutually_exclusive_group()
    kept.add_argument("--archive", choices=("full", "stages"),
                      help="what OUTDIR/run.mcap keeps: full (default; every stage and a copy of every input cloud) or "
                           "stages (every stage, naming the input by path and content hash instead of copying its "
                           "clouds: `rrtrack replay` reads them from the input)")
    kept.add_argument("--no-archive", action="store_true", help="do not write OUTDIR/run.mcap (the archive of every stage)")
    p.add_argument("--no-rrd", action="store_true", help="do not write OUTDIR/run.rrd")
    p.add_argument("--publish", action="store_true",
                   help="serve the run live to Foxglove over WebSocket (layout: blueprints/foxglove.json)")
    p.add_argument("--publish-port", type=int, default=8765, metavar="PORT", help="--publish port (default 8765; 0: any free port)")
    p.add_argument("--publish-host", default="127.0.0.1", metavar="HOST",
                   help="--publish address (default 127.0.0.1, this machine only; 0.0.0.0 exposes it to the network)")
    p.add_argument("--tracks-out", metavar="FILE",
                   help="also write the tracks as JSON lines, one per frame, flushed as they come ('-': standard output)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    from rrtrack import runner

    out = Path(args.out)
    # With the tracks on stdout, everything else goes to stderr.
    say = sys.stderr if args.tracks_out == "-" else sys.stdout
    s = runner.run(args.input, out, fmt=args.format, topic=args.topic, config_path=args.config, frames=args.frames,
                   quiet=args.quiet, method=args.method, archive=False if args.no_archive else args.archive or "full", rrd=not args.no_rrd,
                   viewer=args.viewer, web=args.web, svm_model=args.svm_model, duration_s=args.duration,
                   sensor=args.sensor, meta=args.meta, tracks_out=args.tracks_out,
                   publish_port=args.publish_port if args.publish else None, publish_host=args.publish_host,
                   on_publish_url=lambda url, app: print(f"Foxglove WebSocket: {url} (or open {app})", file=sys.stderr),
                   on_web_url=lambda url: print(f"Rerun web viewer: {url}", file=sys.stderr))
    print(f"{s['frames']} frames at {s['hz']} Hz (pipeline median {s['pipeline_ms']['median']} ms/frame), "
          f"{s['tracks_total']} people tracked", file=say)
    written = [out / n for n in ("tracks.csv", "summary.json", "config.toml", "run.mcap", "run.rrd") if (out / n).exists()]
    print("wrote " + ", ".join(str(p) for p in written), file=say)
    if (out / "run.rrd").exists():
        print(f"open it with: rrtrack replay {out / 'run.rrd'}   (or replay the archive: rrtrack replay {out / 'run.mcap'})",
              file=say)
    for w in dict.fromkeys(str(w) for w in s.get("warnings", [])):  # type: ignore[union-attr]
        if "background learned" not in w and "dropped at the input" not in w:
            print(f"warning: {w}", file=sys.stderr)
    if dropped := (s.get("live") or {}).get("dropped_scans", 0):  # one line, not one per gap
        print(f"warning: {dropped} scan(s) dropped at the input (the method fell behind the sensor)", file=sys.stderr)
    return 0
