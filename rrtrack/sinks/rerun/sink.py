"""`RerunSink`: the recording stream and what every method logs; the records' views by kind.

Entities logged here, whatever the method (one batched archetype per stage per frame; a stage
with nothing logs an empty batch, so the viewer never keeps showing a previous frame's boxes):

====================================  ============================================================
``world``                             static: view coordinates, annotation context (class ids)
``world/sensor``                      Transform3D floor_from_sensor; static TransformAxes3D
``world/sensor/points``               Points3D, the raw scan; class id = what became of the point
                                      under the frame's records (`Membership`, from the view)
``world/sensor/segments``             Points3D, the points of each object / cluster (the view's)
``world/tracks``                      Boxes3D labelled with track ids, coloured per id
``world/tracks/velocity``             Arrows3D, ground-plane velocity (m/s drawn as m per s)
``world/tracks/trails``               LineStrips3D, recent positions
``stats/ms/<stage>``                  Scalars, the stage's wall time (plus ``total``)
``stats/bytes/<stage>``               Scalars, the stage's output as published (plus ``raw``)
``log``                               TextLog: the frame's warnings; "learning background" when
                                      a learning run starts (events only, nothing when quiet)
====================================  ============================================================

The rest is the view of the records' kind (`VIEWS`, keyed by `records.kind`):
`rrtrack.sinks.rerun.voting` (voting and hybrid records) and `rrtrack.sinks.rerun.svm`. A frame
without records (the method waits for the floor) gets the empty batches of the view seen last
(the voting one before any), so the viewer clears it; the first svm frame switches to the svm
layout (`default_blueprint("svm")`), unless a blueprint was given.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any
from urllib.parse import quote

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from rrtrack.blueprint import APPLICATION_ID, default_blueprint
from rrtrack.sinks.rerun.common import (
    BACKGROUND,
    CLASSES,
    FOREGROUND,
    IN_OBJECT,
    IN_ROI,
    ON_PERSON,
    PALETTE,
    TRACK,
    VEILED,
    Z3,
    Batches,
    Rows,
    Series,
    any_values,
    arr,
    arrows3d,
    boxes3d,
    line_strips3d,
    no_boxes,
    no_points,
    points3d,
)
from rrtrack.sinks.rerun.svm import SvmView
from rrtrack.sinks.rerun.voting import VotingView
from rrtrack.types import POINT_BYTES, FrameResult

# The view of each records kind.
VIEWS: dict[str, type[VotingView] | type[SvmView]] = {VotingView.kind: VotingView, SvmView.kind: SvmView}
_NEVER_S = 365 * 24 * 3600.0  # a batcher tick that never fires during a run
# A file-only record's chunks, so that memory stays flat over a long run and logging is cheap
# (rerun-sdk 0.41; RSS measured with `benchmarks/bench_memory.py`, VLP-16 case4):
# * Every per-frame row goes through `Rows`: kept as arrow arrays and sent as columns, one chunk
#   per entity every _COLUMN_ROWS frames or _COLUMN_BYTES of its arrays, whichever comes first.
#   The FileSink keeps the RRD footer's manifest until the file closes, a row per chunk over every
#   component x timeline column (~8 kB a chunk for the objects' 28 values), so memory grows with
#   the chunks written; fewer chunks of the many-valued entities, less growth: a 5,000-frame
#   .rrd grew 45 MB with the SDK's batcher cut at 200 rows, 26 MB with these. The bytes cap bounds
#   what is kept (the raw scan, the segments and voxels: a few frames a chunk).
# * What still goes to the SDK's batcher (transforms, text logs) is cut at _FLUSH_NUM_ROWS rows or
#   _FLUSH_NUM_BYTES: with no tick, the batcher flushed an entity only at 2 MiB of *estimated*
#   payload, and a pending row costs far more than its estimate (~1.5 kB per component array).
# * Without the footer (`FileSink(write_footer=False)`) nothing is kept (+0.9 % over 5,000
#   frames), but `rerun rrd verify` rejects the file ("Missing RRD footer") and the viewer cannot
#   page a large record in by its index: that choice (`footer=False`, for a live run that never
#   ends) is left to the caller.
# Cut by size and rows only, never by time: the same results give the same chunks.
# 200 rows: what an entity holds is at its most by frame 200 (past 500 frames, 10,000 VLP-16 frames of
# replay grew +15.6 % with 500 rows, the rows held until frame ~1000), for ~1.5 MB more footer
# manifest over 10,000 frames (more chunks of the entities cut by rows).
_COLUMN_ROWS = 200
_COLUMN_BYTES = 2 * 1024 * 1024
_FLUSH_NUM_ROWS = 200
_FLUSH_NUM_BYTES = 8 * 1024 * 1024


@dataclass(frozen=True, slots=True)
class SinkCost:
    """What the sink cost: frames written and their logging wall time (ms)."""

    frames: int
    total_ms: float

    @property
    def ms_per_frame(self) -> float:
        return self.total_ms / self.frames if self.frames else 0.0


class RerunSink:
    """Logs each `FrameResult` to a Rerun recording: an .rrd file, a live viewer, a web viewer.

    Args:
        path: the .rrd file to write (None: no file).
        spawn: start a native viewer and stream to it.
        serve_web: serve the web viewer and its gRPC proxy on 127.0.0.1 only (for a machine
            without a display), in a `rerun --serve-web --bind 127.0.0.1` child process that
            holds the recording; `web_url` is the address to open. The server outlives `close()`
            (so a finished replay stays viewable) until `stop_server()` or the end of the
            process group (Ctrl-C). Not the SDK's `serve_web_viewer`: in 0.41 it binds the
            viewer's HTTP port on all interfaces.
        application_id: Rerun application id (blueprints are matched to recordings by it).
        recording_id: Rerun recording id (default: random); give one to compare two records.
        blueprint: the layout to send; None sends `rrtrack.blueprint.default_blueprint()`.
        grpc_port, web_port: ports for `spawn` / `serve_web` (with both, the web proxy takes
            grpc_port + 1).
        footer: end the .rrd with its footer (the chunk index `rerun rrd verify` requires and the
            viewer pages a large file in by). Its index is held in memory until `close()`, ~8 kB a
            chunk; False keeps nothing (for a run without an end), and the SDK says so on stderr.

    Raises:
        ValueError: nothing to write to (no path, no viewer).
    """

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        spawn: bool = False,
        serve_web: bool = False,
        application_id: str = APPLICATION_ID,
        recording_id: str | None = None,
        blueprint: rrb.BlueprintLike | None = None,
        grpc_port: int = 9876,
        web_port: int = 9090,
        footer: bool = True,
    ) -> None:
        if path is None and not spawn and not serve_web:
            raise ValueError("RerunSink needs somewhere to write: a path, spawn=True or serve_web=True")
        self.path = Path(path) if path is not None else None
        self.web_url: str | None = None
        self.grpc_url: str | None = None
        self.server: subprocess.Popen[bytes] | None = None
        # A file-only record is cut into chunks by size and rows alone (no 200 ms tick), so the same
        # results always give the same chunks: a replay then `rerun rrd compare`s equal to the live
        # run. The caps keep memory flat over a long run (see _FLUSH_NUM_ROWS). A live viewer keeps
        # the default tick, for latency.
        batcher = None if spawn or serve_web else rr.ChunkBatcherConfig(
            flush_tick=_NEVER_S, flush_num_bytes=_FLUSH_NUM_BYTES, flush_num_rows=_FLUSH_NUM_ROWS)
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id, batcher_config=batcher)
        # Wall-clock timelines would make two records of the same results differ, too.
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        sinks: list[Any] = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(self.path, write_footer=footer))
        if spawn:
            # The binary itself: `rr.spawn` looks for `rerun` on PATH, where a venv's may not be.
            rr.spawn(port=grpc_port, connect=False, hide_welcome_screen=True, executable_path=str(rerun_binary()),
                     recording=self.rec)
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{grpc_port}/proxy"))
        if serve_web:
            port = grpc_port + 1 if spawn else grpc_port
            self.server = _serve_web(port, web_port)
            self.grpc_url = f"rerun+http://127.0.0.1:{port}/proxy"
            self.web_url = f"http://127.0.0.1:{web_port}/?url={quote(self.grpc_url, safe='')}"
            sinks.append(rr.GrpcSink(self.grpc_url))
        self.rec.set_sinks(*sinks)
        self.rec.send_blueprint(blueprint if blueprint is not None else default_blueprint(),
                                make_active=True, make_default=True)
        # The default layout is the voting view's; a view with a layout of its own switches to it.
        self._auto_blueprint = blueprint is None
        self._log_static()
        # A file-only record gets its per-frame rows in columns (the same rows, see Rows and Series);
        # a viewer gets them live.
        self._file_only = self.path is not None and not spawn and not serve_web
        self._rows = Rows(self.rec, max_rows=_COLUMN_ROWS, max_bytes=_COLUMN_BYTES) if self._file_only else None
        self._out: Any = self._rows if self._rows is not None else self.rec
        self._series = Series(self.rec, batch_rows=_COLUMN_ROWS if self._file_only else 0)
        self._views = {kind: view(self._out, self._series) for kind, view in VIEWS.items()}
        self._kind: str | None = None  # the records kind seen last
        self._floor_from_sensor: np.ndarray | None = None
        self._learning = False
        self._frames = 0
        self._total_ms = 0.0
        self._footer = footer
        self._closed = False

    # -- static facts -------------------------------------------------------------------------

    def _log_static(self) -> None:
        rec = self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world", rr.AnnotationContext([rr.AnnotationInfo(id=i, label=name, color=rgb) for i, name, rgb in CLASSES]),
                static=True)
        rec.log("world/sensor", rr.TransformAxes3D(0.5), static=True)
        # Nothing static on `log`: static data would hide every temporal row of the same component.

    # -- one frame ----------------------------------------------------------------------------

    def write_latency(self, result: FrameResult, latency_ms: float) -> None:
        """A live run's latency of this frame (last packet received -> every output written), on its timelines."""
        self.rec.set_time("frame", sequence=result.frame.index)
        self.rec.set_time("sensor_time", timestamp=np.datetime64(result.frame.stamp_ns, "ns"))
        self._series.at(result.frame.index, result.frame.stamp_ns)
        self._series.line("stats/latency_ms", latency_ms, color=(255, 200, 60))

    def write(self, result: FrameResult) -> None:
        """Log every stage of one frame."""
        t0 = time.perf_counter()
        rec = self.rec
        frame = result.frame
        rec.set_time("frame", sequence=frame.index)
        rec.set_time("sensor_time", timestamp=np.datetime64(frame.stamp_ns, "ns"))
        self._series.at(frame.index, frame.stamp_ns)
        if self._rows is not None:
            self._rows.at(frame.index, frame.stamp_ns)

        records = result.records
        if records is not None and records.kind != self._kind:
            self._kind = records.kind
            layout = self._views[records.kind].layout
            if layout is not None and self._auto_blueprint:
                rec.send_blueprint(default_blueprint(layout), make_active=True, make_default=True)
        # A frame without records (no floor yet) clears the entities of the view seen last.
        view = self._views[self._kind or VotingView.kind]

        self._log_transform(result.floor_from_sensor)
        self._log_points(result, view, records)
        view.log(result, records)  # type: ignore[arg-type]
        self._log_tracks(result)
        self._log_stats(result)
        self._log_text(result)
        self._frames += 1
        self._total_ms += (time.perf_counter() - t0) * 1e3

    def _log_transform(self, floor_from_sensor: np.ndarray | None) -> None:
        if floor_from_sensor is None:
            return  # a light record without the floor: the last transform holds
        if self._floor_from_sensor is not None and np.array_equal(floor_from_sensor, self._floor_from_sensor):
            return
        self._floor_from_sensor = np.array(floor_from_sensor, np.float64)
        self.rec.log("world/sensor", rr.Transform3D(translation=floor_from_sensor[:3, 3], mat3x3=floor_from_sensor[:3, :3]))

    def _log_points(self, result: FrameResult, view: VotingView | SvmView, records: Any) -> None:
        frame = result.frame
        n = len(frame)
        cls = np.full(n, BACKGROUND, np.uint16)
        seg_idx = np.zeros(0, np.int64)
        seg_obj = np.zeros(0, np.int32)
        if records is not None:
            m = view.membership(records)
            if m.foreground is not None and m.foreground.shape == (n,):
                cls[m.foreground] = FOREGROUND
            roi = m.roi_index
            cls[roi] = IN_ROI
            if m.point_object is not None and m.point_object.shape == roi.shape:
                in_obj = m.point_object >= 0
                seg_idx = roi[in_obj]
                seg_obj = m.point_object[in_obj]
                cls[seg_idx] = IN_OBJECT
                if m.person is not None and m.person.any():
                    cls[seg_idx[m.person[seg_obj]]] = ON_PERSON
        self._out.log("world/sensor/points", points3d(frame.points_xyz, class_ids=cls, radii=[0.012]))
        segments = view.segments(frame, records, seg_idx, seg_obj) if seg_idx.size else no_points()
        self._out.log("world/sensor/segments", segments)

    def _log_tracks(self, result: FrameResult) -> None:
        rec = self._out
        tracks = result.tracks
        t = len(tracks)
        if t == 0:
            rec.log("world/tracks", no_boxes(), _track_values(tracks))
            rec.log("world/tracks/velocity", arrows3d(origins=Z3, vectors=Z3))
            rec.log("world/tracks/trails", line_strips3d([]))
            return
        floor_from_sensor = self._floor_from_sensor if self._floor_from_sensor is not None else np.eye(4)
        rot, off = floor_from_sensor[:3, :3], floor_from_sensor[:3, 3]
        centers = (tracks.centers @ rot.T + off).astype(np.float32)
        colors = PALETTE[tracks.ids % len(PALETTE)]
        labels = [f"T{i}" if miss == 0 else f"T{i} (coasting {miss})" for i, miss in zip(tracks.ids.tolist(), tracks.misses.tolist())]
        rec.log("world/tracks", boxes3d(centers=centers, sizes=tracks.sizes, colors=colors, labels=labels,
                                        class_ids=[TRACK], radii=[0.025], fill_mode=VEILED),
                _track_values(tracks))
        vel = np.column_stack([tracks.velocities, np.zeros(t, np.float32)]).astype(np.float32)
        rec.log("world/tracks/velocity", arrows3d(origins=centers, vectors=vel, colors=colors, radii=[0.015]))
        trails = [(trail @ rot.T + off).astype(np.float32) for trail in tracks.trails]
        rec.log("world/tracks/trails", line_strips3d(trails, colors=colors[: len(trails)], radii=[0.015]))

    def _log_stats(self, result: FrameResult) -> None:
        total = 0.0
        for s in result.stages:
            total += s.ms
            self._series.line(f"stats/ms/{s.name}", s.ms)
            self._series.line(f"stats/bytes/{s.name}", float(s.output_bytes))
        if result.stages:
            self._series.line("stats/ms/total", total)
        # The raw input as a stage would publish it (x y z intensity float32: the methods' own
        # POINT_BYTES), against which the stage outputs are compared (voting paper Table 4).
        self._series.line("stats/bytes/raw", float(len(result.frame) * POINT_BYTES))

    def _log_text(self, result: FrameResult) -> None:
        # Background learning is the voting method's: a frame without records (no floor yet) or
        # with svm records is not learning it.
        learning = result.background_learning
        if learning and not self._learning:
            self.rec.log("log", rr.TextLog(f"frame {result.frame.index}: learning background", level=rr.TextLogLevel.INFO))
        self._learning = learning
        for w in result.warnings:
            self.rec.log("log", rr.TextLog(f"frame {result.frame.index}: {w}", level=rr.TextLogLevel.WARN))

    # -- lifetime -----------------------------------------------------------------------------

    @property
    def cost(self) -> SinkCost:
        """Frames written so far and the wall time spent logging them."""
        return SinkCost(self._frames, self._total_ms)

    def close(self) -> None:
        """Flush everything and close the file / connections (idempotent); a web server stays up."""
        if self._closed:
            return
        self._closed = True
        self._series.flush()
        if self._rows is not None:
            self._rows.flush()
        try:
            # Bounded: after its file writer failed (a full disk) the SDK's flush has been seen to wait forever.
            # Well within the record writer's 30 s to close (`rrtrack.sinks.writer.CLOSE_DEADLINE_S`), so
            # that the failure is told (below) and the file cut to whole messages; a sound flush of the
            # last chunks (up to _FLUSH_NUM_ROWS frames) takes well under a second.
            self.rec.flush(timeout_sec=20.0)
        except RuntimeError as exc:  # a viewer closed mid-run: the file is still finished below
            warnings.warn(f"Rerun: {exc}", RuntimeWarning, stacklevel=2)
            if self._file_only and "timed out" in str(exc).lower():
                # Its file writer is gone (seen after a write past a file-size limit): disconnecting
                # would wait on it for good. The record is left as written (cut by the caller).
                return
        self.rec.disconnect()  # the file writer ends: the footer is written, or its write failed
        # A writer that failed on the last chunks (a file-size limit, a full disk: they are written
        # at this flush, up to _FLUSH_NUM_ROWS frames at once) says nothing to Python; no footer does.
        if self.path is not None and self._footer and not _has_footer(self.path):
            warnings.warn(f"Rerun: {self.path}: the file writer stopped before the end of the record", RuntimeWarning,
                          stacklevel=2)

    def stop_server(self) -> None:
        """Stop the web server started by `serve_web` (no-op without one)."""
        if self.server is not None and self.server.poll() is None:
            self.server.terminate()
            self.server.wait(timeout=10)

    def __enter__(self) -> RerunSink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def _has_footer(path: Path) -> bool:
    from rerun_bindings import check_for_rrd_footer

    try:
        return bool(check_for_rrd_footer(path))
    except Exception:  # unreadable: no footer either
        return False


