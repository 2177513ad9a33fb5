"""What a building analyst sees of a batch: `OUTDIR/batch.csv` and two PNG figures beside it.

* `batch.csv`: one row per recording (`BATCH_COLUMNS`): its status (`done`, `skipped`: finished by
  an earlier batch and current, `failed`), frames, duration, distinct tracks, person-seconds,
  most people at once, frames processed per wall-clock second (`fps`, summary.json's `hz`), and
  for a failed one the failure's one line.
* `people_over_time.png`: people present against time from the recording's start, one small
  panel per recording.
* `occupancy.png`: where people were, bird's-eye, in the floor frame: person-seconds per cell,
  one panel per recording, one colour scale for all.

Everything comes from each run folder's `tracks.csv` and `summary.json` (what `rrtrack run`
writes), so the report can be redrawn without running anything again.

Time. `tracks.csv` only has rows for frames where someone was reported, so the frame count and
duration come from `summary.json`. A reported frame lasts until the next frame's timestamp; the
last frame, a frame followed by empty ones (no row tells when the next frame came) and a frame
followed by a pause in the recording (more than `GAP_FACTOR` typical periods) last one median
frame period. The recording's start is frame 0: the first row's stamp less its frame index times
that period (frames before it had nobody, so they have no row to stamp them).
"""

from __future__ import annotations

import csv
import json
import math
import os
import textwrap
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rrtrack.errors import CorruptInputError, InputNotFoundError

BATCH_COLUMNS = ("recording", "input", "status", "frames", "duration_s", "tracks", "person_seconds", "max_people",
                 "fps", "reason")
STATUSES = ("done", "skipped", "failed")
#: The numbers of a row (`recording_stats`' keys), blank in a failed row.
STAT_COLUMNS = ("frames", "duration_s", "tracks", "person_seconds", "max_people", "fps")
_INT_COLUMNS = ("frames", "tracks", "max_people")
#: Frame period when no timestamps tell it (one reported frame, a one-frame recording): the 10 Hz
#: of the sensors rrtrack is made for (DESIGN.md).
DEFAULT_PERIOD_S = 0.1
#: A step between two consecutive frames' stamps longer than this many median periods is a pause
#: in the recording (a stopped and restarted capture, seconds of lost packets): nobody is known to
#: have been there through it, so the frame before counts one median period.
GAP_FACTOR = 5.0
#: Occupancy cell side; grown for all panels alike when a recording spans more than MAX_CELLS cells.
CELL_M = 0.25
MAX_CELLS = 400
#: Panels per figure; past that the figure shows the first ones and says how many more batch.csv has.
MAX_PANELS = 60
#: Reported frames past which a people-over-time panel shows bin means (and maxima), not every step.
MAX_STEPS = 2000
REASON_MAX_CHARS = 500
_DPI = 80
_TRACK_COLUMNS = ("frame", "timestamp_ns", "track_id", "x", "y", "z")


# -- one run folder ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RunFacts:
    """What the report takes from one run folder.

    Attributes:
        frames: frames processed (summary.json), with or without people.
        duration_s: last frame's stamp less the first's (summary.json).
        fps: frames processed per wall-clock second (summary.json `hz`), None when unknown.
        tracks: distinct track ids in tracks.csv.
        frame_start_s: float64 (K,) start of each of the K frames with people, s from the recording's start.
        frame_period_s: float64 (K,) how long each of them counts (see the module docstring).
        frame_people: int64 (K,) rows of tracks.csv in each of them.
        median_period_s: the typical frame period used for last frames and gaps.
        xy_m: float64 (N, 2) every row's track centre x, y in the floor frame (sensor frame without one).
        weight_s: float64 (N,) every row's frame period: a histogram of `xy_m` weighted so is person-seconds.
        floor_frame: True when summary.json gave `floor_from_sensor` and `xy_m` is in the floor frame.
        sensor_xy_m: float64 (2,) the sensor's position in the same frame as `xy_m`.
    """

    frames: int
    duration_s: float
    fps: float | None
    tracks: int
    frame_start_s: np.ndarray
    frame_period_s: np.ndarray
    frame_people: np.ndarray
    median_period_s: float
    xy_m: np.ndarray
    weight_s: np.ndarray
    floor_frame: bool
    sensor_xy_m: np.ndarray

    @property
    def person_seconds(self) -> float:
        return float(np.sum(self.frame_people * self.frame_period_s))

    @property
    def max_people(self) -> int:
        return int(self.frame_people.max()) if self.frame_people.size else 0

    @property
    def end_s(self) -> float:
        """Where the recording's time axis ends: its duration plus a period, or its last reported frame's end."""
        last = float(self.frame_start_s[-1] + self.frame_period_s[-1]) if self.frame_start_s.size else 0.0
        return max(last, self.duration_s + self.median_period_s if self.frames else 0.0)


