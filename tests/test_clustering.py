"""Adaptive nested-ring clustering: the numba kernel against a slow scipy twin, ring tolerances
from eq. 4, ring-boundary behaviour, the human-size filter and the height band."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from rrtrack.errors import ConfigError
from rrtrack.kernels.cluster import cluster_summary, euclidean_clusters
from rrtrack.sensors import preset
from rrtrack.stages.clustering import (
    ClusteringParams,
    Clusters,
    beam_gap_m,
    cluster,
    human_size,
    remove_ground,
    ring_tolerances,
)

VLP16 = preset("vlp-16")
ONE = ClusteringParams(min_points=1)


# -- the slow twin: rings by searchsorted, every pair from a k-d tree, components by scipy ----


def twin_labels(points: np.ndarray, edges: np.ndarray, tol: np.ndarray, *, merge: bool, min_points: int = 1,
                max_points: int = 2**31 - 1) -> tuple[np.ndarray, np.ndarray]:
    """Labels and point rings as the kernel defines them, the obvious way."""
    p = points.astype(np.float64)
    n = len(p)
    r = np.sqrt(p[:, 0] * p[:, 0] + p[:, 1] * p[:, 1] + p[:, 2] * p[:, 2])
    inside = r <= edges[-1]  # False for NaN
    ring = np.where(inside, np.searchsorted(edges, np.where(inside, r, 0.0), side="left"), -1).astype(np.int32)
    idx = np.flatnonzero(inside)
    labels = np.full(n, -1, np.int32)
    if idx.size == 0:
        return labels, ring
    pairs = cKDTree(p[idx]).query_pairs(r=float(tol.max()) * (1 + 1e-9), output_type="ndarray")
    a, b = idx[pairs[:, 0]], idx[pairs[:, 1]]
    d = p[a] - p[b]
    d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
    if merge:
        t = tol[np.maximum(ring[a], ring[b])]
        linked = d2 <= t * t
    else:
        t = tol[ring[a]]
        linked = (ring[a] == ring[b]) & (d2 <= t * t)
    graph = coo_matrix((np.ones(int(linked.sum())), (a[linked], b[linked])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    comp = comp[idx]
    # number components by their first point, then drop by size
    _, first, inverse, counts = np.unique(comp, return_index=True, return_inverse=True, return_counts=True)
    rank = np.empty(first.size, np.int64)
    rank[np.argsort(first)] = np.arange(first.size)
    keep = (counts >= min_points) & (counts <= max_points)
    new = np.full(first.size, -1, np.int64)
    kept_by_first = [c for c in np.argsort(first) if keep[c]]
    new[kept_by_first] = np.arange(len(kept_by_first))
    labels[idx] = new[inverse.reshape(-1)]
    return labels, ring


def twin_summary(points: np.ndarray, labels: np.ndarray, ring: np.ndarray, rings: int) -> dict[str, np.ndarray]:
    c_n = int(labels.max()) + 1 if labels.size else 0
    members = [np.flatnonzero(labels == c) for c in range(c_n)]
    p = points.astype(np.float64)
    return {
        "point_index": np.concatenate(members).astype(np.int32) if members else np.zeros(0, np.int32),
        "offsets": np.concatenate([[0], np.cumsum([m.size for m in members])]).astype(np.int64),
        "centers": np.array([p[m].mean(axis=0) for m in members], np.float32).reshape(-1, 3),
        "mins": np.array([p[m].min(axis=0) for m in members], np.float32).reshape(-1, 3),
        "maxs": np.array([p[m].max(axis=0) for m in members], np.float32).reshape(-1, 3),
        "ring": np.array([np.bincount(ring[m], minlength=rings).argmax() for m in members], np.int16),
    }


def blobs(rng: np.random.Generator, *, n_blobs: int = 25, per_blob: int = 60, noise: int = 400,
          half_width_m: float = 14.0) -> np.ndarray:
    """People-sized Gaussian blobs, a few flat walls and uniform clutter, float32."""
    centres = rng.uniform(-half_width_m, half_width_m, (n_blobs, 3)) * [1, 1, 0.1]
    sigma = rng.uniform(0.05, 0.4, (n_blobs, 1))
    pts = [centres[i] + sigma[i] * rng.standard_normal((per_blob, 3)) for i in range(n_blobs)]
    for _ in range(3):  # walls: a plane of points 5 cm apart with 1 cm noise
        origin = rng.uniform(-half_width_m, half_width_m, 3) * [1, 1, 0.1]
        u, v = np.meshgrid(np.arange(0, 3, 0.05), np.arange(0, 1.5, 0.05))
        wall = origin + np.stack([u.ravel(), np.zeros(u.size), v.ravel()], 1) + 0.01 * rng.standard_normal((u.size, 3))
        pts.append(wall)
    pts.append(rng.uniform(-half_width_m, half_width_m, (noise, 3)))
    out = np.concatenate(pts).astype(np.float32)
    # duplicates (the same return twice) and a shuffled order
    out = np.concatenate([out, out[rng.choice(len(out), 50)]])
    return out[rng.permutation(len(out))]


RING_SETS = {
    "vlp16": ring_tolerances(VLP16, ClusteringParams(max_range_m=20.0)),
    "os1-32": ring_tolerances(preset("os1-32"), ClusteringParams(max_range_m=20.0)),
    # a ring narrower than the next ring's tolerance: guests come from two rings in
    "thin": (np.array([4.0, 4.1, 9.0, 20.0]), np.array([0.15, 0.2, 0.45, 0.6])),
    "single": (np.array([np.inf]), np.array([0.3])),
}


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("merge", [True, False])
@pytest.mark.parametrize("rings", RING_SETS)
def test_kernel_matches_twin_on_random_scenes(seed: int, merge: bool, rings: str) -> None:
    """Labels, point rings and per-cluster summaries equal the k-d tree twin exactly."""
    rng = np.random.default_rng(seed)
    pts = blobs(rng)
    edges, tol = RING_SETS[rings]
    labels, ring, count = euclidean_clusters(pts, edges_m=edges, tolerance_m=tol, merge_across_rings=merge)
    want, want_ring = twin_labels(pts, edges, tol, merge=merge)
    np.testing.assert_array_equal(ring, want_ring)
    np.testing.assert_array_equal(labels, want)
    assert count == want.max() + 1
    assert 30 <= count < len(pts)  # the scene has structure: neither all noise nor one cluster
    got = cluster_summary(pts, labels, ring, clusters=count, rings=len(edges))
    exp = twin_summary(pts, labels, ring, len(edges))
    for name, value in zip(("point_index", "offsets", "centers", "mins", "maxs", "ring"), got):
        np.testing.assert_array_equal(value, exp[name], err_msg=name)


@pytest.mark.parametrize("seed", range(3))
def test_point_count_bounds_match_twin(seed: int) -> None:
    """Clusters outside [min_points, max_points] are dropped and the rest renumbered in order."""
    rng = np.random.default_rng(10 + seed)
    pts = blobs(rng)
    edges, tol = RING_SETS["vlp16"]
    labels, _, count = euclidean_clusters(pts, edges_m=edges, tolerance_m=tol, min_points=5, max_points=80)
    want, _ = twin_labels(pts, edges, tol, merge=True, min_points=5, max_points=80)
    np.testing.assert_array_equal(labels, want)
    sizes = np.bincount(labels[labels >= 0])
    assert count == sizes.size and sizes.min() >= 5 and sizes.max() <= 80


def test_single_tolerance_equals_dbscan_min_samples_1() -> None:
    """One ring of tolerance eps partitions points as DBSCAN(eps, min_samples=1)."""
    from sklearn.cluster import DBSCAN

    pts = blobs(np.random.default_rng(7))
    labels, _, _ = euclidean_clusters(pts, edges_m=np.array([np.inf]), tolerance_m=np.array([0.25]))
    ref = DBSCAN(eps=0.25, min_samples=1).fit(pts.astype(np.float64)).labels_
    # same partition: a bijection between the label sets
    pairs = np.unique(np.stack([labels, ref], 1), axis=0)
    assert len(pairs) == len(np.unique(labels)) == len(np.unique(ref))


def test_labels_numbered_by_first_point_and_partition_order_free() -> None:
    """Cluster c's first point comes before cluster c+1's, and permuting the input permutes the
    partition only."""
    rng = np.random.default_rng(3)
    pts = blobs(rng)
    res = cluster(pts, sensor=VLP16, params=ONE)
    _, first = np.unique(res.labels[res.labels >= 0], return_index=True)
    assert np.all(np.diff(np.flatnonzero(res.labels >= 0)[first]) > 0)
    perm = rng.permutation(len(pts))
    again = cluster(pts[perm], sensor=VLP16, params=ONE)
    pairs = np.unique(np.stack([res.labels[perm], again.labels], 1), axis=0)
    assert len(pairs) == len(res) == len(again)


# -- edge cases -------------------------------------------------------------------------------


def test_empty_input() -> None:
    """No points: no clusters, empty arrays of the stated dtypes."""
    res = cluster(np.zeros((0, 3), np.float32), sensor=VLP16)
    assert len(res) == 0
    assert res.labels.shape == (0,) and res.labels.dtype == np.int32
    assert res.offsets.tolist() == [0] and res.centers.shape == (0, 3) and res.human_size.shape == (0,)


def test_one_point() -> None:
    """One point is a cluster of one with min_points=1, and noise with the default 5."""
    pts = np.array([[3.0, 1.0, 0.5]], np.float32)
    res = cluster(pts, sensor=VLP16, params=ONE)
    assert len(res) == 1 and res.labels.tolist() == [0]
    np.testing.assert_array_equal(res.centers, pts)
    assert res.ring.tolist() == [1]  # range 3.2 m: ring (2, 5] m
    assert not res.human_size[0]
    assert cluster(pts, sensor=VLP16).labels.tolist() == [-1]


def test_all_points_identical() -> None:
    """A hundred copies of one point are one cluster with zero extent (not human-sized)."""
    pts = np.tile(np.array([[6.0, -2.0, 0.3]], np.float32), (100, 1))
    res = cluster(pts, sensor=VLP16)
    assert len(res) == 1 and res.counts.tolist() == [100]
    assert np.all(res.labels == 0)
    np.testing.assert_array_equal(res.extents_m, np.zeros((1, 3), np.float32))
    assert res.human_size.tolist() == [False]


def test_non_finite_rows_are_dropped() -> None:
    """NaN and inf rows get label -1; the other points cluster as without them."""
    rng = np.random.default_rng(5)
    pts = blobs(rng, n_blobs=10, noise=50)
    bad = pts.copy()
    rows = rng.choice(len(pts), 40, replace=False)
    bad[rows[:20], rng.integers(0, 3, 20)] = np.nan
    bad[rows[20:], rng.integers(0, 3, 20)] = np.inf
    res = cluster(bad, sensor=VLP16, params=ONE)
    assert np.all(res.labels[rows] == -1)
    ok = np.setdiff1d(np.arange(len(pts)), rows)
    clean = cluster(pts[ok], sensor=VLP16, params=ONE)
    np.testing.assert_array_equal(res.labels[ok], clean.labels)
    np.testing.assert_array_equal(res.centers, clean.centers)
    # also with one unbounded ring, where an inf range would otherwise be "inside"
    labels, ring, count = euclidean_clusters(bad, edges_m=np.array([np.inf]), tolerance_m=np.array([0.3]))
    assert np.all(labels[rows] == -1) and np.all(ring[rows] == -1)
    want, _ = twin_labels(pts[ok], np.array([np.inf]), np.array([0.3]), merge=True)
    np.testing.assert_array_equal(labels[ok], want)


def test_points_beyond_max_range_are_dropped() -> None:
    """Points farther than max_range_m (3D) are not clustered."""
    pts = np.array([[39.9, 0, 0], [39.95, 0, 0], [40.5, 0, 0], [40.6, 0, 0]], np.float32)
    res = cluster(pts, sensor=VLP16, params=ONE)
    assert res.labels.tolist() == [0, 0, -1, -1]


def test_tolerance_is_inclusive_on_an_exact_lattice() -> None:
    """Points exactly one tolerance apart link (<=, eq. 3); a hair more apart they do not,
    also where the points sit exactly on grid cell boundaries."""
    edges, tol = np.array([np.inf]), np.array([0.25])
    line = np.zeros((9, 3), np.float32)
    line[:, 0] = np.arange(9) * 0.25  # exact in float32: multiples of the cell size
    labels, _, count = euclidean_clusters(line, edges_m=edges, tolerance_m=tol)
    assert count == 1 and np.all(labels == 0)
    apart = line.copy()
    apart[:, 0] = np.arange(9) * np.float32(0.2501)
    labels, _, count = euclidean_clusters(apart, edges_m=edges, tolerance_m=tol)
    assert count == 9 and labels.tolist() == list(range(9))
    cube = np.stack(np.meshgrid(*[np.arange(4) * 0.25] * 3), -1).reshape(-1, 3).astype(np.float32)
    labels, _, count = euclidean_clusters(cube - 0.5, edges_m=edges, tolerance_m=tol)
    assert count == 1


def test_kernel_rejects_bad_input() -> None:
    """Wrong dtype or shape, and unordered rings, raise with a message that says which."""
    edges, tol = np.array([5.0]), np.array([0.2])
    with pytest.raises(TypeError, match="float32 \\(N, 3\\)"):
        euclidean_clusters(np.zeros((3, 3)), edges_m=edges, tolerance_m=tol)
    with pytest.raises(TypeError, match="float32 \\(N, 3\\)"):
        cluster(np.zeros((3, 2), np.float32), sensor=VLP16)
    with pytest.raises(ValueError, match="strictly increasing"):
        euclidean_clusters(np.zeros((3, 3), np.float32), edges_m=np.array([5.0, 4.0]), tolerance_m=np.array([0.1, 0.2]))
    with pytest.raises(ValueError, match="non-decreasing"):
        euclidean_clusters(np.zeros((3, 3), np.float32), edges_m=np.array([4.0, 5.0]), tolerance_m=np.array([0.2, 0.1]))
    for far in (1e6, 3e38):
        with pytest.raises(ValueError, match="too far out"):
            euclidean_clusters(np.array([[far, 0, 0]], np.float32), edges_m=np.array([np.inf]),
                               tolerance_m=np.array([0.1]))


# -- rings ------------------------------------------------------------------------------------


def test_vlp16_rings_reproduce_the_reference_table() -> None:
    """Θ = 2°: radii 2, 5, 8, ... 40 m (widths 2,3,3,3,3,3,3,2,3,...) and tolerance 0.1·(i+1) m,
    which is eq. 4 at each outer radius rounded up to 0.1 m (the external repository LCAS/online_learning)."""
    edges, tol = ring_tolerances(VLP16)
    assert math.isclose(VLP16.vertical_step_rad, math.radians(2.0), rel_tol=1e-9)
    np.testing.assert_array_equal(np.diff(np.concatenate([[0.0], edges])), [2, 3, 3, 3, 3, 3, 3, 2, 3, 3, 3, 3, 3, 3])
    np.testing.assert_allclose(tol, 0.1 * np.arange(1, 15), rtol=1e-12)
    gap = beam_gap_m(edges, VLP16.vertical_step_rad)
    assert np.all(gap <= tol + 1e-12)  # every ring's tolerance covers its outer beam gap
    np.testing.assert_allclose(np.ceil(gap / 0.1 - 1e-9) * 0.1, tol, rtol=1e-12)
    # the paper's example: at 9 m the threshold is >= 0.314 m and the point is in the 4th ring
    assert math.isclose(float(beam_gap_m(9.0, math.radians(2.0))), 0.314, abs_tol=5e-4)
    assert np.searchsorted(edges, 9.0) == 3 and math.isclose(tol[3], 0.4)


def test_os1_32_rings_follow_from_the_preset() -> None:
    """Θ = 33.2°/31 ≈ 1.071°: r_i = 5.35·i m, so radii 5, 10, 16, 21, 26, 32, 37 and 40 m."""
    edges, tol = ring_tolerances(preset("os1-32"))
    np.testing.assert_array_equal(edges, [5, 10, 16, 21, 26, 32, 37, 40])
    np.testing.assert_allclose(tol, 0.1 * np.arange(1, 9), rtol=1e-12)
    same = ring_tolerances(preset("os1-32").vertical_step_rad)
    np.testing.assert_array_equal(same[0], edges)


def test_ring_table_override_scale_and_range() -> None:
    """A hand table gets eq. 4 tolerances rounded up; max_range_m cuts it; the scale multiplies."""
    ref = (2, 5, 8, 11, 14, 17, 20, 22, 25, 28, 31, 34, 37, 40)
    edges, tol = ring_tolerances(VLP16, ClusteringParams(ring_edges_m=ref))
    auto = ring_tolerances(VLP16)
    np.testing.assert_array_equal(edges, auto[0])
    np.testing.assert_allclose(tol, auto[1], rtol=1e-12)
    edges, tol = ring_tolerances(VLP16, ClusteringParams(max_range_m=12.0, tolerance_scale=1.5))
    np.testing.assert_array_equal(edges, [2, 5, 8, 11, 12])
    np.testing.assert_allclose(tol, [0.15, 0.3, 0.45, 0.6, 0.75], rtol=1e-12)


def test_bad_parameters_raise_config_error() -> None:
    """Unusable parameters or sensor resolutions say which key is wrong."""
    with pytest.raises(ConfigError, match="tolerance_step_m"):
        ClusteringParams(tolerance_step_m=0.0)
    with pytest.raises(ConfigError, match="min_points"):
        ClusteringParams(min_points=10, max_points=5)
    with pytest.raises(ConfigError, match="ring_edges_m"):
        ClusteringParams(ring_edges_m=(5.0, 3.0))
    with pytest.raises(ConfigError, match="vertical step"):
        ring_tolerances(-0.01)


def test_point_on_a_ring_edge_belongs_to_the_inner_ring() -> None:
    """Ring k is edges[k-1] < r <= edges[k]."""
    edges, tol = ring_tolerances(VLP16)
    pts = np.array([[5.0, 0, 0], [5.001, 0, 0], [0, 2.0, 0], [0, 0, 1.99]], np.float32)
    _, ring, _ = euclidean_clusters(pts, edges_m=edges, tolerance_m=tol)
    assert ring.tolist() == [1, 2, 0, 0]


def test_links_across_a_ring_boundary() -> None:
    """Across the 5 m boundary (tolerances 0.2 | 0.3 m) two points link within the outer
    tolerance when merging, and never when rings are clustered separately (the paper)."""
    pts = np.array([
        [4.80, 0, 0], [5.05, 0, 0],   # 0.25 apart across the edge: > 0.2, <= 0.3
        [0, 4.50, 0], [0, 4.75, 0],   # 0.25 apart inside ring (2, 5]: > 0.2
        [0, -4.85, 0], [0, -5.20, 0],  # 0.35 apart across the edge: > 0.3
    ], np.float32)
    merged = cluster(pts, sensor=VLP16, params=ONE)
    assert merged.labels.tolist() == [0, 0, 1, 2, 3, 4]
    assert merged.ring.tolist() == [1, 1, 1, 1, 2]  # a tie of one point each goes to the inner ring
    apart = cluster(pts, sensor=VLP16, params=ClusteringParams(min_points=1, merge_across_rings=False))
    assert apart.labels.tolist() == [0, 1, 2, 3, 4, 5]


def person_box(centre_xy: tuple[float, float], size_m: tuple[float, float, float], *, step_m: float = 0.05,
               z0_m: float = -0.7) -> np.ndarray:
    """The surface points of an axis-aligned box, `step_m` apart (a stand-in for a scanned body)."""
    axes = [np.arange(0.0, s + 1e-9, step_m) for s in size_m]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    on_face = np.any(np.isclose(g, 0.0) | np.isclose(g, np.asarray(size_m)), axis=1)
    g = g[on_face]
    return (g + [centre_xy[0] - size_m[0] / 2, centre_xy[1] - size_m[1] / 2, z0_m]).astype(np.float32)


def test_person_on_a_ring_boundary_stays_whole_when_merging() -> None:
    """A 0.5 x 0.4 x 1.7 m box across the 8 m boundary is one human-sized cluster; clustered
    ring by ring it falls apart, as in the paper."""
    body = person_box((8.0, 0.0), (0.5, 0.4, 1.7))
    merged = cluster(body, sensor=VLP16)
    assert len(merged) == 1 and merged.human_size.tolist() == [True]
    np.testing.assert_allclose(merged.extents_m[0], [0.5, 0.4, 1.7], atol=1e-5)
    apart = cluster(body, sensor=VLP16, params=ClusteringParams(merge_across_rings=False))
    assert len(apart) >= 2


# -- human-size filter and ground removal -----------------------------------------------------


def test_human_size_filter_on_hand_built_scenes() -> None:
    """A person-sized blob passes eq. 5; a wall, a pole, a box too small and a crowd-wide block fail."""
    scene = {
        "person": person_box((3.0, 0.0), (0.5, 0.4, 1.7)),
        "wall": person_box((0.0, 6.0), (4.0, 0.1, 2.0)),
        "pole": person_box((-4.0, 0.0), (0.3, 0.3, 2.5), z0_m=-1.0),
        "small": person_box((0.0, -3.0), (0.15, 0.15, 0.15)),
        "block": person_box((-3.0, -8.0), (1.2, 0.6, 1.0)),
    }
    pts = np.concatenate(list(scene.values()))
    res = cluster(pts, sensor=VLP16)
    assert len(res) == len(scene)
    offsets = np.cumsum([0] + [len(v) for v in scene.values()])
    flags = {name: bool(res.human_size[res.labels[offsets[i]]]) for i, name in enumerate(scene)}
    assert flags == {"person": True, "wall": False, "pole": False, "small": False, "block": False}
    assert res.counts.sum() == len(pts)


def test_human_size_bounds_are_inclusive() -> None:
    """Eq. 5 with <=: 0.2 and 1.0 m in x, y and 0.2, 2.0 m in z pass, just outside fails."""
    ext = np.array([[0.2, 1.0, 2.0], [1.0, 0.2, 0.2], [0.19, 0.5, 1.0], [0.5, 1.01, 1.0], [0.5, 0.5, 2.01],
                    [0.5, 0.5, 0.19]])
    assert human_size(ext).tolist() == [True, True, False, False, False, False]
    offline = ClusteringParams(min_extent_z_m=0.5)  # the reference code's offline lower bound
    assert human_size(ext, offline).tolist() == [True, False, False, False, False, False]


def test_remove_ground_height_band() -> None:
    """Kept: floor + 0.1 m < z <= floor + 2.0 m; NaN rows dropped; indices point back."""
    z = np.array([-1.2, -1.1, -1.09, 0.0, 0.8, 0.81, np.nan, -1.3], np.float32)
    pts = np.stack([np.full(z.size, 2.0, np.float32), np.zeros(z.size, np.float32), z], 1)
    kept, index = remove_ground(pts, floor_z_m=-1.2)
    assert index.dtype == np.int32 and index.tolist() == [2, 3, 4]
    np.testing.assert_array_equal(kept, pts[index])
    kept, index = remove_ground(pts, floor_z_m=-1.2, params=ClusteringParams(ground_margin_m=0.0, max_height_m=1.0))
    assert index.tolist() == [1, 2]
    with pytest.raises(ValueError, match="floor_z_m"):
        remove_ground(pts, floor_z_m=float("nan"))


def test_clusters_record_validates_and_indexes() -> None:
    """Clusters checks dtypes; members() and counts agree with labels."""
    pts = blobs(np.random.default_rng(11), n_blobs=8, noise=30)
    res = cluster(pts, sensor=VLP16)
    for c in range(len(res)):
        np.testing.assert_array_equal(res.members(c), np.flatnonzero(res.labels == c))
    assert res.counts.sum() == (res.labels >= 0).sum()
    np.testing.assert_array_equal(res.ring_edges_m, ring_tolerances(VLP16)[0])
    with pytest.raises(TypeError, match="ring"):
        Clusters(res.labels, res.point_index, res.offsets, res.centers, res.mins, res.maxs,
                 res.ring.astype(np.int32), res.human_size, res.ring_edges_m, res.ring_tolerance_m)


def test_merge_fragments_joins_stacked_bands_but_not_a_wall() -> None:
    """Bands of one body 0.3 m apart in z join into one human-size cluster; a wall stays apart."""
    from rrtrack.stages.clustering import ClusteringParams, cluster

    rng = np.random.default_rng(0)
    bands = [np.column_stack([3.0 + rng.uniform(0, 0.3, 40), rng.uniform(0, 0.4, 40), np.full(40, z)])
             for z in (-0.8, -0.5, -0.2, 0.1)]
    wall = np.column_stack([np.full(400, 3.35), rng.uniform(0.5, 4.0, 400), rng.uniform(-1.0, 0.5, 400)])
    pts = np.concatenate(bands + [wall]).astype(np.float32)
    theta = np.deg2rad(1.0)
    plain = cluster(pts, sensor=theta, params=ClusteringParams())
    merged = cluster(pts, sensor=theta, params=ClusteringParams(merge_fragments=True))
    assert not plain.human_size.any()
    assert merged.human_size.sum() == 1
    body = merged.members(int(np.flatnonzero(merged.human_size)[0]))
    assert set(body.tolist()) == set(range(160))


def test_height_band_on_heights_above_the_floor() -> None:
    """height_band: 0.1 m < h <= 2.0 m by default, NaN outside, int32 indices in input order."""
    from rrtrack.stages.clustering import height_band

    h = np.array([0.0, 0.1, 0.1001, 1.0, 2.0, 2.0001, np.nan, -0.5], np.float32)
    index = height_band(h)
    assert index.dtype == np.int32 and index.tolist() == [2, 3, 4]
    assert height_band(h, ClusteringParams(ground_margin_m=0.0, max_height_m=1.0)).tolist() == [1, 2, 3]
