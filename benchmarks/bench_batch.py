"""`rrtrack batch` against serial `rrtrack run`s, and one long recording split against unsplit.

    python benchmarks/bench_batch.py [--recordings 8] [--duration 20] [--long 600] [--split 60] [--work DIR] [--repeat 1]

1. N simulated recordings (OS1-32, cases in turn, seed k): `rrtrack run` of each, one after the
   other, against `rrtrack batch --workers 2` of all: whole-process wall time of each (every
   process started from the shell, imports and Dask start-up included), the ratio, and that every
   tracks.csv is byte-identical.
2. One long recording (`--long` s of case 4): `rrtrack run` against `rrtrack batch --split-s`:
   wall time ratio, F1 and IDF1 of each (rrtrack's evaluation, gate 0.5 m).

Recordings are kept in --work and reused. Medians over --repeat runs; this machine is shared.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = ("case1", "case4", "case6", "side_by_side", "case2", "stop_and_stay", "case3", "non_person_motion")


def _rrtrack(*args: str) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "rrtrack.cli.main", *args], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def _make(path: Path, case: str, seed: int, duration_s: float) -> Path:
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "rrtrack.cli.main", "sim", case, "--seed", str(seed), "--duration",
                        str(duration_s), "-o", str(path)], check=True, stdout=subprocess.DEVNULL)
    return path


def _scores(tracks_csv: Path, truth_csv: Path) -> tuple[float, float]:
    from rrtrack.eval.suite import score_run

    gate = score_run(tracks_csv, str(truth_csv))["gates"]["0.5"]
    return gate["detection"]["f1"], gate["identity"]["idf1"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recordings", type=int, default=8)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--long", type=float, default=600.0)
    ap.add_argument("--split", type=float, default=60.0)
    ap.add_argument("--work", type=Path)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        inputs = work / "many"
        inputs.mkdir(parents=True, exist_ok=True)
        recs = [_make(inputs / f"r{k}.mcap", CASES[k % len(CASES)], k, args.duration) for k in range(args.recordings)]
        serial, batch = [], []
        for rep in range(args.repeat if recs else 0):
            t = 0.0
            for r in recs:
                t += _rrtrack("run", str(r), "-o", str(work / "serial" / r.stem), "--no-archive", "--no-rrd", "--quiet")
            serial.append(t)
            batch.append(_rrtrack("batch", str(inputs), "-o", str(work / "batch"), "--workers", "2", "--archive", "none",
                                  "--quiet", "--force"))
        if recs:
            same = all((work / "serial" / r.stem / "tracks.csv").read_bytes()
                       == (work / "batch" / r.stem / "tracks.csv").read_bytes() for r in recs)
            s, b = statistics.median(serial), statistics.median(batch)
            print(f"{args.recordings} recordings x {args.duration:g} s (OS1-32): serial rrtrack run {s:.1f} s, "
                  f"rrtrack batch --workers 2 {b:.1f} s: speed-up {s / b:.2f}x; tracks.csv identical: {same}")
        if args.long > 0:
            long = _make(work / "long" / "long.mcap", "case4", 0, args.long)
            truth = long.with_suffix(".gt.csv")
            t_run = _rrtrack("run", str(long), "-o", str(work / "long_run"), "--no-archive", "--no-rrd", "--quiet")
            t_split = _rrtrack("batch", str(long), "-o", str(work / "long_split"), "--workers", "2", "--archive", "none",
                               "--split-s", str(args.split), "--quiet", "--force")
            f1_a, id_a = _scores(work / "long_run" / "tracks.csv", truth)
            f1_b, id_b = _scores(work / "long_split" / "long" / "tracks.csv", truth)
            print(f"one {args.long:g} s recording (case 4): rrtrack run {t_run:.1f} s, batch --split-s {args.split:g} "
                  f"--workers 2 {t_split:.1f} s: speed-up {t_run / t_split:.2f}x; F1 {f1_a:.3f} -> {f1_b:.3f} "
                  f"(diff {f1_b - f1_a:+.4f}), IDF1 {id_a:.3f} -> {id_b:.3f} (diff {id_b - id_a:+.4f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
