"""The batch on Dask: a local cluster of worker processes, or an existing one, and the tasks' bookkeeping.

Each recording is one task (`job.run_recording`); a recording cut in time segments (`--split-s`)
is a small graph: `prepare_split` (skip check, extent, plan), one `split.run_segment` per segment
in parallel, then `finish_split` (the join, the summary, the move into place). Tasks that fail on
a bad recording return a `failed` row instead of raising, so they are never retried; a worker
that dies mid-task is the scheduler's business: it runs the task again on another worker (up to
`distributed.scheduler.allowed-failures`, 3 by default) and only then reports `KilledWorker`,
which becomes a failed row.

Progress comes back from the workers as Dask events (`rrtrack-progress`), counted by two bars:
recordings, and frames (with an ETA from the frames each recording announces when it starts).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import statistics
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from rrtrack.batch.inputs import Recording
from rrtrack.batch.job import (
    PARTIAL,
    JobSpec,
    complete,
    failed,
    failure_reason,
    finished,
    identity,
    one_line,
    partial_dir,
    progress,
    row,
    run_recording,
)
from rrtrack.errors import ConfigError, MissingDependencyError


def run_batch(recordings: list[Recording], outdir: Path, *, template: JobSpec, workers: int | None = None,
              scheduler: str | None = None, quiet: bool = False, say: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """Run every recording; rows in the recordings' order; OUTDIR/batch.csv and plots written.

    Args:
        template: the settings every recording shares (its name/input are filled per recording).
        workers: local worker processes (default: one per core); ignored with `scheduler`.
        scheduler: address of an existing Dask scheduler (`tcp://host:8786`): its workers must
            see the inputs and OUTDIR at the same paths.

    Raises:
        KeyboardInterrupt: Ctrl-C / SIGTERM; finished outputs stay, partial ones are removed,
            the local cluster is shut down.
    """
    outdir = outdir.resolve()
    outdir.mkdir(parents=True, exist_ok=True)
    specs = [replace(template, name=r.name, input=str(r.path), outdir=str(outdir)) for r in recordings]
    client, cluster = _connect(workers, scheduler)
    bars = _Bars(len(specs), quiet)
    try:
        say(f"Dask dashboard: {client.dashboard_link}" if client.dashboard_link else "Dask dashboard: not available")
        client.subscribe_topic("rrtrack-progress", bars.event)
        rows = _run_all(client, specs, bars)
    except BaseException:
        bars.close()
        _shutdown(client, cluster)
        shutil.rmtree(outdir / PARTIAL, ignore_errors=True)  # attempts of this batch; finished folders stay
        raise
    bars.close()
    _shutdown(client, cluster)
    shutil.rmtree(outdir / PARTIAL, ignore_errors=True)  # what attempts on killed workers left
    from rrtrack.batch.report import write_report

    write_report(outdir, rows)
    return rows


def _connect(workers: int | None, scheduler: str | None) -> tuple[Any, Any]:
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # a dependency, but a broken install should still say what is missing
        raise MissingDependencyError("rrtrack batch", "dask.distributed is not installed", "pip install 'dask[distributed]'") from exc
    if scheduler is not None:
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError) as exc:
            raise ConfigError("--scheduler", f"cannot reach the Dask scheduler at {scheduler}", one_line(str(exc))) from None
    n = workers or os.cpu_count() or 1
    if n < 1:
        raise ConfigError("--workers", f"{n} is not a number of workers (1 or more)")
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _shutdown(client: Any, cluster: Any) -> None:
    try:
        client.close(timeout=10)
    finally:
        if cluster is not None:
            cluster.close(timeout=20)


def _run_all(client: Any, specs: list[JobSpec], bars: _Bars) -> list[dict[str, Any]]:
    from distributed import as_completed

    rows: dict[str, dict[str, Any]] = {}
    # future -> (step, spec, context): "whole", "prepare", "segment", "finish"
    steps: dict[Any, tuple[str, JobSpec, dict[str, Any]]] = {}
    split_state: dict[str, dict[str, Any]] = {}
    pending = as_completed()

    def submit(step: str, spec: JobSpec, fn: Callable[..., Any], *args: Any, kwargs: dict[str, Any] | None = None,
               ctx: dict[str, Any] | None = None) -> None:
        f = client.submit(fn, *args, **(kwargs or {}), key=f"rrtrack-{step}-{spec.name}-{uuid.uuid4().hex[:8]}", pure=False)
        steps[f] = (step, spec, ctx or {})
        pending.add(f)

    for spec in specs:
        if spec.split_s:
            submit("prepare", spec, prepare_split, spec)
        else:
            submit("whole", spec, run_recording, spec)
    for future in pending:
        step, spec, ctx = steps.pop(future)
        try:
            result = future.result()
        except Exception as exc:  # KilledWorker after the retries, a segment's error, a task that could not start
            if step == "segment":
                state = split_state[spec.name]
                if state.get("failed"):
                    continue
                state["failed"] = True  # its other segments' results are dropped as they come
                shutil.rmtree(state["plan"]["work"], ignore_errors=True)
            rows[spec.name] = row(spec, "failed", reason=failure_reason(exc, outdir=spec.outdir))
            bars.recording_done()
            continue
        if step == "whole" or (step == "prepare" and "status" in result):
            rows[spec.name] = result
            bars.recording_done()
        elif step == "prepare":
            from rrtrack.batch import split

            state = split_state[spec.name] = {"plan": result, "csvs": {}, "left": len(result["segments"])}
            bars.announce(result["frames"])
            for seg in result["segments"]:
                segment = split.Segment(**seg)
                seg_dir = str(Path(result["work"]) / "segments" / f"{segment.index:03d}")
                length = (segment.stop if segment.stop is not None else result["frames"]) - segment.start
                submit("segment", spec, run_segment, Path(spec.input), Path(seg_dir), segment,
                       kwargs={"method": spec.method, "config_path": Path(spec.config_path) if spec.config_path else None,
                               "topic": spec.topic, "fmt": spec.fmt},
                       ctx={"index": segment.index, "frames": length})
            del state
        elif step == "segment":
            state = split_state[spec.name]
            if state.get("failed"):
                continue
            state["csvs"][ctx["index"]] = str(result)
            bars.count(ctx["frames"])
            state["left"] -= 1
            if state["left"] == 0:
                plan = state["plan"]
                csvs = [state["csvs"][s["index"]] for s in plan["segments"]]
                submit("finish", spec, finish_split, spec, plan, csvs)
        else:  # finish
            rows[spec.name] = result
            bars.recording_done()
    return [rows[s.name] for s in specs]


# ----------------------------------------------------------------------------- split recordings


def prepare_split(spec: JobSpec) -> dict[str, Any]:
    """Task: a failed/skipped row, or the plan of a split run (identity, extent, segments, work folder)."""
    from rrtrack.batch import split

    try:
        ident = identity(spec)
        if not spec.force and finished(spec.final_dir, ident):
            progress("skipped", name=spec.name)
            return row(spec, "skipped", run_dir=spec.final_dir)
        frames, duration_s = split.recording_extent(Path(spec.input), topic=spec.topic, fmt=spec.fmt)
        warmup = spec.warmup_s if spec.warmup_s is not None else split.DEFAULT_WARMUP_S
        segments = split.plan_segments(frames, duration_s, float(spec.split_s or 0), warmup)
    except Exception as exc:  # as `job.run_recording`: a row, never the end of the batch
        return failed(spec, exc)
    work = partial_dir(spec)
    return {"identity": ident, "frames": frames, "duration_s": duration_s, "warmup_s": warmup,
            "segments": [asdict(s) for s in segments], "work": str(work)}


def run_segment(input_path: Path, seg_dir: Path, segment: Any, **kwargs: Any) -> Path:
    """Task: one segment (`split.run_segment`), decoded in the worker's process (as `job.run_into`)."""
    from rrtrack.batch import split

    return split.run_segment(input_path, seg_dir, segment, prefetch_depth=0, **kwargs)


