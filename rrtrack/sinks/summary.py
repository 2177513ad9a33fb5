"""The run summary (`summary.json`): frames, rate, per-stage time and output size."""

from __future__ import annotations

import json
import os
import time
from collections import defaultdict
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from rrtrack.types import FrameResult

#: Bytes of disk taken for summary.json when the run starts, so that the summary can be written
#: over them at the end even when a full disk is what ended the run (a summary is ~5-10 kB).
RESERVED_BYTES = 64 * 1024


class SummarySink:
    """Accumulates per-frame statistics and writes `summary.json` on close.

    The file exists from the start: `{"running": true, ...the run's facts}` padded with spaces to
    `RESERVED_BYTES`, so a killed run leaves a summary that says it did not finish, and the final
    summary is written over space the file already holds (a full disk cannot take it away).

    Args:
        path: output file.
        meta: facts about the run to include (input, method, config path ...).
        input_bytes_per_point: size of one raw input point, for the bandwidth ratio.
    """

    def __init__(self, path: str | Path, *, meta: dict[str, Any] | None = None, input_bytes_per_point: int = 16) -> None:
        self.path = Path(path)
        self.meta = dict(meta or {})
        self.input_bytes_per_point = input_bytes_per_point
        self._ms: dict[str, list[float]] = defaultdict(list)
        self._bytes: dict[str, list[int]] = defaultdict(list)
        self._total_ms: list[float] = []
        self._points: list[int] = []
        self._people: list[int] = []
        self._ids: set[int] = set()
        self._stamps: list[int] = []
        self._warnings: list[str] = []
        self._wall0 = time.perf_counter()
        self.frames = 0
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o666)
        try:
            placeholder = json.dumps({"running": True, **self.meta}, indent=2, default=str).encode()
            os.write(self._fd, placeholder + b"\n" + b" " * max(0, RESERVED_BYTES - len(placeholder) - 1))
        except OSError:
            os.close(self._fd)
            raise

    def write(self, result: FrameResult) -> None:
        self.frames += 1
        total = 0.0
        for s in result.stages:
            self._ms[s.name].append(s.ms)
            self._bytes[s.name].append(s.output_bytes)
            total += s.ms
        self._total_ms.append(total)
        self._points.append(len(result.frame))
        self._people.append(len(result.tracks))
        self._ids.update(int(i) for i in result.tracks.ids)
        self._stamps.append(result.frame.stamp_ns)
        self._warnings.extend(f"frame {result.frame.index}: {w}" for w in result.warnings)

    def summary(self) -> dict[str, Any]:
        wall_s = time.perf_counter() - self._wall0
        stamps = np.asarray(self._stamps, np.int64)
        duration_s = float(stamps.max() - stamps.min()) * 1e-9 if stamps.size > 1 else 0.0
        raw = np.asarray(self._points) * self.input_bytes_per_point
        input_rate = (len(stamps) - 1) / duration_s if duration_s > 0 else 10.0
        stages = {}
        for name, values in self._ms.items():
            ms = np.asarray(values)
            b = np.asarray(self._bytes[name], dtype=np.float64)
            stages[name] = {
                "ms_mean": round(float(ms.mean()), 4), "ms_median": round(float(np.median(ms)), 4),
                "ms_p99": round(float(np.percentile(ms, 99)), 4),
                "bytes_per_frame": round(float(b.mean()), 1),
                "bytes_per_s": round(float(b.mean() * input_rate), 1),
                "share_of_raw": round(float(b.mean() / raw.mean()), 6) if raw.size and raw.mean() else None,
            }
        total = np.asarray(self._total_ms) if self._total_ms else np.zeros(1)
        return {
            **self.meta,
            "frames": self.frames,
            "duration_s": round(duration_s, 3),
            "wall_s": round(wall_s, 3),
            "hz": round(self.frames / wall_s, 2) if wall_s > 0 else None,
            "pipeline_ms": {"median": round(float(np.median(total)), 3), "p99": round(float(np.percentile(total, 99)), 3),
                            "mean": round(float(total.mean()), 3)},
            "raw_bytes_per_frame": round(float(raw.mean()), 1) if raw.size else 0,
            "raw_bytes_per_s": round(float(raw.mean() * input_rate), 1) if raw.size else 0,
            "stages": stages,
            "people_per_frame_mean": round(float(np.mean(self._people)), 3) if self._people else 0.0,
            "tracks_total": len(self._ids),
            "warnings": self._warnings[:100],
        }

    def close(self) -> None:
        """Write the summary over the reserved space (idempotent)."""
        if self._fd < 0:
            return
        fd, self._fd = self._fd, -1
        try:
            data = (json.dumps(self.summary(), indent=2) + "\n").encode()
            os.lseek(fd, 0, os.SEEK_SET)
            view = memoryview(data)
            while view.nbytes:
                view = view[os.write(fd, view):]
            os.ftruncate(fd, len(data))
        finally:
            os.close(fd)

    def __enter__(self) -> SummarySink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
