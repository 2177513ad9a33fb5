"""The 61 cluster features of the online-SVM method (Yan, Duckett, Bellotto, IROS 2017, Table I).

| block | values | definition here |
| --- | --- | --- |
| f1 | 1  | number of points |
| f2 | 1  | minimum Euclidean distance of a point to the sensor, metres |
| f3 | 6  | 3D covariance of the points about their centroid, sensor axes, upper triangle, m² |
| f4 | 6  | inertia tensor about the centroid per point (unit mass), upper triangle, m² |
| f5 | 20 | 10 equal z slices; extents along each slice's major, minor horizontal axis, m |
| f6 | 27 | 25-bin intensity histogram over the cluster's [min, max] (fractions), std, mean |

Section IV-B of the paper says only what Table I says; f1-f4 come from Navarro-Serment et al.
and f5-f6 from Kidono et al. (its refs [1] and [3]). Where the text is silent, or the published
code (the external repository `LCAS/online_learning`, its file
`object3d_detector/src/object3d_detector_ol.cpp`) does something else, the choice is listed
below and commented where the kernel computes it.

Without intensity (the Jaemin captures have none) the 27 f6 values are NaN: `F6_ABSENT`. NaN
rather than a number because every number is a legal f6 value (mean 0, one full bin): a zero
fill would let a model trained with intensity classify intensity-free clusters without anyone
noticing, while NaN is refused by `rrtrack.stages.svm.PersonSvm` with a clear error and by
scikit-learn itself. `intensity_present(features)` is the per-row flag.

The work is done by the numba kernel `rrtrack.kernels.features` (its numpy twin is in the
tests); about 20 clusters of a few hundred points take some tens of microseconds.

Choices on the published code's quirks and the paper's silences (each is also commented in the
kernel where it is computed):

* f2 -- the code keeps the squared range (its sqrt is commented out). Table I says
  "distance", so here it is the range in metres: monotone, only the scaled spacing differs.
* f3 -- the code projects the points onto their PCA frame (which centres them on their mean)
  and then takes the covariance about the *unprojected* centroid c, i.e. cov_pca + c cᵀ: the
  cluster's position leaks into its "shape", and the PCA frame zeroes the off-diagonal terms.
  Table I says "3D covariance matrix of the cluster": here about its own centroid, in sensor
  axes (z up), so the off-diagonal terms carry the cluster's tilt, as in Navarro-Serment et al.
* f4 -- the code sums the inertia of the PCA-projected points without dividing ("Normalized"
  in its name mirrors PCL's computeCovarianceMatrixNormalized, which divides by n). Here it is
  divided by n: inertia per point about the centroid, so it measures shape, not point count
  (f1 has the count). So defined, f4 = trace(f3)·I - f3; the paper keeps both blocks and so do
  we (the RBF kernel just weighs those directions twice).
* f5 -- Kidono et al. take the length and width of each slice; the code takes the extents
  along the first two axes of each slice's 3D PCA and zeroes slices with fewer than 3 points.
  Here: the slice's 2D principal axes in the horizontal plane (the slices are horizontal, so
  length and width are horizontal; a sparse slice's 3D PCA can tilt out of it), for any
  non-empty slice (1 point: 0 and 0; 2 points: their horizontal distance and 0). When all
  points share one z the code returns 20 zeros; here they all fall in slice 0 (the limit of the
  binning rule) and the other nine are 0.
* f6 -- the paper says "normalized 1D histogram"; the code stores counts. Here fractions of the
  cluster's points (they sum to 1). When max = min the code computes 0/0; here every point goes
  to bin 0 (the same limit as for slices). The std is the population std (divide by n).
"""

from __future__ import annotations

import numpy as np

from rrtrack.kernels.features import F1, F2, F3, F4, F5, F6, FEATURE_SIZE, HIST_BINS, SLICES, cluster_feature_rows

__all__ = [
    "BLOCKS",
    "F6_ABSENT",
    "FEATURE_NAMES",
    "FEATURE_SIZE",
    "GEOMETRY_SIZE",
    "cluster_features",
    "features_for_clusters",
    "intensity_present",
]

