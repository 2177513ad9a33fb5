"""The MCAP archive format, version 1: what `McapArchiveSink` writes and `rrtrack.replay` reads.

Both sides import this module (as mcap's own `records.py` keeps each record's write and read
side by side), so a topic, a schema name, a stage bit or an array form is defined once.

Each frame is written as the messages below, all stamped with the frame's sensor time
(log time = publish time = `frame.stamp_ns`), then the chunk is closed and the file flushed, so
a run killed at any point leaves a file readable up to its last complete frame.

| topic                    | schema (encoding)                         | holds                                   |
|--------------------------|-------------------------------------------|-----------------------------------------|
| `<input topic>`          | sensor_msgs/msg/PointCloud2 (ros2msg/cdr) | the input cloud + per-point `object`, `stage` |
| `/rrtrack/scene/rois`    | foxglove.SceneUpdate (protobuf)           | motion and predicted ROIs, floor frame  |
| `/rrtrack/scene/objects` | foxglove.SceneUpdate (protobuf)           | objects, coloured by the final decision |
| `/rrtrack/scene/tracks`  | foxglove.SceneUpdate (protobuf)           | tracks: boxes, ids, velocity, trails    |
| `/tf`                    | foxglove.FrameTransform (protobuf)        | floor <- sensor                         |
| `/rrtrack/log`           | foxglove.Log (protobuf)                   | the frame's warnings                    |
| `/rrtrack/rois`          | rrtrack.Rois (json, jsonschema)           | `Rois`, exact                           |
| `/rrtrack/voxels`        | rrtrack.Voxels (json)                     | `Voxels`, exact                         |
| `/rrtrack/objects`       | rrtrack.Objects (json)                    | `Objects` (point_object is in the cloud)|
| `/rrtrack/votes`         | rrtrack.Votes (json)                      | `Votes` with every number and reason    |
| `/rrtrack/association`   | rrtrack.Association (json)                | `Association`                           |
| `/rrtrack/tracks`        | rrtrack.Tracks (json)                     | `Tracks` incl. velocities and trails    |
| `/rrtrack/frame`         | rrtrack.FrameRecord (json)                | learning, floor_from_sensor, stage ms/bytes |

The online-SVM method (`--method svm`, `SvmRecords`) writes its own records instead of the
voting ones (no ROIs, no voxels); their channels are registered on its first frame, so a voting
archive holds none of them:

| topic                          | schema (encoding)                 | holds                                        |
|--------------------------------|-----------------------------------|----------------------------------------------|
| `/rrtrack/clusters`            | rrtrack.Clusters (json)           | `Clusters` (labels are in the cloud, point_index follows from them) |
| `/rrtrack/svm_decisions`       | rrtrack.SvmDecisions (json)       | `SvmDecisions`: P(person) per cluster        |
| `/rrtrack/cluster_association` | rrtrack.ClusterAssociation (json) | `ClusterAssociation`                         |
| `/rrtrack/learning`            | rrtrack.LearnerStep (json)        | `LearnerStep`: expert decisions, retraining  |

Its cluster boxes go to `/rrtrack/scene/objects` in the sensor frame (where the human-size
filter judged them), coloured person / not a person / not human size. The hybrid method's
records are voting records and are archived as such (an archive does not say which of the two
wrote it).

The frame record is written last: it closes the frame. Its `records` says which stage records
the frame has (`FRAME_RECORDS`: the keys, in message order, are the `FrameResult` attribute
names of before the records were typed -- rois, voxels, objects, votes, association, tracks,
and learner for the svm method's learning step: format version 1 is unchanged), and
`membership` how each per-point record is stored (`membership`).

The input cloud keeps its topic, so the archive is a valid input to `rrtrack run` (the two
extra fields are ignored by the reader). The cloud holds what a `Frame` holds -- x y z,
intensity, ring, per-point time as float32 seconds (exact, unlike Ouster's uint32 ns) -- not
every field of the original driver message; organized clouds are stored on their grid, so their
points come back in row-major pixel order (the readers' order).

Per-point membership, not copies of points: `stage` (uint8) is a bit set -- 0 background,
1 (`FOREGROUND`) the background model does not explain it, 2 (`IN_ROI`) it went into
voxelisation, 4 (`ON_PERSON`) it belongs to an object finally judged a person; so 3 is a
foreground point in an ROI and 7 a foreground point on a person (2 and 6 are ROI points the
foreground test did not flag: predicted gates, or the learning scans). `object` (int16) is the
point's object row, -1 for none (for the svm method: its cluster, `Clusters.labels`; its
`IN_ROI` points are `SvmRecords.kept`).

The stage records are JSON (`rrtrack.archive.codec`: arrays readable or packed, exact either
way); per-object tables are readable, per-voxel and per-point arrays packed (`RecordChannel.packed`).

Two kinds of archive (`ARCHIVE_KINDS`, `rrtrack run --archive full|stages`): a *full* archive is
the above; a *stages* archive has every message but the input cloud (metadata `keep_input`
"false", no ros2 profile), the per-point records packed into the frame record's `membership`
(`packed_membership`), and names its source in the metadata (`source_path`, `source_abspath`,
`source_sha256`, `source_format`, `source_topic`, `source_chosen_topic`, `source_sensor`:
`rrtrack.archive.source.Source`), from which `rrtrack.replay` reads the frames back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rrtrack.archive.codec import decode_array, encode_array, pack_array, record_jsonschema
from rrtrack.errors import ConfigError, CorruptInputError
from rrtrack.io.pointcloud2 import CloudBuffer, encode_cloud, structured_dtype
from rrtrack.types import Frame, FrameResult

ARCHIVE_METADATA = "rrtrack.archive"  # name of the MCAP metadata record that marks an archive
FORMAT_VERSION = "1"
FLOOR_FRAME = "floor"
ARCHIVE_KINDS = ("full", "stages")  # with the input clouds, or naming the recording instead


def archive_kind(archive: bool | str | None) -> str | None:
    """"full", "stages" or None (no archive) from `run(archive=...)`: True is "full", False or None none.

    Raises:
        ConfigError: any other value.
    """
    if archive is None or archive is False:
        return None
    if archive is True:
        return "full"
    if archive in ARCHIVE_KINDS:
        return str(archive)
    raise ConfigError("--archive", f"{archive!r} is not an archive kind", "full (with the input clouds) or stages")

# Bits of the per-point `stage` field.
FOREGROUND = 1
IN_ROI = 2
ON_PERSON = 4
STAGE_BITS = f"{FOREGROUND}=foreground {IN_ROI}=in ROI {ON_PERSON}=on a person"  # as the metadata states them
STAGE_FIELD = "stage"
OBJECT_FIELD = "object"

ROIS_TOPIC = "/rrtrack/rois"
VOXELS_TOPIC = "/rrtrack/voxels"
OBJECTS_TOPIC = "/rrtrack/objects"
VOTES_TOPIC = "/rrtrack/votes"
ASSOCIATION_TOPIC = "/rrtrack/association"
TRACKS_TOPIC = "/rrtrack/tracks"
FRAME_TOPIC = "/rrtrack/frame"
SCENE_ROIS_TOPIC = "/rrtrack/scene/rois"
SCENE_OBJECTS_TOPIC = "/rrtrack/scene/objects"
SCENE_TRACKS_TOPIC = "/rrtrack/scene/tracks"
TRANSFORM_TOPIC = "/tf"
LOG_TOPIC = "/rrtrack/log"
CLUSTERS_TOPIC = "/rrtrack/clusters"
SVM_DECISIONS_TOPIC = "/rrtrack/svm_decisions"
CLUSTER_ASSOCIATION_TOPIC = "/rrtrack/cluster_association"
LEARNING_TOPIC = "/rrtrack/learning"


@dataclass(frozen=True, slots=True)
class RecordChannel:
    """Where one stage record is archived and how.

    Attributes:
        field: the record's attribute on `VotingRecords` / `SvmRecords` (`FrameResult` for tracks).
        topic: its json channel.
        schema: the channel's schema name, "rrtrack." + the record's class name.
        packed: array fields stored packed (None: every array field).
        per_point: fields left out of the message: they are per point, in the cloud's `object`
            field or following from it (see `membership`).
    """

    field: str
    topic: str
    schema: str
    packed: frozenset[str] | None = frozenset()
    per_point: frozenset[str] = frozenset()

    @property
    def type_name(self) -> str:
        return self.schema.split(".", 1)[1]


TRACKS = RecordChannel("tracks", TRACKS_TOPIC, "rrtrack.Tracks")
VOTING_CHANNELS = (
    RecordChannel("rois", ROIS_TOPIC, "rrtrack.Rois"),
    RecordChannel("voxels", VOXELS_TOPIC, "rrtrack.Voxels", None),  # per voxel: every array packed
    RecordChannel("objects", OBJECTS_TOPIC, "rrtrack.Objects", frozenset({"voxel_object", "point_object"}),
                  frozenset({"point_object"})),
    RecordChannel("votes", VOTES_TOPIC, "rrtrack.Votes"),
    RecordChannel("association", ASSOCIATION_TOPIC, "rrtrack.Association"),
)
ROIS, VOXELS, OBJECTS, VOTES, ASSOCIATION = VOTING_CHANNELS
SVM_CHANNELS = (
    RecordChannel("clusters", CLUSTERS_TOPIC, "rrtrack.Clusters", frozenset({"labels", "point_index"}),
                  frozenset({"labels", "point_index"})),
    RecordChannel("decisions", SVM_DECISIONS_TOPIC, "rrtrack.SvmDecisions"),
    RecordChannel("association", CLUSTER_ASSOCIATION_TOPIC, "rrtrack.ClusterAssociation"),
    RecordChannel("learning", LEARNING_TOPIC, "rrtrack.LearnerStep"),
)
CLUSTERS, SVM_DECISIONS, CLUSTER_ASSOCIATION, LEARNING = SVM_CHANNELS

# The frame record's `records` keys per records kind, in the order the messages are written,
# and the channel of each (None: the kind has no such record, always listed absent). A frame
# without records (waiting for the floor) lists the voting keys, only tracks present.
FRAME_RECORDS: dict[str, tuple[tuple[str, RecordChannel | None], ...]] = {
    "voting": (("rois", ROIS), ("voxels", VOXELS), ("objects", OBJECTS), ("votes", VOTES),
               ("association", ASSOCIATION), ("tracks", TRACKS)),
    "svm": (("rois", None), ("voxels", None), ("objects", CLUSTERS), ("votes", SVM_DECISIONS),
            ("association", CLUSTER_ASSOCIATION), ("tracks", TRACKS), ("learner", LEARNING)),
}
# The per-point record the cloud's `object` field carries, by kind (its `membership` key too).
POINT_FIELD = {"voting": "point_object", "svm": "labels"}

# Which stage each topic is the output of, for `bytes_per_stage` (voting paper Table 4).
STAGE_OF_TOPIC = {
    ROIS_TOPIC: "roi", SCENE_ROIS_TOPIC: "roi", VOXELS_TOPIC: "voxels", OBJECTS_TOPIC: "segments",
    SCENE_OBJECTS_TOPIC: "segments", VOTES_TOPIC: "classify", ASSOCIATION_TOPIC: "tracker", TRACKS_TOPIC: "tracker",
    SCENE_TRACKS_TOPIC: "tracker", TRANSFORM_TOPIC: "floor", LOG_TOPIC: "log", FRAME_TOPIC: "frame",
    CLUSTERS_TOPIC: "clusters", SVM_DECISIONS_TOPIC: "classify", CLUSTER_ASSOCIATION_TOPIC: "tracker",
    LEARNING_TOPIC: "learning",
}
# The svm method has no segments stage: its cluster boxes are the clusters stage's output.
SVM_STAGE_OF_TOPIC = {**STAGE_OF_TOPIC, SCENE_OBJECTS_TOPIC: "clusters"}


def record_kind(result: FrameResult) -> str | None:
    """"voting" or "svm": the kind of the frame's records; None for a frame without any."""
    return result.records.kind if result.records is not None else None


