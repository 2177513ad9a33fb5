"""Logging cost: `rrtrack run` with the .rrd and the MCAP archive on a 300-frame OS1-32 recording.

Targets (issue 5): end to end (decode + pipeline + tracks CSV + summary + Rerun .rrd + MCAP
archive) >= 30 frames/s; the archive no larger than 1.5x the input recording. Also printed:
each sink's own cost per frame (median, p99), the archive's bytes per frame and per second of
each stage's output as published against the raw input cloud (voting paper Table 4), and the
speed of reading the archive back (`rrtrack.replay.read_archive`).

Baselines measured in the same run: the same loop without the two logging sinks (what logging
adds), and the pipeline alone on frames already in memory. Compile time is excluded: a short
warm-up run (numba compile or cache load) precedes all timing. Only the PASS/FAIL lines judge;
the exit code is 0 either way.

    python benchmarks/bench_logging.py [--workdir DIR] [--repeats 3]

The recording (`rrtrack sim case4 --sensor os1-32 --duration 30`, two people walking; the same
file as bench_pipeline.py) is made in --workdir, or reused from there; without --workdir a
temporary folder is used.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from rrtrack import config as config_mod
from rrtrack.io import open_source
from rrtrack.io.prefetch import prefetch
from rrtrack.methods import make_method
from rrtrack.replay import read_archive
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import write_recording
from rrtrack.sim.sensors import sensor_by_name
from rrtrack.sinks.archive import McapArchiveSink
from rrtrack.sinks.summary import SummarySink
from rrtrack.sinks.tracks_csv import TracksCsvSink

CASE, SENSOR, DURATION_S = "case4", "os1-32", 30.0
TARGET_FPS, TARGET_SIZE_RATIO = 30.0, 1.5


def recording(workdir: Path) -> Path:
    path = workdir / f"{CASE}_{SENSOR}_{DURATION_S:g}s.mcap"
    if not path.exists():  # write_recording renames into place when complete: an existing file is whole
        write_recording(build_case(CASE, sensor_by_name(SENSOR, 1.2), seed=0, duration_s=DURATION_S), path)
    return path


def run(path: Path, out: Path, *, logging: bool) -> dict[str, object]:
    """One `rrtrack run`-shaped pass (prefetched decode, pipeline, CSV, summary[, .rrd, archive])."""
    from rrtrack.sinks.rerun import RerunSink

    reader = open_source(path)
    topic = reader.info().topic or "/points"
    pipeline = make_method("voting", config_mod.load())
    out.mkdir(parents=True, exist_ok=True)
    rerun_ms: list[float] = []
    with ExitStack() as stack:
        csv = stack.enter_context(TracksCsvSink(out / "tracks.csv"))
        summary = stack.enter_context(SummarySink(out / "summary.json"))
        rerun = stack.enter_context(RerunSink(out / "run.rrd", recording_id="bench")) if logging else None
        archive = stack.enter_context(McapArchiveSink(out / "archive.mcap", input_topic=topic)) if logging else None
        t0 = time.perf_counter()
        frames = 0
        for frame in prefetch(reader.frames(), depth=4):
            result = pipeline.process(frame)
            csv.write(result)
            summary.write(result)
            if rerun is not None and archive is not None:
                t = time.perf_counter()
                rerun.write(result)
                rerun_ms.append((time.perf_counter() - t) * 1e3)
                archive.write(result)
            frames += 1
    wall = time.perf_counter() - t0  # sinks closed: .rrd flushed, archive finished
    return {"fps": frames / wall, "frames": frames, "archive": archive, "rerun_ms": rerun_ms, "out": out}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.workdir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rec = recording(work)
        # Warm-up: numba compile / cache load, rerun and protobuf imports.
        pipeline = make_method("voting", config_mod.load())
        frames = list(open_source(rec).frames())
        with McapArchiveSink(work / "warm.mcap") as sink:
            for f in frames[:30]:
                sink.write(pipeline.process(f))
        t0 = time.perf_counter()
        pipeline = make_method("voting", config_mod.load())
        for f in frames:
            pipeline.process(f)
        alone_fps = len(frames) / (time.perf_counter() - t0)

        plain = [run(rec, work / f"plain{i}", logging=False) for i in range(args.repeats)]
        logged = [run(rec, work / f"logged{i}", logging=True) for i in range(args.repeats)]
        best = logged[-1]
        sink: McapArchiveSink = best["archive"]  # type: ignore[assignment]
        out: Path = best["out"]  # type: ignore[assignment]
        fps_plain = statistics.median(r["fps"] for r in plain)  # type: ignore[misc]
        fps_logged = statistics.median(r["fps"] for r in logged)  # type: ignore[misc]
        size_ratio = (out / "archive.mcap").stat().st_size / rec.stat().st_size
        rerun_ms = np.asarray(best["rerun_ms"])
        write_ms = np.asarray(sink.write_ms)

        t0 = time.perf_counter()
        n_back = sum(1 for _ in read_archive(out / "archive.mcap"))
        replay_fps = n_back / (time.perf_counter() - t0)

        print(f"recording: {rec.name}, {len(frames)} frames, {rec.stat().st_size / 1e6:.1f} MB")
        print(f"pipeline alone (frames in memory):           {alone_fps:7.1f} frames/s")
        print(f"run without .rrd / archive (median of {args.repeats}):  {fps_plain:7.1f} frames/s")
        print(f"run with .rrd + archive (median of {args.repeats}):     {fps_logged:7.1f} frames/s")
        print(f"  Rerun sink   ms/frame: median {np.median(rerun_ms):6.2f}  p99 {np.percentile(rerun_ms, 99):6.2f}")
        print(f"  MCAP archive ms/frame: median {np.median(write_ms):6.2f}  p99 {np.percentile(write_ms, 99):6.2f}")
        print(f"  .rrd {(out / 'run.rrd').stat().st_size / 1e6:.1f} MB, archive {(out / 'archive.mcap').stat().st_size / 1e6:.1f} MB "
              f"= {size_ratio:.2f}x the recording")
        print(f"read_archive: {replay_fps:.1f} frames/s")
        stamps = [r.frame.stamp_ns for r in read_archive(out / "archive.mcap")]
        rate_hz = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9)
        raw = float(np.mean(sink.bytes_per_stage["input"]))
        print(f"\nbytes per stage as published (serialized messages, mean over frames; {rate_hz:.1f} Hz):")
        print(f"  {'stage':<12}{'bytes/frame':>14}{'kB/s':>12}{'of raw':>10}")
        for name, values in sorted(sink.bytes_per_stage.items(), key=lambda kv: -float(np.mean(kv[1]))):
            b = float(np.mean(values))
            print(f"  {name:<12}{b:>14.0f}{b * rate_hz / 1e3:>12.1f}{b / raw:>10.4f}")
        print()
        print(f"{'PASS' if fps_logged >= TARGET_FPS else 'FAIL'}: run with .rrd + archive {fps_logged:.1f} frames/s "
              f"(target >= {TARGET_FPS:g})")
        print(f"{'PASS' if size_ratio <= TARGET_SIZE_RATIO else 'FAIL'}: archive {size_ratio:.2f}x the recording "
              f"(target <= {TARGET_SIZE_RATIO:g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
