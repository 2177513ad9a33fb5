"""`rrtrack batch --scheduler`: a real Dask cluster (`dask scheduler`, two `dask worker`s) on loopback."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rrtrack.cli.main import main
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import write_recording
from rrtrack.sim.sensors import os1_32, vlp_16

from conftest import processes_gone


def _dask(*args: str, log: Path) -> subprocess.Popen[bytes]:
    exe = shutil.which("dask", path=str(Path(sys.executable).parent))
    assert exe, "the dask command (dask[distributed]) is not installed beside this Python"
    return subprocess.Popen([exe, *args], stdout=subprocess.DEVNULL, stderr=open(log, "wb"))


def test_batch_on_an_existing_cluster_equals_serial_runs(tmp_path: Path) -> None:
    recordings = {"a": (build_case("case1", os1_32(), seed=3, duration_s=3.0), tmp_path / "in" / "a.mcap"),
                  "b": (build_case("case4", vlp_16(), seed=4, duration_s=3.0), tmp_path / "in" / "b.mcap"),
                  "c": (build_case("side_by_side", os1_32(), seed=5, duration_s=3.0), tmp_path / "in" / "c.mcap")}
    for scenario, path in recordings.values():
        path.parent.mkdir(parents=True, exist_ok=True)
        write_recording(scenario, path)
    scheduler_file = tmp_path / "scheduler.json"
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
                   str(scheduler_file), log=tmp_path / "scheduler.log")]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for k in range(2):
            procs.append(_dask("worker", "--scheduler-file", str(scheduler_file), "--nthreads", "1", "--nworkers", "1",
                               "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{k}", log=tmp_path / f"worker{k}.log"))
        out = tmp_path / "out"
        assert main(["batch", str(tmp_path / "in"), "-o", str(out), "--scheduler", address, "--archive", "none", "--quiet"]) == 0
        with open(out / "batch.csv", newline="") as f:
            rows = {r["recording"]: r for r in csv.DictReader(f)}
        assert {k: r["status"] for k, r in rows.items()} == {"a": "done", "b": "done", "c": "done"}
        for name, (_, path) in recordings.items():
            ref = tmp_path / "serial" / name
            assert main(["run", str(path), "-o", str(ref), "--no-archive", "--no-rrd", "--quiet"]) == 0
            assert (out / name / "tracks.csv").read_bytes() == (ref / "tracks.csv").read_bytes(), name
        # Both workers took part (the scheduler spreads three tasks over two idle workers).
        workers = {json.loads((out / n / "batch.json").read_text())["worker"] for n in rows}
        assert len(workers) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers), workers
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        assert processes_gone([p.pid for p in procs])


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:1"])
def test_an_unreachable_scheduler_is_one_line(address: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "a.mcap"
    write_recording(build_case("case1", os1_32(), seed=0, duration_s=1.0), path)
    assert main(["batch", str(path), "-o", str(tmp_path / "out"), "--scheduler", address, "--quiet"]) == 1
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("rrtrack batch: error")]
    assert len(err) == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:1" in err[0]
