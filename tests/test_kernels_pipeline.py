"""The pipeline's numba kernels against slow numpy twins, on random and edge inputs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from rrtrack.kernels.image import cone_counts, in_boxes_xy, nearer_than_model, prepare_points, scatter_min
from rrtrack.kernels.voxels import chain_voxels, group_moments


def twin_scatter_min(row, col, value, shape):  # type: ignore[no-untyped-def]
    out = np.full(shape, np.inf, np.float32)
    np.minimum.at(out, (row, col), value)
    return out


def twin_nearer(row, col, rng, model, margin, k):  # type: ignore[no-untyped-def]
    cols = model.shape[1]
    best = np.min(np.stack([model[row, (col + d) % cols] for d in range(-k, k + 1)]), axis=0)
    return rng < best - margin


def twin_chain(keys, span_z, imean=None, isd=None, sig=3.0):  # type: ignore[no-untyped-def]
    d = np.abs(keys[:, None, :] - keys[None, :, :])
    adj = (d[:, :, 0] <= 1) & (d[:, :, 1] <= 1) & ((d[:, :, 2] <= span_z[:, None]) | (d[:, :, 2] <= span_z[None, :]))
    if imean is not None:
        adj &= np.abs(imean[:, None] - imean[None, :]) <= sig * np.maximum(isd[:, None], isd[None, :])
    _, labels = connected_components(coo_matrix(adj), directed=False)
    return labels


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


@pytest.mark.parametrize("n", [0, 1, 5000])
def test_scatter_min_matches_numpy(n: int, rng: np.random.Generator) -> None:
    """Per-pixel minimum equals np.minimum.at, including empty and single-point inputs."""
    shape = (16, 64)
    row = rng.integers(0, 16, n).astype(np.int32)
    col = rng.integers(0, 64, n).astype(np.int32)
    val = rng.uniform(0.5, 30, n).astype(np.float32)
    np.testing.assert_array_equal(scatter_min(row, col, val, shape), twin_scatter_min(row, col, val, shape))


def test_scatter_min_rejects_bad_input() -> None:
    """Wrong dtypes and out-of-image pixels are errors, not silent writes."""
    with pytest.raises(TypeError):
        scatter_min(np.zeros(2, np.int64), np.zeros(2, np.int32), np.zeros(2, np.float32), (2, 2))
    with pytest.raises(ValueError, match="outside"):
        scatter_min(np.array([5], np.int32), np.array([0], np.int32), np.ones(1, np.float32), (2, 2))


def test_nearer_than_model_matches_numpy(rng: np.random.Generator) -> None:
    """Foreground test with azimuth neighbours (and wrap-around) equals the numpy twin; inf model means foreground."""
    model = rng.uniform(1, 20, (8, 32)).astype(np.float32)
    model[0, :5] = np.inf
    n = 3000
    row = rng.integers(0, 8, n).astype(np.int32)
    col = rng.integers(0, 32, n).astype(np.int32)
    r = rng.uniform(0.5, 25, n).astype(np.float32)
    margin = (0.1 + 0.01 * r).astype(np.float32)
    for k in (0, 1, 2):
        np.testing.assert_array_equal(nearer_than_model(row, col, r, model, margin, neighbours=k), twin_nearer(row, col, r, model, margin, k))


@pytest.mark.parametrize("with_intensity", [False, True])
def test_group_moments_matches_numpy(with_intensity: bool, rng: np.random.Generator) -> None:
    """Sums, outer products, bounds and intensity sums per group equal bincount results."""
    n, g = 4000, 37
    pts = rng.normal(size=(n, 3)).astype(np.float32)
    grp = rng.integers(0, g, n).astype(np.int32)
    inten = rng.uniform(0, 100, n).astype(np.float32) if with_intensity else None
    sums, outer, mins, maxs, isum, isq = group_moments(pts, inten, grp, g)
    p = pts.astype(np.float64)
    for a in range(3):
        np.testing.assert_allclose(sums[:, a], np.bincount(grp, p[:, a], g), rtol=1e-10)
        for b in range(3):
            np.testing.assert_allclose(outer[:, a, b], np.bincount(grp, p[:, a] * p[:, b], g), rtol=1e-9, atol=1e-9)
        lo = np.full(g, np.inf)
        np.minimum.at(lo, grp, p[:, a])
        np.testing.assert_array_equal(mins[:, a], lo)
    if with_intensity:
        np.testing.assert_allclose(isum, np.bincount(grp, inten.astype(np.float64), g), rtol=1e-10)
    else:
        assert not isum.any() and not isq.any()


def test_group_moments_all_in_one_group_and_empty() -> None:
    """All points in one group, and no points at all."""
    pts = np.arange(30, dtype=np.float32).reshape(10, 3)
    sums, *_ = group_moments(pts, None, np.zeros(10, np.int32), 1)
    np.testing.assert_allclose(sums[0], pts.sum(axis=0))
    sums, outer, mins, maxs, _, _ = group_moments(np.zeros((0, 3), np.float32), None, np.zeros(0, np.int32), 3)
    assert sums.shape == (3, 3) and np.isinf(mins).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_chain_voxels_matches_connected_components(seed: int) -> None:
    """Union-find chaining gives the same partition as scipy's connected components."""
    rng = np.random.default_rng(seed)
    keys = np.unique(rng.integers(-6, 6, (300, 3)), axis=0).astype(np.int32)
    span = rng.integers(1, 3, keys.shape[0]).astype(np.int32)
    got = chain_voxels(keys, span)
    assert same_partition(got, twin_chain(keys, span))
    imean = rng.uniform(0, 10, keys.shape[0])
    isd = rng.uniform(0.1, 1, keys.shape[0])
    got = chain_voxels(keys, span, intensity_mean=imean, intensity_sd=isd, intensity_sigmas=2.0)
    assert same_partition(got, twin_chain(keys, span, imean, isd, 2.0))


