"""`rrtrack run --tracks-out -` and `--publish`: the live outputs wired into the command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.record import write_recording
    from rrtrack.sim.sensors import os1_32

    path = tmp_path_factory.mktemp("walk") / "case1.mcap"
    write_recording(build_case("case1", os1_32(), seed=0, duration_s=4.0), path)
    return path


def test_tracks_out_dash_puts_only_json_lines_on_stdout(walk: Path, tmp_path: Path) -> None:
    """stdout holds one JSON line per frame and nothing else; the lines hold tracks.csv's rows."""
    proc = subprocess.run([sys.executable, "-m", "rrtrack.cli.main", "run", str(walk), "-o", str(tmp_path), "--quiet",
                           "--no-rrd", "--no-archive", "--tracks-out", "-"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [f["frame"] for f in lines] == list(range(40)) and "people tracked" in proc.stderr
    rows = [r.split(",") for r in (tmp_path / "tracks.csv").read_text().splitlines()[1:]]
    got = [(f["frame"], t["track_id"]) for f in lines for t in f["tracks"]]
    assert got == [(int(r[0]), int(r[2])) for r in rows] and len(got) >= 10


def test_publish_serves_the_run_and_reports_the_wire(walk: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--publish --publish-port 0: the server address is printed, and summary.json has the wire bandwidth (no client: 0 bytes)."""
    from rrtrack.cli.main import main

    assert main(["run", str(walk), "-o", str(tmp_path), "--quiet", "--no-rrd", "--publish", "--publish-port", "0"]) == 0
    assert "Foxglove WebSocket: ws://127.0.0.1:" in capsys.readouterr().err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "bandwidth_wire" in summary and "bandwidth" in summary
    assert sum(v["bytes_per_frame"] for v in summary["bandwidth_wire"].values()) == 0  # nobody subscribed, nothing sent
