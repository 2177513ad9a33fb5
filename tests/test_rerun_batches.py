"""`Batches` builders (rrtrack.sinks.rerun.common): the component batches the archetypes' constructors make, and `_nbytes`."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from rrtrack.sinks.rerun.common import (
    PALETTE,
    VEILED,
    WIRE,
    Z3,
    _array,
    _constant_key,
    _nbytes,
    any_values,
    arrows3d,
    boxes3d,
    line_strips3d,
    no_boxes,
    no_points,
    points3d,
)


def _batches(entity: object) -> list[tuple[object, pa.Array]]:
    return [(b.component_descriptor(), b.as_arrow_array()) for b in entity.as_component_batches()]  # type: ignore[attr-defined]


def _same(fast: object, archetype: object) -> None:
    got, want = _batches(fast), _batches(archetype)
    assert [d for d, _ in got] == [d for d, _ in want]  # the same components, in the same order
    for (d, a), (_, b) in zip(got, want):
        assert a.type == b.type, d
        assert a.equals(b), d


rng = np.random.default_rng(0)
P = rng.normal(size=(50, 3)).astype(np.float32)
P64 = rng.normal(size=(7, 3))  # float64, as some callers pass
CLS = rng.integers(0, 5, 50).astype(np.uint16)


@pytest.mark.parametrize("n", [0, 1, 7])
def test_boxes_as_the_archetype_makes_them(n: int) -> None:
    c, s = P64[:n], np.abs(P64[:n]) + 0.1
    labels = [f"#{i} person" for i in range(n)]
    _same(boxes3d(centers=c, sizes=s, class_ids=np.full(n, 3, np.uint16), labels=labels, radii=[0.012], fill_mode=WIRE),
          rr.Boxes3D(centers=c, sizes=s, class_ids=np.full(n, 3, np.uint16), labels=labels, radii=[0.012], fill_mode=WIRE))
    _same(boxes3d(centers=c.astype(np.float32), sizes=s.astype(np.float32), colors=PALETTE[np.arange(n) % 18], labels=labels,
                  class_ids=[40], radii=[0.025], fill_mode=VEILED),
          rr.Boxes3D(centers=c.astype(np.float32), sizes=s.astype(np.float32), colors=PALETTE[np.arange(n) % 18], labels=labels,
                     class_ids=[40], radii=[0.025], fill_mode=VEILED))
    _same(boxes3d(centers=c, sizes=[(0.14,) * 3], class_ids=np.zeros(n, np.uint16), fill_mode=rr.components.FillMode.Solid,
                  show_labels=False),
          rr.Boxes3D(centers=c, sizes=[(0.14,) * 3], class_ids=np.zeros(n, np.uint16), fill_mode=rr.components.FillMode.Solid,
                     show_labels=False))
    _same(boxes3d(centers=c, sizes=s, class_ids=[10], radii=[0.008], fill_mode=WIRE, show_labels=False),
          rr.Boxes3D(centers=c, sizes=s, class_ids=[10], radii=[0.008], fill_mode=WIRE, show_labels=False))


def test_points_arrows_strips_values_as_the_archetypes_make_them() -> None:
    _same(points3d(P, class_ids=CLS, radii=[0.012]), rr.Points3D(P, class_ids=CLS, radii=[0.012]))
    _same(points3d(P[:9], colors=PALETTE[np.arange(9) % 18], radii=[0.025]),
          rr.Points3D(P[:9], colors=PALETTE[np.arange(9) % 18], radii=[0.025]))
    radii = rng.uniform(0.01, 0.1, 50).astype(np.float32)
    colors = (np.abs(rng.normal(size=(50, 3))) * 80).astype(np.uint8)
    _same(points3d(P, colors=colors, radii=radii), rr.Points3D(P, colors=colors, radii=radii))
    _same(points3d(P[:1], colors=colors[:1], radii=radii[:1]), rr.Points3D(P[:1], colors=colors[:1], radii=radii[:1]))
    _same(no_points(), rr.Points3D(Z3))
    _same(no_boxes(), rr.Boxes3D(centers=Z3, half_sizes=Z3))
    _same(arrows3d(origins=Z3, vectors=Z3), rr.Arrows3D(origins=Z3, vectors=Z3))
    _same(arrows3d(origins=P[:3], vectors=P[3:6], colors=PALETTE[:3], radii=[0.015]),
          rr.Arrows3D(origins=P[:3], vectors=P[3:6], colors=PALETTE[:3], radii=[0.015]))
    _same(line_strips3d([]), rr.LineStrips3D([]))
    strips = [P[:4], P[4:5], P[5:12]]
    _same(line_strips3d(strips, colors=PALETTE[:3], radii=[0.015]), rr.LineStrips3D(strips, colors=PALETTE[:3], radii=[0.015]))
    values = {"object": pa.array(np.arange(4, dtype=np.int32)), "score": pa.array(np.ones(4, np.float32)),
              "person": pa.array(np.array([1, 0, 1, 0], bool)), "reason": pa.array(["a", "", "b", "c"], pa.string()),
              "gate": pa.array(np.zeros(4, np.float32), mask=np.array([1, 0, 0, 1], bool))}
    _same(any_values(**values), rr.AnyValues(**values))
    with pytest.raises(TypeError):
        points3d(P, sizes=P)


def test_batches_log_as_the_archetypes_do(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from rerun.chunk import RrdReader

    def record(path, fast: bool) -> list[object]:  # type: ignore[no-untyped-def]
        rec = rr.RecordingStream("batches-test", recording_id="r")
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        rec.set_sinks(rr.FileSink(path))
        for frame in range(3):
            rec.set_time("frame", sequence=frame)
            n = frame + 1
            if fast:
                rec.log("boxes", boxes3d(centers=P64[:n], sizes=np.abs(P64[:n]), labels=[str(i) for i in range(n)]),
                        any_values(k=pa.array(np.arange(n, dtype=np.int32))))
            else:
                rec.log("boxes", rr.Boxes3D(centers=P64[:n], sizes=np.abs(P64[:n]), labels=[str(i) for i in range(n)]),
                        rr.AnyValues(k=pa.array(np.arange(n, dtype=np.int32))))
        rec.flush()
        rec.disconnect()
        rows = []
        for chunk in RrdReader(path).stream():
            if chunk.entity_path.startswith("/__"):
                continue
            batch = chunk.to_record_batch()
            rows += [{n: batch.column(n)[r].as_py() for n in batch.schema.names if n != "rerun.controls.RowId"}
                     for r in range(batch.num_rows)]
        return rows

    assert record(tmp_path / "fast.rrd", True) == record(tmp_path / "slow.rrd", False)


def test_nbytes_is_arrows() -> None:
    arrays = [
        pa.array(np.arange(1000, dtype=np.float32)), pa.array(np.arange(10, dtype=np.int64)), pa.array(np.zeros(0, np.uint16)),
        pa.array(np.arange(1000, dtype=np.float32))[3:20],  # an offset
        pa.array(np.zeros(9, np.float32), mask=np.array([0, 1] * 4 + [0], bool)),  # a validity bitmap
        pa.array(np.zeros(9, np.float32), mask=np.zeros(9, bool)),
        pa.array(np.array([True, False, True])), pa.array(["ab", "", "c"]), pa.array([[1, 2], [3]]),
        pa.FixedSizeListArray.from_arrays(np.zeros(30, np.float32), 3),
        pa.FixedSizeListArray.from_arrays(np.zeros(30, np.float32), 3)[2:5],
        pa.FixedSizeListArray.from_arrays(pa.array(np.zeros(30, np.float32))[3:], 3),  # a child with an offset
        pa.FixedSizeListArray.from_arrays(pa.array(np.zeros(6, np.float32), mask=np.array([0, 1, 0, 0, 0, 0], bool)), 3),
        rr.Points3D(P, class_ids=CLS, radii=[0.012]).as_component_batches()[0].as_arrow_array(),
        rr.Boxes3D(centers=P64, sizes=P64, fill_mode=WIRE, show_labels=False).as_component_batches()[-1].as_arrow_array(),
    ]
    for a in arrays:
        assert _nbytes(a) == a.nbytes, a.type


def test_shortcuts_give_the_sdks_arrays() -> None:
    """A float32 (N, 3) array and the constants (converted once, then reused) as the SDK converts them."""
    c = rr.components
    for batch, value in ((c.Position3DBatch, P), (c.HalfSize3DBatch, P[:0]), (c.Vector3DBatch, P[::2]),
                         (c.RadiusBatch, [0.012]), (c.RadiusBatch, [1]), (c.ClassIdBatch, [40]), (c.ClassIdBatch, (3,)),
                         (c.FillModeBatch, WIRE), (c.FillModeBatch, VEILED), (c.ShowLabelsBatch, False),
                         (c.HalfSize3DBatch, [(0.07, 0.07, 0.07)])):
        for _ in range(2):  # the second time from the cache
            got, want = _array(batch, value), batch(value).as_arrow_array()
            assert got.type == want.type and got.equals(want), (batch, value)
    assert _constant_key(np.float32(1.0)) is None and _constant_key([0.1] * 5) is None and _constant_key([[1, 2]]) is None
