"""Decode ROS `sensor_msgs/PointCloud2` (and foxglove `PointCloud`) buffers into `Frame`s.

Vectorised: the message buffer becomes one numpy structured view built from the message's own
field table, so any field order, padding, row padding (`row_step`) and the big-endian flag are
honoured without a per-point Python loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rrtrack.errors import MalformedCloudError
from rrtrack.types import Frame

# sensor_msgs/PointField datatype constants.
ROS_DATATYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
# foxglove.PackedElementField.NumericType (note: UINT8 = 1, INT8 = 2, unlike ROS).
FOXGLOVE_DATATYPES: dict[int, str] = {1: "u1", 2: "i1", 3: "u2", 4: "i2", 5: "u4", 6: "i4", 7: "f4", 8: "f8"}

# Per-point attributes under the names drivers use, in order of preference.
INTENSITY_NAMES = ("intensity", "i", "signal", "reflectivity", "reflectance")
RING_NAMES = ("ring", "channel", "laser_number", "laser_id", "line")
TIME_NAMES = ("time", "t", "timestamp", "time_stamp", "offset_time", "offset_ns")

# Point-time values above these are absolute times, not offsets from the header stamp.
_ABSOLUTE_TIME_S = 1.0e6
_ABSOLUTE_TIME_NS = 1.0e15


@dataclass(frozen=True, slots=True)
class PointField:
    """One entry of a cloud's field table."""

    name: str
    offset: int
    dtype: str  # numpy type code without byte order, e.g. "f4"
    count: int = 1


@dataclass(frozen=True, slots=True, eq=False)
class CloudBuffer:
    """A point cloud message reduced to what decoding needs, whatever its source schema."""

    fields: tuple[PointField, ...]
    height: int
    width: int
    point_step: int
    row_step: int
    data: bytes | bytearray | memoryview | np.ndarray
    is_bigendian: bool = False
    stamp_ns: int = 0
    frame_id: str = ""


def ros_fields(fields: Sequence[object], *, where: str) -> tuple[PointField, ...]:
    """Convert a PointCloud2 field list (objects with name/offset/datatype/count) to PointFields."""
    out = []
    for f in fields:
        datatype = int(getattr(f, "datatype"))
        if datatype not in ROS_DATATYPES:
            raise MalformedCloudError(where, f"field {getattr(f, 'name')!r} has unknown datatype {datatype}")
        out.append(
            PointField(str(getattr(f, "name")), int(getattr(f, "offset")), ROS_DATATYPES[datatype], max(1, int(getattr(f, "count"))))
        )
    return tuple(out)


def cloud_from_ros(msg: object, *, where: str) -> CloudBuffer:
    """Build a CloudBuffer from a deserialised ROS 1 or ROS 2 PointCloud2 (any decoder)."""
    header = getattr(msg, "header")
    stamp = getattr(header, "stamp")
    # ROS 2: sec/nanosec; ROS 1 (rosbags normalises it too, but be liberal): secs/nsecs.
    sec = getattr(stamp, "sec", None)
    if sec is None:
        sec = getattr(stamp, "secs", 0)
    nsec = getattr(stamp, "nanosec", None)
    if nsec is None:
        nsec = getattr(stamp, "nsecs", 0)
    return CloudBuffer(
        fields=ros_fields(getattr(msg, "fields"), where=where),
        height=int(getattr(msg, "height")),
        width=int(getattr(msg, "width")),
        point_step=int(getattr(msg, "point_step")),
        row_step=int(getattr(msg, "row_step")),
        data=getattr(msg, "data"),
        is_bigendian=bool(getattr(msg, "is_bigendian")),
        stamp_ns=int(sec) * 1_000_000_000 + int(nsec),
        frame_id=str(getattr(header, "frame_id", "")),
    )


def structured_dtype(fields: Sequence[PointField], point_step: int, *, bigendian: bool, where: str) -> np.dtype:
    """A numpy structured dtype that overlays one point of `point_step` bytes.

    Padding fields (PCL writes them as `_`) and gaps are simply not named, so they are skipped.
    """
    order = ">" if bigendian else "<"
    names, formats, offsets = [], [], []
    for f in fields:
        if not f.name or f.name == "_" or f.name in names:
            continue
        base = np.dtype(order + f.dtype)
        end = f.offset + base.itemsize * f.count
        if f.offset < 0 or end > point_step:
            raise MalformedCloudError(
                where, f"field {f.name!r} spans bytes {f.offset}..{end} but point_step is {point_step}"
            )
        names.append(f.name)
        formats.append(base if f.count == 1 else (base, (f.count,)))
        offsets.append(f.offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})


