"""The Rerun view of online-SVM records (`SvmRecords`): clusters and the online learning.

The svm method has no ROIs, voxels or votes; in their place:

====================================  ============================================================
``world/sensor/points``               (class ids, by the plumbing) in ROI = in the height band
                                      (clustered), in an object = in a cluster, on a person = on a
                                      reported track
``world/sensor/segments``             Points3D, the points of the human-size clusters, coloured by
                                      their cluster's class (the rejects stay in the scan)
``world/sensor/clusters``             Boxes3D in the sensor frame (where the human-size filter
                                      judged them), class = not human size / not classified /
                                      not a person / person / person by its track, labelled
                                      "#6 person T3 P=0.68" (the rejects unlabelled), plus
                                      AnyValues per cluster: probability, human_size, n_points,
                                      extents, range, ring and its tolerance, track_id,
                                      gate_distance (null where none)
``votes``                             TextDocument, a markdown table of this frame's clusters
``learning/samples/{total,positives,negatives}``  Scalars, the experts' samples taken so far
``learning/trainings``                Scalars, trainings done (the seed's included)
``learning/samples/retrained``        Scalars drawn as markers: one at every retraining
``learning/decisions``                AnyValues, one instance per expert verdict of this frame
``learning/step``                     AnyValues: samples accepted / dropped / expired, training
``learning/log``                      TextLog: every verdict (DEBUG) and retraining (INFO)
====================================  ============================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from rrtrack.sinks.rerun.common import (
    CLUSTER_NOT_HUMAN_SIZE,
    CLUSTER_NOT_PERSON,
    CLUSTER_ON_PERSON_TRACK,
    CLUSTER_PERSON,
    CLUSTER_UNCLASSIFIED,
    F32,
    SEGMENT_RADIUS_M,
    WIRE,
    Batches,
    Membership,
    Series,
    any_values,
    arr,
    boxes3d,
    markdown,
    no_boxes,
    no_points,
    nullable,
    points3d,
)
from rrtrack.types import Frame, FrameResult, SvmRecords

_EXPERT_NAME = {"p_expert": "P-expert", "n_expert": "N-expert"}


class SvmView:
    """Logs online-SVM records: clusters with their decisions, and the experts' learning.

    Args:
        rec: the recording stream.
        series: the sink's time series (the learning plots are among them).
    """

    kind = "svm"
    layout = "svm"  # `default_blueprint("svm")`, sent on the first svm frame unless a blueprint was given

    def __init__(self, rec: rr.RecordingStream, series: Series) -> None:
        self.rec = rec
        self.series = series
        self._samples = _SampleCounts()

    def membership(self, records: SvmRecords) -> Membership:
        assoc, m = records.association, len(records.clusters)
        return Membership(None, records.kept, records.clusters.labels, assoc.person if len(assoc.person) == m else None)

    def segments(self, frame: Frame, records: SvmRecords, point_index: np.ndarray, point_object: np.ndarray) -> Batches:
        """The points of the human-size clusters, in their cluster's decision colour. Those of the
        clusters the size filter dropped (walls, furniture: most of the scan) stay "in an object"
        in the scan, inside their grey boxes, rather than a second copy."""
        seg_cls = _cluster_classes(_ClusterInfo.of(records))[point_object]
        keep = seg_cls != CLUSTER_NOT_HUMAN_SIZE
        point_index, seg_cls = point_index[keep], seg_cls[keep]
        if not point_index.size:
            return no_points()
        return points3d(frame.points_xyz[point_index], class_ids=seg_cls, radii=[SEGMENT_RADIUS_M])

    def log(self, result: FrameResult, records: SvmRecords | None) -> None:
        """The frame's records (None: empty batches, the frame has none)."""
        self._log_clusters(records)
        self._log_learning(records, result.frame.index)

    def _log_clusters(self, records: SvmRecords | None) -> None:
        """Boxes in the sensor frame (where the size filter judged them)."""
        rec = self.rec
        m = len(records.clusters) if records is not None else 0
        if records is None or m == 0:
            rec.log("world/sensor/clusters", no_boxes(), _cluster_values(None, 0))
            rec.log("votes", markdown("no clusters this frame"))
            return
        clusters = records.clusters
        info = _ClusterInfo.of(records)
        cls = _cluster_classes(info)
        labels = _cluster_labels(info, cls)
        # In 3D only the human-size clusters are labelled: the many small and large rejects
        # (wall pieces, furniture) would bury them; their numbers are in the table and values.
        shown = [label if c != CLUSTER_NOT_HUMAN_SIZE else "" for label, c in zip(labels, cls.tolist())]
        rec.log("world/sensor/clusters",
                boxes3d(centers=(clusters.mins + clusters.maxs) / 2, sizes=clusters.extents_m, class_ids=cls, labels=shown,
                        radii=np.where(cls == CLUSTER_NOT_HUMAN_SIZE, np.float32(0.004), np.float32(0.012)),
                        fill_mode=WIRE),
                _cluster_values(info, m))
        rec.log("votes", markdown(_clusters_table(info, labels, records.decisions)))

    def _log_learning(self, records: SvmRecords | None, index: int) -> None:
        """Expert decisions, samples so far, retrainings."""
        rec = self.rec
        step = records.learning if records is not None else None
        decisions = tuple(step.decisions) if step is not None else ()
        rec.log("learning/decisions", _decision_values(decisions))
        if records is None or step is None:
            return  # no learning step on this frame (no floor yet): the series just have no point
        counts = self._samples
        trained = bool(getattr(records.decisions, "trained", False))
        counts.update(step, trained=trained)
        training = step.training
        rec.log("learning/step", any_values(
            accepted=pa.array([sum(d.accepted for d in decisions)], pa.int32()), dropped=pa.array([step.dropped], pa.int32()),
            expired=pa.array([step.expired], pa.int32()),
            training=pa.array([training.index if training is not None else -1], pa.int32()),
            training_set_samples=pa.array([training.total_samples if training is not None else 0], pa.int32()),
            trainings_done=pa.array([counts.trainings], pa.int32()), trained=pa.array([trained], pa.bool_()),
            threshold=nullable(np.array([getattr(records.decisions, "threshold", np.nan)], np.float32), 1)))
        # Colours of the cluster classes: positives as "person", negatives as "not a person".
        series = self.series
        series.line("learning/samples/total", float(counts.positives + counts.negatives), color=(90, 160, 255))
        series.line("learning/samples/positives", float(counts.positives), color=(60, 230, 110))
        series.line("learning/samples/negatives", float(counts.negatives), color=(235, 70, 60))
        series.line("learning/trainings", float(counts.trainings), color=(200, 200, 200))
        if training is not None:  # a marker on the samples line: click it to go to the retraining
            series.marker("learning/samples/retrained", float(counts.positives + counts.negatives),
                          rr.SeriesPoints(names="retrained", markers="diamond", marker_sizes=6.0, colors=[(255, 225, 40)]))
        for d in decisions:
            word = "a person" if d.label == 1 else "not a person"
            rec.log("learning/log", rr.TextLog(
                f"frame {index}: {_EXPERT_NAME.get(d.expert, d.expert)}: track T{d.track_id} is {word}: "
                f"{d.count} cluster(s) relabelled, {d.accepted} taken as samples", level=rr.TextLogLevel.DEBUG))
        if step.dropped or step.expired:
            rec.log("learning/log", rr.TextLog(
                f"frame {index}: {step.dropped} sample(s) refused (the training's quota is full), "
                f"{step.expired} whose features were no longer kept", level=rr.TextLogLevel.DEBUG))
        if training is not None:
            t = training
            rec.log("learning/log", rr.TextLog(
                f"frame {index}: retrained the classifier (training {t.index}) on {t.total_samples} samples "
                f"({t.total_positives} person, {t.total_negatives} not): +{t.positives_added} / -{t.negatives_added} "
                f"since the last (P-expert {t.p_expert_added}, N-expert {t.n_expert_added}, other {t.other_added})",
                level=rr.TextLogLevel.INFO))


