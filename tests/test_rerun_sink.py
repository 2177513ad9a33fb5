"""The Rerun sink, read back headlessly with rerun's own reader (`rerun.chunk.RrdReader`)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from rrtrack import config
from rrtrack.blueprint import default_blueprint
from rrtrack.io import open_source
from rrtrack.methods import make_method
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import write_recording
from rrtrack.sim.sensors import os1_32
from rrtrack.sinks.rerun import RerunSink
from rrtrack.sinks.rerun import common as classes
from rrtrack.sinks.rerun.voting import VOTES
from rrtrack.types import Frame, FrameResult

REPO = Path(__file__).resolve().parents[1]


def rerun_cli() -> str:
    """The `rerun` command of the installed rerun-sdk (beside this Python first)."""
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert exe, "the rerun CLI (rerun-sdk) is not installed"
    return exe


@dataclass
class Record:
    """A run's FrameResults and its .rrd, read back: rows[entity][frame] -> list of row dicts."""

    path: Path
    results: list[FrameResult]
    rows: dict[str, dict[int, list[dict[str, object]]]]
    static: dict[str, dict[str, object]]


def read_rrd(path: Path) -> tuple[dict[str, dict[int, list[dict[str, object]]]], dict[str, dict[str, object]]]:
    """Every row of the first recording in `path`, keyed by entity and `frame`; static rows apart."""
    rows: dict[str, dict[int, list[dict[str, object]]]] = defaultdict(lambda: defaultdict(list))
    static: dict[str, dict[str, object]] = defaultdict(dict)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n != "rerun.controls.RowId" and n not in chunk.timeline_names]
        data = {n: batch.column(n).to_pylist() for n in names}
        if chunk.is_static:
            for k, v in data.items():
                static[chunk.entity_path][k] = v[-1]
            continue
        frames = batch.column("frame").to_pylist()
        # sensor_time is timestamp[ns]; as integers, so no conversion drops the nanoseconds.
        stamps = batch.column("sensor_time").cast(pa.int64()).to_pylist()
        for r, frame in enumerate(frames):
            rows[chunk.entity_path][frame].append({**{k: v[r] for k, v in data.items()}, "sensor_time_ns": stamps[r]})
    return rows, static


def one(record: Record, entity: str, frame: int) -> dict[str, object]:
    """The single row `entity` has on `frame` (each stage logs exactly one per frame)."""
    got = record.rows[entity].get(frame, [])
    assert len(got) == 1, f"{entity} frame {frame}: {len(got)} rows"
    return got[0]


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory) -> Record:
    tmp = tmp_path_factory.mktemp("rerun")
    source = tmp / "case1.mcap"
    write_recording(build_case("case1", os1_32(), seed=1, duration_s=3.0), source)
    method = make_method("voting", config.load())
    results = []
    with RerunSink(tmp / "run.rrd", recording_id="test-run") as sink:
        for frame in open_source(source).frames():
            result = method.process(frame)
            sink.write(result)
            results.append(result)
    rows, static = read_rrd(tmp / "run.rrd")
    return Record(tmp / "run.rrd", results, rows, static)


def test_every_frame_has_its_points(record: Record) -> None:
    """world/sensor/points holds each frame's raw scan, unchanged, on its frame and sensor_time."""
    assert len(record.results) == 30
    for r in record.results:
        row = one(record, "/world/sensor/points", r.frame.index)
        np.testing.assert_array_equal(np.asarray(row["Points3D:positions"], np.float32), r.frame.points_xyz)
        assert row["sensor_time_ns"] == r.frame.stamp_ns


def test_point_classes_say_what_became_of_each_point(record: Record) -> None:
    """Class ids mark foreground, ROI, object and person points exactly as the FrameResult has them."""
    seen_person = 0
    for r in record.results:
        cls = np.asarray(one(record, "/world/sensor/points", r.frame.index)["Points3D:class_ids"])
        assert cls.size == len(r.frame)
        v = r.voting
        in_obj = v.objects.point_object >= 0
        person = v.association.person[v.objects.point_object[in_obj]]
        assert (cls == classes.ON_PERSON).sum() == person.sum()
        assert (cls == classes.IN_OBJECT).sum() == (~person).sum()
        assert (cls >= classes.IN_ROI).sum() == v.roi_index.size
        touched = np.zeros(len(r.frame), bool)
        touched[v.roi_index] = True
        if v.foreground is not None:
            touched |= v.foreground
        assert (cls != classes.BACKGROUND).sum() == touched.sum()
        seen_person += int(person.sum())
    assert seen_person > 0