def read_run(run_dir: Path) -> RunFacts:
    """The facts of one run folder (`tracks.csv` and `summary.json`, as `rrtrack run` writes them).

    Raises:
        InputNotFoundError: the folder has no summary.json or no tracks.csv.
        CorruptInputError: either file cannot be read as what `rrtrack run` writes.
    """
    run_dir = Path(run_dir)
    summary = _read_summary(run_dir / "summary.json")
    frame, stamp_ns, track_id, centres = _read_tracks(run_dir / "tracks.csv")
    frames = _int(summary, "frames", run_dir / "summary.json")
    duration_s = float(summary.get("duration_s") or 0.0)
    fps = _fps(summary, frames)
    fallback = duration_s / (frames - 1) if frames > 1 and duration_s > 0 else DEFAULT_PERIOD_S

    frame_ids, first_row, people = np.unique(frame, return_index=True, return_counts=True)
    start_s, period_s, median_s = _frame_timing(frame_ids, stamp_ns[first_row], fallback_period_s=fallback)
    row_period_s = period_s[np.searchsorted(frame_ids, frame)] if frame.size else np.zeros(0)

    floor_from_sensor = _transform(summary.get("floor_from_sensor"), run_dir / "summary.json")
    if floor_from_sensor is None:
        xy, sensor_xy = centres[:, :2], np.zeros(2)
    else:
        xy = (centres @ floor_from_sensor[:3, :3].T + floor_from_sensor[:3, 3])[:, :2]
        sensor_xy = floor_from_sensor[:2, 3].copy()
    return RunFacts(frames=frames, duration_s=duration_s, fps=fps, tracks=int(np.unique(track_id).size),
                    frame_start_s=start_s, frame_period_s=period_s, frame_people=people.astype(np.int64),
                    median_period_s=median_s, xy_m=xy, weight_s=row_period_s, floor_frame=floor_from_sensor is not None,
                    sensor_xy_m=sensor_xy)


def recording_stats(run_dir: Path) -> dict[str, object]:
    """frames, duration_s, tracks, person_seconds, max_people (most people at once), fps from tracks.csv + summary.json.

    Plain Python numbers (the dict may travel from a Dask worker); `fps` is None when the summary
    does not tell it. Person-seconds is the sum over reported frames of people in the frame times
    the frame's period (see the module docstring); max_people the most rows in one frame.

    Raises:
        InputNotFoundError: the folder has no summary.json or no tracks.csv.
        CorruptInputError: either file cannot be read as what `rrtrack run` writes.
    """
    facts = read_run(run_dir)
    return {"frames": facts.frames, "duration_s": facts.duration_s, "tracks": facts.tracks,
            "person_seconds": facts.person_seconds, "max_people": facts.max_people, "fps": facts.fps}


def _read_summary(path: Path) -> dict[str, Any]:
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputNotFoundError(path, "no summary.json in the run folder", "the run did not finish") from None
    except (OSError, ValueError) as exc:
        raise CorruptInputError(path, "summary.json cannot be read", str(exc).splitlines()[0]) from None
    if not isinstance(summary, dict):
        raise CorruptInputError(path, "summary.json is not a JSON object")
    return summary


