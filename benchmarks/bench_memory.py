"""Memory: the resident memory of `rrtrack run` with both records and of `rrtrack replay --save`, over 10,000 frames.

Target: memory flat with both records on -- the resident memory of the whole process tree (the
command and its children: the prefetching reader, the record writer) grows <= 5 % after the first
500 frames, to the end of a 10,000-frame run, for (a) `rrtrack run REC -o OUT --archive full`
(tracks.csv, summary.json, run.mcap and run.rrd written; the CLI default) and (b) `rrtrack replay
OUT/run.mcap --save X.rrd --quiet` (the archive read back into an .rrd). Printed for each: frames,
wall time, the most RSS the first 500 frames took (the reference: a sample at frame 500 alone would
fall anywhere in the records' cycle of rows held before a chunk is written), the RSS at the last
frame and its maximum after frame 500, the growth over the reference to the last frame and to that
maximum (PASS/FAIL on the growth to the last frame), the split between the command's own process
and its children, and the RSS at every tenth of the frames. Only the PASS/FAIL lines judge; the
exit code is 0 either way.

RSS is psutil's, summed over the process and its children (recursive), sampled every 0.5 s on a
thread; only the samples taken while frames were processed count (not the imports before, nor
the close after: flush, footers). The frame a sample belongs to: for the run, the frame index on
the last line of its tracks.csv (the two people walk the whole time, so every frame has rows);
for the replay, which writes no tracks, its .rrd's size against the size it ends with (the
points are most of it, the same every frame). The commands are subprocesses, as a user runs them.

    python benchmarks/bench_memory.py [--work DIR] [--frames 10000] [--keep]

The recording (`rrtrack sim case4 --sensor vlp-16 --duration 1000`: two people walking round an
office, 10 Hz, 28,700 points a sweep; 4.55 GB for 10,000 frames, 0.46 MB a frame) is made in
--work, or reused from there (about 5 minutes to make). The outputs are as large (10,000 frames:
run.mcap 4.8 GB, run.rrd and the replay's .rrd 3.6 GB each); they are deleted at the end unless
--keep. Without --work a temporary folder is used. `--frames 2000` is a shorter check (its warm-up
is then 500 frames too: at most a quarter of the frames). A 10,000-frame check takes about 5
minutes on 2 CPUs (run ~3 min at ~55 frames/s, replay ~1.5 min).
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import psutil

CASE, SENSOR, RATE_HZ = "case4", "vlp-16", 10.0
WARM_FRAMES, TARGET_GROWTH = 500, 0.05
PERIOD_S = 0.5


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "rrtrack.cli.main", *args]


def recording(work: Path, frames: int) -> Path:
    """The simulated recording of at least `frames` frames (made once per work folder)."""
    duration = math.ceil(frames / RATE_HZ)
    path = work / f"{CASE}_{SENSOR}_{duration}s.mcap"
    if not path.exists():  # the simulator renames into place when complete: an existing file is whole
        print(f"making {path.name} (rrtrack sim {CASE} --sensor {SENSOR} --duration {duration}) ...", flush=True)
        subprocess.run(_cli("sim", CASE, "--sensor", SENSOR, "--duration", str(duration), "-o", str(path)), check=True,
                       stdout=subprocess.DEVNULL)
    return path


def last_frame(csv: Path) -> float | None:
    """The frame index on the last whole line of a tracks CSV (None before the first row)."""
    try:
        with csv.open("rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 4096))
            tail = f.read()
    except OSError:
        return None
    lines = tail.split(b"\n")[:-1]  # the part after the last newline is not whole yet
    for line in reversed(lines):
        head = line.split(b",", 1)[0]
        if head.isdigit():
            return float(head)
    return None


@dataclass(frozen=True, slots=True)
class Sample:
    t: float  # seconds since the command started
    progress: float | None  # what `progress()` said: a frame index, or bytes written (None: nothing yet)
    own: int  # RSS bytes of the command's process
    children: int  # RSS bytes of its children, summed

    @property
    def total(self) -> int:
        return self.own + self.children


class TreeSampler:
    """RSS of a process and its children every `PERIOD_S` on a thread, with the command's progress."""

    def __init__(self, pid: int, progress: Callable[[], float | None]) -> None:
        self.proc = psutil.Process(pid)
        self.progress = progress
        self.t0 = time.monotonic()
        self.samples: list[Sample] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                own = self.proc.memory_info().rss
                children = 0
                for c in self.proc.children(recursive=True):
                    try:
                        children += c.memory_info().rss
                    except psutil.Error:  # a child that just ended
                        pass
            except psutil.Error:  # the command ended
                return
            self.samples.append(Sample(time.monotonic() - self.t0, self.progress(), own, children))
            self._stop.wait(PERIOD_S)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


def file_size(path: Path) -> Callable[[], float | None]:
    def size() -> float | None:
        try:
            return float(path.stat().st_size)
        except OSError:
            return None
    return size