def test_stage_batches_have_the_rows_the_result_had(record: Record) -> None:
    """ROIs, voxels, segments, objects and the three votes have one instance per record row."""
    for r in record.results:
        f, v = r.frame.index, r.voting
        assert len(one(record, "/world/rois/motion", f)["Boxes3D:centers"]) == len(v.rois.motion)
        assert len(one(record, "/world/rois/predicted", f)["Boxes3D:centers"]) == len(v.rois.predicted)
        assert len(one(record, "/world/voxels", f)["Points3D:positions"]) == len(v.voxels)
        assert len(one(record, "/world/sensor/segments", f)["Points3D:positions"]) == int((v.objects.point_object >= 0).sum())
        objects = one(record, "/world/objects", f)
        assert len(objects["Boxes3D:centers"]) == len(v.objects) == len(objects["top_m"])
        np.testing.assert_allclose(np.asarray(objects["Boxes3D:centers"]).reshape(-1, 3), v.objects.box_centers, atol=1e-6)
        for name in VOTES:
            vote = one(record, f"/world/votes/{name}", f)
            assert vote["vote"] == getattr(v.votes, name).tolist()
            assert len(vote["Boxes3D:centers"]) == len(v.objects)
        assert objects["shape_reason"] == list(v.votes.reasons)
        assert objects["person"] == v.association.person.tolist()


def test_object_labels_carry_the_votes(record: Record) -> None:
    """Each object's label names its final label, track, vote count and the three votes."""
    words = {1: "yes", 0: "no", -1: "-"}
    checked = 0
    for r in record.results:
        labels = one(record, "/world/objects", r.frame.index).get("Boxes3D:labels") or []
        for i, label in enumerate(labels):
            v, a = r.voting.votes, r.voting.association
            assert label.startswith(f"#{i} {'person' if a.person[i] else 'background'}")
            assert label.endswith(f"(shape {words[int(v.shape[i])]}, normals {words[int(v.normals[i])]}, "
                                  f"shade {words[int(v.shade[i])]})")
            if a.track_id[i] >= 0:
                assert f" T{a.track_id[i]} " in label
            checked += 1
    assert checked > 0


def test_tracks_boxes_arrows_and_trails(record: Record) -> None:
    """Tracks: one box (labelled with its id), arrow and trail per reported person, floor frame."""
    with_people = 0
    for r in record.results:
        f, t = r.frame.index, r.tracks
        boxes = one(record, "/world/tracks", f)
        assert len(boxes["Boxes3D:centers"]) == len(t)
        assert len(one(record, "/world/tracks/velocity", f)["Arrows3D:vectors"]) == len(t)
        assert len(one(record, "/world/tracks/trails", f)["LineStrips3D:strips"]) == len(t)
        assert boxes["track_id"] == t.ids.tolist()
        if len(t):
            with_people += 1
            assert [s.split()[0] for s in boxes["Boxes3D:labels"]] == [f"T{i}" for i in t.ids]
            rot, off = r.floor_from_sensor[:3, :3], r.floor_from_sensor[:3, 3]
            np.testing.assert_allclose(np.asarray(boxes["Boxes3D:centers"]), t.centers @ rot.T + off, atol=1e-4)
    assert 0 < with_people < len(record.results)  # empty batches on the frames before confirmation


def test_empty_stages_log_empty_batches(record: Record) -> None:
    """A frame with no tracks / motion ROIs still has a row for them, with zero instances."""
    no_tracks = [r.frame.index for r in record.results if len(r.tracks) == 0]
    no_motion = [r.frame.index for r in record.results if len(r.voting.rois.motion) == 0]
    assert no_tracks and no_motion
    for f in no_tracks:
        assert one(record, "/world/tracks", f)["Boxes3D:centers"] == []
        assert one(record, "/world/tracks/trails", f)["LineStrips3D:strips"] == []
    for f in no_motion:
        assert one(record, "/world/rois/motion", f)["Boxes3D:centers"] == []