_AXES = ("xx", "xy", "xz", "yy", "yz", "zz")

#: Names of the 61 values, in row order (the published code's libsvm index order minus one).
FEATURE_NAMES: tuple[str, ...] = (
    ("f1_points", "f2_min_range_m")
    + tuple(f"f3_cov_{a}_m2" for a in _AXES)
    + tuple(f"f4_inertia_{a}_m2" for a in _AXES)
    + tuple(f"f5_slice{j}_{ax}_m" for j in range(SLICES) for ax in ("major", "minor"))
    + tuple(f"f6_hist{b:02d}" for b in range(HIST_BINS))
    + ("f6_std", "f6_mean")
)
assert len(FEATURE_NAMES) == FEATURE_SIZE

#: Number of leading values that need no intensity (f1-f5).
GEOMETRY_SIZE: int = F6
#: What the 27 f6 columns hold when a cluster has no intensity.
F6_ABSENT: float = float("nan")
#: Columns of each block in a row.
BLOCKS: dict[str, slice] = {
    "f1": slice(F1, F2),
    "f2": slice(F2, F3),
    "f3": slice(F3, F4),
    "f4": slice(F4, F5),
    "f5": slice(F5, F6),
    "f6": slice(F6, FEATURE_SIZE),
}


def features_for_clusters(
    points_xyz: np.ndarray,
    intensity: np.ndarray | None,
    point_index: np.ndarray,
    offsets: np.ndarray,
    *,
    sensor_origin_m: np.ndarray | None = None,
) -> np.ndarray:
    """The Table I features of every cluster of a frame.

    Args:
        points_xyz: float32 (N, 3), metres; the frame's points.
        intensity: float32 (N,) per-point intensity, or None when the sensor gives none (the
            27 f6 columns are then `F6_ABSENT`, i.e. NaN).
        point_index: int32 (M,) indices into `points_xyz`, cluster after cluster.
        offsets: int64 (C + 1,) cluster c is `point_index[offsets[c]:offsets[c + 1]]`.
        sensor_origin_m: float (3,) sensor position in the points' frame for f2; the origin
            (points in the sensor frame) when None.

    Returns:
        float64 (C, 61) in `FEATURE_NAMES` order. An empty cluster gives f1 = 0 and NaN
        elsewhere.

    Raises:
        TypeError: wrong dtype or shape.
        ValueError: offsets or indices out of range.
    """
    origin = np.zeros(3) if sensor_origin_m is None else np.asarray(sensor_origin_m, dtype=np.float64)
    if origin.shape != (3,):
        raise TypeError(f"sensor_origin_m must have shape (3,), got {origin.shape}")
    return cluster_feature_rows(points_xyz, intensity, point_index, offsets, origin)


def cluster_features(
    points_xyz: np.ndarray,
    intensity: np.ndarray | None = None,
    *,
    sensor_origin_m: np.ndarray | None = None,
) -> np.ndarray:
    """The Table I features of one cluster (see `features_for_clusters`).

    Args:
        points_xyz: float32 (n, 3), metres; the cluster's points.
        intensity: float32 (n,) or None (f6 is then NaN).
        sensor_origin_m: float (3,) sensor position for f2; the origin when None.

    Returns:
        float64 (61,).
    """
    n = points_xyz.shape[0] if points_xyz.ndim == 2 else 0
    index = np.arange(n, dtype=np.int32)
    offsets = np.array([0, n], dtype=np.int64)
    return features_for_clusters(points_xyz, intensity, index, offsets, sensor_origin_m=sensor_origin_m)[0]


def intensity_present(features: np.ndarray) -> np.ndarray:
    """Which rows carry intensity features (f6 not `F6_ABSENT`).

    Args:
        features: float64 (C, 61) or (61,).

    Returns:
        bool (C,) (or a bool scalar for one row): True where all 27 f6 values are finite.
    """
    f = np.asarray(features)
    if f.shape[-1] != FEATURE_SIZE:
        raise TypeError(f"features must have {FEATURE_SIZE} columns, got shape {f.shape}")
    return np.all(np.isfinite(f[..., F6:]), axis=-1)

