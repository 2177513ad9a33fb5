"""Person ground truth per frame: box, visible point count, action; as CSV and JSON.

The box is the axis-aligned box of the person's whole body at the frame's time (also the parts
the sensor cannot see), in the sensor frame. `visible_points` counts the returns that hit the
person (mixed pixels excluded: they lie between the person and the background). The CSV
has the tracks CSV's columns with `visible_points` in place of `score`:
`frame,timestamp_ns,track_id,x,y,z,length,width,height,visible_points`.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TextIO

import numpy as np

from rrtrack.sim.raycast import SceneSnapshot, person_label
from rrtrack.sim.scene import Scenario

CSV_COLUMNS = ("frame", "timestamp_ns", "track_id", "x", "y", "z", "length", "width", "height", "visible_points")


@dataclass(frozen=True, slots=True)
class PersonTruth:
    """One person in one frame.

    Attributes:
        track_id: the person's id (from 1).
        centre_m: (x, y, z) box centre, sensor frame.
        size_m: (length x, width y, height z) of the box.
        visible_points: returns that hit the person.
        action: what the person is doing (walk, stand, sit, crouch, jump, stretch, pickup, jacks).
        tracked: for case 6, whether this is the person to be tracked (True otherwise).
    """

    track_id: int
    centre_m: tuple[float, float, float]
    size_m: tuple[float, float, float]
    visible_points: int
    action: str
    tracked: bool = True


@dataclass(frozen=True, slots=True, eq=False)
class FrameTruth:
    """Every person in one frame."""

    frame: int
    timestamp_ns: int
    people: tuple[PersonTruth, ...]


def frame_truth(scenario: Scenario, scene: SceneSnapshot, point_labels: np.ndarray, *, frame: int, timestamp_ns: int) -> FrameTruth:
    """Ground truth of one frame from the posed scene and the labels of the returned points."""
    down = np.array([0.0, 0.0, scenario.sensor.height_m])
    labels, counts = np.unique(point_labels, return_counts=True)
    visible = dict(zip(labels.tolist(), counts.tolist()))
    people = []
    for p in scenario.people:
        parts = scene.people[p.track_id]
        lo, hi = parts.aabb_min - down, parts.aabb_max - down
        centre = tuple(float(round(v, 4)) for v in (lo + hi) / 2.0)
        size = tuple(float(round(v, 4)) for v in hi - lo)
        tracked = scenario.tracked_id is None or scenario.tracked_id == p.track_id
        people.append(PersonTruth(p.track_id, centre, size, int(visible.get(person_label(p.track_id), 0)),  # type: ignore[arg-type]
                                  scene.actions[p.track_id], tracked))
    return FrameTruth(frame, timestamp_ns, tuple(people))


def json_payload(truth: FrameTruth) -> dict[str, object]:
    """The per-frame message of the ground-truth channel."""
    return {
        "frame": truth.frame,
        "timestamp_ns": truth.timestamp_ns,
        "people": [
            {"track_id": p.track_id, "x": p.centre_m[0], "y": p.centre_m[1], "z": p.centre_m[2],
             "length": p.size_m[0], "width": p.size_m[1], "height": p.size_m[2],
             "visible_points": p.visible_points, "action": p.action, "tracked": p.tracked}
            for p in truth.people
        ],
    }


class TruthCsvWriter:
    """Ground-truth CSV, one row per person per frame (a context manager)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file: TextIO = self.path.open("w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(CSV_COLUMNS)

    def write(self, truth: FrameTruth) -> None:
        for p in truth.people:
            self._csv.writerow([truth.frame, truth.timestamp_ns, p.track_id, *(f"{v:.4f}" for v in p.centre_m),
                                *(f"{v:.4f}" for v in p.size_m), p.visible_points])

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TruthCsvWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def read_truth_csv(path: str | Path) -> list[dict[str, float]]:
    """Rows of a ground-truth CSV as dicts of numbers (frame, timestamp_ns, ids as ints)."""
    ints = {"frame", "timestamp_ns", "track_id", "visible_points"}
    with Path(path).open(newline="") as f:
        return [{k: (int(v) if k in ints else float(v)) for k, v in row.items()} for row in csv.DictReader(f)]


def write_truth_csv(path: str | Path, truths: Iterable[FrameTruth]) -> None:
    with TruthCsvWriter(path) as w:
        for t in truths:
            w.write(t)
