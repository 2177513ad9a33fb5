"""Every method on every kind of input the readers give: scored against the simulation's ground truth, and the
same recording in different containers gives the same tracks wherever the container carries the same fields."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rrtrack.cli.main import main
from rrtrack.eval.groundtruth import GroundTruth, load_reports, read_truth_csv
from rrtrack.eval.match import score
from rrtrack.io.pcd import write_pcd
from rrtrack.io.rosbag import write_rosbag1, write_rosbag2
from rrtrack.io.write import write_mcap
from rrtrack.runner import run
from rrtrack.sim.cases import build_case
from rrtrack.sim.groundtruth import write_truth_csv
from rrtrack.sim.sensors import os1_32, vlp_16
from rrtrack.sim.simulate import SimFrame, simulate
from rrtrack.types import Frame

SECONDS = 6.0
FRAMES = int(SECONDS * 10)

# input -> (sensor, what the container carries besides xyz). The VLP-16 inputs are one recording.
INPUTS = {
    "mcap organized": ("os1-32", "intensity, ring, time, pixels"),
    "ros1 bag unorganized": ("vlp-16", "intensity, ring, time"),
    "mcap unorganized": ("vlp-16", "intensity, ring, time"),
    "pcd folder no ring": ("vlp-16", "intensity"),
    "ros2 bag no intensity": ("vlp-16", "ring"),
    "npy xyz only": ("vlp-16", ""),
}

# Floors on precision, recall and F1 at the 0.5 m gate, per method and input group, each set
# about 0.05 below the value measured on this recording (2026-12, after the issue-11 redesign,
# identical to the tree before it): "os" the OS1-32 mcap; "vi" the VLP-16 inputs with intensity;
# "vn" those without. Measured (P / R / F1):
#   voting  os 1.000 / 0.850 / 0.919   vi 1.000 / 0.867 / 0.929   vn 1.000 / 0.900 / 0.947
#   svm     os 1.000 / 0.783 / 0.879   vi 1.000 / 0.817 / 0.899   vn 1.000 / 0.817 / 0.899
#   hybrid  os 0.546 / 0.883 / 0.675   vi 0.505 / 0.850 / 0.634   vn 1.000 / 0.850 / 0.919
# The hybrid's low precision with intensity is one false track in (nearly) every frame: a
# static 1.87 m tall object of the office near (5.0, -1.6) m that the voting classifiers take
# for a person when shade votes; a floor here, not a target.
FLOORS = {
    "voting": {"os": (0.95, 0.80, 0.87), "vi": (0.95, 0.81, 0.88), "vn": (0.95, 0.85, 0.90)},
    "svm": {"os": (0.95, 0.73, 0.83), "vi": (0.95, 0.76, 0.85), "vn": (0.95, 0.76, 0.85)},
    "hybrid": {"os": (0.49, 0.83, 0.62), "vi": (0.45, 0.80, 0.58), "vn": (0.95, 0.80, 0.87)},
}


def _group(name: str) -> str:
    sensor, fields = INPUTS[name]
    return "os" if sensor == "os1-32" else "vi" if "intensity" in fields else "vn"


def _unorganized(f: Frame, *, intensity: bool = True, ring: bool = True) -> Frame:
    keep = np.flatnonzero(np.isfinite(f.points_xyz).all(axis=1))
    return Frame(stamp_ns=f.stamp_ns, frame_id=f.frame_id, index=f.index, points_xyz=f.points_xyz[keep],
                 intensity=f.intensity[keep] if intensity and f.intensity is not None else None,
                 ring=f.ring[keep] if ring and f.ring is not None else None)


@pytest.fixture(scope="module")
def sims() -> dict[str, list[SimFrame]]:
    """6 s of one person walking (case 1), seen by an OS1-32 (organized) and a VLP-16 (unorganized), with ground truth."""
    return {
        "os1-32": list(simulate(build_case("case1", os1_32(), seed=0, duration_s=SECONDS))),
        "vlp-16": list(simulate(build_case("case1", vlp_16(), seed=0, duration_s=SECONDS))),
    }


@pytest.fixture(scope="module")
def frames(sims: dict[str, list[SimFrame]]) -> dict[str, list[Frame]]:
    return {sensor: [s.frame for s in sweeps] for sensor, sweeps in sims.items()}


@pytest.fixture(scope="module")
def truth(sims: dict[str, list[SimFrame]], tmp_path_factory: pytest.TempPathFactory) -> dict[str, GroundTruth]:
    """The simulator's ground truth per sensor, through the CSV `rrtrack sim` writes and `rrtrack eval` reads."""
    root = tmp_path_factory.mktemp("truth")
    out = {}
    for sensor, sweeps in sims.items():
        write_truth_csv(root / f"{sensor}.gt.csv", [s.truth for s in sweeps])
        out[sensor] = read_truth_csv(root / f"{sensor}.gt.csv")
    return out


