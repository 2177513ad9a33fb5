"""Ground-truth readers: round trips through tmp_path, the real captures, the path dispatch and its errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rrtrack.errors import CorruptInputError, EmptyInputError, InputNotFoundError, UnknownFormatError
from rrtrack.eval.groundtruth import (
    GROUND_TRUTH_TOPIC,
    link_ids,
    load_ground_truth,
    load_reports,
    load_truth,
    read_kitti_tracking,
    read_openpcdet_labels,
    read_sim_mcap,
    read_truth_csv,
)
from rrtrack.eval.match import score
from rrtrack.io.write import CloudMcapWriter
from rrtrack.sim.groundtruth import FrameTruth, PersonTruth, json_payload, write_truth_csv

from conftest import shared_data

STAMP0 = 1_700_000_000_000_000_000


def _sim_truths() -> list[FrameTruth]:
    """3 frames: person 1 always (well seen), person 2 in frames 1-2 with 4 visible points (optional)."""
    out = []
    for f in range(3):
        people = [PersonTruth(1, (1.0 + f, -2.0, -0.4), (0.5, 0.3, 1.7), 120, "walk")]
        if f:
            people.append(PersonTruth(2, (6.0, 3.0 - f, -0.5), (0.4, 0.4, 1.6), 4, "stand", tracked=False))
        out.append(FrameTruth(f, STAMP0 + f * 100_000_000, tuple(people)))
    return out


def _check_sim(gt, *, fmt: str) -> None:  # type: ignore[no-untyped-def]
    assert gt.format == fmt and gt.has_ids and sorted(gt) == [0, 1, 2]
    f0, f2 = gt[0], gt[2]
    np.testing.assert_array_equal(f2.ids, [1, 2])
    np.testing.assert_allclose(f2.xy, [[3.0, -2.0], [6.0, 1.0]])
    np.testing.assert_array_equal(f2.optional, [False, True])
    np.testing.assert_allclose(f2.z, [-0.4, -0.5])
    np.testing.assert_allclose(f2.size_m, [[0.5, 0.3, 1.7], [0.4, 0.4, 1.6]])
    np.testing.assert_array_equal(f2.visible_points, [120, 4])
    assert f0.stamp_ns == STAMP0 and f2.stamp_ns == STAMP0 + 200_000_000
    ids, xy, optional = f0  # unpacks as match.score's tuple
    assert ids.tolist() == [1] and xy.shape == (1, 2) and optional.tolist() == [False]


def test_csv_round_trip(tmp_path: Path) -> None:
    """The simulator's CSV writer -> read_truth_csv: ids, xy, z, size, visible points, optional flag, stamps."""
    path = tmp_path / "run.gt.csv"
    write_truth_csv(path, _sim_truths())
    _check_sim(read_truth_csv(path), fmt="csv")
    _check_sim(load_ground_truth(path), fmt="csv")
    _check_sim(load_truth(path), fmt="csv")


def test_csv_threshold_of_optional_people(tmp_path: Path) -> None:
    """min_visible_points=3 makes the 4-point person required."""
    path = tmp_path / "run.gt.csv"
    write_truth_csv(path, _sim_truths())
    assert not read_truth_csv(path, min_visible_points=3)[2].optional.any()


def test_sim_mcap_round_trip(tmp_path: Path) -> None:
    """json_payload messages on /rrtrack/ground_truth -> read_sim_mcap equals the CSV reading."""
    path = tmp_path / "run.mcap"
    with CloudMcapWriter(path, topic="/ouster/points") as w:
        for t in _sim_truths():
            w.write_json(GROUND_TRUTH_TOPIC, json_payload(t), log_time_ns=t.timestamp_ns, schema_name="rrtrack.GroundTruth")
    gt = load_ground_truth(path)
    _check_sim(gt, fmt="sim-mcap")
    assert gt.num_frames == 3


def test_simulated_recording_channel_equals_its_csv(tmp_path: Path) -> None:
    """A real `rrtrack sim` recording: the MCAP channel and the .gt.csv beside it give the same truth."""
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.record import truth_csv_path, write_recording
    from rrtrack.sim.sensors import vlp_16

    path = tmp_path / "case1.mcap"
    write_recording(build_case("case1", vlp_16(), seed=1, duration_s=1.0), path)
    a, b = read_sim_mcap(path), read_truth_csv(truth_csv_path(path))
    assert sorted(a) == sorted(b) == list(range(10))
    for f in a:
        np.testing.assert_array_equal(a[f].ids, b[f].ids)
        np.testing.assert_allclose(a[f].xy, b[f].xy, atol=1e-4)
        np.testing.assert_array_equal(a[f].optional, b[f].optional)


