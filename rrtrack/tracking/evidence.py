"""What the voting tracker learns about each object beyond its vote: the evidence it acts on.

The voting paper's tracker (3.3.4) confirms, keeps and drops tracks from the classifiers'
votes. rrtrack's tracker also weighs, per object of a scan:

* **rescue**: a background-voted object a confirmed track may keep (a person crouching or
  half hidden still gets a shape or normals vote, and stays human-sized);
* **upright**: an object that looks like an upright adult (releases a track born without
  evidence of motion, see `TrackerParams.upright_release_frames`);
* **motion**: the object came into pixels that saw something farther a few scans ago;
* **unknown background**: most of the object lies where the background model knows nothing
  (it may have stood there all along, so it must show motion before it is reported);
* **there from the start**: most of the object lies where a person stood while the background
  was learned (the upright release is open to it, as to a track born while learning: which
  learning scan a track happens to be born in must not decide whether it can be released);
* **occlusion**: a track left unmatched whose body is hidden behind something nearer (the
  paper's shade tracing, 3.3.3, applied to tracks) is kept, not dropped;
* **protection**: pixels inside a live track's box never adapt into the background.

Each is a function of arrays; `Detections` bundles them for `Tracker.update`, and the scene the
tracker ray-traces occlusion in is passed as data (`OcclusionScene`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from rrtrack.kernels.image import cone_counts, nearer_than_model
from rrtrack.stages.classify import PERSON
from rrtrack.stages.rangeimage import row_extents
from rrtrack.stages.roi import inside_any
from rrtrack.tracking.tracker import APPEARANCE, TrackerParams
from rrtrack.types import Boxes

if TYPE_CHECKING:
    from rrtrack.stages.classify import Votes
    from rrtrack.stages.segments import Objects
    from rrtrack.tracking.tracker import Track


@dataclass(frozen=True, slots=True)
class TrackingParams:
    """The voting tracker and the evidence it weighs (config section `tracking`)."""

    tracker: TrackerParams = field(default_factory=TrackerParams)
    # The sensor sees a body's near surface: its centroid sits this far in front of the body axis.
    surface_bias_m: float = 0.08
    # A confirmed track keeps a background-voted object inside its gate when the shape or the
    # normals classifier voted person and the object is still this human-like:
    rescue_max_top_m: float = 2.3
    rescue_max_major_m: float = 1.5
    rescue_min_points: int = 10
    # "Upright adult" (releases a track born without motion, see TrackerParams): head at least
    # this high (the highest return plus one beam gap at its range) and at least this many times
    # as tall as wide. A trade-off, stated: a person who
    # stands still from the first scan is indistinguishable from furniture of their shape
    # except by height; 1.6 m keeps most standing adults and drops the 1.5 m person-shaped
    # objects found in real rooms (Jaemin seq C). Shorter static people wait until they move.
    upright_min_top_m: float = 1.6
    upright_min_ratio: float = 2.0
    # ... and clearly not rectilinear: a cabinet of a person's size shows faces at right angles
    # (box share 0.55-0.9 measured on the simulated offices), a person 0.05-0.5.
    upright_max_box_share: float = 0.5
    # Motion evidence for tracks born without it: a share of the object's points nearer than
    # the same pixels `motion_lag_frames` scans before, by at least motion_min_m.
    motion_lag_frames: int = 3
    motion_min_m: float = 0.2
    motion_min_share: float = 0.3


@dataclass(frozen=True, slots=True, eq=False)
class Detections:
    """The objects of one scan as the voting tracker sees them (M rows, floor frame).

    Attributes:
        centers_xy: float64 (M, 2) body positions (centroid pushed back by the surface bias).
        sizes_m: float (M, 3) box length, width and top height.
        person: bool (M,) the vote said person.
        rescuable: bool (M,) background-voted objects a confirmed track may keep.
        strong: bool (M,) person objects confident enough to start and confirm a track (the
            strict shape model agreed). Paper 3.3.1: tracking starts only on high confidence.
        upright: bool (M,) looks like an upright adult.
        moving: bool (M,) seen moving this scan.
        needs_motion: bool (M,) on unknown background: no evidence of motion yet.
        there_from_start: bool (M,) on pixels a person covered while the background was learned.
        appearance: float64 (M, len(APPEARANCE)) each object's appearance features, NaN where
            unknown (`appearance`).
    """

    centers_xy: np.ndarray
    sizes_m: np.ndarray
    person: np.ndarray
    rescuable: np.ndarray
    strong: np.ndarray
    upright: np.ndarray
    moving: np.ndarray
    needs_motion: np.ndarray
    there_from_start: np.ndarray
    appearance: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.appearance is None:
            object.__setattr__(self, "appearance", np.full((self.centers_xy.shape[0], len(APPEARANCE)), np.nan))

    def __len__(self) -> int:
        return int(self.centers_xy.shape[0])

    @classmethod
    def of(cls, centers_xy: np.ndarray, sizes_m: np.ndarray, person: np.ndarray, rescuable: np.ndarray | None = None, *,
           strong: np.ndarray | None = None, upright: np.ndarray | None = None, moving: np.ndarray | None = None,
           needs_motion: np.ndarray | None = None, there_from_start: np.ndarray | None = None,
           appearance: np.ndarray | None = None) -> Detections:
        """Detections with the optional evidence defaulted: strong = person, the rest False, appearance
        from the sizes alone (top height and the larger horizontal extent)."""
        m = centers_xy.shape[0]
        none = np.zeros(m, bool)
        return cls(centers_xy, sizes_m, person, none if rescuable is None else rescuable,
                   person if strong is None else strong, none if upright is None else upright,
                   none if moving is None else moving, none if needs_motion is None else needs_motion,
                   none if there_from_start is None else there_from_start,
                   size_appearance(sizes_m) if appearance is None else appearance)


@dataclass(frozen=True, slots=True, eq=False)
class OcclusionScene:
    """The scan a tracker ray-traces hidden tracks in.

    Attributes:
        points: float32 (N, 3) the scan in the floor frame (z up from the floor).
        sensor_height_m: the sensor's height above the floor.
    """

    points: np.ndarray
    sensor_height_m: float

    def hidden(self, tracks: list[Track]) -> dict[int, bool]:
        """Which of `tracks` are hidden: rays from the sensor towards the track's body end on
        something nearer (voting paper 3.3.3's shade tracing, applied to the tracker)."""
        h = self.sensor_height_m
        rows = []
        for t in tracks:
            x, y = t.xy if t.hidden_misses == 0 else t.last_seen_xy
            rt = max(float(np.hypot(x, y)), 0.3)
            # a cone 0.3 m either side of the body, from 0.3 m above the floor to its top
            rows.append([x, y, rt, np.cos(np.arctan2(0.3, rt)), (0.3 - h) / rt, (max(t.size_m[2], 1.0) - h) / rt, rt - 0.4])
        counts = cone_counts(self.points, h, np.array(rows, np.float64))
        return {t.track_id: bool(c[0] >= 5 and c[1] >= 0.5 * c[0]) for t, c in zip(tracks, counts)}


def size_appearance(sizes_m: np.ndarray) -> np.ndarray:
    """float64 (M, len(APPEARANCE)) from box sizes alone (length, width, height): top height and the
    larger horizontal extent; point density and intensity unknown (NaN)."""
    sizes_m = np.asarray(sizes_m, np.float64).reshape(-1, 3)
    out = np.full((sizes_m.shape[0], len(APPEARANCE)), np.nan)
    out[:, 0] = sizes_m[:, 2]
    out[:, 1] = sizes_m[:, :2].max(axis=1)
    return out


def appearance(objects: Objects, points_z_m: np.ndarray, intensity: np.ndarray | None) -> np.ndarray:
    """float64 (M, len(APPEARANCE)): what stays the same about a person from scan to scan.

    * top height (m): the highest return; stature, one beam gap at most below it;
    * width (m): the extent along the object's major horizontal axis (a shoulder line, about
      0.4-0.6 m; two people merged in one object are twice that);
    * log point density: log(points x range^2) -- a spinning LiDAR puts about area / (range^2
      x beam steps) points on a surface, so this is the visible area in sensor units: it drops
      when a body is half hidden and doubles when two are merged;
    * intensity contrast: log of the upper body's mean intensity over the lower body's (shirt
      against trousers; a ratio, so the range falloff of a raw intensity cancels). NaN without
      intensity or with fewer than 5 returns in either half.

    Args:
        objects: the scan's objects (`point_object` indexes the ROI points).
        points_z_m: float (N,) the ROI points' heights above the floor.
        intensity: float (N,) the ROI points' intensities, or None.
    """
    m = len(objects)
    out = np.full((m, len(APPEARANCE)), np.nan)
    if m == 0:
        return out
    out[:, 0] = objects.maxs[:, 2]
    out[:, 1] = objects.major_m
    out[:, 2] = np.log(np.maximum(objects.n_points, 1) * np.maximum(objects.range_m, 0.5) ** 2)
    if intensity is not None:
        sel = objects.point_object >= 0
        obj = objects.point_object[sel]
        z, value = points_z_m[sel], np.asarray(intensity, np.float64)[sel]
        upper = z >= 0.55 * objects.maxs[obj, 2]  # torso and head above, legs below (about the hips)
        sums, counts = [], []
        for half in (upper, ~upper):
            sums.append(np.bincount(obj[half], value[half], m))
            counts.append(np.bincount(obj[half], minlength=m))
        ok = (counts[0] >= 5) & (counts[1] >= 5)
        mean_up = sums[0] / np.maximum(counts[0], 1)
        mean_low = sums[1] / np.maximum(counts[1], 1)
        out[ok, 3] = np.log((mean_up[ok] + 1.0) / (mean_low[ok] + 1.0))
    return out


def detections(objects: Objects, votes: Votes, params: TrackingParams, *, vertical_step_rad: float,
               moving: np.ndarray, needs_motion: np.ndarray, there_from_start: np.ndarray | None = None,
               appearance: np.ndarray | None = None) -> Detections:
    """The tracker's view of a scan's objects and votes (module docstring)."""
    centers = objects.centroids[:, :2].astype(np.float64)
    if len(objects):
        radial = centers / np.maximum(np.linalg.norm(centers, axis=1, keepdims=True), 1e-6)
        centers = centers + params.surface_bias_m * radial
    sizes = np.column_stack([objects.sizes[:, :2], objects.maxs[:, 2]]) if len(objects) else np.zeros((0, 3))
    # Shade alone cannot carry an object: it only judges completed shapes.
    any_person_vote = (votes.shape == PERSON) | (votes.normals == PERSON)
    rescuable = (~votes.label & any_person_vote & (objects.maxs[:, 2] <= params.rescue_max_top_m)
                 & (objects.major_m <= params.rescue_max_major_m) & (objects.n_points >= params.rescue_min_points))
    # The head may lie up to one beam gap above the highest return: r tan(beam step).
    beam_gap = objects.range_m * np.tan(vertical_step_rad)
    upright = ((votes.shape == PERSON) & (votes.normals == PERSON)
               & (objects.maxs[:, 2] + beam_gap >= params.upright_min_top_m)
               & (votes.height_m >= params.upright_min_ratio * objects.major_m) & (votes.box_share < params.upright_max_box_share))
    return Detections(centers, sizes, votes.label, rescuable, (votes.shape == PERSON) & votes.label, upright, moving,
                      needs_motion, np.zeros(len(objects), bool) if there_from_start is None else there_from_start,
                      appearance)


def moving(objects: Objects, row: np.ndarray, col: np.ndarray, range_m: np.ndarray, recent_images: list[np.ndarray],
           params: TrackingParams, *, neighbour_cols: int) -> np.ndarray:
    """bool (M,): objects a share of whose points are in front of what their pixels saw
    `motion_lag_frames` scans ago -- the object came into those pixels, i.e. it moved.

    Only points *nearer* than before count: pixels a mover uncovers show something farther
    (disocclusion), which is not motion of the object seen there now.

    Args:
        objects: the scan's objects (`point_object` indexes the ROI points).
        row, col, range_m: the ROI points' pixels and ranges.
        recent_images: the last range images, oldest first.
    """
    m = len(objects)
    if m == 0 or len(recent_images) < params.motion_lag_frames:
        return np.zeros(m, bool)
    before = recent_images[0]
    sel = objects.point_object >= 0
    # Nearer than the pixel *and its azimuth neighbours* saw: depth edges jitter by a column.
    margin = np.full(int(sel.sum()), params.motion_min_m, np.float32)
    came = nearer_than_model(row[sel], col[sel], range_m[sel], before, margin, neighbours=max(1, neighbour_cols))
    share = np.bincount(objects.point_object[sel], came.astype(float), m) / np.maximum(
        np.bincount(objects.point_object[sel], minlength=m), 1)
    return share >= params.motion_min_share


def on_unknown_background(objects: Objects, row: np.ndarray, col: np.ndarray, model_m: np.ndarray | None) -> np.ndarray:
    """bool (M,): objects most of whose points lie on pixels with no learned background.

    Such an object differs from the model only because nothing was known there (it may
    have stood there all along), not because it moved in front of known background.

    Args:
        model_m: the learned background range image (inf where unknown), None while learning.
    """
    if model_m is None:
        return np.ones(len(objects), bool)
    return _mostly_on(objects, row, col, np.isinf(model_m))


def on_learning_person(objects: Objects, row: np.ndarray, col: np.ndarray, person_while_learning: np.ndarray | None) -> np.ndarray:
    """bool (M,): objects most of whose points lie where a person stood while the background was learned.

    A person standing during learning may be found in any of the learning scans, or only after
    them (one learning scan's segmentation may cut them in two, and a tentative track dies at
    its first miss): the pixels, not the scan the track was born in, say they were there.

    Args:
        person_while_learning: bool (rows, cols) `BackgroundModel.person_while_learning`, None
            while learning.
    """
    if person_while_learning is None:
        return np.zeros(len(objects), bool)
    return _mostly_on(objects, row, col, person_while_learning)


def _mostly_on(objects: Objects, row: np.ndarray, col: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """bool (M,): objects more than half of whose points lie on `mask` (bool (rows, cols))."""
    m = len(objects)
    if m == 0:
        return np.zeros(0, bool)
    sel = objects.point_object >= 0
    on = mask[row[sel], col[sel]]
    share = np.bincount(objects.point_object[sel], on.astype(float), m) / np.maximum(
        np.bincount(objects.point_object[sel], minlength=m), 1)
    return share > 0.5


def protected_pixels(pts: np.ndarray, row: np.ndarray, col: np.ndarray, shape: tuple[int, int],
                     tracks: list[Track]) -> np.ndarray:
    """bool (rows, cols): pixels of points inside any live track's box: these never adapt into background."""
    protected = np.zeros(shape, bool)
    if not tracks:
        return protected
    boxes = Boxes(np.array([[*t.xy, 0.0] for t in tracks], np.float32),
                  np.array([[t.size_m[0] + 0.6, t.size_m[1] + 0.6, 10.0] for t in tracks], np.float32))
    inside = inside_any(pts, boxes)
    protected[row[inside], col[inside]] = True
    return protected


def surface_pieces(objects: Objects, row: np.ndarray, col: np.ndarray, image_m: np.ndarray, *, side_px: int = 3,
                   tol_m: float = 0.05, tol_per_m: float = 0.01, max_free_share: float = 0.5) -> np.ndarray:
    """bool (M,): objects that see nothing behind them at either side, in most of their rows.

    A body standing free hides what is behind it: in a row, the pixels just beyond its left or
    right edge see something farther (or nothing) -- that side is open. A piece of a wall or of a
    room's corner that the segmentation cut out of a longer surface has no open side: beyond its
    edges the same surface runs on at the range the edge's slope predicts, or something nearer
    hides it. Such a piece can pass the shape test like a body (a corner's two faces even pass
    the normals), but it is structure. A row is free when either side is open; an object is a
    surface piece when at most `max_free_share` of its rows are. Pixels 2..`side_px` beyond an
    edge are compared (the first may be a mixed return), farther than `tol_m + tol_per_m * range`
    beyond the predicted range counting as open.

    Args:
        row, col: int (N,) range-image pixel of each of the objects' input points.
        image_m: float32 (rows, cols) the scan's nearest range per pixel (+inf where none).
    """
    m = len(objects)
    sel = objects.point_object >= 0
    if m == 0 or not sel.any():
        return np.zeros(m, bool)
    cols = image_m.shape[1]
    k_obj, k_row, first, last = row_extents(objects.point_object[sel], row[sel], col[sel], m=m, shape=image_m.shape)
    left, right = first % cols, last % cols

    def is_open(edge: np.ndarray, step: int) -> np.ndarray:
        e = image_m[k_row, edge].astype(np.float64)
        inner = image_m[k_row, (edge - step) % cols].astype(np.float64)
        with np.errstate(invalid="ignore"):
            slope = np.where(np.isfinite(inner) & np.isfinite(e), e - inner, 0.0)
            tol = tol_m + tol_per_m * e
            open_ = np.isfinite(e)
            for k in range(2, side_px + 1):
                s = image_m[k_row, (edge + k * step) % cols].astype(np.float64)
                open_ &= ~np.isfinite(s) | (s > e + k * slope + tol)
        return open_

    free = is_open(left, -1) | is_open(right, 1)
    share = np.bincount(k_obj, free.astype(float), m) / np.maximum(np.bincount(k_obj, minlength=m), 1)
    return share <= max_free_share