def _inputs(frames: dict[str, list[Frame]], root: Path) -> dict[str, Path]:
    out = {}
    out["mcap organized"] = root / "os.mcap"
    write_mcap(out["mcap organized"], frames["os1-32"])
    out["ros1 bag unorganized"] = root / "v.bag"
    write_rosbag1(out["ros1 bag unorganized"], frames["vlp-16"])
    out["mcap unorganized"] = root / "v.mcap"
    write_mcap(out["mcap unorganized"], frames["vlp-16"])
    out["ros2 bag no intensity"] = root / "v2"
    write_rosbag2(out["ros2 bag no intensity"], [_unorganized(f, intensity=False) for f in frames["vlp-16"]])
    pcd = root / "pcd"
    pcd.mkdir()
    for f in frames["vlp-16"]:  # xyz + intensity, no ring: beams are fitted from the data
        write_pcd(pcd / f"{f.stamp_ns}.pcd", _unorganized(f, ring=False))
    out["pcd folder no ring"] = pcd
    npy = root / "seq" / "points"
    npy.mkdir(parents=True)
    for f in frames["vlp-16"]:  # the Jaemin layout: xyz only
        np.save(npy / f"{f.stamp_ns}.npy", _unorganized(f).points_xyz)
    out["npy xyz only"] = npy.parent
    assert set(out) == set(INPUTS)
    return out


@pytest.fixture(scope="module")
def inputs(frames: dict[str, list[Frame]], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return _inputs(frames, tmp_path_factory.mktemp("inputs"))


@pytest.mark.parametrize("method", ["voting", "svm", "hybrid"])
def test_method_finds_the_person_on_every_input_kind(method: str, inputs: dict[str, Path], truth: dict[str, GroundTruth],
                                                     tmp_path: Path) -> None:
    """Each input reaches the measured P/R/F1 floors without identity switches; equal fields give equal tracks."""
    tracks: dict[str, str] = {}
    for name, path in inputs.items():
        out = tmp_path / f"out_{name.replace(' ', '_')}"
        s = run(str(path), out, method=method, quiet=True)
        assert s["frames"] == FRAMES, name
        tracks[name] = (out / "tracks.csv").read_text()
        got = score(load_reports(out / "tracks.csv"), truth[INPUTS[name][0]], gate_m=0.5)
        floor_p, floor_r, floor_f1 = FLOORS[method][_group(name)]
        measured = f"{method} on {name}: P {got.precision:.3f} R {got.recall:.3f} F1 {got.f1:.3f} ({got})"
        assert got.precision >= floor_p and got.recall >= floor_r and got.f1 >= floor_f1, measured
        assert got.id_switches == 0, measured
        if method == "svm":
            layout = s["svm_learning"]["classifier"]["layout"]
            assert layout == ("f1-f6" if "intensity" in INPUTS[name][1] else "f1-f5"), name
    # One VLP-16 recording in five containers. The per-point time (bag, mcap) is not used by the
    # methods, and the beams fitted to a ring-less PCD are the simulator's exact ring numbers, so
    # what decides the tracks is intensity alone: byte-identical tracks.csv within each group.
    with_intensity = ["ros1 bag unorganized", "mcap unorganized", "pcd folder no ring"]
    without = ["ros2 bag no intensity", "npy xyz only"]
    for group in (with_intensity, without):
        assert tracks[group[0]].count("\n") > FRAMES / 2, group[0]  # real tracks, not empty files alike
        for name in group[1:]:
            assert tracks[name] == tracks[group[0]], f"{method}: {name} gives other tracks than {group[0]}"


def test_svm_model_moves_to_an_input_without_intensity_and_learns_on(inputs: dict[str, Path], tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """A model learned with intensity, started on an input without it, refits on f1-f5 and says so; with it, learns on."""
    a = tmp_path / "a"
    assert main(["run", str(inputs["mcap organized"]), "-o", str(a), "--method", "svm", "--no-rrd", "--no-archive",
                 "--quiet"]) == 0
    model = a / "svm_model.npz"
    assert model.is_file() and json.loads((a / "summary.json").read_text())["svm_learning"]["classifier"]["layout"] == "f1-f6"
    b = tmp_path / "b"
    code = main(["run", str(inputs["npy xyz only"]), "-o", str(b), "--method", "svm", "--svm-model",
                 str(model), "--no-rrd", "--no-archive", "--quiet"])
    err = capsys.readouterr().err
    assert code == 0 and "refitted on the 34 geometric features (f1-f5)" in err, err
    assert json.loads((b / "summary.json").read_text())["svm_learning"]["classifier"]["layout"] == "f1-f5"
    assert len((b / "tracks.csv").read_text().splitlines()) > 10
    # the same model on an input with intensity goes on learning from its own samples
    c = tmp_path / "c"
    assert main(["run", str(inputs["ros1 bag unorganized"]), "-o", str(c), "--method", "svm", "--svm-model", str(model),
                 "--no-rrd", "--no-archive", "--quiet"]) == 0
    learned = json.loads((c / "summary.json").read_text())["svm_learning"]
    assert learned["samples"] >= json.loads((a / "summary.json").read_text())["svm_learning"]["samples"]


def test_svm_model_option_needs_the_svm_method(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--svm-model with another method is a usage mistake stated in one line."""
    assert main(["run", str(tmp_path / "x.mcap"), "-o", str(tmp_path / "o"), "--svm-model", "m.npz"]) == 1
    assert "only used by --method svm" in capsys.readouterr().err
