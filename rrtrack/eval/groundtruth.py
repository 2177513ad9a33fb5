"""Ground truth from four sources, as one structure; reported tracks from a tracks CSV.

Readers (all return a `GroundTruth`, a mapping frame -> `TruthFrame`):

* `read_truth_csv`: the ground-truth CSV, the tracks CSV's columns with `visible_points` in
  place of `score` (`frame,timestamp_ns,track_id,x,y,z,length,width,height,visible_points`).
* `read_sim_mcap`: the ground-truth channel of a simulated recording (`/rrtrack/ground_truth`,
  one JSON message per sweep, `rrtrack.sim.groundtruth.json_payload`).
* `read_openpcdet_labels`: an OpenPCDet "custom" label folder (`labels/<stamp>.txt`, lines
  `x y z dx dy dz heading class`). Frames are numbered like `rrtrack.io.arrays` numbers the
  `points/` files: by sorted file name. The labels carry no track ids and no point counts:
  every box is required, and `has_ids` is False (each box gets an id of its own, so identity
  metrics are not computed); `link_ids` derives ids by linking boxes frame to frame, on request.
* `read_kitti_tracking`: a KITTI tracking `label_02/<seq>.txt`. Only `Pedestrian` rows are
  kept (`DontCare`, `Person` (sitting) and every other type are ignored); the bird's-eye plane
  is the camera's x-z plane, so `xy` holds (x_cam, z_cam).

`load_ground_truth(path)` picks the reader from the path. People with fewer than
`min_visible_points` visible returns are optional: matching one is neither a hit nor
a false alarm, missing one is not a miss.
"""

from __future__ import annotations

import csv
import json
import math
import struct
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from rrtrack.errors import CorruptInputError, EmptyInputError, InputNotFoundError, UnknownFormatError

MIN_VISIBLE_POINTS = 10
GROUND_TRUTH_TOPIC = "/rrtrack/ground_truth"  # rrtrack.sim.record.GROUND_TRUTH_TOPIC
KITTI_PERIOD_NS = 100_000_000  # KITTI tracking sequences are 10 Hz
PEDESTRIAN_CLASSES = frozenset({"pedestrian", "person", "people", "human"})

Truth = Mapping[int, "TruthFrame"]
Reports = dict[int, tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True, slots=True, eq=False)
class TruthFrame:
    """The people of one frame (G rows).

    Unpacks as `ids, xy, optional = frame`, the tuple `rrtrack.eval.match.score` takes.

    Attributes:
        ids: int64 (G,) person ids (unique per box when the source has none, see `has_ids`).
        xy: float64 (G, 2) bird's-eye box centre, metres (sensor x-y; camera x-z for KITTI).
        optional: bool (G,) people that need not be found (too few visible points).
        z: float64 (G,) vertical box-centre coordinate, up positive, or None when unknown.
        size_m: float64 (G, 3) length, width, height, or None when unknown.
        visible_points: int64 (G,) returns on the person, or None when unknown.
        stamp_ns: the frame's stamp, or None when unknown.
    """

    ids: np.ndarray
    xy: np.ndarray
    optional: np.ndarray
    z: np.ndarray | None = None
    size_m: np.ndarray | None = None
    visible_points: np.ndarray | None = None
    stamp_ns: int | None = None

    def __post_init__(self) -> None:
        g = self.xy.shape[0]
        if self.xy.shape != (g, 2) or self.ids.shape != (g,) or self.optional.shape != (g,):
            raise ValueError(f"TruthFrame: ids {self.ids.shape}, xy {self.xy.shape}, optional {self.optional.shape} disagree")

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.ids, self.xy, self.optional))

    @property
    def count(self) -> int:
        return int(self.xy.shape[0])

    @classmethod
    def empty(cls, *, stamp_ns: int | None = None) -> TruthFrame:
        return cls(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, bool), stamp_ns=stamp_ns)


@dataclass(frozen=True, eq=False)
class GroundTruth(Mapping[int, TruthFrame]):
    """frame -> TruthFrame, plus what is known about the source.

    Attributes:
        frames: frame index -> its people; a labelled frame without people is an empty frame.
        source: the path read.
        format: "csv", "sim-mcap", "openpcdet" or "kitti".
        has_ids: whether `ids` are person identities across frames (False: identity metrics
            are not computed).
        plane: the axes `xy` holds, in words.
        num_frames: frames of the sequence (labelled or not) when the source says so.
    """

    frames: dict[int, TruthFrame]
    source: str = ""
    format: str = ""
    has_ids: bool = True
    plane: str = "sensor x-y"
    num_frames: int | None = None
    notes: tuple[str, ...] = field(default=())

    def __getitem__(self, frame: int) -> TruthFrame:
        return self.frames[frame]

    def __iter__(self) -> Iterator[int]:
        return iter(self.frames)

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def rows(self) -> int:
        return sum(f.count for f in self.frames.values())

    def frame_range(self) -> range:
        """Every frame of the sequence: 0 .. num_frames (or the last labelled frame)."""
        last = max(self.frames, default=-1) + 1
        return range(max(self.num_frames or 0, last))


