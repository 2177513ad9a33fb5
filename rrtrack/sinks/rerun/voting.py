"""The Rerun view of voting records (`VotingRecords`: the voting and hybrid methods).

====================================  ============================================================
``world/sensor/points``               (class ids, by the plumbing) background / foreground / in
                                      ROI / in an object / on a person
``world/sensor/segments``             Points3D, the points of each object, coloured by object
``world/rois/motion``                 Boxes3D, foreground clusters
``world/rois/predicted``              Boxes3D, the tracker's gates for this frame
``world/voxels``                      Points3D at voxel centroids, coloured by PCA normal
``world/objects``                     Boxes3D coloured by final label, labelled
                                      "#3 person T2 2:1 (shape yes, normals yes, shade -)", plus
                                      AnyValues with every number behind the votes and the
                                      track's pairing cost with its terms (`pair_*`, metres),
                                      per instance: the selection panel shows the clicked
                                      object's numbers
``world/votes/{shape,normals,shade}`` Boxes3D, one small cube per object stacked above its box and
                                      coloured by that classifier's vote, plus AnyValues with the
                                      numbers that classifier used (and the shape model's reason)
``votes``                             TextDocument, a markdown table of this frame's votes and
                                      why a track took each object ("0.12 = d 0.02 + h 0.01 +
                                      w 0.09": distance, height, width, points, intensity)
====================================  ============================================================

Everything here is in the floor frame (`world`), where the voting stages work.

Voxels are points, not boxes: a voxel is a statistic (centroid and normal), and thousands of
wireframe boxes while the background is learned would hide the scan; a point per voxel is one
position, colour and radius, and draws as one sprite.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from rrtrack.sinks.rerun.common import (
    F32,
    OBJECT_BACKGROUND,
    OBJECT_KEPT,
    OBJECT_PERSON,
    PALETTE,
    ROI_MOTION,
    ROI_PREDICTED,
    SEGMENT_RADIUS_M,
    VOTE_ABSTAIN,
    VOTE_BACKGROUND,
    VOTE_PERSON,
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
from rrtrack.types import Frame, FrameResult, VotingRecords

VOTES = ("shape", "normals", "shade")
# Vote value (-1 abstain, 0 background, 1 person) + 1 -> class id / word.
_VOTE_CLASS = np.array([VOTE_ABSTAIN, VOTE_BACKGROUND, VOTE_PERSON], np.uint16)
_VOTE_WORD = ("-", "no", "yes")
_VOTE_MARKER_M = 0.14  # edge of the vote cubes stacked above each object
# Per-vote numbers (Votes attribute names) logged with each classifier's markers.
_VOTE_NUMBERS = {
    "shape": ("top_m", "bottom_m", "height_m", "window_top_m", "window_bottom_m", "chopped_top", "chopped_bottom"),
    "normals": ("wall_share", "flat_share", "box_share", "thickness_m"),
    "shade": ("hidden_side_share", "hidden_below_share", "completed_bottom_m"),
}


class VotingView:
    """Logs voting records: ROIs, voxels, objects and their votes.

    Args:
        rec: the recording stream.
        series: the sink's time series (unused: the voting records have none of their own).
    """

    kind = "voting"
    layout = None  # the sink's default layout is this view's

    def __init__(self, rec: rr.RecordingStream, series: Series) -> None:
        self.rec = rec

    def membership(self, records: VotingRecords) -> Membership:
        return Membership(records.foreground, records.roi_index, records.objects.point_object, _person(records))

    def segments(self, frame: Frame, records: VotingRecords, point_index: np.ndarray, point_object: np.ndarray) -> Batches:
        """The points of each object, in the object's palette colour."""
        return points3d(frame.points_xyz[point_index], colors=PALETTE[point_object % len(PALETTE)], radii=[SEGMENT_RADIUS_M])

    def log(self, result: FrameResult, records: VotingRecords | None) -> None:
        """The frame's records (None: empty batches, the frame has none)."""
        self._log_rois(records.rois if records is not None else None)
        self._log_voxels(records.voxels if records is not None else None)
        self._log_objects(records)

    def _log_rois(self, rois: Any) -> None:
        motion = rois.motion if rois is not None else None
        predicted = rois.predicted if rois is not None else None
        for path, boxes, cid in (("world/rois/motion", motion, ROI_MOTION), ("world/rois/predicted", predicted, ROI_PREDICTED)):
            if boxes is None or len(boxes) == 0:
                self.rec.log(path, no_boxes())
            else:
                self.rec.log(path, boxes3d(centers=boxes.centers, sizes=boxes.sizes, class_ids=[cid], radii=[0.008],
                                           fill_mode=WIRE, show_labels=False))

    def _log_voxels(self, voxels: Any) -> None:
        if voxels is None or len(voxels) == 0:
            self.rec.log("world/voxels", no_points())
            return
        colors = (np.abs(voxels.normals) * 255).astype(np.uint8)
        radii = np.clip(0.5 * (voxels.maxs - voxels.mins).max(axis=1), 0.015, 0.1).astype(np.float32)
        self.rec.log("world/voxels", points3d(voxels.centers, colors=colors, radii=radii))

    def _log_objects(self, records: VotingRecords | None) -> None:
        rec = self.rec
        objects = records.objects if records is not None else None
        votes = records.votes if records is not None else None
        assoc = records.association if records is not None else None
        m = len(objects) if objects is not None else 0
        if votes is None or len(votes) != m:
            votes = None
        if m == 0:
            rec.log("world/objects", no_boxes(), _object_values(None, None, None, 0, None))
            for name in VOTES:
                rec.log(f"world/votes/{name}", no_boxes(), _vote_values(name, None, 0))
            rec.log("votes", markdown("no objects this frame"))
            return
        assert records is not None and objects is not None
        person = _person(records)
        kept = assoc.kept_by_track if assoc is not None and len(assoc.kept_by_track) == m else np.zeros(m, bool)
        track_id = assoc.track_id if assoc is not None and len(assoc.track_id) == m else np.full(m, -1, np.int32)
        if person is None:
            person = votes.label if votes is not None else np.zeros(m, bool)
        cls = np.where(kept, OBJECT_KEPT, np.where(person, OBJECT_PERSON, OBJECT_BACKGROUND)).astype(np.uint16)
        labels = _object_labels(m, person, kept, track_id, votes)
        centers, sizes = objects.box_centers, objects.sizes
        rec.log("world/objects", boxes3d(centers=centers, sizes=sizes, class_ids=cls, labels=labels, radii=[0.012],
                                         fill_mode=WIRE),
                _object_values(objects, votes, (person, kept, track_id), m, assoc))
        top = objects.maxs[:, 2]
        for k, name in enumerate(VOTES):
            marker = np.column_stack([centers[:, 0], centers[:, 1], top + (k + 1.0) * 1.4 * _VOTE_MARKER_M]).astype(np.float32)
            vote_cls = _VOTE_CLASS[getattr(votes, name).astype(np.int64) + 1] if votes is not None else np.full(m, VOTE_ABSTAIN, np.uint16)
            rec.log(f"world/votes/{name}", boxes3d(centers=marker, sizes=[(_VOTE_MARKER_M,) * 3], class_ids=vote_cls,
                                                       fill_mode=rr.components.FillMode.Solid, show_labels=False),
                    _vote_values(name, votes, m))
        rec.log("votes", markdown(_votes_table(objects, votes, labels, _pair_terms(assoc, m))))


