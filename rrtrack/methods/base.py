"""What every method shares: set-up from the first frame, the floor wait, the stage timer, `Tracks`.

A method is one small class on `Method`: `process(frame) -> FrameResult` fits the floor from
the first scans (both papers assume the sensor's height over a flat floor; here it is
estimated, `stages.floor`), returns a record-less result while no floor is known, and then
hands the frame to the method's own `_process`, one call per paper stage. Like
roboflow/trackers' `BaseTracker`, the base holds no algorithm of its own.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from rrtrack.sensors import PRESETS, SensorModel, preset
from rrtrack.stages.floor import FloorFitter, FloorPlane
from rrtrack.stages.rangeimage import ImageGeometry, geometry_for
from rrtrack.types import Frame, FrameResult, StageStats, Tracks
from rrtrack.types import Method as MethodName

if TYPE_CHECKING:
    from rrtrack.config import Config


def guess_sensor(frame: Frame) -> SensorModel | None:
    """A preset matching the frame's layout, or None to fit the beams from the data."""
    if frame.shape is not None:
        rows, cols = frame.shape
        for p in PRESETS.values():
            if p.organized and p.rows == rows and p.columns == cols:
                return p
        return None
    if frame.ring is not None and frame.ring.size:
        rings = int(frame.ring.max()) + 1
        by_rows = [p for p in PRESETS.values() if not p.organized and p.rows == rings]
        return by_rows[0] if len(by_rows) == 1 else None
    return None


class StageTimer:
    """Collects per-stage wall time (ms) and output size: `with timer("voxels") as st: ...`."""

    def __init__(self) -> None:
        self.stats: list[StageStats] = []

    @contextmanager
    def __call__(self, name: str) -> Iterator[StageOutput]:
        slot = StageOutput()
        t0 = time.perf_counter()
        yield slot
        self.stats.append(StageStats(name, (time.perf_counter() - t0) * 1e3, slot.output_bytes))


class StageOutput:
    """What a timed stage says about its output: the bytes it would publish."""

    output_bytes: int = 0


class Method:
    """The shared frame: a method processes one frame at a time.

    Subclasses set `name` and implement `_process(frame, timer)` (called once the floor is
    known) and may extend `_setup(frame)` (called on the first frame).

    Args:
        config: the resolved configuration.
    """

    name: ClassVar[MethodName]

    def __init__(self, config: Config) -> None:
        self.config = config
        self.floor_fitter = FloorFitter(config.floor, height_m=config.sensor.height_m)
        self.sensor: SensorModel | None = None
        self.geometry: ImageGeometry | None = None

    @property
    def floor(self) -> FloorPlane | None:
        """The floor plane in use (None until the first scans have shown it)."""
        return self.floor_fitter.plane

    def _setup(self, frame: Frame) -> None:
        """The sensor and its range-image geometry, from the first frame's layout (or the config)."""
        cfg = self.config
        self.sensor = guess_sensor(frame) if cfg.sensor.preset == "auto" else preset(cfg.sensor.preset)
        self.geometry = geometry_for(frame, self.sensor)

    def process(self, frame: Frame) -> FrameResult:
        """Run every stage on one frame."""
        timer = StageTimer()
        if self.geometry is None:
            self._setup(frame)
        with timer("floor"):
            if self.floor_fitter.fitting:
                self.floor_fitter.feed(frame.points_xyz, index=frame.index)
        if self.floor is None:  # too little of the floor in the first scans yet: wait for more
            return FrameResult(frame=frame, method=self.name, stages=tuple(timer.stats),
                               warnings=(f"no floor found yet in scan {frame.index}; waiting for the next scans",))
        return self._process(frame, timer)

    def _process(self, frame: Frame, timer: StageTimer) -> FrameResult:
        raise NotImplementedError

    def summary(self) -> dict[str, Any]:
        """What the method adds to `summary.json` at the end of a run (nothing by default)."""
        return {}

    def save(self, out_dir: Path) -> list[Path]:
        """Write what the method learned into `out_dir`; returns the files written (none by default)."""
        return []


def tracks_in_sensor_frame(
    floor_from_sensor: np.ndarray, *, ids: np.ndarray, centers_floor: np.ndarray, sizes: np.ndarray,
    velocities: np.ndarray, misses: np.ndarray, scores: np.ndarray, trails_floor_xy: list[np.ndarray],
) -> Tracks:
    """`Tracks` from floor-frame positions: box centres and trails moved into the sensor frame.

    Args:
        floor_from_sensor: float64 (4, 4).
        ids: int (T,) track ids; centers_floor: float (T, 3) box centres, floor frame.
        sizes: float (T, 3) box sizes; velocities: float (T, 2) m/s; misses: int (T,);
        scores: float (T,); trails_floor_xy: T float (K, 2) recent floor-frame positions.
    """
    if not len(ids):
        return Tracks.empty()
    sensor_from_floor = np.linalg.inv(floor_from_sensor)
    rot, off = sensor_from_floor[:3, :3], sensor_from_floor[:3, 3]
    trails = tuple((np.column_stack([np.asarray(xy)[:, 0], np.asarray(xy)[:, 1], np.zeros(len(xy))]) @ rot.T + off)
                   .astype(np.float32) for xy in trails_floor_xy)
    return Tracks(
        ids=np.asarray(ids, np.int32),
        centers=(np.asarray(centers_floor) @ rot.T + off).astype(np.float32),
        sizes=np.asarray(sizes, np.float32),
        velocities=np.asarray(velocities, np.float32),
        misses=np.asarray(misses, np.int32),
        scores=np.asarray(scores, np.float32),
        trails=trails,
    )
