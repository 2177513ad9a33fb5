"""What a run writes, reduced to digests that change when any record changes: the redesign check.

`digest_run(recording, method)` runs the whole job (archive and `.rrd` on) with the stage clock
frozen, so per-stage milliseconds -- the only wall-clock values on the record -- are 0 and every
other value is the method's own, and returns sha256 digests of

* `tracks.csv`, byte for byte;
* the archive: every schema, channel and message in file order (topic, sequence, log and
  publish time, the exact bytes), and its metadata without the random recording id;
* the `.rrd` content: every row of every entity in log order, each component's values
  (independent of how Rerun's batcher cut the rows into chunks; row ids and the recording's
  own properties -- its start time -- left out);
* the summary's non-timing facts (frames, people, bandwidth in bytes, the svm learning history).

The committed digests (`tests/data/behaviour_digests.json`) were made on the tree before the
redesign of issue 11 (commit 5528930) with

    PYTHONPATH=<that tree> python tests/behaviour_digest.py --write tests/data/behaviour_digests.json

so `tests/test_behaviour_unchanged.py` shows, not claims, that the redesign kept behaviour; they
were remade with the same command for issue 15's intended changes of the voting tracker (see
that test). Run the same command on any tree to compare it with another.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
JAEMIN_A = SHARED_DATA / "jaemin-vlp16-indoor-people" / "seq_A_1person"
METHODS = ("voting", "svm", "hybrid")
SECONDS = 10.0


def make_recordings(root: Path) -> dict[str, Path]:
    """The three recordings: an OS1-32 MCAP, a VLP-16 ROS 1 bag (simulated case 4, seed 0), Jaemin seq A."""
    from rrtrack.io.rosbag import write_rosbag1
    from rrtrack.io.write import write_mcap
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.sensors import os1_32, vlp_16
    from rrtrack.sim.simulate import simulate

    out: dict[str, Path] = {}
    os_frames = [s.frame for s in simulate(build_case("case4", os1_32(), seed=0, duration_s=SECONDS))]
    out["os1-32 mcap"] = root / "case4_os1_32.mcap"
    write_mcap(out["os1-32 mcap"], os_frames)
    vlp_frames = [s.frame for s in simulate(build_case("case4", vlp_16(), seed=0, duration_s=SECONDS))]
    out["vlp-16 bag"] = root / "case4_vlp16.bag"
    write_rosbag1(out["vlp-16 bag"], vlp_frames)
    if JAEMIN_A.exists():
        out["jaemin seq A"] = JAEMIN_A
    return out


class _FrozenClock:
    """Stands in for the `time` module of the stage timer: every reading is 0."""

    @staticmethod
    def perf_counter() -> float:
        return 0.0


@contextlib.contextmanager
def frozen_stage_clock() -> Iterator[None]:
    """Stage times read 0 inside the block (the stage timer's module sees a stopped clock)."""
    import importlib

    for name in ("rrtrack.methods.base", "rrtrack.pipeline"):  # after the redesign, before it
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        if hasattr(module, "time"):
            real = module.time
            module.time = _FrozenClock  # type: ignore[attr-defined]
            try:
                yield
            finally:
                module.time = real  # type: ignore[attr-defined]
            return
    raise RuntimeError("no stage timer module found to freeze")


def _run(recording: Path, out: Path, method: str) -> None:
    try:
        from rrtrack.runner import run as run_job  # after the redesign
    except ImportError:
        from rrtrack.cli.run_cmd import run_pipeline as run_job  # before it
    run_job(str(recording), out, method=method, archive=True, rrd=True, quiet=True, prefetch_depth=0)


def _sha(*parts: bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(len(p).to_bytes(8, "little"))
        h.update(p)
    return h.hexdigest()


def archive_digest(path: Path) -> str:
    """Schemas, channels, messages (file order) and metadata of an MCAP, recording id left out."""
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    h = hashlib.sha256()
    topics: dict[int, str] = {}
    with path.open("rb") as f:
        for record in StreamReader(f, skip_magic=False, record_size_limit=1 << 30).records:
            if isinstance(record, Schema):
                h.update(_sha(b"schema", str(record.id).encode(), record.name.encode(), record.encoding.encode(),
                              record.data).encode())
            elif isinstance(record, Channel):
                topics[record.id] = record.topic
                h.update(_sha(b"channel", str(record.id).encode(), record.topic.encode(), record.message_encoding.encode(),
                              str(record.schema_id).encode(), json.dumps(record.metadata, sort_keys=True).encode()).encode())
            elif isinstance(record, Message):
                h.update(_sha(b"message", topics[record.channel_id].encode(), str(record.sequence).encode(),
                              str(record.log_time).encode(), str(record.publish_time).encode(), record.data).encode())
            elif isinstance(record, Metadata):
                meta = {k: v for k, v in record.metadata.items() if k != "recording_id"}
                h.update(_sha(b"metadata", record.name.encode(), json.dumps(meta, sort_keys=True).encode()).encode())
    return h.hexdigest()


def _row_hashes(column: object, n: int) -> Iterator[bytes]:
    """One digest per row of a Rerun component column (a list array per row)."""
    import pyarrow as pa

    col = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column  # type: ignore[attr-defined]
    typ = col.type
    flat_ok = pa.types.is_list(typ) or pa.types.is_large_list(typ)
    if flat_ok:
        values = col.values
        leaf = values
        width = 1
        while pa.types.is_fixed_size_list(leaf.type):
            width *= leaf.type.list_size
            leaf = leaf.values
        if (pa.types.is_integer(leaf.type) or pa.types.is_floating(leaf.type)) and leaf.null_count == 0 \
                and values.null_count == 0 and leaf.offset == 0 and values.offset == 0:
            data = leaf.to_numpy(zero_copy_only=False)
            offsets = col.offsets.to_numpy()
            valid = col.is_valid().to_numpy(zero_copy_only=False)
            for r in range(n):
                if not valid[r]:
                    yield b"null"
                    continue
                a, b = int(offsets[r]) * width, int(offsets[r + 1]) * width
                yield hashlib.sha256(str(leaf.type).encode() + np.ascontiguousarray(data[a:b]).tobytes()).digest()
            return
    for v in col.to_pylist():
        yield hashlib.sha256(repr(v).encode()).digest()


def rrd_digest(path: Path) -> str:
    """Every row of every entity of the recording store, in log order, with each component's values."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rows: list[tuple[str, int, int, bytes]] = []  # (entity, static first, frame, row digest), stream order
    for chunk in RrdReader(path).stream():
        entity = chunk.entity_path
        if entity.startswith("/__") or entity.startswith("__"):  # recording properties (start time)
            continue
        batch = chunk.to_record_batch()
        n = batch.num_rows
        # log_time / log_tick are Rerun's own wall clock and counter, not the record's content.
        timelines = {name: batch.column(name).cast(pa.int64()).to_pylist() for name in chunk.timeline_names
                     if name not in ("log_time", "log_tick")}
        names = sorted(c for c in batch.schema.names if c != "rerun.controls.RowId" and c not in chunk.timeline_names)
        per_col = {c: list(_row_hashes(batch.column(c), n)) for c in names}
        for r in range(n):
            h = hashlib.sha256(entity.encode() + b"static" * chunk.is_static)
            for t in sorted(timelines):
                h.update(f"{t}={timelines[t][r]}".encode())
            for c in names:
                h.update(c.encode())
                h.update(per_col[c][r])
            frame = timelines.get("frame", [-1] * n)[r]
            rows.append((entity, 0 if chunk.is_static else 1, -1 if frame is None else frame, h.digest()))
    # A stable sort: within one entity and frame the rows stay in the order they were logged --
    # except static rows, which Rerun may write in either order (two static chunks at `world`
    # were seen swapped between runs): those are ordered by their content.
    rows.sort(key=lambda x: (x[0], x[1], x[2], x[3] if x[1] == 0 else b""))
    total = hashlib.sha256()
    for entity, _, _, d in rows:
        total.update(entity.encode() + d)
    return f"{total.hexdigest()} ({len(rows)} rows)"


def summary_digest(path: Path) -> str:
    s = json.loads(path.read_text())
    keep = {k: s.get(k) for k in ("frames", "tracks_total", "people_max", "svm_learning", "method", "format", "topic")}
    keep["bandwidth"] = {k: v.get("bytes_per_frame") for k, v in (s.get("bandwidth") or {}).items()}
    return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()


def digest_run(recording: Path, method: str, out: Path) -> dict[str, str]:
    with frozen_stage_clock():
        _run(recording, out, method)
    return {
        "tracks.csv": hashlib.sha256((out / "tracks.csv").read_bytes()).hexdigest(),
        "run.mcap": archive_digest(out / "run.mcap"),
        "run.rrd": rrd_digest(out / "run.rrd"),
        "summary.json": summary_digest(out / "summary.json"),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", metavar="JSON", help="write the digests here (default: print them)")
    args = ap.parse_args()
    import rrtrack

    print(f"rrtrack from {Path(rrtrack.__file__).parent}", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        out: dict[str, dict[str, dict[str, str]]] = {}
        for name, rec in make_recordings(root).items():
            for method in METHODS:
                out.setdefault(name, {})[method] = digest_run(rec, method, root / f"{name}-{method}".replace(" ", "_"))
                print(name, method, out[name][method], file=sys.stderr)
    text = json.dumps(out, indent=1, sort_keys=True) + "\n"
    if args.write:
        Path(args.write).write_text(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
