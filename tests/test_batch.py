"""`rrtrack batch`: inputs, failure isolation, resumption, a killed worker, Ctrl-C; tracks equal to serial runs."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from rrtrack.batch.inputs import find_recordings, unique_names
from rrtrack.cli.main import main
from rrtrack.errors import InputNotFoundError
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import write_recording
from rrtrack.sim.sensors import os1_32

from conftest import processes_gone


def _sim(path: Path, case: str, seed: int, duration_s: float) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_recording(build_case(case, os1_32(), seed=seed, duration_s=duration_s), path)
    return path


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two short simulated recordings and their serial `rrtrack run` tracks.csv."""
    root = tmp_path_factory.mktemp("batch_in")
    recs = {"a": _sim(root / "in" / "a.mcap", "case1", 0, 3.0), "b": _sim(root / "in" / "deeper" / "b.mcap", "case4", 1, 3.0)}
    for name, path in recs.items():
        assert main(["run", str(path), "-o", str(root / "serial" / name), "--no-archive", "--no-rrd", "--quiet"]) == 0
    return {**recs, "root": root}


def _rows(outdir: Path) -> dict[str, dict[str, str]]:
    with open(outdir / "batch.csv", newline="") as f:
        return {r["recording"]: r for r in csv.DictReader(f)}


def _batch(*args: str) -> int:
    return main(["batch", *args, "--quiet"])


# ------------------------------------------------------------------------------------ inputs


def test_inputs_folders_globs_lists_and_unique_names(tmp_path: Path) -> None:
    for rel in ("mon/sensor.mcap", "tue/sensor.mcap", "tue/other.bag", "tue/notes.txt.bak", "x/y/deep.pcap", ".hidden/z.mcap"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"x")
    listing = tmp_path / "todo.txt"
    listing.write_text("# the two days\nmon/sensor.mcap\ntue/*.bag   # a glob, relative to the list\n\n")
    got = find_recordings([str(tmp_path)])
    assert [r.path.relative_to(tmp_path).as_posix() for r in got] == ["mon/sensor.mcap", "tue/other.bag", "tue/sensor.mcap",
                                                                       "x/y/deep.pcap"]
    assert [r.name for r in got] == ["mon_sensor", "other", "tue_sensor", "deep"]
    assert [r.name for r in find_recordings([str(listing)])] == ["sensor", "other"]
    # The same file named twice (a glob and a path) is one recording.
    assert len(find_recordings([str(tmp_path / "mon" / "*.mcap"), str(tmp_path / "mon" / "sensor.mcap")])) == 1
    assert unique_names([Path("/a/b/s.mcap"), Path("/c/b/s.mcap")]) == ["a_b_s", "c_b_s"]
    # A link is listed under its own name, and a file named through a link and directly is one recording.
    (tmp_path / "today.mcap").symlink_to(tmp_path / "mon" / "sensor.mcap")
    assert [r.name for r in find_recordings([str(tmp_path / "today.mcap"), str(tmp_path / "mon" / "sensor.mcap")])] == ["today"]


def test_inputs_that_name_nothing_fail_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "list.txt").write_text("missing.mcap\n")
    with pytest.raises(InputNotFoundError, match="no such file"):
        find_recordings([str(tmp_path / "nope.mcap")])
    with pytest.raises(InputNotFoundError, match="holds no recording"):
        find_recordings([str(tmp_path / "empty")])
    with pytest.raises(InputNotFoundError, match=r"list.txt:1: 'missing.mcap': no such file"):
        find_recordings([str(tmp_path / "list.txt")])
    assert _batch(str(tmp_path / "*.mcap"), "-o", str(tmp_path / "out")) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the pattern matches no recording" in err[0]
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------ a batch with bad ones


