"""Reading a 32x1024 PointCloud2 MCAP to Frames: frames/s and memory against the recording's length.

Target (issue 2): >= 300 frames/s on this machine, memory that does not grow with the length.
Printed as medians of repeated runs and as ratios against baselines measured in the same run:
  * `mcap raw`: the mcap library iterating the same messages without decoding (the floor);
  * memory: peak traced allocation while reading 100 frames vs 300 frames of the same scene;
  * the chunk CRC check (a crc32 over each decompressed chunk, issue 12): its time per frame
    and its share of reading.

    python benchmarks/bench_read_mcap.py [--frames 300] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from rrtrack.io import open_source
from rrtrack.io.write import CloudMcapWriter
from rrtrack.types import Frame

ROWS, COLS = 32, 1024


def room_frame(index: int, rng: np.random.Generator) -> Frame:
    """An OS1-32-like frame of a 10 x 8 m room seen from 1.2 m, ~8 % no-returns, with noise."""
    elev = np.deg2rad(np.linspace(16.6, -16.6, ROWS))[:, None]
    azim = np.linspace(0, 2 * np.pi, COLS, endpoint=False)[None, :]
    dx, dy, dz = np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev) * np.ones_like(azim)
    with np.errstate(divide="ignore"):
        t = np.minimum.reduce([np.where(dx > 0, 6 / dx, np.inf), np.where(dx < 0, -4 / dx, np.inf),
                               np.where(dy > 0, 4 / dy, np.inf), np.where(dy < 0, -4 / dy, np.inf),
                               np.where(dz < 0, -1.2 / dz, np.inf), np.where(dz > 0, 1.6 / dz, np.inf)])
    r = t + rng.normal(0, 0.01, t.shape)
    valid = (rng.random(t.shape) > 0.08).ravel()
    xyz = np.stack([r * dx, r * dy, r * dz], axis=-1).reshape(-1, 3).astype(np.float32)[valid]
    flat = np.flatnonzero(valid)
    return Frame(
        stamp_ns=1_700_000_000_000_000_000 + index * 100_000_000, frame_id="os_sensor", index=index,
        points_xyz=xyz, intensity=rng.uniform(0, 2000, flat.size).astype(np.float32),
        ring=(flat // COLS).astype(np.uint16), point_time_s=((flat % COLS) * (0.1 / COLS)).astype(np.float32),
        shape=(ROWS, COLS), row=(flat // COLS).astype(np.uint16), col=(flat % COLS).astype(np.uint16),
    )


def write(path: Path, n: int) -> None:
    rng = np.random.default_rng(0)
    with CloudMcapWriter(path, topic="/ouster/points") as w:
        for i in range(n):
            w.write(room_frame(i, rng))


def read_frames(path: Path) -> int:
    n = 0
    for frame in open_source(path).frames():
        n += len(frame) > 0
    return n


def read_raw(path: Path) -> int:
    with path.open("rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def timed(fn, path: Path, repeats: int) -> tuple[float, int]:  # type: ignore[no-untyped-def]
    times, n = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        n = fn(path)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), n


def crc_seconds_per_frame(path: Path, frames: int, repeats: int) -> float:
    """What checking every chunk's CRC costs per frame: crc32 over as many bytes as the chunks decompress to."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    sizes = [c.uncompressed_size for c in summary.chunk_indexes]
    block = bytes(max(sizes))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for size in sizes:
            zlib.crc32(memoryview(block)[:size])
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / frames


def peak_bytes(path: Path) -> int:
    tracemalloc.start()
    read_frames(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        long, short = Path(tmp) / "long.mcap", Path(tmp) / "short.mcap"
        write(long, args.frames)
        write(short, args.frames // 3)
        read_frames(short)  # warm caches and imports; not counted
        t_frames, n = timed(read_frames, long, args.repeats)
        t_raw, n_raw = timed(read_raw, long, args.repeats)
        assert n == n_raw == args.frames
        fps, fps_raw = n / t_frames, n_raw / t_raw
        peak_long, peak_short = peak_bytes(long), peak_bytes(short)
        crc_s = crc_seconds_per_frame(long, args.frames, args.repeats)
        print(f"file: {args.frames} frames of {ROWS}x{COLS}, {long.stat().st_size / 1e6:.1f} MB zstd")
        print(f"rrtrack frames  : {fps:8.0f} frames/s (median of {args.repeats})   target >= 300  -> {'PASS' if fps >= 300 else 'FAIL'}")
        print(f"mcap raw (floor): {fps_raw:8.0f} frames/s   rrtrack/raw time ratio {t_frames / t_raw:.2f}")
        print(f"chunk CRC check : {crc_s * 1e3:8.3f} ms/frame ({crc_s * fps:.1%} of reading a frame)")
        print(f"peak traced memory: {peak_short / 1e6:.1f} MB for {args.frames // 3} frames, {peak_long / 1e6:.1f} MB for {args.frames} "
              f"(ratio {peak_long / peak_short:.2f}; bounded if ~1)")


if __name__ == "__main__":
    main()
