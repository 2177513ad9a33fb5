"""Records that flow through rrtrack: a `Frame` in, a `FrameResult` out.

Every record is a frozen dataclass of numpy arrays with the shapes stated in its docstring,
validated on creation. Indices back into the raw frame (`source_index`) let any stage be drawn
over the raw scan without copying it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar, Literal, get_args

import numpy as np

if TYPE_CHECKING:  # the stage records live beside their stages; these names are for the types only
    from rrtrack.stages.classify import Votes
    from rrtrack.stages.clustering import Clusters
    from rrtrack.stages.roi import Rois
    from rrtrack.stages.segments import Objects
    from rrtrack.stages.svm import SvmDecisions
    from rrtrack.stages.voxels import Voxels
    from rrtrack.tracking.experts import LearnerStep
    from rrtrack.tracking.tracker import Association
    from rrtrack.tracking.ukf import ClusterAssociation


def _check_rows(name: str, array: np.ndarray | None, n: int, dtype: type, ndim: int = 1) -> None:
    if array is None:
        return
    if array.dtype != dtype:
        raise TypeError(f"{name}: dtype {array.dtype}, expected {np.dtype(dtype)}")
    if array.ndim != ndim or array.shape[0] != n:
        raise ValueError(f"{name}: shape {array.shape}, expected {n} rows and {ndim} dimension(s)")


@dataclass(frozen=True, slots=True, eq=False)
class Frame:
    """One sweep of the sensor, as the reader decoded it.

    Attributes:
        stamp_ns: the cloud's header stamp (or log time when it has none), ns on the input's
            own clock (the epoch for ROS stamps; time since power-on for some Ouster captures).
        frame_id: the sensor frame the points are expressed in.
        index: position of the frame in its recording, counted from 0.
        points_xyz: float32 (N, 3), metres, sensor frame; no-return points already dropped.
        intensity: float32 (N,) or None when the input has no intensity-like field.
        ring: uint16 (N,) laser/beam number or None.
        point_time_s: float32 (N,) per-point time relative to `stamp_ns`, seconds, or None.
        shape: (rows, cols) of the organized range image, or None for an unorganized cloud.
        row, col: uint16 (N,) each point's pixel in the organized image (None when unorganized).
    """

    stamp_ns: int
    frame_id: str
    index: int
    points_xyz: np.ndarray
    intensity: np.ndarray | None = None
    ring: np.ndarray | None = None
    point_time_s: np.ndarray | None = None
    shape: tuple[int, int] | None = None
    row: np.ndarray | None = None
    col: np.ndarray | None = None

    def __post_init__(self) -> None:
        pts = self.points_xyz
        if pts.dtype != np.float32 or pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points_xyz must be float32 (N, 3), got {pts.dtype} {pts.shape}")
        n = pts.shape[0]
        _check_rows("intensity", self.intensity, n, np.float32)
        _check_rows("ring", self.ring, n, np.uint16)
        _check_rows("point_time_s", self.point_time_s, n, np.float32)
        _check_rows("row", self.row, n, np.uint16)
        _check_rows("col", self.col, n, np.uint16)
        if (self.shape is None) != (self.row is None) or (self.row is None) != (self.col is None):
            raise ValueError("shape, row and col come together: all set (organized) or all None")

    def __len__(self) -> int:
        return int(self.points_xyz.shape[0])

    @property
    def is_organized(self) -> bool:
        return self.shape is not None

    @property
    def fields(self) -> tuple[str, ...]:
        """Names of the per-point attributes this frame carries, xyz first."""
        optional = ("intensity", "ring", "point_time_s", "row", "col")
        return ("x", "y", "z") + tuple(n for n in optional if getattr(self, n) is not None)

    def select(self, mask_or_index: np.ndarray) -> Frame:
        """The same frame restricted to some points (boolean mask or index array)."""

        def take(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[mask_or_index]

        return Frame(
            stamp_ns=self.stamp_ns,
            frame_id=self.frame_id,
            index=self.index,
            points_xyz=self.points_xyz[mask_or_index],
            intensity=take(self.intensity),
            ring=take(self.ring),
            point_time_s=take(self.point_time_s),
            shape=self.shape,
            row=take(self.row),
            col=take(self.col),
        )


@dataclass(frozen=True, slots=True, eq=False)
class Boxes:
    """Axis-aligned 3D boxes (ROIs, voxels, objects, tracks all use this shape).

    The frame is the producer's: the voting stages' ROIs, voxels and objects are in the floor
    frame (`FrameResult.floor_from_sensor`), the online SVM's clusters in the sensor frame.

    Attributes:
        centers: float32 (M, 3), metres.
        sizes: float32 (M, 3), length (x), width (y), height (z), metres.
    """

    centers: np.ndarray
    sizes: np.ndarray

    def __post_init__(self) -> None:
        for name in ("centers", "sizes"):
            a = getattr(self, name)
            if a.dtype != np.float32 or a.ndim != 2 or a.shape[1] != 3:
                raise ValueError(f"{name} must be float32 (M, 3), got {a.dtype} {a.shape}")
        if self.centers.shape[0] != self.sizes.shape[0]:
            raise ValueError("centers and sizes must have the same number of rows")

    def __len__(self) -> int:
        return int(self.centers.shape[0])

    @classmethod
    def empty(cls) -> Boxes:
        return cls(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32))

    def __getitem__(self, index: np.ndarray | slice) -> Boxes:
        return Boxes(self.centers[index], self.sizes[index])


#: Bytes of one point as a stage's output would be published (x y z intensity, float32): the
#: unit of `StageStats.output_bytes` for point outputs (the voting paper's Table 4).
POINT_BYTES = 16
#: Bytes of one box record as a stage's output would be published (centre and size, 6 float32,
#: plus id and label).
BOX_BYTES = 40


@dataclass(frozen=True, slots=True, eq=False)
class StageStats:
    """What one stage cost on one frame: wall time and the size of its output as published."""

    name: str
    ms: float
    output_bytes: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class Tracks:
    """The people reported on one frame (confirmed tracks only).

    Attributes:
        ids: int32 (T,) track ids, stable across frames.
        centers: float32 (T, 3) box centre in the input's sensor frame, metres.
        sizes: float32 (T, 3) length (x), width (y), height (z), metres.
        velocities: float32 (T, 2) ground-plane velocity, m/s.
        misses: int32 (T,) scans since the track was last matched (0 = seen this frame).
        scores: float32 (T,) share of the track's scans with a match.
        trails: tuple of T float32 (K, 3) recent positions, sensor frame, oldest first.
    """

    ids: np.ndarray
    centers: np.ndarray
    sizes: np.ndarray
    velocities: np.ndarray
    misses: np.ndarray
    scores: np.ndarray
    trails: tuple[np.ndarray, ...] = ()

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @classmethod
    def empty(cls) -> Tracks:
        z3 = np.zeros((0, 3), np.float32)
        return cls(np.zeros(0, np.int32), z3, z3, np.zeros((0, 2), np.float32), np.zeros(0, np.int32), np.zeros(0, np.float32))


Method = Literal["voting", "svm", "hybrid"]
#: The method names, in the order the CLI lists them (`rrtrack.methods.METHODS` builds them).
METHOD_NAMES: tuple[str, ...] = get_args(Method)


@dataclass(frozen=True, slots=True, eq=False)
class VotingRecords:
    """What the voting stages made of one frame (voting paper Fig. 3); also the hybrid's.

    Point-level records index into the frame's points, so any stage is drawn over the raw scan.
    The stage records are in the floor frame.

    Attributes:
        background_learning: True while the background model is still being learned.
        foreground: bool (N,) points the background model does not explain; None while learning.
        roi_index: int32 (K,) frame points that went into voxelisation.
        rois: motion and predicted ROIs (`stages.roi.Rois`).
        voxels: the voxels of the ROI points (`stages.voxels.Voxels`).
        objects: chained supervoxels (`stages.segments.Objects`; `point_object` indexes `roi_index`).
        votes: the shape / normals / shade votes and their numbers (`stages.classify.Votes`).
        association: what the tracker did with each object (`tracking.tracker.Association`).
    """

    kind: ClassVar[str] = "voting"
    background_learning: bool
    foreground: np.ndarray | None
    roi_index: np.ndarray
    rois: Rois
    voxels: Voxels
    objects: Objects
    votes: Votes
    association: Association

    def __post_init__(self) -> None:
        _check_rows("roi_index", self.roi_index, self.roi_index.shape[0], np.int32)
        if self.foreground is not None and self.foreground.dtype != bool:
            raise TypeError(f"foreground: dtype {self.foreground.dtype}, expected bool")


@dataclass(frozen=True, slots=True, eq=False)
class SvmRecords:
    """What the online-SVM stages made of one frame (Yan et al. 2017, Fig. 2).

    Attributes:
        kept: int32 (K,) frame points in the height band, the points the clusters index into.
        clusters: the adaptive clusters (`stages.clustering.Clusters`, sensor frame).
        decisions: P(person) of each cluster (`stages.svm.SvmDecisions`).
        association: what the UKF tracker did with each cluster (`tracking.ukf.ClusterAssociation`).
        learning: the P-N experts' step of this frame (`tracking.experts.LearnerStep`).
    """

    kind: ClassVar[str] = "svm"
    kept: np.ndarray
    clusters: Clusters
    decisions: SvmDecisions
    association: ClusterAssociation
    learning: LearnerStep

    def __post_init__(self) -> None:
        _check_rows("kept", self.kept, self.kept.shape[0], np.int32)


@dataclass(frozen=True, slots=True, eq=False)
class FrameResult:
    """Everything a method produced for one frame, stage by stage.

    Sinks read only this object, so stages never need to know about output. `method` says which
    method made it and `records` carries that method's typed records (`VotingRecords` for
    voting and hybrid, `SvmRecords` for svm); a sink picks its view by `records.kind`, never by
    guessing. `records` is None while the method waits for the floor (no stage has run yet).

    Attributes:
        frame: the input.
        method: "voting", "svm" or "hybrid".
        records: the method's stage records, or None before the floor is known.
        tracks: the reported people.
        floor_from_sensor: float64 (4, 4) transform of the stage records' floor frame (None
            before the floor is known).
        stages: per-stage wall time and output size.
        warnings: things a user should know about this frame.
    """

    frame: Frame
    method: Method
    records: VotingRecords | SvmRecords | None = None
    tracks: Tracks = field(default_factory=Tracks.empty)
    floor_from_sensor: np.ndarray | None = None
    stages: tuple[StageStats, ...] = ()
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.method not in METHOD_NAMES:
            raise ValueError(f"method must be voting, svm or hybrid, not {self.method!r}")
        rec = self.records
        if isinstance(rec, VotingRecords) and rec.foreground is not None and rec.foreground.shape != (len(self.frame),):
            raise ValueError(f"foreground: shape {rec.foreground.shape}, expected ({len(self.frame)},)")

    @property
    def voting(self) -> VotingRecords | None:
        """The voting records (voting and hybrid methods), None otherwise."""
        return self.records if isinstance(self.records, VotingRecords) else None

    @property
    def svm(self) -> SvmRecords | None:
        """The online-SVM records, None otherwise."""
        return self.records if isinstance(self.records, SvmRecords) else None

    @property
    def background_learning(self) -> bool:
        """The frame is one of the voting method's background-learning scans."""
        return isinstance(self.records, VotingRecords) and self.records.background_learning
