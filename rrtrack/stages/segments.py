"""Objects from voxels by supervoxel chaining (voting paper 3.2).

Neighbouring voxels chain into one object. The vertical reach of a voxel follows the beam gap
at its range, r·tan(Δθ), so a person far from a 16-beam sensor -- whose scan lines are more
than a voxel apart -- is still one object. With intensity, chaining also requires similar
intensity statistics (the reference code's 3-sigma rule).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rrtrack.kernels.voxels import chain_voxels, group_moments
from rrtrack.stages.voxels import Voxels


@dataclass(frozen=True, slots=True)
class SegmentParams:
    """The `[segments]` section: chaining, the size of an object and the cut of wide objects."""

    # Reference code: an object needs more than 2 supervoxels.
    min_voxels: int = 3
    min_points: int = 15
    intensity_sigmas: float = 3.0
    intensity_floor: float = 1.0
    use_intensity: bool = True
    # Side-by-side walkers chain into one object: objects this wide are cut at a valley of
    # their point profile (see _split_wide). 0 disables.
    split_min_major_m: float = 0.7
    split_bin_m: float = 0.05
    split_valley_ratio: float = 0.7
    # A cut through an empty band -- no point at any height for this width (or for 2.5 azimuth
    # steps at the object's range, if wider) -- separates two things even when one is low: a
    # person beside a trolley, a chair or a low cabinet chains with it across the band (voxels
    # reach 2 edges, 0.4 m), and the pair is too long for a person. Both parts must be tall only
    # for a cut through points (one person's arm held out makes a valley, but no empty band: it
    # joins the shoulder). One voxel wide: close to the sensor the beams miss the shoulder and a
    # swinging forearm shows 0.1-0.15 m off the body (sim side by side OS1-32 seed 1 at 1.3 m: a
    # hidden person's track took it at 0.1 m, two switches). 0 disables.
    split_gap_m: float = 0.2
    # Intensity keeps apart touching things of different materials, but it also cuts a body where
    # skin meets the shirt: at range a head and shoulders are one or two voxels, a chain too small
    # to be an object, and the body left behind is too short for the shape model (measured: the
    # stander 7.6 m from an OS1-32 in sim crowd_of_eight, seed 0: top 1.13 m without the head, so
    # never a person). A chain too small to be an object joins the object it touches.
    # Off by default: it also joins a chair's piece to a person walking past (simulated following,
    # VLP-16 seed 2: a 0.75 m chair then kept as a person for 16 s, F1 0.986 -> 0.868) and it
    # gained little on its own (crowd_of_eight 0.891 -> 0.893: the stander's head it rejoins
    # still leaves him under the upright model's 1.6 m at that range).
    attach_fragments: bool = False


@dataclass(frozen=True, slots=True, eq=False)
class Objects:
    """Segmented objects, one row per object, floor frame.

    Attributes:
        voxel_object: int32 (V,) object of each voxel, -1 for chains too small to be objects.
        point_object: int32 (N,) object of each ROI point, -1 for none.
        mins, maxs: float32 (M, 3) axis-aligned bounds.
        centroids: float32 (M, 3) mean of the object's points.
        n_points, n_voxels: int32 (M,).
        major_m, minor_m: float32 (M,) extents along the principal horizontal axes.
        yaw_rad: float32 (M,) direction of the major axis.
        range_m: float32 (M,) horizontal distance from the sensor to the centroid.
        cov: float32 (M, 3, 3) covariance of the object's points.
    """

    voxel_object: np.ndarray
    point_object: np.ndarray
    mins: np.ndarray
    maxs: np.ndarray
    centroids: np.ndarray
    n_points: np.ndarray
    n_voxels: np.ndarray
    major_m: np.ndarray
    minor_m: np.ndarray
    yaw_rad: np.ndarray
    range_m: np.ndarray
    cov: np.ndarray

    def __len__(self) -> int:
        return int(self.mins.shape[0])

    @property
    def sizes(self) -> np.ndarray:
        return (self.maxs - self.mins).astype(np.float32)

    @property
    def box_centers(self) -> np.ndarray:
        return (0.5 * (self.maxs + self.mins)).astype(np.float32)


def segment(
    voxels: Voxels,
    points: np.ndarray,
    *,
    voxel_size_m: float,
    vertical_step_rad: float,
    min_voxels: int,
    min_points: int,
    intensity_sigmas: float,
    intensity_floor: float,
    split_min_major_m: float = 0.0,
    split_bin_m: float = 0.05,
    split_valley_ratio: float = 0.5,
    split_gap_m: float = 0.0,
    azimuth_step_rad: float = 0.0,
    attach_fragments: bool = False,
) -> Objects:
    """Chain voxels into objects and measure each object.

    Args:
        voxels: the frame's voxels.
        points: float32 (N, 3) the ROI points the voxels were built from (floor frame).
        voxel_size_m: voxel edge.
        vertical_step_rad: angle between neighbouring beams.
        min_voxels: chains with fewer voxels are not objects (reference code: more than 2).
        min_points: objects with fewer points are dropped.
        intensity_sigmas: chaining tolerance on mean intensity, in standard deviations.
        intensity_floor: lower bound of the standard deviation used (sensor quantisation).
        split_min_major_m: objects at least this wide are searched for a cut between bodies
            (0 disables); split_bin_m / split_valley_ratio: the profile's bin and valley depth.
        split_gap_m, azimuth_step_rad: a cut through an empty band this wide (and at least 2.5
            azimuth steps at the object's range) needs no tall parts (`SegmentParams.split_gap_m`).
        attach_fragments: a chain too small to be an object (cut off by the intensity rule)
            joins the object whose voxels it touches most (`SegmentParams.attach_fragments`).
    """
    v = len(voxels)
    if v == 0:
        return _empty(points.shape[0])
    r_h = np.hypot(voxels.centers[:, 0], voxels.centers[:, 1])
    gap_m = r_h * np.tan(vertical_step_rad)
    span_z = np.maximum(1, np.ceil(gap_m / voxel_size_m)).astype(np.int32)
    sd = None
    if voxels.intensity_var is not None:
        sd = np.maximum(np.sqrt(voxels.intensity_var), intensity_floor)
    labels = chain_voxels(voxels.keys, span_z, intensity_mean=voxels.intensity_mean, intensity_sd=sd,
                          intensity_sigmas=intensity_sigmas)
    n_chain = int(labels.max()) + 1
    chain_voxel_count = np.bincount(labels, minlength=n_chain)
    point_chain = np.where(voxels.point_voxel >= 0, labels[np.maximum(voxels.point_voxel, 0)], -1)
    chain_points = np.bincount(point_chain[point_chain >= 0], minlength=n_chain)
    good = (chain_voxel_count >= min_voxels) & (chain_points >= min_points)
    if attach_fragments and sd is not None and good.any() and not good.all():
        labels = _attach_fragments(voxels.keys, span_z, labels, good)
        chain_voxel_count = np.bincount(labels, minlength=n_chain)
        point_chain = np.where(voxels.point_voxel >= 0, labels[np.maximum(voxels.point_voxel, 0)], -1)
        chain_points = np.bincount(point_chain[point_chain >= 0], minlength=n_chain)
        good = (chain_voxel_count >= min_voxels) & (chain_points >= min_points)
    remap = np.full(n_chain, -1, np.int32)
    remap[good] = np.arange(int(good.sum()), dtype=np.int32)
    voxel_object = remap[labels]
    point_object = np.where(point_chain >= 0, remap[np.maximum(point_chain, 0)], -1).astype(np.int32)
    m = int(good.sum())
    if m == 0:
        return _empty(points.shape[0], voxel_object=voxel_object)
    objects = measure(points, point_object, voxel_object, m)
    if split_min_major_m > 0:
        # Every wide object is searched, room-sized chains too: a person touching a wall chains
        # with it, and the cut is what frees them (measured: sim case 5 F1 0.84 vs 0.82 without).
        candidates = np.flatnonzero(np.maximum(objects.major_m, objects.minor_m) >= split_min_major_m).tolist()
        point_object, m2 = _split_wide(points, point_object, m, candidates, min_major_m=split_min_major_m,
                                       bin_m=split_bin_m, valley_ratio=split_valley_ratio, min_part_points=min_points,
                                       gap_m=split_gap_m, azimuth_step_rad=azimuth_step_rad)
        if m2 != m:  # something was cut: re-measure; a voxel goes with (one of) its points
            voxel_object = _voxel_object(voxels.point_voxel, point_object, v)
            objects = measure(points, point_object, voxel_object, m2)
    return objects


def _attach_fragments(keys: np.ndarray, span_z: np.ndarray, labels: np.ndarray, good: np.ndarray) -> np.ndarray:
    """Chain labels with every fragment chain (not `good`) merged into the good chain its voxels
    touch most (the chaining neighbourhood, intensity ignored); fragments touching none stay."""
    frag = np.flatnonzero(~good[labels])
    kept = np.flatnonzero(good[labels])
    if frag.size == 0 or kept.size == 0:
        return labels
    codes = _cell_codes(keys[kept])
    order = np.argsort(codes, kind="stable")
    sorted_codes = codes[order]
    reach = int(span_z[frag].max())
    offs = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in range(-reach, reach + 1)], np.int64)
    nb = keys[frag].astype(np.int64)[:, None, :] + offs[None, :, :]  # (F, K, 3)
    in_reach = np.abs(offs[None, :, 2]) <= span_z[frag][:, None]
    q = _cell_codes(nb.reshape(-1, 3)).reshape(nb.shape[:2])
    pos = np.minimum(np.searchsorted(sorted_codes, q), sorted_codes.size - 1)
    hit = (sorted_codes[pos] == q) & in_reach
    f_idx, k_idx = np.nonzero(hit)
    if f_idx.size == 0:
        return labels
    frag_chain = labels[frag[f_idx]]
    good_chain = labels[kept[order[pos[f_idx, k_idx]]]]
    # The good chain with the most links from each fragment chain (ties: the lower label).
    pairs, counts = np.unique(np.column_stack([frag_chain, good_chain]), axis=0, return_counts=True)
    best: dict[int, tuple[int, int]] = {}
    for (fc, gc), n in zip(pairs.tolist(), counts.tolist()):
        if fc not in best or n > best[fc][0]:
            best[fc] = (n, gc)
    target = np.arange(labels.max() + 1)
    for fc, (_, gc) in best.items():
        target[fc] = gc
    return target[labels].astype(np.int32)


def _cell_codes(keys: np.ndarray) -> np.ndarray:
    k = keys.astype(np.int64) + 1048576
    return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]


def measure(points: np.ndarray, point_object: np.ndarray, voxel_object: np.ndarray, m: int) -> Objects:
    """Bounds, centroid, covariance, principal horizontal extents and range of each object."""
    if m == 0:
        return _empty(points.shape[0], voxel_object=voxel_object)
    sel = point_object >= 0
    obj = point_object[sel].astype(np.int32)
    pts = np.ascontiguousarray(points[sel], np.float32)
    sums, outer, mins, maxs, _, _ = group_moments(pts, None, obj, m)
    counts = np.bincount(obj, minlength=m).astype(np.float64)
    cen = sums / counts[:, None]
    cov = outer / counts[:, None, None] - cen[:, :, None] * cen[:, None, :]
    # Principal horizontal axes per object from the 2x2 scatter of its points.
    yaw = 0.5 * np.arctan2(2 * cov[:, 0, 1], cov[:, 0, 0] - cov[:, 1, 1])
    ca, sa = np.cos(yaw)[obj], np.sin(yaw)[obj]
    dx, dy = pts[:, 0] - cen[obj, 0], pts[:, 1] - cen[obj, 1]
    uw = np.column_stack([dx * ca + dy * sa, -dx * sa + dy * ca, np.zeros(dx.shape[0])]).astype(np.float32)
    _, _, uw_min, uw_max, _, _ = group_moments(uw, None, obj, m)
    return Objects(
        voxel_object=voxel_object,
        point_object=point_object,
        mins=mins.astype(np.float32),
        maxs=maxs.astype(np.float32),
        centroids=cen.astype(np.float32),
        n_points=counts.astype(np.int32),
        n_voxels=np.bincount(voxel_object[voxel_object >= 0], minlength=m).astype(np.int32),
        major_m=(uw_max[:, 0] - uw_min[:, 0]).astype(np.float32),
        minor_m=(uw_max[:, 1] - uw_min[:, 1]).astype(np.float32),
        yaw_rad=yaw.astype(np.float32),
        range_m=np.hypot(cen[:, 0], cen[:, 1]).astype(np.float32),
        cov=np.maximum(cov, -np.inf).astype(np.float32),
    )


def _split_wide(
    points: np.ndarray, point_object: np.ndarray, m: int, candidates: list[int], *, min_major_m: float, bin_m: float,
    valley_ratio: float, min_part_points: int, gap_m: float = 0.0, azimuth_step_rad: float = 0.0,
) -> tuple[np.ndarray, int]:
    """Split objects wider than one person at the deepest valley of their point profile.

    People walking side by side touch within a voxel and chain into one object. Along the
    object's main horizontal axis, two bodies make two humps of points; where the profile between
    them drops below `valley_ratio` of the lower hump, the object is cut in two (repeatedly, so
    three people side by side become three objects). Not in the paper: added because side-by-side
    walkers are a reported failure of voxel chaining. A cut through an empty band at least
    `gap_m` wide (and 2.5 azimuth steps at the object's range) separates parts of any height.
    """
    out = point_object.copy()
    queue = list(candidates)
    next_id = m
    while queue:
        obj = queue.pop()
        idx = np.flatnonzero(out == obj)
        if idx.size < 2 * min_part_points:
            continue
        pts = points[idx]
        best = None  # (valley depth ratio, mask of one side)
        # Both horizontal principal axes: two people walking diagonally to the sensor make an
        # object as deep as it is wide, and the valley lies along whichever axis joins them.
        z = pts[:, 2]
        band_per_m, reach_m = 2.5 * azimuth_step_rad, float(np.hypot(*pts[:, :2].mean(axis=0)))
        # The profile is taken over the upper half of the object: two people make two torsos
        # there, while one person with legs apart or arms out has one torso in the middle.
        upper = z >= z.min() + 0.5 * (z.max() - z.min())
        for u in _principal_axes_coords(pts):
            if np.ptp(u) < min_major_m:
                continue
            # Empty space between two things at every height: a cut whatever their heights.
            if gap_m > 0 and (gap := _gap(u, min_part_points)) is not None \
                    and gap[0] >= max(gap_m, band_per_m * reach_m):
                best = (0.0, u > gap[1])
                break
            if upper.sum() < 2 * min_part_points:
                continue
            cut = _valley(u[upper], min_extent_m=0.5 * min_major_m, bin_m=bin_m, valley_ratio=valley_ratio)
            if cut is None:
                continue
            ratio, threshold = cut
            right = u > threshold
            if right.sum() < min_part_points or (~right).sum() < min_part_points:
                continue
            # Each part must stand as tall as a body: an arm held out (jumping jacks,
            # stretching) makes a valley too, but it hangs in the air.
            tall = 0.7 * float(z.max() - z.min())
            if min(float(np.ptp(z[right])), float(np.ptp(z[~right]))) < tall:
                continue
            if best is None or ratio < best[0]:
                best = (ratio, right)
        if best is None:
            continue
        out[idx[best[1]]] = next_id
        queue.extend([obj, next_id])
        next_id += 1
    return out, next_id


def _principal_axes_coords(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of the points along the major and the minor horizontal axis of the set."""
    d = pts[:, :2] - pts[:, :2].mean(axis=0)
    vecs = np.linalg.eigh(d.T @ d)[1]
    return d @ vecs[:, 1], d @ vecs[:, 0]


def _gap(u: np.ndarray, min_part_points: int) -> tuple[float, float] | None:
    """(width, cut position) of the widest empty stretch of u with `min_part_points` on each side."""
    if u.size < 2 * min_part_points:
        return None
    s = np.sort(u)
    first = min_part_points - 1  # the gap after s[k] leaves k + 1 points below it
    d = np.diff(s)[first: u.size - min_part_points]
    if d.size == 0:
        return None
    k = first + int(np.argmax(d))
    return float(s[k + 1] - s[k]), 0.5 * float(s[k] + s[k + 1])


def _valley(u: np.ndarray, *, min_extent_m: float, bin_m: float, valley_ratio: float) -> tuple[float, float] | None:
    """(depth ratio, cut position) of the deepest valley in the middle half of u's profile."""
    extent = float(u.max() - u.min())
    if extent < min_extent_m:
        return None
    bins = max(3, int(np.ceil(extent / bin_m)))
    hist, edges = np.histogram(u, bins=bins)
    smooth = np.convolve(hist, np.array([1.0, 2.0, 1.0]) / 4.0, mode="same")
    # Candidate cuts leave at least a quarter of the extent on each side (a body is wide).
    lo, hi = int(bins * 0.25), int(np.ceil(bins * 0.75))
    if hi <= lo:
        return None
    cut = lo + int(np.argmin(smooth[lo:hi]))
    peak = min(smooth[: cut + 1].max(), smooth[cut:].max())
    if peak <= 0 or smooth[cut] > valley_ratio * peak:
        return None
    return float(smooth[cut] / peak), 0.5 * float(edges[cut] + edges[cut + 1])


def _voxel_object(point_voxel: np.ndarray, point_object: np.ndarray, v: int) -> np.ndarray:
    """Object of each voxel after splitting: that of one of its points (a cut leaves at most a
    voxel's width of ambiguity, and the objects' own measures come from their points)."""
    vo = np.full(v, -1, np.int32)
    sel = (point_voxel >= 0) & (point_object >= 0)
    vo[point_voxel[sel]] = point_object[sel]
    return vo


def _empty(n_points: int, *, voxel_object: np.ndarray | None = None) -> Objects:
    z3 = np.zeros((0, 3), np.float32)
    z = np.zeros(0, np.float32)
    zi = np.zeros(0, np.int32)
    return Objects(
        voxel_object=np.zeros(0, np.int32) if voxel_object is None else voxel_object,
        point_object=np.full(n_points, -1, np.int32),
        mins=z3, maxs=z3, centroids=z3, n_points=zi, n_voxels=zi, major_m=z, minor_m=z, yaw_rad=z, range_m=z,
        cov=np.zeros((0, 3, 3), np.float32),
    )