def frame_records(result: FrameResult) -> list[tuple[str, RecordChannel | None, Any]]:
    """(frame-record key, channel, record or None) of every stage record of a frame, in message order.

    Raises:
        TypeError: a record of a type its channel does not carry (it would not come back on replay).
    """
    records = result.records
    out: list[tuple[str, RecordChannel | None, Any]] = []
    for name, channel in FRAME_RECORDS[record_kind(result) or "voting"]:
        if channel is None:
            out.append((name, None, None))
            continue
        holder = result if channel is TRACKS else records
        record = getattr(holder, channel.field) if holder is not None else None
        if record is not None and type(record).__name__ != channel.type_name:
            raise TypeError(f"cannot archive {channel.field}: {channel.topic} carries {channel.type_name}, "
                            f"not {type(record).__name__}")
        out.append((name, channel, record))
    return out


# -- the frame record ----------------------------------------------------------------------------------

FRAME_SCHEMA = "rrtrack.FrameRecord"


def frame_jsonschema() -> bytes:
    """The JSON schema of the frame record."""
    return record_jsonschema(FRAME_SCHEMA, extra={
        "index": {"type": "integer"}, "stamp_ns": {"type": "integer"}, "frame_id": {"type": "string"},
        "learning": {"type": "boolean"}, "records": {"type": "object", "description": "which stage records this frame has"},
        "membership": {"type": "object", "description": "'cloud': from the cloud's stage/object fields"},
        "floor_from_sensor": {"anyOf": [{"$ref": "#/$defs/array"}, {"type": "null"}]},
        "stages": {"type": "array", "items": {"type": "object", "properties": {
            "name": {"type": "string"}, "ms": {"type": "number"}, "output_bytes": {"type": "integer"}}}},
        "warnings": {"type": "integer", "description": "number of foxglove.Log messages of this frame"},
    })


