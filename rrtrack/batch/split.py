"""One long recording cut into time segments run apart (`rrtrack batch --split-s S`), and joined.

Each segment decodes from `warm_start`, a warm-up before the frames it reports (`start` to
`stop`): the voting method learns its background from its first scans with no prior map
(`[background] learn_frames`, then `adapt_unknown_after_s` for pixels a person hid), and a
track is reported only once confirmed (`[tracking.tracker] confirm_hits`) and released
(`upright_release_frames`, or `static_release_m` of travel). Over the warm-up both the
previous segment and this one report the same people, so `join_segments` matches their tracks
there and lets a person keep the previous segment's id.

The functions are pure and take plain values and paths, to be submitted as Dask tasks:

    segments = plan_segments(*recording_extent(path), split_s=60.0, warmup_s=DEFAULT_WARMUP_S)
    csvs = [run_segment(path, out / f"seg{s.index:04d}", s) for s in segments]   # in parallel
    stats = join_segments(segments, csvs, out / "tracks.csv")

Frames are counted as `rrtrack run --frames A:B` counts them (the reader's frames, from 0);
the join filters rows by the CSV's `frame` column, the input's own frame index.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from rrtrack.errors import ConfigError, CorruptInputError
from rrtrack.sinks.tracks_csv import COLUMNS

#: Warm-up before each segment's own part, seconds. A new segment needs its background (4
#: learning scans, then `adapt_unknown_after_s` = 3 s for the pixels a person hid while it
#: learned) and its people confirmed and released (3 hits; one there from the start after 10
#: upright scans or 1 m of travel): about 4.5 s at least. Measured on 10-minute simulated
#: recordings (case4, case5, case6, OS1-32, S = 60 s), F1 over the first 3 s after each boundary
#: against the unsplit run's over the same frames: 2 s and 5 s still miss people there (case5
#: 0.73 and 0.76 against 0.86), 10 s settles the two-person cases (case4 0.972 against 0.975,
#: case6 1.0 against 1.0) and case5 to 0.80, 20 s to 0.82 but at twice the overhead (20 s of
#: decoding a segment, 33 % of S = 60 s, against 17 %). Over whole recordings 10 s also gave the
#: F1 closest to the unsplit run's. What no warm-up removes: each segment learns its background
#: anew, with people in the room, and now and then keeps a person-shaped phantom or misses a
#: person for the whole segment (the method's own risk at a recording's start, taken once per
#: segment instead of once).
DEFAULT_WARMUP_S = 10.0
#: Frame rate assumed when a recording's duration says nothing (one frame, or equal stamps).
FALLBACK_RATE_HZ = 10.0
#: Two segments' tracks of one person are matched when their mean bird's-eye distance over the
#: overlap frames both report is within this (m). Both runs see the same points, so a person's
#: two tracks nearly coincide (0.5-16 mm mean per boundary measured); the tracker's own gate
#: (0.5 m) bounds the rest.
JOIN_GATE_M = 0.5
#: ... and when both report it in at least this many overlap frames (the tracker's confirmation).
JOIN_MIN_COMMON_FRAMES = 3


@dataclass(frozen=True)
class Segment:
    """A time segment of a recording, in input frames.

    Attributes:
        index: position among the recording's segments, from 0.
        warm_start: first frame decoded (the warm-up begins).
        start: first frame this segment reports.
        stop: one past its last reported frame; None: to the end of the recording.
    """

    index: int
    warm_start: int
    start: int
    stop: int | None

    @property
    def frames(self) -> str:
        """The frames to decode, as `rrtrack run --frames` takes them (`A:B`, B empty for the end)."""
        return f"{self.warm_start}:{'' if self.stop is None else self.stop}"

    def reports(self, frame: int) -> bool:
        """Whether `frame` is in this segment's own part [start, stop)."""
        return self.start <= frame and (self.stop is None or frame < self.stop)


def recording_extent(path: Path, *, topic: str | None = None, fmt: str | None = None) -> tuple[int, float]:
    """(frames, duration_s) of a recording, cheaply.

    An indexed MCAP answers from its message indexes (no chunk decompressed). Other readers
    are read once: their `info()` counts messages but says nothing of time, so the frames'
    stamps are taken from one pass (every frame decoded).

    Raises:
        RrtrackError: the input cannot be opened or read (as `rrtrack run` would say).
    """
    from rrtrack.io import open_source

    reader = open_source(Path(path), format=fmt, topic=topic)
    span = getattr(reader, "time_span", None)
    known = span() if callable(span) else None
    if known is not None:
        count, first_ns, last_ns = known
        return count, (last_ns - first_ns) * 1e-9
    frames, first, last = 0, None, None
    for frame in reader.frames():
        first = frame.stamp_ns if first is None else first
        last = frame.stamp_ns
        frames = frame.index + 1  # a frame lost in a damaged part keeps its index: count them too
    return frames, 0.0 if first is None or last is None else (last - first) * 1e-9


