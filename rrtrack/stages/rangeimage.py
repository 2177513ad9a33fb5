"""Each point's pixel in the sensor's range image, for organized and unorganized clouds alike.

Organized clouds (Ouster) carry their row and column. Unorganized ones get a row from the
`ring` field or, failing that, from the nearest beam elevation (fitted from the first scan when
no preset says where the beams are), and a column from the azimuth. This makes background
statistics per pixel O(N) for every input, with no KD-tree per frame (voting paper 3.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rrtrack.sensors import SensorModel, fit_beams
from rrtrack.types import Frame


@dataclass(frozen=True, slots=True)
class ImageGeometry:
    """How to place points in a (rows, cols) image.

    Attributes:
        rows, cols: image size.
        elevations_rad: beam elevations, top first (used only for clouds without rows or rings).
        ring_is_row: whether the cloud's `ring` field indexes rows directly.
        ring_flipped: rings count from the bottom beam (Velodyne) and rows from the top.
    """

    rows: int
    cols: int
    elevations_rad: np.ndarray
    ring_is_row: bool = False
    ring_flipped: bool = False

    @property
    def vertical_step_rad(self) -> float:
        e = np.sort(self.elevations_rad)
        return float(np.median(np.diff(e))) if e.size > 1 else float(np.deg2rad(2.0))


def geometry_for(frame: Frame, sensor: SensorModel | None) -> ImageGeometry:
    """Pick the image geometry from the first frame and the (optional) sensor preset."""
    r_xy = np.hypot(frame.points_xyz[:, 0], frame.points_xyz[:, 1])
    elev = np.arctan2(frame.points_xyz[:, 2], r_xy)
    if frame.shape is not None:
        rows, cols = frame.shape
        beams = sensor.elevations_rad if sensor is not None and sensor.rows == rows else _row_elevations(frame, elev)
        return ImageGeometry(rows, cols, beams)
    cols = sensor.columns if sensor is not None else 1800
    if frame.ring is not None and frame.ring.size:
        rows = int(frame.ring.max()) + 1
        # Velodyne numbers rings from the bottom beam; detect it from the data, not the brand.
        low = elev[frame.ring == frame.ring.min()].mean() if frame.ring.size else 0.0
        high = elev[frame.ring == frame.ring.max()].mean() if frame.ring.size else 0.0
        beams = sensor.elevations_rad if sensor is not None and sensor.rows == rows else np.linspace(0.26, -0.26, rows)
        return ImageGeometry(rows, cols, beams, ring_is_row=True, ring_flipped=bool(low < high))
    beams = sensor.elevations_rad if sensor is not None else fit_beams(elev)
    return ImageGeometry(max(1, beams.size), cols, beams)


def _row_elevations(frame: Frame, elev: np.ndarray) -> np.ndarray:
    assert frame.shape is not None and frame.row is not None
    rows = frame.shape[0]
    sums = np.bincount(frame.row, weights=elev, minlength=rows)
    counts = np.bincount(frame.row, minlength=rows)
    out = np.full(rows, np.nan)
    out[counts > 0] = sums[counts > 0] / counts[counts > 0]
    idx = np.arange(rows)
    good = np.isfinite(out)
    return np.interp(idx, idx[good], out[good]) if good.any() else np.linspace(0.29, -0.29, rows)


def pixels(frame: Frame, geometry: ImageGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Row and column (int32 (N,) each) of every point of `frame` in `geometry`'s image."""
    if frame.row is not None and frame.col is not None and frame.shape == (geometry.rows, geometry.cols):
        return frame.row.astype(np.int32), frame.col.astype(np.int32)
    x, y, z = frame.points_xyz[:, 0], frame.points_xyz[:, 1], frame.points_xyz[:, 2]
    az = np.arctan2(y, x)
    col = ((az + np.pi) * (geometry.cols / (2 * np.pi))).astype(np.int32) % geometry.cols
    if geometry.ring_is_row and frame.ring is not None:
        ring = frame.ring.astype(np.int32)
        row = (geometry.rows - 1 - ring) if geometry.ring_flipped else ring
        return np.clip(row, 0, geometry.rows - 1), col
    elev = np.arctan2(z, np.hypot(x, y))
    beams = geometry.elevations_rad  # top first, so descending
    pos = np.searchsorted(-beams, -elev)
    pos = np.clip(pos, 1, beams.size - 1) if beams.size > 1 else np.zeros_like(pos)
    if beams.size > 1:
        nearer_prev = np.abs(elev - beams[pos - 1]) < np.abs(elev - beams[pos])
        pos = np.where(nearer_prev, pos - 1, pos)
    return pos.astype(np.int32), col


def row_extents(obj: np.ndarray, row: np.ndarray, col: np.ndarray, *, m: int,
                shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each object's leftmost and rightmost column in each of its rows of the range image.

    Args:
        obj, row, col: int (N,) object and pixel of each point (objects 0..m-1).
        shape: (rows, cols) of the range image.

    Returns:
        (object, row, first column, last column) of each (object, row) pair, K each. An object
        spanning more than half a turn is taken to straddle the azimuth seam: its columns left of
        the middle count a turn on, so first/last may exceed `cols` (index the image modulo).
    """
    rows, cols = shape
    obj, row, col = obj.astype(np.int64), row.astype(np.int64), col.astype(np.int64)
    big = np.iinfo(np.int64).max
    lo, hi = np.full(m, big), np.full(m, -big)
    np.minimum.at(lo, obj, col)
    np.maximum.at(hi, obj, col)
    wraps = (hi - lo) > cols // 2
    col = np.where(wraps[obj] & (col < cols // 2), col + cols, col)
    keys, inv = np.unique(obj * rows + row, return_inverse=True)
    first, last = np.full(keys.size, big), np.full(keys.size, -big)
    np.minimum.at(first, inv, col)
    np.maximum.at(last, inv, col)
    return keys // rows, keys % rows, first, last
