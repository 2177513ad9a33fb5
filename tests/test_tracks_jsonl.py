"""The tracks as JSON lines: one flushed object per frame, the tracks CSV's values, quiet when the reader goes away."""

from __future__ import annotations

import csv
import io
import json
import os
import select
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rrtrack
from rrtrack.sinks.tracks_csv import COLUMNS, TracksCsvSink
from rrtrack.sinks.tracks_jsonl import TracksJsonlSink, tracks_line
from rrtrack.types import Frame, FrameResult, Tracks

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 s of one person walking (simulated case 1, OS1-32): long enough for a confirmed track."""
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.record import write_recording
    from rrtrack.sim.sensors import os1_32

    path = tmp_path_factory.mktemp("walk") / "case1.mcap"
    write_recording(build_case("case1", os1_32(), seed=0, duration_s=4.0), path)
    return path


def _result(index: int, n_tracks: int = 1) -> FrameResult:
    """A frame with `n_tracks` made-up people."""
    rng = np.random.default_rng(index)
    tracks = Tracks(np.arange(1, n_tracks + 1, dtype=np.int32), rng.uniform(-5, 5, (n_tracks, 3)).astype(np.float32),
                    rng.uniform(0.3, 1.8, (n_tracks, 3)).astype(np.float32), np.zeros((n_tracks, 2), np.float32),
                    np.zeros(n_tracks, np.int32), rng.uniform(0, 1, n_tracks).astype(np.float32))
    frame = Frame(stamp_ns=1_700_000_000_000_000_000 + index * 100_000_000, frame_id="os_sensor", index=index,
                  points_xyz=np.zeros((1, 3), np.float32) + 1)
    return FrameResult(frame=frame, method="voting", tracks=tracks)


def test_lines_hold_the_rows_of_tracks_csv(walk: Path, tmp_path: Path) -> None:
    """For the same run, the JSON lines and tracks.csv hold the same rows; one line per frame, empty ones too."""
    with TracksCsvSink(tmp_path / "tracks.csv") as tracks_csv, TracksJsonlSink(tmp_path / "tracks.jsonl") as jsonl:
        results = list(rrtrack.track(walk, "voting", sinks=[tracks_csv, jsonl]))
    with open(tmp_path / "tracks.csv", newline="") as f:
        reader = csv.reader(f)
        assert tuple(next(reader)) == COLUMNS
        csv_rows = [(int(r[0]), int(r[1]), int(r[2]), *(float(v) for v in r[3:])) for r in reader]
    lines = [json.loads(line) for line in (tmp_path / "tracks.jsonl").read_text().splitlines()]
    assert [(d["frame"], d["timestamp_ns"]) for d in lines] == [(r.frame.index, r.frame.stamp_ns) for r in results]
    json_rows = [(d["frame"], d["timestamp_ns"], *(t[c] for c in COLUMNS[2:])) for d in lines for t in d["tracks"]]
    assert len(csv_rows) > 20, "the run has few tracks: the comparison would prove little"
    assert json_rows == csv_rows
    assert jsonl.lines == len(results) and any(not d["tracks"] for d in lines)


def test_each_frame_is_flushed_as_it_is_written() -> None:
    """A reader at the other end of a pipe has each frame's line as soon as `write` returns."""
    read_fd, write_fd = os.pipe()
    with os.fdopen(read_fd, "r") as reader, os.fdopen(write_fd, "w") as writer:
        sink = TracksJsonlSink(writer)
        for i in range(3):
            sink.write(_result(i))
            ready, _, _ = select.select([reader], [], [], 5.0)
            assert ready, f"frame {i} was not flushed"
            assert json.loads(reader.readline()) == tracks_line(_result(i))
        sink.close()
        assert not writer.closed  # a stream given is the caller's


def test_a_closed_pipe_ends_the_output_quietly() -> None:
    """`rrtrack ... --tracks-out - | head -n 1`: the writer sees the reader go, stops, exits 0 and says nothing,
    even when more is printed to stdout afterwards."""
    script = (
        "import sys, time\n"
        f"sys.path.insert(0, {str(ROOT / 'tests')!r})\n"
        "from test_tracks_jsonl import _result\n"
        "from rrtrack.sinks.tracks_jsonl import TracksJsonlSink\n"
        "sink = TracksJsonlSink('-')\n"
        "for i in range(1000):\n"
        "    sink.write(_result(i))\n"
        "    if sink.pipe_closed: break\n"
        "    time.sleep(0.01)\n"
        "print('the CLI writing to stdout after the reader left', flush=True)\n"
        "sys.exit(0 if sink.pipe_closed else 3)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        first = json.loads(proc.stdout.readline())  # type: ignore[union-attr]
        proc.stdout.close()  # type: ignore[union-attr]
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert first["frame"] == 0 and len(first["tracks"]) == 1
    assert proc.returncode == 0, err.decode()
    assert err == b""


def test_a_line_has_the_csv_columns() -> None:
    """Track fields are the CSV's, in its order, rounded to its three decimals."""
    line = tracks_line(_result(4, n_tracks=2))
    assert list(line) == ["frame", "timestamp_ns", "tracks"]
    assert [list(t) for t in line["tracks"]] == [list(COLUMNS[2:])] * 2
    for t in line["tracks"]:
        assert all(round(t[c], 3) == t[c] for c in COLUMNS[3:])
    out = io.StringIO()
    sink = TracksJsonlSink(out)
    sink.write(_result(4, n_tracks=0))
    assert out.getvalue() == '{"frame":4,"timestamp_ns":1700000000400000000,"tracks":[]}\n'
