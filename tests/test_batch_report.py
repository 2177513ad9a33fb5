"""The batch report: batch.csv numbers computed by hand from small run folders, and its two PNGs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rrtrack.batch.report as report
from rrtrack.batch.report import (
    BATCH_COLUMNS,
    occupancy,
    plot_occupancy,
    plot_people_over_time,
    read_run,
    recording_stats,
    write_batch_csv,
    write_report,
)
from rrtrack.errors import CorruptInputError, InputNotFoundError

T0_NS = 1_700_000_000_000_000_000
HEADER = "frame,timestamp_ns,track_id,x,y,z,length,width,height,score\n"
_ABSENT = object()


def make_run(folder: Path, rows: list[tuple[int, int, int, float, float, float]], *, frames: int, duration_s: float,
             hz: float | None = 250.0, floor_from_sensor: object = _ABSENT) -> Path:
    """A run folder as `rrtrack run` writes it: tracks.csv rows (frame, stamp_ns, id, x, y, z) and summary.json."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"{f},{t},{i},{x:.3f},{y:.3f},{z:.3f},0.500,0.500,1.700,0.900\n" for f, t, i, x, y, z in rows]
    (folder / "tracks.csv").write_text(HEADER + "".join(lines))
    summary: dict[str, object] = {"input": f"/data/{folder.name}.mcap", "format": "mcap", "method": "voting", "frames": frames,
                                  "duration_s": duration_s, "wall_s": 1.0, "hz": hz, "tracks_total": len({r[2] for r in rows}),
                                  "people_per_frame_mean": 0.0}
    if floor_from_sensor is not _ABSENT:
        summary["floor_from_sensor"] = floor_from_sensor
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def at_10hz(frame: int) -> int:
    return T0_NS + frame * 100_000_000


def two_then_one(folder: Path, **kw: object) -> Path:
    """2 people (ids 1, 2) for frames 0-9 at 10 Hz, then id 2 alone for frames 10-14, then 5 empty frames."""
    rows = [(f, at_10hz(f), i, 2.0 + 0.1 * f, -1.0 + i, -1.2) for f in range(10) for i in (1, 2)]
    rows += [(f, at_10hz(f), 2, 3.0, 1.0, -1.2) for f in range(10, 15)]
    return make_run(folder, rows, frames=20, duration_s=1.9, **kw)  # type: ignore[arg-type]


def test_person_seconds_max_people_and_counts_by_hand(tmp_path: Path) -> None:
    """2 people x 10 frames x 0.1 s + 1 x 5 x 0.1 s = 2.5 person-s; the 5 empty frames still count as frames."""
    stats = recording_stats(two_then_one(tmp_path / "a"))
    assert stats == {"frames": 20, "duration_s": 1.9, "tracks": 2, "person_seconds": pytest.approx(2.5), "max_people": 2,
                     "fps": 250.0}
    assert all(type(v) in (int, float) for v in stats.values())  # plain numbers: rows travel from Dask workers


def test_frames_with_nobody_in_between_count_one_median_period(tmp_path: Path) -> None:
    """Frames 0-4 and 10-11 with one person (no rows for 5-9): 7 frames x 0.1 s; frame 4 is not held through the gap."""
    rows = [(f, at_10hz(f), 1, 1.0, 1.0, 0.0) for f in [*range(5), 10, 11]]
    facts = read_run(make_run(tmp_path / "gap", rows, frames=12, duration_s=1.1))
    assert facts.person_seconds == pytest.approx(0.7)
    np.testing.assert_allclose(facts.frame_start_s, [0.0, 0.1, 0.2, 0.3, 0.4, 1.0, 1.1])


def test_periods_come_from_the_timestamps(tmp_path: Path) -> None:
    """Stamps 0, 100, 220, 300 ms with 1, 2, 1, 1 people: 0.1 + 2 x 0.12 + 0.08 + last (median 0.1) = 0.52 person-s."""
    stamps_ms = [0, 100, 220, 300]
    people = [1, 2, 1, 1]
    rows = [(f, T0_NS + ms * 1_000_000, i, 0.0, 0.0, 0.0) for f, (ms, n) in enumerate(zip(stamps_ms, people)) for i in range(n)]
    stats = recording_stats(make_run(tmp_path / "jitter", rows, frames=4, duration_s=0.3))
    assert stats["person_seconds"] == pytest.approx(0.52)
    assert stats["max_people"] == 2