def _write_openpcdet(root: Path, boxes: dict[str, list[str]], *, points: list[str] | None = None) -> None:
    (root / "labels").mkdir(parents=True)
    for stem, lines in boxes.items():
        (root / "labels" / f"{stem}.txt").write_text("".join(line + "\n" for line in lines))
    if points is not None:
        (root / "points").mkdir()
        for stem in points:
            np.save(root / "points" / f"{stem}.npy", np.ones((4, 3), np.float32))


def test_openpcdet_round_trip_numbers_frames_like_the_points_reader(tmp_path: Path) -> None:
    """Frames follow the sorted points/ files (as ArrayReader numbers them); a frame without a label file is empty."""
    from rrtrack.io.arrays import ArrayReader

    stems = ["1745710467.843699455", "1745710467.944000000", "1745710468.045000000"]
    _write_openpcdet(tmp_path, {stems[2]: ["2.0 1.0 -0.1 0.3 0.6 1.7 0.5 Pedestrian", "9 9 0 4 2 1.5 0 Car"],
                                stems[0]: ["5.59 -4.04 -0.04 0.30 0.60 1.70 1.78 Pedestrian"]}, points=stems)
    gt = load_ground_truth(tmp_path)
    assert gt.format == "openpcdet" and not gt.has_ids and gt.num_frames == 3 and sorted(gt) == [0, 1, 2]
    reader = ArrayReader(tmp_path)
    assert [fr.stamp_ns for fr in reader.frames()] == [gt[f].stamp_ns for f in range(3)]
    np.testing.assert_allclose(gt[0].xy, [[5.59, -4.04]])
    assert gt[1].count == 0 and gt[2].count == 1  # the car is not a person
    np.testing.assert_allclose(gt[2].size_m, [[0.3, 0.6, 1.7]])
    assert gt[2].visible_points is None and not gt[2].optional.any()
    assert len({int(i) for f in gt.values() for i in f.ids}) == gt.rows  # one id per box
    assert load_ground_truth(tmp_path / "labels").rows == 2


def test_link_ids_follows_two_people_apart() -> None:
    """Two people 3 m apart walking 0.1 m a frame, one missing for 2 frames: 2 ids, kept through the gap."""
    from rrtrack.eval.groundtruth import GroundTruth, TruthFrame

    frames = {}
    for f in range(10):
        xy = [[0.1 * f, 0.0]] + ([[0.1 * f, 3.0]] if f not in (4, 5) else [])
        frames[f] = TruthFrame(np.arange(len(xy)) + 10 * f, np.array(xy), np.zeros(len(xy), bool))
    linked = link_ids(GroundTruth(frames, has_ids=False), gate_m=0.5, max_gap_frames=3)
    assert linked.has_ids
    assert {tuple(linked[f].ids.tolist()) for f in range(10)} == {(1, 2), (1,)}


def test_kitti_round_trip_keeps_pedestrians_in_camera_x_z(tmp_path: Path) -> None:
    """Pedestrian rows only (not DontCare, Car, Person); xy = (x_cam, z_cam), z = h/2 - y_cam, size (l, w, h)."""
    path = tmp_path / "0016.txt"
    path.write_text(
        "0 -1 DontCare -1 -1 -10 1 2 3 4 -1000 -1000 -1000 -10 -1 -1 -1\n"
        "0 3 Pedestrian 0 0 -1.2 100 150 130 250 1.8 0.6 0.9 2.5 1.6 10.0 0.1\n"
        "0 4 Car 0 0 1.5 100 150 130 250 1.5 1.7 4.0 -3.0 1.7 20.0 1.5\n"
        "2 3 Pedestrian 0 0 -1.2 100 150 130 250 1.8 0.6 0.9 2.6 1.6 10.2 0.1\n"
        "2 7 Person 0 0 -1.2 100 150 130 250 1.3 0.6 0.9 5.0 1.6 8.0 0.1\n")
    gt = load_ground_truth(path)
    assert gt.format == "kitti" and gt.plane == "camera x-z" and gt.num_frames == 3 and gt.rows == 2
    np.testing.assert_allclose(gt[0].xy, [[2.5, 10.0]])
    np.testing.assert_allclose(gt[0].z, [0.9 - 1.6])
    np.testing.assert_allclose(gt[0].size_m, [[0.9, 0.6, 1.8]])
    assert gt[1].count == 0 and gt[2].ids.tolist() == [3] and gt[2].stamp_ns == 200_000_000