def _person(records: VotingRecords) -> np.ndarray | None:
    """bool (M,) the final person decision (after the tracker's corrections), None if unknown."""
    objects, assoc, votes = records.objects, records.association, records.votes
    m = len(objects) if objects is not None else 0
    if assoc is not None and len(assoc.person) == m:
        return assoc.person
    if votes is not None and len(votes) == m:
        return votes.label
    return None


def _object_labels(m: int, person: np.ndarray, kept: np.ndarray, track_id: np.ndarray, votes: Any) -> list[str]:
    """'#3 person T2 2:1 (shape yes, normals yes, shade -)' per object."""
    out = []
    if votes is not None:
        v = np.column_stack([votes.shape, votes.normals, votes.shade]).astype(np.int64)
        yes, no = (v == 1).sum(axis=1).tolist(), (v == 0).sum(axis=1).tolist()
        v = (v + 1).tolist()
    for i in range(m):
        word = "person (kept)" if kept[i] else ("person" if person[i] else "background")
        tid = f" T{track_id[i]}" if track_id[i] >= 0 else ""
        if votes is None:
            out.append(f"#{i} {word}{tid}")
            continue
        s, n, h = v[i]
        out.append(f"#{i} {word}{tid} {yes[i]}:{no[i]} (shape {_VOTE_WORD[s]}, normals {_VOTE_WORD[n]}, shade {_VOTE_WORD[h]})")
    return out


# The association's cost terms of each pair (`rrtrack.tracking.tracker.Association`), in metres.
_PAIR_TERMS = ("cost_m", "distance_m", "height_m", "width_m", "density_m", "intensity_m")
_PAIR_WORD = {"distance_m": "d", "height_m": "h", "width_m": "w", "density_m": "n", "intensity_m": "i"}


def _pair_terms(assoc: Any, m: int) -> dict[str, np.ndarray | None]:
    """Each cost term of the track-object pairs (NaN: the object no track took); None where the record has none."""
    out: dict[str, np.ndarray | None] = {}
    for name in _PAIR_TERMS:
        a = getattr(assoc, name) if assoc is not None else None
        out[name] = a if a is not None and len(a) == m else None
    return out