def test_bad_recordings_fail_as_rows_the_rest_equal_serial_runs(good: dict[str, Path], tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "in"
    shutil.copytree(good["root"] / "in", src)
    (src / "junk.mcap").write_bytes(os.urandom(4000))
    data = (src / "a.mcap").read_bytes()
    (src / "head.mcap").write_bytes(data[:300])  # cut inside the header: nothing readable
    (src / "half.mcap").write_bytes(data[: len(data) // 2])  # cut mid-recording: the first frames are fine
    out = tmp_path / "out"
    assert _batch(str(src), "-o", str(out), "--workers", "2", "--archive", "none") == 1
    rows = _rows(out)
    assert {k: r["status"] for k, r in rows.items()} == {"a": "done", "b": "done", "half": "done", "head": "failed",
                                                         "junk": "failed"}
    assert "not an MCAP file" in rows["junk"]["reason"] and "no point-cloud topic" in rows["head"]["reason"]
    assert rows["half"]["reason"].startswith("warning: ") and "damaged" in rows["half"]["reason"]
    assert int(rows["half"]["frames"]) < int(rows["a"]["frames"]) == 30
    for name in ("a", "b"):  # byte for byte what `rrtrack run` writes
        assert (out / name / "tracks.csv").read_bytes() == (good["root"] / "serial" / name / "tracks.csv").read_bytes()
        summary = json.loads((out / name / "summary.json").read_text())
        assert summary["config"] == str(out.resolve() / name / "config.toml")
        assert json.loads((out / name / "batch.json").read_text())["identity"]["input_hash"]
    assert not (out / "head").exists() and not (out / "junk").exists() and not (out / ".partial").exists()
    assert (out / "people_over_time.png").stat().st_size > 0 and (out / "occupancy.png").stat().st_size > 0
    err = capsys.readouterr().err
    assert "failed: junk: " in err and "3 done, 0 skipped (finished before), 2 failed" in err


def test_rerun_skips_finished_redoes_changed_and_forced(good: dict[str, Path], tmp_path: Path) -> None:
    src = tmp_path / "in"
    shutil.copytree(good["root"] / "in", src)
    out = tmp_path / "out"
    assert _batch(str(src), "-o", str(out), "--workers", "1", "--archive", "none") == 0
    first = {n: (out / n / "batch.json").read_text() for n in ("a", "b")}
    assert _batch(str(src), "-o", str(out), "--workers", "1", "--archive", "none") == 0
    rows = _rows(out)
    assert {k: r["status"] for k, r in rows.items()} == {"a": "skipped", "b": "skipped"}
    assert rows["a"]["frames"] == "30" and float(rows["b"]["person_seconds"]) > 0  # the numbers of the finished run
    assert {n: (out / n / "batch.json").read_text() for n in ("a", "b")} == first
    _sim(src / "deeper" / "b.mcap", "case4", 2, 3.0)  # b's content changes (another seed), its name does not
    assert _batch(str(src), "-o", str(out), "--workers", "1", "--archive", "none") == 0
    assert {k: r["status"] for k, r in _rows(out).items()} == {"a": "skipped", "b": "done"}
    # Another configuration is another output.
    cfg = tmp_path / "c.toml"
    cfg.write_text("[tracking.tracker]\nconfirm_hits = 4\n")
    assert _batch(str(src), "-o", str(out), "--workers", "1", "--archive", "none", "--config", str(cfg)) == 0
    assert {k: r["status"] for k, r in _rows(out).items()} == {"a": "done", "b": "done"}
    assert _batch(str(src), "-o", str(out), "--workers", "1", "--archive", "none", "--config", str(cfg), "--force") == 0
    assert {k: r["status"] for k, r in _rows(out).items()} == {"a": "done", "b": "done"}


# --------------------------------------------------------------------- workers killed, Ctrl-C


def _descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _default_sigint() -> None:
    # A command started in the background of a non-interactive shell (`pytest ... &` in a CI
    # script) inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler in
    # it or in its children: the batch would rightly not hear Ctrl-C. The tests send it as a
    # terminal would, to a batch started in the foreground.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_batch(src: Path, out: Path, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "rrtrack.cli.main", "batch", str(src), "-o", str(out), "--quiet",
                             "--archive", "none", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=_default_sigint)


def _wait_for(predicate, timeout_s: float, proc: subprocess.Popen[bytes]) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        if proc.poll() is not None:
            raise AssertionError(f"batch ended early: {proc.communicate()[1].decode()[-2000:]}")
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("timed out waiting")


@pytest.fixture(scope="module")
def longer(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four 12 s recordings: each task lasts a few seconds, long enough to kill or interrupt."""
    root = tmp_path_factory.mktemp("batch_long")
    for k in range(4):
        _sim(root / f"r{k}.mcap", "case1", k, 12.0)
    return root


def test_a_worker_killed_mid_batch_its_recording_runs_again_elsewhere(longer: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _start_batch(longer, out, "--workers", "2")
    # A recording is under way when its partial folder has a tracks.csv being written.
    _wait_for(lambda: any((out / ".partial").glob("*/tracks.csv")) if (out / ".partial").exists() else False, 90, proc)
    family = _descendants(proc.pid)
    # The local cluster's nannies live in the batch process; each spawns its worker process.
    workers = [p for p in psutil.Process(proc.pid).children() if "spawn_main" in " ".join(p.cmdline())]
    assert len(workers) == 2, [p.cmdline() for p in family]
    # Both workers are in the middle of a recording once two partial folders hold a tracks.csv.
    _wait_for(lambda: len(list((out / ".partial").glob("*/tracks.csv"))) >= 2, 60, proc)
    victim = workers[0]
    victim.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err.decode()[-2000:]
    rows = _rows(out)
    assert [r["status"] for r in rows.values()] == ["done"] * 4
    for k in range(4):  # the rerun task's output is the output a serial run gives
        ref = tmp_path / f"serial{k}"
        assert main(["run", str(longer / f"r{k}.mcap"), "-o", str(ref), "--no-archive", "--no-rrd", "--quiet"]) == 0
        assert (out / f"r{k}" / "tracks.csv").read_bytes() == (ref / "tracks.csv").read_bytes()
    assert not (out / ".partial").exists()
    assert processes_gone([p.pid for p in family])


def test_ctrl_c_keeps_finished_outputs_and_leaves_no_worker(longer: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _start_batch(longer, out, "--workers", "1")
    _wait_for(lambda: len(list(out.glob("r*/batch.json"))) >= 1, 120, proc)
    family = [p.pid for p in _descendants(proc.pid)]
    assert family
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()[-2000:]
    assert "interrupted" in err.decode()
    finished = sorted(p.parent.name for p in out.glob("r*/batch.json"))
    assert 1 <= len(finished) < 4
    for name in finished:
        assert (out / name / "tracks.csv").is_file() and (out / name / "summary.json").is_file()
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == finished  # no partial folder, no half-written one
    assert processes_gone(family, timeout_s=20)
    # The next run resumes: the finished ones are skipped.
    assert _batch(str(longer), "-o", str(out), "--workers", "1", "--archive", "none") == 0
    rows = _rows(out)
    assert sorted(n for n, r in rows.items() if r["status"] == "skipped") == finished


def test_default_batch_archive_is_stages_and_replays(good: dict[str, Path], tmp_path: Path) -> None:
    """The batch's default record: a stages archive naming its input by hash; replay joins the two."""
    out = tmp_path / "out"
    assert _batch(str(good["a"]), "-o", str(out), "--workers", "1") == 0
    marker = json.loads((out / "a" / "batch.json").read_text())
    summary = json.loads((out / "a" / "summary.json").read_text())
    assert summary["archive"]["kind"] == "stages" and summary["archive"]["bytes_per_frame"] < 50_000
    from rrtrack.archive.source import content_hash

    assert marker["identity"]["input_hash"] == content_hash(good["a"])
    assert main(["replay", str(out / "a" / "run.mcap"), "--save", str(tmp_path / "r.rrd"), "--quiet"]) == 0
    assert (tmp_path / "r.rrd").stat().st_size > 0
    assert not (out / "a" / "run.rrd").exists()  # --rrd adds it


def test_kill_9_of_the_batch_leaves_no_worker_and_no_finished_looking_output(longer: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _start_batch(longer, out, "--workers", "2")
    _wait_for(lambda: any((out / ".partial").glob("*/tracks.csv")) if (out / ".partial").exists() else False, 90, proc)
    family = [p.pid for p in _descendants(proc.pid)]
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert processes_gone(family, timeout_s=30)
    # What was under way stays under .partial, never in a recording's folder: a rerun redoes it.
    assert all((d / "batch.json").is_file() for d in out.iterdir() if d.is_dir() and d.name != ".partial")
    assert _batch(str(longer), "-o", str(out), "--workers", "2", "--archive", "none") == 0
    assert [r["status"] for r in _rows(out).values()].count("done") >= 2 and not (out / ".partial").exists()


def test_split_recording_is_joined_into_one_run_and_resumes(tmp_path: Path) -> None:
    """--split-s: segments on two workers, one tracks.csv with the ids carried over, a summary of the whole."""
    rec = _sim(tmp_path / "in" / "long.mcap", "case6", 0, 24.0)
    out = tmp_path / "out"
    assert _batch(str(rec), "-o", str(out), "--workers", "2", "--archive", "none", "--split-s", "8", "--warmup-s", "5") == 0
    summary = json.loads((out / "long" / "summary.json").read_text())
    assert summary["frames"] == 240 and [s["start"] for s in summary["split"]["segments"]] == [0, 80, 160]
    assert [s["warm_start"] for s in summary["split"]["segments"]] == [0, 30, 110]
    join = summary["split"]["join"]
    assert join["segments"] == 3 and join["matched"] >= 2  # the two walkers keep their ids across the cuts
    with open(out / "long" / "tracks.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    frames = [int(r["frame"]) for r in rows]
    assert frames == sorted(frames) and max(frames) == 239 and len(set(r["track_id"] for r in rows)) <= 3
    assert sorted(p.name for p in (out / "long").iterdir()) == ["batch.json", "config.toml", "summary.json", "tracks.csv"]
    assert main(["eval", str(out / "long"), "--gt", str(rec.with_suffix(".gt.csv")), "--gate", "0.5"]) == 0
    assert _batch(str(rec), "-o", str(out), "--workers", "2", "--archive", "none", "--split-s", "8", "--warmup-s", "5") == 0
    assert _rows(out)["long"]["status"] == "skipped"
    # Another cut is another output.
    assert _batch(str(rec), "-o", str(out), "--workers", "2", "--archive", "none", "--split-s", "12", "--warmup-s", "5") == 0
    assert _rows(out)["long"]["status"] == "done"