def finish_split(spec: JobSpec, plan: dict[str, Any], csvs: list[str]) -> dict[str, Any]:
    """Task: join the segments' tracks, write the recording's summary, move the folder in place."""
    from rrtrack.batch import split

    work = Path(plan["work"])
    try:
        segments = [split.Segment(**s) for s in plan["segments"]]
        stats = split.join_segments(segments, [Path(c) for c in csvs], work / "tracks.csv")
        seg_dirs = [Path(c).parent for c in csvs]
        summaries = [json.loads((d / "summary.json").read_text()) for d in seg_dirs]
        shutil.copyfile(seg_dirs[0] / "config.toml", work / "config.toml")
        summary = _split_summary(spec, plan, summaries, stats, work)
        (work / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        shutil.rmtree(work / "segments", ignore_errors=True)
        complete(spec, plan["identity"], work)
        return row(spec, "done", run_dir=spec.final_dir)
    except Exception as exc:
        shutil.rmtree(work, ignore_errors=True)
        return failed(spec, exc)


def _split_summary(spec: JobSpec, plan: dict[str, Any], summaries: list[dict[str, Any]], stats: dict[str, Any],
                   work: Path) -> dict[str, Any]:
    first = summaries[0]
    wall = sum(float(s.get("wall_s", 0.0)) for s in summaries)
    ids: set[str] = set()
    with open(work / "tracks.csv") as f:
        next(f, None)
        for line in f:
            ids.add(line.split(",", 3)[2])
    frames = int(plan["frames"])
    return {"input": spec.input, "format": first.get("format"), "topic": first.get("topic"), "method": spec.method,
            "config": str(spec.final_dir / "config.toml"), "frames": frames, "duration_s": plan["duration_s"],
            "wall_s": round(wall, 3), "hz": round(frames / wall, 2) if wall > 0 else None, "tracks_total": len(ids),
            "floor_from_sensor": summaries[-1].get("floor_from_sensor"),
            "pipeline_ms": _combined_ms([s.get("pipeline_ms") or {} for s in summaries], [s.get("frames", 0) for s in summaries]),
            "stages": {name: _combined_ms([(s.get("stages") or {}).get(name) or {} for s in summaries],
                                          [s.get("frames", 0) for s in summaries], prefix="ms_")
                       for name in (first.get("stages") or {})},
            "split": {"split_s": spec.split_s, "warmup_s": plan["warmup_s"], "segments": plan["segments"], "join": stats,
                      "segment_wall_s": [s.get("wall_s") for s in summaries]},
            "warnings": sorted({w for s in summaries for w in s.get("warnings", [])})}


def _combined_ms(parts: list[dict[str, Any]], frames: list[int], *, prefix: str = "") -> dict[str, Any]:
    """Per-frame times of segments as one: the mean weighted by frames (warm-up frames included),
    the median of the segments' medians, the largest p99."""
    def values(key: str) -> list[tuple[float, int]]:
        return [(float(p[prefix + key]), n) for p, n in zip(parts, frames) if p.get(prefix + key) is not None]

    out: dict[str, Any] = {}
    if mean := values("mean"):
        out[prefix + "mean"] = round(sum(v * n for v, n in mean) / max(1, sum(n for _, n in mean)), 4)
    if median := values("median"):
        out[prefix + "median"] = round(float(statistics.median(v for v, _ in median)), 4)
    if p99 := values("p99"):
        out[prefix + "p99"] = max(v for v, _ in p99)
    return out


# ------------------------------------------------------------------------------------ progress


class _Bars:
    """Recordings and frames, fed by the workers' events (called on the client's event thread)."""

    def __init__(self, recordings: int, quiet: bool) -> None:
        self.quiet = quiet or not sys.stderr.isatty()
        self.total_frames = 0
        self.started = time.monotonic()
        self.rec = self.frames = None
        if not self.quiet:
            from tqdm import tqdm

            self.rec = tqdm(total=recordings, desc="recordings", unit="rec", position=0, file=sys.stderr)
            self.frames = tqdm(total=0, desc="frames", unit="fr", position=1, file=sys.stderr)

    def announce(self, frames: int) -> None:
        if self.frames is not None and frames:
            self.frames.total = (self.frames.total or 0) + int(frames)
            self.frames.refresh()

    def count(self, frames: int) -> None:
        if self.frames is not None:
            self.frames.update(int(frames))

    def event(self, event: tuple[float, dict[str, Any]]) -> None:
        msg = event[1] if isinstance(event, tuple) else event
        kind = msg.get("kind")
        if kind == "started":
            self.announce(int(msg.get("total") or 0))
        elif kind == "frames":
            self.count(int(msg.get("frames") or 0))

    def recording_done(self) -> None:
        if self.rec is not None:
            self.rec.update(1)

    def close(self) -> None:
        for bar in (self.frames, self.rec):
            if bar is not None:
                bar.close()
