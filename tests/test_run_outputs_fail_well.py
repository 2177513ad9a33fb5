"""`rrtrack run` whose outputs cannot be written: one line naming the file (and frame), exit code 1,
and what was written before stays readable -- the archive up to its last whole frame, tracks.csv,
the .rrd, and a summary.json saying the run stopped and why.

Disk full is made two ways: a file-size limit (RLIMIT_FSIZE: EFBIG on the first write past it;
works anywhere) and a small tmpfs (ENOSPC; needs the right to mount, skipped without it).
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import resource
import signal
import subprocess
import sys
import uuid
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from rrtrack.io import open_source
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import write_recording
from rrtrack.sim.sensors import sensor_by_name


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "case1.mcap"
    write_recording(build_case("case1", sensor_by_name("vlp-16", 1.2), seed=0, duration_s=4.0), path)
    return path


def _run(args: list[str], *, file_limit: int | None = None, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    def limit() -> None:
        if file_limit is not None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
            resource.setrlimit(resource.RLIMIT_FSIZE, (file_limit, file_limit))

    return subprocess.run([sys.executable, "-m", "rrtrack.cli.main", "run", *args, "--quiet"], capture_output=True,
                          text=True, timeout=timeout, preexec_fn=limit)


def _error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.strip() and not line.startswith("warning:")]


@contextlib.contextmanager
def _tmpfs(where: Path, size: str, *options: str) -> Iterator[Path]:
    where.mkdir(parents=True, exist_ok=True)
    opts = ",".join((f"size={size}", *options))
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, f"rrtrack-test-{uuid.uuid4().hex[:8]}", str(where)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def _check_what_was_left(out: Path, stderr: str) -> tuple[str, int]:
    """One error line naming a file and frame; summary.json, tracks.csv, run.mcap and run.rrd readable."""
    lines = _error_lines(stderr)
    assert len(lines) == 1, stderr[-3000:]
    line = lines[0]
    assert line.startswith("rrtrack run: error: ") and " frame " in line, line
    assert "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped"].startswith("write error after "), summary.get("stopped")
    assert "running" not in summary
    frames = summary["frames"]
    assert frames >= 1
    with (out / "tracks.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "frame" and all(len(r) == 10 for r in rows)
    assert all(int(r[0]) < frames for r in rows[1:])
    archived = list(open_source(out / "run.mcap").frames())
    assert 1 <= len(archived) <= frames
    assert [f.index for f in archived] == list(range(len(archived)))
    # The .rrd as far as it was written: read whole (a cut one has no footer, read by a pass over it);
    # its frames are among the run's (the SDK holds a chunk's worth of frames before it writes them).
    frames_in_rrd = set()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer/manifest: a whole-file scan"
        for chunk in RrdReader(out / "run.rrd").stream():
            if not chunk.is_static:
                frames_in_rrd.update(chunk.to_record_batch().column("frame").to_pylist())
    assert frames_in_rrd <= set(range(frames))
    return line, len(archived)


def test_a_file_size_limit_ends_the_run_in_one_line_with_everything_readable(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    done = _run([str(recording), "-o", str(out)], file_limit=4_000_000)
    assert done.returncode == 1, done.stderr[-3000:]
    line, archived = _check_what_was_left(out, done.stderr)
    assert "(File too large)" in line
    assert (out / "run.mcap").stat().st_size <= 4_000_000


def test_a_full_disk_ends_the_run_in_one_line_with_everything_readable(recording: Path, tmp_path: Path) -> None:
    with _tmpfs(tmp_path / "small", "6m") as disk:
        out = disk / "out"
        done = _run([str(recording), "-o", str(out)])
        assert done.returncode == 1, done.stderr[-3000:]
        line, _ = _check_what_was_left(out, done.stderr)
        assert "(No space left on device)" in line


def test_an_output_folder_under_a_file_is_one_line(recording: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("in the way")
    done = _run([str(recording), "-o", str(blocker / "out")])
    assert done.returncode == 1
    assert _error_lines(done.stderr) == [f"rrtrack run: error: {blocker / 'out'}: the output folder cannot be created "
                                         "(Not a directory)"]
    assert blocker.read_text() == "in the way"


def test_an_output_folder_that_cannot_be_written_is_one_line(recording: Path, tmp_path: Path) -> None:
    if os.geteuid() != 0:  # permissions hold for an ordinary user
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o555)
        why, ctx = "Permission denied", contextlib.nullcontext(locked)
    else:  # root passes permission checks: a read-only file system refuses it all the same
        why, ctx = "Read-only file system", _tmpfs(tmp_path / "ro", "1m", "ro")
    with ctx as locked:
        done = _run([str(recording), "-o", str(locked / "out")])
        assert done.returncode == 1
        assert _error_lines(done.stderr) == [f"rrtrack run: error: {locked / 'out'}: the output folder cannot be created "
                                             f"({why})"]
        done = _run([str(recording), "-o", str(locked)])  # the folder exists, its files cannot be made
        assert done.returncode == 1
        assert _error_lines(done.stderr) == [f"rrtrack run: error: {locked / 'config.toml'}: cannot be written ({why})"]
