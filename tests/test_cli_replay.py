"""`rrtrack run` writes the archive and the .rrd; `rrtrack replay` rebuilds the same record."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from rrtrack.cli.main import main
from rrtrack.sinks.rerun import rerun_binary

SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "case1_os1-32_0.7s.mcap"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run")
    assert main(["run", str(SAMPLE), "-o", str(out), "--quiet"]) == 0
    return out


def test_run_writes_every_output(run_dir: Path) -> None:
    """run.mcap, run.rrd, tracks.csv, summary.json with bandwidth per stage, config.toml."""
    for name in ("run.mcap", "run.rrd", "tracks.csv", "summary.json", "config.toml"):
        assert (run_dir / name).stat().st_size > 0, name
    bw = json.loads((run_dir / "summary.json").read_text())["bandwidth"]
    assert bw["input"]["share_of_input"] == 1.0
    assert 0 < bw["voxels"]["bytes_per_frame"] < bw["input"]["bytes_per_frame"]
    assert (run_dir / "run.mcap").stat().st_size <= 1.5 * SAMPLE.stat().st_size


def test_replay_of_the_archive_is_the_same_record(run_dir: Path, tmp_path: Path) -> None:
    """replay --save of run.mcap gives an .rrd that `rerun rrd compare` finds equal to run.rrd."""
    out = tmp_path / "replay.rrd"
    assert main(["replay", str(run_dir / "run.mcap"), "--save", str(out), "--quiet"]) == 0
    # run.rrd is written by the run's record writer process; the SDK may order one entity's chunks
    # differently in another process, so the records are compared as sets of rows (still every row).
    cmp = subprocess.run([str(rerun_binary()), "rrd", "compare", "--unordered", str(run_dir / "run.rrd"), str(out)], capture_output=True, text=True)
    assert cmp.returncode == 0, cmp.stderr[-2000:]


def test_archive_is_a_valid_input(run_dir: Path, tmp_path: Path) -> None:
    """Re-running the archive (the debugging loop) gives the same tracks as the original input."""
    assert main(["run", str(run_dir / "run.mcap"), "-o", str(tmp_path), "--quiet", "--no-rrd"]) == 0
    assert (tmp_path / "tracks.csv").read_text() == (run_dir / "tracks.csv").read_text()


@pytest.mark.parametrize("method", ["voting", "svm", "hybrid"])
def test_replay_of_a_raw_recording_runs_the_method(method: str, tmp_path: Path) -> None:
    """replay --method M of a raw recording draws what `rrtrack run --method M` records; --frames A:B only those frames."""
    from rerun.chunk import RrdReader

    from behaviour_digest import frozen_stage_clock, rrd_digest

    with frozen_stage_clock():  # stage times are the only values two runs may differ in
        assert main(["run", str(SAMPLE), "-o", str(tmp_path / "run"), "--method", method, "--quiet", "--no-archive"]) == 0
        assert main(["replay", str(SAMPLE), "--method", method, "--save", str(tmp_path / "all.rrd"), "--quiet"]) == 0
        assert main(["run", str(SAMPLE), "-o", str(tmp_path / "part"), "--method", method, "--frames", "2:5", "--quiet",
                     "--no-archive"]) == 0
        assert main(["replay", str(SAMPLE), "--method", method, "--frames", "2:5", "--save", str(tmp_path / "part.rrd"),
                     "--quiet"]) == 0
    assert rrd_digest(tmp_path / "all.rrd") == rrd_digest(tmp_path / "run" / "run.rrd")
    assert rrd_digest(tmp_path / "part.rrd") == rrd_digest(tmp_path / "part" / "run.rrd")
    frames = {v for chunk in RrdReader(tmp_path / "part.rrd").stream() if "frame" in chunk.timeline_names
              for v in chunk.to_record_batch().column("frame").to_pylist()}
    assert frames == {2, 3, 4}
    views = {chunk.entity_path for chunk in RrdReader(tmp_path / "all.rrd").stream()}
    assert ("/world/sensor/clusters" in views) == (method == "svm")
    assert method == "svm" or "/world/objects" in views


def test_replay_refuses_a_bad_frame_range(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--frames 5:2 ends in exit 1 and one line naming the option, before anything opens."""
    assert main(["replay", str(SAMPLE), "--frames", "5:2", "--save", str(tmp_path / "x.rrd")]) == 1
    assert "--frames" in capsys.readouterr().err and not (tmp_path / "x.rrd").exists()