def measure(name: str, cmd: list[str], frames: int, progress: Callable[[], float | None],
            to_frame: Callable[[float], float]) -> dict[str, object]:
    """Run `cmd` to its end under a `TreeSampler`: the most RSS up to the warm-up frame, RSS at the last
    frame, the max after the warm-up, and at every tenth of the frames. `to_frame` turns a progress value into a frame (called
    once the command ended, when the size of its whole output is known)."""
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    sampler = TreeSampler(proc.pid, progress)
    out, err = proc.communicate()
    wall = time.monotonic() - t0
    sampler.stop()
    if proc.returncode != 0:
        raise RuntimeError(f"{name}: exit {proc.returncode}: {err.decode()[-1000:]}")
    # Only while frames were processed: not the start (imports, opening) nor the close (flush, footers).
    frame_of = [(to_frame(s.progress), s) for s in sampler.samples if s.progress is not None]
    running = [(f, s) for f, s in frame_of if f < 0.99 * frames]  # the last frames' samples may be the close's
    if not running:
        raise RuntimeError(f"{name}: no RSS sample taken while it ran")
    warm = min(WARM_FRAMES, frames // 4)
    # The reference: the most the first `warm` frames took (a sample at frame 500 alone would fall
    # anywhere in the records' cycle of pending rows); growth is what the run took beyond it.
    first = [s for f, s in running if f <= warm] or [running[0][1]]
    after = [s for f, s in running if f > warm] or [running[-1][1]]
    at_warm, end = max(first, key=lambda s: s.total), after[-1]
    peak = max(after, key=lambda s: s.total)
    profile = [next((s.total for f, s in running if f >= frames * k / 10), end.total) for k in range(1, 10)] + [end.total]
    return {"name": name, "wall": wall, "frames": frames, "warm": warm, "samples": len(running), "at_warm": at_warm,
            "end": end, "peak": peak, "growth": end.total / at_warm.total - 1, "peak_growth": peak.total / at_warm.total - 1,
            "profile": profile}


def _mb(n: int) -> str:
    return f"{n / 1e6:8.1f}"


def report(r: dict[str, object]) -> None:
    at_warm, end, peak = r["at_warm"], r["end"], r["peak"]
    assert isinstance(at_warm, Sample) and isinstance(end, Sample) and isinstance(peak, Sample)
    print(f"{r['name']}: {r['frames']} frames in {r['wall']:.0f} s ({r['frames'] / r['wall']:.1f} frames/s), "  # type: ignore[operator]
          f"{r['samples']} samples")
    print(f"  {'RSS MB':<26}{'tree':>8}{'own':>9}{'children':>9}")
    for label, s in ((f"max to frame {r['warm']} ({at_warm.t:.0f} s)", at_warm), (f"at the end ({end.t:.0f} s)", end),
                     (f"max after frame {r['warm']} ({peak.t:.0f} s)", peak)):
        print(f"  {label:<26}{_mb(s.total)}{_mb(s.own):>9}{_mb(s.children):>9}")
    print(f"  growth after frame {r['warm']}: {r['growth']:+.1%} to the end, {r['peak_growth']:+.1%} to the max")
    print("  tree MB at 10 %, 20 %, ... 100 % of the frames: " + " ".join(f"{v / 1e6:.0f}" for v in r["profile"]))  # type: ignore[attr-defined]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, help="folder for the recording (reused) and the outputs")
    ap.add_argument("--frames", type=int, default=10000, help="frames to run (default 10000)")
    ap.add_argument("--keep", action="store_true", help="keep the run's outputs and the replay's .rrd")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rec = recording(work, args.frames)
        out = work / f"run_{args.frames}"
        replayed = work / f"replay_{args.frames}.rrd"
        shutil.rmtree(out, ignore_errors=True)
        replayed.unlink(missing_ok=True)
        print(f"recording: {rec.name}, {rec.stat().st_size / 1e9:.2f} GB; {os.cpu_count()} CPUs, "
              f"load {os.getloadavg()[0]:.1f}", flush=True)
        try:
            run = measure("rrtrack run --archive full (tracks.csv, run.mcap, run.rrd)",
                          _cli("run", str(rec), "-o", str(out), "--archive", "full", "--frames", f"0:{args.frames}", "--quiet"),
                          args.frames, lambda: last_frame(out / "tracks.csv"), float)
            report(run)
            sizes = {n: (out / n).stat().st_size / 1e9 for n in ("run.mcap", "run.rrd") if (out / n).exists()}
            print("  " + ", ".join(f"{n} {gb:.2f} GB" for n, gb in sizes.items()), flush=True)
            # The replay writes no tracks: its frame is its .rrd's size against the size it ends with.
            replay = measure("rrtrack replay run.mcap --save X.rrd",
                             _cli("replay", str(out / "run.mcap"), "--save", str(replayed), "--quiet"),
                             args.frames, file_size(replayed), lambda b: args.frames * b / replayed.stat().st_size)
            report(replay)
            print(f"  {replayed.name} {replayed.stat().st_size / 1e9:.2f} GB", flush=True)
        finally:
            if not args.keep:
                shutil.rmtree(out, ignore_errors=True)
                replayed.unlink(missing_ok=True)
        print()
        for r in (run, replay):
            growth = float(r["growth"])  # type: ignore[arg-type]
            print(f"{'PASS' if growth <= TARGET_GROWTH else 'FAIL'}: {r['name']}: RSS {growth:+.1%} after frame {r['warm']} "
                  f"to the end (max {float(r['peak_growth']):+.1%}; target <= {TARGET_GROWTH:.0%})")  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":
    sys.exit(main())
