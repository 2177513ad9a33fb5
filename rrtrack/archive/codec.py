"""Stage records <-> JSON, exactly: the archive's codec (`rrtrack.archive.format` says what goes where).

Arrays in the JSON records are either readable, `{"dtype", "shape", "values"}` with the numbers
as JSON (exact: float32 and float64 values round-trip through their shortest double repr), or
packed, `{"dtype", "shape", "base64", "stored"}`: the little-endian bytes base64-encoded, integer
arrays narrowed to the smallest integer type that holds them and bool arrays bit-packed
(`stored` says which), restored to `dtype` on reading. Per-object tables are readable, per-voxel
and per-point arrays (and any array with NaN or inf) packed. Nested records carry `_type`.

A record is a dataclass of arrays, numbers, strings, tuples and nested records; it is stored as
a dict of its fields plus `_type` (its class name) and rebuilt by `decode_record` from the classes
`record_types` names.
"""

from __future__ import annotations

import base64
import dataclasses
import json
from typing import Any

import numpy as np


def _narrowest(a: np.ndarray) -> np.dtype:
    """The smallest integer dtype of the same signedness that holds every value of `a`."""
    if a.size == 0:
        return np.dtype(np.int8 if a.dtype.kind == "i" else np.uint8)
    lo, hi = int(a.min()), int(a.max())
    for t in ((np.int8, np.int16, np.int32, np.int64) if a.dtype.kind == "i" else (np.uint8, np.uint16, np.uint32, np.uint64)):
        info = np.iinfo(t)
        if info.min <= lo and hi <= info.max:
            return np.dtype(t)
    return a.dtype


def pack_array(a: np.ndarray) -> dict[str, Any]:
    """An array as little-endian bytes in base64 (ints narrowed, bools bit-packed), restorable exactly."""
    if a.dtype == np.bool_:
        stored, raw = "bits", np.packbits(a.reshape(-1)).tobytes()
    else:
        narrow = _narrowest(a) if a.dtype.kind in "iu" else a.dtype
        le = narrow.newbyteorder("<")
        stored, raw = le.str, np.ascontiguousarray(a, dtype=le).tobytes()
    return {"dtype": a.dtype.name, "shape": list(a.shape), "stored": stored, "base64": base64.b64encode(raw).decode("ascii")}


def encode_array(a: np.ndarray, *, packed: bool) -> dict[str, Any]:
    """Readable `{"dtype","shape","values"}` unless packed is asked for or the values are not finite."""
    if packed or a.dtype.kind not in "biuf" or (a.dtype.kind == "f" and not np.isfinite(a).all()):
        return pack_array(a)
    return {"dtype": a.dtype.name, "shape": list(a.shape), "values": a.tolist()}


def decode_array(d: dict[str, Any]) -> np.ndarray:
    """Inverse of `encode_array` / `pack_array`: same values, dtype and shape."""
    dtype, shape = np.dtype(d["dtype"]), tuple(int(s) for s in d["shape"])
    if "values" in d:
        return np.asarray(d["values"], dtype=dtype).reshape(shape)
    raw = base64.b64decode(d["base64"])
    if d["stored"] == "bits":
        n = int(np.prod(shape, dtype=np.int64))
        return np.unpackbits(np.frombuffer(raw, np.uint8), count=n).astype(bool).reshape(shape)
    return np.frombuffer(raw, np.dtype(d["stored"])).astype(dtype).reshape(shape)


def encode_record(
    record: Any, *, packed: frozenset[str] | None = frozenset(), exclude: frozenset[str] = frozenset()
) -> dict[str, Any]:
    """A stage record (a dataclass of arrays, tuples and nested records) as a JSON-ready dict.

    Args:
        record: the dataclass instance.
        packed: names of the array fields to pack (None: all of them).
        exclude: fields left out (stored elsewhere, e.g. per-point membership in the cloud).
    """
    out: dict[str, Any] = {"_type": type(record).__name__}
    for f in dataclasses.fields(record):
        if f.name in exclude:
            continue
        out[f.name] = _encode_value(getattr(record, f.name), packed=packed is None or f.name in packed, all_packed=packed is None)
    return out


