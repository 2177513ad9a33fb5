"""Straightforward numpy/scipy versions of the pipeline's numba kernels: the speed baseline.

Same signatures, checks and results as `rrtrack.kernels.image` and `rrtrack.kernels.voxels`
(to rounding; NaN handling matches the kernels'), written the way one would without numba:

  * `scatter_min`: `np.fmin.at` into an image of +inf;
  * `nearer_than_model`: the minimum over the 2k+1 azimuth-shifted model lookups;
  * `in_boxes_xy`: one vectorised box test per box, OR-ed (the pipeline's former `inside_any`);
  * `group_moments`: one `np.bincount` per sum and product, `np.fmin.at` / `np.fmax.at` bounds;
  * `chain_voxels`: candidate pairs from a KD-tree (Chebyshev ball), the kernel's link rules on
    those pairs, `scipy.sparse.csgraph.connected_components`, then labels renumbered in order of
    each chain's first voxel as the kernel does.

`naive_kernels()` patches them, for the duration of a `with`, into every loaded rrtrack module
that holds one of the numba wrappers under its own name (`from rrtrack.kernels.x import f`).

    with naive_kernels() as patched:
        make_method("voting", cfg).process(frame)   # runs on the numpy versions
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

KERNEL_MODULES = ("rrtrack.kernels.image", "rrtrack.kernels.voxels")
KERNELS = ("scatter_min", "nearer_than_model", "in_boxes_xy", "group_moments", "chain_voxels")


def scatter_min(row: np.ndarray, col: np.ndarray, value: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Per-pixel minimum of `value`; +inf where no point falls (see rrtrack.kernels.image)."""
    if row.dtype != np.int32 or col.dtype != np.int32 or value.dtype != np.float32:
        raise TypeError("scatter_min expects int32 row/col and float32 value")
    if not (row.shape == col.shape == value.shape) or row.ndim != 1:
        raise ValueError("row, col and value must be 1-D of equal length")
    out = np.full(shape, np.inf, np.float32)
    if row.size:
        if row.min() < 0 or col.min() < 0 or row.max() >= shape[0] or col.max() >= shape[1]:
            raise ValueError("pixel index outside the image")
        np.fmin.at(out, (row, col), value)  # fmin: a NaN value is skipped, as the kernel's `<` does
    return out


def nearer_than_model(
    row: np.ndarray, col: np.ndarray, range_m: np.ndarray, model_m: np.ndarray, margin_m: np.ndarray, *, neighbours: int
) -> np.ndarray:
    """Points nearer than the model (pixel and azimuth neighbours) by more than their margin."""
    if model_m.dtype != np.float32 or range_m.dtype != np.float32 or margin_m.dtype != np.float32:
        raise TypeError("nearer_than_model expects float32 ranges, model and margins")
    if row.dtype != np.int32 or col.dtype != np.int32:
        raise TypeError("nearer_than_model expects int32 pixels")
    if not row.size:
        return np.zeros(0, np.bool_)
    cols = model_m.shape[1]
    k = int(neighbours)
    best = np.full(row.shape[0], np.inf, np.float32)
    for dc in range(-k, k + 1):  # fmin: a NaN model pixel is skipped, as the kernel's `<` does
        best = np.fmin(best, model_m[row, (col + dc) % cols])
    return range_m < best - margin_m


