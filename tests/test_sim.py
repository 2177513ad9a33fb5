"""The simulator: recordings read back through the normal readers, ground truth vs geometry."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from rrtrack.cli.main import main
from rrtrack.errors import ConfigError
from rrtrack.io import open_source
from rrtrack.sim.cases import CASES, OCCLUDER, build_case, office
from rrtrack.sim.groundtruth import CSV_COLUMNS, read_truth_csv
from rrtrack.sim.people import Body, plan, stand
from rrtrack.sim.raycast import LABEL_MIXED, person_label
from rrtrack.sim.record import GROUND_TRUTH_TOPIC, METADATA_TOPIC, truth_csv_path, write_recording
from rrtrack.sim.scene import Scenario
from rrtrack.sim.sensors import os1_32, vlp_16
from rrtrack.sim.simulate import render_frame, simulate


@pytest.fixture(scope="module")
def os1_case4(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sim") / "case4_os1.mcap"
    write_recording(build_case("case4", os1_32(), seed=1, duration_s=1.0), path)
    return path


@pytest.fixture(scope="module")
def vlp_case1(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sim") / "case1_vlp.mcap"
    write_recording(build_case("case1", vlp_16(), seed=2, duration_s=1.0), path)
    return path


def test_os1_recording_reads_back_organized(os1_case4: Path) -> None:
    """An OS1-32 recording reads back as 10 organized 32x1024 frames 100 ms apart, equal to what was simulated."""
    frames = list(open_source(os1_case4).frames())
    assert len(frames) == 10
    assert np.all(np.diff([f.stamp_ns for f in frames]) == 100_000_000)
    scenario = build_case("case4", os1_32(), seed=1, duration_s=1.0)
    for f, sim in zip(frames, simulate(scenario)):
        assert f.shape == (32, 1024) and f.row is not None and f.col is not None
        assert f.frame_id == "os_sensor"
        assert 30_000 < len(f) < 32 * 1024  # some no-returns, dropped on reading
        np.testing.assert_array_equal(f.points_xyz, sim.frame.points_xyz)
        np.testing.assert_array_equal(f.row, sim.frame.row)
        np.testing.assert_array_equal(f.col, sim.frame.col)
        assert f.point_time_s is not None and 0.0 <= f.point_time_s.min() and f.point_time_s.max() < 0.1
        # Row r is beam r: elevation falls with the row.
        el = np.degrees(np.arctan2(f.points_xyz[:, 2], np.hypot(f.points_xyz[:, 0], f.points_xyz[:, 1])))
        assert abs(np.median(el[f.row == 0]) - 16.6) < 0.2 and abs(np.median(el[f.row == 31]) + 16.6) < 0.2


def test_vlp_recording_reads_back_unorganized(vlp_case1: Path) -> None:
    """A VLP-16 recording reads back unorganized with 16 rings at -15..+15 degrees and per-point time."""
    frames = list(open_source(vlp_case1).frames())
    assert len(frames) == 10
    assert np.all(np.diff([f.stamp_ns for f in frames]) == 100_000_000)
    f = frames[0]
    assert f.shape is None and f.ring is not None and f.point_time_s is not None and f.intensity is not None
    assert set(np.unique(f.ring).tolist()) == set(range(16))
    el = np.degrees(np.arctan2(f.points_xyz[:, 2], np.hypot(f.points_xyz[:, 0], f.points_xyz[:, 1])))
    for ring in (0, 7, 15):
        assert abs(np.median(el[f.ring == ring]) - (-15 + 2 * ring)) < 0.2
    assert 0.0 <= f.point_time_s.min() and f.point_time_s.max() < 0.1
    assert np.all(np.diff(f.point_time_s) >= 0)  # published in firing order
    assert 0.0 <= f.intensity.min() and f.intensity.max() <= 255.0


def test_floor_at_minus_sensor_height(os1_case4: Path) -> None:
    """Floor returns sit at z = -1.2 within noise, none closer than where the lowest beam meets the floor."""
    f = next(iter(open_source(os1_case4).frames()))
    sim = render_frame(build_case("case4", os1_32(), seed=1, duration_s=1.0), 0)
    floor = f.points_xyz[sim.label == 0]  # read-back points equal the simulated ones (test above)
    assert len(floor) > 500
    assert abs(float(np.median(floor[:, 2])) + 1.2) < 0.005
    assert np.percentile(np.abs(floor[:, 2] + 1.2), 95) < 0.03
    # The lowest beam (-16.6 deg) meets the floor 1.2 / tan(16.6 deg) = 4.0 m out.
    assert np.hypot(floor[:, 0], floor[:, 1]).min() > 1.2 / math.tan(math.radians(16.6)) - 0.1
    assert len(f.points_xyz[f.points_xyz[:, 2] < -1.25]) == 0  # nothing below the floor beyond noise


def test_ground_truth_boxes_hold_their_points(os1_case4: Path) -> None:
    """Each labelled person with >= 10 visible points has at least that many read-back points in its padded box."""
    frames = list(open_source(os1_case4).frames())
    rows = read_truth_csv(truth_csv_path(os1_case4))
    assert len(rows) == 20 and {r["track_id"] for r in rows} == {1, 2}
    checked = 0
    for row in rows:
        if row["visible_points"] < 10:
            continue
        xyz = frames[row["frame"]].points_xyz
        assert frames[row["frame"]].stamp_ns == row["timestamp_ns"]
        c = np.array([row["x"], row["y"], row["z"]])
        half = np.array([row["length"], row["width"], row["height"]]) / 2 + 0.05
        inside = np.all(np.abs(xyz - c) <= half, axis=1).sum()
        assert inside >= row["visible_points"]
        checked += 1
    assert checked >= 10


def test_ground_truth_csv_and_channel(os1_case4: Path) -> None:
    """The CSV has the DESIGN.md columns; the MCAP holds one ground-truth message per frame and the metadata."""
    header = truth_csv_path(os1_case4).read_text().splitlines()[0]
    assert header == ",".join(CSV_COLUMNS)
    with os1_case4.open("rb") as f:
        messages = [(c.topic, json.loads(m.data)) for _, c, m in make_reader(f).iter_messages(topics=[GROUND_TRUTH_TOPIC, METADATA_TOPIC])]
    meta = [p for t, p in messages if t == METADATA_TOPIC]
    truth = [p for t, p in messages if t == GROUND_TRUTH_TOPIC]
    assert len(meta) == 1 and meta[0]["case"] == "case4" and meta[0]["seed"] == 1 and meta[0]["sensor"]["name"] == "os1-32"
    assert meta[0]["room"]["x_max_m"] - meta[0]["room"]["x_min_m"] == pytest.approx(8.0)
    assert [p["frame"] for p in truth] == list(range(10))
    assert {q["track_id"] for q in truth[0]["people"]} == {1, 2}
    assert {"x", "y", "z", "length", "width", "height", "visible_points", "action"} <= set(truth[0]["people"][0])


def _in_shadow(sensor_xy_box: tuple[np.ndarray, np.ndarray], lo: np.ndarray, hi: np.ndarray, margin_rad: float) -> bool:
    """Whether a person's footprint (world x/y bounds) lies wholly behind the occluder, seen from the origin."""
    occ_lo, occ_hi = sensor_xy_box
    occ_corners = np.array([[x, y] for x in (occ_lo[0], occ_hi[0]) for y in (occ_lo[1], occ_hi[1])])
    occ_az = np.arctan2(occ_corners[:, 1], occ_corners[:, 0])
    corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    az = np.arctan2(corners[:, 1], corners[:, 0])
    behind = np.linalg.norm(corners, axis=1).min() > np.linalg.norm(occ_corners, axis=1).max()
    return bool(behind and az.min() > occ_az.min() + margin_rad and az.max() < occ_az.max() - margin_rad)


