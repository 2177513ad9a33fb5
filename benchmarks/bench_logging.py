"""What the records cost: the whole `rrtrack run` without them, with the archive, the `.rrd`, both.

On the 300-frame OS1-32 benchmark recording (`rrtrack sim case4 --sensor os1-32 --duration 30`,
two people walking; the same file as bench_pipeline.py), each configuration is one call of
`rrtrack.run` (decode in its child process, the method, tracks.csv, summary.json, and the
records asked for), timed from the call to its return -- the record writer's start and its
last frame written included. Configurations are interleaved over `--repeats` rounds and the
median of each is printed, with its ratio against "without records" measured in the same run.
Also measured in the same rounds: "both" written in the run's own loop (`records_process=False`,
how every run wrote them before the record writer), the baseline the writer is judged against.

Target (issue 14): "both" >= 0.6x "without records". Also printed: the archive against the
input's size (target <= 1.05x), each stage's bytes per frame as published (voting paper Table
4, from summary.json), and the speed of reading the archive back (`rrtrack.replay.read_archive`).
Compile time is excluded: a short warm-up run precedes all timing. Only the PASS/FAIL lines
judge; the exit code is 0 either way.

    python benchmarks/bench_logging.py [--workdir DIR] [--repeats 3]

The recording is made in --workdir, or reused from there; without --workdir a temporary folder
is used.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import rrtrack
from rrtrack.replay import read_archive
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import write_recording
from rrtrack.sim.sensors import sensor_by_name

CASE, SENSOR, DURATION_S = "case4", "os1-32", 30.0
TARGET_RATIO, TARGET_SIZE_RATIO = 0.6, 1.05

# name -> rrtrack.run keyword arguments
CONFIGS = {
    "without records": {"archive": False, "rrd": False},
    "archive": {"archive": "full", "rrd": False},
    ".rrd": {"archive": False, "rrd": True},
    "both": {"archive": "full", "rrd": True},
    "both, in the run's loop": {"archive": "full", "rrd": True, "records_process": False},
}


def recording(workdir: Path) -> Path:
    path = workdir / f"{CASE}_{SENSOR}_{DURATION_S:g}s.mcap"
    if not path.exists():  # write_recording renames into place when complete: an existing file is whole
        write_recording(build_case(CASE, sensor_by_name(SENSOR, 1.2), seed=0, duration_s=DURATION_S), path)
    return path


def timed_run(rec: Path, out: Path, options: dict[str, object]) -> tuple[float, dict[str, object]]:
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    summary = rrtrack.run(rec, out, quiet=True, **options)  # type: ignore[arg-type]
    wall = time.perf_counter() - t0
    return int(summary["frames"]) / wall, summary


def chunk_payloads(archive: Path) -> list[bytes]:
    """The archive's chunks, uncompressed (one frame each)."""
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with archive.open("rb") as f:
        return [zstandard.ZstdDecompressor().decompress(r.data, max_output_size=r.uncompressed_size)
                for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]