def test_a_pause_in_the_recording_counts_one_period(tmp_path: Path) -> None:
    """Stamps 0, 0.1, 60.1, 60.2 s on consecutive frames: the 60 s pause counts 0.1 s, so 4 x 0.1 = 0.4 person-s."""
    stamps_ns = [0, 100_000_000, 60_100_000_000, 60_200_000_000]
    rows = [(f, T0_NS + t, 7, 0.0, 0.0, 0.0) for f, t in enumerate(stamps_ns)]
    facts = read_run(make_run(tmp_path / "pause", rows, frames=4, duration_s=60.2))
    assert facts.person_seconds == pytest.approx(0.4)
    np.testing.assert_allclose(facts.frame_start_s, [0.0, 0.1, 60.1, 60.2])


def test_time_starts_at_frame_zero_even_when_it_is_empty(tmp_path: Path) -> None:
    """Nobody in frames 0-4: the first row (frame 5) starts 5 x 0.1 s after the recording's start."""
    rows = [(f, at_10hz(f), 1, 0.0, 0.0, 0.0) for f in range(5, 8)]
    facts = read_run(make_run(tmp_path / "late", rows, frames=8, duration_s=0.7))
    np.testing.assert_allclose(facts.frame_start_s, [0.5, 0.6, 0.7])


def test_stamps_that_do_not_increase_fall_back_to_the_frame_index(tmp_path: Path) -> None:
    """All stamps equal: frames are frame x period apart, the period from summary.json (2.0 s / 4 steps = 0.5 s)."""
    rows = [(f, T0_NS, 1, 0.0, 0.0, 0.0) for f in range(3)]
    facts = read_run(make_run(tmp_path / "flat", rows, frames=5, duration_s=2.0))
    np.testing.assert_allclose(facts.frame_start_s, [0.0, 0.5, 1.0])
    assert facts.person_seconds == pytest.approx(1.5)


def test_empty_tracks_csv_gives_zeros_and_the_summary_frames(tmp_path: Path) -> None:
    """A header alone (nobody ever reported) and a zero-byte file: 0 tracks, 0 person-s, frames from the summary."""
    run = make_run(tmp_path / "empty", [], frames=30, duration_s=2.9)
    expected = {"frames": 30, "duration_s": 2.9, "tracks": 0, "person_seconds": 0.0, "max_people": 0, "fps": 250.0}
    assert recording_stats(run) == expected
    (run / "tracks.csv").write_text("")
    assert recording_stats(run) == expected


def test_fps_falls_back_to_frames_over_wall_time(tmp_path: Path) -> None:
    """No `hz` in the summary: 20 frames / 1.0 s wall = 20 frames/s."""
    assert recording_stats(two_then_one(tmp_path / "a", hz=None))["fps"] == pytest.approx(20.0)


def test_floor_from_sensor_moves_the_positions_into_the_floor_frame(tmp_path: Path) -> None:
    """A 90 degree turn about z and a shift (1, 2, 1.5): sensor (3, 0, -1.5) -> floor (1, 5), the sensor at (1, 2)."""
    floor_from_sensor = [[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 2.0], [0.0, 0.0, 1.0, 1.5], [0.0, 0.0, 0.0, 1.0]]
    rows = [(f, at_10hz(f), 1, 3.0, 0.0, -1.5) for f in range(4)] + [(f, at_10hz(f), 2, 0.0, -2.0, -0.6) for f in range(2)]
    facts = read_run(make_run(tmp_path / "turned", rows, frames=4, duration_s=0.3, floor_from_sensor=floor_from_sensor))
    assert facts.floor_frame
    np.testing.assert_allclose(facts.sensor_xy_m, [1.0, 2.0])
    np.testing.assert_allclose(np.unique(facts.xy_m, axis=0), [[1.0, 5.0], [3.0, 2.0]], atol=1e-9)
    occ = occupancy(facts, cell_m=0.25)
    assert occ.person_s.sum() == pytest.approx(facts.person_seconds) == pytest.approx(0.6)
    i = np.searchsorted(occ.x_edges, 1.0 + 0.1) - 1  # the cell holding (1, 5): 4 frames x 0.1 s
    j = np.searchsorted(occ.y_edges, 5.0 + 0.1) - 1
    assert occ.person_s[i, j] == pytest.approx(0.4)
    assert occ.x_edges[0] <= 0.5 and occ.y_edges[-1] >= 5.5  # margin around the people and the sensor


@pytest.mark.parametrize("value", [_ABSENT, None])
def test_without_floor_from_sensor_positions_stay_in_sensor_x_y(tmp_path: Path, value: object) -> None:
    """Absent or null `floor_from_sensor`: x, y as the CSV has them, and the report says it is the sensor frame."""
    facts = read_run(two_then_one(tmp_path / "plain", floor_from_sensor=value))
    assert not facts.floor_frame
    np.testing.assert_allclose(facts.xy_m[0], [2.0, 0.0])
    np.testing.assert_allclose(facts.sensor_xy_m, [0.0, 0.0])


