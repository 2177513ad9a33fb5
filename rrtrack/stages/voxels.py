"""Voxels over ROI points with the statistics the classifiers use (voting paper 3.2).

A voxel is a cell of a regular grid in the floor frame. Per voxel: point count, centroid,
axis-aligned box, PCA normal, and intensity mean / variance when the input has intensity.
Ground voxels (near-vertical normal close to the floor) are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rrtrack.kernels.voxels import group_moments, unique_cells


@dataclass(frozen=True, slots=True)
class VoxelParams:
    """The `[voxels]` section: voxelize's keyword arguments of the same names."""

    # Reference code: a 0.2 m neighbourhood per supervoxel.
    size_m: float = 0.2
    min_points: int = 2
    ground_normal_deg: float = 20.0
    ground_max_height_m: float = 0.3


@dataclass(frozen=True, slots=True, eq=False)
class Voxels:
    """Voxel statistics, one row per kept voxel.

    Attributes:
        keys: int32 (V, 3) integer grid cell.
        counts: int32 (V,) points in the voxel.
        centers: float32 (V, 3) centroid, floor frame, metres.
        mins, maxs: float32 (V, 3) axis-aligned bounds of the voxel's points.
        normals: float32 (V, 3) unit PCA normal (smallest-variance direction), z >= 0.
        normal_reliable: bool (V,) False where the points are too few or collinear (one scan
            line); the normal is then the horizontal direction across the line.
        intensity_mean, intensity_var: float32 (V,) or None without intensity.
        point_voxel: int32 (N,) voxel row of every input point (-1 for points of dropped voxels).
    """

    keys: np.ndarray
    counts: np.ndarray
    centers: np.ndarray
    mins: np.ndarray
    maxs: np.ndarray
    normals: np.ndarray
    normal_reliable: np.ndarray
    intensity_mean: np.ndarray | None
    intensity_var: np.ndarray | None
    point_voxel: np.ndarray

    def __len__(self) -> int:
        return int(self.keys.shape[0])


def voxelize(
    points: np.ndarray,
    intensity: np.ndarray | None,
    *,
    rows: np.ndarray | None = None,
    size_m: float,
    min_points: int,
    ground_normal_deg: float,
    ground_max_height_m: float,
) -> Voxels:
    """Group floor-frame points (float32 (N, 3)) into voxels and compute their statistics.

    Args:
        points: float32 (N, 3) in the floor frame (z = height above the floor).
        intensity: float32 (N,) or None.
        rows: int32 (N,) beam (image row) of each point, or None. A voxel crossed by one beam
            holds one scan line, whose points cannot fix a surface normal.
        size_m: voxel edge.
        min_points: voxels with fewer points are dropped (their points get voxel -1).
        ground_normal_deg: a voxel whose reliable normal is within this angle of vertical ...
        ground_max_height_m: ... and whose centroid is below this height is ground, dropped.
    """
    n = points.shape[0]
    if n == 0:
        return _empty(intensity is not None, n)
    keys_all = np.floor(points / size_m).astype(np.int32)
    uniq, inverse, counts = unique_cells(keys_all)
    sums, outer, mins, maxs, isum, isq = group_moments(points, intensity, inverse, uniq.shape[0])
    cnt = counts.astype(np.float64)
    centers = sums / cnt[:, None]
    cov = outer / cnt[:, None, None] - centers[:, :, None] * centers[:, None, :]
    evals, evecs = np.linalg.eigh(cov)  # ascending eigenvalues
    normals = evecs[:, :, 0].copy()
    # Collinear points (one scan line through the voxel) leave the normal undetermined:
    # take the horizontal direction across the line (the surface is assumed upright).
    line = (evals[:, 1] < 1e-4 * np.maximum(evals[:, 2], 1e-12)) | (counts < 3)
    if rows is not None:
        lo = np.full(uniq.shape[0], np.iinfo(np.int32).max)
        hi = np.full(uniq.shape[0], -1)
        np.minimum.at(lo, inverse, rows)
        np.maximum.at(hi, inverse, rows)
        line |= lo == hi
    if line.any():
        # The line's direction in the ground plane: the main axis of its xy scatter.
        direction = evecs[line, :, 2].copy()
        direction[:, 2] = 0.0
        across = np.cross(direction, np.array([0.0, 0.0, 1.0]))
        norm = np.linalg.norm(across, axis=1, keepdims=True)
        across = np.where(norm > 1e-9, across / np.maximum(norm, 1e-12), np.array([1.0, 0.0, 0.0]))
        normals[line] = across
    normals[normals[:, 2] < 0] *= -1
    reliable = ~line
    vertical = normals[:, 2] >= np.cos(np.deg2rad(ground_normal_deg))
    ground = reliable & vertical & (centers[:, 2] < ground_max_height_m)
    keep = (counts >= min_points) & ~ground
    remap = np.full(uniq.shape[0], -1, np.int32)
    remap[keep] = np.arange(int(keep.sum()), dtype=np.int32)
    imean = ivar = None
    if intensity is not None:
        imean = isum / cnt
        ivar = np.maximum(isq / cnt - imean**2, 0.0)
        imean, ivar = imean[keep].astype(np.float32), ivar[keep].astype(np.float32)
    return Voxels(
        keys=uniq[keep],
        counts=counts[keep].astype(np.int32),
        centers=centers[keep].astype(np.float32),
        mins=mins[keep].astype(np.float32),
        maxs=maxs[keep].astype(np.float32),
        normals=normals[keep].astype(np.float32),
        normal_reliable=reliable[keep],
        intensity_mean=imean,
        intensity_var=ivar,
        point_voxel=remap[inverse],
    )


def _empty(with_intensity: bool, n: int) -> Voxels:
    z3 = np.zeros((0, 3), np.float32)
    zi = np.zeros(0, np.float32) if with_intensity else None
    return Voxels(np.zeros((0, 3), np.int32), np.zeros(0, np.int32), z3, z3, z3, z3, np.zeros(0, bool), zi, zi,
                  np.full(n, -1, np.int32))
