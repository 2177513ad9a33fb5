"""Adaptive nested-ring Euclidean clustering of the online-SVM method.

Yan, Duckett, Bellotto (IROS 2017), section IV-A "Cluster Detector":

1. Ground removal by a height band (`remove_ground`): points at or below the floor plus a
   margin, and points above a maximum height, are dropped.
2. Nested rings: the distance threshold that keeps a person in one piece grows with range,
   because the vertical gap between two beams is d = 2·r·tan(Θ/2) (eq. 4, Θ the vertical
   angular resolution). The paper takes thresholds at fixed steps d_i = i·Δd (Δd = 0.1 m),
   inverts eq. 4 to r_i = d_i / (2·tan(Θ/2)) and rounds down to whole metres, R_i = ⌊r_i⌋:
   ring i is R_{i-1} < r <= R_i (3D range) and is clustered with threshold d_i.
   For a VLP-16 (Θ = 2°) that gives outer radii 2, 5, 8, ..., 40 m (widths 2,3,3,3,3,3,3,2,
   3,...), exactly the reference code's table (the external repository LCAS/online_learning),
   whose tolerances 0.1·(i+1) also equal eq. 4 at each outer radius rounded up to 0.1 m.
   The edges follow from the sensor preset (`SensorModel.vertical_step_rad`), so an OS1-32
   (Θ = 33.2°/31 = 1.07°) gets rings 5, 10, 16, 21, 26, 32, 37, ... m with no hand table.
3. Euclidean clustering per ring (eq. 3) by `rrtrack.kernels.cluster`.
4. The human-size filter (eq. 5): 0.2 <= w, d <= 1.0 m and 0.2 <= h <= 2.0 m on the
   cluster's axis-aligned box in the sensor frame. Every cluster is kept; `human_size` says
   whether it passed, so a viewer can show why one was dropped.

Decisions (beyond the paper):

* Ring boundaries. The paper clusters each ring on its own, which cuts a person standing on
  a boundary into two halves that may both fail the size filter. By default
  (`merge_across_rings=True`) a point of an inner ring is also linked to a point of an outer
  ring within the outer ring's (larger) tolerance: near the boundary both points are at about
  the outer radius, where the outer tolerance is the beam gap eq. 4 asks for. Clustering is
  then still a single well-defined graph (link p, q when |p - q| <= tol of the outer of their
  two rings). `merge_across_rings=False` reproduces the paper. A merged cluster's `ring` is
  the ring holding most of its points.
* Point-count bounds (`min_points`, `max_points`) drop clusters as PCL's
  EuclideanClusterExtraction does in the reference code (5 ... 30000): they are part of
  cluster extraction, not of the size filter, and fewer than 5 points carry no shape.
* Non-finite rows are dropped (label -1), not rejected: organized drivers fill no-returns
  with NaN, and one such row should not fail the frame. Points beyond `max_range_m` too.
* `ground_margin_m` = 0.1 m above the floor: with a zero margin about half of the floor
  returns survive the range noise and chain into one floor-wide cluster; the paper accepts
  losing "small parts of the object bottom" (section IV-A).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rrtrack.errors import ConfigError
from rrtrack.kernels.cluster import cluster_summary, euclidean_clusters
from rrtrack.kernels.unionfind import find, link
from rrtrack.sensors import SensorModel

# Safety stop for the ring construction: a vertical step of micro-radians would need millions.
_MAX_RINGS = 10_000


@dataclass(frozen=True, slots=True)
class ClusteringParams:
    """Parameters of the adaptive clustering (paper section IV-A; reference code values).

    Attributes:
        tolerance_step_m: Δd, the step between the rings' distance thresholds d_i = i·Δd
            (paper: 0.1 m). Ring widths follow from it and the sensor's vertical resolution.
        radius_step_m: ring radii r_i are rounded down to a multiple of this (paper: whole
            metres, R_i = ⌊r_i⌋).
        ring_edges_m: optional hand table of outer ring radii (strictly increasing), e.g. the
            reference code's HDL-32E widths; their tolerances are then eq. 4 at each outer
            radius rounded up to `tolerance_step_m`. None (default): built from the sensor.
        max_range_m: points farther (3D range) are not clustered; the last ring ends here
            (reference code: 40 m, the VLP-16 table's outer radius).
        tolerance_scale: every tolerance is multiplied by this (1.0 = the paper). Eq. 4 is
            the gap of two beams hitting a surface square to the ray; the top and bottom beams
            of a ±16.6° sensor meet a vertical wall ~9 % farther apart, which a scale of
            ~1.1 covers.
        merge_across_rings: link clusters across ring boundaries (module docstring).
        min_points, max_points: clusters outside these point counts are dropped (reference
            code: 5 and 30000).
        min_extent_xy_m, max_extent_xy_m: human-size filter on the x and y extents (eq. 5).
        min_extent_z_m, max_extent_z_m: human-size filter on the z extent (eq. 5; the
            reference code's offline detector uses 0.5 m as the lower bound).
        ground_margin_m: `remove_ground` drops points at or below floor + this.
        max_height_m: `remove_ground` drops points higher than this above the floor
            (reference: 1.2 m in the frame of a sensor 0.8 m above the floor, i.e. 2.0 m).
        merge_fragments: join clusters into one whose bird's-eye boxes lie within
            `fragment_gap_scale` x their ring's tolerance of each other, as long as the joined
            box stays within the human-size maxima (`merge_fragment_clusters`). Off = the paper.
        fragment_gap_scale: the bird's-eye gap allowed between fragments, in ring tolerances.
    """

    tolerance_step_m: float = 0.1
    radius_step_m: float = 1.0
    ring_edges_m: tuple[float, ...] | None = None
    max_range_m: float = 40.0
    tolerance_scale: float = 1.0
    merge_across_rings: bool = True
    min_points: int = 5
    max_points: int = 30000
    min_extent_xy_m: float = 0.2
    max_extent_xy_m: float = 1.0
    min_extent_z_m: float = 0.2
    max_extent_z_m: float = 2.0
    ground_margin_m: float = 0.1
    max_height_m: float = 2.0
    merge_fragments: bool = False
    fragment_gap_scale: float = 1.0

    def __post_init__(self) -> None:
        positive = ("tolerance_step_m", "radius_step_m", "max_range_m", "tolerance_scale", "max_height_m")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"clustering.{name}", f"must be a positive number, got {value!r}")
        if not (1 <= self.min_points <= self.max_points):
            raise ConfigError("clustering.min_points", "need 1 <= min_points <= max_points",
                              f"got {self.min_points}, {self.max_points}")
        for lo, hi in (("min_extent_xy_m", "max_extent_xy_m"), ("min_extent_z_m", "max_extent_z_m")):
            if not (0 <= getattr(self, lo) <= getattr(self, hi)):
                raise ConfigError(f"clustering.{lo}", f"need 0 <= {lo} <= {hi}")
        if not math.isfinite(self.ground_margin_m):
            raise ConfigError("clustering.ground_margin_m", "must be finite")
        if self.ring_edges_m is not None:
            e = np.asarray(self.ring_edges_m, np.float64)
            if e.ndim != 1 or e.size == 0 or not np.all(np.isfinite(e)) or e[0] <= 0 or np.any(np.diff(e) <= 0):
                raise ConfigError("clustering.ring_edges_m", "must be positive and strictly increasing",
                                  f"got {self.ring_edges_m!r}")


@dataclass(frozen=True, slots=True, eq=False)
class Clusters:
    """Clusters of one frame, with indices back into the clustered points.

    Attributes:
        labels: int32 (N,) cluster of every input point, -1 for points in no cluster (too
            far, non-finite, or in a cluster dropped for its point count).
        point_index: int32 (M,) member points, cluster by cluster, ascending within one.
        offsets: int64 (C + 1,) cluster c is point_index[offsets[c]:offsets[c + 1]].
        centers: float32 (C, 3) centroid (eq. 8), sensor frame, metres.
        mins, maxs: float32 (C, 3) axis-aligned bounds, metres.
        ring: int16 (C,) ring holding most of the cluster's points.
        human_size: bool (C,) passed the human-size filter (eq. 5).
        ring_edges_m: float64 (K,) outer radius of every ring (3D range), metres.
        ring_tolerance_m: float64 (K,) distance tolerance of every ring, metres.
    """

    labels: np.ndarray
    point_index: np.ndarray
    offsets: np.ndarray
    centers: np.ndarray
    mins: np.ndarray
    maxs: np.ndarray
    ring: np.ndarray
    human_size: np.ndarray
    ring_edges_m: np.ndarray
    ring_tolerance_m: np.ndarray

    def __post_init__(self) -> None:
        c = self.offsets.shape[0] - 1
        checks = (
            ("labels", self.labels, np.int32, None),
            ("point_index", self.point_index, np.int32, None),
            ("offsets", self.offsets, np.int64, (c + 1,)),
            ("centers", self.centers, np.float32, (c, 3)),
            ("mins", self.mins, np.float32, (c, 3)),
            ("maxs", self.maxs, np.float32, (c, 3)),
            ("ring", self.ring, np.int16, (c,)),
            ("human_size", self.human_size, np.bool_, (c,)),
            ("ring_tolerance_m", self.ring_tolerance_m, np.float64, self.ring_edges_m.shape),
        )
        for name, arr, dtype, shape in checks:
            if arr.dtype != dtype:
                raise TypeError(f"Clusters.{name}: dtype {arr.dtype}, expected {np.dtype(dtype)}")
            if shape is not None and arr.shape != shape:
                raise ValueError(f"Clusters.{name}: shape {arr.shape}, expected {shape}")
        if c < 0 or self.offsets[0] != 0 or self.offsets[-1] != self.point_index.shape[0]:
            raise ValueError("Clusters.offsets must start at 0 and end at len(point_index)")

    def __len__(self) -> int:
        return int(self.offsets.shape[0] - 1)

    @property
    def counts(self) -> np.ndarray:
        """int64 (C,) points per cluster."""
        return np.diff(self.offsets)

    @property
    def extents_m(self) -> np.ndarray:
        """float32 (C, 3) box size (x, y, z) of every cluster, metres."""
        return self.maxs - self.mins

    def members(self, c: int) -> np.ndarray:
        """int32 point indices of cluster `c`."""
        return self.point_index[self.offsets[c]:self.offsets[c + 1]]

    @classmethod
    def empty(cls, n: int, edges_m: np.ndarray, tolerance_m: np.ndarray) -> Clusters:
        """No clusters over `n` points."""
        z3 = np.zeros((0, 3), np.float32)
        return cls(np.full(n, -1, np.int32), np.zeros(0, np.int32), np.zeros(1, np.int64), z3, z3.copy(), z3.copy(),
                   np.zeros(0, np.int16), np.zeros(0, bool), np.asarray(edges_m, np.float64),
                   np.asarray(tolerance_m, np.float64))


def _vertical_step_rad(sensor_or_vertical_step_rad: SensorModel | float) -> float:
    if isinstance(sensor_or_vertical_step_rad, SensorModel):
        theta = sensor_or_vertical_step_rad.vertical_step_rad
    else:
        theta = float(sensor_or_vertical_step_rad)
    if not (math.isfinite(theta) and 0.0 < theta < math.pi / 2):
        raise ConfigError("sensor.vertical_step", f"vertical step {theta!r} rad is not in (0, pi/2)")
    return theta


def beam_gap_m(range_m: float | np.ndarray, vertical_step_rad: float) -> float | np.ndarray:
    """Eq. 4: the gap d = 2·r·tan(Θ/2) between two neighbouring beams at range r."""
    return 2.0 * np.asarray(range_m, np.float64) * math.tan(vertical_step_rad / 2.0)


def ring_tolerances(
    sensor_or_vertical_step_rad: SensorModel | float, params: ClusteringParams = ClusteringParams()
) -> tuple[np.ndarray, np.ndarray]:
    """Outer radii of the nested rings and each ring's distance tolerance (section IV-A).

    Without `params.ring_edges_m`: thresholds d_i = i·Δd, radii R_i = ⌊d_i / (2·tan(Θ/2))⌋
    (rounded down to `radius_step_m`); a ring of zero width (R_i = R_{i-1}) is skipped, and the
    last ring ends at `max_range_m`. With `params.ring_edges_m`: those radii (cut at
    `max_range_m`) and eq. 4 at each outer radius rounded up to a multiple of Δd. Tolerances
    are then multiplied by `tolerance_scale`.

    Args:
        sensor_or_vertical_step_rad: a sensor preset (its `vertical_step_rad` is Θ) or Θ itself.
        params: clustering parameters.

    Returns:
        edges_m float64 (K,) strictly increasing outer radii, the last = max_range_m;
        tolerance_m float64 (K,) non-decreasing.

    Raises:
        ConfigError: Θ not in (0, pi/2), or more than 10000 rings.
    """
    theta = _vertical_step_rad(sensor_or_vertical_step_rad)
    gap_per_m = 2.0 * math.tan(theta / 2.0)
    step, r_max = params.tolerance_step_m, params.max_range_m
    edges: list[float] = []
    tols: list[float] = []
    if params.ring_edges_m is None:
        i = 0
        while not edges or edges[-1] < r_max:
            i += 1
            if i > _MAX_RINGS:
                raise ConfigError("clustering.tolerance_step_m", f"more than {_MAX_RINGS} rings up to {r_max} m")
            d_i = i * step
            # 1e-9: an r_i that is a whole radius step must not round down one step.
            radius = math.floor(d_i / gap_per_m / params.radius_step_m + 1e-9) * params.radius_step_m
            radius = min(radius, r_max)
            if radius > (edges[-1] if edges else 0.0):
                edges.append(radius)
                tols.append(d_i)
    else:
        for e in params.ring_edges_m:
            e = min(float(e), r_max)
            if edges and e <= edges[-1]:
                break
            edges.append(e)
            # Round eq. 4 up to the step (1e-9 guards a gap that is a whole step already).
            tols.append(max(1, math.ceil(gap_per_m * e / step - 1e-9)) * step)
        if edges[-1] < r_max:
            edges.append(r_max)
            tols.append(max(1, math.ceil(gap_per_m * r_max / step - 1e-9)) * step)
    tolerance = np.asarray(tols, np.float64) * params.tolerance_scale
    return np.asarray(edges, np.float64), np.maximum.accumulate(tolerance)


def remove_ground(
    points: np.ndarray, *, floor_z_m: float, params: ClusteringParams = ClusteringParams()
) -> tuple[np.ndarray, np.ndarray]:
    """The height band of section IV-A: keep floor + margin < z <= floor + max height.

    Assumes a level sensor over a flat floor, as the paper does. Non-finite rows are dropped.

    Args:
        points: float32 (N, 3), sensor frame, metres.
        floor_z_m: the floor's z in the sensor frame (minus the sensor height for a level
            sensor), from the pipeline's floor fit.
        params: `ground_margin_m` and `max_height_m` are used.

    Returns:
        The kept points float32 (K, 3) and their indices int32 (K,) into `points`.

    Raises:
        TypeError: points not float32 (N, 3).
        ValueError: floor_z_m not finite.
    """
    if not isinstance(points, np.ndarray) or points.dtype != np.float32 or points.ndim != 2 or points.shape[1] != 3:
        raise TypeError("remove_ground expects float32 (N, 3) points")
    if not math.isfinite(floor_z_m):
        raise ValueError(f"floor_z_m must be finite, got {floor_z_m!r}")
    z = points[:, 2]
    # The band of `height_band`, compared on z itself (subtracting the floor first would move
    # points lying exactly on a bound across it by one float32 rounding).
    keep = (z > floor_z_m + params.ground_margin_m) & (z <= floor_z_m + params.max_height_m)
    keep &= np.isfinite(points[:, 0]) & np.isfinite(points[:, 1])
    index = np.flatnonzero(keep).astype(np.int32)
    return points[index], index


def height_band(heights_m: np.ndarray, params: ClusteringParams = ClusteringParams()) -> np.ndarray:
    """int32 indices of the heights above the floor inside the band of section IV-A:
    ground_margin_m < h <= max_height_m (NaN heights are outside); `remove_ground` for z values."""
    h = np.asarray(heights_m)
    return np.flatnonzero((h > params.ground_margin_m) & (h <= params.max_height_m)).astype(np.int32)


def human_size(extents_m: np.ndarray, params: ClusteringParams = ClusteringParams()) -> np.ndarray:
    """Eq. 5 on (C, 3) box sizes (w, d, h): bool (C,), bounds inclusive."""
    e = np.asarray(extents_m)
    ex, ey, ez = e[:, 0], e[:, 1], e[:, 2]
    lo_xy, hi_xy = params.min_extent_xy_m, params.max_extent_xy_m
    return ((ex >= lo_xy) & (ex <= hi_xy) & (ey >= lo_xy) & (ey <= hi_xy)
            & (ez >= params.min_extent_z_m) & (ez <= params.max_extent_z_m))


def cluster(
    points: np.ndarray, *, sensor: SensorModel | float, params: ClusteringParams = ClusteringParams()
) -> Clusters:
    """Adaptive nested-ring Euclidean clustering with the human-size flag (section IV-A).

    Args:
        points: float32 (N, 3), sensor frame, metres, ground already removed
            (`remove_ground`). Non-finite rows and rows beyond `max_range_m` get label -1.
        sensor: the sensor preset, or its vertical angular resolution Θ in radians.
        params: clustering parameters.

    Returns:
        Clusters over `points`.

    Raises:
        TypeError: points not float32 (N, 3).
        ConfigError: unusable sensor resolution.
    """
    if not isinstance(points, np.ndarray) or points.dtype != np.float32 or points.ndim != 2 or points.shape[1] != 3:
        raise TypeError(f"cluster expects float32 (N, 3) points, got {getattr(points, 'dtype', type(points))} "
                        f"{getattr(points, 'shape', '')}")
    edges, tol = ring_tolerances(sensor, params)
    labels, point_ring, count = euclidean_clusters(
        points, edges_m=edges, tolerance_m=tol, merge_across_rings=params.merge_across_rings,
        min_points=1 if params.merge_fragments else params.min_points, max_points=params.max_points)
    if params.merge_fragments and count:
        labels, count = merge_fragment_clusters(points, labels, point_ring, count, tol, params)
    if count == 0:
        empty = Clusters.empty(points.shape[0], edges, tol)
        return Clusters(labels, empty.point_index, empty.offsets, empty.centers, empty.mins, empty.maxs,
                        empty.ring, empty.human_size, edges, tol)
    point_index, offsets, centers, mins, maxs, ring = cluster_summary(
        points, labels, point_ring, clusters=count, rings=edges.shape[0])
    return Clusters(labels, point_index, offsets, centers, mins, maxs, ring, human_size(maxs - mins, params),
                    edges, tol)


def merge_fragment_clusters(
    points: np.ndarray, labels: np.ndarray, point_ring: np.ndarray, count: int, tolerance_m: np.ndarray,
    params: ClusteringParams,
) -> tuple[np.ndarray, int]:
    """Join the pieces of one body that the ring tolerance cut apart (`params.merge_fragments`).

    Eq. 4 is the beam gap on a surface square to the ray; on a person's curved, sloping sides
    the gap between two beams is larger, and a person a few metres from a 32-beam sensor breaks
    into horizontal bands that each fail the human-size filter. Two clusters are joined when
    their bird's-eye (x-y) boxes are within `fragment_gap_scale` x the larger of their rings'
    tolerances of each other (any vertical gap: the pieces are stacked bands) and the joined
    box still fits the human-size maxima, so a wall or a table (already too big) never takes
    a piece, and two people are only joined when together they would fit one person's box.
    Pairs are joined nearest first. Clusters are made with `min_points` 1 first and the point
    bounds are applied to the joined clusters, so a small piece is not dropped before it joins.

    Args:
        points: float32 (N, 3) clustered points; labels int32 (N,) in [-1, count); point_ring
            int32 (N,); tolerance_m float64 (K,) ring tolerances.

    Returns:
        labels int32 (N,) renumbered in order of first point (-1 for dropped points), and C.
    """
    valid = labels >= 0
    lab = labels[valid]
    pts = points[valid].astype(np.float64)
    lo = np.full((count, 3), np.inf)
    hi = np.full((count, 3), -np.inf)
    np.minimum.at(lo, lab, pts)
    np.maximum.at(hi, lab, pts)
    ring_tol = np.zeros(count)
    np.maximum.at(ring_tol, lab, tolerance_m[point_ring[valid]])
    ext = hi - lo
    max_xy, max_z = params.max_extent_xy_m, params.max_extent_z_m
    cand = np.flatnonzero((ext[:, 0] <= max_xy) & (ext[:, 1] <= max_xy) & (ext[:, 2] <= max_z))
    parent = np.arange(count)
    if cand.size > 1:
        a, b = np.triu_indices(cand.size, 1)
        ca, cb = cand[a], cand[b]
        gap_xy = np.maximum(0.0, np.maximum(lo[ca, :2] - hi[cb, :2], lo[cb, :2] - hi[ca, :2]))
        gap = np.hypot(gap_xy[:, 0], gap_xy[:, 1])
        near = gap <= params.fragment_gap_scale * np.maximum(ring_tol[ca], ring_tol[cb])
        ca, cb, gap = ca[near], cb[near], gap[near]
        ulo, uhi = np.minimum(lo[ca], lo[cb]), np.maximum(hi[ca], hi[cb])
        fits = ((uhi[:, 0] - ulo[:, 0] <= max_xy) & (uhi[:, 1] - ulo[:, 1] <= max_xy)
                & (uhi[:, 2] - ulo[:, 2] <= max_z))
        ca, cb, gap = ca[fits], cb[fits], gap[fits]
        box_lo, box_hi = lo.copy(), hi.copy()
        for k in np.lexsort((cb, ca, gap)):  # nearest first, ties by cluster number
            ra, rb = find(parent, int(ca[k])), find(parent, int(cb[k]))
            if ra == rb:
                continue
            ulo, uhi = np.minimum(box_lo[ra], box_lo[rb]), np.maximum(box_hi[ra], box_hi[rb])
            e = uhi - ulo
            if e[0] <= max_xy and e[1] <= max_xy and e[2] <= max_z:
                link(parent, ra, rb)  # the smaller root stays the root
                root = min(ra, rb)
                box_lo[root], box_hi[root] = ulo, uhi
        for i in range(count):
            parent[i] = find(parent, i)
    root = parent[lab]
    sizes = np.bincount(root, minlength=count)
    keep = (sizes >= params.min_points) & (sizes <= params.max_points)
    # renumber the kept roots in order of their first point
    order = np.full(count, -1, np.int64)
    kept_pts = keep[root]
    firsts = np.unique(root[kept_pts], return_index=True)
    roots_by_first = firsts[0][np.argsort(firsts[1], kind="stable")]
    order[roots_by_first] = np.arange(roots_by_first.size)
    out = np.full(labels.shape[0], -1, np.int32)
    out[np.flatnonzero(valid)] = order[root].astype(np.int32)
    return out, int(roots_by_first.size)


@dataclass(frozen=True, slots=True, eq=False)
class HumanSizeClusters:
    """The adaptive clusters of some points and their human-size members, grouped (CSR).

    The online SVM classifies these clusters; the hybrid takes their points as regions of
    interest. One helper for both, so the two never select differently.

    Attributes:
        kept: int32 (K,) the frame points that were clustered (the clusters index into these).
        clusters: the clusters of `points_xyz[kept]`.
        human: int64 (H,) the human-size clusters' rows in `clusters`.
        members: int (P,) rows of `kept` on a human-size cluster, cluster after cluster.
        offsets: int64 (H + 1,) cluster h's members are `members[offsets[h]:offsets[h + 1]]`.
    """

    kept: np.ndarray
    clusters: Clusters
    human: np.ndarray
    members: np.ndarray
    offsets: np.ndarray


def human_size_clusters(
    points_xyz: np.ndarray, kept: np.ndarray, *, vertical_step_rad: float, params: ClusteringParams
) -> HumanSizeClusters:
    """Cluster `points_xyz[kept]` (section IV-A) and select the human-size clusters' members (eq. 5).

    Args:
        points_xyz: float32 (N, 3) the frame's points, sensor frame.
        kept: int32 (K,) the points to cluster: the height band (`height_band`) and whatever
            range the method searches.
        vertical_step_rad: the sensor's vertical resolution Θ.
        params: clustering parameters.
    """
    clusters = cluster(np.ascontiguousarray(points_xyz[kept]), sensor=vertical_step_rad, params=params)
    counts = clusters.counts
    # point_index is cluster after cluster, so the human-size members stay grouped.
    members = clusters.point_index[np.repeat(clusters.human_size, counts)]
    offsets = np.concatenate([[0], np.cumsum(counts[clusters.human_size])]).astype(np.int64)
    return HumanSizeClusters(kept, clusters, np.flatnonzero(clusters.human_size), members, offsets)
