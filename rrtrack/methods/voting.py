"""The voting method (Gómez, Aycard, Baber 2023): background -> ROIs -> voxels -> segments -> votes -> tracker.

`VotingMethod.process(frame)` returns a `FrameResult` with every stage's output and time. The
tracker's predicted gates flow back into the next frame's ROIs (voting paper Fig. 3). While the
background is being learned (the first `background.learn_frames` scans) every point above the
floor is a region of interest, so people are found -- and kept out of the model -- from the
first scan on.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from rrtrack.kernels.image import nearer_than_model, prepare_points
from rrtrack.methods.base import Method, StageTimer, tracks_in_sensor_frame
from rrtrack.stages.background import BackgroundModel
from rrtrack.stages.classify import PERSON, SensorView, Votes, classify
from rrtrack.stages.rangeimage import pixels
from rrtrack.stages.roi import Rois, cluster_boxes, cluster_foreground, inside_any
from rrtrack.stages.segments import Objects, segment
from rrtrack.stages.voxels import Voxels, voxelize
from rrtrack.tracking import evidence
from rrtrack.tracking.tracker import Association, Tracker
from rrtrack.types import BOX_BYTES, POINT_BYTES, Boxes, Frame, FrameResult, Tracks, VotingRecords

if TYPE_CHECKING:
    from rrtrack.config import Config


@dataclass(frozen=True, slots=True, eq=False)
class ScanPoints:
    """One scan prepared for the voting stages (N rows, the frame's points).

    Attributes:
        row, col: int (N,) each point's range-image pixel.
        range_m: float32 (N,) range.
        pts: float32 (N, 3) the points in the floor frame.
        usable: bool (N,) above the floor clearance, inside the searched range.
        image: float32 (rows, cols) this scan's range image.
    """

    row: np.ndarray
    col: np.ndarray
    range_m: np.ndarray
    pts: np.ndarray
    usable: np.ndarray
    image: np.ndarray


class VotingMethod(Method):
    """The voting method, one frame at a time.

    Args:
        config: the resolved configuration.
    """

    name = "voting"

    def __init__(self, config: Config) -> None:
        super().__init__(config)
        self.tracker = Tracker(config.tracking.tracker)
        self.background: BackgroundModel | None = None
        self._recent_images: list[np.ndarray] = []  # the last few range images, oldest first
        self._adapt_dt_s = 0.0
        self._learning_candidates: Boxes | None = None
        self._adapt_count = 0
        self._last_ns: int | None = None

    def _setup(self, frame: Frame) -> None:
        super()._setup(frame)
        assert self.geometry is not None
        b = self.config.background
        self.background = BackgroundModel(
            (self.geometry.rows, self.geometry.cols), learn_frames=b.learn_frames, margin_m=b.margin_m,
            margin_per_m=b.margin_per_m, neighbour_cols=b.neighbour_cols, adapt_after_s=b.adapt_after_s,
            adapt_tolerance_m=b.adapt_tolerance_m, max_excluded_share=b.max_excluded_share,
            adapt_unknown_after_s=b.adapt_unknown_after_s,
        )

    # -- one frame: one call per paper stage ------------------------------------------------------

    def _process(self, frame: Frame, timer: StageTimer) -> FrameResult:
        assert self.floor is not None and self.background is not None
        floor_from_sensor = self.floor.floor_from_sensor
        dt_s = 0.1 if self._last_ns is None else max(1e-3, (frame.stamp_ns - self._last_ns) * 1e-9)
        self._last_ns = frame.stamp_ns
        learning = not self.background.learned

        with timer("predict") as st:
            predicted = self.tracker.predict(frame.stamp_ns)
            st.output_bytes = len(predicted) * BOX_BYTES
        with timer("background") as st:
            scan, foreground = self._background(frame, floor_from_sensor)
            st.output_bytes = int(foreground.sum()) * POINT_BYTES
        with timer("roi") as st:
            roi_index, rois = self._rois(frame, scan, foreground, predicted, learning)
            st.output_bytes = roi_index.size * POINT_BYTES
        roi_pts = scan.pts[roi_index]
        with timer("voxels") as st:
            voxels = self._voxels(frame, scan, roi_index, roi_pts)
            st.output_bytes = len(voxels) * BOX_BYTES
        with timer("segments") as st:
            if not self.config.segments.use_intensity:
                voxels = replace(voxels, intensity_mean=None, intensity_var=None)
            objects = self._segments(voxels, roi_pts)
            st.output_bytes = len(objects) * BOX_BYTES
        with timer("classify") as st:
            votes = self._classify(objects, voxels, scan, roi_index, roi_pts)
            st.output_bytes = len(votes) * 8
        with timer("tracker") as st:
            association = self._track(frame, scan, roi_index, objects, votes, learning)
            tracks = self._report(floor_from_sensor)
            st.output_bytes = len(tracks) * BOX_BYTES
        self._remember_candidates(objects, votes, association, learning)
        self._recent_images.append(scan.image)
        del self._recent_images[: -self.config.tracking.motion_lag_frames]
        with timer("adapt"):
            self._adapt(scan, roi_index, objects, votes, association, learning, dt_s)

        warnings = []
        if learning and self.background.learned:
            warnings.append(f"background learned from {self.config.background.learn_frames} scans")
        warnings.extend(self.floor_fitter.take_warnings())
        records = VotingRecords(background_learning=learning, foreground=None if learning else foreground,
                                roi_index=roi_index, rois=rois, voxels=voxels, objects=objects, votes=votes,
                                association=association)
        return FrameResult(frame=frame, method=self.name, records=records, tracks=tracks,
                           floor_from_sensor=floor_from_sensor, stages=tuple(timer.stats), warnings=tuple(warnings))

    # -- the stages ---------------------------------------------------------------------------

    def _background(self, frame: Frame, floor_from_sensor: np.ndarray) -> tuple[ScanPoints, np.ndarray]:
        """The scan's range image and floor-frame points, and the points the background does not explain."""
        cfg, geometry, bg = self.config, self.geometry, self.background
        assert geometry is not None and bg is not None
        row, col = pixels(frame, geometry)
        range_m, pts, usable, image = prepare_points(
            frame.points_xyz, floor_from_sensor, row, col, (geometry.rows, geometry.cols),
            clearance_m=cfg.floor.clearance_m, min_range_m=cfg.sensor.min_range_m, max_range_m=cfg.sensor.max_range_m)
        foreground = bg.foreground(row, col, range_m) & usable
        return ScanPoints(row, col, range_m, pts, usable, image), foreground

    def _rois(self, frame: Frame, scan: ScanPoints, foreground: np.ndarray, predicted: Boxes,
              learning: bool) -> tuple[np.ndarray, Rois]:
        """Movement ROIs (clusters of foreground, paper 3.1) and the tracker's predicted gates."""
        cfg, bg = self.config, self.background
        assert bg is not None
        if learning:
            roi_mask = self._learning_rois(frame, scan)
            motion, motion_counts = Boxes.empty(), np.zeros(0, np.int32)
        else:
            fg_idx = np.flatnonzero(foreground)
            labels, n = cluster_foreground(scan.pts[fg_idx], cell_m=cfg.roi.cell_m, min_points=cfg.roi.min_points)
            motion, motion_counts = cluster_boxes(scan.pts[fg_idx], labels, n, pad_m=cfg.roi.pad_m)
            roi_mask = np.zeros(len(frame), bool)
            roi_mask[fg_idx[labels >= 0]] = True
            if len(predicted):
                # Inside a predicted gate the foreground margin is looser.
                cand = np.flatnonzero(scan.usable & ~roi_mask)
                cand = cand[inside_any(scan.pts[cand], predicted)]
                loose = bg.foreground(scan.row[cand], scan.col[cand], scan.range_m[cand],
                                      margin_scale=cfg.background.predicted_margin_scale)
                roi_mask[cand[loose]] = True
        return np.flatnonzero(roi_mask).astype(np.int32), Rois(motion, predicted, motion_counts)

    def _learning_rois(self, frame: Frame, scan: ScanPoints) -> np.ndarray:
        """bool (N,) what a background-learning scan examines.

        The first learning scan examines everything above the floor. Later ones look again
        only where the first found something person-like, and where anything moved since the
        previous scan: static structure judged not a person once is not re-segmented
        (whole-cloud scans are the slowest there are).
        """
        bg = self.background
        assert bg is not None
        if bg.frames_seen == 0 or self._learning_candidates is None:
            return scan.usable
        cand = self._learning_candidates
        roi_mask = scan.usable & inside_any(scan.pts, cand) if len(cand) else np.zeros(len(frame), bool)
        moved = nearer_than_model(scan.row, scan.col, scan.range_m, self._recent_images[-1], bg.margin(scan.range_m),
                                  neighbours=bg.neighbour_cols)
        return roi_mask | (scan.usable & moved)

    def _voxels(self, frame: Frame, scan: ScanPoints, roi_index: np.ndarray, roi_pts: np.ndarray) -> Voxels:
        """Voxels of the ROI points (`roi_pts`, floor frame) with their normals (paper 3.2)."""
        v = self.config.voxels
        intensity = frame.intensity[roi_index] if frame.intensity is not None else None
        return voxelize(roi_pts, intensity, rows=scan.row[roi_index], size_m=v.size_m, min_points=v.min_points,
                        ground_normal_deg=v.ground_normal_deg, ground_max_height_m=v.ground_max_height_m)

    def _segments(self, voxels: Voxels, roi_pts: np.ndarray) -> Objects:
        """Supervoxels chained into objects (paper 3.2)."""
        s, geometry = self.config.segments, self.geometry
        assert geometry is not None
        return segment(voxels, roi_pts, voxel_size_m=self.config.voxels.size_m, vertical_step_rad=geometry.vertical_step_rad,
                       min_voxels=s.min_voxels, min_points=s.min_points, intensity_sigmas=s.intensity_sigmas,
                       intensity_floor=s.intensity_floor, split_min_major_m=s.split_min_major_m,
                       split_bin_m=s.split_bin_m, split_valley_ratio=s.split_valley_ratio,
                       split_gap_m=s.split_gap_m, azimuth_step_rad=2 * np.pi / geometry.cols,
                       attach_fragments=s.attach_fragments)

    def _classify(self, objects: Objects, voxels: Voxels, scan: ScanPoints, roi_index: np.ndarray,
                  roi_pts: np.ndarray) -> Votes:
        """The shape, normals and shade votes and their majority (paper 3.3)."""
        cfg, geometry, floor = self.config, self.geometry, self.floor
        assert geometry is not None and floor is not None
        view = SensorView(height_m=floor.sensor_height_m, max_elevation_rad=float(geometry.elevations_rad.max()),
                          min_elevation_rad=float(geometry.elevations_rad.min()))
        return classify(objects, voxels, roi_pts, point_range_m=scan.range_m[roi_index],
                        point_row=scan.row[roi_index], point_col=scan.col[roi_index], range_image_m=scan.image, view=view,
                        shape_params=cfg.shape, normals_params=cfg.normals, shade_params=cfg.shade)

    def _track(self, frame: Frame, scan: ScanPoints, roi_index: np.ndarray, objects: Objects, votes: Votes,
               learning: bool) -> Association:
        """The tracker's update from the votes and the evidence beside them (paper 3.3.4, `tracking.evidence`)."""
        cfg, bg, geometry, floor = self.config, self.background, self.geometry, self.floor
        assert bg is not None and geometry is not None and floor is not None
        row, col = scan.row[roi_index], scan.col[roi_index]
        needs_motion = evidence.on_unknown_background(objects, row, col, bg.model_m if bg.learned else None)
        from_start = evidence.on_learning_person(objects, row, col, bg.person_while_learning if bg.learned else None)
        moving = evidence.moving(objects, row, col, scan.range_m[roi_index], self._recent_images, cfg.tracking,
                                 neighbour_cols=cfg.background.neighbour_cols)
        intensity = frame.intensity[roi_index] if frame.intensity is not None else None
        looks = evidence.appearance(objects, scan.pts[roi_index, 2], intensity)
        dets = evidence.detections(objects, votes, cfg.tracking, vertical_step_rad=geometry.vertical_step_rad,
                                   moving=moving, needs_motion=needs_motion, there_from_start=from_start,
                                   appearance=looks)
        scene = evidence.OcclusionScene(scan.pts, floor.sensor_height_m)
        return self.tracker.update(dets, frame.stamp_ns, learning=learning, scene=scene)

    def _report(self, floor_from_sensor: np.ndarray) -> Tracks:
        tracks = self.tracker.reported()
        return tracks_in_sensor_frame(
            floor_from_sensor, ids=np.array([t.track_id for t in tracks], np.int32),
            centers_floor=np.array([[*t.xy, t.size_m[2] / 2] for t in tracks]),
            sizes=np.array([[max(t.size_m[0], 0.2), max(t.size_m[1], 0.2), t.size_m[2]] for t in tracks], np.float32),
            velocities=np.array([t.velocity for t in tracks], np.float32),
            misses=np.array([t.misses for t in tracks], np.int32),
            scores=np.array([t.hits / max(t.age, 1) for t in tracks], np.float32),
            trails_floor_xy=[np.asarray(t.trail) for t in tracks])

    def _remember_candidates(self, objects: Objects, votes: Votes, association: Association, learning: bool) -> None:
        """Person-like objects of a learning scan (any person vote), padded: where the next
        learning scans look again."""
        bg = self.background
        assert bg is not None
        if learning and len(objects):
            maybe = (votes.shape == PERSON) | (votes.normals == PERSON) | association.person
            pad = np.float32(0.5)
            boxes = Boxes(objects.box_centers[maybe], (objects.sizes[maybe] + 2 * pad).astype(np.float32))
            self._learning_candidates = boxes if self._learning_candidates is None or bg.frames_seen == 0 else Boxes(
                np.concatenate([self._learning_candidates.centers, boxes.centers]),
                np.concatenate([self._learning_candidates.sizes, boxes.sizes]))
        elif learning and self._learning_candidates is None:
            self._learning_candidates = Boxes.empty()

    def _adapt(self, scan: ScanPoints, roi_index: np.ndarray, objects: Objects, votes: Votes,
               association: Association, learning: bool, dt_s: float) -> None:
        """Learn the background (people's pixels left out), or adapt it slowly (tracked people protected)."""
        cfg, bg, geometry = self.config, self.background, self.geometry
        assert bg is not None and geometry is not None
        if learning:
            person_pixels = np.zeros(scan.image.shape, bool)
            # Left out are the objects the shape and the normals both call a person, not every
            # majority: a person-sized cabinet (shape and shade for, its flat faces' normals
            # against) left out stays unknown background, all foreground, and a walker's track
            # that passes it holds it for good (sim case 6 runs split at other moments: IDF1
            # 0.37 against 0.86). A person standing still gets both votes (test_still_people).
            strong = association.person & (votes.shape == PERSON) & (votes.normals == PERSON)
            # Nor is a piece of a wall or a corner the segmentation cut out: it sees nothing behind
            # it at either side (`evidence.surface_pieces`), where a person hides the room.
            if strong.any():
                strong &= ~evidence.surface_pieces(objects, scan.row[roi_index], scan.col[roi_index], scan.image)
            on_person = strong[objects.point_object[objects.point_object >= 0]]
            idx = roi_index[objects.point_object >= 0][on_person]
            person_pixels[scan.row[idx], scan.col[idx]] = True
            bg.learn(scan.image, _dilate_cols(person_pixels, 2))
            return
        # Adaptation is slow by design (seconds), so it may run every few scans, with their time.
        self._adapt_dt_s += dt_s
        self._adapt_count += 1
        if self._adapt_count % cfg.background.adapt_every_frames == 0:
            protected = evidence.protected_pixels(scan.pts, scan.row, scan.col, (geometry.rows, geometry.cols),
                                                  self.tracker.people())
            bg.adapt(scan.image, protected, self._adapt_dt_s)
            self._adapt_dt_s = 0.0


def _dilate_cols(mask: np.ndarray, k: int) -> np.ndarray:
    out = mask.copy()
    for d in range(1, k + 1):
        out |= np.roll(mask, d, axis=1) | np.roll(mask, -d, axis=1)
    return out