@pytest.mark.parametrize("sensor", [os1_32(), vlp_16()], ids=["os1-32", "vlp-16"])
def test_person_behind_occluder_is_not_seen(sensor: object) -> None:
    """In case 2, sweeps with the person wholly in the occluder's shadow have no person points; others have many."""
    scenario = build_case("case2", sensor, seed=0, duration_s=20.0)  # type: ignore[arg-type]
    box = OCCLUDER.boxes[0]
    occ = (np.array(box.centre_m[:2]) - np.array(box.size_m[:2]) / 2, np.array(box.centre_m[:2]) + np.array(box.size_m[:2]) / 2)
    # 1.9 m tall at 2.3 m: above every beam there (top beam at 1.2 + 2.3 tan 16.6 = 1.89 m), so nothing passes over.
    assert box.size_m[2] > scenario.sensor.top_beam_height_m(2.3)
    hidden, seen = [], []
    for index in range(0, scenario.frame_count, 4):
        sim = render_frame(scenario, index)
        parts = sim.scene.people[1]
        count = sim.truth.people[0].visible_points
        if _in_shadow(occ, parts.aabb_min, parts.aabb_max, math.radians(1.0)):
            hidden.append(count)
        else:
            seen.append(count)
    assert len(hidden) >= 3 and max(hidden) == 0
    assert np.median(seen) > 100