@dataclass(frozen=True, slots=True)
class _ClusterInfo:
    """Every per-cluster number a user needs to see why a cluster was (not) a person."""

    m: int
    probability: np.ndarray  # float32, NaN = not classified
    classified_person: np.ndarray  # bool, P >= threshold
    person: np.ndarray  # bool, final: on a track reported as a person
    human_size: np.ndarray
    n_points: np.ndarray  # int32
    extents_m: np.ndarray  # float32 (C, 3)
    range_m: np.ndarray  # float32, sensor to centroid
    ring: np.ndarray  # int32
    ring_tolerance_m: np.ndarray  # float32
    track_id: np.ndarray  # int32, -1 none
    gate_distance: np.ndarray  # float32, NaN none

    @classmethod
    def of(cls, records: SvmRecords) -> _ClusterInfo:
        c, decisions, assoc = records.clusters, records.decisions, records.association
        m = len(c)
        nan = np.full(m, np.nan, np.float32)
        probability = decisions.probability if decisions is not None and len(decisions) == m else nan
        classified = decisions.person if decisions is not None and len(decisions) == m else np.zeros(m, bool)
        ok = assoc is not None and len(assoc) == m
        tol = np.asarray(c.ring_tolerance_m, np.float32)
        ring = c.ring.astype(np.int32)
        return cls(
            m=m, probability=np.asarray(probability, np.float32), classified_person=np.asarray(classified, bool),
            person=assoc.person if ok else np.zeros(m, bool), human_size=c.human_size,
            n_points=np.diff(c.offsets).astype(np.int32), extents_m=c.extents_m.astype(np.float32),
            range_m=np.linalg.norm(c.centers, axis=1).astype(np.float32), ring=ring,
            ring_tolerance_m=tol[np.clip(ring, 0, max(tol.size - 1, 0))] if tol.size else nan,
            track_id=assoc.track_id if ok else np.full(m, -1, np.int32),
            gate_distance=assoc.gate_distance if ok else nan,
        )