def compression_table(chunks: list[bytes], repeats: int) -> None:
    """ms per frame and size against level 3, for zstd levels and lz4, chunks of 1 and of 10 frames."""
    import lz4.frame
    import zstandard

    raw = sum(len(c) for c in chunks)
    tens = [b"".join(chunks[i:i + 10]) for i in range(0, len(chunks), 10)]
    from rrtrack.sinks.archive.writer import ZSTD_PARAMS

    codecs = {"zstd, the archive's (ZSTD_PARAMS)": zstandard.ZstdCompressor(
        compression_params=zstandard.ZstdCompressionParameters(**ZSTD_PARAMS)).compress}
    codecs.update({f"zstd {level}": zstandard.ZstdCompressor(level=level).compress for level in (1, 2, 3, 5)})
    codecs["zstd 3, new context each"] = zstandard.compress  # what the mcap writer does by itself
    codecs["lz4"] = lz4.frame.compress
    rows = {}
    for name, compress in codecs.items():
        for per, payloads in (("1", chunks), ("10", tens)):
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                size = sum(len(compress(c)) for c in payloads)
                times.append((time.perf_counter() - t0) * 1e3 / len(chunks))
            rows[name, per] = (statistics.median(times), size / raw)
    ref = rows["zstd 3", "1"][1]
    print(f"\narchive chunk compression ({len(chunks)} frames, {raw / len(chunks) / 1e6:.2f} MB a frame uncompressed; "
          f"median of {repeats}):")
    print(f"  {'codec':<36}{'frames/chunk':>13}{'ms/frame':>10}{'size x level 3':>16}")
    for (name, per), (ms, ratio) in rows.items():
        print(f"  {name:<36}{per:>13}{ms:>10.2f}{ratio / ref:>16.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.workdir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rec = recording(work)
        timed_run(rec, work / "warm", {"archive": "full", "rrd": True, "frames": "0:30"})  # numba cache, imports
        fps: dict[str, list[float]] = {name: [] for name in CONFIGS}
        last: dict[str, dict[str, object]] = {}
        for _ in range(args.repeats):
            for name, options in CONFIGS.items():
                rate, last[name] = timed_run(rec, work / name.replace(" ", "_").replace(",", "").replace("'", ""), options)
                fps[name].append(rate)
        median = {name: statistics.median(values) for name, values in fps.items()}
        base = median["without records"]
        frames = last["both"]["frames"]
        print(f"recording: {rec.name}, {frames} frames, {rec.stat().st_size / 1e6:.1f} MB; "
              f"whole `rrtrack run`, median of {args.repeats} (interleaved)")
        print(f"  {'configuration':<26}{'frames/s':>10}{'x without':>11}   runs")
        for name in CONFIGS:
            runs = " ".join(f"{v:.1f}" for v in fps[name])
            print(f"  {name:<26}{median[name]:>10.1f}{median[name] / base:>11.2f}   {runs}")
        both_dir = work / "both"
        size_ratio = (both_dir / "run.mcap").stat().st_size / rec.stat().st_size
        print(f"  .rrd {(both_dir / 'run.rrd').stat().st_size / 1e6:.1f} MB, archive "
              f"{(both_dir / 'run.mcap').stat().st_size / 1e6:.1f} MB = {size_ratio:.3f}x the recording")

        t0 = time.perf_counter()
        n_back = sum(1 for _ in read_archive(both_dir / "run.mcap"))
        print(f"read_archive: {n_back / (time.perf_counter() - t0):.1f} frames/s")

        compression_table(chunk_payloads(both_dir / "run.mcap"), args.repeats)

        bandwidth: dict[str, dict[str, float]] = last["both"]["bandwidth"]  # type: ignore[assignment]
        print("\nbytes per stage as published (summary.json bandwidth, mean over frames):")
        print(f"  {'stage':<12}{'bytes/frame':>14}{'kB/s':>12}{'of input':>10}")
        for name, row in sorted(bandwidth.items(), key=lambda kv: -kv[1]["bytes_per_frame"]):
            share = row["share_of_input"]
            print(f"  {name:<12}{row['bytes_per_frame']:>14.0f}{row['bytes_per_s'] / 1e3:>12.1f}"
                  f"{share if share is not None else float('nan'):>10.4f}")
        print()
        ratio = median["both"] / base
        inline = median["both, in the run's loop"] / base
        print(f"{'PASS' if ratio >= TARGET_RATIO else 'FAIL'}: both records {median['both']:.1f} frames/s = {ratio:.2f}x "
              f"without ({base:.1f}) (target >= {TARGET_RATIO:g}x; in the run's loop: "
              f"{inline:.2f}x)")
        print(f"{'PASS' if size_ratio <= TARGET_SIZE_RATIO else 'FAIL'}: archive {size_ratio:.3f}x the recording "
              f"(target <= {TARGET_SIZE_RATIO:g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