def test_chain_voxels_edges() -> None:
    """No voxels, one voxel, and a vertical gap bridged only with a wider reach."""
    assert chain_voxels(np.zeros((0, 3), np.int32), np.zeros(0, np.int32)).size == 0
    assert chain_voxels(np.zeros((1, 3), np.int32), np.ones(1, np.int32)).tolist() == [0]
    keys = np.array([[0, 0, 0], [0, 0, 2]], np.int32)
    assert chain_voxels(keys, np.array([1, 1], np.int32)).tolist() == [0, 1]
    assert chain_voxels(keys, np.array([2, 2], np.int32)).tolist() == [0, 0]


@pytest.mark.parametrize("boxes", [0, 1, 4])
def test_in_boxes_xy_matches_numpy(boxes: int, rng: np.random.Generator) -> None:
    """Ground-plane point-in-box test equals the numpy broadcast, boundaries included."""
    pts = rng.uniform(-5, 5, (3000, 3)).astype(np.float32)
    c = rng.uniform(-4, 4, (boxes, 3)).astype(np.float32)
    s = rng.uniform(0.2, 3, (boxes, 3)).astype(np.float32)
    pts[:boxes, :2] = c[:, :2] + s[:, :2] / 2  # exactly on a corner
    twin = (np.abs(pts[:, None, :2] - c[None, :, :2]) <= s[None, :, :2] / 2).all(axis=2).any(axis=1) if boxes else np.zeros(3000, bool)
    np.testing.assert_array_equal(in_boxes_xy(pts, c, s), twin)


def test_prepare_points_matches_numpy(rng: np.random.Generator) -> None:
    """Range, floor-frame points, usability and the range image equal their numpy definitions."""
    n, shape = 5000, (16, 128)
    xyz = rng.uniform(-15, 15, (n, 3)).astype(np.float32)
    row = rng.integers(0, 16, n).astype(np.int32)
    col = rng.integers(0, 128, n).astype(np.int32)
    a = np.deg2rad(4.0)
    t = np.eye(4)
    t[:3, :3] = [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
    t[2, 3] = 1.2
    r, pts, usable, image = prepare_points(xyz, t, row, col, shape, clearance_m=0.1, min_range_m=0.5, max_range_m=12.0)
    r_np = np.linalg.norm(xyz.astype(np.float64), axis=1)
    p_np = xyz.astype(np.float64) @ t[:3, :3].T + t[:3, 3]
    np.testing.assert_allclose(r, r_np, rtol=1e-6)
    np.testing.assert_allclose(pts, p_np, atol=1e-4)
    u_np = (p_np[:, 2] > 0.1) & (r_np >= 0.5) & (np.hypot(p_np[:, 0], p_np[:, 1]) <= 12.0)
    assert (usable != u_np).sum() <= 2  # float32 rounding at the thresholds
    np.testing.assert_array_equal(image, twin_scatter_min(row, col, r, shape))


def test_cone_counts_matches_numpy(rng: np.random.Generator) -> None:
    """Points in each target's cone (angle and elevation tests) and the nearer ones equal the trig twin."""
    pts = rng.uniform(-6, 6, (4000, 3)).astype(np.float32)
    pts[:, 2] = rng.uniform(0, 2.5, 4000)
    h = 1.2
    targets = []
    for x, y in [(3.0, 0.5), (-2.0, 2.5), (0.5, -4.0)]:
        rt = float(np.hypot(x, y))
        targets.append([x, y, rt, np.cos(np.arctan2(0.3, rt)), (0.3 - h) / rt, (1.8 - h) / rt, rt - 0.4])
    t = np.array(targets)
    got = cone_counts(pts, h, t)
    r_h = np.hypot(pts[:, 0], pts[:, 1]).astype(np.float64)
    for k, (x, y, rt, c, lo, hi, near) in enumerate(t):
        ang = np.arccos(np.clip((pts[:, 0] * x + pts[:, 1] * y) / (r_h * rt), -1, 1))
        slope = (pts[:, 2] - h) / r_h
        cone = (ang <= np.arccos(c) + 1e-9) & (slope >= lo) & (slope <= hi)
        assert abs(int(got[k, 0]) - int(cone.sum())) <= 1  # float32 vs float64 at the boundary
        assert abs(int(got[k, 1]) - int((cone & (r_h < near)).sum())) <= 1
