"""`Rows` and batched `Series` (rrtrack.sinks.rerun.common): the rows `RecordingStream.log` writes, sent as columns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from rrtrack.sinks.rerun.common import Rows, Series


def _record(path: Path, batched: bool, *, max_rows: int = 4, max_bytes: int = 1 << 20) -> None:
    rec = rr.RecordingStream("rows-test", recording_id="r")
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.set_sinks(rr.FileSink(path))
    out = Rows(rec, max_rows=max_rows, max_bytes=max_bytes) if batched else rec
    series = Series(rec, batch_rows=max_rows if batched else 0)
    rng = np.random.default_rng(0)
    for frame in range(11):
        stamp = 1_700_000_000_000_000_000 + frame * 100_000_000
        rec.set_time("frame", sequence=frame)
        rec.set_time("sensor_time", timestamp=np.datetime64(stamp, "ns"))
        series.at(frame, stamp)
        if batched:
            out.at(frame, stamp)
        n = int(rng.integers(0, 5))
        if n == 0 or frame % 4 == 3:  # another set of components: only the instance-defining ones
            out.log("boxes", rr.Boxes3D(centers=np.zeros((0, 3), np.float32), half_sizes=np.zeros((0, 3), np.float32)))
        else:
            out.log("boxes", rr.Boxes3D(centers=rng.normal(size=(n, 3)).astype(np.float32), sizes=np.ones((n, 3), np.float32),
                                        labels=[f"#{i}" for i in range(n)], radii=[0.01]),
                    rr.AnyValues(score=rng.random(n).astype(np.float32)))
        out.log("points", rr.Points3D(rng.normal(size=(50 + frame, 3)).astype(np.float32), radii=[0.02]))
        if frame == 5:  # two rows of one entity in one frame keep their order
            out.log("points", rr.Points3D(np.ones((2, 3), np.float32)))
        out.log("style", rr.SeriesLines(names="x"), static=True)
        series.line("stats/a", float(frame))
        series.line("stats/b", float(frame) * 2.0, color=(1, 2, 3))
    series.flush()
    if batched:
        out.flush()
    rec.flush()
    rec.disconnect()


def _rows(path: Path) -> dict[tuple[str, bool, int | None], list[dict[str, object]]]:
    """Every row of the record by entity, static-ness and frame, in row-id order (the viewer's): each logged component's values.

    (`behaviour_digest.rrd_digest` hashes a column's values one way or another by how its arrow
    arrays are laid out, which depends on the chunking; this compares the values themselves.)
    """
    from rerun.chunk import RrdReader

    out: dict[tuple[str, bool, int | None], list[tuple[object, dict[str, object]]]] = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.startswith("/__"):  # recording properties (start time)
            continue
        batch = chunk.to_record_batch()
        frames = batch.column("frame").to_pylist() if "frame" in batch.schema.names else [None] * batch.num_rows
        row_ids = batch.column("rerun.controls.RowId").to_pylist()
        for r in range(batch.num_rows):
            values = {n: batch.column(n)[r].as_py() for n in batch.schema.names if n != "rerun.controls.RowId"}
            out.setdefault((chunk.entity_path, chunk.is_static, frames[r]), []).append(
                (row_ids[r], {k: v for k, v in values.items() if v is not None}))  # None: a component the row did not log
    return {key: [v for _, v in sorted(rows, key=lambda x: x[0])] for key, rows in out.items()}


def test_rows_and_series_write_the_rows_log_writes(tmp_path: Path) -> None:
    direct, batched, small = tmp_path / "direct.rrd", tmp_path / "batched.rrd", tmp_path / "small.rrd"
    _record(direct, batched=False)
    _record(batched, batched=True)
    _record(small, batched=True, max_rows=100, max_bytes=200)  # cut by bytes: one or two rows a chunk
    expected = _rows(direct)
    assert len(expected) == 11 * 4 + 3  # boxes, points, two series a frame; three static styles
    # frame 5's second points row; "style" logged static every frame, the series styles once
    assert sum(len(v) for v in expected.values()) == 11 * 4 + 1 + 11 + 2
    assert _rows(batched) == expected
    assert _rows(small) == expected


def test_rows_send_fewer_chunks(tmp_path: Path) -> None:
    """The point of it: one chunk per entity every few frames, not one per frame."""
    from rerun.chunk import RrdReader

    direct, batched = tmp_path / "direct.rrd", tmp_path / "batched.rrd"
    _record(direct, batched=False)
    _record(batched, batched=True)

    def chunks(path: Path, entity: str) -> int:
        return sum(1 for c in RrdReader(path).stream() if c.entity_path.strip("/") == entity)

    assert chunks(batched, "boxes") <= 6  # 11 frames, 4 rows a chunk, two component sets
    # 12 rows: 0-3, 4-5 (cut at frame 5's second row), that row alone (no radii), 6-8, 9-10
    assert chunks(batched, "points") == 5