def _cluster_classes(info: _ClusterInfo) -> np.ndarray:
    """uint16 (C,) class id of each cluster: not human size / unclassified / not a person /
    a person / a person by its track."""
    cls = np.full(info.m, CLUSTER_NOT_PERSON, np.uint16)
    cls[info.human_size & np.isnan(info.probability)] = CLUSTER_UNCLASSIFIED
    cls[info.classified_person] = CLUSTER_PERSON
    cls[info.person & ~info.classified_person] = CLUSTER_ON_PERSON_TRACK
    cls[~info.human_size] = CLUSTER_NOT_HUMAN_SIZE
    return cls


def _cluster_labels(info: _ClusterInfo, cls: np.ndarray) -> list[str]:
    """'#5 person T1 P=0.62' / '#6 not a person P=0.31' / '#0 not human size 2.4x0.3x1.9 m' per cluster."""
    out = []
    for i in range(info.m):
        c = int(cls[i])
        tid = f" T{info.track_id[i]}" if info.track_id[i] >= 0 else ""
        p = f" P={info.probability[i]:.2f}" if np.isfinite(info.probability[i]) else ""
        if c == CLUSTER_NOT_HUMAN_SIZE:
            x, y, z = info.extents_m[i].tolist()
            out.append(f"#{i} not human size {x:.1f}x{y:.1f}x{z:.1f} m")
        elif c == CLUSTER_UNCLASSIFIED:
            out.append(f"#{i} not classified{tid}")
        elif c == CLUSTER_PERSON:
            out.append(f"#{i} person{tid}{p}")
        elif c == CLUSTER_ON_PERSON_TRACK:
            out.append(f"#{i} person by track{tid}{p}")
        else:
            out.append(f"#{i} not a person{tid}{p}")
    return out


