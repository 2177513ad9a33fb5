"""One recording of a batch, as a Dask task: run into a temporary folder, move it in place when complete.

A finished output folder holds `batch.json`, written last: what made it (the input's content
hash, the effective configuration's hash, rrtrack's version, the method and the records asked
for). A rerun skips a recording whose `batch.json` says the same; anything else (no marker, a
changed input, configuration or version) is run again. Work goes to `OUTDIR/.partial/<name>-<id>/`
on the same file system and is renamed to `OUTDIR/<name>/` only when every file is written, so a
killed worker, a full disk or Ctrl-C never leaves a folder that looks finished.

Every function here takes and returns plain data (paths as strings, dicts), so a task can run on
any worker of a cluster that sees the same paths.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import uuid
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from rrtrack.errors import InputWarning, RrtrackError

MARKER = "batch.json"
PARTIAL = ".partial"


@dataclass(frozen=True, slots=True)
class JobSpec:
    """What one recording's task needs (all plain values: it travels to the worker)."""

    name: str
    input: str
    outdir: str
    method: str = "voting"
    config_path: str | None = None
    archive: str = "none"  # "full" / "stages" (`rrtrack.archive.format.ARCHIVE_KINDS`) or "none"
    rrd: bool = False
    topic: str | None = None
    fmt: str | None = None
    sensor: str | None = None
    force: bool = False
    split_s: float | None = None
    warmup_s: float | None = None

    @property
    def final_dir(self) -> Path:
        return Path(self.outdir) / self.name


def identity(spec: JobSpec) -> dict[str, Any]:
    """What an output folder must have been made from to count as this job's: hashes and settings."""
    from rrtrack import __version__
    from rrtrack import config as config_mod
    from rrtrack.archive.source import content_hash

    cfg_text = config_mod.dumps(config_mod.load(spec.config_path))
    return {"input": spec.input, "input_hash": content_hash(Path(spec.input)),
            "config_hash": hashlib.sha256(cfg_text.encode()).hexdigest(), "rrtrack_version": __version__,
            "method": spec.method, "archive": spec.archive, "rrd": spec.rrd, "topic": spec.topic, "format": spec.fmt,
            "sensor": spec.sensor, "split_s": spec.split_s, "warmup_s": spec.warmup_s if spec.split_s else None}


def finished(final_dir: Path, ident: dict[str, Any]) -> bool:
    """True when `final_dir` is a complete output made from exactly `ident` (its input path aside)."""
    try:
        marker = json.loads((final_dir / MARKER).read_text())
    except (OSError, ValueError):
        return False
    same = all(marker.get("identity", {}).get(k) == v for k, v in ident.items() if k != "input")
    return same and (final_dir / "tracks.csv").is_file() and (final_dir / "summary.json").is_file()


def row(spec: JobSpec, status: str, *, reason: str = "", run_dir: Path | None = None) -> dict[str, Any]:
    """A batch.csv row; the numbers from the run folder when there is one."""
    out: dict[str, Any] = {"recording": spec.name, "input": spec.input, "status": status, "reason": one_line(reason)}
    if run_dir is not None:
        from rrtrack.batch.report import recording_stats

        out.update(recording_stats(run_dir))
        if not reason:  # a finished run's input trouble (a damaged file read up to the damage) is worth a look
            out["reason"] = one_line("; ".join(run_warnings(run_dir)))[:400]
    return out


def run_warnings(run_dir: Path) -> list[str]:
    """The warnings `rrtrack run` would print for a finished run (not the routine ones)."""
    try:
        warnings = json.loads((run_dir / "summary.json").read_text()).get("warnings", [])
    except (OSError, ValueError):
        return []
    routine = ("background learned", "dropped at the input")
    return [f"warning: {w}" for w in dict.fromkeys(map(str, warnings)) if not any(r in w for r in routine)]


def failure_reason(exc: BaseException, *, outdir: str = "") -> str:
    """The one line a failed row gives: rrtrack's own error as it reads, an OS error with its file,
    anything else (a bug, a worker that died repeatedly) by its type."""
    if isinstance(exc, RrtrackError):
        return str(exc)
    if isinstance(exc, OSError):  # the output side: disk full, permissions
        return f"{exc.filename or outdir}: {exc.strerror or exc}"
    if type(exc).__name__ == "KilledWorker":
        return "the workers running it died repeatedly (out of memory or killed); see the worker logs"
    return f"internal error: {type(exc).__name__}: {one_line(str(exc))}"


def failed(spec: JobSpec, exc: BaseException) -> dict[str, Any]:
    """The failed row of a task's exception (and the client told)."""
    progress("failed", name=spec.name)
    return row(spec, "failed", reason=failure_reason(exc, outdir=spec.outdir))


