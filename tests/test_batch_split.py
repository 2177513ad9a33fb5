"""`--split-s`: planning time segments, the MCAP reader's fast skip, and joining segment tracks into one tracks.csv."""

from __future__ import annotations

import itertools
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from rrtrack.batch.split import Segment, join_segments, plan_segments, recording_extent, run_segment
from rrtrack.errors import ConfigError, InputWarning
from rrtrack.eval.groundtruth import load_reports, load_truth
from rrtrack.eval.metrics import evaluate
from rrtrack.io import open_source
from rrtrack.io.mcap import McapFile
from rrtrack.runner import frames_of, run
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import truth_csv_path, write_recording
from rrtrack.sim.sensors import os1_32
from rrtrack.sinks.tracks_csv import COLUMNS

from conftest import assert_same_frame, organized_frame

# ------------------------------------------------------------------------------ plan_segments


def test_plan_tiles_the_recording_with_warm_ups_before_each_part() -> None:
    """600 frames over 59.9 s at S = 10 s, 2 s warm-up: six parts of 100 frames, each decoded from 20 frames before."""
    segs = plan_segments(600, 59.9, 10.0, 2.0)
    assert segs == [Segment(k, max(0, 100 * k - 20), 100 * k, 100 * (k + 1) if k < 5 else None) for k in range(6)]
    assert segs[0].frames == "0:100" and segs[-1].frames == "480:"


def test_plan_recording_shorter_than_split_is_the_unsplit_run() -> None:
    """A recording no longer than S, or an empty one, is one segment from frame 0 to the end."""
    assert plan_segments(200, 19.9, 60.0, 10.0) == [Segment(0, 0, 0, None)]
    assert plan_segments(0, 0.0, 60.0, 10.0) == [Segment(0, 0, 0, None)]
    assert plan_segments(1, 0.0, 60.0, 10.0) == [Segment(0, 0, 0, None)]


def test_plan_short_last_part_joins_the_one_before() -> None:
    """A tail under half a split goes to the last full segment; a longer one is its own segment."""
    merged = plan_segments(640, 63.9, 10.0, 2.0)  # 40 frames left over < 50
    assert len(merged) == 6 and merged[-1] == Segment(5, 480, 500, None)
    own = plan_segments(660, 65.9, 10.0, 2.0)  # 60 frames left over
    assert len(own) == 7 and own[-1] == Segment(6, 580, 600, None) and own[-2].stop == 600


def test_plan_warm_up_longer_than_the_frames_before_starts_at_zero() -> None:
    """A 15 s warm-up before a part starting at 10 s starts at frame 0; the next one 15 s before its part."""
    segs = plan_segments(300, 29.9, 10.0, 15.0)
    assert [(s.warm_start, s.start, s.stop) for s in segs] == [(0, 0, 100), (0, 100, 200), (50, 200, None)]


def test_plan_rate_comes_from_frames_and_duration() -> None:
    """At 20 Hz a 10 s split is 200 frames; without a duration 10 Hz is assumed."""
    assert [s.start for s in plan_segments(800, 39.95, 10.0, 0.0)] == [0, 200, 400, 600]
    assert [s.start for s in plan_segments(300, 0.0, 10.0, 0.0)] == [0, 100, 200]


@pytest.mark.parametrize(("split_s", "warmup_s", "match"), [(0.0, 1.0, "--split-s"), (-5.0, 1.0, "--split-s"),
                                                            (float("nan"), 1.0, "--split-s"), (10.0, -1.0, "warm-up")])