def test_stage_times_and_bytes_are_time_series(record: Record) -> None:
    """stats/ms/<stage> and stats/bytes/<stage> hold each stage's time and output size per frame."""
    for r in record.results:
        f = r.frame.index
        for s in r.stages:
            assert one(record, f"/stats/ms/{s.name}", f)["Scalars:scalars"] == [pytest.approx(s.ms)]
            assert one(record, f"/stats/bytes/{s.name}", f)["Scalars:scalars"] == [float(s.output_bytes)]
        assert one(record, "/stats/bytes/raw", f)["Scalars:scalars"] == [16.0 * len(r.frame)]
    assert record.static["/stats/ms/background"]["SeriesLines:names"] == ["background"]


def test_warnings_and_learning_go_to_the_text_log(record: Record) -> None:
    """Warnings are logged on their frame; the start of background learning is logged once."""
    texts = {f: [row["TextLog:text"] for row in rows] for f, rows in record.rows["/log"].items()}
    expected = {r.frame.index: [[f"frame {r.frame.index}: {w}"] for w in r.warnings] for r in record.results if r.warnings}
    assert expected, "the run should warn at least once (background learned)"
    for f, lines in expected.items():
        assert all(line in texts[f] for line in lines)
    assert texts[0] == [["frame 0: learning background"]]
    assert sum(len(v) for v in texts.values()) == 1 + sum(len(v) for v in expected.values())


def test_static_facts_and_blueprint(record: Record) -> None:
    """View coordinates, annotation context and the transform axes are static; the blueprint is in the file."""
    world = record.static["/world"]
    assert "ViewCoordinates:xyz" in world and "AnnotationContext:context" in world
    (context,) = world["AnnotationContext:context"]
    labels = {c["class_id"]: c["class_description"]["info"]["label"] for c in context}
    assert labels[classes.ON_PERSON] == "on a person" and labels[classes.VOTE_ABSTAIN] == "vote: abstain"
    assert len(record.rows["/world/sensor"]) >= 1  # floor_from_sensor, logged when it changes
    reader = RrdReader(record.path)
    assert reader.recordings()[0].recording_id == "test-run"
    assert reader.blueprints(), "the default blueprint travels with the record"


