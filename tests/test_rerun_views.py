"""The Rerun sink draws each frame with the view of its records' kind (`records.kind`), on hand-built records."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from rrtrack.sinks.rerun import VIEWS, RerunSink
from rrtrack.sinks.rerun.common import BACKGROUND, FOREGROUND, IN_OBJECT, IN_ROI, ON_PERSON
from rrtrack.stages.classify import Votes
from rrtrack.stages.clustering import Clusters
from rrtrack.stages.roi import Rois
from rrtrack.stages.segments import Objects
from rrtrack.stages.svm import SvmDecisions
from rrtrack.stages.voxels import Voxels
from rrtrack.tracking.experts import ExpertDecision, LearnerStep
from rrtrack.tracking.tracker import Association
from rrtrack.tracking.ukf import ClusterAssociation
from rrtrack.types import Boxes, Frame, FrameResult, SvmRecords, VotingRecords

F = np.float32
STAMP_NS = 1_700_000_000_000_000_000


def frame(index: int) -> Frame:
    xyz = np.array([[2, 0, 1], [2, 0.1, 1.2], [3, 1, 0.5], [4, -1, 0.3], [5, 2, 0.2]], F)
    return Frame(STAMP_NS + index * 100_000_000, "lidar", index, xyz)


def voting_records() -> VotingRecords:
    """One object, a person, on points 0 and 1 of the ROI points 0, 1, 2; point 3 foreground only."""
    one = np.ones((1, 3), F)
    voxels = Voxels(np.zeros((1, 3), np.int32), np.array([2], np.int32), one, one - 0.1, one + 0.1,
                    np.array([[0, 0, 1]], F), np.array([True]), None, None, np.array([0, 0, -1], np.int32))
    objects = Objects(np.array([0], np.int32), np.array([0, 0, -1], np.int32), np.array([[1.9, -0.1, 0]], F),
                      np.array([[2.1, 0.2, 1.7]], F), np.array([[2, 0, 1]], F), np.array([2], np.int32), np.array([1], np.int32),
                      np.array([0.4], F), np.array([0.3], F), np.zeros(1, F), np.array([2.0], F), np.zeros((1, 3, 3), F))
    votes = Votes(np.array([1], np.int8), np.array([1], np.int8), np.array([-1], np.int8), np.array([True]),
                  *(np.array([v], F) for v in (1.7, 0.0, 1.7, 2.0, 0.1)), np.array([False]), np.array([False]),
                  *(np.array([v], F) for v in (0.6, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)), reasons=("",))
    return VotingRecords(
        background_learning=False, foreground=np.array([True, True, False, True, False]), roi_index=np.array([0, 1, 2], np.int32),
        rois=Rois(Boxes(np.array([[2, 0, 1]], F), np.ones((1, 3), F)), Boxes.empty(), np.array([3], np.int32)),
        voxels=voxels, objects=objects, votes=votes,
        association=Association(np.array([7], np.int32), np.array([False]), np.array([True])))


def svm_records() -> SvmRecords:
    """Cluster 0 (points 0, 1) a person by P = 0.8, cluster 1 (point 2) not human size; point 3 in the band only."""
    edges, tol = np.array([10.0, 40.0]), np.array([0.1, 0.2])
    clusters = Clusters(np.array([0, 0, 1, -1], np.int32), np.array([0, 1, 2], np.int32), np.array([0, 2, 3], np.int64),
                        np.array([[2, 0, 1], [3, 1, 0.5]], F), np.array([[1.9, -0.1, 0], [2.9, 0.9, 0.4]], F),
                        np.array([[2.2, 0.3, 1.8], [3.1, 1.1, 0.6]], F), np.zeros(2, np.int16), np.array([True, False]), edges, tol)
    return SvmRecords(
        kept=np.array([0, 1, 2, 3], np.int32), clusters=clusters,
        decisions=SvmDecisions(np.array([0.8, np.nan], F), np.array([True, False]), 0.5, True),
        association=ClusterAssociation(np.array([3, -1], np.int32), np.array([True, False]), np.array([0.4, np.nan], F)),
        learning=LearnerStep(STAMP_NS, (ExpertDecision(STAMP_NS, 3, "p_expert", 1, 1, 1),), None, 0, 0))


def result(index: int, method: str, records: VotingRecords | SvmRecords | None) -> FrameResult:
    return FrameResult(frame=frame(index), method=method, records=records,  # type: ignore[arg-type]
                       floor_from_sensor=None if records is None else np.eye(4))


def write(tmp_path: Path, results: list[FrameResult]) -> tuple[dict[str, dict[int, list[dict[str, object]]]], Path]:
    """The results through a RerunSink; every temporal row read back, by entity and frame."""
    path = tmp_path / "views.rrd"
    with RerunSink(path, recording_id="views") as sink:
        for r in results:
            sink.write(r)
    rows: dict[str, dict[int, list[dict[str, object]]]] = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n != "rerun.controls.RowId" and n not in chunk.timeline_names]
        data = {n: batch.column(n).to_pylist() for n in names}
        for r, f in enumerate(batch.column("frame").to_pylist()):
            rows[chunk.entity_path][f].append({k: v[r] for k, v in data.items()})
    return rows, path


def test_each_records_kind_has_a_view() -> None:
    """The sink's view table is keyed by the records' `kind`, one view per kind."""
    assert set(VIEWS) == {VotingRecords.kind, SvmRecords.kind} == {"voting", "svm"}
    assert all(view.kind == kind for kind, view in VIEWS.items())


def test_voting_records_log_objects_not_clusters(tmp_path: Path) -> None:
    """VotingRecords: ROIs, voxels, objects and votes are logged; no cluster or learning entity appears."""
    rows, _ = write(tmp_path, [result(0, "voting", voting_records())])
    objects = rows["/world/objects"][0][0]
    assert len(objects["Boxes3D:centers"]) == 1 and objects["person"] == [True]
    assert objects["Boxes3D:labels"][0].startswith("#0 person T7 2:0")
    assert len(rows["/world/rois/motion"][0][0]["Boxes3D:centers"]) == 1
    assert len(rows["/world/voxels"][0][0]["Points3D:positions"]) == 1
    assert rows["/world/votes/shape"][0][0]["vote"] == [1]
    cls = rows["/world/sensor/points"][0][0]["Points3D:class_ids"]
    assert cls == [ON_PERSON, ON_PERSON, IN_ROI, FOREGROUND, BACKGROUND]
    assert "/world/sensor/clusters" not in rows and "/learning/decisions" not in rows


def test_svm_records_log_clusters_not_objects(tmp_path: Path) -> None:
    """SvmRecords: clusters and the learning step are logged, the svm layout is sent; no voting entity appears."""
    rows, path = write(tmp_path, [result(0, "svm", svm_records())])
    clusters = rows["/world/sensor/clusters"][0][0]
    assert len(clusters["Boxes3D:centers"]) == 2 and clusters["human_size"] == [True, False]
    assert clusters["Boxes3D:labels"] == ["#0 person T3 P=0.80", ""]
    assert rows["/learning/decisions"][0][0]["expert"] == ["p_expert"]
    cls = rows["/world/sensor/points"][0][0]["Points3D:class_ids"]
    assert cls == [ON_PERSON, ON_PERSON, IN_OBJECT, IN_ROI, BACKGROUND]
    assert len(rows["/world/sensor/segments"][0][0]["Points3D:positions"]) == 2  # the human-size cluster's points only
    for entity in ("/world/objects", "/world/rois/motion", "/world/voxels", "/world/votes/shape"):
        assert entity not in rows
    assert len(RrdReader(path).blueprints()) == 2  # the default layout, then the svm one


def test_hybrid_results_get_the_voting_view(tmp_path: Path) -> None:
    """The hybrid method's results carry VotingRecords and are drawn by the voting view: the tag decides, not the method."""
    rows, _ = write(tmp_path, [result(0, "hybrid", voting_records())])
    assert len(rows["/world/objects"][0][0]["Boxes3D:centers"]) == 1 and "/world/sensor/clusters" not in rows


@pytest.mark.parametrize("method", ["voting", "svm"])
def test_a_frame_without_records_clears_the_view_seen_last(tmp_path: Path, method: str) -> None:
    """records=None logs the empty batches of the last kind seen, the voting view's before any (whatever `method` says)."""
    rows, _ = write(tmp_path, [result(0, method, None), result(1, "svm", svm_records()), result(2, method, None)])
    assert rows["/world/objects"][0][0]["Boxes3D:centers"] == [] and set(rows["/world/objects"]) == {0}
    assert rows["/world/rois/motion"][0][0]["Boxes3D:centers"] == []
    assert set(rows["/world/sensor/clusters"]) == {1, 2}
    assert len(rows["/world/sensor/clusters"][1][0]["Boxes3D:centers"]) == 2
    assert rows["/world/sensor/clusters"][2][0]["Boxes3D:centers"] == []
    assert rows["/learning/decisions"][2][0]["expert"] == [] and 2 not in rows["/learning/step"]
    assert rows["/world/sensor/segments"][2][0]["Points3D:positions"] == []
    assert rows["/world/sensor/points"][2][0]["Points3D:class_ids"] == [BACKGROUND] * 5