def _standing(distance_m: float, height_m: float = 1.8) -> Scenario:
    person = plan(1, Body(height_m=height_m), (distance_m, 0.3), math.pi, [stand(1.0)])
    return Scenario("test", "one person standing", os1_32(), 0, 0.1, office(), people=(person,))


def test_vertical_fov_chops_a_close_person() -> None:
    """At 1 m the OS1-32 misses head and feet (box top above the top beam); at 3.5 m the head is seen."""
    for distance, chopped in ((1.0, True), (3.5, False)):
        scenario = _standing(distance)
        sim = render_frame(scenario, 0)
        sensor = scenario.sensor
        pts = sim.frame.points_xyz[sim.label == person_label(1)]
        assert len(pts) > 50
        top_of_box = sim.truth.people[0].centre_m[2] + sim.truth.people[0].size_m[2] / 2
        rho = float(np.hypot(pts[:, 0], pts[:, 1]).min())
        top_beam = float(sensor.top_beam_height_m(rho)) - sensor.height_m
        assert pts[:, 2].max() <= top_beam + 0.05  # no return above the highest beam
        if chopped:
            assert top_of_box > top_beam + 0.2
            assert top_of_box - pts[:, 2].max() > 0.2  # the head is missing
            assert pts[:, 2].min() > -sensor.height_m + 0.5  # and so are the legs
        else:
            assert top_of_box - pts[:, 2].max() < 0.1
            assert pts[:, 2].min() < -sensor.height_m + 0.4


def test_imperfections_present() -> None:
    """A sweep has mixed pixels, dropouts and no returns inside the 0.8 m minimum range; range noise about 1 cm."""
    scenario = build_case("case4", os1_32(), seed=0, duration_s=1.0)
    sim = render_frame(scenario, 0)
    assert (sim.label == LABEL_MIXED).sum() > 20
    assert len(sim.frame) < 32 * 1024
    assert np.linalg.norm(sim.frame.points_xyz, axis=1).min() >= 0.8
    # Ceiling at z = 1.6 m: its returns scatter with the range noise (elevation 16.6 deg: sigma_z = sin * 1.1 cm).
    top = sim.frame.points_xyz[(sim.frame.row == 0) & (sim.label == 5)]
    assert len(top) > 100 and 0.001 < np.std(top[:, 2]) < 0.01
    assert sim.frame.intensity is not None and sim.frame.intensity.max() > sim.frame.intensity.min()


def test_same_seed_same_points_other_seed_other_points() -> None:
    """A seed fixes every point; another seed changes them."""
    a = render_frame(build_case("case5", os1_32(), seed=4, duration_s=1.0), 5)
    b = render_frame(build_case("case5", os1_32(), seed=4, duration_s=1.0), 5)
    c = render_frame(build_case("case5", os1_32(), seed=5, duration_s=1.0), 5)
    np.testing.assert_array_equal(a.frame.points_xyz, b.frame.points_xyz)
    np.testing.assert_array_equal(a.frame.intensity, b.frame.intensity)
    assert a.truth.people == b.truth.people
    assert a.frame.points_xyz.shape != c.frame.points_xyz.shape or not np.array_equal(a.frame.points_xyz, c.frame.points_xyz)
    assert a.truth.people != c.truth.people


def test_people_walk_at_walking_speed() -> None:
    """Ground-truth box centres of case 1 move at 0.8..1.5 m/s while walking, and stay 0.8..7 m from the sensor."""
    scenario = build_case("case1", os1_32(), seed=3, duration_s=10.0)
    centres = np.array([_root(scenario, k / 10) for k in range(100)])
    speeds = np.linalg.norm(np.diff(centres, axis=0), axis=1) * 10.0
    cruise = np.percentile(speeds, 75)
    assert 0.8 <= cruise <= 1.55
    r = np.linalg.norm(centres, axis=1)
    assert r.min() > 0.5 and r.max() < 7.0