def _frame(rows: list[dict[str, Any]], *, min_visible_points: int, stamp_ns: int | None = None) -> TruthFrame:
    """A TruthFrame from row dicts (keys: id, x, y; optional z, length, width, height, visible)."""
    if not rows:
        return TruthFrame.empty(stamp_ns=stamp_ns)
    ids = np.array([r["id"] for r in rows], np.int64)
    xy = np.array([[r["x"], r["y"]] for r in rows], np.float64).reshape(-1, 2)
    z = np.array([r["z"] for r in rows], np.float64) if all("z" in r for r in rows) else None
    size = (np.array([[r["length"], r["width"], r["height"]] for r in rows], np.float64)
            if all("length" in r for r in rows) else None)
    visible = np.array([r["visible"] for r in rows], np.int64) if all("visible" in r for r in rows) else None
    optional = visible < min_visible_points if visible is not None else np.zeros(len(rows), bool)
    return TruthFrame(ids, xy, optional, z, size, visible, stamp_ns)


def _number(text: str | None, *, where: str, column: str, kind: Callable[[str], Any] = float) -> Any:
    try:
        value = kind(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise CorruptInputError(where, f"bad {column} value {text!r}", "expected a number") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise CorruptInputError(where, f"{column} is {text!r}", "expected a finite number")
    return value


def _int(text: str | None, *, where: str, column: str) -> int:
    value = _number(text, where=where, column=column)
    if value != int(value):
        raise CorruptInputError(where, f"bad {column} value {text!r}", "expected an integer")
    return int(value)


def _rows(path: Path, required: tuple[str, ...]) -> list[dict[str, str]]:
    if not path.exists():
        raise InputNotFoundError(path, "no such file")
    if not path.is_file():
        raise UnknownFormatError(path, "is a folder, not a CSV file")
    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            fields = reader.fieldnames
            if fields is None:
                raise EmptyInputError(path, "empty file", f"expected a header {','.join(required)},...")
            missing = [c for c in required if c not in fields]
            if missing:
                raise CorruptInputError(path, f"missing column(s) {', '.join(missing)}", f"header is {','.join(fields)}")
            return list(reader)
    except UnicodeDecodeError as exc:
        raise CorruptInputError(path, "not a text CSV file", str(exc)) from None
    except csv.Error as exc:
        raise CorruptInputError(path, "not a readable CSV file", str(exc)) from None


def read_truth_csv(path: str | Path, *, min_visible_points: int = MIN_VISIBLE_POINTS) -> GroundTruth:
    """Ground truth from a ground-truth CSV (the columns listed in the module docstring).

    `z`, `length`, `width`, `height`, `visible_points` and `timestamp_ns` are used when the
    columns are there; without `visible_points` every person is required.

    Raises:
        InputNotFoundError, EmptyInputError (no header or no rows), CorruptInputError (a
        missing column or a value that is not a number, with its line).
    """
    path = Path(path)
    table = _rows(path, ("frame", "track_id", "x", "y"))
    if not table:
        raise EmptyInputError(path, "no ground-truth rows", "the CSV holds only its header")
    extra = [c for c in ("z", "length", "width", "height") if c in table[0]]
    by_frame: dict[int, list[dict[str, Any]]] = {}
    stamps: dict[int, int] = {}
    for line, r in enumerate(table, start=2):
        where = f"{path}:{line}"
        frame = _int(r["frame"], where=where, column="frame")
        if frame < 0:
            raise CorruptInputError(where, f"negative frame {frame}")
        row: dict[str, Any] = {"id": _int(r["track_id"], where=where, column="track_id"),
                               "x": _number(r["x"], where=where, column="x"), "y": _number(r["y"], where=where, column="y")}
        for c in extra:
            row[c] = _number(r[c], where=where, column=c)
        if r.get("visible_points") not in (None, ""):
            row["visible"] = _int(r["visible_points"], where=where, column="visible_points")
        if r.get("timestamp_ns") not in (None, ""):
            stamps[frame] = _int(r["timestamp_ns"], where=where, column="timestamp_ns")
        by_frame.setdefault(frame, []).append(row)
    frames = {f: _frame(rows, min_visible_points=min_visible_points, stamp_ns=stamps.get(f)) for f, rows in sorted(by_frame.items())}
    return GroundTruth(frames, str(path), "csv", True, "sensor x-y")


def load_truth(path: str | Path, *, min_visible_points: int = MIN_VISIBLE_POINTS) -> GroundTruth:
    """frame -> (person ids, xy (G, 2), optional (G,) bool) from a ground-truth CSV.

    People with fewer than `min_visible_points` returns are optional. Kept for the
    callers of the first evaluator: the same as `read_truth_csv`.
    """
    return read_truth_csv(path, min_visible_points=min_visible_points)


def load_reports(path: str | Path) -> Reports:
    """frame -> (track ids, xy (R, 2)) from a tracks CSV.

    Raises:
        InputNotFoundError, EmptyInputError (no header), CorruptInputError (a missing column or
        a value that is not a number). A CSV with a header and no rows is a run that reported
        nobody: an empty mapping.
    """
    path = Path(path)
    table = _rows(path, ("frame", "track_id", "x", "y"))
    out: dict[int, list[tuple[int, float, float]]] = {}
    for line, r in enumerate(table, start=2):
        where = f"{path}:{line}"
        out.setdefault(_int(r["frame"], where=where, column="frame"), []).append(
            (_int(r["track_id"], where=where, column="track_id"), _number(r["x"], where=where, column="x"),
             _number(r["y"], where=where, column="y")))
    return {f: (np.array([v[0] for v in vals], np.int64), np.array([[v[1], v[2]] for v in vals], np.float64).reshape(-1, 2))
            for f, vals in sorted(out.items())}


def read_sim_mcap(path: str | Path, *, topic: str = GROUND_TRUTH_TOPIC, min_visible_points: int = MIN_VISIBLE_POINTS) -> GroundTruth:
    """Ground truth from the JSON ground-truth channel of a simulated recording.

    Every message is one sweep (`frame`, `timestamp_ns`, `people`); a sweep without people is
    an empty frame. All people count as people, also case 6's bystanders (`tracked` false), as
    in the recording's CSV.

    Raises:
        InputNotFoundError, CorruptInputError (not an MCAP, damaged, or a message that is not
        the ground-truth JSON), EmptyInputError (no message on `topic`).
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(path, "no such file")
    frames: dict[int, TruthFrame] = {}
    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            for _, channel, message in reader.iter_messages(topics=[topic], log_time_order=False):
                where = f"{path} ({topic} @ {message.log_time})"
                try:
                    payload = json.loads(message.data)
                    people = payload["people"]
                    frame = int(payload["frame"])
                    stamp = int(payload.get("timestamp_ns", message.log_time))
                    rows = [{"id": int(p["track_id"]), "x": float(p["x"]), "y": float(p["y"]), "z": float(p["z"]),
                             "length": float(p["length"]), "width": float(p["width"]), "height": float(p["height"]),
                             "visible": int(p["visible_points"])} for p in people]
                except (ValueError, KeyError, TypeError) as exc:
                    raise CorruptInputError(where, "not a ground-truth message", f"{type(exc).__name__}: {exc}") from None
                frames[frame] = _frame(rows, min_visible_points=min_visible_points, stamp_ns=stamp)
    except (McapError, EOFError, OSError, AssertionError, struct.error) as exc:
        raise CorruptInputError(path, "not a readable MCAP file", f"{type(exc).__name__}: {exc}") from None
    if not frames:
        raise EmptyInputError(path, f"no message on {topic}", "only simulated recordings (`rrtrack sim`) carry ground truth")
    return GroundTruth(dict(sorted(frames.items())), str(path), "sim-mcap", True, "sensor x-y", max(frames) + 1)


def _labels_folder(path: Path) -> Path:
    if (path / "labels").is_dir():
        return path / "labels"
    return path


def _point_stem(path: Path) -> str:
    """`1745710467.843699455.npy` -> `1745710467.843699455` (as `rrtrack.io.arrays` names frames)."""
    for suffix in (".pcd.bin", ".bin", ".npy"):
        if path.name.endswith(suffix):
            return path.name[: -len(suffix)]
    return path.stem


def read_openpcdet_labels(path: str | Path) -> GroundTruth:
    """Ground truth from an OpenPCDet custom label folder (the sequence folder or its labels/).

    Frames are numbered 0.. in the order of the sorted `points/` file names beside `labels/`
    (how `rrtrack.io.arrays` numbers them); without `points/`, by sorted label file names.
    A points file without a label file counts as a frame without people. Only pedestrian
    classes are kept; every box is required (no point counts); each box gets an id of its own
    and `has_ids` is False (see `link_ids`).

    Raises:
        InputNotFoundError, EmptyInputError (no label files), CorruptInputError (a line that is
        not `x y z dx dy dz heading class`).
    """
    from rrtrack.io.arrays import stamp_from_name

    path = Path(path)
    if not path.is_dir():
        raise InputNotFoundError(path, "no such folder")
    labels = _labels_folder(path)
    files = sorted(p for p in labels.iterdir() if p.is_file() and p.suffix == ".txt")
    if not files:
        raise EmptyInputError(labels, "no label .txt files", "expected labels/<stamp>.txt (OpenPCDet custom layout)")
    points = labels.parent / "points"
    if points.is_dir():
        point_files = sorted(p for p in points.iterdir() if p.is_file() and p.suffix in (".npy", ".bin"))
        index = {_point_stem(p): i for i, p in enumerate(point_files)}
        orphans = [p.name for p in files if p.stem not in index]
        if orphans:
            raise CorruptInputError(labels, f"{len(orphans)} label file(s) without a points file, e.g. {orphans[0]}",
                                    "labels/<stamp>.txt must pair with points/<stamp>.npy|bin")
        numbered: list[tuple[int, Path | None]] = sorted((index[p.stem], p) for p in files)
        labelled = {p.stem for p in files}
        numbered += [(i, None) for stem, i in index.items() if stem not in labelled]
        numbered.sort(key=lambda item: item[0])
    else:
        numbered = list(enumerate(files))
    frames: dict[int, TruthFrame] = {}
    next_id = 1
    for frame, file in numbered:
        rows = []
        if file is None:
            frames[frame] = TruthFrame.empty(stamp_ns=stamp_from_name(_point_stem(point_files[frame])))
            continue
        try:
            text = file.read_text()
        except UnicodeDecodeError as exc:
            raise CorruptInputError(file, "not a text label file", str(exc)) from None
        for line_no, line in enumerate(text.splitlines(), start=1):
            parts = line.split()
            if not parts:
                continue
            where = f"{file}:{line_no}"
            if len(parts) != 8:
                raise CorruptInputError(where, f"{len(parts)} fields", "expected `x y z dx dy dz heading class`")
            if parts[7].lower() not in PEDESTRIAN_CLASSES:
                continue
            x, y, z, dx, dy, dz = (_number(v, where=where, column=c) for v, c in zip(parts[:6], ("x", "y", "z", "dx", "dy", "dz")))
            rows.append({"id": next_id, "x": x, "y": y, "z": z, "length": dx, "width": dy, "height": dz})
            next_id += 1
        frames[frame] = _frame(rows, min_visible_points=0, stamp_ns=stamp_from_name(file.stem))
    num = len(point_files) if points.is_dir() else len(files)
    return GroundTruth(frames, str(path), "openpcdet", False, "sensor x-y", num,
                       ("no track ids in OpenPCDet labels: identity metrics need `link_ids`",))


def read_kitti_tracking(path: str | Path) -> GroundTruth:
    """Ground truth from a KITTI tracking label file (`label_02/<seq>.txt`).

    Keeps `Pedestrian` rows. Camera frame (x right, y down, z forward): `xy` = (x_cam, z_cam),
    `z` = the box centre's height (-y_cam + h/2, KITTI's y is the bottom centre, pointing down),
    `size_m` = (l, w, h). Every pedestrian is required. Stamps: 10 Hz from frame 0.

    Raises:
        InputNotFoundError, EmptyInputError (no rows), CorruptInputError (a line with other
        than 17 fields, or numbers that are not numbers).
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(path, "no such file")
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise CorruptInputError(path, "not a text label file", str(exc)) from None
    by_frame: dict[int, list[dict[str, Any]]] = {}
    last = -1
    for line_no, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        where = f"{path}:{line_no}"
        if len(parts) not in (17, 18):  # 18: a score column (tracker output in the same format)
            raise CorruptInputError(where, f"{len(parts)} fields",
                                    "expected KITTI tracking `frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y`")
        frame = _int(parts[0], where=where, column="frame")
        last = max(last, frame)
        if parts[2] != "Pedestrian":
            continue
        h, w, length, x, y, z = (_number(v, where=where, column=c) for v, c in zip(parts[10:16], ("h", "w", "l", "x", "y", "z")))
        by_frame.setdefault(frame, []).append({"id": _int(parts[1], where=where, column="track_id"), "x": x, "y": z,
                                               "z": h / 2 - y, "length": length, "width": w, "height": h})
    if last < 0:
        raise EmptyInputError(path, "no label rows")
    frames = {f: _frame(by_frame.get(f, []), min_visible_points=0, stamp_ns=f * KITTI_PERIOD_NS) for f in range(last + 1)}
    return GroundTruth(frames, str(path), "kitti", True, "camera x-z", last + 1)