def _int(summary: dict[str, Any], key: str, path: Path) -> int:
    value = summary.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
        raise CorruptInputError(path, f"{key!r} is missing or not a count", f"got {value!r}")
    return int(value)


def _fps(summary: dict[str, Any], frames: int) -> float | None:
    hz = summary.get("hz")
    if isinstance(hz, int | float) and not isinstance(hz, bool) and math.isfinite(hz):
        return float(hz)
    wall_s = summary.get("wall_s")
    if isinstance(wall_s, int | float) and not isinstance(wall_s, bool) and wall_s > 0:
        return frames / float(wall_s)
    return None


def _transform(value: Any, path: Path) -> np.ndarray | None:
    if value is None:
        return None
    try:
        m = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        m = np.zeros(0)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise CorruptInputError(path, "floor_from_sensor is not a 4x4 matrix of numbers", f"got {value!r:.80}")
    return m


def _read_tracks(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """frame int64 (N,), timestamp_ns int64 (N,), track_id int64 (N,), centre float64 (N, 3)."""
    try:
        with path.open(newline="", encoding="utf-8") as f:
            header = next(csv.reader(f), None)
    except FileNotFoundError:
        raise InputNotFoundError(path, "no tracks.csv in the run folder", "the run did not finish") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CorruptInputError(path, "tracks.csv cannot be read", str(exc)) from None
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)))
    if header is None:  # a zero-byte file: nobody, like a header alone
        return empty
    header = [h.strip() for h in header]
    missing = [c for c in _TRACK_COLUMNS if c not in header]
    if missing:
        raise CorruptInputError(path, "tracks.csv lacks column(s) " + ", ".join(missing),
                                "expected frame,timestamp_ns,track_id,x,y,z,length,width,height,score")
    cols = [header.index(c) for c in _TRACK_COLUMNS]
    dtype = [(c, np.int64 if i < 3 else np.float64) for i, c in enumerate(_TRACK_COLUMNS)]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # numpy's "input contained no data": a header alone
            rows = np.loadtxt(path, delimiter=",", skiprows=1, usecols=cols, dtype=dtype, ndmin=1, encoding="utf-8")
    except ValueError as exc:  # numpy names the line and the value it could not read
        raise CorruptInputError(path, "tracks.csv has a row that is not numbers", str(exc).splitlines()[0]) from None
    if rows.size == 0:
        return empty
    centres = np.column_stack([rows["x"], rows["y"], rows["z"]])
    return rows["frame"], rows["timestamp_ns"], rows["track_id"], centres