def test_rrd_verify_passes(record: Record) -> None:
    """`rerun rrd verify` accepts the record (and rejects a truncated copy, so the check can fail)."""
    exe = rerun_cli()
    ok = subprocess.run([exe, "rrd", "verify", str(record.path)], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    broken = record.path.with_name("broken.rrd")
    broken.write_bytes(b"not an rrd" + record.path.read_bytes()[:1000])
    assert subprocess.run([exe, "rrd", "verify", str(broken)], capture_output=True, timeout=120).returncode != 0


def test_same_results_give_the_same_record(record: Record) -> None:
    """Writing the same FrameResults again (as a replay does) gives an .rrd `rerun rrd compare` finds equal."""
    again = record.path.with_name("again.rrd")
    with RerunSink(again, recording_id="test-run") as sink:
        for r in record.results:
            sink.write(r)
    exe = rerun_cli()
    same = subprocess.run([exe, "rrd", "compare", str(record.path), str(again)], capture_output=True, text=True, timeout=120)
    assert same.returncode == 0, same.stderr[-2000:]
    fewer = record.path.with_name("fewer.rrd")
    with RerunSink(fewer, recording_id="test-run") as sink:
        for r in record.results[:-1]:
            sink.write(r)
    assert subprocess.run([exe, "rrd", "compare", str(record.path), str(fewer)], capture_output=True, timeout=120).returncode != 0


def test_a_light_result_logs_empty_batches(tmp_path: Path) -> None:
    """A FrameResult with no stage records (no floor yet) logs the points and empty stages."""
    pts = np.random.default_rng(0).uniform(-5, 5, (100, 3)).astype(np.float32)
    light = FrameResult(frame=Frame(1_700_000_000_000_000_000, "os_sensor", 7, pts), method="voting", records=None)
    with RerunSink(tmp_path / "light.rrd") as sink:
        sink.write(light)
    rows, _ = read_rrd(tmp_path / "light.rrd")
    assert len(rows["/world/sensor/points"][7][0]["Points3D:positions"]) == 100
    for entity, column in [("/world/objects", "Boxes3D:centers"), ("/world/rois/motion", "Boxes3D:centers"),
                           ("/world/voxels", "Points3D:positions"), ("/world/tracks", "Boxes3D:centers"),
                           ("/world/votes/shade", "vote"), ("/world/sensor/segments", "Points3D:positions")]:
        assert rows[entity][7][0][column] == [], entity
    assert "/world/sensor" not in rows  # no floor known: no transform logged


def test_nowhere_to_write_is_refused() -> None:
    """A sink without a file, viewer or web server is a programming error, said plainly."""
    with pytest.raises(ValueError, match="needs somewhere to write"):
        RerunSink()


def test_committed_blueprint_matches_the_python_one(tmp_path: Path) -> None:
    """blueprints/default.rbl has the views default_blueprint() builds (regenerate with make_default.py)."""

    def views(path: Path) -> list[tuple[str, str]]:
        reader = RrdReader(path)
        out = []
        for chunk in reader.stream(store=reader.blueprints()[0]):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:class_identifier" in batch.schema.names:
                out.append((batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0],
                            batch.column("ViewBlueprint:space_origin").to_pylist()[0][0]))
        return sorted(out)

    fresh = tmp_path / "fresh.rbl"
    default_blueprint().save("rrtrack", fresh)
    assert views(fresh) == views(REPO / "blueprints" / "default.rbl")
    assert ("3D", "/world") in views(fresh) and ("TextDocument", "/votes") in views(fresh)
    assert ("TimeSeries", "/learning") in views(fresh)  # a learning tab, for svm records opened with it
    svm = tmp_path / "svm.rbl"
    default_blueprint("svm").save("rrtrack", svm)
    assert views(svm) == views(REPO / "blueprints" / "svm.rbl")
    assert {("3D", "/world"), ("TimeSeries", "/learning"), ("TextLog", "/"),
            ("Dataframe", "/world/sensor/clusters")} <= set(views(svm))
    with pytest.raises(ValueError, match="method must be one of voting, svm"):
        default_blueprint("hybrid")  # type: ignore[arg-type]


# -- the online-SVM method ---------------------------------------------------------------------------

# Small quotas and a walking band that fits case1's 1.15 m/s walker, so a 4 s run retrains.
SVM_OVERRIDES = {"learning": {"round_positives": 2, "round_negatives": 2},
                 "experts": {"human_min_path_m": 1.0, "human_max_mean_speed_mps": 1.5}}


@pytest.fixture(scope="module")
def svm_record(tmp_path_factory: pytest.TempPathFactory) -> Record:
    tmp = tmp_path_factory.mktemp("rerun_svm")
    source = tmp / "case1.mcap"
    write_recording(build_case("case1", os1_32(), seed=1, duration_s=4.0), source)
    method = make_method("svm", config.load(overrides=SVM_OVERRIDES))
    results = []
    with RerunSink(tmp / "run.rrd", recording_id="svm-run") as sink:
        for frame in open_source(source).frames():
            result = method.process(frame)
            sink.write(result)
            results.append(result)
    rows, static = read_rrd(tmp / "run.rrd")
    return Record(tmp / "run.rrd", results, rows, static)


def _floats(values: list[object]) -> np.ndarray:
    """A logged nullable float column as float32, null as NaN."""
    return np.array([np.nan if v is None else v for v in values], np.float32)


def test_svm_clusters_are_boxes_with_their_numbers(svm_record: Record) -> None:
    """world/sensor/clusters: one box per cluster (sensor frame) with P, size filter, points, track and gate."""
    checked_prob = 0
    for r in svm_record.results:
        f, s = r.frame.index, r.svm
        c = s.clusters
        row = one(svm_record, "/world/sensor/clusters", f)
        assert len(row["Boxes3D:centers"]) == len(c) == len(row["probability"]) > 0
        np.testing.assert_allclose(np.asarray(row["Boxes3D:centers"]).reshape(-1, 3), (c.mins + c.maxs) / 2, atol=1e-6)
        np.testing.assert_array_equal(_floats(row["probability"]), s.decisions.probability)
        np.testing.assert_array_equal(_floats(row["gate_distance"]), s.association.gate_distance)
        assert row["human_size"] == c.human_size.tolist()
        assert row["n_points"] == np.diff(c.offsets).tolist()
        assert row["track_id"] == s.association.track_id.tolist()
        assert row["person"] == s.association.person.tolist()
        checked_prob += int(np.isfinite(s.decisions.probability).sum())
    assert checked_prob > 20