def in_boxes_xy(points: np.ndarray, centers: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """bool (N,): points whose ground-plane position lies inside at least one box."""
    if points.dtype != np.float32 or points.ndim != 2 or points.shape[1] < 2:
        raise TypeError("in_boxes_xy expects float32 (N, 3) points")
    inside = np.zeros(points.shape[0], np.bool_)
    half = np.asarray(sizes, np.float32)[:, :2] / 2
    for c, h in zip(np.asarray(centers, np.float32)[:, :2], half):
        inside |= (np.abs(points[:, :2] - c) <= h).all(axis=1)
    return inside


def group_moments(
    points: np.ndarray, intensity: np.ndarray | None, group: np.ndarray, groups: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sums, second moments, bounds and intensity sums per group (see rrtrack.kernels.voxels)."""
    if points.dtype != np.float32 or points.ndim != 2 or points.shape[1] != 3:
        raise TypeError("group_moments expects float32 (N, 3) points")
    if group.dtype != np.int32 or group.shape != (points.shape[0],):
        raise TypeError("group_moments expects int32 (N,) groups")
    if groups < 0 or (group.size and (group.min() < 0 or group.max() >= groups)):
        raise ValueError("group index outside [0, groups)")
    if intensity is not None and (intensity.dtype != np.float32 or intensity.shape != (points.shape[0],)):
        raise TypeError("group_moments expects float32 (N,) intensity")
    p = points.astype(np.float64)
    sums = np.column_stack([np.bincount(group, p[:, a], groups) for a in range(3)])
    outer = np.empty((groups, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            outer[:, a, b] = outer[:, b, a] = np.bincount(group, p[:, a] * p[:, b], groups)
    mins = np.full((groups, 3), np.inf)
    maxs = np.full((groups, 3), -np.inf)
    np.fmin.at(mins, group, p)
    np.fmax.at(maxs, group, p)
    if intensity is None:
        return sums, outer, mins, maxs, np.zeros(groups), np.zeros(groups)
    w = intensity.astype(np.float64)
    return sums, outer, mins, maxs, np.bincount(group, w, groups), np.bincount(group, w * w, groups)


def chain_voxels(
    keys: np.ndarray,
    span_z: np.ndarray,
    *,
    intensity_mean: np.ndarray | None = None,
    intensity_sd: np.ndarray | None = None,
    intensity_sigmas: float = 3.0,
) -> np.ndarray:
    """Chain labels of voxels, numbered in order of each chain's first voxel (see rrtrack.kernels.voxels)."""
    if keys.dtype != np.int32 or keys.ndim != 2 or keys.shape[1] != 3:
        raise TypeError("chain_voxels expects int32 (V, 3) keys")
    if span_z.dtype != np.int32 or span_z.shape != (keys.shape[0],):
        raise TypeError("chain_voxels expects int32 (V,) span_z")
    v = keys.shape[0]
    if v == 0:
        return np.zeros(0, np.int32)
    # Stretch x and y by the largest reach so one Chebyshev ball of that radius holds every
    # candidate (|dx|, |dy| <= 1, |dz| <= max span); the exact per-pair rule is applied after.
    reach = max(int(span_z.max()), 1)
    tree = cKDTree(keys.astype(np.float64) * np.array([reach, reach, 1.0]))
    pairs = tree.query_pairs(r=reach, p=np.inf, output_type="ndarray")
    a, b = pairs[:, 0], pairs[:, 1]
    link = np.abs(keys[a, 2] - keys[b, 2]) <= np.maximum(span_z[a], span_z[b])
    if intensity_mean is not None and intensity_sd is not None:
        imean, isd = intensity_mean.astype(np.float64), intensity_sd.astype(np.float64)
        # `not (diff > tol)`, as the kernel skips a link: NaN statistics do not block it.
        link &= ~(np.abs(imean[a] - imean[b]) > intensity_sigmas * np.maximum(isd[a], isd[b]))
    a, b = a[link], b[link]
    graph = coo_matrix((np.ones(a.size, np.int8), (a, b)), shape=(v, v))
    n, comp = connected_components(graph, directed=False)
    first = np.full(n, v, np.int64)
    np.minimum.at(first, comp, np.arange(v))
    rank = np.empty(n, np.int32)
    rank[np.argsort(first)] = np.arange(n, dtype=np.int32)
    return rank[comp]


NAIVE = {"scatter_min": scatter_min, "nearer_than_model": nearer_than_model, "in_boxes_xy": in_boxes_xy,
         "group_moments": group_moments, "chain_voxels": chain_voxels}


@contextmanager
def naive_kernels() -> Iterator[list[str]]:
    """Swap the numba kernels for the numpy versions in every loaded rrtrack module; restore on exit.

    Yields:
        the patched names as `module.name`, so a caller can show what ran naive.
    """
    originals = {}
    for mod_name in KERNEL_MODULES:
        mod = importlib.import_module(mod_name)
        originals.update({name: getattr(mod, name) for name in KERNELS if hasattr(mod, name)})
    # Every module holding a numba wrapper by name (methods.voting, stages.background, roi,
    # voxels, segments today), found by identity so a new importer is not missed. A kernel a
    # module has not got (yet) is simply skipped.
    patches = []
    for mod_name, mod in list(sys.modules.items()):
        if mod is None or not (mod_name == "rrtrack" or mod_name.startswith("rrtrack.")):
            continue
        for name, fn in originals.items():
            if getattr(mod, name, None) is fn:
                patches.append((mod, name, fn))
    try:
        for mod, name, _ in patches:
            setattr(mod, name, NAIVE[name])
        yield sorted(f"{mod.__name__}.{name}" for mod, name, _ in patches)
    finally:
        for mod, name, fn in patches:
            setattr(mod, name, fn)