def _root(scenario: Scenario, t: float) -> np.ndarray:
    s = scenario.people[0].state_at(t).place
    return np.array([s.x_m, s.y_m])


def test_case6_names_the_tracked_person() -> None:
    """Case 6 marks exactly one of its two people as the one to track."""
    sim = render_frame(build_case("case6", os1_32(), seed=0, duration_s=1.0), 0)
    assert [p.tracked for p in sim.truth.people] == [True, False]


def test_non_person_motion_is_not_ground_truth() -> None:
    """The trolley and door move and are hit, but only the one person is in the ground truth."""
    scenario = build_case("non_person_motion", os1_32(), seed=0, duration_s=5.0)
    a, b = render_frame(scenario, 10), render_frame(scenario, 40)
    assert [p.track_id for p in a.truth.people] == [1]
    for mover in (100, 101):
        assert (a.label == mover).sum() > 20
    assert not np.allclose(a.scene.primitives.boxes[-8:], b.scene.primitives.boxes[-8:])


@pytest.mark.parametrize("sensor", ["os1-32", "vlp-16"])
@pytest.mark.parametrize("case", list(CASES))
def test_every_case_records_and_info_reads_it(case: str, sensor: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Every case on both sensors records through the CLI, and `rrtrack info` reads it back."""
    out = tmp_path / f"{case}.mcap"
    assert main(["sim", case, "-o", str(out), "--sensor", sensor, "--duration", "0.5", "--seed", "3"]) == 0
    assert out.is_file() and truth_csv_path(out).is_file()
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "frames    5" in text
    assert ("organized 32x1024" in text) == (sensor == "os1-32")


def test_cli_unknown_case_names_it_and_the_list(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An unknown case exits with 1 and one line naming the case and the known ones."""
    assert main(["sim", "case9", "-o", str(tmp_path / "x.mcap")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "case9" in err and "case1" in err and "side_by_side" in err
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("argv, word", [
    (["sim", "case1", "--sensor", "hdl-64", "-o", "x.mcap"], "hdl-64"),
    (["sim", "case1", "--duration", "0", "-o", "x.mcap"], "duration"),
    (["sim", "case1", "--duration", "ten", "-o", "x.mcap"], "ten"),
    (["sim", "case1"], "nothing to write"),
    (["sim", "case1", "--sensor", "all", "-o", "x.mcap"], "name one sensor"),
])
def test_cli_bad_options_exit_1(argv: list[str], word: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Unknown sensor, bad duration and nothing to write are one-line configuration errors."""
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert word in err and "Traceback" not in err


def test_sim_all_with_sensor_all_writes_both_sensors(tmp_path: Path) -> None:
    """`rrtrack sim all --sensor all` is `rrtrack sim all`: every case for both sensors."""
    from rrtrack.sim.cases import CASES
    from rrtrack.sim.sensors import SENSORS

    assert main(["sim", "all", "--sensor", "all", "--duration", "0.2", "-o", str(tmp_path)]) == 0
    made = sorted(p.name for p in tmp_path.glob("*.mcap"))
    assert made == sorted(f"{c}_{s}.mcap" for c in CASES for s in SENSORS)


def test_build_case_raises_config_error() -> None:
    """The library raises ConfigError (not a bare exception) for an unknown case."""
    with pytest.raises(ConfigError, match="unknown case 'nope'"):
        build_case("nope", os1_32())


def test_list_and_picture(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`rrtrack sim --list` lists every case and `--picture` writes a PNG."""
    assert main(["sim", "--list"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in CASES)
    # matplotlib is a core dependency (pyproject): a missing one fails here instead of skipping
    png = tmp_path / "p.png"
    assert main(["sim", "case3", "--picture", str(png), "--duration", "1"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_makes_then_reuses_its_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """`rrtrack demo` makes the case-1 recording once, describes it, and reuses it the second time."""
    from rrtrack import demo

    monkeypatch.setattr(demo, "DEMO_DURATION_S", 0.5)
    assert main(["demo", "--out", str(tmp_path)]) == 0
    first = capsys.readouterr().out
    assert first.startswith("made ") and "frames    5" in first and "organized 32x1024" in first
    assert main(["demo", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.startswith("reusing ")