def _cluster_values(info: _ClusterInfo | None, m: int) -> Batches:
    """The numbers behind each cluster's decision, one value per cluster (box instance)."""
    def a(name: str, dtype: pa.DataType = F32) -> pa.Array:
        return arr(getattr(info, name) if info is not None else None, m, dtype)

    ext = info.extents_m if info is not None else np.zeros((m, 3), np.float32)
    return any_values(
        cluster=pa.array(np.arange(m, dtype=np.int32)),
        person=a("person", pa.bool_()),
        classified_person=a("classified_person", pa.bool_()),
        probability=nullable(info.probability if info is not None else None, m),
        human_size=a("human_size", pa.bool_()),
        n_points=a("n_points", pa.int32()),
        extent_x_m=arr(ext[:, 0], m), extent_y_m=arr(ext[:, 1], m), extent_z_m=arr(ext[:, 2], m),
        range_m=a("range_m"),
        ring=a("ring", pa.int32()),
        ring_tolerance_m=nullable(info.ring_tolerance_m if info is not None else None, m),
        track_id=a("track_id", pa.int32()),
        gate_distance=nullable(info.gate_distance if info is not None else None, m),
    )


def _clusters_table(info: _ClusterInfo, labels: list[str], decisions: Any) -> str:
    """Markdown table of this frame's clusters and the numbers behind their decisions."""
    threshold = getattr(decisions, "threshold", None)
    trained = getattr(decisions, "trained", None)
    head = (f"P(person) threshold {threshold:.2f}; classifier {'trained' if trained else 'not trained yet'}"
            if threshold is not None else "no classifier output this frame")
    rows = [head, "", "| cluster | P(person) | size x / y / z m | points | range m | ring (tol m) | track | gate |",
            "|---|---|---|---|---|---|---|---|"]
    for i, label in enumerate(labels):
        p = f"{info.probability[i]:.3f}" if np.isfinite(info.probability[i]) else "-"
        x, y, z = info.extents_m[i].tolist()
        tid = f"T{info.track_id[i]}" if info.track_id[i] >= 0 else "-"
        gate = f"{info.gate_distance[i]:.2f}" if np.isfinite(info.gate_distance[i]) else "-"
        rows.append(f"| {label} | {p} | {x:.2f} / {y:.2f} / {z:.2f} | {info.n_points[i]} | {info.range_m[i]:.1f} "
                    f"| {info.ring[i]} ({info.ring_tolerance_m[i]:.1f}) | {tid} | {gate} |")
    return "\n".join(rows)


def _decision_values(decisions: tuple[Any, ...]) -> Batches:
    """The experts' verdicts of one step, one instance per (track, expert)."""
    n = len(decisions)
    return any_values(
        track_id=pa.array([d.track_id for d in decisions], pa.int32()),
        expert=pa.array([d.expert for d in decisions], pa.string()),
        label=pa.array([d.label for d in decisions], pa.int8()),
        count=pa.array([d.count for d in decisions], pa.int32()),
        accepted=pa.array([d.accepted for d in decisions], pa.int32()),
        stamp_ns=pa.array([d.stamp_ns for d in decisions] if n else [], pa.int64()),
    )


class _SampleCounts:
    """Running counts over the frames' learning steps: the samples the experts gave so far
    (person from the P-expert, not from the N-expert; only those the learner took) and the
    trainings done.

    The expert samples, not the whole training set: the steps do not hold the samples that
    came before them (the seed, or a loaded model's), so a training set count would be wrong
    until the first retraining. Each retraining's full set is in its log line and in
    `learning/step`. Trainings done: the last training's index + 1, at least 1 once the
    classifier judges as trained (the seed training happens before the first step).
    """

    def __init__(self) -> None:
        self.positives = 0
        self.negatives = 0
        self.trainings = 0

    def update(self, step: Any, *, trained: bool) -> None:
        for d in step.decisions:
            if d.label == 1:
                self.positives += int(d.accepted)
            else:
                self.negatives += int(d.accepted)
        t = step.training
        if t is not None:
            self.trainings = max(self.trainings, int(t.index) + 1)
        elif trained:
            self.trainings = max(self.trainings, 1)