def test_reports_round_trip(tmp_path: Path) -> None:
    """load_reports reads a tracks CSV into frame -> (ids, xy); a header-only CSV is a run that saw nobody."""
    path = tmp_path / "tracks.csv"
    path.write_text("frame,timestamp_ns,track_id,x,y,z,length,width,height,score\n"
                    "0,0,4,1.5,2.5,0,0.5,0.5,1.7,0.9\n0,0,5,3,4,0,0.5,0.5,1.7,0.9\n2,0,4,1.6,2.5,0,0.5,0.5,1.7,0.9\n")
    r = load_reports(path)
    assert sorted(r) == [0, 2] and r[0][0].tolist() == [4, 5]
    np.testing.assert_allclose(r[0][1], [[1.5, 2.5], [3.0, 4.0]])
    empty = tmp_path / "none.csv"
    empty.write_text("frame,timestamp_ns,track_id,x,y,z,length,width,height,score\n")
    assert load_reports(empty) == {}


def test_score_accepts_every_reader(tmp_path: Path) -> None:
    """match.score takes a GroundTruth as it took the old dict of tuples."""
    path = tmp_path / "run.gt.csv"
    write_truth_csv(path, _sim_truths())
    reports = {f: (np.array([1]), np.array([[1.0 + f, -2.0]])) for f in range(3)}
    s = score(reports, load_ground_truth(path), gate_m=0.5)
    assert (s.tp, s.fp, s.fn) == (3, 0, 0)


# --- errors: what, where, why -------------------------------------------------------------------

CSV_HEADER = "frame,timestamp_ns,track_id,x,y,z,length,width,height,visible_points\n"


@pytest.mark.parametrize(("name", "content", "error", "message"), [
    ("empty.csv", "", EmptyInputError, r"empty\.csv: empty file"),
    ("header.csv", CSV_HEADER, EmptyInputError, "no ground-truth rows"),
    ("cols.csv", "frame,id,x\n0,1,2\n", CorruptInputError, r"missing column\(s\) track_id, y"),
    ("bad.csv", CSV_HEADER + "0,0,1,abc,2,0,1,1,1,50\n", CorruptInputError, r"bad\.csv:2: bad x value 'abc'"),
    ("nan.csv", CSV_HEADER + "0,0,1,nan,2,0,1,1,1,50\n", CorruptInputError, "x is 'nan'"),
    ("frac.csv", CSV_HEADER + "0.5,0,1,1,2,0,1,1,1,50\n", CorruptInputError, "bad frame value '0.5'"),
    ("x.mcap", "not an mcap at all", CorruptInputError, "not a readable MCAP file"),
    ("labels.txt", "1 2 3\n", UnknownFormatError, "not KITTI tracking labels"),
    ("empty.txt", "", EmptyInputError, "empty file"),
    ("gt.json", "{}", UnknownFormatError, r"unknown ground-truth file type \.json"),
    ("kitti.txt", "0 1 Pedestrian 0 0 -1 1 2 3 4 1.8 0.6 0.9 x 1.6 10 0.1\n", CorruptInputError, r"kitti\.txt:1: bad x value 'x'"),
])
def test_bad_files_raise_one_clear_error(tmp_path: Path, name: str, content: str, error: type, message: str) -> None:
    """Each wrong, empty or garbled file raises its error, naming the file (and line) and the trouble."""
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(error, match=message):
        load_ground_truth(path)


def test_missing_path(tmp_path: Path) -> None:
    """Nothing at the path: InputNotFoundError."""
    with pytest.raises(InputNotFoundError, match="nope.csv: no such file or folder"):
        load_ground_truth(tmp_path / "nope.csv")
    with pytest.raises(InputNotFoundError, match="no such file"):
        load_reports(tmp_path / "tracks.csv")


