"""`rrtrack run` on a simulated OS1-32 recording: frames/s, per-frame pipeline time, memory.

Targets (issue 4): end to end (decode + pipeline + tracks CSV) >= 150 frames/s, pipeline p99
<= 15 ms per frame, memory flat over a 3000-frame recording. Printed as medians of repeated runs
and as ratios against baselines measured in the same run:
  * `decode only`: iterating the recording's Frames without the pipeline (the floor);
  * `naive`: the same frames through the pipeline with its numba kernels swapped for the
    straightforward numpy/scipy versions in naive_stages.py (results must match: rows printed);
  * memory: traced allocations after 300 vs 3000 frames of one pipeline, fed by looping the
    recording's 300 decoded frames (re-stamped), so no 1.5 GB file is needed.
Per-frame pipeline time is the sum of the FrameResult stage times, as summary.json reports it;
one extra in-memory pass splits off the background-learning frames (p99 without them, and the
stage medians over them). Compile time is excluded: a short warm-up run (numba compile or cache
load) precedes all timing. Only the PASS/FAIL lines judge; the exit code is 0 either way.

    python benchmarks/bench_pipeline.py [--workdir DIR] [--repeats 3] [--warmup-frames 30] [--memory-frames 3000]

The recording (`rrtrack sim case4 --sensor os1-32 --duration 30`, two people walking) is made in
--workdir, or reused from there when it exists; without --workdir a temporary folder is used.
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import statistics
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Iterator
from contextlib import nullcontext
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rrtrack import config as config_mod  # noqa: E402
from rrtrack.io import open_source  # noqa: E402
from rrtrack.methods import make_method  # noqa: E402
from rrtrack.runner import run as run_pipeline  # noqa: E402
from rrtrack.sim.cases import build_case  # noqa: E402
from rrtrack.sim.record import write_recording  # noqa: E402
from rrtrack.sim.sensors import sensor_by_name  # noqa: E402
from rrtrack.types import Frame  # noqa: E402

from naive_stages import naive_kernels  # noqa: E402

CASE, SENSOR, DURATION_S = "case4", "os1-32", 30.0
TARGET_FPS, TARGET_P99_MS = 150.0, 15.0
FLAT_RATIO = 1.2  # traced memory after 3000 frames over after 300, peak and current: flat below this


def recording(workdir: Path) -> tuple[Path, bool]:
    """The case-4 recording in `workdir`, made unless already there; (path, made now)."""
    path = workdir / f"{CASE}_{SENSOR}_{DURATION_S:g}s.mcap"
    if path.exists():  # write_recording renames into place when complete: an existing file is whole
        return path, False
    write_recording(build_case(CASE, sensor_by_name(SENSOR, 1.2), seed=0, duration_s=DURATION_S), path)
    return path, True


@dataclasses.dataclass
class RunStats:
    """Medians over repeats of one `rrtrack run` configuration."""

    fps: float
    pipeline_median_ms: float
    pipeline_p99_ms: float
    pipeline_mean_ms: float
    stage_median_ms: dict[str, float]
    stage_p99_ms: dict[str, float]
    frames: int
    csv_rows: int
    csv_text: str
    people: int


def timed_runs(path: Path, out: Path, *, repeats: int, warmup_frames: int) -> RunStats:
    """`run_pipeline` on the whole recording `repeats` times after a short warm-up run."""
    run_pipeline(str(path), out, frames=f"0:{warmup_frames}", quiet=True)
    walls, summaries = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        summaries.append(run_pipeline(str(path), out, quiet=True))
        walls.append(time.perf_counter() - t0)
    frames = int(summaries[-1]["frames"])  # type: ignore[arg-type]
    stages = list(summaries[-1]["stages"])  # type: ignore[arg-type]
    med = statistics.median
    csv_text = (out / "tracks.csv").read_text()
    return RunStats(
        fps=med(frames / w for w in walls),
        pipeline_median_ms=med(s["pipeline_ms"]["median"] for s in summaries),  # type: ignore[index]
        pipeline_p99_ms=med(s["pipeline_ms"]["p99"] for s in summaries),  # type: ignore[index]
        pipeline_mean_ms=med(s["pipeline_ms"]["mean"] for s in summaries),  # type: ignore[index]
        stage_median_ms={n: med(s["stages"][n]["ms_median"] for s in summaries) for n in stages},  # type: ignore[index]
        stage_p99_ms={n: med(s["stages"][n]["ms_p99"] for s in summaries) for n in stages},  # type: ignore[index]
        frames=frames, csv_rows=csv_text.count("\n") - 1, csv_text=csv_text,
        people=int(summaries[-1]["tracks_total"]),  # type: ignore[arg-type]
    )


def in_memory_pass(frames: list[Frame]) -> tuple[float, int, dict[str, float]]:
    """One pass of a fresh pipeline over the decoded frames: p99 of per-frame pipeline ms (sum
    of stages) once the background is learned, the number of learning frames left out, and the
    per-stage median ms over those learning frames (every point above the floor is an ROI then)."""
    pipeline = make_method("voting", config_mod.load(None))
    totals: list[float] = []
    learning: dict[str, list[float]] = {}
    for frame in frames:
        result = pipeline.process(frame)
        if result.records is None or result.background_learning:  # the floor wait and background learning
            for st in result.stages:
                learning.setdefault(st.name, []).append(st.ms)
        else:
            totals.append(sum(st.ms for st in result.stages))
    n_learning = len(next(iter(learning.values()), []))
    return float(np.percentile(totals, 99)), n_learning, {k: statistics.median(v) for k, v in learning.items()}


def decode_fps(path: Path, repeats: int) -> float:
    times, n = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        n = sum(1 for _ in open_source(path).frames())
        times.append(time.perf_counter() - t0)
    return n / statistics.median(times)


def looped(frames: list[Frame], count: int) -> Iterator[Frame]:
    """`count` frames cycling through `frames`, re-stamped so time and index keep increasing.

    At every wrap the people jump back to where they started: harmless for a memory check.
    """
    period_ns = int(np.median(np.diff([f.stamp_ns for f in frames]))) if len(frames) > 1 else 100_000_000
    t0 = frames[0].stamp_ns
    for i in range(count):
        yield dataclasses.replace(frames[i % len(frames)], stamp_ns=t0 + i * period_ns, index=i)


def rss_mb() -> float:
    """Resident set size now, MB (Linux /proc; falls back to the peak)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * resource.getpagesize() / 1e6
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def memory_check(frames: list[Frame], count: int, probe: int) -> dict[int, tuple[float, float, float, float, float]]:
    """After `probe` and after `count` frames of one fresh pipeline: traced memory (current,
    peak MB), RSS (now, peak MB) and the median pipeline ms of the last `probe` frames."""
    marks: dict[int, tuple[float, float, float, float, float]] = {}
    tracemalloc.start()  # after decoding: the held frames are not counted, only what the pipeline allocates
    pipeline = make_method("voting", config_mod.load(None))
    window: list[float] = []
    for frame in looped(frames, count):
        result = pipeline.process(frame)
        window.append(sum(s.ms for s in result.stages))
        del window[:-probe]
        if frame.index + 1 in (probe, count):
            cur, peak = tracemalloc.get_traced_memory()
            marks[frame.index + 1] = (cur / 1e6, peak / 1e6, rss_mb(),
                                          resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3, statistics.median(window))
    tracemalloc.stop()
    return marks


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", type=Path, help="folder for (or with) the recording; default a temporary folder")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmup-frames", type=int, default=30)
    ap.add_argument("--memory-frames", type=int, default=3000)
    args = ap.parse_args()
    with (nullcontext(str(args.workdir)) if args.workdir else tempfile.TemporaryDirectory()) as work, \
            tempfile.TemporaryDirectory() as out:
        Path(work).mkdir(parents=True, exist_ok=True)
        path, made = recording(Path(work))
        frames = list(open_source(path).frames())
        points = statistics.mean(len(f) for f in frames)
        size_mb = path.stat().st_size / 1e6
        dec = decode_fps(path, args.repeats)
        numba = timed_runs(path, Path(out) / "numba", repeats=args.repeats, warmup_frames=args.warmup_frames)
        numba_learned_p99, learning, numba_learn_ms = in_memory_pass(frames)
        with naive_kernels() as patched:
            naive = timed_runs(path, Path(out) / "naive", repeats=args.repeats, warmup_frames=args.warmup_frames)
            naive_learned_p99, _, _ = in_memory_pass(frames)
        mem = memory_check(frames, args.memory_frames, probe=len(frames))

    n = len(frames)
    print(f"recording: {CASE} {SENSOR} {DURATION_S:g} s, {n} frames, {points:.0f} points/frame, "
          f"{size_mb:.0f} MB ({'made' if made else 'reused'}: {path})")
    print(f"timing: medians of {args.repeats} runs of run_pipeline (decode + pipeline + tracks.csv + summary); "
          f"compile time excluded ({args.warmup_frames}-frame warm-up run first)")
    kernels = sorted({p.rsplit(".", 1)[1] for p in patched})
    modules = sorted({p.rsplit(".", 1)[0].removeprefix("rrtrack.") for p in patched})
    print(f"naive = numpy/scipy kernels patched into {len(patched)} names: {', '.join(kernels)} in {', '.join(modules)}")
    print()
    w = 26
    print(f"{'':{w}} {'numba':>9} {'naive':>9} {'naive/numba':>11}   (time ratios)")
    print(f"{'end-to-end frames/s':{w}} {numba.fps:9.1f} {naive.fps:9.1f} {numba.fps / naive.fps:11.2f}   "
          f"(decode only {dec:.0f} frames/s)")
    print(f"{'pipeline ms/frame median':{w}} {numba.pipeline_median_ms:9.2f} {naive.pipeline_median_ms:9.2f} "
          f"{naive.pipeline_median_ms / numba.pipeline_median_ms:11.2f}")
    print(f"{'pipeline ms/frame p99':{w}} {numba.pipeline_p99_ms:9.2f} {naive.pipeline_p99_ms:9.2f} "
          f"{naive.pipeline_p99_ms / numba.pipeline_p99_ms:11.2f}")
    print(f"{'pipeline ms/frame mean':{w}} {numba.pipeline_mean_ms:9.2f} {naive.pipeline_mean_ms:9.2f} "
          f"{naive.pipeline_mean_ms / numba.pipeline_mean_ms:11.2f}")
    print(f"{'  p99 once learned':{w}} {numba_learned_p99:9.2f} {naive_learned_p99:9.2f} "
          f"{naive_learned_p99 / numba_learned_p99:11.2f}   (one more pass; first {learning} learning frames left out)")
    print(f"{'tracks.csv rows':{w}} {numba.csv_rows:9d} {naive.csv_rows:9d} "
          f"{'identical' if numba.csv_text == naive.csv_text else 'DIFFERENT':>11}")
    print(f"{'people (track ids)':{w}} {numba.people:9d} {naive.people:9d}")
    print()
    total = sum(numba.stage_median_ms.values())
    print(f"{'stage ms':{w}} {'numba':>9} {'share':>6} {'p99':>7} {'learning':>9} {'naive':>9} {'naive/numba':>11}")
    for name, ms in numba.stage_median_ms.items():
        nv = naive.stage_median_ms.get(name, float("nan"))
        print(f"{'  ' + name:{w}} {ms:9.3f} {ms / total:6.0%} {numba.stage_p99_ms[name]:7.2f} "
              f"{numba_learn_ms.get(name, float('nan')):9.2f} {nv:9.3f} {nv / ms if ms > 0 else float('nan'):11.2f}")
    print(f"  (medians over all frames, except p99, and learning = median over the {learning} learning frames, numba)")
    print()
    a, b = mem[n], mem[args.memory_frames]
    peak_ratio, cur_ratio = b[1] / a[1], b[0] / a[0]
    print(f"memory, one pipeline fed {args.memory_frames} frames by looping the {n} decoded ones (re-stamped; the "
          f"people jump back at each wrap, fine for memory)")
    print(f"{'':{w}} {'@' + str(n):>9} {'@' + str(args.memory_frames):>9} {'ratio':>7}")
    print(f"{'traced peak MB':{w}} {a[1]:9.1f} {b[1]:9.1f} {peak_ratio:7.2f}")
    print(f"{'traced current MB':{w}} {a[0]:9.1f} {b[0]:9.1f} {cur_ratio:7.2f}")
    print(f"{'RSS now / peak MB':{w}} {a[2]:4.0f}/{a[3]:4.0f} {b[2]:4.0f}/{b[3]:4.0f} {b[3] / a[3]:7.2f}   "
          f"(whole process, incl. held frames)")
    print(f"{'pipeline ms, last ' + str(n) + ' med':{w}} {a[4]:9.2f} {b[4]:9.2f} {b[4] / a[4]:7.2f}   (under tracemalloc)")
    print()
    print(f"end-to-end >= {TARGET_FPS:g} frames/s median -> {verdict(numba.fps >= TARGET_FPS)}   ({numba.fps:.1f})")
    print(f"pipeline p99 <= {TARGET_P99_MS:g} ms -> {verdict(numba.pipeline_p99_ms <= TARGET_P99_MS)}   "
          f"({numba.pipeline_p99_ms:.2f} ms)")
    flat = max(peak_ratio, cur_ratio)
    print(f"memory flat (traced peak and current, {args.memory_frames}/{n} < {FLAT_RATIO}) -> "
          f"{verdict(flat < FLAT_RATIO)}   ({flat:.2f})")


if __name__ == "__main__":
    main()