def test_svm_cluster_classes_and_labels_say_why(svm_record: Record) -> None:
    """Boxes are coloured not human size / not a person / person (by P or by its track); labels give P and track."""
    seen = set()
    for r in svm_record.results:
        row = one(svm_record, "/world/sensor/clusters", r.frame.index)
        cls, labels = np.asarray(row["Boxes3D:class_ids"]), row["Boxes3D:labels"]
        p, a, c = r.svm.decisions, r.svm.association, r.svm.clusters
        assert np.array_equal(cls == classes.CLUSTER_NOT_HUMAN_SIZE, ~c.human_size)
        assert np.array_equal(cls == classes.CLUSTER_PERSON, c.human_size & p.person)
        assert np.array_equal(cls == classes.CLUSTER_ON_PERSON_TRACK, c.human_size & a.person & ~p.person)
        for i, label in enumerate(labels):
            if not c.human_size[i]:
                assert label == ""  # numbered in the table only: the rejects would bury the rest
                continue
            assert label.startswith(f"#{i} ")
            if np.isfinite(p.probability[i]):
                assert label.endswith(f"P={p.probability[i]:.2f}")
            if a.track_id[i] >= 0:
                assert f" T{a.track_id[i]}" in label
        seen |= set(cls.tolist())
    assert {classes.CLUSTER_NOT_HUMAN_SIZE, classes.CLUSTER_NOT_PERSON, classes.CLUSTER_PERSON} <= seen


def test_svm_points_are_coloured_by_their_cluster(svm_record: Record) -> None:
    """Raw points on a person's cluster are ON_PERSON; world/sensor/segments holds the human-size clusters' points by class."""
    on_person = 0
    for r in svm_record.results:
        f, c, kept = r.frame.index, r.svm.clusters, r.svm.kept
        cls = np.asarray(one(svm_record, "/world/sensor/points", f)["Points3D:class_ids"])
        member = c.labels >= 0
        person = r.svm.association.person[c.labels[member]]
        assert (cls == classes.ON_PERSON).sum() == person.sum()
        assert (cls == classes.IN_OBJECT).sum() == (~person).sum()
        assert (cls >= classes.IN_ROI).sum() == kept.size
        seg = one(svm_record, "/world/sensor/segments", f)
        shown = member & c.human_size[np.maximum(c.labels, 0)]
        np.testing.assert_array_equal(np.asarray(seg["Points3D:positions"], np.float32).reshape(-1, 3),
                                      r.frame.points_xyz[kept[shown]])
        row_cls = np.asarray(one(svm_record, "/world/sensor/clusters", f)["Boxes3D:class_ids"])
        assert np.array_equal(np.asarray(seg.get("Points3D:class_ids") or [], np.uint16), row_cls[c.labels[shown]])
        on_person += int(person.sum())
    assert on_person > 0