def _track_values(tracks: Any) -> Batches:
    return any_values(track_id=arr(tracks.ids, len(tracks), pa.int32()), misses=arr(tracks.misses, len(tracks), pa.int32()),
                      score=arr(tracks.scores, len(tracks)))


# -- the viewer binary and the web server ------------------------------------------------------------


def rerun_binary() -> Path:
    """The rerun viewer binary itself, not the `rerun` Python wrapper script (which would run it
    as a grandchild that outlives `terminate()`); looked up as `rerun_cli/__main__.py` does."""
    import rerun_cli

    if "RERUN_CLI_PATH" in os.environ:
        return Path(os.environ["RERUN_CLI_PATH"])
    here = Path(rerun_cli.__file__).parent
    suffix = ".exe" if sys.platform.startswith("win") else ""
    for candidate in (here / "Rerun.app" / "Contents" / "MacOS" / "Rerun", here / f"rerun{suffix}"):
        if candidate.exists():
            return candidate
    found = shutil.which("rerun")
    if found is None:
        raise RuntimeError("serve_web needs the rerun binary of rerun-sdk (rerun_cli), which was not found")
    return Path(found)


def _server_dies_with(parent_pid: int) -> Any:
    """preexec_fn for the web server: it ends with rrtrack, even on kill -9 (`rrtrack.children`)."""
    from rrtrack.children import die_with_parent

    return lambda: die_with_parent(parent_pid)


def _serve_web(grpc_port: int, web_port: int, *, timeout_s: float = 15.0) -> subprocess.Popen[bytes]:
    """Start `rerun --serve-web` bound to 127.0.0.1 and wait until its gRPC port accepts."""
    exe = rerun_binary()
    proc = subprocess.Popen([str(exe), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
                             "--web-viewer-port", str(web_port), "--hide-welcome-screen"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            preexec_fn=_server_dies_with(os.getpid()))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"rerun --serve-web exited with code {proc.returncode} (ports {grpc_port}, {web_port} in use?)")
        try:
            with socket.create_connection(("127.0.0.1", grpc_port), timeout=0.2):
                return proc
        except OSError:
            time.sleep(0.1)
    proc.terminate()
    raise RuntimeError(f"rerun --serve-web did not listen on 127.0.0.1:{grpc_port} within {timeout_s:g} s")