def test_bad_run_folders_raise_clear_errors(tmp_path: Path) -> None:
    """No summary, junk in tracks.csv, a missing column or a bad transform: errors that name the file and the trouble."""
    run = two_then_one(tmp_path / "a")
    (run / "tracks.csv").write_text(HEADER + "0,1,1,abc,0,0,0,0,0,0\n")
    with pytest.raises(CorruptInputError, match="tracks.csv has a row that is not numbers"):
        recording_stats(run)
    (run / "tracks.csv").write_text("frame,track_id,x,y\n")
    with pytest.raises(CorruptInputError, match="lacks column.*timestamp_ns, z"):
        recording_stats(run)
    make_run(run, [], frames=1, duration_s=0.0, floor_from_sensor=[[1, 0], [0, 1]])
    with pytest.raises(CorruptInputError, match="floor_from_sensor is not a 4x4"):
        recording_stats(run)
    (run / "summary.json").unlink()
    with pytest.raises(InputNotFoundError, match="no summary.json"):
        recording_stats(run)


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_batch_csv_rows_numbers_and_a_one_line_quoted_reason(tmp_path: Path) -> None:
    """One decimal for durations, person-seconds and rate; a failed row: blank numbers, its reason on one line."""
    rows: list[dict[str, object]] = [
        {"recording": "mon", "input": "/d/mon.mcap", "status": "done", "frames": 20.0, "duration_s": 1.94, "tracks": 2,
         "person_seconds": 2.46, "max_people": 2, "fps": 123.456, "reason": "", "extra": "ignored"},
        {"recording": "tue", "input": "/d/tue.mcap", "status": "skipped", "frames": 0, "duration_s": 0.0, "tracks": 0,
         "person_seconds": 0.0, "max_people": 0, "fps": None},
        {"recording": "junk", "input": "/d/junk.mcap", "status": "failed", "frames": 3,
         "reason": "junk.mcap: not an MCAP file, bad magic\nsecond line\r\n"},
    ]
    path = tmp_path / "batch.csv"
    write_batch_csv(rows, path)
    text = path.read_text()
    assert text.count("\n") == 4  # header + one line per recording: the reason's newline is gone
    assert '"junk.mcap: not an MCAP file, bad magic second line"' in text  # quoted: it holds a comma
    got = _read_csv(path)
    assert tuple(got[0]) == BATCH_COLUMNS
    assert got[0] == {"recording": "mon", "input": "/d/mon.mcap", "status": "done", "frames": "20", "duration_s": "1.9",
                      "tracks": "2", "person_seconds": "2.5", "max_people": "2", "fps": "123.5", "reason": ""}
    assert got[1]["fps"] == "" and got[1]["person_seconds"] == "0.0" and got[1]["status"] == "skipped"
    assert [got[2][c] for c in ("frames", "duration_s", "tracks", "person_seconds", "max_people", "fps")] == [""] * 6
    assert got[2]["reason"] == "junk.mcap: not an MCAP file, bad magic second line"
    assert not list(tmp_path.glob("*.tmp"))


def test_batch_csv_rejects_an_unknown_status(tmp_path: Path) -> None:
    """Only done, skipped and failed are statuses."""
    with pytest.raises(ValueError, match="status 'ok' is not one of done, skipped, failed"):
        write_batch_csv([{"recording": "a", "status": "ok"}], tmp_path / "batch.csv")


def _png_shape(path: Path) -> tuple[int, ...]:
    import matplotlib.image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return matplotlib.image.imread(path).shape