def plan_segments(frames: int, duration_s: float, split_s: float, warmup_s: float) -> list[Segment]:
    """Cut `frames` input frames lasting `duration_s` into segments of about `split_s` seconds.

    Every segment but the first starts decoding `warmup_s` before its own part (clamped at
    frame 0: a warm-up longer than the frames before it starts with the recording). A last
    part shorter than half a split is given to the segment before it (which then reports up
    to 1.5 x S): a short tail would spend most of its time warming up. A recording no longer
    than S (or with no frames) is one segment, the unsplit run.

    Raises:
        ConfigError: `split_s` not positive, `warmup_s` negative, `frames` negative.
    """
    if not split_s > 0 or not math.isfinite(split_s):
        raise ConfigError("--split-s", f"must be a positive number of seconds, got {split_s!r}")
    if not warmup_s >= 0 or not math.isfinite(warmup_s):
        raise ConfigError("warm-up", f"must be zero or more seconds, got {warmup_s!r}")
    if frames < 0:
        raise ConfigError("frames", f"a recording cannot have {frames} frames")
    rate = (frames - 1) / duration_s if frames > 1 and duration_s > 0 else FALLBACK_RATE_HZ
    split = max(1, round(split_s * rate))
    warm = round(warmup_s * rate)
    starts = list(range(0, max(frames, 1), split))
    if len(starts) > 1 and frames - starts[-1] < split / 2:
        starts.pop()
    stops: list[int | None] = [*starts[1:], None]
    return [Segment(k, max(0, a - warm), a, b) for k, (a, b) in enumerate(zip(starts, stops, strict=True))]


def run_segment(input_path: Path, seg_dir: Path, segment: Segment, *, method: str = "voting",
                config_path: Path | None = None, topic: str | None = None, fmt: str | None = None,
                prefetch_depth: int = 4) -> Path:
    """Run frames [warm_start, stop) of a recording into `seg_dir`, as `rrtrack run --frames` does
    (no archive, no .rrd), and return its tracks.csv (warm-up rows included: the join needs them).

    `prefetch_depth` as `rrtrack.runner.run` (0 decodes in this process: a worker that may not
    start a child process, e.g. a daemonic one, or one core per worker already busy).

    Raises:
        RrtrackError: as `rrtrack.runner.run`.
    """
    from rrtrack.runner import run

    seg_dir = Path(seg_dir)
    run(input_path, seg_dir, fmt=fmt, topic=topic, config_path=config_path, frames=segment.frames, method=method,
        archive=False, rrd=False, quiet=True, prefetch_depth=prefetch_depth)
    return seg_dir / "tracks.csv"


@dataclass(frozen=True)
class _Rows:
    """One segment's tracks.csv: its text rows and the columns the join reads from them."""

    text: list[list[str]]
    frame: np.ndarray  # int64 (R,)
    track_id: np.ndarray  # int64 (R,)
    xy: np.ndarray  # float64 (R, 2)


def _read_rows(path: Path) -> _Rows:
    with Path(path).open(newline="") as f:
        table = list(csv.reader(f))
    if not table or tuple(table[0]) != COLUMNS:
        raise CorruptInputError(path, "not an rrtrack tracks.csv", f"header {table[0] if table else 'missing'}")
    rows = table[1:]
    try:
        frame = np.array([int(r[0]) for r in rows], np.int64)
        track_id = np.array([int(r[2]) for r in rows], np.int64)
        xy = np.array([[float(r[3]), float(r[4])] for r in rows], np.float64).reshape(-1, 2)
    except (ValueError, IndexError) as exc:
        raise CorruptInputError(path, "a row does not parse", str(exc)) from exc
    return _Rows(rows, frame, track_id, xy)


def _match(prev_ids: np.ndarray, prev_frame: np.ndarray, prev_xy: np.ndarray, cur: _Rows, window: tuple[int, int], *,
           gate_m: float, min_common: int) -> tuple[dict[int, int], list[float]]:
    """Hungarian matching of this segment's tracks (local ids) to the previous one's (global ids)
    over the overlap frames: cost = mean bird's-eye distance over the frames both report."""
    lo, hi = window
    a = (prev_frame >= lo) & (prev_frame < hi)
    b = (cur.frame >= lo) & (cur.frame < hi)
    pos_prev = {(int(f), int(i)): xy for f, i, xy in zip(prev_frame[a], prev_ids[a], prev_xy[a], strict=True)}
    by_cur: dict[int, list[tuple[int, np.ndarray]]] = {}
    for f, i, xy in zip(cur.frame[b], cur.track_id[b], cur.xy[b], strict=True):
        by_cur.setdefault(int(i), []).append((int(f), xy))
    g_ids = sorted({int(i) for i in prev_ids[a]})
    l_ids = sorted(by_cur)
    if not g_ids or not l_ids:
        return {}, []
    big = 1e9
    cost = np.full((len(g_ids), len(l_ids)), big)
    for c, lid in enumerate(l_ids):
        for r, gid in enumerate(g_ids):
            d = [float(np.hypot(*(xy - pos_prev[(f, gid)]))) for f, xy in by_cur[lid] if (f, gid) in pos_prev]
            if len(d) >= min_common and (mean := sum(d) / len(d)) <= gate_m:
                cost[r, c] = mean
    rows, cols = linear_sum_assignment(cost)
    pairs = {l_ids[c]: g_ids[r] for r, c in zip(rows, cols, strict=True) if cost[r, c] < big}
    return pairs, [float(cost[r, c]) for r, c in zip(rows, cols, strict=True) if cost[r, c] < big]