def encode_frame_record(result: FrameResult, present: dict[str, bool], how: dict[str, Any]) -> dict[str, Any]:
    """The frame record of one frame: which records it has (`present`), how its per-point
    records are stored (`how`), and the rest of the FrameResult.

    `learning` is format version 1's: True for a frame without records (the methods said
    "learning" while they waited for the floor), the background learning of voting records,
    False for svm records.
    """
    frame, ffs = result.frame, result.floor_from_sensor
    learning = True if result.records is None else result.background_learning
    return {
        "index": int(frame.index), "stamp_ns": int(frame.stamp_ns), "frame_id": frame.frame_id, "learning": bool(learning),
        "records": present, "membership": how,
        "floor_from_sensor": None if ffs is None else encode_array(np.asarray(ffs), packed=False),
        "stages": [{"name": s.name, "ms": float(s.ms), "output_bytes": int(s.output_bytes)} for s in result.stages],
        "warnings": len(result.warnings),
    }


# -- per-point membership --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _PointRecords:
    """A frame's per-point records, whatever the method: what the `stage` and `object` fields hold."""

    foreground: np.ndarray | None  # bool (N,): the FOREGROUND bit
    roi_index: np.ndarray  # int32 (K,): the IN_ROI bit
    field: str  # the name of the per-point object record, `POINT_FIELD`
    point_object: np.ndarray | None  # int32 (K,): the `object` field at roi_index
    person: np.ndarray | None  # bool (M,) per object: the ON_PERSON bit of its points
    n_objects: int
    point_index: np.ndarray | None  # svm: `Clusters.point_index`, which follows from the labels


