"""The run loop: source -> method -> sinks. What `rrtrack run`, `replay`, `eval --suite`, the demo,
the benchmarks and a notebook all call.

Two levels, as kiss-icp splits `KissICP.register_frame` from `OdometryPipeline.run`:

* `track(source, method)` iterates `FrameResult`s: a source (a path or an opened reader), a
  method (a name or a `methods.Method`), optionally a frame range; nothing is written.
* `run(input, out_dir, ...)` is the whole job: it writes `tracks.csv`, `summary.json`,
  `config.toml`, optionally the archive (`run.mcap`) and the Rerun record (`run.rrd`), and what
  the method learned (the svm method's `svm_model.npz`), and returns the summary.

    import rrtrack
    for result in rrtrack.track("recording.mcap", "voting"):
        print(result.frame.index, result.tracks.ids)
    summary = rrtrack.run("recording.mcap", "out", method="svm", archive=True)
"""

from __future__ import annotations

import itertools
import signal
import sys
import threading
import time
import uuid
from collections.abc import Iterable, Iterator
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

from rrtrack import config as config_mod
from rrtrack.errors import ConfigError, OutputError
from rrtrack.io import open_source
from rrtrack.io.prefetch import prefetch, prefetch_process
from rrtrack.io.registry import is_live
from rrtrack.methods import make_method
from rrtrack.methods.base import Method
from rrtrack.sinks.summary import SummarySink
from rrtrack.sinks.tracks_csv import TracksCsvSink
from rrtrack.types import Frame, FrameResult


class Sink(Protocol):
    """What the run loop hands results to (a context manager in the loop's `with`)."""

    def write(self, result: FrameResult) -> None: ...


def frame_range(spec: str | None) -> tuple[int, int | None]:
    """Parse `A:B` (either side may be empty): input frames A (inclusive) to B (exclusive).

    Raises:
        ConfigError: not integers, or an empty or negative range.
    """
    if not spec:
        return 0, None
    try:
        a, _, b = spec.partition(":")
        start = int(a) if a else 0
        stop = int(b) if b else None
    except ValueError as exc:
        raise ConfigError("--frames", f"{spec!r} is not A:B with integers") from exc
    if start < 0 or (stop is not None and stop <= start):
        raise ConfigError("--frames", f"{spec!r} is an empty or negative range")
    return start, stop


def frames_of(reader: Any, *, frames: str | tuple[int, int | None] | None = None, prefetch_depth: int = 0) -> Iterator[Frame]:
    """The reader's frames in a range, decoded ahead in another process (or a thread) when
    `prefetch_depth` > 0: decoding then overlaps the method.

    The frames are those of `islice(reader.frames(), start, stop)`; a reader with
    `frames_from(start)` (`rrtrack.io.registry.Reader`) passes over the first `start` without
    decoding them, so a time segment late in a long recording starts at once.
    """
    start, stop = frame_range(frames) if frames is None or isinstance(frames, str) else frames

    def frames_in() -> Iterator[Frame]:
        skip_to = getattr(reader, "frames_from", None)
        if start > 0 and callable(skip_to):
            return itertools.islice(skip_to(start), None if stop is None else stop - start)
        return itertools.islice(reader.frames(), start, stop)

    if prefetch_depth <= 0 or getattr(reader, "live", False):  # a live source has its own receiver and queue
        return frames_in()
    if getattr(reader, "fork_safe", True):
        return prefetch_process(frames_in, depth=prefetch_depth)
    return prefetch(frames_in(), depth=prefetch_depth)  # a library that cannot be forked once open: a thread