def _looks_like_kitti(path: Path) -> bool:
    try:
        with path.open() as f:
            for line in f:
                parts = line.split()
                if parts:
                    return len(parts) in (17, 18) and parts[0].isdigit() and parts[1].lstrip("-").isdigit()
    except (OSError, UnicodeDecodeError):
        return False
    return False


def load_ground_truth(path: str | Path, *, min_visible_points: int = MIN_VISIBLE_POINTS) -> GroundTruth:
    """Ground truth from any supported source, the reader picked from the path.

    `*.csv` -> `read_truth_csv`; `*.mcap` -> `read_sim_mcap`; a folder with `labels/` (or a
    `labels/` folder) -> `read_openpcdet_labels`; a `*.txt` whose lines have KITTI tracking's
    17 fields -> `read_kitti_tracking`.

    Raises:
        InputNotFoundError: nothing at `path`.
        UnknownFormatError: no reader recognises it.
        EmptyInputError, CorruptInputError: from the reader.
    """
    path = Path(path)
    if not path.exists():
        raise InputNotFoundError(path, "no such file or folder")
    if path.is_dir():
        if (path / "labels").is_dir() or (path.name == "labels" and any(path.glob("*.txt"))):
            return read_openpcdet_labels(path)
        if (path / "label_02").is_dir():
            raise UnknownFormatError(path, "a KITTI tracking folder", "give one sequence: label_02/<seq>.txt")
        raise UnknownFormatError(path, "folder is not a ground-truth layout", "expected labels/<stamp>.txt (OpenPCDet)")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return read_truth_csv(path, min_visible_points=min_visible_points)
    if suffix == ".mcap":
        return read_sim_mcap(path, min_visible_points=min_visible_points)
    if suffix == ".txt":
        if path.stat().st_size == 0:
            raise EmptyInputError(path, "empty file")
        if _looks_like_kitti(path):
            return read_kitti_tracking(path)
        raise UnknownFormatError(path, "text file is not KITTI tracking labels",
                                 "expected lines `frame track_id type ... rotation_y` (17 fields)")
    raise UnknownFormatError(path, f"unknown ground-truth file type {suffix or '(none)'}",
                             "give a ground-truth .csv, a simulated .mcap, an OpenPCDet folder or a KITTI label_02/<seq>.txt")