def _point_records(result: FrameResult) -> _PointRecords:
    rec = result.records
    if rec is None:  # format version 1: an empty ROI, no objects
        return _PointRecords(None, np.zeros(0, np.int32), POINT_FIELD["voting"], None, None, 0, None)
    if rec.kind == "svm":
        c = rec.clusters
        return _PointRecords(None, rec.kept, POINT_FIELD["svm"], c.labels, rec.association.person, len(c), c.point_index)
    return _PointRecords(rec.foreground, rec.roi_index, POINT_FIELD["voting"], rec.objects.point_object,
                         rec.association.person, len(rec.objects), None)


def membership(result: FrameResult) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Per-point `stage` bits and `object` ids, and how each per-point record is stored.

    Returns:
        stage uint8 (N,), object int16 (N,), and for `foreground`, `roi_index` and
        `point_object` (svm method: `labels`) either "cloud" (rebuilt from the two fields), None
        (the record was None) or a packed array (it cannot be rebuilt from the fields: e.g. an
        unsorted roi_index); for the svm method also `point_index`: "labels" (rebuilt from
        them) or a packed array.
    """
    p = _point_records(result)
    n = len(result.frame)
    stage = np.zeros(n, np.uint8)
    obj = np.full(n, -1, np.int16)
    how: dict[str, Any] = {"foreground": None, "roi_index": None, p.field: None}
    fg = p.foreground
    if fg is not None:
        if fg.dtype == np.bool_ and fg.shape == (n,):
            stage[fg] |= FOREGROUND
            how["foreground"] = "cloud"
        else:
            how["foreground"] = pack_array(fg)
    roi = p.roi_index
    roi_in_cloud = (roi.dtype == np.int32 and roi.ndim == 1
                    and (roi.size == 0 or (int(roi[0]) >= 0 and int(roi[-1]) < n and bool(np.all(roi[1:] > roi[:-1])))))
    if roi_in_cloud:
        stage[roi] |= IN_ROI
        how["roi_index"] = "cloud"
    else:
        how["roi_index"] = pack_array(roi)
    po = p.point_object
    if isinstance(po, np.ndarray):
        if (roi_in_cloud and po.dtype == np.int32 and po.shape == roi.shape
                and (po.size == 0 or (int(po.min()) >= -1 and int(po.max()) <= np.iinfo(np.int16).max))):
            obj[roi] = po
            how[p.field] = "cloud"
            person = p.person
            if isinstance(person, np.ndarray) and person.shape == (p.n_objects,):
                on = po >= 0
                stage[roi[on][person[po[on]]]] |= ON_PERSON
        else:
            how[p.field] = pack_array(po)
    if p.point_index is not None:
        how["point_index"] = _point_index_how(p.point_index, po)
    return stage, obj, how


def packed_membership(result: FrameResult) -> dict[str, Any]:
    """The per-point records packed into the frame record, for an archive without the cloud.

    `roi_index` (svm: `kept`, most of the cloud) goes as a bit per point (`{"index_mask": ...}`)
    when it is an ascending int32 index into the frame and that is smaller than the packed
    indices: 4 kB per OS1-32 frame instead of 55 kB compressed, measured on simulated case 4.
    """
    p = _point_records(result)
    how = {"foreground": None if p.foreground is None else pack_array(p.foreground),
           "roi_index": _pack_index(p.roi_index, len(result.frame)),
           p.field: None if p.point_object is None else pack_array(p.point_object)}
    if p.point_index is not None:
        how["point_index"] = _point_index_how(p.point_index, p.point_object)
    return how


def _pack_index(index: np.ndarray, n: int) -> dict[str, Any]:
    """An index array packed, or as the mask of the points it selects when it is ascending int32
    within [0, n) and the mask is smaller (`_unpack_index` restores either exactly)."""
    packed = pack_array(index)
    ascending = (index.dtype == np.int32 and index.ndim == 1 and index.size > 0 and int(index[0]) >= 0
                 and int(index[-1]) < n and bool(np.all(index[1:] > index[:-1])))
    if not ascending or (n + 7) // 8 >= index.size * _narrowest_itemsize(packed):
        return packed
    mask = np.zeros(n, bool)
    mask[index] = True
    return {"index_mask": pack_array(mask), "dtype": "int32"}


def _narrowest_itemsize(packed: dict[str, Any]) -> int:
    return np.dtype(packed["stored"]).itemsize if packed["stored"] != "bits" else 1


def _unpack_index(v: dict[str, Any]) -> np.ndarray:
    if "index_mask" in v:
        return np.flatnonzero(decode_array(v["index_mask"])).astype(v["dtype"])
    return decode_array(v)


def derived_point_index(labels: np.ndarray) -> np.ndarray:
    """int32 `Clusters.point_index` as it follows from `labels`: members cluster by cluster,
    ascending within one."""
    idx = np.flatnonzero(labels >= 0)
    return idx[np.argsort(labels[idx], kind="stable")].astype(np.int32)


def _point_index_how(point_index: np.ndarray, labels: np.ndarray) -> Any:
    """"labels" when `Clusters.point_index` follows from the labels (always, for `cluster()`),
    else the packed array."""
    if point_index.dtype == np.int32 and np.array_equal(point_index, derived_point_index(labels)):
        return "labels"
    return pack_array(point_index)


def cloud_with_membership(frame: Frame, stage: np.ndarray, obj: np.ndarray) -> CloudBuffer:
    """The frame as a PointCloud2 buffer plus int16 `object` and uint8 `stage` per point.

    Fields x y z [intensity] [ring] [time], then `object` and `stage`: `encode_cloud`'s layout,
    except that per-point time is float32 seconds (`time`) for organized clouds too. Ouster's
    uint32 ns `t` does not decode back bit for bit (float32(t) * 1e-9 rounds twice: 17 % of
    OS1-32 points came back one ulp off), and the archive must give the reader the very same
    Frame. Organized clouds keep their full grid; pixels without a return are zero, object -1.
    """
    return encode_cloud(frame, extra=((OBJECT_FIELD, "i2", obj, -1), (STAGE_FIELD, "u1", stage, 0)), time_as_seconds=True)


def point_fields(cloud: Any, frame: Frame, *, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The `stage` and `object` values of the frame's points (no-return pixels skipped, as decode does).

    Raises:
        CorruptInputError: the cloud lacks the two fields, or has padded rows.
    """
    dtype = structured_dtype(cloud.fields, cloud.point_step, bigendian=cloud.is_bigendian, where=where)
    if STAGE_FIELD not in dtype.names or OBJECT_FIELD not in dtype.names:
        raise CorruptInputError(where, f"the cloud has no {STAGE_FIELD}/{OBJECT_FIELD} fields")
    if cloud.row_step != cloud.width * cloud.point_step:
        raise CorruptInputError(where, "padded cloud rows: not written by rrtrack")
    points = np.frombuffer(cloud.data, np.uint8).view(dtype)
    if frame.is_organized:
        idx: Any = frame.row.astype(np.int64) * cloud.width + frame.col.astype(np.int64)
    else:  # decode drops no-return points: the same rule here
        xyz = np.stack([points[c].astype(np.float32) for c in "xyz"], axis=1)
        with np.errstate(invalid="ignore", over="ignore"):
            r2 = np.einsum("ij,ij->i", xyz, xyz)
        valid = np.isfinite(r2) & (r2 > 0.0)
        idx = slice(None) if valid.all() else np.flatnonzero(valid)
    return np.asarray(points[STAGE_FIELD][idx], np.uint8), np.asarray(points[OBJECT_FIELD][idx], np.int16)