def track(source: str | Path | Any, method: str | Method = "voting", *, config: config_mod.Config | str | Path | None = None,
          frames: str | tuple[int, int | None] | None = None, topic: str | None = None, fmt: str | None = None,
          sensor: str | None = None, prefetch_depth: int = 0, sinks: Iterable[Sink] = ()) -> Iterator[FrameResult]:
    """Every frame of a source through a method, as `FrameResult`s.

    Args:
        source: a recording's path (any input `rrtrack run` reads), or a reader from
            `rrtrack.open_source`.
        method: "voting", "svm", "hybrid", or a method object (`rrtrack.make_method`).
        config: a `Config`, a TOML file's path, or None for the defaults (ignored when `method`
            is an object: it has its own).
        frames: input frames "A:B" or (A, B), B exclusive; None for all.
        topic, fmt, sensor: the point-cloud topic, the reader and the packets' sensor model, as
            `rrtrack run --topic / --format / --sensor`.
        prefetch_depth: frames decoded ahead in another process (0: decode in this one).
        sinks: objects with `write(result)` that see every result before it is yielded.
    """
    reader = open_source(source, format=fmt, topic=topic, sensor=sensor) if isinstance(source, (str, Path)) else source
    if isinstance(method, str):
        cfg = config if isinstance(config, config_mod.Config) else config_mod.load(config)
        method = make_method(method, cfg)
    sinks = list(sinks)
    live = bool(getattr(reader, "live", False))
    dropped_seen = 0
    for frame in frames_of(reader, frames=frames, prefetch_depth=prefetch_depth):
        result = method.process(frame)
        if live and (dropped := int(getattr(reader, "dropped_scans", 0))) > dropped_seen:
            # Marked on the record: the frame after a gap says how many whole scans the input dropped.
            result = replace(result, warnings=(*result.warnings, f"{dropped - dropped_seen} scan(s) dropped at the input "
                                                                 "before this one (the method fell behind the sensor)"))
            dropped_seen = dropped
        for sink in sinks:
            sink.write(result)
        yield result