def _encode_value(v: Any, *, packed: bool, all_packed: bool) -> Any:
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, np.ndarray):
        return encode_array(v, packed=packed)
    if isinstance(v, np.generic):
        return v.item()
    if dataclasses.is_dataclass(v):
        return encode_record(v, packed=None if all_packed else frozenset())
    if isinstance(v, tuple):
        return [_encode_value(x, packed=packed, all_packed=all_packed) for x in v]
    raise TypeError(f"cannot archive a {type(v).__name__}")


def decode_record(d: dict[str, Any], types: dict[str, type], **override: Any) -> Any:
    """Inverse of `encode_record`; `override` supplies excluded fields."""
    cls = types.get(d.get("_type", ""))
    if cls is None:
        raise ValueError(f"unknown record type {d.get('_type')!r}")
    kwargs = {k: _decode_value(v, types) for k, v in d.items() if k != "_type"}
    kwargs.update(override)
    return cls(**kwargs)


def _decode_value(v: Any, types: dict[str, type]) -> Any:
    if isinstance(v, dict):
        return decode_record(v, types) if "_type" in v else decode_array(v)
    if isinstance(v, list):  # a tuple field: strings or arrays
        return tuple(_decode_value(x, types) for x in v)
    return v


def record_types() -> dict[str, type]:
    """The record classes an archive may hold, by `_type` name (imported here, on first use:
    the format names the stages' records without making every reader import every stage)."""
    from rrtrack.stages.classify import Votes
    from rrtrack.stages.clustering import Clusters
    from rrtrack.stages.roi import Rois
    from rrtrack.stages.segments import Objects
    from rrtrack.stages.svm import SvmDecisions
    from rrtrack.stages.voxels import Voxels
    from rrtrack.tracking.experts import ExpertDecision, LearnerStep, TrainingRound
    from rrtrack.tracking.tracker import Association
    from rrtrack.tracking.ukf import ClusterAssociation
    from rrtrack.types import Boxes, Tracks

    return {c.__name__: c for c in (Rois, Boxes, Voxels, Objects, Votes, Association, Tracks, Clusters, SvmDecisions,
                                    ClusterAssociation, LearnerStep, ExpertDecision, TrainingRound)}


def encode_message(payload: dict[str, Any]) -> bytes:
    """A JSON record as the archive stores it: compact, no NaN (arrays with NaN are packed)."""
    return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()


def record_jsonschema(title: str, cls: type | None = None, *, extra: dict[str, Any] | None = None) -> bytes:
    """The JSON schema of one rrtrack record channel (fields of `cls`, arrays in either form)."""
    array = {
        "oneOf": [
            {"type": "object", "required": ["dtype", "shape", "values"],
             "properties": {"dtype": {"type": "string"}, "shape": {"type": "array", "items": {"type": "integer"}},
                            "values": {"type": "array"}}},
            {"type": "object", "required": ["dtype", "shape", "stored", "base64"],
             "properties": {"dtype": {"type": "string"}, "shape": {"type": "array", "items": {"type": "integer"}},
                            "stored": {"type": "string", "description": "'bits' (np.packbits) or a little-endian numpy dtype"},
                            "base64": {"type": "string", "contentEncoding": "base64"}}},
        ]
    }
    props: dict[str, Any] = {"_type": {"type": "string"}}
    if cls is not None:
        for f in dataclasses.fields(cls):
            props[f.name] = {"anyOf": [{"$ref": "#/$defs/array"}, {"type": "object"}, {"type": "array"}, {"type": "null"}]}
    props.update(extra or {})
    doc = (cls.__doc__ or "").strip().splitlines()[0] if cls is not None and cls.__doc__ else ""
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "description": doc,
              "type": "object", "properties": props, "$defs": {"array": array}}
    return json.dumps(schema).encode()