def test_write_report_writes_csv_and_two_pngs_of_the_finished_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Done and skipped rows with a run folder are plotted, failed ones and folders without tracks.csv are not;
    a done row without numbers gets them from its folder."""
    two_then_one(tmp_path / "mon")
    make_run(tmp_path / "tue", [(f, at_10hz(f), 4, 1.0, 1.0, -1.0) for f in range(50)], frames=50, duration_s=4.9,
             floor_from_sensor=np.eye(4).tolist())
    (tmp_path / "gone").mkdir()
    rows: list[dict[str, object]] = [{"recording": "mon", "input": "/d/mon.mcap", "status": "done", "reason": ""},
                                     {"recording": "tue", "input": "/d/tue.mcap", "status": "skipped",
                                      **recording_stats(tmp_path / "tue")},
                                     {"recording": "gone", "input": "/d/gone.mcap", "status": "done"},
                                     {"recording": "junk", "input": "/d/junk.mcap", "status": "failed", "reason": "bad"}]
    plotted: list[list[str]] = []
    real_people, real_occupancy = report.plot_people_over_time, report.plot_occupancy

    def spy_people(runs: list[tuple[str, Path]], path: Path) -> Path:
        plotted.append([name for name, _ in runs])
        return real_people(runs, path)

    def spy_occupancy(runs: list[tuple[str, Path]], path: Path) -> Path:
        plotted.append([name for name, _ in runs])
        return real_occupancy(runs, path)

    monkeypatch.setattr(report, "plot_people_over_time", spy_people)
    monkeypatch.setattr(report, "plot_occupancy", spy_occupancy)
    paths = write_report(tmp_path, rows)
    assert paths == [tmp_path / "batch.csv", tmp_path / "people_over_time.png", tmp_path / "occupancy.png"]
    assert plotted == [["mon", "tue"], ["mon", "tue"]]
    got = {r["recording"]: r for r in _read_csv(paths[0])}
    assert list(got) == ["mon", "tue", "gone", "junk"]
    assert (got["mon"]["person_seconds"], got["mon"]["max_people"], got["mon"]["frames"]) == ("2.5", "2", "20")
    assert got["gone"]["frames"] == "" and got["junk"]["reason"] == "bad"
    for png in paths[1:]:
        h, w, channels = _png_shape(png)
        assert 150 <= h <= 1200 and 400 <= w <= 1600 and channels in (3, 4), (png.name, h, w)


def test_figures_stay_readable_for_fifty_recordings_and_cap_beyond(tmp_path: Path) -> None:
    """50 recordings: one figure of panels in a grid that fits a screen; past max_panels the first ones are drawn."""
    rng = np.random.default_rng(13)
    runs = []
    for k in range(50):
        n = int(rng.integers(0, 40))
        rows = [(f, at_10hz(f), 1 + (f // 20), float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), -1.0) for f in range(n)]
        runs.append((f"recording_{k:02d}", make_run(tmp_path / f"rec{k:02d}", rows, frames=40, duration_s=3.9)))
    for name, plot in (("people", plot_people_over_time), ("occupancy", plot_occupancy)):
        one = _png_shape(plot(runs[:1], tmp_path / f"{name}_1.png"))
        fifty = _png_shape(plot(runs, tmp_path / f"{name}_50.png"))
        for h, w, _ in (one, fifty):
            assert 150 <= h <= 2400 and 400 <= w <= 2000, (name, h, w)
        assert fifty[0] > 2 * one[0]  # more rows of panels, not smaller ones
        capped = _png_shape(plot(runs[:5], tmp_path / f"{name}_cap.png", max_panels=3))
        three = _png_shape(plot(runs[:3], tmp_path / f"{name}_3.png"))
        assert capped[1] == three[1] and 0 <= capped[0] - three[0] <= 20  # 3 panels' grid (5 take more columns) + the title's note


def test_a_long_recording_is_drawn_as_bin_means_that_keep_the_person_seconds(tmp_path: Path) -> None:
    """5000 reported frames: 1000 bins whose means integrate to the same person-seconds, and a PNG."""
    rng = np.random.default_rng(3)
    people = rng.integers(1, 4, 5000)
    rows = [(f, at_10hz(f), i, float(i), 0.0, 0.0) for f in range(5000) for i in range(int(people[f]))]
    run = make_run(tmp_path / "long", rows, frames=6000, duration_s=599.9)
    facts = read_run(run)
    edges, values = report._step_curve(facts)
    bin_edges, mean, most = report._binned(edges, values, 1000)
    assert float(np.sum(mean * np.diff(bin_edges))) == pytest.approx(facts.person_seconds) == pytest.approx(people.sum() * 0.1)
    assert most.max() == 3 and mean.max() <= 3
    assert _png_shape(plot_people_over_time([("long", run)], tmp_path / "long.png"))[0] >= 150


def test_no_finished_recording_still_writes_figures_that_say_so(tmp_path: Path) -> None:
    """A batch where everything failed replaces old figures with ones that say there is nothing to plot."""
    paths = write_report(tmp_path, [{"recording": "junk", "input": "/d/junk", "status": "failed", "reason": "bad"}])
    assert all(p.is_file() for p in paths)
    assert _png_shape(paths[1])[:2] == _png_shape(paths[2])[:2] == (160, 480)


def test_importing_the_report_does_not_import_matplotlib() -> None:
    """`import rrtrack` stays cheap: matplotlib is imported when a figure is drawn."""
    code = "import sys, rrtrack.batch.report; assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