def run(input_path: str | Path, out_dir: str | Path, *, fmt: str | None = None, topic: str | None = None,
        config_path: str | Path | None = None, frames: str | None = None, quiet: bool = True, method: str = "voting",
        prefetch_depth: int = 4, archive: bool | str = False, rrd: bool = False, viewer: bool = False, web: bool = False,
        svm_model: str | Path | None = None, on_web_url: Any = None, duration_s: float | None = None,
        sensor: str | None = None, meta: str | Path | None = None, publish_port: int | None = None, publish_host: str = "127.0.0.1",
        on_publish_url: Any = None, tracks_out: Any = None, on_frame: Any = None,
        input_sha256: str | None = None, records_process: bool = True) -> dict[str, Any]:
    """The whole job; returns the summary dictionary (also written to OUTDIR/summary.json).

    Writes OUTDIR/tracks.csv, summary.json and config.toml; `archive` adds OUTDIR/run.mcap
    ("full" or True: every stage and the input clouds; "stages": every stage, naming the input
    by path and content hash instead of copying its clouds, `rrtrack.archive.source`), `rrd`
    OUTDIR/run.rrd; `viewer` / `web` stream to a live Rerun viewer (`on_web_url(url)` is
    called with the web viewer's address). `publish_port` serves the run live on a Foxglove
    WebSocket server (`publish_host`, 127.0.0.1 by default; `on_publish_url(url, app_url)`), and
    `tracks_out` ("-" for stdout, a path, or a stream) writes the tracks as JSON lines as they come. Library callers get neither record by default (the
    CLI turns both on). The svm method also writes its learned classifier to
    OUTDIR/svm_model.npz (`svm_model` starts from a saved one). `on_frame(index)` is called
    after each frame's outputs are written (`rrtrack batch` counts progress with it);
    `input_sha256`, when the caller has hashed the input already, spares a stages archive the hash.

    The records (the archive, and the `.rrd` file unless a viewer is streamed to) are written by
    a child process while the method goes on (`rrtrack.sinks.writer.RecordWriter`), with the
    same content in the same order as in this loop (`records_process=False` writes them here, as
    does a daemonic process, which may not start one: a Dask worker).

    A live source (`udp://`, `ouster://`) runs until Ctrl-C, SIGTERM, `duration_s` or the end
    of `frames`; summary.json then also holds `live`: scans dropped at the input, packets lost,
    junk packets, and the latency from a scan's last packet to its tracks written (median, p99).

    Ctrl-C or SIGTERM ends the run after the frame in hand (`StopRequest`): every output is
    closed -- the archive finished, the `.rrd` and tracks.csv flushed, summary.json saying
    `stopped` -- then a file run raises KeyboardInterrupt (a live run just returns).

    Raises:
        ConfigError: an unknown method, a bad frame range or configuration.
        RrtrackError: an input that cannot be read (see `rrtrack.errors`).
        OutputError: an output that cannot be made or written (no space, no permission): the
            run ends at that frame, what was written stays readable -- the archive and tracks.csv
            up to the last whole frame, summary.json saying `stopped` and why.
        KeyboardInterrupt: the run was interrupted (after closing its outputs).
    """
    from rrtrack.archive.format import archive_kind
    from rrtrack.archive.source import Source

    out_dir = Path(out_dir)
    cfg = config_mod.load(config_path)
    the_method = make_method(method, cfg, svm_model=svm_model)
    kind = archive_kind(archive)
    if kind == "stages" and is_live(input_path):
        raise ConfigError("--archive stages", f"{input_path} is a live source: there is no recording to name",
                          "use --archive full to keep its clouds")
    if is_live(input_path):
        # Before the port is bound: the first scan would otherwise pay the numba cache load
        # (0.2-0.6 s measured) while the sensor streams, and the scans behind it would wait.
        warm_up(method, cfg)
    reader = open_source(input_path, format=fmt, topic=topic, sensor=sensor, meta=meta)
    live = bool(getattr(reader, "live", False))
    info = reader.info()  # a live source binds its port here: a port in use fails before anything is written
    # A stages archive names its input by content: hashed before anything is written.
    source = Source.of(input_path, format=info.format, topic=topic, chosen_topic=info.topic, sensor=sensor,
                       sha256=input_sha256) \
        if kind == "stages" else None
    start, stop = frame_range(frames)
    _make_output_folder(out_dir)
    _written(out_dir / "config.toml", lambda path: path.write_text(config_mod.dumps(cfg)))
    total = None if live else next((t.count for t in info.topics if t.name == info.topic), None)
    if total is not None:
        total = max(0, (min(total, stop) if stop is not None else total) - start)
    facts = {"input": str(input_path), "format": info.format, "topic": info.topic, "method": method,
             "config": str(out_dir / "config.toml")}
    recording_id = str(uuid.uuid4())  # shared by run.rrd and run.mcap: a replay rebuilds the same record
    with ExitStack() as stack:
        if callable(getattr(reader, "close", None)):  # a live source's socket and receiver thread
            stack.callback(reader.close)
        summary = _written(out_dir / "summary.json", lambda path: SummarySink(path, meta=facts))
        stack.callback(summary.close)
        csv_sink = stack.enter_context(_written(out_dir / "tracks.csv", TracksCsvSink))
        sinks: list[Sink] = [_Named(csv_sink, csv_sink.path), summary]
        # The records: factories, called where they are written (in the record writer's process).
        records: list[tuple[Path, Any]] = []
        if kind is not None:
            from rrtrack.sinks.archive import McapArchiveSink

            records.append((out_dir / "run.mcap", lambda: McapArchiveSink(
                out_dir / "run.mcap", input_topic=info.topic or "/points", recording_id=recording_id,
                keep_input=source is None, source=source)))
        streamed = viewer or web  # a live viewer is streamed to from here (its address is needed at once)
        if rrd and not streamed:
            def rrd_sink() -> Any:  # Rerun imported where it writes: in the record writer's process
                from rrtrack.sinks.rerun import RerunSink

                return RerunSink(out_dir / "run.rrd", recording_id=recording_id)

            records.append((out_dir / "run.rrd", rrd_sink))
        writers: list[Any] = []
        inline_records: list[Any] = []
        # A daemonic process (a Dask worker's) may not have children: it writes its records itself,
        # and a batch's parallelism is its workers anyway.
        if records and records_process and not _daemonic():
            from rrtrack.sinks.writer import RecordWriter

            # One writer process per record: the archive (zstd) and the .rrd encode side by side.
            writers = [stack.enter_context(RecordWriter([record], report=_records_report)) for record in records]
        else:
            for path, make in records:
                inline_records.append(stack.enter_context(_written(path, lambda _path, make=make: make())))
            sinks.extend(_Named(r, path) for r, (path, _) in zip(inline_records, records))
        if streamed:
            from rrtrack.sinks.rerun import RerunSink

            rerun_sink = stack.enter_context(RerunSink(out_dir / "run.rrd" if rrd else None, spawn=viewer, serve_web=web,
                                                       recording_id=recording_id))
            if rerun_sink.web_url and on_web_url is not None:
                on_web_url(rerun_sink.web_url)
            sinks.append(rerun_sink)
        live_sink = None
        if publish_port is not None:
            from rrtrack.sinks.foxglove_ws import FoxgloveServerSink

            live_sink = stack.enter_context(FoxgloveServerSink(publish_host, publish_port, input_topic=info.topic or "/points"))
            if on_publish_url is not None:
                on_publish_url(live_sink.url, live_sink.app_url)
            sinks.append(live_sink)
        if tracks_out is not None:
            from rrtrack.sinks.tracks_jsonl import TracksJsonlSink

            sinks.append(stack.enter_context(TracksJsonlSink(tracks_out)))
        bar = _progress(total, quiet)
        stop_request = stack.enter_context(StopRequest(reader, duration_s=duration_s))
        received = getattr(reader, "received_ns", None) if live else None
        if writers:
            sinks.insert(2, _Handover(writers, received))  # where the records were in the sinks' order
        latency_sink = next((s for s in sinks if callable(getattr(s, "write_latency", None))), None)
        latency_ms: dict[int, float] = {}
        floor_from_sensor = None  # the last frame's that had one, for summary.json (batch's floor-frame map)
        failure: OutputError | None = None
        try:
            for result in track(reader, the_method, frames=(start, stop), prefetch_depth=prefetch_depth, sinks=sinks):
                bar.update(1)
                if result.floor_from_sensor is not None:
                    floor_from_sensor = result.floor_from_sensor
                if on_frame is not None:  # rrtrack batch's progress
                    on_frame(result.frame.index)
                if received is not None and (t := received.pop(result.frame.index, None)) is not None:
                    latency_ms[result.frame.index] = (time.monotonic_ns() - t) * 1e-6  # last packet in -> outputs written here
                    if latency_sink is not None:  # on the Rerun timeline too (the record writer logs its own)
                        latency_sink.write_latency(result, latency_ms[result.frame.index])
                if stop_request.reason is not None:  # every sink has this frame: a clean place to end
                    break
        except OutputError as exc:
            failure = exc
        finally:
            bar.close()
            report = None
            for writer in writers:
                try:
                    report = writer.close() or report  # every record written, closed; the archive's figures back
                except OutputError as exc:
                    failure = failure or exc
                for index, ms in writer.latency_ms.items():  # ... up to the records written there
                    latency_ms[index] = max(ms, latency_ms.get(index, 0.0))
            if not writers:
                for record in inline_records:
                    _close_record(record, failure)
                report = _records_report(inline_records)
            if failure is not None:
                summary.meta["stopped"] = f"write error after {summary.frames} frame(s): {failure}"
            elif stop_request.reason is not None:
                summary.meta["stopped"] = f"{stop_request.reason} after {summary.frames} frame(s)"
            if live:
                summary.meta["live"] = live_summary(reader, list(latency_ms.values()))
            summary.meta["floor_from_sensor"] = None if floor_from_sensor is None else \
                [[float(v) for v in row] for row in floor_from_sensor]
            if kind is not None and report is not None and (out_dir / "run.mcap").exists():
                summary.meta["bandwidth"] = bandwidth(report["bytes_per_stage"], summary)  # as published (voting paper Table 4)
                size = (out_dir / "run.mcap").stat().st_size
                summary.meta["archive"] = {"kind": kind, "bytes": size,
                                           "bytes_per_frame": round(size / summary.frames, 1) if summary.frames else None}
            if live_sink is not None:  # ... and measured on the wire, for the clients subscribed
                summary.meta["bandwidth_wire"] = bandwidth(live_sink.bytes_per_stage, summary)
                summary.meta["wire_bytes_per_topic"] = live_sink.mean_bytes_per_frame()
            if failure is None:
                the_method.save(out_dir)
            summary.meta.update(the_method.summary())
    if failure is not None:
        raise failure
    if stop_request.interrupted and not live:
        raise KeyboardInterrupt  # every output is closed and readable; the caller learns the run did not finish
    return summary.summary()