@dataclass(frozen=True, slots=True)
class PointRecords:
    """The per-point records a frame record's `membership` restores.

    Attributes:
        foreground: bool (N,) or None.
        roi_index: int32 (K,) or None (voting `roi_index`, svm `kept`).
        objects: the per-point fields of the objects / clusters record, to pass to its class:
            {"point_object": ...} or {"labels": ..., "point_index": ...}.
    """

    foreground: np.ndarray | None
    roi_index: np.ndarray | None
    objects: dict[str, np.ndarray | None]


def decode_membership(how: dict[str, Any], kind: str, stage: np.ndarray | None, obj: np.ndarray | None, *,
                      where: str) -> PointRecords:
    """Inverse of `membership` / `packed_membership`, from the cloud's `stage` and `object` fields
    (None for an archive without the cloud: every per-point record is then packed).

    Raises:
        CorruptInputError: object ids in the cloud without the ROI membership, or clusters without
            their labels / point_index.
    """

    def per_point(name: str, from_cloud: Any) -> np.ndarray | None:
        v = how.get(name)
        if v is None:
            return None
        return from_cloud() if v == "cloud" else _unpack_index(v)

    foreground = per_point("foreground", lambda: (stage & FOREGROUND) != 0)
    roi_index = per_point("roi_index", lambda: np.flatnonzero(stage & IN_ROI).astype(np.int32))
    field = POINT_FIELD[kind]
    if how.get(field) == "cloud" and roi_index is None:
        raise CorruptInputError(where, "object ids are in the cloud but the ROI membership is not")
    objects: dict[str, np.ndarray | None] = {field: per_point(field, lambda: obj[roi_index].astype(np.int32))}
    if kind == "svm":  # Clusters: point_index follows from the labels
        rule, labels = how.get("point_index"), objects[field]
        if rule is None or labels is None:
            raise CorruptInputError(where, "clusters without their per-point labels / point_index")
        objects["point_index"] = derived_point_index(labels) if rule == "labels" else decode_array(rule)
    return PointRecords(foreground, roi_index, objects)