def _first(names: Sequence[str], available: Sequence[str]) -> str | None:
    lowered = {a.lower(): a for a in available}
    for n in names:
        if n in lowered:
            return lowered[n]
    return None


def decode_cloud(cloud: CloudBuffer, *, index: int, where: str, fallback_stamp_ns: int = 0) -> Frame:
    """Decode one cloud into a Frame.

    No-return points (any NaN/inf coordinate, or exactly (0, 0, 0)) are dropped; for organized
    clouds (height > 1) the remaining points keep their row and column.

    Raises:
        MalformedCloudError: the buffer length disagrees with height, width and steps, or a
            field table is inconsistent, or x/y/z are missing.
    """
    h, w, step = cloud.height, cloud.width, cloud.point_step
    if step <= 0 and h * w > 0:
        raise MalformedCloudError(where, f"point_step is {step} for a {h}x{w} cloud")
    row_step = cloud.row_step if cloud.row_step else w * step
    data = cloud.data
    buf = data if isinstance(data, np.ndarray) else np.frombuffer(data, dtype=np.uint8)
    buf = buf.reshape(-1).view(np.uint8)
    expected = h * row_step
    if row_step < w * step or buf.size != expected:
        raise MalformedCloudError(
            where,
            f"data holds {buf.size} bytes but height {h} x row_step {row_step} = {expected} "
            f"(width {w} x point_step {step} = {w * step} per row)",
            "the message is truncated or its header is wrong",
        )
    dtype = structured_dtype(cloud.fields, step, bigendian=cloud.is_bigendian, where=where)
    missing = [c for c in "xyz" if c not in dtype.names]
    if missing:
        raise MalformedCloudError(where, f"cloud has no {'/'.join(missing)} field", f"fields are {list(dtype.names)}")
    if row_step != w * step:  # rows padded at the end: drop the padding first
        buf = np.ascontiguousarray(buf.reshape(h, row_step)[:, : w * step]).reshape(-1)
    points = buf.view(dtype) if buf.size else np.zeros(0, dtype)
    n = points.shape[0]

    xyz = np.empty((n, 3), np.float32)
    for k, c in enumerate("xyz"):
        col = points[c]
        xyz[:, k] = col if col.ndim == 1 else col[:, 0]
    # One pass: NaN/inf make r2 non-finite, (0, 0, 0) makes it zero -- both are no-returns.
    with np.errstate(invalid="ignore", over="ignore"):
        r2 = np.einsum("ij,ij->i", xyz, xyz)
    valid = np.isfinite(r2) & (r2 > 0.0)
    keep = None if valid.all() else np.flatnonzero(valid)

    def pick(a: np.ndarray) -> np.ndarray:
        a = a if a.ndim == 1 else a[:, 0]
        return a if keep is None else np.take(a, keep)  # np.take: ~4x faster than a[keep] on strided views

    names = dtype.names
    stamp_ns = cloud.stamp_ns or fallback_stamp_ns
    intensity = ring = point_time = None
    if (name := _first(INTENSITY_NAMES, names)) is not None:
        intensity = pick(points[name]).astype(np.float32)
    if (name := _first(RING_NAMES, names)) is not None:
        ring = pick(points[name]).astype(np.uint16)
    if (name := _first(TIME_NAMES, names)) is not None:
        point_time = _relative_time_s(pick(points[name]), stamp_ns)

    shape = row = col = None
    if h > 1:
        flat = np.arange(n, dtype=np.int32) if keep is None else keep.astype(np.int32)
        shape = (h, w)
        r, c = np.divmod(flat, np.int32(w))
        row, col = r.astype(np.uint16), c.astype(np.uint16)
    return Frame(
        stamp_ns=int(stamp_ns),
        frame_id=cloud.frame_id,
        index=index,
        points_xyz=xyz if keep is None else np.take(xyz, keep, axis=0),
        intensity=intensity,
        ring=ring,
        point_time_s=point_time,
        shape=shape,
        row=row,
        col=col,
    )


def _relative_time_s(values: np.ndarray, stamp_ns: int) -> np.ndarray:
    """Per-point time as seconds relative to the header stamp.

    Drivers disagree: Velodyne `time` is float seconds from the sweep start, Ouster `t` is uint32
    ns from the sweep start, Hesai/Livox `timestamp` is float64 absolute seconds and some write
    absolute uint64 ns. Floats are seconds, integers nanoseconds; absolute values are detected by
    magnitude and made relative to the stamp.
    """
    if values.size == 0:
        return np.zeros(0, np.float32)
    if values.dtype.kind == "f":
        v = values.astype(np.float64)
        if np.nanmax(np.abs(v)) > _ABSOLUTE_TIME_S:
            v = v - stamp_ns * 1e-9
        return v.astype(np.float32)
    if values.dtype.itemsize <= 4 and values.dtype.kind == "u":  # Ouster uint32 ns offsets
        return values.astype(np.float32) * np.float32(1e-9)
    v = values.astype(np.int64)
    if int(np.abs(v).max()) > _ABSOLUTE_TIME_NS:
        v = v - int(stamp_ns)
    return (v.astype(np.float64) * 1e-9).astype(np.float32)


