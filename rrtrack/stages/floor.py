"""Floor plane and sensor height, estimated from the scan (by design: never assumed).

RANSAC over the lower part of the cloud for a near-horizontal plane below the sensor; the
plane gives a rigid transform into a *floor frame* (z up, floor at z = 0, origin under the
sensor) in which heights mean heights above the floor, whatever the sensor's tilt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rrtrack.errors import RrtrackError


@dataclass(frozen=True, slots=True)
class FloorParams:
    """The `[floor]` section: the RANSAC fit, its plausibility limits and the ground clearance."""

    ransac_iterations: int = 300
    # Sensor noise is 1-2 cm; wider lets wall bottoms tilt the fit.
    inlier_m: float = 0.02
    max_tilt_deg: float = 12.0
    # A fitted tilt below this is taken as a level mount (see estimate_floor).
    level_snap_deg: float = 1.5
    # A floor closer than this or more tilted is reported as suspect (a seat or table top in a
    # small room whose floor the beams never reach); the run goes on, and says so.
    min_plausible_height_m: float = 0.7
    max_plausible_tilt_deg: float = 3.0
    # Points lower than this above the floor are ground, never foreground.
    clearance_m: float = 0.1
    # Scans stacked for the fit.
    fit_frames: int = 3


@dataclass(frozen=True, slots=True)
class FloorPlane:
    """The floor as n·p + d = 0 in the sensor frame, n a unit normal pointing up.

    Attributes:
        normal: float64 (3,), unit, pointing from the floor towards the sensor.
        offset_m: d; the sensor's height above the floor is `offset_m` (distance of the origin).
        inlier_share: fraction of the sampled low points on the plane (a quality measure).
        footprint_m2: ground area its inliers cover (0.5 m cells); small means the "floor" may
            be a seat or table top (in a small room the beams may never reach the floor).
    """

    normal: np.ndarray
    offset_m: float
    inlier_share: float
    footprint_m2: float = float("inf")

    @property
    def sensor_height_m(self) -> float:
        return float(self.offset_m)

    @property
    def floor_from_sensor(self) -> np.ndarray:
        """4x4 transform taking sensor-frame points to the floor frame."""
        n = self.normal / np.linalg.norm(self.normal)
        z = np.array([0.0, 0.0, 1.0])
        v = np.cross(n, z)
        s, c = np.linalg.norm(v), float(n @ z)
        if s < 1e-12:
            rot = np.eye(3)
        else:
            vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
            rot = np.eye(3) + vx + vx @ vx * ((1 - c) / s**2)
        t = np.eye(4)
        t[:3, :3] = rot
        t[2, 3] = self.offset_m
        return t

    @classmethod
    def level(cls, sensor_height_m: float) -> FloorPlane:
        """A horizontal floor `sensor_height_m` below a level sensor (for an override)."""
        return cls(np.array([0.0, 0.0, 1.0]), float(sensor_height_m), 1.0)


def estimate_floor(
    points_xyz: np.ndarray,
    *,
    rng: np.random.Generator,
    iterations: int = 300,
    inlier_m: float = 0.02,
    max_tilt_deg: float = 12.0,
    sample_points: int = 6000,
    level_snap_deg: float = 1.5,
    where: str = "floor",
) -> FloorPlane:
    """Fit the floor plane to a scan (or several stacked scans) in the sensor frame.

    The floor is the lowest large horizontal surface a static indoor sensor sees: the plane
    with the most support among points near the lowest dense height (table and seat tops are
    large planes too, and can outnumber a floor the beams only reach far away).

    Raises:
        RrtrackError: no plausible floor (the sensor sees no horizontal surface below it).
    """
    pts = points_xyz[np.isfinite(points_xyz).all(axis=1)].astype(np.float64)
    below = pts[pts[:, 2] < -0.2]
    if below.shape[0] < 50:
        raise RrtrackError(where, "cannot find the floor: fewer than 50 points below the sensor", "set sensor.height_m")
    if below.shape[0] > sample_points:
        below = below[rng.choice(below.shape[0], sample_points, replace=False)]
    # The floor is the lowest large surface (desk and seat tops are large planes too, and
    # where the beams reach the floor only far away -- an OS1-32 at 1.2 m sees it from 4 m on --
    # they can outnumber it). Start from the lowest dense height, fit a plane to the points
    # near it, and let the band follow the fitted plane (a tilted sensor).
    z = below[:, 2]
    hist, edges = np.histogram(z, bins=np.arange(z.min(), z.max() + 0.04, 0.02))
    dense = np.flatnonzero(hist >= max(20, 0.01 * z.size))
    z_floor = float(edges[dense[0]] + 0.01) if dense.size else float(z.min())
    n = np.array([0.0, 0.0, 1.0])
    d = -z_floor
    cos_tilt = np.cos(np.deg2rad(max_tilt_deg))
    band_m = 0.1
    for _ in range(4):
        inl = below[np.abs(below @ n + d) < band_m]
        if inl.shape[0] < 30:
            raise RrtrackError(where, "cannot find the floor: no dense surface below the sensor", "set sensor.height_m")
        n, d = _ransac_plane(inl, rng=rng, iterations=iterations, inlier_m=inlier_m, cos_tilt=cos_tilt)
        band_m = max(2 * inlier_m, 0.05)
    inl = below[np.abs(below @ n + d) < inlier_m]
    # Where the beams reach the floor only in a far ring, a tilt of a fraction of a degree
    # fitted out there shifts the height under the sensor by centimetres. Mounts are level
    # unless the floor clearly says otherwise: below `level_snap_deg`, take the level plane.
    if np.degrees(np.arccos(min(1.0, float(n[2])))) < level_snap_deg:
        n = np.array([0.0, 0.0, 1.0])
        d = -float(np.median(inl[:, 2]))
    cells = np.unique(np.floor(inl[:, :2] / 0.5).astype(np.int64), axis=0).shape[0]
    return FloorPlane(n, d, float(inl.shape[0] / below.shape[0]), footprint_m2=0.25 * cells)


def _ransac_plane(pts: np.ndarray, *, rng: np.random.Generator, iterations: int, inlier_m: float,
                  cos_tilt: float) -> tuple[np.ndarray, float]:
    """Best near-horizontal plane through `pts` (RANSAC, then least squares on its inliers)."""
    tri = pts[rng.integers(0, pts.shape[0], (iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    normals[ok] /= norms[ok, None]
    normals[normals[:, 2] < 0] *= -1
    ok &= normals[:, 2] >= cos_tilt
    if ok.any():
        normals, tri = normals[ok], tri[ok]
        offsets = -np.einsum("ij,ij->i", normals, tri[:, 0])
        support = (np.abs(pts @ normals.T + offsets) < inlier_m).sum(axis=0)
        k = int(np.argmax(support))
        inl = pts[np.abs(pts @ normals[k] + offsets[k]) < inlier_m]
    else:
        inl = pts
    centroid = inl.mean(axis=0)
    _, _, vt = np.linalg.svd(inl - centroid, full_matrices=False)
    n = vt[-1] if vt[-1][2] > 0 else -vt[-1]
    if n[2] < cos_tilt:  # degenerate (a line of points): keep it level
        n = np.array([0.0, 0.0, 1.0])
    return n, -float(n @ centroid)


class FloorFitter:
    """The floor of a run: fitted on the first scans, then refitted once on `fit_frames` stacked.

    Both methods use it. A `height_m` > 0 (the user's mount height) replaces the estimate.

    Args:
        floor: the `[floor]` section.
        height_m: the sensor height above a level floor, or 0 to estimate it.
    """

    def __init__(self, floor: FloorParams, *, height_m: float = 0.0) -> None:
        self.params = floor
        self.plane: FloorPlane | None = FloorPlane.level(height_m) if height_m > 0 else None
        self._fixed = height_m > 0
        self._frames: list[np.ndarray] = []
        self._rng = np.random.default_rng(0)
        self.warnings: list[str] = []

    @property
    def fitting(self) -> bool:
        """More scans are wanted (no plane yet, or the stacked refit is still to come)."""
        return not self._fixed and (self.plane is None or bool(self._frames))

    def feed(self, points_xyz: np.ndarray, *, index: int) -> None:
        """Give the fitter scan `index`; updates `plane` when a fit is possible.

        Raises:
            RrtrackError: still no floor after `fit_frames` scans.
        """
        fit_frames = self.params.fit_frames
        self._frames.append(points_xyz)
        if len(self._frames) < fit_frames:
            if self.plane is not None:  # a usable plane already: refit once all fit frames are in
                return
            try:  # a usable plane from what we have, refined when all fit frames are in
                self.plane = self._accept(self._estimate(index=index), warn=False)
            except RrtrackError:
                if index + 1 >= fit_frames:
                    raise
            return
        plane = self._estimate(index=index)
        self._frames = []
        self.plane = self._accept(plane, warn=True)

    def _estimate(self, *, index: int) -> FloorPlane:
        """The floor fitted to the scans stacked so far."""
        f = self.params
        return estimate_floor(np.concatenate(self._frames), rng=self._rng, iterations=f.ransac_iterations,
                              inlier_m=f.inlier_m, max_tilt_deg=f.max_tilt_deg, level_snap_deg=f.level_snap_deg,
                              where=f"frame {index}")

    def _accept(self, plane: FloorPlane, *, warn: bool) -> FloorPlane:
        """The fitted floor; a warning when it looks like a seat or table top rather than a floor.

        In a small room the beams may never reach the floor (an OS1-32 1.2 m up sees it from
        4 m on), and its lowest surfaces are then furniture: nothing in the scan tells the two
        apart, so the user is told to set sensor.height_m.
        """
        f = self.params
        tilt_deg = float(np.degrees(np.arccos(min(1.0, float(plane.normal[2])))))
        if warn and (plane.sensor_height_m < f.min_plausible_height_m or tilt_deg > f.max_plausible_tilt_deg):
            self.warnings.append(
                f"the floor found is {plane.sensor_height_m:.2f} m below the sensor and tilted {tilt_deg:.1f} deg: it may be "
                "a seat or table top (the beams may not reach the floor in a small room); set sensor.height_m")
        return plane

    def take_warnings(self) -> list[str]:
        out, self.warnings = self.warnings, []
        return out


def to_floor_frame(points_xyz: np.ndarray, floor_from_sensor: np.ndarray) -> np.ndarray:
    """Points (N, 3) float32 in the sensor frame expressed in the floor frame, float32."""
    r, t = floor_from_sensor[:3, :3].astype(np.float32), floor_from_sensor[:3, 3].astype(np.float32)
    return points_xyz @ r.T + t