def _pair_text(terms: dict[str, np.ndarray | None], i: int) -> str:
    """'0.23 = d 0.18 + h 0.03 + w 0.02' for object i's pair, '-' for none."""
    cost = terms["cost_m"]
    if cost is None or not np.isfinite(cost[i]):
        return "-"
    parts = [f"{_PAIR_WORD[k]} {float(a[i]):.2f}" for k, a in terms.items()
             if k != "cost_m" and a is not None and np.isfinite(a[i]) and (k == "distance_m" or a[i] > 0)]
    return f"{float(cost[i]):.2f} = " + " + ".join(parts) if parts else f"{float(cost[i]):.2f}"


def _object_values(objects: Any, votes: Any, decision: tuple[np.ndarray, np.ndarray, np.ndarray] | None, m: int,
                   assoc: Any = None) -> Batches:
    """Every number behind each object's votes and its pairing with a track, one value per object (box instance)."""
    def o(name: str, dtype: pa.DataType = F32) -> pa.Array:
        return arr(getattr(objects, name) if objects is not None else None, m, dtype)

    def v(name: str, dtype: pa.DataType = F32) -> pa.Array:
        return arr(getattr(votes, name) if votes is not None else None, m, dtype)

    person, kept, track_id = decision if decision is not None else (None, None, None)
    reasons = list(votes.reasons) if votes is not None else [""] * m
    terms = {f"pair_{name}": nullable(a, m) for name, a in _pair_terms(assoc, m).items()}
    contested = assoc.contested if assoc is not None and assoc.contested is not None and len(assoc.contested) == m else None
    return any_values(
        object=pa.array(np.arange(m, dtype=np.int32)),
        person=arr(person, m, pa.bool_()),
        kept_by_track=arr(kept, m, pa.bool_()),
        track_id=arr(track_id, m, pa.int32()),
        **terms,
        pair_contested=arr(contested, m, pa.bool_()),
        vote_label=v("label", pa.bool_()),
        shape_vote=v("shape", pa.int8()),
        normals_vote=v("normals", pa.int8()),
        shade_vote=v("shade", pa.int8()),
        n_points=o("n_points", pa.int32()),
        n_voxels=o("n_voxels", pa.int32()),
        range_m=o("range_m"),
        major_m=o("major_m"),
        minor_m=o("minor_m"),
        top_m=v("top_m"),
        bottom_m=v("bottom_m"),
        height_m=v("height_m"),
        window_top_m=v("window_top_m"),
        window_bottom_m=v("window_bottom_m"),
        chopped_top=v("chopped_top", pa.bool_()),
        chopped_bottom=v("chopped_bottom", pa.bool_()),
        wall_share=v("wall_share"),
        flat_share=v("flat_share"),
        box_share=v("box_share"),
        thickness_m=v("thickness_m"),
        hidden_side_share=v("hidden_side_share"),
        hidden_below_share=v("hidden_below_share"),
        completed_bottom_m=v("completed_bottom_m"),
        shape_reason=pa.array(reasons, pa.string()),
    )


def _vote_values(name: str, votes: Any, m: int) -> Batches:
    """One classifier's vote per object and the numbers it used."""
    values: dict[str, pa.Array] = {
        "object": pa.array(np.arange(m, dtype=np.int32)),
        "vote": arr(getattr(votes, name) if votes is not None else None, m, pa.int8()),
    }
    for field in _VOTE_NUMBERS[name]:
        dtype = pa.bool_() if field.startswith("chopped") else F32
        values[field] = arr(getattr(votes, field) if votes is not None else None, m, dtype)
    if name == "shape":
        values["reason"] = pa.array(list(votes.reasons) if votes is not None else [""] * m, pa.string())
    return any_values(**values)


def _votes_table(objects: Any, votes: Any, labels: list[str], terms: dict[str, np.ndarray | None]) -> str:
    """Markdown table of this frame's objects, their votes, the numbers behind them, and why a track took each
    (the pair's cost, m: d distance from the prediction, h height, w width, n points for the range, i intensity)."""
    rows = ["| object | top / bottom m | major / minor m | wall / box / flat | thick m | hidden side / below | shape reason "
            "| pair cost m |",
            "|---|---|---|---|---|---|---|---|"]
    for i, label in enumerate(labels):
        if votes is None:
            rows.append(f"| {label} | | | | | | | {_pair_text(terms, i)} |")
            continue
        rows.append(
            f"| {label} | {votes.top_m[i]:.2f} / {votes.bottom_m[i]:.2f} | {objects.major_m[i]:.2f} / {objects.minor_m[i]:.2f} "
            f"| {votes.wall_share[i]:.2f} / {votes.box_share[i]:.2f} / {votes.flat_share[i]:.2f} | {votes.thickness_m[i]:.3f} "
            f"| {votes.hidden_side_share[i]:.2f} / {votes.hidden_below_share[i]:.2f} | {votes.reasons[i] or '-'} "
            f"| {_pair_text(terms, i)} |")
    return "\n".join(rows)
