"""Table I cluster features: hand-computed clusters, edge cases, and the kernel against its numpy twin."""

from __future__ import annotations

import numpy as np
import pytest

from rrtrack.stages.features import (
    BLOCKS,
    FEATURE_NAMES,
    FEATURE_SIZE,
    GEOMETRY_SIZE,
    cluster_features,
    features_for_clusters,
    intensity_present,
)


def twin_features(points: np.ndarray, intensity: np.ndarray | None, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Slow, plain numpy version of the definitions in rrtrack.stages.features."""
    p = points.astype(np.float64)
    n = p.shape[0]
    out = np.full(FEATURE_SIZE, np.nan)
    out[0] = n
    if n == 0:
        return out
    out[1] = np.min(np.linalg.norm(p - np.asarray(origin), axis=1))
    cov = np.cov(p.T, bias=True).reshape(3, 3)
    iu = np.triu_indices(3)
    out[2:8] = cov[iu]
    inertia = np.zeros((3, 3))
    d = p - p.mean(axis=0)
    for r in d:
        inertia += np.dot(r, r) * np.eye(3) - np.outer(r, r)
    out[8:14] = (inertia / n)[iu]
    z = p[:, 2]
    h = (z.max() - z.min()) / 10
    j = np.zeros(n, int) if h == 0 else np.minimum(9, np.floor((z - z.min()) / h).astype(int))
    for s in range(10):
        q = p[j == s, :2]
        if len(q) == 0:
            out[14 + 2 * s : 16 + 2 * s] = 0.0
            continue
        w, v = np.linalg.eigh(np.cov(q.T, bias=True).reshape(2, 2))
        major, minor = v[:, 1], v[:, 0]
        out[14 + 2 * s] = np.ptp(q @ major)
        out[15 + 2 * s] = np.ptp(q @ minor)
    if intensity is not None:
        v = intensity.astype(np.float64)
        width = (v.max() - v.min()) / 25
        b = np.zeros(n, int) if width == 0 else np.minimum(24, np.floor((v - v.min()) / width).astype(int))
        out[34:59] = np.bincount(b, minlength=25) / n
        out[59] = v.std()
        out[60] = v.mean()
    return out


def box_cluster(x0: float = 3.0, y0: float = 4.0, yaw_rad: float = 0.0) -> np.ndarray:
    """4 corners of a 0.4 m x 0.2 m rectangle at each of 10 heights 0.05 ... 0.95 m."""
    corners = np.array([[-0.2, -0.1], [0.2, -0.1], [0.2, 0.1], [-0.2, 0.1]])
    rot = np.array([[np.cos(yaw_rad), -np.sin(yaw_rad)], [np.sin(yaw_rad), np.cos(yaw_rad)]])
    xy = corners @ rot.T + [x0, y0]
    pts = [[x, y, 0.05 + 0.1 * k] for k in range(10) for x, y in xy]
    return np.array(pts, np.float32)


def test_names_match_table_i_dimensions() -> None:
    """61 unique names, blocks of 1, 1, 6, 6, 20, 27 (Table I)."""
    assert len(FEATURE_NAMES) == 61 == FEATURE_SIZE and len(set(FEATURE_NAMES)) == 61
    sizes = [BLOCKS[k].stop - BLOCKS[k].start for k in ("f1", "f2", "f3", "f4", "f5", "f6")]
    assert sizes == [1, 1, 6, 6, 20, 27]
    assert GEOMETRY_SIZE == 34
    assert FEATURE_NAMES[2] == "f3_cov_xx_m2" and FEATURE_NAMES[60] == "f6_mean"
    assert all(FEATURE_NAMES[i].startswith(k) for k, s in BLOCKS.items() for i in range(s.start, s.stop))


def test_box_hand_computed() -> None:
    """A box of 40 points: count, range, covariance, inertia and slice extents as computed by hand."""
    f = cluster_features(box_cluster(), np.full(40, 7.0, np.float32))
    assert f[0] == 40
    assert f[1] == pytest.approx(np.sqrt(2.8**2 + 3.9**2 + 0.05**2), abs=1e-6)
    # var x = 0.2², var y = 0.1², var z = 0.1² var(0..9) = 0.0825; no correlation.
    np.testing.assert_allclose(f[2:8], [0.04, 0, 0, 0.01, 0, 0.0825], atol=1e-7)
    # Per point about the centroid: Ixx = var y + var z, Iyy = var x + var z, Izz = var x + var y.
    np.testing.assert_allclose(f[8:14], [0.0925, 0, 0, 0.1225, 0, 0.05], atol=1e-7)
    np.testing.assert_allclose(f[14:34], np.tile([0.4, 0.2], 10), atol=1e-6)
    # One intensity value: max = min, every point in bin 0.
    np.testing.assert_array_equal(f[34:59], np.r_[1.0, np.zeros(24)])
    assert f[59] == 0.0 and f[60] == 7.0


def test_slice_extents_are_in_the_slice_principal_frame() -> None:
    """A box turned 30 degrees keeps 0.4 m x 0.2 m slices (axis-aligned extents would be 0.45 x 0.37)."""
    f = cluster_features(box_cluster(yaw_rad=np.radians(30)), None)
    np.testing.assert_allclose(f[14:34], np.tile([0.4, 0.2], 10), atol=1e-6)
    # The covariance is in sensor axes: turned with the box.
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    assert f[2] == pytest.approx(0.04 * c * c + 0.01 * s * s, abs=1e-7)
    assert f[3] == pytest.approx((0.04 - 0.01) * c * s, abs=1e-7)


def test_sensor_origin_moves_f2_only() -> None:
    """f2 is the distance to the given sensor position; the shape features do not change."""
    pts = box_cluster()
    a = cluster_features(pts)
    b = cluster_features(pts, sensor_origin_m=np.array([2.8, 3.9, 0.0]))
    assert b[1] == pytest.approx(0.05, abs=1e-6)
    np.testing.assert_allclose(np.delete(a, 1), np.delete(b, 1), equal_nan=True, atol=1e-12)


def test_intensity_histogram_std_mean() -> None:
    """Half the points at 10, half at 35: bins 0 and 24 hold 0.5 each; std 12.5, mean 22.5."""
    inten = np.r_[np.full(20, 10.0), np.full(20, 35.0)].astype(np.float32)
    f = cluster_features(box_cluster(), inten)
    hist = f[34:59]
    assert hist[0] == 0.5 and hist[24] == 0.5 and hist.sum() == pytest.approx(1.0)
    assert f[59] == pytest.approx(12.5) and f[60] == pytest.approx(22.5)


def test_intensity_absent_is_nan_and_flagged() -> None:
    """Without intensity f6 is NaN, flagged by intensity_present, and f1-f5 are unchanged."""
    pts = box_cluster()
    with_i = cluster_features(pts, np.arange(40, dtype=np.float32))
    without = cluster_features(pts, None)
    assert np.all(np.isnan(without[34:]))
    np.testing.assert_array_equal(without[:34], with_i[:34])
    assert not intensity_present(without) and intensity_present(with_i)
    np.testing.assert_array_equal(intensity_present(np.stack([with_i, without])), [True, False])


def test_one_point() -> None:
    """One point: zero spread, everything in slice 0 with zero extent, its intensity in bin 0."""
    f = cluster_features(np.array([[3.0, 4.0, 0.0]], np.float32), np.array([5.0], np.float32))
    assert f[0] == 1 and f[1] == pytest.approx(5.0)
    np.testing.assert_array_equal(f[2:34], np.zeros(32))
    assert f[34] == 1.0 and f[35:59].sum() == 0 and f[59] == 0 and f[60] == 5.0


def test_two_points() -> None:
    """Two points apart in z sit in slices 0 and 9 (extents 0); side by side, slice 0 spans them."""
    f = cluster_features(np.array([[1, 0, 0], [1, 0, 1]], np.float32), None)
    np.testing.assert_array_equal(f[14:34], np.zeros(20))
    assert f[7] == pytest.approx(0.25)  # var z of {0, 1}
    g = cluster_features(np.array([[1, 0, 0.5], [1.3, 0.4, 0.5]], np.float32), None)
    assert g[14] == pytest.approx(0.5, abs=1e-6) and g[15] == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_array_equal(g[16:34], np.zeros(18))


def test_flat_cluster_all_in_slice_zero() -> None:
    """All points at one z: slice 0 holds them all (0.4 x 0.2 rectangle), slices 1-9 are zero."""
    pts = box_cluster()
    pts[:, 2] = 0.3
    f = cluster_features(pts, None)
    np.testing.assert_allclose(f[14:16], [0.4, 0.2], atol=1e-6)
    np.testing.assert_array_equal(f[16:34], np.zeros(18))
    assert f[7] == 0.0


def random_frame(rng: np.random.Generator, sizes: list[int], n_points: int = 5000):  # type: ignore[no-untyped-def]
    pts = rng.normal(scale=5.0, size=(n_points, 3)).astype(np.float32)
    inten = rng.integers(0, 256, n_points).astype(np.float32)
    index = rng.choice(n_points, sum(sizes), replace=False).astype(np.int32)
    offsets = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    return pts, inten, index, offsets


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batched_equals_per_cluster_and_twin(seed: int) -> None:
    """Batched rows equal one-cluster calls and the numpy twin, with and without intensity."""
    rng = np.random.default_rng(seed)
    sizes = [1, 2, 3, 7, 50, 0, 333, 20]
    pts, inten, index, offsets = random_frame(rng, sizes)
    origin = np.array([0.5, -1.0, 0.8])
    for use in (inten, None):
        batch = features_for_clusters(pts, use, index, offsets, sensor_origin_m=origin)
        assert batch.shape == (len(sizes), 61) and batch.dtype == np.float64
        for c in range(len(sizes)):
            idx = index[offsets[c] : offsets[c + 1]]
            sub_i = None if use is None else use[idx]
            one = cluster_features(pts[idx], sub_i, sensor_origin_m=origin)
            np.testing.assert_array_equal(batch[c], one)
            np.testing.assert_allclose(batch[c], twin_features(pts[idx], sub_i, origin), rtol=1e-9, atol=1e-9)
    empty = features_for_clusters(pts, inten, index, offsets)[5]
    assert empty[0] == 0 and np.all(np.isnan(empty[1:]))


def test_no_clusters() -> None:
    """Zero clusters give a (0, 61) array."""
    pts = np.zeros((3, 3), np.float32)
    out = features_for_clusters(pts, None, np.zeros(0, np.int32), np.zeros(1, np.int64))
    assert out.shape == (0, 61)


def test_bad_inputs_raise() -> None:
    """Wrong dtypes and out-of-range offsets or indices are refused with a message."""
    pts = np.zeros((4, 3), np.float32)
    idx = np.arange(4, dtype=np.int32)
    with pytest.raises(TypeError, match="float32"):
        features_for_clusters(pts.astype(np.float64), None, idx, np.array([0, 4]))
    with pytest.raises(TypeError, match="int64"):
        features_for_clusters(pts, None, idx, np.array([0, 4], np.int32))
    with pytest.raises(ValueError, match="offsets"):
        features_for_clusters(pts, None, idx, np.array([0, 5], np.int64))
    with pytest.raises(ValueError, match="point_index"):
        features_for_clusters(pts, None, np.array([0, 9], np.int32), np.array([0, 2], np.int64))
    with pytest.raises(TypeError, match="intensity"):
        features_for_clusters(pts, np.zeros(3, np.float32), idx, np.array([0, 4], np.int64))


def test_frame_of_twenty_clusters_reads_only_their_points() -> None:
    """20 clusters of a 120k-point frame: only their points are read (the rest NaN changes nothing), inputs untouched.

    Cost per cluster point rather than per frame point is what keeps the stage cheap; its speed
    is measured in benchmarks/, not asserted here.
    """
    rng = np.random.default_rng(7)
    sizes = rng.integers(50, 600, 20).tolist()
    pts, inten, index, offsets = random_frame(rng, sizes, n_points=120_000)
    want = features_for_clusters(pts[index], inten[index], np.arange(index.size, dtype=np.int32), offsets)
    others = np.ones(len(pts), bool)
    others[index] = False
    pts[others] = np.nan
    inten[others] = np.nan
    inputs = (pts.copy(), inten.copy(), index.copy(), offsets.copy())
    got = features_for_clusters(pts, inten, index, offsets)
    assert got.shape == (20, 61) and np.isfinite(got).all()
    np.testing.assert_array_equal(got, want)
    for before, after in zip(inputs, (pts, inten, index, offsets), strict=True):
        np.testing.assert_array_equal(before, after)