class _Handover:
    """The records' place in the sinks: each result handed to the record writers (with a live scan's arrival time)."""

    def __init__(self, writers: list[Any], received: dict[int, int] | None) -> None:
        self.writers, self.received = writers, received

    def write(self, result: FrameResult) -> None:
        from rrtrack.sinks.writer import message

        arrived = self.received.get(result.frame.index) if self.received is not None else None
        packed = message(result, arrived)  # pickled once for every writer
        for writer in self.writers:
            writer.write(result, arrived, packed=packed)


class _Named:
    """A sink whose write errors name its file and the frame (`OutputError`)."""

    def __init__(self, sink: Any, path: Path) -> None:
        self.sink, self.path = sink, path

    def write(self, result: FrameResult) -> None:
        try:
            self.sink.write(result)
        except OSError as exc:
            from rrtrack.sinks.files import stop_at_last_frame

            stop_at_last_frame(self.sink)
            raise OutputError(self.path, f"could not be written at frame {result.frame.index}",
                              exc.strerror or str(exc)) from None


def _daemonic() -> bool:
    import multiprocessing as mp

    return bool(mp.current_process().daemon)


def _make_output_folder(out_dir: Path) -> None:
    """`out_dir` made (with its parents); OutputError when it cannot be (a file in the way, no permission)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(out_dir, "the output folder cannot be created", exc.strerror or str(exc)) from None
    if not out_dir.is_dir():
        raise OutputError(out_dir, "the output folder cannot be created", "a file of that name is in the way")


def _written(path: Path, make: Any) -> Any:
    """`make(path)`, an OSError from it told as one OutputError naming `path`."""
    try:
        return make(path)
    except OSError as exc:
        raise OutputError(path, "cannot be written", exc.strerror or str(exc)) from None


def _close_record(record: Any, failure: OutputError | None) -> None:
    """Close a record written in this process; after a failure, one that cannot be finished is left as it is."""
    try:
        record.close()
    except (OSError, RuntimeError):
        if failure is None:
            raise


def _records_report(records: Any) -> dict[str, Any] | None:
    """What the run's summary needs from its archive (computed where it was written); None without one."""
    archive = next((r for r in records if hasattr(r, "bytes_per_stage")), None)
    return {"bytes_per_stage": {k: list(v) for k, v in archive.bytes_per_stage.items()}} if archive is not None else None


