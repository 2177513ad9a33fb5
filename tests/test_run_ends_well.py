"""However a run ends -- SIGTERM, Ctrl-C, kill -9 -- what it wrote stays readable and no process of it lives on."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from rrtrack.replay import read_archive

from conftest import processes_gone


@pytest.fixture(scope="module")
def long_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """60 s of simulated case 1 (VLP-16): long enough that a run is still going when it is signalled."""
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.record import write_recording
    from rrtrack.sim.sensors import vlp_16

    path = tmp_path_factory.mktemp("long") / "case1_vlp16.mcap"
    write_recording(build_case("case1", vlp_16(), seed=0, duration_s=60.0), path)
    return path


def _start(args: list[str], cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "rrtrack.cli.main", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_frames(out: Path, n: int, proc: subprocess.Popen[str], recording: Path, timeout_s: float = 60.0) -> None:
    """Until the run's archive holds about `n` frames (it grows by about one input frame per frame)."""
    frame_bytes = recording.stat().st_size / 600
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        archive = out / "run.mcap"
        if archive.exists() and archive.stat().st_size > n * frame_bytes:
            return
        time.sleep(0.1)
    raise AssertionError("the run did not get going")


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT"])
def test_a_signalled_file_run_closes_its_outputs(how: str, long_recording: Path, tmp_path: Path) -> None:
    """SIGTERM or Ctrl-C mid-run: exit 130, one line, summary.json says it stopped, archive and CSV whole, no child left."""
    out = tmp_path / "out"
    proc = _start(["run", str(long_recording), "-o", str(out), "--quiet", "--no-rrd"], tmp_path)
    _wait_for_frames(out, 20, proc, long_recording)
    children = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
    assert children, "the run decodes in a child process"
    proc.send_signal(getattr(signal, how))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err.strip().endswith("rrtrack run: interrupted"), err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped"] == f"interrupted ({how}) after {summary['frames']} frame(s)" and 15 <= summary["frames"] < 600
    frames = list(read_archive(out / "run.mcap"))  # finished: no damage warning
    assert len(frames) == summary["frames"]
    rows = (out / "tracks.csv").read_text().splitlines()
    assert rows[0].startswith("frame,") and all(int(r.split(",")[0]) < summary["frames"] for r in rows[1:])
    assert processes_gone(children)


def test_kill_9_leaves_readable_records_and_nothing_behind(long_recording: Path, tmp_path: Path) -> None:
    """kill -9 runs no cleanup in the run: its decoder and record writer end with it anyway (the writer first
    finishes the records it was handed: the archive is whole, the .rrd verifies), summary.json says it did not
    finish, and no shared-memory segment is left in /dev/shm."""
    from rrtrack.sinks.rerun.sink import rerun_binary

    shm = Path("/dev/shm")
    before = set(shm.iterdir()) if shm.is_dir() else set()
    out = tmp_path / "out"
    proc = _start(["run", str(long_recording), "-o", str(out), "--quiet"], tmp_path)
    _wait_for_frames(out, 20, proc, long_recording)
    children = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
    assert len(children) >= 2, "the run decodes in one child process and writes its records in another"
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    assert processes_gone(children), "a child process outlived kill -9 of its run"
    after = set(shm.iterdir()) if shm.is_dir() else set()
    assert not {p.name for p in after - before if p.name.startswith(("psm_", "wnsm_"))}, "a /dev/shm segment was left"
    frames = list(read_archive(out / "run.mcap"))  # finished by the writer: no damage warning
    assert len(frames) >= 15 and [f.frame.index for f in frames] == list(range(len(frames)))
    verify = subprocess.run([str(rerun_binary()), "rrd", "verify", str(out / "run.rrd")], capture_output=True, text=True,
                            timeout=120)
    assert verify.returncode == 0, verify.stderr[-2000:]
    assert json.loads((out / "summary.json").read_text())["running"] is True


def test_sigterm_to_replay_web_stops_its_server(tmp_path: Path) -> None:
    """`rrtrack replay --web` then SIGTERM: exit, and the Rerun web server it started is gone (nothing left listening)."""
    sample = Path(__file__).resolve().parents[1] / "recordings" / "case1_os1-32_0.7s.mcap"
    proc = _start(["replay", str(sample), "--web", "--quiet"], tmp_path)
    deadline = time.monotonic() + 60
    server = []
    while time.monotonic() < deadline and not server:
        assert proc.poll() is None, proc.communicate()
        server = [c for c in psutil.Process(proc.pid).children(recursive=True) if "rerun" in " ".join(c.cmdline())]
        time.sleep(0.2)
    assert server, "no web server started"
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=30)
    assert processes_gone([s.pid for s in server]), "the web server outlived SIGTERM of replay --web"


def test_duration_ends_a_run_cleanly(long_recording: Path, tmp_path: Path) -> None:
    """--duration S: the run stops after about S seconds between frames, exit 0, summary.json says why."""
    from rrtrack.cli.main import main

    assert main(["run", str(long_recording), "-o", str(tmp_path), "--quiet", "--no-rrd", "--no-archive",
                 "--duration", "1.5"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stopped"] == f"--duration 1.5 s reached after {summary['frames']} frame(s)"
    assert 1 <= summary["frames"] < 600