def link_ids(truth: GroundTruth, *, gate_m: float = 1.0, max_gap_frames: int = 5) -> GroundTruth:
    """Person ids for ground truth without them, by linking boxes frame to frame.

    Hungarian matching of each frame's boxes to the last position of every live id, within
    `gate_m` (metres, bird's-eye); an id not seen for more than `max_gap_frames` frames ends.
    A box left over starts a new id. Good for sparse scenes (one or two people apart); people
    who cross closer than the gate may swap ids, so identity metrics on linked ids are only as
    good as this guess.
    """
    live: dict[int, tuple[np.ndarray, int]] = {}  # id -> (last xy, last frame)
    next_id = 1
    out: dict[int, TruthFrame] = {}
    for frame in sorted(truth.frames):
        tf = truth.frames[frame]
        live = {i: v for i, v in live.items() if frame - v[1] <= max_gap_frames + 1}
        ids = np.zeros(tf.count, np.int64)
        taken = np.zeros(tf.count, bool)
        if live and tf.count:
            keys = list(live)
            last = np.array([live[k][0] for k in keys])
            cost = np.linalg.norm(last[:, None, :] - tf.xy[None, :, :], axis=2)
            cost = np.where(cost <= gate_m, cost, 1e6)
            for r, c in zip(*linear_sum_assignment(cost)):
                if cost[r, c] < 1e6:
                    ids[c], taken[c] = keys[r], True
        for c in np.flatnonzero(~taken):
            ids[c], next_id = next_id, next_id + 1
        for c in range(tf.count):
            live[int(ids[c])] = (tf.xy[c].copy(), frame)
        out[frame] = TruthFrame(ids, tf.xy, tf.optional, tf.z, tf.size_m, tf.visible_points, tf.stamp_ns)
    notes = (*truth.notes, f"ids linked frame to frame (gate {gate_m:g} m, gaps up to {max_gap_frames} frames)")
    return GroundTruth(out, truth.source, truth.format, True, truth.plane, truth.num_frames, notes)