def encode_cloud(
    frame: Frame,
    *,
    extra: Sequence[tuple[str, str, np.ndarray, int]] = (),
    time_as_seconds: bool = False,
) -> CloudBuffer:
    """Encode a Frame as a PointCloud2-shaped buffer, as a driver would publish it.

    Organized frames are written back on their full grid with zero no-return pixels (Ouster
    style); unorganized frames are one row. Fields: x y z [intensity] [ring] [t] with float32
    intensity, uint16 ring, uint32 `t` in ns from the stamp (Ouster's layout) -- or float32
    `time` in seconds for unorganized clouds (Velodyne's layout), and for organized ones too
    with `time_as_seconds` (float32 s decode back bit for bit; uint32 ns do not always).

    Args:
        extra: further per-point fields (name, numpy type code, values (N,), fill value of
            the pixels without a return), after the standard ones.
    """
    layout: list[tuple[str, str]] = [("x", "f4"), ("y", "f4"), ("z", "f4")]
    if frame.intensity is not None:
        layout.append(("intensity", "f4"))
    if frame.ring is not None:
        layout.append(("ring", "u2"))
    ns_time = frame.is_organized and not time_as_seconds
    time_name = "t" if ns_time else "time"
    if frame.point_time_s is not None:
        layout.append((time_name, "u4" if ns_time else "f4"))
    layout += [(name, kind) for name, kind, _, _ in extra]
    dtype = np.dtype([(n, "<" + t) for n, t in layout])
    # The points' records side by side first, then (organized) put on the grid in one scatter of
    # whole records: a field at a time through the grid's index took three times as long.
    points = np.empty(len(frame), dtype)
    for k, c in enumerate("xyz"):
        points[c] = frame.points_xyz[:, k]
    if frame.intensity is not None:
        points["intensity"] = frame.intensity
    if frame.ring is not None:
        points["ring"] = frame.ring
    if frame.point_time_s is not None:
        if ns_time:
            points[time_name] = np.clip(np.round(frame.point_time_s.astype(np.float64) * 1e9), 0, 2**32 - 1)
        else:
            points[time_name] = frame.point_time_s
    for name, _, values, _ in extra:
        points[name] = values
    if frame.is_organized:
        assert frame.shape is not None and frame.row is not None and frame.col is not None
        h, w = frame.shape
        records = np.zeros(h * w, dtype)
        for name, _, _, fill in extra:
            if fill:
                records[name] = fill
        grid = frame.row.astype(np.int64) * w + frame.col.astype(np.int64)
        records.view(np.uint8).reshape(-1, dtype.itemsize)[grid] = points.view(np.uint8).reshape(-1, dtype.itemsize)
    else:
        h, w = 1, len(frame)
        records = points
    fields = tuple(PointField(n, dtype.fields[n][1], t) for n, t in layout)
    return CloudBuffer(
        fields=fields,
        height=h,
        width=w,
        point_step=dtype.itemsize,
        row_step=dtype.itemsize * w,
        data=records.view(np.uint8),  # no copy: every consumer reads it through the buffer protocol
        stamp_ns=frame.stamp_ns,
        frame_id=frame.frame_id,
    )


def ros_message_dict(cloud: CloudBuffer) -> dict[str, object]:
    """The PointCloud2 as the plain dict mcap-ros2-support's writer serialises."""
    datatype = {v: k for k, v in ROS_DATATYPES.items()}
    return {
        "header": {
            "stamp": {"sec": cloud.stamp_ns // 1_000_000_000, "nanosec": cloud.stamp_ns % 1_000_000_000},
            "frame_id": cloud.frame_id,
        },
        "height": cloud.height,
        "width": cloud.width,
        "fields": [{"name": f.name, "offset": f.offset, "datatype": datatype[f.dtype], "count": f.count} for f in cloud.fields],
        "is_bigendian": cloud.is_bigendian,
        "point_step": cloud.point_step,
        "row_step": cloud.row_step,
        "data": bytes(cloud.data),
        "is_dense": False,
    }