def test_plan_refuses_bad_values(split_s: float, warmup_s: float, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        plan_segments(100, 9.9, split_s, warmup_s)


# ------------------------------------------------------------------------------ fast skip


def _frames_equal(a: list, b: list) -> None:
    assert [f.index for f in a] == [f.index for f in b]
    for x, y in zip(a, b, strict=True):
        assert_same_frame(x, y)


@pytest.fixture(scope="module")
def shuffled(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """30 frames in 6 chunks of 5, log times out of file order so that chunks overlap in time."""
    from rrtrack.io.write import CloudMcapWriter

    rng = np.random.default_rng(11)
    path = tmp_path_factory.mktemp("skip") / "shuffled.mcap"
    with CloudMcapWriter(path, chunk_size=3 * 8 * 64 * 32) as w:
        for i in range(30):
            fr = organized_frame(rng, index=i)
            jitter = int(rng.integers(-250, 250)) * 1_000_000  # up to 2.5 frames early or late
            w.write(fr, log_time_ns=fr.stamp_ns + jitter)
    return path


@pytest.mark.parametrize("start", [0, 1, 2, 3, 7, 15, 29, 30, 45])
def test_fast_skip_gives_what_islice_gives(shuffled: Path, start: int) -> None:
    """frames_from(start) yields the frames, indexes and points of islice(frames(), start, None)."""
    reader = open_source(shuffled)
    _frames_equal(list(reader.frames_from(start)), list(itertools.islice(reader.frames(), start, None)))


@pytest.mark.parametrize("frames", ["0:5", "4:9", "12:", "20:30", "28:40"])
def test_frames_of_range_equals_islice(shuffled: Path, frames: str) -> None:
    """runner.frames_of over a range (decoded here and in a prefetch process) equals islice of frames()."""
    a, _, b = frames.partition(":")
    want = list(itertools.islice(open_source(shuffled).frames(), int(a), int(b) if b else None))
    _frames_equal(list(frames_of(open_source(shuffled), frames=frames)), want)
    _frames_equal(list(frames_of(open_source(shuffled), frames=frames, prefetch_depth=2)), want)


def test_fast_skip_leaves_whole_chunks_unread(shuffled: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Skipping 24 of 30 frames decompresses only the chunks holding a frame from the 25th on (2 or 3 of 6)."""
    read: list[int] = []
    original = McapFile._read_indexed_chunk

    def counting(self: McapFile, f: object, index: object) -> list:
        read.append(index.chunk_start_offset)  # type: ignore[attr-defined]
        return original(self, f, index)  # type: ignore[arg-type]

    monkeypatch.setattr(McapFile, "_read_indexed_chunk", counting)
    reader = open_source(shuffled)
    list(reader.frames())
    every = len(read)
    read.clear()
    assert [f.index for f in reader.frames_from(24)] == list(range(24, 30))
    assert every == 6 and len(read) <= 3, (every, len(read))


def test_fast_skip_in_a_linear_pass(tmp_path: Path) -> None:
    """A file without summary (read linearly) skips by not decoding, with the same frames and warning."""
    from mcap.writer import Writer

    from rrtrack.io.write import POINTCLOUD2_MSGDEF, pointcloud2_cdr

    rng = np.random.default_rng(3)
    path = tmp_path / "nosummary.mcap"
    with path.open("wb") as f:
        w = Writer(f, chunk_size=100)
        w.start("ros2", "test")
        cid = w.register_channel("/points", "cdr", w.register_schema("sensor_msgs/msg/PointCloud2", "ros2msg",
                                                                     POINTCLOUD2_MSGDEF.encode()))
        for i in range(8):
            fr = organized_frame(rng, index=i)
            w.add_message(cid, fr.stamp_ns, pointcloud2_cdr(fr), fr.stamp_ns)
    reader = open_source(path)
    with pytest.warns(InputWarning, match="recovered 8 frame"):
        want = list(itertools.islice(reader.frames(), 5, None))
    with pytest.warns(InputWarning, match="recovered 8 frame"):
        _frames_equal(list(reader.frames_from(5)), want)


def test_fast_skip_before_a_damaged_chunk_warns_like_frames(tmp_path: Path) -> None:
    """Damage after the skipped part: the same frames kept, the same frame lost and warned of."""
    from rrtrack.io.write import CloudMcapWriter

    rng = np.random.default_rng(5)
    path = tmp_path / "full.mcap"
    with CloudMcapWriter(path, chunk_size=2000, compression="none") as w:  # one frame per chunk
        for i in range(12):
            w.write(organized_frame(rng, index=i, drop=0.0))
    from mcap.reader import make_reader

    with path.open("rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)  # type: ignore[union-attr]
    assert len(chunks) == 12
    data = bytearray(path.read_bytes())
    data[chunks[8].chunk_start_offset + chunks[8].chunk_length - 40] ^= 0xFF  # inside frame 8's cloud
    path.write_bytes(bytes(data))
    reader = open_source(path)
    with pytest.warns(InputWarning, match="CRC mismatch") as want_warnings:
        want = list(itertools.islice(reader.frames(), 4, None))
    with pytest.warns(InputWarning, match="CRC mismatch") as got_warnings:
        _frames_equal(list(reader.frames_from(4)), want)
    assert [f.index for f in want] == [4, 5, 6, 7, 9, 10, 11] and [str(w.message) for w in got_warnings] == [str(w.message) for w in want_warnings]


def test_recording_extent_from_the_index(shuffled: Path) -> None:
    """An indexed MCAP gives its frame count and span from the message indexes."""
    frames, duration_s = recording_extent(shuffled)
    reader = open_source(shuffled)
    stamps = [f.stamp_ns for f in reader.frames()]
    assert frames == 30
    assert duration_s == pytest.approx((max(stamps) - min(stamps)) * 1e-9, abs=0.51)  # log times jitter by 0.25 s


# ------------------------------------------------------------------------------ run and join


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """30 s of case4 (two people walking, OS1-32) and its unsplit `run` tracks.csv."""
    root = tmp_path_factory.mktemp("split")
    path = root / "case4.mcap"
    write_recording(build_case("case4", os1_32(), seed=2, duration_s=30.0), path)
    run(path, root / "unsplit", prefetch_depth=0)
    return {"mcap": path, "unsplit": root / "unsplit" / "tracks.csv", "root": root}


#: 5 s: a shorter warm-up than the default, so that every boundary's warm-up starts after
#: frame 0 of a 30 s recording split at 10 s (10 s would start segment 1 at frame 0).
TEST_WARMUP_S = 5.0


@pytest.fixture(scope="module")
def joined(recording: dict[str, Path]) -> dict[str, object]:
    root = recording["root"]
    segs = plan_segments(*recording_extent(recording["mcap"]), 10.0, TEST_WARMUP_S)
    csvs = [run_segment(recording["mcap"], root / f"seg{s.index}", s, prefetch_depth=0) for s in segs]
    stats = join_segments(segs, csvs, root / "joined.csv")
    return {"segments": segs, "csvs": csvs, "stats": stats, "csv": root / "joined.csv"}


def _rows(path: Path) -> list[list[str]]:
    return [line.split(",") for line in path.read_text().splitlines()[1:]]


def test_segments_run_their_frames_with_warm_up_rows(recording: dict[str, Path], joined: dict[str, object]) -> None:
    """Each segment's tracks.csv holds frames from its warm_start to its stop, numbered as the input's."""
    segs: list[Segment] = joined["segments"]  # type: ignore[assignment]
    assert [(s.warm_start, s.start, s.stop) for s in segs] == [(0, 0, 100), (50, 100, 200), (150, 200, None)]
    for s, path in zip(segs, joined["csvs"], strict=True):  # type: ignore[call-overload]
        frames = {int(r[0]) for r in _rows(path)}
        assert frames and min(frames) >= s.warm_start and max(frames) < (s.stop or 300)
        assert s.index == 0 or min(frames) < s.start  # warm-up rows are kept: the join matches on them


def test_join_has_the_tracks_csv_format(recording: dict[str, Path], joined: dict[str, object]) -> None:
    """Same header and bytes as `run` writes: the first segment's rows are the unsplit file's, byte for byte."""
    out = Path(joined["csv"]).read_bytes()  # type: ignore[arg-type]
    unsplit = recording["unsplit"].read_bytes()
    header = ",".join(COLUMNS).encode() + b"\r\n"
    assert out.startswith(header) and unsplit.startswith(header)
    first = [line for line in unsplit.split(b"\r\n")[1:] if line and int(line.split(b",")[0]) < 100]
    assert out.split(b"\r\n")[1 : 1 + len(first)] == first
    assert out.endswith(b"\r\n") and b"\n" not in out.replace(b"\r\n", b"")


def test_join_keeps_ids_across_boundaries(recording: dict[str, Path], joined: dict[str, object]) -> None:
    """Both people carry their id over both boundaries; after the warm-ups the rows are the unsplit run's.

    Tolerance: a segment learns its background from other scans than the unsplit run, so a box
    may take or lose a few points: measured 4.5 mm at most here, 0.5-16 mm (mean per boundary)
    on 10-minute recordings; allowed 0.05 m bird's-eye distance, and 2 % of rows reported by one
    run only (a track confirmed or dropped a scan apart; measured 0 here).
    """
    stats: dict = joined["stats"]  # type: ignore[assignment]
    assert [b["matched"] for b in stats["boundaries"]] == [2, 2], stats
    assert [b["new"] for b in stats["boundaries"]] == [0, 0], stats
    split, unsplit = load_reports(Path(joined["csv"])), load_reports(recording["unsplit"])  # type: ignore[arg-type]
    pairs: set[tuple[int, int]] = set()
    only_one = total = 0
    for frame in sorted(set(split) | set(unsplit)):
        (a_ids, a_xy), (b_ids, b_xy) = split.get(frame, ([], np.empty((0, 2)))), unsplit.get(frame, ([], np.empty((0, 2))))
        total += max(len(a_ids), len(b_ids))
        if len(a_ids) and len(b_ids):
            d = np.linalg.norm(np.asarray(a_xy)[:, None] - np.asarray(b_xy)[None], axis=2)
            r, c = linear_sum_assignment(d)
            assert d[r, c].max() <= 0.05, (frame, d[r, c])
            pairs |= {(int(a_ids[i]), int(b_ids[j])) for i, j in zip(r, c, strict=True)}
            only_one += abs(len(a_ids) - len(b_ids))
        else:
            only_one += len(a_ids) + len(b_ids)
    assert only_one <= 0.02 * total, (only_one, total)
    assert all(a == b for a, b in pairs), pairs  # the unsplit ids themselves, not just a consistent renaming


def test_join_scores_as_the_unsplit_run(recording: dict[str, Path], joined: dict[str, object]) -> None:
    """F1 within 0.01 and IDF1 within 0.02 of the unsplit run (the issue's gate), on this short recording."""
    truth = load_truth(truth_csv_path(recording["mcap"]))
    a = evaluate(load_reports(Path(joined["csv"])), truth, gates_m=[0.5], range_bands_m=[], hota=False)["gates"]["0.5"]  # type: ignore[arg-type]
    b = evaluate(load_reports(recording["unsplit"]), truth, gates_m=[0.5], range_bands_m=[], hota=False)["gates"]["0.5"]
    assert abs(a["detection"]["f1"] - b["detection"]["f1"]) <= 0.01
    assert abs(a["identity"]["idf1"] - b["identity"]["idf1"]) <= 0.02


def test_join_gives_fresh_ids_to_new_people(tmp_path: Path) -> None:
    """A track far from every track of the previous segment gets an id above all used; one near keeps its id."""
    def write(path: Path, rows: list[tuple[int, int, float, float]]) -> Path:
        lines = [",".join(COLUMNS)] + [f"{f},{f * 100},{i},{x:.3f},{y:.3f},-0.500,0.500,0.500,1.700,0.900" for f, i, x, y in rows]
        path.write_bytes(("\r\n".join(lines) + "\r\n").encode())
        return path

    segs = [Segment(0, 0, 0, 10), Segment(1, 5, 10, None)]
    a = write(tmp_path / "a.csv", [(f, 7, 1.0 + 0.1 * f, 0.0) for f in range(10)] + [(f, 9, 5.0, 5.0) for f in range(10)])
    b = write(tmp_path / "b.csv", [(f, 1, 1.0 + 0.1 * f, 0.01) for f in range(5, 14)] + [(f, 2, -4.0, 0.0) for f in range(5, 14)])
    stats = join_segments(segs, [a, b], tmp_path / "out.csv")
    ids = {(int(r[0]), int(r[2])) for r in _rows(tmp_path / "out.csv")}
    assert {i for f, i in ids if f >= 10} == {7, 10}
    assert stats["boundaries"] == [{"segment": 1, "frame": 10, "overlap_frames": 5, "matched": 1, "new": 1, "ended": 1,
                                    "mean_match_m": 0.01}]


def test_join_refuses_segments_that_do_not_follow(tmp_path: Path, recording: dict[str, Path]) -> None:
    with pytest.raises(ValueError, match="do not follow"):
        join_segments([Segment(0, 0, 0, 10), Segment(1, 5, 12, None)], [recording["unsplit"]] * 2, tmp_path / "x.csv")
    with pytest.raises(ValueError, match="2 segment"):
        join_segments([Segment(0, 0, 0, 10), Segment(1, 5, 10, None)], [recording["unsplit"]], tmp_path / "x.csv")


def test_one_segment_is_the_unsplit_file(recording: dict[str, Path], tmp_path: Path) -> None:
    """A recording shorter than S: its one segment's join is byte-identical to the unsplit tracks.csv."""
    shutil.copy(recording["unsplit"], tmp_path / "t.csv")
    join_segments([Segment(0, 0, 0, None)], [tmp_path / "t.csv"], tmp_path / "out.csv")
    assert (tmp_path / "out.csv").read_bytes() == recording["unsplit"].read_bytes()
