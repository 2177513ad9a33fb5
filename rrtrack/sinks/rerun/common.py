"""What the Rerun sink's views share: class ids and colours, typed arrow columns, empty batches, series."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

# -- class ids (one annotation context at `world`) ------------------------------------------------
BACKGROUND, FOREGROUND, IN_ROI, IN_OBJECT, ON_PERSON = 0, 1, 2, 3, 4
ROI_MOTION, ROI_PREDICTED = 10, 11
OBJECT_BACKGROUND, OBJECT_PERSON, OBJECT_KEPT = 20, 21, 22
VOTE_BACKGROUND, VOTE_PERSON, VOTE_ABSTAIN = 30, 31, 32
TRACK = 40
# Clusters of the online-SVM method, by what became of them.
CLUSTER_NOT_HUMAN_SIZE, CLUSTER_UNCLASSIFIED, CLUSTER_NOT_PERSON, CLUSTER_PERSON, CLUSTER_ON_PERSON_TRACK = 50, 51, 52, 53, 54

CLASSES: tuple[tuple[int, str, tuple[int, int, int]], ...] = (
    (BACKGROUND, "background", (105, 110, 120)),
    (FOREGROUND, "foreground", (235, 200, 70)),
    (IN_ROI, "in ROI", (255, 140, 40)),
    (IN_OBJECT, "in an object", (90, 160, 255)),
    (ON_PERSON, "on a person", (60, 230, 110)),
    (ROI_MOTION, "motion ROI", (255, 140, 40)),
    (ROI_PREDICTED, "predicted ROI", (190, 110, 255)),
    (OBJECT_BACKGROUND, "object: background", (170, 175, 190)),
    (OBJECT_PERSON, "object: person", (60, 230, 110)),
    (OBJECT_KEPT, "object: person kept by its track", (255, 225, 40)),
    (VOTE_BACKGROUND, "vote: background", (235, 70, 60)),
    (VOTE_PERSON, "vote: person", (60, 230, 110)),
    (VOTE_ABSTAIN, "vote: abstain", (150, 150, 150)),
    (TRACK, "track", (0, 200, 255)),
    (CLUSTER_NOT_HUMAN_SIZE, "cluster: not human size", (125, 130, 150)),
    (CLUSTER_UNCLASSIFIED, "cluster: human size, not classified (untrained)", (200, 170, 255)),
    (CLUSTER_NOT_PERSON, "cluster: classified not a person", (235, 70, 60)),
    (CLUSTER_PERSON, "cluster: classified a person", (60, 230, 110)),
    (CLUSTER_ON_PERSON_TRACK, "cluster: person by its track (own P below threshold)", (255, 225, 40)),
)

# Distinct colours for objects and tracks (tab20-like), indexed by object row / track id.
PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
    (227, 119, 194), (188, 189, 34), (23, 190, 207), (174, 199, 232), (255, 187, 120), (152, 223, 138),
    (255, 152, 150), (197, 176, 213), (196, 156, 148), (247, 182, 210), (219, 219, 141), (158, 218, 229),
], np.uint8)

F32 = pa.float32()
Z3 = np.zeros((0, 3), np.float32)
SEGMENT_RADIUS_M = 0.025  # the points of each object / cluster, over the raw scan's 0.012
# ROIs and objects as bare edges, so the points inside stay visible; tracks lightly filled.
WIRE = rr.components.FillMode.MajorWireframe
VEILED = rr.components.FillMode.TransparentFillMajorWireframe


@dataclass(frozen=True, slots=True)
class Membership:
    """What became of a frame's points under one method's records (the scan's class ids).

    Attributes:
        foreground: bool (N,) or None: points the background model does not explain.
        roi_index: int32 (K,) the points the method examined (ROIs; the svm method's height band).
        point_object: int32 (K,) or None: the object / cluster of each of those points, -1 for none.
        person: bool (M,) or None: the final person decision of each object / cluster.
    """

    foreground: np.ndarray | None
    roi_index: np.ndarray
    point_object: np.ndarray | None
    person: np.ndarray | None


class Batches:
    """One entity's component batches as an archetype's constructor makes them, without its machinery.

    `rr.Boxes3D(...)` and the like spend most of their time in the SDK's per-field plumbing (attrs
    converters, a context manager and a protocol check per component: ~0.4 ms a box batch, ~1 ms an
    `AnyValues` of 28 values, some 3 ms a frame of the .rrd writer's); the arrays themselves are
    the SDK's own conversions (`_native_to_pa_array` of each component's batch class), in the
    archetype's field order under the archetype's descriptors, so the rows are the same
    (tests/test_rerun_batches.py compares every builder with its archetype). Logged like an
    archetype (`RecordingStream.log`, `Rows.log`).
    """

    __slots__ = ("row",)

    def __init__(self, row: tuple[tuple[Any, pa.Array], ...]) -> None:
        self.row = row  # (ComponentDescriptor, array) in the archetype's order

    def as_component_batches(self) -> list[rr.DescribedComponentBatch]:
        return [rr.DescribedComponentBatch(_Values(a), d) for d, a in self.row]


_FIELDS: dict[type, tuple[tuple[str, Any, Any], ...]] = {}


def _fields(archetype: type) -> tuple[tuple[str, Any, Any], ...]:
    """(field, descriptor, batch class) of each component of an archetype, in its order (`as_component_batches`)."""
    spec = _FIELDS.get(archetype)
    if spec is None:
        import attrs

        spec = _FIELDS[archetype] = tuple(
            (f.name, rr.ComponentDescriptor(f"{archetype.archetype_short_name()}:{f.name}",
                                            component_type=f.converter.__self__._COMPONENT_TYPE,
                                            archetype=archetype.archetype()),
             f.converter.__self__)
            for f in attrs.fields(archetype) if "component" in f.metadata)
    return spec


def batches(archetype: type, **values: Any) -> Batches:
    """What `archetype(**values)` logs (its fields by name; only those its own constructor passes through as given)."""
    row = []
    for name, descriptor, batch in _fields(archetype):
        value = values.pop(name, None)
        if value is None:
            continue
        row.append((descriptor, _array(batch, value)))
    if values:
        raise TypeError(f"{archetype.__name__} has no components {sorted(values)}")
    return Batches(tuple(row))


_CONSTANTS: dict[tuple[Any, Any], pa.Array] = {}


def _array(batch: Any, value: Any) -> pa.Array:
    """`batch(value).as_arrow_array()`: the component batch class's own conversion, but for two shortcuts that give its
    very array -- a float32 (N, 3) array as the vectors' list array (the conversion's own last step), and a constant
    (a few numbers, an enum value) converted once."""
    dtype = batch._ARROW_DATATYPE
    if isinstance(value, pa.Array) and value.type == dtype:
        return value
    if type(value) is np.ndarray:
        if dtype == _VEC3 and value.dtype == np.float32 and value.ndim == 2 and value.shape[1] == 3:
            return pa.FixedSizeListArray.from_arrays(np.ascontiguousarray(value).reshape(-1), type=dtype)
        return batch._native_to_pa_array(value, dtype)
    key = _constant_key(value)
    if key is None:
        return batch._native_to_pa_array(value, dtype)
    key = (batch, key)
    array = _CONSTANTS.get(key)
    if array is None:
        array = _CONSTANTS[key] = batch._native_to_pa_array(value, dtype)
    return array


_VEC3 = pa.list_(pa.field("item", pa.float32(), nullable=False), 3)


def _constant_key(value: Any) -> Any:
    """A key for a constant component value (a list or tuple of a few numbers, or of tuples of them; an enum
    member; a bool), None for anything else."""
    if isinstance(value, (bool, enum.Enum)):
        return (type(value), value)
    if type(value) in (list, tuple) and len(value) <= 4:
        items = []
        for v in value:
            if type(v) in (int, float):
                items.append((type(v), v))
            elif type(v) is tuple and len(v) <= 4 and all(type(x) in (int, float) for x in v):
                items.append(tuple((type(x), x) for x in v))
            else:
                return None
        return (type(value), tuple(items))
    return None


def points3d(positions: Any, **values: Any) -> Batches:
    """`rr.Points3D(positions, **values)`, built by `batches`."""
    return batches(rr.Points3D, positions=positions, **values)


def boxes3d(*, sizes: Any = None, **values: Any) -> Batches:
    """`rr.Boxes3D(sizes=..., **values)`: half sizes as its constructor makes them (float32 / 2)."""
    if sizes is not None:
        values["half_sizes"] = np.asarray(sizes, dtype=np.float32) / 2.0
    return batches(rr.Boxes3D, **values)


def arrows3d(**values: Any) -> Batches:
    return batches(rr.Arrows3D, **values)


def line_strips3d(strips: Any, **values: Any) -> Batches:
    return batches(rr.LineStrips3D, strips=strips, **values)


def any_values(**values: pa.Array) -> Batches:
    """`rr.AnyValues(**values)` of arrow arrays: each under a descriptor naming only its component."""
    for a in values.values():
        if not isinstance(a, pa.Array):
            raise TypeError("any_values takes arrow arrays")
    return Batches(tuple((_any_descriptor(name), a) for name, a in values.items()))


_ANY: dict[str, Any] = {}


def _any_descriptor(name: str) -> Any:
    d = _ANY.get(name)
    if d is None:
        d = _ANY[name] = rr.ComponentDescriptor(component=name)
    return d


# Empty batches set only the instance-defining components. Not `from_fields(clear_unset=True)`:
# that also logs an empty `colors`, which the viewer (0.41) keeps on later frames and then
# ignores the class ids' annotation colours (seen: motion ROIs drawn in the entity's
# fallback colour). With zero instances, the other components have nothing to apply to.
_NO_BOXES: Batches | None = None
_NO_POINTS: Batches | None = None


def no_boxes() -> Batches:
    global _NO_BOXES
    if _NO_BOXES is None:  # arrow arrays are immutable: one for every frame
        _NO_BOXES = boxes3d(centers=Z3, half_sizes=Z3)
    return _NO_BOXES


def no_points() -> Batches:
    global _NO_POINTS
    if _NO_POINTS is None:
        _NO_POINTS = points3d(Z3)
    return _NO_POINTS


def arr(a: np.ndarray | None, m: int, dtype: pa.DataType = F32) -> pa.Array:
    """A typed arrow array (typed even when empty, so the component keeps one type); zeros for None."""
    np_type = _NUMPY_TYPE.get(dtype)
    if np_type is None:
        np_type = _NUMPY_TYPE[dtype] = dtype.to_pandas_dtype()
    if a is None:
        return pa.array(np.zeros(m, np_type), dtype)
    return pa.array(np.asarray(a, np_type), dtype)


_NUMPY_TYPE: dict[pa.DataType, Any] = {}


def nullable(a: np.ndarray | None, m: int) -> pa.Array:
    """float32 values with NaN as null ("none": not classified, no gate). Null rather than NaN
    also keeps two records of the same results equal (`rerun rrd compare` finds NaN != NaN)."""
    if a is None:
        return pa.array(np.zeros(m, np.float32), F32)
    v = np.asarray(a, np.float32)
    nan = np.isnan(v)
    # Zero under the nulls: the comparison looks at the value buffer too.
    return pa.array(np.where(nan, np.float32(0), v), F32, mask=nan)


def markdown(text: str) -> rr.TextDocument:
    return rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN)


class Series:
    """Time series under stable entity paths: a path's style is logged once, static, before its first value.

    Batched (a file-only record), the values of each path are kept and sent as columns every
    `batch_rows` frames and at `flush()`: the same rows on the same timelines as one `log` a value,
    at a fraction of the cost (some 20 series a frame were 40 % of the .rrd writer's time: ~55 us a
    `log` against ~1 us a value here). A live viewer gets each value as it comes.
    """

    def __init__(self, rec: rr.RecordingStream, *, batch_rows: int = 0) -> None:
        self.rec = rec
        self._styled: set[str] = set()
        self._batch_rows = batch_rows
        self._at: tuple[int, int] = (-1, 0)  # the frame and its stamp (ns) the next values belong to
        self._pending: dict[str, tuple[list[int], list[int], list[float]]] = {}
        self._rows = 0

    def at(self, frame: int, stamp_ns: int) -> None:
        """The frame (sequence) and sensor time (ns) of the values that follow: the sink's `set_time`."""
        if self._batch_rows and frame != self._at[0]:
            self._rows += 1
            if self._rows > self._batch_rows:
                self.flush()
                self._rows = 1
        self._at = (frame, stamp_ns)

    def line(self, path: str, value: float, *, color: tuple[int, int, int] | None = None) -> None:
        """One value of a line series named after the path's last part."""
        if path not in self._styled:
            name = path.rsplit("/", 1)[-1]
            self._style(path, rr.SeriesLines(names=name) if color is None else rr.SeriesLines(names=name, colors=[color]))
        self._value(path, value)

    def marker(self, path: str, value: float, style: rr.SeriesPoints) -> None:
        """One value of a series drawn as markers in `style`."""
        if path not in self._styled:
            self._style(path, style)
        self._value(path, value)

    def flush(self) -> None:
        """Send the values kept so far (batched only), path by path in the order first seen."""
        pending, self._pending = self._pending, {}
        for path, (frames, stamps, values) in pending.items():
            self.rec.send_columns(
                path,
                indexes=[rr.TimeColumn("frame", sequence=frames),
                         rr.TimeColumn("sensor_time", timestamp=np.array(stamps, "datetime64[ns]"))],
                columns=rr.Scalars.columns(scalars=np.array(values, np.float64)))

    def _value(self, path: str, value: float) -> None:
        if not self._batch_rows:
            # from_fields logs the same component as Scalars(value) at a third of the cost (measured
            # 60 against 170 us a call).
            self.rec.log(path, rr.Scalars.from_fields(scalars=[value]))
            return
        frames, stamps, values = self._pending.setdefault(path, ([], [], []))
        frames.append(self._at[0])
        stamps.append(self._at[1])
        values.append(value)

    def _style(self, path: str, style: rr.SeriesLines | rr.SeriesPoints) -> None:
        self._styled.add(path)
        self.rec.log(path, style, static=True)