def test_svm_learning_series_show_the_retraining(svm_record: Record) -> None:
    """learning/samples/* count the experts' samples so far; a retraining has a marker, a log line and trainings + 1."""
    series = {name: {f: rows[0]["Scalars:scalars"][0] for f, rows in svm_record.rows[f"/learning/{name}"].items()}
              for name in ("samples/total", "samples/positives", "samples/negatives", "trainings")}
    trainings = [r for r in svm_record.results if r.svm is not None and r.svm.learning.training is not None]
    assert trainings[0].frame.index == 0 and trainings[0].svm.learning.training.index == 0  # the seed, on the first record
    retrained = trainings[1:]
    assert len(retrained) >= 1, "the small quotas should retrain within 4 s"
    positives = negatives = 0
    for r in svm_record.results:
        f = r.frame.index
        positives += sum(d.accepted for d in r.svm.learning.decisions if d.label == 1)
        negatives += sum(d.accepted for d in r.svm.learning.decisions if d.label == 0)
        assert (series["samples/positives"][f], series["samples/negatives"][f], series["samples/total"][f]) == (
            positives, negatives, positives + negatives)
    assert series["samples/positives"][svm_record.results[-1].frame.index] > 0
    t, f = retrained[0].svm.learning.training, retrained[0].frame.index
    # The seed training is on the first frame: 1 training done, then 2 from the retraining on.
    assert t.index == 1 and series["trainings"][f] == 2 and series["trainings"][f - 1] == 1 and series["trainings"][0] == 1
    assert one(svm_record, "/learning/samples/retrained", f)["Scalars:scalars"] == [series["samples/total"][f]]
    assert set(svm_record.rows["/learning/samples/retrained"]) == {r.frame.index for r in trainings}
    assert svm_record.static["/learning/samples/retrained"]["SeriesPoints:names"] == ["retrained"]
    assert one(svm_record, "/learning/step", f)["training_set_samples"] == [t.total_samples]
    texts = [row["TextLog:text"][0] for row in svm_record.rows["/learning/log"][f]]
    assert any(x.startswith(f"frame {f}: retrained the classifier (training 1) on {t.total_samples} samples") for x in texts)


def test_svm_expert_decisions_per_frame(svm_record: Record) -> None:
    """learning/decisions has one instance per expert verdict, an empty batch on frames without any."""
    with_decisions = 0
    for r in svm_record.results:
        row = one(svm_record, "/learning/decisions", r.frame.index)
        d = r.svm.learning.decisions
        assert row["track_id"] == [x.track_id for x in d] and row["expert"] == [x.expert for x in d]
        assert row["accepted"] == [x.accepted for x in d] and row["count"] == [x.count for x in d]
        step = one(svm_record, "/learning/step", r.frame.index)
        assert step["dropped"] == [r.svm.learning.dropped] and step["trained"] == [r.svm.decisions.trained]
        with_decisions += bool(d)
    assert 0 < with_decisions < len(svm_record.results)


def test_svm_stage_times_tracks_and_no_voting_entities(svm_record: Record) -> None:
    """Stage times under their svm names; tracks as for voting; none of the voting method's entities."""
    names = [s.name for s in svm_record.results[0].stages]
    assert names == ["floor", "ground", "clusters", "features", "classify", "tracker", "learning"]
    for r in svm_record.results:
        for s in r.stages:
            assert one(svm_record, f"/stats/ms/{s.name}", r.frame.index)["Scalars:scalars"] == [pytest.approx(s.ms)]
        assert len(one(svm_record, "/world/tracks", r.frame.index)["Boxes3D:centers"]) == len(r.tracks)
    assert any(len(r.tracks) for r in svm_record.results) and any(not len(r.tracks) for r in svm_record.results)
    for entity in ("/world/objects", "/world/rois/motion", "/world/voxels", "/world/votes/shape"):
        assert entity not in svm_record.rows
    assert "/log" not in svm_record.rows  # no "learning background": the svm method learns no background


def test_svm_record_switches_to_the_svm_layout(svm_record: Record) -> None:
    """The record carries the voting layout and then the svm one, whose learning plot is on /learning."""
    reader = RrdReader(svm_record.path)
    layouts = []
    for store in reader.blueprints():
        origins = set()
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:class_identifier" in batch.schema.names:
                origins.add((batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0],
                             batch.column("ViewBlueprint:space_origin").to_pylist()[0][0]))
        layouts.append(origins)
    assert len(layouts) == 2
    assert sum(("TextLog", "/") in v and ("TimeSeries", "/learning") in v for v in layouts) == 1
    assert sum(("Dataframe", "/world") in v for v in layouts) == 1  # the voting layout's votes table


def test_svm_same_results_give_the_same_record(svm_record: Record) -> None:
    """Writing the svm FrameResults again gives an .rrd `rerun rrd compare` finds equal (NaN is logged as null)."""
    again = svm_record.path.with_name("again.rrd")
    with RerunSink(again, recording_id="svm-run") as sink:
        for r in svm_record.results:
            sink.write(r)
    same = subprocess.run([rerun_cli(), "rrd", "compare", str(svm_record.path), str(again)], capture_output=True, text=True,
                          timeout=120)
    assert same.returncode == 0, same.stderr[-2000:]
