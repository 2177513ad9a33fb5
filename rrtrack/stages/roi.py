"""Regions of interest: where movement is, and where the tracker expects people next.

Motion ROIs are clusters of foreground points on a coarse 2D grid (8-connected cells), so one
ROI covers one moving thing whatever its shape. Predicted ROIs are the tracker's gates, a box of
`gate_m` around each predicted position (voting paper 3.4.2): inside them the foreground test is
looser, so a person who stops in front of a similar-range background keeps their points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rrtrack.kernels.image import in_boxes_xy
from rrtrack.kernels.voxels import chain_voxels, unique_cells
from rrtrack.types import Boxes


@dataclass(frozen=True, slots=True)
class RoiParams:
    """The `[roi]` section: the grid of the motion clusters and the padding of their boxes."""

    cell_m: float = 0.3
    min_points: int = 10
    pad_m: float = 0.3


@dataclass(frozen=True, slots=True, eq=False)
class Rois:
    """The frame's regions of interest, floor frame.

    Attributes:
        motion: Boxes of foreground clusters.
        predicted: Boxes of the tracker's gates for this frame.
        motion_points: int32 (K,) foreground points per motion ROI.
    """

    motion: Boxes
    predicted: Boxes
    motion_points: np.ndarray


def cluster_foreground(points: np.ndarray, *, cell_m: float, min_points: int) -> tuple[np.ndarray, int]:
    """Label floor-frame foreground points by 8-connected 2D grid clusters.

    Returns:
        int32 (N,) cluster of each point (-1 for clusters with fewer than `min_points`), and the
        number of clusters kept.
    """
    if points.shape[0] == 0:
        return np.zeros(0, np.int32), 0
    cells = np.floor(points[:, :2] / cell_m).astype(np.int32)
    keys = np.column_stack([cells, np.zeros(cells.shape[0], np.int32)])
    uniq, inverse, _ = unique_cells(keys)
    labels = chain_voxels(uniq.astype(np.int32), np.zeros(uniq.shape[0], np.int32))
    point_label = labels[inverse]
    counts = np.bincount(point_label)
    keep = counts >= min_points
    remap = np.full(counts.size, -1, np.int32)
    remap[keep] = np.arange(int(keep.sum()), dtype=np.int32)
    return remap[point_label], int(keep.sum())


def cluster_boxes(points: np.ndarray, labels: np.ndarray, n: int, *, pad_m: float) -> tuple[Boxes, np.ndarray]:
    """Axis-aligned boxes (padded) of labelled clusters, with their point counts."""
    if n == 0:
        return Boxes.empty(), np.zeros(0, np.int32)
    sel = labels >= 0
    lab, pts = labels[sel], points[sel]
    lo = np.full((n, 3), np.inf, np.float32)
    hi = np.full((n, 3), -np.inf, np.float32)
    for a in range(3):
        np.minimum.at(lo[:, a], lab, pts[:, a])
        np.maximum.at(hi[:, a], lab, pts[:, a])
    lo -= pad_m
    hi += pad_m
    return Boxes(((lo + hi) / 2).astype(np.float32), (hi - lo).astype(np.float32)), np.bincount(lab, minlength=n).astype(np.int32)


def inside_any(points: np.ndarray, boxes: Boxes) -> np.ndarray:
    """bool (N,): points whose ground-plane position is inside at least one box."""
    return in_boxes_xy(np.ascontiguousarray(points, np.float32), boxes.centers, boxes.sizes)