def test_mcap_without_ground_truth_channel(tmp_path: Path) -> None:
    """A recording without /rrtrack/ground_truth (a real capture): EmptyInputError saying so."""
    path = tmp_path / "real.mcap"
    with CloudMcapWriter(path, topic="/points") as w:
        w.write_json("/other", {"a": 1}, log_time_ns=1)
    with pytest.raises(EmptyInputError, match="no message on /rrtrack/ground_truth"):
        load_ground_truth(path)


def test_mcap_with_a_garbled_message(tmp_path: Path) -> None:
    """A ground-truth message that is not the JSON payload: CorruptInputError naming the topic and time."""
    path = tmp_path / "bad.mcap"
    with CloudMcapWriter(path, topic="/points") as w:
        w.write_json(GROUND_TRUTH_TOPIC, {"frame": 0}, log_time_ns=5)
    with pytest.raises(CorruptInputError, match=r"/rrtrack/ground_truth @ 5\): not a ground-truth message"):
        load_ground_truth(path)


def test_openpcdet_errors(tmp_path: Path) -> None:
    """A label line of 7 fields, a label without its points file, a folder of no known layout."""
    _write_openpcdet(tmp_path / "a", {"1.5": ["1 2 3 4 5 6 Pedestrian"]})
    with pytest.raises(CorruptInputError, match=r"1\.5\.txt:1: 7 fields"):
        load_ground_truth(tmp_path / "a")
    _write_openpcdet(tmp_path / "b", {"1.5": [], "1.6": []}, points=["1.5"])
    with pytest.raises(CorruptInputError, match=r"1 label file\(s\) without a points file, e\.g\. 1\.6\.txt"):
        read_openpcdet_labels(tmp_path / "b")
    (tmp_path / "c" / "labels").mkdir(parents=True)
    with pytest.raises(EmptyInputError, match="no label .txt files"):
        load_ground_truth(tmp_path / "c")
    (tmp_path / "d").mkdir()
    with pytest.raises(UnknownFormatError, match="folder is not a ground-truth layout"):
        load_ground_truth(tmp_path / "d")


def test_kitti_errors(tmp_path: Path) -> None:
    """A KITTI file with a short line, and one with no rows at all."""
    path = tmp_path / "0001.txt"
    path.write_text("0 1 Pedestrian 0 0 -1 1 2 3 4 1.8 0.6 0.9 1 1.6 10 0.1\n0 1 Pedestrian 0 0\n")
    with pytest.raises(CorruptInputError, match=r"0001\.txt:2: 5 fields"):
        read_kitti_tracking(path)
    path.write_text("\n\n")
    with pytest.raises(EmptyInputError, match="no label rows"):
        read_kitti_tracking(path)


# --- the real captures --------------------------------------------------------------------------


@pytest.mark.real_data
def test_jaemin_sequences() -> None:
    """seq A: 100 frames, 1 box each, frames numbered like the points reader; seq C: 245 frames, 444 boxes."""
    from rrtrack.io.arrays import ArrayReader

    seq_a = shared_data("jaemin-vlp16-indoor-people", "seq_A_1person")
    gt = load_ground_truth(seq_a)
    assert gt.format == "openpcdet" and len(gt) == 100 and gt.rows == 100 and not gt.has_ids
    stamps = [fr.stamp_ns for fr in ArrayReader(seq_a).frames()]
    assert stamps == [gt[f].stamp_ns for f in range(100)]
    np.testing.assert_allclose(gt[0].xy, [[5.59, -4.04]])
    assert len({int(i) for f in link_ids(gt).values() for i in f.ids}) == 1
    seq_c = load_ground_truth(shared_data("jaemin-vlp16-indoor-people", "seq_C_2people", "labels"))
    assert len(seq_c) == 245 and seq_c.rows == 444
    assert sorted({f.count for f in seq_c.values()}) == [1, 2]


@pytest.mark.real_data
@pytest.mark.parametrize(("seq", "frames", "boxes", "tracks"), [("0016", 209, 2027, 19), ("0017", 145, 782, 9), ("0019", 1059, 6088, 62)])
def test_kitti_label_files(seq: str, frames: int, boxes: int, tracks: int) -> None:
    """The KITTI label files hold the README's pedestrian boxes and tracks."""
    gt = load_ground_truth(shared_data("kitti-tracking-ped-labels", "label_02", f"{seq}.txt"))
    assert gt.num_frames == frames and gt.rows == boxes
    assert len({int(i) for f in gt.values() for i in f.ids}) == tracks