def test_replay_of_an_rrd_with_save_copies_it(run_dir: Path, tmp_path: Path) -> None:
    """An .rrd is opened as it is; --save just writes it out."""
    assert main(["replay", str(run_dir / "run.rrd"), "--save", str(tmp_path / "c.rrd")]) == 0
    assert (tmp_path / "c.rrd").read_bytes() == (run_dir / "run.rrd").read_bytes()


def test_replay_without_a_display_says_what_to_do(run_dir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """No DISPLAY and neither --web nor --save: exit 1 and one line naming both options."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["replay", str(run_dir / "run.mcap")]) == 1
    err = capsys.readouterr().err
    assert "no display to open a viewer on" in err and "--web" in err and "--save" in err


def test_replay_missing_file_is_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A missing file: exit 1 with the path named."""
    assert main(["replay", str(tmp_path / "none.mcap"), "--save", str(tmp_path / "x.rrd")]) == 1
    assert "none.mcap: no such file" in capsys.readouterr().err


def test_run_reports_a_bad_message_decoded_in_the_child_process(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A malformed PointCloud2 mid-file (decoded in the prefetch process) ends the run with exit 1 and its place."""
    import numpy as np
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    from rrtrack.io.write import POINTCLOUD2_MSGDEF, pointcloud2_cdr
    from rrtrack.types import Frame

    store = get_typestore(Stores.ROS2_HUMBLE)
    frame = Frame(1, "s", 0, np.ones((10, 3), np.float32))
    msg = store.deserialize_cdr(pointcloud2_cdr(frame, store), "sensor_msgs/msg/PointCloud2")
    msg.width, msg.row_step = 11, 11 * msg.point_step
    with (tmp_path / "bad.mcap").open("wb") as f:
        w = Writer(f)
        w.start("ros2", "t")
        cid = w.register_channel("/points", "cdr", w.register_schema("sensor_msgs/msg/PointCloud2", "ros2msg", POINTCLOUD2_MSGDEF.encode()))
        w.add_message(cid, 1, pointcloud2_cdr(frame, store), 1)
        w.add_message(cid, 2, bytes(store.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2")), 2)
        w.finish()
    assert main(["run", str(tmp_path / "bad.mcap"), "-o", str(tmp_path / "out"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "bad.mcap:/points#1: data holds 120 bytes but height 1 x row_step 132" in err


@pytest.fixture(scope="module")
def svm_run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`rrtrack run --method svm` on a 4 s case1 simulation, with quotas small enough to retrain."""
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.record import write_recording
    from rrtrack.sim.sensors import os1_32

    out = tmp_path_factory.mktemp("svm_run")
    source = out / "case1.mcap"
    write_recording(build_case("case1", os1_32(), seed=1, duration_s=4.0), source)
    cfg = out / "small_quotas.toml"
    cfg.write_text("[learning]\nround_positives = 2\nround_negatives = 2\n\n"
                   "[experts]\nhuman_min_path_m = 1.0\nhuman_max_mean_speed_mps = 1.5\n")
    assert main(["run", str(source), "-o", str(out), "--method", "svm", "--config", str(cfg), "--quiet"]) == 0
    return out


def test_svm_replay_of_the_archive_is_the_same_record(svm_run_dir: Path, tmp_path: Path) -> None:
    """--method svm: replay --save of run.mcap gives an .rrd `rerun rrd compare` finds equal to run.rrd."""
    summary = json.loads((svm_run_dir / "summary.json").read_text())
    assert summary["method"] == "svm" and len(summary["svm_learning"]["trainings"]) >= 2  # seed + a retraining
    assert {"clusters", "learning"} <= set(summary["bandwidth"]) and "voxels" not in summary["bandwidth"]
    out = tmp_path / "replay.rrd"
    assert main(["replay", str(svm_run_dir / "run.mcap"), "--save", str(out), "--quiet"]) == 0
    cmp = subprocess.run([str(rerun_binary()), "rrd", "compare", "--unordered", str(svm_run_dir / "run.rrd"), str(out)],
                         capture_output=True, text=True)
    assert cmp.returncode == 0, cmp.stderr[-2000:]
    # The comparison is not vacuous: the record holds the learning series and the clusters.
    from rerun.chunk import RrdReader

    entities = {chunk.entity_path for chunk in RrdReader(out).stream()}
    assert {"/learning/samples/retrained", "/learning/decisions", "/world/sensor/clusters"} <= entities
