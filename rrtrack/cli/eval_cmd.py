"""`rrtrack eval`: detection and tracking metrics of a run, and the papers' evaluation suite.

    rrtrack eval OUTDIR|TRACKS.csv [--gt GT] [--gate 0.3 --gate 0.5] [--json OUT.json]
    rrtrack eval --suite paper [-o docs/report] [--methods voting,svm,hybrid]
    rrtrack eval --kitti DIR                      rrtrack's tracker on KITTI PointRCNN detections

GT is a ground-truth CSV (the tracks columns with `visible_points` for `score`), a simulated recording (its ground-truth channel), an
OpenPCDet label folder (`labels/<stamp>.txt`, the Jaemin layout) or a KITTI tracking
`label_02/<seq>.txt`. Without --gt, the ground truth of the run's own input is used when it
has one (a simulated recording, or a capture folder with labels/).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from rrtrack.errors import ConfigError, InputNotFoundError


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("eval", help="detection and tracking metrics (P/R/F1, CLEAR MOT, IDF1, HOTA); the paper suite",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", nargs="?", metavar="OUTDIR|TRACKS.csv", help="a run folder (tracks.csv, summary.json) or a tracks CSV")
    p.add_argument("--gt", metavar="GT", help="ground truth (CSV, simulated .mcap, labels folder, KITTI label_02 file)")
    p.add_argument("--gate", type=float, action="append", metavar="M",
                   help="match gate in metres, bird's-eye centre distance (repeatable; default 0.3 and 0.5)")
    p.add_argument("--bands", default="5,10", metavar="R1,R2",
                   help="range band edges in metres for the per-range split (default 5,10: 0-5, 5-10, 10+ m; '' for none)")
    p.add_argument("--json", metavar="OUT.json", help="also write the metrics as JSON (default OUTDIR/eval.json for a run folder)")
    p.add_argument("--no-hota", action="store_true", help="skip HOTA (trackeval) even where installed")
    p.add_argument("--suite", metavar="NAME", help="run an evaluation suite: 'paper' (every method, simulated cases, "
                   "real captures, KITTI tracker-only) and write its report")
    p.add_argument("-o", "--out", metavar="DIR", default="docs/report", help="--suite: report folder (default docs/report)")
    p.add_argument("--work", metavar="DIR", help="--suite: folder for recordings and runs (default ~/.cache/rrtrack/suite)")
    p.add_argument("--data", metavar="DIR", help="--suite/--kitti: real captures (default $RRTRACK_DATA or ../shared/data)")
    p.add_argument("--methods", default="voting,svm,hybrid", help="--suite: methods to run (default voting,svm,hybrid)")
    p.add_argument("--sensors", default="os1-32,vlp-16", help="--suite: simulated sensors (default os1-32,vlp-16)")
    p.add_argument("--cases", help="--suite: simulated cases to run (default all; see rrtrack sim --list)")
    p.add_argument("--report-only", action="store_true", help="--suite: redraw the report from OUT/results.json")
    p.add_argument("--kitti", metavar="DIR", nargs="?", const="", help="score rrtrack's tracker alone on the KITTI "
                   "detections in DIR (default DATA/kitti-tracking-ped-labels)")
    return p


def _parse_bands(text: str) -> list[tuple[float, float]]:
    if not text.strip():
        return []
    try:
        edges = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError("--bands", f"{text!r} is not a comma-separated list of metres") from None
    if any(b <= a for a, b in zip(edges, edges[1:])) or any(e <= 0 for e in edges):
        raise ConfigError("--bands", f"{text!r}: edges must be positive and increasing")
    lo = [0.0, *edges]
    hi = [*edges, float("inf")]
    return list(zip(lo, hi))


def _gates(values: list[float] | None) -> tuple[float, ...]:
    gates = tuple(values) if values else (0.3, 0.5)
    if any(not (g > 0) for g in gates):
        raise ConfigError("--gate", f"gates must be positive metres, got {list(gates)}")
    return gates


def resolve_run(path: str) -> tuple[Path, dict[str, Any] | None]:
    """(tracks CSV, the run's summary.json content or None) for a run folder or a CSV."""
    p = Path(path)
    if p.is_dir():
        tracks = p / "tracks.csv"
        if not tracks.is_file():
            raise InputNotFoundError(p, "no tracks.csv in this folder", "give a run folder written by rrtrack run, or a tracks CSV")
        summary = p / "summary.json"
        return tracks, json.loads(summary.read_text()) if summary.is_file() else None
    if not p.is_file():
        raise InputNotFoundError(p, "no such file or folder")
    summary = p.parent / "summary.json"
    return p, json.loads(summary.read_text()) if summary.is_file() else None


def guess_truth(summary: dict[str, Any] | None) -> str | None:
    """The ground truth that comes with the run's input, if any."""
    if not summary or not summary.get("input"):
        return None
    src = Path(str(summary["input"]))
    from rrtrack.sim.record import truth_csv_path

    # `rrtrack sim` writes X.gt.csv beside X.mcap, and beside X.pcap (`--packets`)
    if src.suffix in (".mcap", ".pcap") and truth_csv_path(src).is_file():
        return str(truth_csv_path(src))
    if src.is_dir() and (src / "labels").is_dir():
        return str(src / "labels")
    return None


def run_section(summary: dict[str, Any] | None) -> dict[str, Any] | None:
    """Speed facts of the run (frames per second, per-stage ms) from its summary."""
    if not summary:
        return None
    stages = summary.get("stages") or {}
    return {"method": summary.get("method"), "frames": summary.get("frames"), "hz": summary.get("hz"),
            "pipeline_ms": summary.get("pipeline_ms"),
            "stages_ms_median": {k: v.get("ms_median") for k, v in stages.items()}}


def evaluate_run(run: str, gt: str | None, *, gates: tuple[float, ...], bands: list[tuple[float, float]],
                 hota: bool) -> dict[str, Any]:
    from rrtrack.eval.groundtruth import load_ground_truth, load_reports
    from rrtrack.eval.metrics import evaluate

    tracks, summary = resolve_run(run)
    gt = gt or guess_truth(summary)
    if gt is None:
        raise ConfigError("--gt", "no ground truth given", "pass --gt GT (CSV, simulated .mcap, labels folder, KITTI label_02)")
    result = evaluate(load_reports(tracks), load_ground_truth(gt), gates_m=gates, range_bands_m=bands, hota=hota)
    result["tracks_csv"] = str(tracks)
    result["ground_truth"] = str(gt)
    result["run"] = run_section(summary)
    return result


def run(args: argparse.Namespace) -> int:
    from rrtrack.eval import suite as suite_mod

    data = Path(args.data) if args.data else suite_mod.default_data_dir()
    if args.suite:
        return _run_suite(args, data)
    if args.kitti is not None:
        from rrtrack.eval.kitti import evaluate_kitti, summary

        folder = Path(args.kitti) if args.kitti else (data / suite_mod.KITTI if data else None)
        if folder is None or not folder.is_dir():
            raise InputNotFoundError(args.kitti or "kitti-tracking-ped-labels", "KITTI folder not found", "pass --kitti DIR")
        result = evaluate_kitti(folder)
        print(f"rrtrack's tracker on KITTI PointRCNN pedestrian detections, gate {result['gate_m']:g} m (camera x-z)")
        print(f"{'sequence':10s} {'MOTA':>7s} {'IDF1':>7s} {'ID sw.':>7s} {'HOTA':>7s}")
        for seq, r in summary(result).items():
            cells = [r[k] for k in ("mota", "idf1", "id_switches", "hota")]
            print(f"{seq:10s} " + " ".join(f"{c:7.3f}" if isinstance(c, float) else f"{str(c):>7s}" for c in cells))
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=1))
        return 0
    if not args.run:
        raise ConfigError("OUTDIR|TRACKS.csv", "nothing to evaluate", "give a run folder or tracks CSV, or --suite paper")
    from rrtrack.eval.metrics import format_table

    result = evaluate_run(args.run, args.gt, gates=_gates(args.gate), bands=_parse_bands(args.bands), hota=not args.no_hota)
    print(format_table(result))
    if result.get("run") and result["run"].get("hz"):
        r = result["run"]
        stages = ", ".join(f"{k} {v:.2f}" for k, v in r["stages_ms_median"].items() if v is not None)
        print(f"run: {r['frames']} frames at {r['hz']} Hz, pipeline median {r['pipeline_ms']['median']} ms ({stages} ms)")
    out = Path(args.json) if args.json else (Path(args.run) / "eval.json" if Path(args.run).is_dir() else None)
    if out is not None:
        out.write_text(json.dumps(result, indent=1))
        print(f"wrote {out}")
    return 0


def _run_suite(args: argparse.Namespace, data: Path | None) -> int:
    from rrtrack.eval import report
    from rrtrack.eval import suite as suite_mod

    suite_mod.check_suite(args.suite)
    out = Path(args.out)
    if args.report_only:
        results_path = out / "results.json"
        if not results_path.is_file():
            raise InputNotFoundError(results_path, "no results to draw", "run rrtrack eval --suite paper first")
        results = json.loads(results_path.read_text())
    else:
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        from rrtrack.types import METHOD_NAMES as METHODS

        unknown = [m for m in methods if m not in METHODS]
        if unknown or not methods:
            raise ConfigError("--methods", f"unknown method(s) {unknown or methods}", "known: " + ", ".join(METHODS))
        sensors = [s.strip() for s in args.sensors.split(",") if s.strip()]
        cases = [c.strip() for c in args.cases.split(",")] if args.cases else None
        work = Path(args.work) if args.work else suite_mod.default_work_dir()
        results = suite_mod.run_suite(out, work_dir=work, data_dir=data, methods=methods, sensors=sensors, cases=cases,
                                      progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    path = report.write_report(results, out)
    print(f"wrote {path} (and {len(list(out.glob('*.png')))} figures in {out})")
    return 0