class _Values:
    """An arrow array as a component batch (what `ComponentColumn` partitions)."""

    __slots__ = ("array",)

    def __init__(self, array: pa.Array) -> None:
        self.array = array

    def as_arrow_array(self) -> pa.Array:
        return self.array


class Rows:
    """A recording stream whose per-frame rows are kept and sent as columns (a file-only record).

    `log(path, ...)` takes what `RecordingStream.log` takes; the component batches of each entity
    are kept, and every `max_rows` frames (or `max_bytes` of one entity's arrays) they go out as
    one chunk a run of rows with the same components (`send_columns`): the same rows on the same
    timelines as one `log` a row, at a fraction of the cost -- a `log` spends most of its time in
    the SDK's batcher (~0.3 ms a call here, some 13 calls a frame), and every chunk written adds a
    row to the .rrd footer's manifest, kept in memory to the end (~8 kB a chunk with the objects'
    28 values: 40 MB in 5,000 VLP-16 frames with the SDK's 200-row chunks). Static rows and
    everything else go to the stream at once. Not thread-safe, like the sink.
    """

    def __init__(self, rec: rr.RecordingStream, *, max_rows: int, max_bytes: int) -> None:
        self.rec = rec
        self.max_rows = max_rows
        self.max_bytes = max_bytes
        self._frame: tuple[int, int] = (-1, 0)  # the frame (sequence) and its stamp (ns) of the rows that follow
        # path -> [frames, stamps, rows (descriptors, arrays), bytes]
        self._pending: dict[str, list[Any]] = {}

    def at(self, frame: int, stamp_ns: int) -> None:
        """The frame and sensor time (ns) of the rows that follow (the sink's `set_time`)."""
        self._frame = (frame, stamp_ns)

    def log(self, path: str, *entities: Any, static: bool = False) -> None:
        if static:
            self.rec.log(path, *entities, static=True)
            return
        row: tuple[tuple[Any, pa.Array], ...] = ()
        for e in entities:
            if type(e) is Batches:
                row += e.row
            else:
                described = e.as_component_batches() if isinstance(e, rr.AsComponents) else e
                row += tuple((b.component_descriptor(), b.as_arrow_array()) for b in described)
        entry = self._pending.get(path)
        if entry is None:
            entry = self._pending[path] = [[], [], [], 0]
        elif entry[0][-1] == self._frame[0]:  # a second row of this entity in this frame: in order, alone
            self._send(path, entry)
            entry = self._pending[path] = [[], [], [], 0]
        entry[0].append(self._frame[0])
        entry[1].append(self._frame[1])
        entry[2].append(row)
        entry[3] += sum(_nbytes(a) for _, a in row)
        if len(entry[0]) >= self.max_rows or entry[3] >= self.max_bytes:
            self._send(path, self._pending.pop(path))

    def flush(self) -> None:
        """Send every row kept, entity by entity in the order first logged."""
        pending, self._pending = self._pending, {}
        for path, entry in pending.items():
            self._send(path, entry)

    def __getattr__(self, name: str) -> Any:  # set_time, send_blueprint, flush of the stream, ...
        return getattr(self.rec, name)

    def _send(self, path: str, entry: list[Any]) -> None:
        frames, stamps, rows, _ = entry
        start = 0
        for end in range(1, len(rows) + 1):  # runs of rows with the same components
            if end < len(rows) and [d for d, _ in rows[end]] == [d for d, _ in rows[start]]:
                continue
            run = rows[start:end]
            columns = []
            for k, (descriptor, _) in enumerate(run[0]):
                arrays = [r[k][1] for r in run]
                offsets = np.zeros(len(arrays) + 1, np.int32)
                np.cumsum([len(a) for a in arrays], out=offsets[1:])
                columns.append(rr.ComponentColumn(descriptor, _Values(pa.concat_arrays(arrays)), offsets=offsets))
            self.rec.send_columns(
                path,
                indexes=[rr.TimeColumn("frame", sequence=frames[start:end]),
                         rr.TimeColumn("sensor_time", timestamp=np.array(stamps[start:end], "datetime64[ns]"))],
                columns=columns)
            start = end


def _nbytes(a: pa.Array) -> int:
    """`a.nbytes`, the bytes its buffers' referenced ranges hold, at a glance for a fixed-width array without
    validity bitmaps or offset (a number, a vector of numbers: most of the rows), which `nbytes` takes
    10-30 us to add up (a tenth of the .rrd writer's time)."""
    t = a.type
    k = 1
    if t.id == _FIXED_SIZE_LIST:
        k = t.list_size
        t = t.value_type
    width = _WIDTH.get(t.id)
    if width is None or a.offset != 0 or any(b is not None for b in a.buffers()[:-1]):
        return a.nbytes
    return len(a) * k * width


_FIXED_SIZE_LIST = pa.list_(pa.float32(), 3).id
_WIDTH = {t.id: t.bit_width // 8 for t in (pa.int8(), pa.int16(), pa.int32(), pa.int64(), pa.uint8(), pa.uint16(),
                                             pa.uint32(), pa.uint64(), pa.float16(), pa.float32(), pa.float64())}