def _frame_timing(frame_ids: np.ndarray, stamps_ns: np.ndarray, *,
                  fallback_period_s: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Start (s from the recording's start) and period of each reported frame, and the median period.

    `frame_ids` int64 (K,) ascending, `stamps_ns` int64 (K,) their stamps. Stamps that do not
    increase with the frame index (a reader without stamps) are replaced by index x period.
    """
    k = frame_ids.size
    if k == 0:
        return np.zeros(0), np.zeros(0), fallback_period_s
    step_frames = np.diff(frame_ids)
    step_s = np.diff(stamps_ns).astype(np.float64) * 1e-9  # differences in int64 first: ns stamps exceed float precision
    stamps_usable = bool(np.all(step_s > 0))
    median_s = float(np.median(step_s / step_frames)) if k > 1 and stamps_usable else fallback_period_s
    if stamps_usable:
        start_s = (stamps_ns - stamps_ns[0]).astype(np.float64) * 1e-9 + float(frame_ids[0]) * median_s
    else:
        start_s = frame_ids.astype(np.float64) * median_s
    period_s = np.full(k, median_s)
    if k > 1:
        step_s = np.diff(start_s)
        next_frame = (step_frames == 1) & (step_s <= GAP_FACTOR * median_s)
        period_s[:-1] = np.where(next_frame, step_s, np.minimum(median_s, step_s))
    return start_s, period_s, median_s


# -- batch.csv -----------------------------------------------------------------------------------------


def write_batch_csv(rows: list[dict[str, object]], path: Path) -> None:
    """OUTDIR/batch.csv, one row per recording (status 'done' | 'skipped' | 'failed'; reason the failure's one line).

    Columns are `BATCH_COLUMNS`; other keys of a row are ignored, missing ones left blank. Counts
    are integers, duration_s, person_seconds and fps have one decimal; a failed row's numbers are
    blank. Text is written on one line (line breaks become spaces; a reason is cut at
    `REASON_MAX_CHARS`) and quoted when it holds a comma or a quote. The file is written beside
    its place and renamed into it, so a reader never sees half of it.

    Raises:
        ValueError: a row's status is not one of `STATUSES`.
    """
    path = Path(path)
    lines = []
    for r in rows:
        status = r.get("status")
        if status not in STATUSES:
            raise ValueError(f"batch row {r.get('recording')!r}: status {status!r} is not one of {', '.join(STATUSES)}")
        lines.append([_cell(c, r.get(c), failed=status == "failed") for c in BATCH_COLUMNS])
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(BATCH_COLUMNS)
        w.writerows(lines)
    os.replace(tmp, path)


def _cell(column: str, value: object, *, failed: bool) -> str:
    if column in STAT_COLUMNS:
        if failed or value is None or value == "":
            return ""
        x = float(value)  # type: ignore[arg-type]
        if not math.isfinite(x):
            return ""
        return str(round(x)) if column in _INT_COLUMNS else f"{x:.1f}"
    text = " ".join(part.strip() for part in str(value if value is not None else "").splitlines() if part.strip())
    if column == "reason" and len(text) > REASON_MAX_CHARS:
        text = text[: REASON_MAX_CHARS - 1] + "…"
    return text


# -- figures -------------------------------------------------------------------------------------------


def _plt():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _capped(runs: list[tuple[str, Path]], max_panels: int) -> tuple[list[tuple[str, Path]], str]:
    if len(runs) <= max_panels:
        return runs, ""
    return runs[:max_panels], f" (first {max_panels} of {len(runs)} recordings; batch.csv lists all)"


def _short(name: str, chars: int) -> str:
    """`name` in at most `chars` characters, cut in the middle (batch names differ at both ends)."""
    if len(name) <= chars:
        return name
    head = (chars - 1) // 2
    return name[:head] + "…" + name[len(name) - (chars - 1 - head):]


def _panels(plt: Any, n: int, cols: int, panel_in: tuple[float, float], *, left: float, right: float, bottom: float,
            gaps_in: tuple[float, float], panel_title_in: float, title: str, sharey: bool = False) -> tuple[Any, list[Any]]:
    """A figure of n panels in `cols` columns, each `panel_in` (w, h) inches, with fixed margins in inches.

    `gaps_in` (across, down) between panels, the down gap holding a panel's tick labels and the
    next one's title, `panel_title_in` tall; the figure's title is wrapped to its width.

    Fixed margins rather than a layout engine: constrained layout measures every tick label of
    every panel and took seconds per figure of 50 panels.
    """
    cols = max(1, min(cols, n))
    rows = math.ceil(n / cols)
    (pw, ph), (wgap, hgap) = panel_in, gaps_in
    width = left + right + cols * pw + (cols - 1) * wgap
    lines = textwrap.wrap(title, max(30, int(width / 0.085)))  # about 0.085 in per character at 10 pt
    top = 0.12 + 0.19 * len(lines) + panel_title_in
    height = top + bottom + rows * ph + (rows - 1) * hgap
    fig, axes = plt.subplots(rows, cols, figsize=(width, height), dpi=_DPI, squeeze=False, sharey=sharey)
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height, top=1 - top / height,
                        wspace=wgap / pw, hspace=hgap / ph)
    fig.suptitle("\n".join(lines), fontsize=10, y=1 - 0.1 / height, va="top")
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_axis_off()
    return fig, flat[:n]


def _save(fig: Any, path: Path) -> Path:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, format="png", dpi=_DPI)
    os.replace(tmp, path)
    return path


def _empty_figure(path: Path, title: str, message: str) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 2), dpi=_DPI)
    ax.set_axis_off()
    ax.text(0.5, 0.5, message, ha="center", va="center", fontsize=10)
    fig.suptitle(title, fontsize=11)
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def _time_unit(end_s: float) -> tuple[float, str]:
    if end_s <= 20 * 60:
        return 1.0, "s"
    if end_s <= 10 * 3600:
        return 60.0, "min"
    return 3600.0, "h"


def _step_curve(facts: RunFacts) -> tuple[np.ndarray, np.ndarray]:
    """Edges (M+1,) and values (M,) of people present against time: each reported frame's count over
    its period, nobody between; the area under it is the recording's person-seconds."""
    start, end = facts.frame_start_s, facts.frame_start_s + facts.frame_period_s
    edges = np.concatenate([[0.0], np.column_stack([start, end]).ravel(), [facts.end_s]])
    values = np.concatenate([[0], np.column_stack([facts.frame_people, np.zeros_like(facts.frame_people)]).ravel()])
    # No zero-width steps (back to back frames) and no step between equal values: an outline
    # drawn from these has no line down to zero at every frame.
    keep = np.diff(edges) > 0
    if not keep.any():  # no frames: an empty axis
        return np.array([0.0, facts.end_s]), np.zeros(1)
    edges, values = np.append(edges[:-1][keep], edges[-1]), values[keep]
    change = np.concatenate([[True], values[1:] != values[:-1]]) if values.size else np.zeros(0, bool)
    return np.append(edges[:-1][change], edges[-1]), values[change].astype(np.float64)


def _binned(edges: np.ndarray, values: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bin edges, mean people and most people of a step curve cut into `bins` equal bins."""
    out = np.linspace(edges[0], edges[-1], bins + 1)
    area = np.concatenate([[0.0], np.cumsum(values * np.diff(edges))])  # person-seconds up to each edge
    mean = np.diff(np.interp(out, edges, area)) / np.diff(out)
    most = np.zeros(bins)
    first = np.clip(np.searchsorted(out, edges[:-1], side="right") - 1, 0, bins - 1)
    last = np.clip(np.searchsorted(out, edges[1:], side="left") - 1, 0, bins - 1)
    keep = values > 0
    np.maximum.at(most, first[keep], values[keep])
    np.maximum.at(most, last[keep], values[keep])
    return out, mean, most


def plot_people_over_time(runs: list[tuple[str, Path]], path: Path, *, max_panels: int = MAX_PANELS) -> Path:
    """One PNG: a panel per recording, people present against time from the recording's start.

    Each panel is the step curve of `tracks.csv` rows per frame (each frame held for its period, so
    the shaded area is the person-seconds of batch.csv), on one people axis shared by all panels and
    the recording's own time axis (s, min or h by its length). A recording of more than `MAX_STEPS`
    reported frames is drawn as the mean people per bin (line) and the most per bin (shade) over
    1000 bins, which a panel a few hundred pixels wide can show. Panels fill 1 to 4 columns by
    their number; past `max_panels` recordings the first ones are drawn and the title says so.

    Args:
        runs: (recording name, run folder) pairs, in the order to draw.
        path: the PNG to write.
        max_panels: most panels in the figure.

    Returns:
        `path`.

    Raises:
        InputNotFoundError, CorruptInputError: a run folder's files (see `read_run`).
    """
    title = "People present over time (tracks.csv rows per frame)"
    if not runs:
        return _empty_figure(path, title, "no finished recording to plot")
    shown, more = _capped(list(runs), max_panels)
    facts = [read_run(d) for _, d in shown]
    plt = _plt()
    from matplotlib.ticker import MaxNLocator

    n = len(shown)
    binned_any = any(f.frame_people.size > MAX_STEPS for f in facts)
    cols = 1 if n <= 3 else 2 if n <= 10 else 3 if n <= 24 else 4 if n <= 40 else 5
    panel_w = {1: 8.5, 2: 5.6, 3: 4.4, 4: 3.6}.get(cols, 3.0)
    units = {_time_unit(f.end_s)[1] for f in facts}
    unit_each = len(units) > 1  # one unit for all goes in the figure's x label
    fig, axes = _panels(plt, n, cols, (panel_w, 2.2 if n <= 3 else 1.35), left=0.65, right=0.2, bottom=0.55,
                        gaps_in=(0.3, 0.62 if unit_each else 0.5), panel_title_in=0.22, sharey=True,
                        title=title + more + ("; long recordings: line = mean per bin, shade = most per bin" if binned_any else ""))
    top = max([f.max_people for f in facts] + [1])
    chars = int(panel_w / 0.062)
    for ax, (name, _), f in zip(axes, shown, facts):
        edges, values = _step_curve(f)
        scale, unit = _time_unit(float(edges[-1]))
        if f.frame_people.size > MAX_STEPS:
            bin_edges, mean, most = _binned(edges, values, 1000)
            ax.stairs(most, bin_edges / scale, fill=True, color="tab:blue", alpha=0.25, lw=0)
            ax.stairs(mean, bin_edges / scale, color="tab:blue", lw=0.9)
        else:
            ax.stairs(values, edges / scale, fill=True, color="tab:blue", alpha=0.35, lw=0)
            ax.stairs(values, edges / scale, color="tab:blue", lw=0.8)
        ax.set_xlim(0, edges[-1] / scale if edges[-1] > 0 else 1)
        ax.set_ylim(0, top * 1.1)
        ax.yaxis.set_major_locator(MaxNLocator(nbins=4, integer=True))
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
        ax.tick_params(labelsize=7, pad=1.5)
        if unit_each:
            ax.set_xlabel(unit, fontsize=7, labelpad=0)
        ax.grid(alpha=0.3, lw=0.5)
        note = "no frames" if not f.frames else f"{f.person_seconds:.1f} person-s, at most {f.max_people}"
        ax.set_title(_short(name, chars - len(note) - 2) + ": " + note, fontsize=8, loc="left", pad=3)
    fig.supylabel("people present", fontsize=9, x=0.12 / fig.get_figwidth())
    x_label = "time from the recording's start" + ("" if unit_each else f" ({units.pop()})")
    fig.supxlabel(x_label, fontsize=9, y=0.08 / fig.get_figheight(), va="bottom")
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


@dataclass(frozen=True, slots=True)
class Occupancy:
    """A bird's-eye histogram of one recording's track centres.

    Attributes:
        person_s: float64 (nx, ny) person-seconds per cell, `person_s[i, j]` over x in
            `x_edges[i:i+2]` and y in `y_edges[j:j+2]`.
        x_edges: float64 (nx + 1,) metres. y_edges: float64 (ny + 1,) metres.
        floor_frame: True for the floor frame, False for the sensor frame's x, y.
        sensor_xy_m: float64 (2,) the sensor's position.
    """

    person_s: np.ndarray
    x_edges: np.ndarray
    y_edges: np.ndarray
    floor_frame: bool
    sensor_xy_m: np.ndarray


def occupancy(facts: RunFacts, *, cell_m: float = CELL_M, margin_m: float = 0.5, min_span_m: float = 4.0) -> Occupancy:
    """Person-seconds per `cell_m` square cell, over the track centres and the sensor plus a margin.

    Cells are aligned on multiples of `cell_m`; the grid spans at least `min_span_m` each way.
    Every row counts its frame's period, so the cells add up to the recording's person-seconds.
    """
    pts = np.vstack([facts.xy_m, facts.sensor_xy_m[None, :]])
    lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
    short = np.maximum(min_span_m - (hi - lo), 0.0) / 2
    lo, hi = lo - short, hi + short
    lo = np.floor(lo / cell_m) * cell_m
    hi = np.ceil(hi / cell_m) * cell_m
    nx, ny = (np.round((hi - lo) / cell_m).astype(int)).tolist()
    x_edges = lo[0] + cell_m * np.arange(nx + 1)
    y_edges = lo[1] + cell_m * np.arange(ny + 1)
    grid, _, _ = np.histogram2d(facts.xy_m[:, 0], facts.xy_m[:, 1], bins=[x_edges, y_edges], weights=facts.weight_s)
    return Occupancy(grid, x_edges, y_edges, facts.floor_frame, facts.sensor_xy_m)


def plot_occupancy(runs: list[tuple[str, Path]], path: Path, *, cell_m: float = CELL_M, max_panels: int = MAX_PANELS) -> Path:
    """One PNG: bird's-eye occupancy, person-seconds per floor cell, a panel per recording, one colour scale.

    Each panel is a 2D histogram of the recording's track centres in its floor frame (z up, origin
    under the sensor: `floor_from_sensor` of summary.json), each row weighted by its frame's period,
    on a logarithmic colour scale shared by all panels (a person standing for an hour and one
    walking through are both visible); the triangle is the sensor. A recording whose summary has
    no `floor_from_sensor` is drawn in sensor x, y and its title says so. All panels use one
    cell size (`cell_m`, grown so no panel exceeds `MAX_CELLS` cells a side) and equal axes, each
    its own extent (recordings are in different rooms). Past `max_panels` recordings the first
    ones are drawn and the title says so.

    Args:
        runs: (recording name, run folder) pairs, in the order to draw.
        path: the PNG to write.
        cell_m: cell side in metres.
        max_panels: most panels in the figure.

    Returns:
        `path`.

    Raises:
        InputNotFoundError, CorruptInputError: a run folder's files (see `read_run`).
    """
    title = "Where people were (bird's-eye"
    if not runs:
        return _empty_figure(path, title + ")", "no finished recording to plot")
    shown, more = _capped(list(runs), max_panels)
    facts = [read_run(d) for _, d in shown]
    spans = [float(np.ptp(np.vstack([f.xy_m, f.sensor_xy_m[None]]), axis=0).max()) for f in facts]
    cell = max(cell_m, max(spans) / MAX_CELLS)
    grids = [occupancy(f, cell_m=cell) for f in facts]
    plt = _plt()
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

    positive = np.concatenate([g.person_s[g.person_s > 0] for g in grids])
    if positive.size and positive.max() > positive.min() * 1.001:
        norm: Normalize = LogNorm(vmin=float(positive.min()), vmax=float(positive.max()))
        scale_note = "log scale"
    else:
        norm, scale_note = Normalize(vmin=0.0, vmax=float(positive.max()) if positive.size else 1.0), "linear scale"
    sensor_frame = sum(not f.floor_frame for f in facts)
    if sensor_frame == 0:
        where = "floor frame"
    elif sensor_frame == len(facts):
        where = "sensor x-y: no floor_from_sensor in summary.json"
    else:
        where = f"floor frame; {sensor_frame} of {len(facts)} in sensor x-y (no floor_from_sensor)"
    n = len(shown)
    size = 4.6 if n == 1 else 3.4 if n <= 4 else 2.8 if n <= 9 else 2.2
    mixed = 0 < sensor_frame < len(facts)  # then each sensor-frame panel says so
    title_in = 0.36 if mixed else 0.22
    # Panels shaped like the typical recording's extent (a corridor is long and thin), within 1:2 and 2:1.
    aspect = float(np.clip(np.median([g.person_s.shape[1] / g.person_s.shape[0] for g in grids]), 0.5, 2.0))
    panel = (size, size * aspect) if aspect <= 1 else (size / aspect, size)
    fig, axes = _panels(plt, n, min(8, math.ceil(math.sqrt(n))), panel, left=0.6, right=1.5, bottom=0.5,
                        gaps_in=(0.45, 0.3 + title_in), panel_title_in=title_in, title=f"{title}, {where}; ▲ sensor){more}")
    cmap = plt.get_cmap("viridis").with_extremes(bad=(1, 1, 1, 0))
    chars = int(panel[0] / 0.062)
    image = None
    for ax, (name, _), f, g in zip(axes, shown, facts, grids):
        ax.set_facecolor("0.92")
        image = ax.imshow(np.ma.masked_equal(g.person_s.T, 0.0), origin="lower", cmap=cmap, norm=norm,
                          extent=(g.x_edges[0], g.x_edges[-1], g.y_edges[0], g.y_edges[-1]), interpolation="nearest")
        ax.plot(*g.sensor_xy_m, marker="^", color="crimson", ms=7, mec="k", mew=0.6, ls="none")
        if not f.xy_m.size:
            ax.text(0.5, 0.2, "nobody tracked", transform=ax.transAxes, ha="center", va="center", fontsize=8, color="0.3")
        ax.set_aspect("equal")
        ax.xaxis.set_major_locator(MaxNLocator(nbins=4))
        ax.yaxis.set_major_locator(MaxNLocator(nbins=4))
        ax.tick_params(labelsize=7, pad=1.5)
        note = f"{f.person_seconds:.1f} person-s"
        if mixed:
            ax.set_title(f"{_short(name, chars)}\n{note}" + ("" if f.floor_frame else ", sensor x-y"), fontsize=8, pad=3)
        else:
            ax.set_title(f"{_short(name, chars - len(note) - 2)}: {note}", fontsize=8, pad=3)
    if image is not None:
        w, h = fig.get_figwidth(), fig.get_figheight()
        bar_h = min(h - 1.6, max(2.0, 0.6 * h))
        cax = fig.add_axes((1 - 1.3 / w, (h - bar_h) / 2 / h, 0.16 / w, bar_h / h))
        bar = fig.colorbar(image, cax=cax)
        if isinstance(norm, LogNorm):  # plain numbers (0.1, 0.2, 0.5, 1 ...) rather than 2x10^-1
            decades = math.log10(norm.vmax / norm.vmin)
            bar.ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0) if decades <= 4 else (1.0,)))
            bar.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            bar.ax.yaxis.set_minor_formatter(NullFormatter())
        bar.set_label(f"person-seconds per {cell:g} m cell ({scale_note})", fontsize=8)
        bar.ax.tick_params(labelsize=7)
    fig.supxlabel("x (m)", fontsize=9, y=0.08 / fig.get_figheight(), va="bottom")
    fig.supylabel("y (m)", fontsize=9, x=0.12 / fig.get_figwidth())
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


# -- the report ----------------------------------------------------------------------------------------


def write_report(outdir: Path, rows: list[dict[str, object]]) -> list[Path]:
    """batch.csv plus the two PNGs (people_over_time.png, occupancy.png) beside it; plots only the rows with status done/skipped whose run folder has a tracks.csv.

    A row's run folder is `outdir / row["recording"]`; it is plotted when it holds summary.json
    too (without it the frames and duration are unknown). A plotted row without its numbers gets
    them from the folder (`recording_stats`); rows are otherwise written as given. With nothing to plot the figures say so, rather than leaving
    a previous batch's figures beside a new batch.csv.

    Returns:
        [batch.csv, people_over_time.png, occupancy.png] paths.

    Raises:
        ValueError: a row's status is not one of `STATUSES`.
        InputNotFoundError, CorruptInputError: a plotted run folder's files cannot be read.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    filled: list[dict[str, object]] = []
    runs: list[tuple[str, Path]] = []
    for r in rows:
        r = dict(r)
        run_dir = outdir / str(r.get("recording", ""))
        # summary.json too: without it a folder's frames and duration are unknown (the run did not finish)
        has_run = (r.get("status") in ("done", "skipped") and bool(r.get("recording")) and (run_dir / "tracks.csv").is_file()
                   and (run_dir / "summary.json").is_file())
        if has_run and any(r.get(c) in (None, "") for c in STAT_COLUMNS if c != "fps"):
            r = {**recording_stats(run_dir), **{k: v for k, v in r.items() if v not in (None, "")}}
        if has_run:
            runs.append((str(r["recording"]), run_dir))
        filled.append(r)
    csv_path = outdir / "batch.csv"
    write_batch_csv(filled, csv_path)
    return [csv_path, plot_people_over_time(runs, outdir / "people_over_time.png"),
            plot_occupancy(runs, outdir / "occupancy.png")]