def warm_up(method: str, cfg: config_mod.Config, *, frames: int = 6) -> None:
    """Load the numba kernels (from their cache, or compile them) on a few simulated VLP-16 sweeps,
    in a throwaway method: a live run's first scans then cost what later ones do (0.5 s, measured)."""
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.sensors import vlp_16
    from rrtrack.sim.simulate import simulate

    throwaway = make_method(method, cfg)
    for sweep in itertools.islice(simulate(build_case("case1", vlp_16(), seed=0, duration_s=0.1 * frames)), frames):
        throwaway.process(sweep.frame)


def live_summary(reader: Any, latency_ms: list[float]) -> dict[str, Any]:
    """What a live source counted, and the latency of each scan (last packet received -> outputs written)."""
    import numpy as np

    lat = np.asarray(latency_ms, np.float64)
    counters = getattr(reader, "counters", None)  # a source's own full set, when it has one
    return {
        **(counters().as_dict() if callable(counters) else {}),
        "dropped_scans": int(getattr(reader, "dropped_scans", 0)),
        "lost_packets": int(getattr(reader, "lost_packets", 0)),
        "junk_packets": int(getattr(reader, "junk_packets", 0)),
        "latency_ms": {"median": round(float(np.median(lat)), 3) if lat.size else None,
                       "p99": round(float(np.percentile(lat, 99)), 3) if lat.size else None, "scans": int(lat.size)},
    }


class StopRequest:
    """The end of a run asked for: Ctrl-C or SIGTERM, or `duration_s` elapsed.

    Taken between frames: the frame being made is finished by every sink, then the run ends (a
    second signal ends it at once). A live source is told to stop waiting for packets. Signal
    handlers exist only in the main thread: elsewhere only the duration applies.
    """

    def __init__(self, reader: Any, *, duration_s: float | None = None) -> None:
        self.reader = reader
        self.reason: str | None = None
        self.interrupted = False
        self._previous: dict[int, Any] = {}
        self._timer = threading.Timer(duration_s, self._request, args=(f"--duration {duration_s:g} s reached",)) \
            if duration_s is not None else None

    def _request(self, reason: str) -> None:
        self.reason = self.reason or reason
        stop = getattr(self.reader, "stop", None)
        if callable(stop):
            stop()

    def _handle(self, signum: int, frame: object) -> None:
        if self.interrupted:
            raise KeyboardInterrupt
        self.interrupted = True
        self.reason = f"interrupted ({signal.Signals(signum).name})"
        self._request(self.reason)

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handle)
        if self._timer is not None:
            self._timer.daemon = True
            self._timer.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._timer is not None:
            self._timer.cancel()
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


def _progress(total: int | None, quiet: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc="rrtrack run", disable=True if quiet else None, leave=False, file=sys.stderr)


def bandwidth(bytes_per_stage: dict[str, list[int]], summary: SummarySink) -> dict[str, object]:
    """Mean bytes per frame and per second of each stage's archived output, against the raw cloud."""
    out: dict[str, object] = {}
    s = summary.summary()
    duration = float(s["duration_s"]) or 0.0
    rate = (summary.frames - 1) / duration if duration > 0 else 10.0
    raw = bytes_per_stage.get("input")
    raw_mean = sum(raw) / len(raw) if raw else 0.0
    for name, values in bytes_per_stage.items():
        mean = sum(values) / len(values) if values else 0.0
        out[name] = {"bytes_per_frame": round(mean, 1), "bytes_per_s": round(mean * rate, 1),
                     "share_of_input": round(mean / raw_mean, 6) if raw_mean else None}
    return out