def join_segments(segments: Sequence[Segment], tracks_csvs: Sequence[Path], out_csv: Path, *,
                  gate_m: float = JOIN_GATE_M, min_common_frames: int = JOIN_MIN_COMMON_FRAMES) -> dict[str, object]:
    """Write one tracks.csv as if the recording had not been split.

    Each segment contributes its rows from its own `start` to its `stop`. The first segment's
    ids are kept; in each later one, a track that matches one of the previous segment's over
    the overlap frames [warm_start, start) -- Hungarian on the mean bird's-eye distance over
    the frames both report, within `gate_m` and over at least `min_common_frames` -- takes its
    id; the others get fresh ids above every id used so far, in the order of their own. The
    rows are copied as their segment wrote them, only `track_id` replaced, so the bytes are
    those of `rrtrack run`'s tracks.csv (same header, numbers, line ends).

    Returns:
        {"segments", "rows", "matched", "new", "boundaries": [{"segment", "frame" (its start),
        "overlap_frames", "matched", "new", "ended", "mean_match_m"}]}: at each boundary, tracks
        carried over, tracks of the new segment given a fresh id, and the previous segment's
        tracks seen in the overlap that nothing continued.

    Raises:
        ValueError: segments and CSVs do not pair up, or the segments do not follow each other.
        CorruptInputError: a CSV is not a tracks.csv.
    """
    if len(segments) != len(tracks_csvs) or not segments:
        raise ValueError(f"{len(segments)} segment(s) for {len(tracks_csvs)} tracks CSV(s)")
    for s, t in zip(segments[:-1], segments[1:], strict=True):
        if s.stop != t.start or not t.warm_start <= t.start:
            raise ValueError(f"segments {s.index} and {t.index} do not follow each other: {s} then {t}")
    out_csv = Path(out_csv)
    boundaries: list[dict[str, object]] = []
    # What has been written so far: (global ids, frames, xy) per segment. A segment matches what
    # the output reports over its overlap (its previous segment's own part, or earlier ones'
    # when its warm-up is longer than a segment).
    out_ids: list[np.ndarray] = []
    out_frames: list[np.ndarray] = []
    out_xy: list[np.ndarray] = []
    used_max = 0
    written = 0
    with out_csv.open("w", newline="") as f:
        writer = csv.writer(f)  # the dialect TracksCsvSink writes with
        writer.writerow(COLUMNS)
        for seg, path in zip(segments, tracks_csvs, strict=True):
            cur = _read_rows(path)
            local = sorted({int(i) for i in cur.track_id})
            if not out_ids:
                mapping = {i: i for i in local}
            else:
                window = (seg.warm_start, seg.start)
                prev = (np.concatenate(out_ids), np.concatenate(out_frames), np.concatenate(out_xy))
                pairs, dists = _match(*prev, cur, window, gate_m=gate_m, min_common=min_common_frames)
                fresh = [i for i in local if i not in pairs]
                mapping = {**pairs, **{i: used_max + 1 + k for k, i in enumerate(fresh)}}
                reported = {int(i) for i, fr in zip(cur.track_id, cur.frame, strict=True) if seg.reports(int(fr))}
                seen = {int(i) for i, fr in zip(prev[0], prev[1], strict=True) if window[0] <= fr < window[1]}
                boundaries.append({"segment": seg.index, "frame": seg.start, "overlap_frames": seg.start - seg.warm_start,
                                   "matched": len(pairs), "new": len(reported - set(pairs)),
                                   "ended": len(seen - set(pairs.values())),
                                   "mean_match_m": round(sum(dists) / len(dists), 4) if dists else None})
            used_max = max([used_max, *mapping.values()])
            ids = np.array([mapping[int(i)] for i in cur.track_id], np.int64)
            own = np.array([seg.reports(int(fr)) for fr in cur.frame], bool)
            for row, gid in zip((r for r, keep in zip(cur.text, own, strict=True) if keep), ids[own], strict=True):
                writer.writerow([row[0], row[1], str(gid), *row[3:]])
            written += int(own.sum())
            out_ids.append(ids[own])
            out_frames.append(cur.frame[own])
            out_xy.append(cur.xy[own])
    return {"segments": len(segments), "rows": written,
            "matched": sum(int(b["matched"]) for b in boundaries),  # type: ignore[call-overload]
            "new": sum(int(b["new"]) for b in boundaries),  # type: ignore[call-overload]
            "boundaries": boundaries}
