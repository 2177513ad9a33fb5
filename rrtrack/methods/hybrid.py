"""The hybrid: the online SVM's adaptive clusters as ROIs for the voting classifiers and tracker.

The third row of the voting paper's Table 3 ("AC + proposed framework"): the regions of
interest are the points of the adaptive clusters (Yan et al. IV-A) that pass the human-size
filter (eq. 5), found with the same helper the online-SVM method uses
(`stages.clustering.human_size_clusters`), plus the tracker's predicted gates. Everything
after the ROIs -- voxels, segments, votes, tracker -- is the voting method's; the background
model is still learned, for the tracker's motion evidence.
"""

from __future__ import annotations

import numpy as np

from rrtrack.methods.voting import ScanPoints, VotingMethod
from rrtrack.stages.clustering import height_band, human_size_clusters
from rrtrack.stages.roi import Rois, inside_any
from rrtrack.types import Boxes, Frame


class HybridMethod(VotingMethod):
    """Adaptive-clustering ROIs into the voting method's classifiers and tracker."""

    name = "hybrid"

    def _rois(self, frame: Frame, scan: ScanPoints, foreground: np.ndarray, predicted: Boxes,
              learning: bool) -> tuple[np.ndarray, Rois]:
        roi_mask, motion, motion_counts = self._cluster_rois(frame, scan)
        if len(predicted):
            cand = np.flatnonzero(scan.usable & ~roi_mask)
            roi_mask[cand[inside_any(scan.pts[cand], predicted)]] = True
        return np.flatnonzero(roi_mask).astype(np.int32), Rois(motion, predicted, motion_counts)

    def _cluster_rois(self, frame: Frame, scan: ScanPoints) -> tuple[np.ndarray, Boxes, np.ndarray]:
        """Points of the human-size adaptive clusters, and those clusters' floor-frame boxes."""
        assert self.geometry is not None
        params = self.config.clustering
        # The online SVM's height band, on the floor-frame heights, within the voting method's
        # usable points (its range window).
        kept = height_band(scan.pts[:, 2], params)
        kept = kept[scan.usable[kept]]
        found = human_size_clusters(frame.points_xyz, kept, vertical_step_rad=self.geometry.vertical_step_rad,
                                    params=params)
        roi_mask = np.zeros(len(frame), bool)
        if not found.human.size:
            return roi_mask, Boxes.empty(), np.zeros(0, np.int32)
        idx = kept[found.members]
        roi_mask[idx] = True
        starts = found.offsets[:-1]
        lo = np.minimum.reduceat(scan.pts[idx], starts, axis=0).astype(np.float32)  # floor-frame boxes
        hi = np.maximum.reduceat(scan.pts[idx], starts, axis=0).astype(np.float32)
        boxes = Boxes(((lo + hi) / 2).astype(np.float32), (hi - lo).astype(np.float32))
        return roi_mask, boxes, np.diff(found.offsets).astype(np.int32)