def one_line(text: str) -> str:
    return " ".join(str(text).split())


def partial_dir(spec: JobSpec) -> Path:
    """A fresh work folder for one attempt at the job (an attempt on a killed worker leaves its own)."""
    d = Path(spec.outdir) / PARTIAL / f"{spec.name}-{uuid.uuid4().hex[:12]}"
    d.mkdir(parents=True)
    return d


def progress(kind: str, **fields: Any) -> None:
    """Tell the batch's client how a task goes (a Dask event; nothing outside a worker)."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return
    worker.log_event("rrtrack-progress", {"kind": kind, **fields})


def run_recording(spec: JobSpec) -> dict[str, Any]:
    """The task of one recording: skipped when finished and current, else run and moved in place.

    Never raises for a bad recording: its row says `failed` with the error's one line. A worker
    that dies mid-task loses only its partial folder; the scheduler runs the task again elsewhere.
    """
    work: Path | None = None
    try:
        ident = identity(spec)
        if not spec.force and finished(spec.final_dir, ident):
            progress("skipped", name=spec.name)
            return row(spec, "skipped", run_dir=spec.final_dir)
        work = partial_dir(spec)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", InputWarning)
            run_into(spec, work, input_sha256=ident["input_hash"])
        complete(spec, ident, work)
        work = None
        done = row(spec, "done", run_dir=spec.final_dir)
        trouble = [f"warning: {w.message}" for w in caught if issubclass(w.category, InputWarning)]
        done["reason"] = one_line("; ".join(dict.fromkeys(trouble + ([done["reason"]] if done["reason"] else []))))[:400]
        return done
    except Exception as exc:  # a bad recording, the output side, or a bug: a row, never the end of the batch
        return failed(spec, exc)
    finally:
        if work is not None:
            shutil.rmtree(work, ignore_errors=True)


def run_into(spec: JobSpec, work: Path, *, input_sha256: str | None = None) -> dict[str, Any]:
    """`rrtrack run` of the whole recording into `work`, as the CLI runs it (same tracks.csv bytes)."""
    from rrtrack.io import open_source
    from rrtrack.runner import run

    info = open_source(spec.input, format=spec.fmt, topic=spec.topic, sensor=spec.sensor).info()
    progress("started", name=spec.name, total=next((t.count for t in info.topics if t.name == info.topic), 0))
    counted = {"n": 0, "t": time.monotonic()}

    def on_frame(k: int) -> None:
        counted["n"] += 1
        if time.monotonic() - counted["t"] >= 0.5:
            progress("frames", name=spec.name, frames=counted["n"])
            counted["n"], counted["t"] = 0, time.monotonic()

    archive = False if spec.archive == "none" else spec.archive  # run() checks the kind
    # Decoded in the worker's own process: the workers fill the cores already (a decoding child
    # each measured slower: 8 recordings on 2 workers 18.7 s against 17.2 s), and a daemonic
    # worker (a cluster started without `distributed.worker.daemon: false`) may not have one.
    prefetch = 0
    summary = run(spec.input, work, fmt=spec.fmt, topic=spec.topic, config_path=spec.config_path, method=spec.method,
                  archive=archive, rrd=spec.rrd, sensor=spec.sensor, quiet=True, on_frame=on_frame, prefetch_depth=prefetch,
                  input_sha256=input_sha256)
    progress("frames", name=spec.name, frames=counted["n"])
    return summary


def complete(spec: JobSpec, ident: dict[str, Any], work: Path) -> None:
    """Name the final folder in the summary, write the marker last, and move `work` into place."""
    final = spec.final_dir
    summary_path = work / "summary.json"
    summary = json.loads(summary_path.read_text())
    if "config" in summary:
        summary["config"] = str(final / "config.toml")
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")
    marker = {"identity": ident, "finished_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "spec": asdict(spec),
              "worker": _worker_address()}
    (work / MARKER).write_text(json.dumps(marker, indent=2) + "\n")
    _fsync_tree(work)
    old = None
    if final.exists():
        old = Path(spec.outdir) / PARTIAL / f"{spec.name}-old-{uuid.uuid4().hex[:12]}"
        os.rename(final, old)
    os.rename(work, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    progress("done", name=spec.name)


def _worker_address() -> str | None:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return None


def _fsync_tree(folder: Path) -> None:
    """Flush the folder's files before the rename that publishes them (a crash then leaves them whole)."""
    for f in folder.iterdir():
        if f.is_file():
            with open(f, "rb") as fh:
                os.fsync(fh.fileno())
