"""Three weak classifiers and their vote (voting paper 3.3), with the numbers behind each vote.

* **shape** -- a strict model of an upright person: height above the floor, footprint and
  proportions. It knows the sensor's vertical field of view, so a person whose head or legs
  fall outside the beams at close range is judged on the part the beams can see (paper 2.1).
  An object the upright model rejects may still pass as a seated person (head 1.05-1.6 m
  above the floor, a body as deep as the chair and knees, not a sheet): people sit at desks
  and counters from the first scan on, and a chair alone is lower than a seated head.
* **normals** -- wall-like surfaces: an object whose voxel normals all point one horizontal way
  and whose points lie on a thin vertical slab is a wall or division; one whose normals point
  up is a table top or a floor patch.
* **shade** -- rays traced back to the sensor through the range image: where the pixels beside
  or below an object hold nearer returns, part of the object is hidden. The shade classifier
  then judges the object's *completed* shape (extended to the floor when hidden from below),
  so an object partly hidden behind a nearer one is not judged on its truncated shape. With
  nothing hidden it abstains: there is nothing for it to correct.

The label is the majority of the votes cast; a tie is background. So an unshaded object is a
person only when shape and normals agree, and a partly hidden one when two of three say so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rrtrack.stages.rangeimage import row_extents
from rrtrack.stages.segments import Objects
from rrtrack.stages.voxels import Voxels

PERSON, BACKGROUND, ABSTAIN = 1, 0, -1


@dataclass(frozen=True, slots=True)
class ShapeParams:
    """The strict person model (metres; heights above the floor)."""

    min_top_m: float = 1.2
    max_top_m: float = 2.2
    max_bottom_m: float = 0.5
    min_major_m: float = 0.2
    max_major_m: float = 1.3
    max_minor_m: float = 0.9
    # A body is a volume: the spread of its points along their thinnest direction is several
    # cm, while a sliver of wall or door seen past an occluder is a sheet (sensor noise, ~1 cm).
    min_thickness_m: float = 0.02
    # An upright adult is at least 1.5x as tall as wide (shoulders ~0.45 m, stride <= 1 m).
    min_height_ratio: float = 1.5
    min_window_share: float = 0.6
    chop_tolerance_m: float = 0.12
    # A seated person (the chair counts with them): the head of a seated adult (1.55-1.95 m) is
    # 1.2-1.45 m above the floor (seat 0.46 m + sitting height ~0.5 x stature); measured in the
    # simulated sitting cases 1.15-1.40 m at the highest return (one beam below the head at
    # worst), while an office chair's backrest tops out near 1.0 m. Seat, thighs and knees make
    # the body as deep as 0.85 m (measured 0.77-0.86 with the chair); the upper body is a
    # volume (thickness 0.10-0.14 m measured), never a sheet like a chair back or a panel.
    # Off by default: alone it finds no sitter (simulated sitting_still F1 0 either way: a track
    # born while the background is learned is reported only once it moves or stands upright, and
    # that release rule has no seated form yet), and it let one more false person through in
    # non_person_motion (OS1-32 seed 1: F1 0.951 with it, 0.981 without).
    seated: bool = False
    seated_min_top_m: float = 1.05
    seated_max_top_m: float = 1.6
    seated_max_bottom_m: float = 0.6
    seated_min_height_m: float = 0.6
    seated_max_major_m: float = 1.1
    seated_min_thickness_m: float = 0.05


@dataclass(frozen=True, slots=True)
class NormalsParams:
    """Thresholds of the wall test (shares are of the summed squared normal components)."""

    wall_share: float = 0.72
    # Rectilinear surfaces (furniture faces meeting at right angles): the horizontal normals'
    # quadrupled angles agree (mean resultant length) -- a curved body spreads them out.
    box_share: float = 0.85
    # Measured on real VLP-16 walls: 0.7-1.3 cm; a person facing the sensor at 2 m: 4.4 cm.
    wall_thickness_m: float = 0.03
    flat_share: float = 0.72


@dataclass(frozen=True, slots=True)
class ShadeParams:
    """Ray tracing through the range image."""

    boundary_px: int = 3
    nearer_m: float = 0.3
    min_side_share: float = 0.3
    min_below_share: float = 0.3


@dataclass(frozen=True, slots=True)
class SensorView:
    """What the classifiers need to know about the sensor, in the floor frame."""

    height_m: float
    max_elevation_rad: float
    min_elevation_rad: float


@dataclass(frozen=True, slots=True, eq=False)
class Votes:
    """Per-object votes and the numbers that produced them (M rows, same order as Objects).

    Attributes:
        shape, normals, shade: int8 (M,) PERSON (1), BACKGROUND (0) or, for shade, ABSTAIN (-1).
        label: bool (M,) the majority decision (before the tracker's corrections).
        top_m, bottom_m, height_m: float32 (M,) heights above the floor.
        window_top_m, window_bottom_m: float32 (M,) what the beams can see at the object's range.
        chopped_top, chopped_bottom: bool (M,) the object touches the edge of the beams.
        wall_share, flat_share, box_share, thickness_m: float32 (M,) normals numbers.
        hidden_side_share, hidden_below_share: float32 (M,) occluded share of the boundary.
        completed_bottom_m: float32 (M,) the bottom the shade classifier judged.
        reasons: tuple of M strings: why the shape model said no (empty when it said yes).
        seated: bool (M,) the extents fit the seated model (a person with their chair, whatever
            the upright model said); None on records archived before it existed.
    """

    shape: np.ndarray
    normals: np.ndarray
    shade: np.ndarray
    label: np.ndarray
    top_m: np.ndarray
    bottom_m: np.ndarray
    height_m: np.ndarray
    window_top_m: np.ndarray
    window_bottom_m: np.ndarray
    chopped_top: np.ndarray
    chopped_bottom: np.ndarray
    wall_share: np.ndarray
    flat_share: np.ndarray
    box_share: np.ndarray
    thickness_m: np.ndarray
    hidden_side_share: np.ndarray
    hidden_below_share: np.ndarray
    completed_bottom_m: np.ndarray
    reasons: tuple[str, ...]
    seated: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.label.shape[0])


def shape_test(
    top: np.ndarray, bottom: np.ndarray, major: np.ndarray, minor: np.ndarray, thickness: np.ndarray,
    window_top: np.ndarray, window_bottom: np.ndarray, model: ShapeParams,
) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The strict person model on (possibly completed) extents, upright or else seated.

    Returns:
        int8 votes, the upright model's reasons (empty where either model passed), and bool
        where the seated model fits (whatever the upright one said).
    """
    tol = model.chop_tolerance_m
    chopped_top = top >= window_top - tol
    chopped_bottom = (bottom <= window_bottom + tol) & (window_bottom > 0.05)
    height = top - bottom
    need_top = np.minimum(model.min_top_m, window_top - tol)
    window = np.minimum(model.min_top_m, window_top) - np.maximum(0.0, window_bottom)
    checks = [
        (top <= model.max_top_m, "top {t:.2f} m above {v:.2f}", top, model.max_top_m),
        (top >= need_top, "top {t:.2f} m below {v:.2f}", top, need_top),
        (bottom <= np.maximum(model.max_bottom_m, window_bottom + tol), "bottom {t:.2f} m above {v:.2f}", bottom,
         np.maximum(model.max_bottom_m, window_bottom + tol)),
        (height >= model.min_window_share * window, "height {t:.2f} m short of {v:.2f}", height, model.min_window_share * window),
        (major >= model.min_major_m, "major {t:.2f} m under {v:.2f}", major, model.min_major_m),
        (major <= model.max_major_m, "major {t:.2f} m over {v:.2f}", major, model.max_major_m),
        (minor <= model.max_minor_m, "minor {t:.2f} m over {v:.2f}", minor, model.max_minor_m),
        (thickness >= model.min_thickness_m, "flat: thickness {t:.3f} m under {v:.3f}", thickness, model.min_thickness_m),
        ((height >= model.min_height_ratio * major) | chopped_top | chopped_bottom, "height/major {t:.2f} under {v:.2f}",
         height / np.maximum(major, 1e-3), model.min_height_ratio),
    ]
    ok = np.ones(top.shape[0], bool)
    reasons = [""] * top.shape[0]
    for passed, text, value, limit in checks:
        value_b, limit_b = np.broadcast_to(value, top.shape), np.broadcast_to(limit, top.shape)
        for i in np.flatnonzero(~passed & ok):
            reasons[i] = text.format(t=float(value_b[i]), v=float(limit_b[i]))
        ok &= passed
    seated = seated_test(top, bottom, major, minor, thickness, window_top, window_bottom, model)
    for i in np.flatnonzero(seated):
        reasons[i] = ""
    return (ok | seated).astype(np.int8), reasons, seated


def seated_test(
    top: np.ndarray, bottom: np.ndarray, major: np.ndarray, minor: np.ndarray, thickness: np.ndarray,
    window_top: np.ndarray, window_bottom: np.ndarray, model: ShapeParams,
) -> np.ndarray:
    """bool: the extents fit a seated person (with their chair), `ShapeParams.seated_*`."""
    if not model.seated:
        return np.zeros(top.shape[0], bool)
    tol = model.chop_tolerance_m
    height = top - bottom
    return ((top >= np.minimum(model.seated_min_top_m, window_top - tol)) & (top <= model.seated_max_top_m)
            & (bottom <= np.maximum(model.seated_max_bottom_m, window_bottom + tol))
            & (height >= model.seated_min_height_m) & (major >= model.min_major_m) & (major <= model.seated_max_major_m)
            & (minor <= model.max_minor_m) & (thickness >= model.seated_min_thickness_m))


def classify(
    objects: Objects,
    voxels: Voxels,
    points: np.ndarray,
    *,
    point_range_m: np.ndarray,
    point_row: np.ndarray,
    point_col: np.ndarray,
    range_image_m: np.ndarray,
    view: SensorView,
    shape_params: ShapeParams,
    normals_params: NormalsParams,
    shade_params: ShadeParams,
) -> Votes:
    """Vote on every object.

    Args:
        objects: the frame's objects; voxels: their voxels; points: float32 (N, 3) ROI points
            (floor frame) in the order objects.point_object refers to.
        point_range_m: float32 (N,) 3D range of each ROI point from the sensor.
        point_row, point_col: int32 (N,) each ROI point's pixel.
        range_image_m: float32 (rows, cols) nearest return per pixel of the whole frame.
        view: the sensor's height and beam limits.
    """
    m = len(objects)
    if m == 0:
        return _empty()
    sel = objects.point_object >= 0
    obj = objects.point_object[sel]
    pts = points[sel].astype(np.float64)
    r_h = np.hypot(pts[:, 0], pts[:, 1])
    near_h = np.full(m, np.inf)
    np.minimum.at(near_h, obj, r_h)
    window_top = (view.height_m + near_h * np.tan(view.max_elevation_rad)).astype(np.float32)
    window_bottom = np.maximum(0.0, view.height_m + near_h * np.tan(view.min_elevation_rad)).astype(np.float32)
    top, bottom = objects.maxs[:, 2], objects.mins[:, 2]
    major, minor = objects.major_m, objects.minor_m

    thickness = np.sqrt(np.maximum(np.linalg.eigvalsh(objects.cov.astype(np.float64))[:, 0], 0.0))
    shape, reasons, seated = shape_test(top, bottom, major, minor, thickness, window_top, window_bottom, shape_params)
    tol = shape_params.chop_tolerance_m

    # -- normals -----------------------------------------------------------------------------
    vo = objects.voxel_object
    vsel = vo >= 0
    w = voxels.counts[vsel].astype(np.float64)
    nrm = voxels.normals[vsel].astype(np.float64)
    ov = vo[vsel]
    tot = np.bincount(ov, w * (nrm**2).sum(axis=1), m)
    sxx, syy, sxy = (np.bincount(ov, w * a, m) for a in (nrm[:, 0] ** 2, nrm[:, 1] ** 2, nrm[:, 0] * nrm[:, 1]))
    lam = 0.5 * (sxx + syy) + np.sqrt(0.25 * (sxx - syy) ** 2 + sxy**2)
    wall_share = lam / np.maximum(tot, 1e-12)
    flat_share = np.bincount(ov, w * nrm[:, 2] ** 2, m) / np.maximum(tot, 1e-12)
    # Mean resultant length of 4*theta of the horizontal normals, weighted by horizontal share.
    hxy = np.hypot(nrm[:, 0], nrm[:, 1])
    theta = np.arctan2(nrm[:, 1], nrm[:, 0])
    wh = w * hxy**2
    c4, s4 = np.bincount(ov, wh * np.cos(4 * theta), m), np.bincount(ov, wh * np.sin(4 * theta), m)
    box_share = np.hypot(c4, s4) / np.maximum(np.bincount(ov, wh, m), 1e-12)
    normals = np.where(((wall_share > normals_params.wall_share) & (thickness < normals_params.wall_thickness_m))
                       | (flat_share > normals_params.flat_share) | (box_share > normals_params.box_share),
                       BACKGROUND, PERSON).astype(np.int8)

    # -- shade ---------------------------------------------------------------------------------
    near_r = np.full(m, np.inf)
    np.minimum.at(near_r, obj, point_range_m[sel].astype(np.float64))
    side, below = _hidden_shares(obj, point_row[sel], point_col[sel], near_r, range_image_m, shade_params, m)
    hidden_below = below >= shade_params.min_below_share
    hidden_side = side >= shade_params.min_side_share
    shaded = hidden_below | hidden_side
    completed_bottom = np.where(hidden_below, 0.0, bottom).astype(np.float32)
    # Hidden sides: the object may be wider behind the occluder, so its width cannot veto.
    completed_major = np.where(hidden_side, np.clip(major, shape_params.min_major_m, shape_params.max_major_m), major)
    shade = np.full(m, ABSTAIN, np.int8)
    if shaded.any():  # only shaded objects are judged again (most frames have none)
        k = np.flatnonzero(shaded)
        shade_ok, _, _ = shape_test(top[k], completed_bottom[k], completed_major[k], minor[k], thickness[k], window_top[k],
                                 np.where(hidden_below[k], 0.0, window_bottom[k]).astype(np.float32), shape_params)
        shade[k] = shade_ok

    person_votes = (shape == PERSON).astype(int) + (normals == PERSON) + (shade == PERSON)
    background_votes = (shape == BACKGROUND).astype(int) + (normals == BACKGROUND) + (shade == BACKGROUND)
    label = person_votes > background_votes
    return Votes(
        shape=shape, normals=normals, shade=shade, label=label,
        top_m=top.astype(np.float32), bottom_m=bottom.astype(np.float32), height_m=(top - bottom).astype(np.float32),
        window_top_m=window_top, window_bottom_m=window_bottom,
        chopped_top=top >= window_top - tol, chopped_bottom=(bottom <= window_bottom + tol) & (window_bottom > 0.05),
        wall_share=wall_share.astype(np.float32), flat_share=flat_share.astype(np.float32),
        box_share=box_share.astype(np.float32),
        thickness_m=thickness.astype(np.float32),
        hidden_side_share=side.astype(np.float32), hidden_below_share=below.astype(np.float32),
        completed_bottom_m=completed_bottom, reasons=tuple(reasons), seated=seated,
    )


def _hidden_shares(
    obj: np.ndarray, row: np.ndarray, col: np.ndarray, near_r: np.ndarray, image: np.ndarray, model: ShadeParams, m: int
) -> tuple[np.ndarray, np.ndarray]:
    """Share of each object's left/right and lower boundary pixels that hold nearer returns."""
    rows, cols = image.shape
    k = model.boundary_px
    offs = np.arange(1, k + 1)
    # Sides: in each of an object's rows, the k pixels beyond its first and last column.
    k_obj, k_row, first, last = row_extents(obj, row, col, m=m, shape=image.shape)
    limit = near_r - model.nearer_m
    left = (image[k_row[:, None], (first[:, None] - offs) % cols] < limit[k_obj, None]).any(axis=1)
    right = (image[k_row[:, None], (last[:, None] + offs) % cols] < limit[k_obj, None]).any(axis=1)
    n_rows = np.maximum(np.bincount(k_obj, minlength=m), 1)
    side = 0.5 * (np.bincount(k_obj, left, m) / n_rows + np.bincount(k_obj, right, m) / n_rows)
    # Below: in each of an object's columns, the k pixels under its lowest row (where there are any).
    keys, inv = np.unique(obj.astype(np.int64) * cols + col.astype(np.int64) % cols, return_inverse=True)
    lowest = np.full(keys.size, -1)
    np.maximum.at(lowest, inv, row.astype(np.int64))
    c_obj = keys // cols
    below_rows = lowest[:, None] + offs
    valid = below_rows < rows
    vals = np.where(valid, image[np.minimum(below_rows, rows - 1), (keys % cols)[:, None]], np.inf)
    has_room = valid.any(axis=1)
    hit = (vals < limit[c_obj, None]).any(axis=1) & has_room
    n_room = np.bincount(c_obj, has_room, m)
    below = np.where(n_room > 0, np.bincount(c_obj, hit, m) / np.maximum(n_room, 1), 0.0)
    return side, below


def _empty() -> Votes:
    z = np.zeros(0, np.float32)
    i8 = np.zeros(0, np.int8)
    b = np.zeros(0, bool)
    return Votes(i8, i8, i8, b, z, z, z, z, z, b, b, z, z, z, z, z, z, z, (), b)
