"""The online-SVM method (Yan, Duckett, Bellotto, IROS 2017): clusters -> SVM -> UKF -> P-N experts.

`SvmMethod.process(frame)` returns a `FrameResult` whose `SvmRecords` hold the adaptive
clusters (`stages.clustering.Clusters`), the classifier's decisions (`stages.svm.SvmDecisions`),
what the UKF tracker did with each cluster (`tracking.ukf.ClusterAssociation`), and the P-N
experts' verdicts and any retraining of this scan (`tracking.experts.LearnerStep`).

Per scan (paper Fig. 2):
1. the floor (shared with the voting method) gives heights; the height band of IV-A drops
   the ground and what is above head height;
2. adaptive clustering in nested rings, tolerances from the sensor's vertical resolution
   (IV-A), and the human-size filter (eq. 5);
3. the 61 Table I features of every human-size cluster, and P(person) from the RBF SVM;
4. the UKF tracker follows *every* human-size cluster (the experts judge trajectories, not
   detections), with the probabilities attached;
5. the P-N experts turn likely classification errors on those trajectories into samples, and
   the classifier is retrained when a round's quota is reached (V).
A track is reported as a person when it has `online.report_min_scans` observations, the mean
person probability of its last `REPORT_WINDOW_SCANS` matched clusters reaches
`svm.person_probability`, and it was matched this scan or at most `online.report_max_misses`
scans ago (then at its UKF prediction, with its last box; 0 = the paper).

The classifier starts from the bundled seed (5 + 5 labelled clusters, `rrtrack/data/
svm_seed.npz`), or from a saved model (`--svm-model`), or untrained (`online.use_seed =
false`: the experts then make the first samples from trajectories alone).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rrtrack.methods.base import Method, StageTimer, tracks_in_sensor_frame
from rrtrack.stages.clustering import Clusters, HumanSizeClusters, height_band, human_size_clusters
from rrtrack.stages.features import F6_ABSENT, GEOMETRY_SIZE, features_for_clusters
from rrtrack.stages.floor import to_floor_frame
from rrtrack.stages.svm import PersonSvm, SvmDecisions
from rrtrack.tracking.experts import LearnerStep, OnlineLearner, PNExperts, TrainingRound
from rrtrack.tracking.ukf import ClusterAssociation, UkfTrack, UkfTracker
from rrtrack.types import BOX_BYTES, POINT_BYTES, Frame, FrameResult, SvmRecords, Tracks

if TYPE_CHECKING:
    from rrtrack.config import Config

SEED_PATH = Path(__file__).resolve().parents[1] / "data" / "svm_seed.npz"
#: Matched clusters whose probabilities decide whether a track is reported as a person.
REPORT_WINDOW_SCANS = 10
#: The learned classifier, written into a run's output folder.
MODEL_FILE = "svm_model.npz"


@dataclass(frozen=True, slots=True)
class OnlineParams:
    """How the online-SVM method runs (config section `online`; its stages' own parameters are in their sections)."""

    # Start from the bundled seed: 5 person and 5 non-person clusters labelled by hand-checked
    # simulator ground truth (rrtrack/data/svm_seed.npz; the paper starts from a few labelled
    # samples). False: start untrained and let the experts make the first samples.
    use_seed: bool = True
    # Retrain from the experts' samples while running (the paper's online learning).
    learn: bool = True
    # A track is reported as a person once it has this many scans and the running mean of its
    # clusters' person probability reaches svm.person_probability.
    report_min_scans: int = 3
    # Deviation: a reported track stays reported through this many consecutive scans without a
    # matched cluster, at its UKF prediction (the paper reports matched tracks only). A person
    # whose cluster breaks up or fails the human-size filter for a scan or two is then not
    # lost. Measured (F1, gate 0.5 m): OS1-32 sim cases mean 0.709 -> 0.748, Jaemin seq A
    # 0.713 -> 0.713 (3 scans: 0.751 / 0.713). 0 = the paper.
    report_max_misses: int = 2
    # Tried, off by default (they did not help broadly):
    # - report_latch: a track once reported stays reported while tracked, until the mean
    #   probability of its window falls below report_release_probability. Release 0: sim 0.732
    #   but seq A 0.447 (P 0.30: latched tracks drift onto walls); release 0.3: 0.725 / 0.696.
    report_latch: bool = False
    report_release_probability: float = 0.0
    # - merge_fragments: join stacked pieces of one body before the human-size filter
    #   (`stages.clustering.merge_fragment_clusters`; the gap in ring tolerances is
    #   fragment_gap_scale). With report_max_misses 2: scale 1 sim 0.656, seq A 0.754 (the
    #   seed, made unmerged, calls merged furniture a person: sim precision falls); scale 0
    #   (overlapping boxes only) sim 0.752, seq A 0.660. A seed made with merging: sim 0.434.
    merge_fragments: bool = False
    fragment_gap_scale: float = 1.0


def load_seed(path: str | Path = SEED_PATH) -> tuple[np.ndarray, np.ndarray]:
    """The bundled seed samples: float64 (S, 61) features and int (S,) labels (1 = person)."""
    with np.load(path, allow_pickle=False) as z:
        return np.asarray(z["features"], np.float64), np.asarray(z["labels"], np.int64)


class SvmMethod(Method):
    """The online-SVM method, one frame at a time.

    Args:
        config: the resolved configuration (sections clustering, svm, ukf, experts, learning,
            online; sensor and floor are shared with the voting method).
        model: a saved classifier (`PersonSvm.save`) to start from instead of the seed.
    """

    name = "svm"

    def __init__(self, config: Config, *, model: str | Path | None = None) -> None:
        super().__init__(config)
        self.tracker = UkfTracker(config.ukf)
        experts = PNExperts(replace(config.experts, person_threshold=config.svm.person_probability))
        self.classifier = PersonSvm.load(model) if model is not None else PersonSvm(config.svm)
        self.learner = OnlineLearner(self.classifier, config.learning, experts=experts)
        self._start_model = model
        self._seed_round: TrainingRound | None = None
        self._setup_warnings: list[str] = []
        # Tracks that have once been reported as a person (`online.report_latch`).
        self._confirmed: set[int] = set()
        self._last_box: dict[int, np.ndarray] = {}
        self._cluster_params = replace(config.clustering, merge_fragments=config.online.merge_fragments,
                                       fragment_gap_scale=config.online.fragment_gap_scale)

    def _setup(self, frame: Frame) -> None:
        super()._setup(frame)
        has_intensity = frame.intensity is not None
        if self._start_model is not None:
            # A loaded model goes on learning from its own samples (they count as the seed).
            x, y = self.classifier.training_features, self.classifier.training_labels
            if len(y) and not has_intensity and self.classifier.layout == "f1-f6":
                # Learned on a sensor with intensity, run on one without: degrade explicitly --
                # refit on the 34 geometric values of the same samples, and say so.
                x = x.copy()
                x[:, GEOMETRY_SIZE:] = F6_ABSENT
                self.classifier.fit(x, y)
                self._setup_warnings.append(
                    f"the model {self._start_model} was learned with intensity and this input has none: refitted on "
                    f"the 34 geometric features (f1-f5) of its {len(y)} samples")
            if len(y):
                self.learner.start_from(x, y, stamp_ns=frame.stamp_ns)
        elif self.config.online.use_seed:
            x, y = load_seed()
            if not has_intensity:  # the seed's f6 means nothing to an intensity-free sensor
                x = x.copy()
                x[:, GEOMETRY_SIZE:] = F6_ABSENT
            # The seed training goes on the record with the first scan's learning step.
            self._seed_round = self.learner.add_samples(x, y, stamp_ns=frame.stamp_ns, source="seed")

    # -- one frame: one call per paper stage ------------------------------------------------------

    def _process(self, frame: Frame, timer: StageTimer) -> FrameResult:
        assert self.floor is not None
        floor_from_sensor = self.floor.floor_from_sensor
        with timer("ground") as st:
            kept = self._ground(frame, floor_from_sensor)
            st.output_bytes = kept.size * POINT_BYTES
        with timer("clusters") as st:
            found = self._clusters(frame, kept)
            st.output_bytes = len(found.clusters) * BOX_BYTES
        with timer("features") as st:
            features = self._features(frame, found)
            st.output_bytes = features.size * 4
        with timer("classify") as st:
            decisions, prob_h = self._classify(found, features)
            st.output_bytes = len(found.clusters) * 8
        with timer("tracker") as st:
            association, tracks = self._track(frame, found, prob_h, floor_from_sensor)
            st.output_bytes = len(tracks) * BOX_BYTES
        with timer("learning") as st:
            step = self._learn(frame, features)
            st.output_bytes = 64 * len(step.decisions)
        warnings = tuple(self._setup_warnings + self.floor_fitter.take_warnings())
        self._setup_warnings = []
        records = SvmRecords(kept=kept.astype(np.int32), clusters=found.clusters, decisions=decisions,
                             association=association, learning=step)
        return FrameResult(frame=frame, method=self.name, records=records, tracks=tracks,
                           floor_from_sensor=floor_from_sensor, stages=tuple(timer.stats), warnings=warnings)

    # -- the stages ---------------------------------------------------------------------------

    def _ground(self, frame: Frame, floor_from_sensor: np.ndarray) -> np.ndarray:
        """int32 (K,) points in the height band of IV-A, beyond the sensor's minimum range."""
        pts = frame.points_xyz
        # Heights above the floor: the floor frame's z row only, without moving the whole cloud.
        up = floor_from_sensor[2].astype(np.float32)
        kept = height_band(pts @ up[:3] + up[3], self.config.clustering)
        return kept[np.einsum("ij,ij->i", pts[kept], pts[kept]) >= self.config.sensor.min_range_m ** 2]

    def _clusters(self, frame: Frame, kept: np.ndarray) -> HumanSizeClusters:
        """Adaptive clustering in nested rings and the human-size filter (IV-A, eq. 5)."""
        assert self.geometry is not None
        return human_size_clusters(frame.points_xyz, kept, vertical_step_rad=self.geometry.vertical_step_rad,
                                   params=self._cluster_params)

    def _features(self, frame: Frame, found: HumanSizeClusters) -> np.ndarray:
        """The 61 Table I features of every human-size cluster."""
        inten = frame.intensity[found.kept] if frame.intensity is not None else None
        return features_for_clusters(frame.points_xyz[found.kept], inten, found.members, found.offsets)

    def _classify(self, found: HumanSizeClusters, features: np.ndarray) -> tuple[SvmDecisions, np.ndarray]:
        """P(person) of each human-size cluster from the RBF SVM (NaN for the rest)."""
        trained = self.learner.trained
        prob_h = self.learner.predict_proba(features) if found.human.size else np.zeros(0)
        probability = np.full(len(found.clusters), np.nan, np.float32)
        probability[found.human] = prob_h
        threshold = self.config.svm.person_probability
        decisions = SvmDecisions(probability, np.nan_to_num(probability, nan=0.0) >= threshold, threshold, trained)
        return decisions, prob_h

    def _track(self, frame: Frame, found: HumanSizeClusters, prob_h: np.ndarray,
               floor_from_sensor: np.ndarray) -> tuple[ClusterAssociation, Tracks]:
        """The UKF tracker follows every human-size cluster; the people among its tracks are reported."""
        clusters, human = found.clusters, found.human
        centers_floor = to_floor_frame(clusters.centers[human].astype(np.float64), floor_from_sensor)
        assoc = self.tracker.update(centers_floor[:, :2], frame.stamp_ns, detection_ids=human, person_prob=prob_h)
        reported = self._reported()
        track_id = np.full(len(clusters), -1, np.int32)
        track_id[human] = assoc.track_id
        gate = np.full(len(clusters), np.nan, np.float32)
        gate[human] = assoc.gate_distance
        on_person = np.isin(track_id, np.array([t.track_id for t in reported], np.int32))
        return ClusterAssociation(track_id, on_person, gate), self._tracks(reported, clusters, floor_from_sensor)

    def _learn(self, frame: Frame, features: np.ndarray) -> LearnerStep:
        """The P-N experts' verdicts on the tracks, and a retraining when a round is due (V)."""
        if self.config.online.learn:
            step = self.learner.update(frame.stamp_ns, features, self.tracker.tracks)
        else:
            step = LearnerStep(int(frame.stamp_ns), (), None, 0, 0)
        if self._seed_round is not None and step.training is None:
            step = replace(step, training=self._seed_round)
            self._seed_round = None
        return step

    def _reported(self) -> list[UkfTrack]:
        """Tracks at most `online.report_max_misses` scans unmatched whose recent clusters the classifier
        calls a person."""
        out = []
        on = self.config.online
        threshold = self.config.svm.person_probability
        live = set()
        for t in self.tracker.tracks:
            live.add(t.track_id)
            if t.misses > on.report_max_misses or t.hits < on.report_min_scans:
                continue
            probs = t.history.person_prob[-REPORT_WINDOW_SCANS:]
            probs = probs[np.isfinite(probs)]
            mean = float(probs.mean()) if probs.size else math.nan
            if on.report_latch and t.track_id in self._confirmed:
                if not (mean < on.report_release_probability):
                    out.append(t)
                    continue
                self._confirmed.discard(t.track_id)
            if mean >= threshold:
                out.append(t)
                self._confirmed.add(t.track_id)
        self._confirmed &= live
        self._last_box = {k: v for k, v in self._last_box.items() if k in live}
        return out

    def _tracks(self, tracks: list[UkfTrack], clusters: Clusters, floor_from_sensor: np.ndarray) -> Tracks:
        if not tracks:
            return Tracks.empty()
        det = np.array([int(t.history.detection_id[-1]) for t in tracks])
        matched = det >= 0
        box = np.zeros((len(tracks), 3))
        if matched.any():
            box[matched, :2] = clusters.extents_m[det[matched], :2]
            box[matched, 2] = to_floor_frame(clusters.maxs[det[matched]].astype(np.float64), floor_from_sensor)[:, 2]
        for i, t in enumerate(tracks):  # a coasting track (online.report_max_misses) keeps its last box
            if matched[i]:
                self._last_box[t.track_id] = box[i].copy()
            else:
                box[i] = self._last_box.get(t.track_id, (0.5, 0.5, 1.7))
        ext, top = box[:, :2], box[:, 2]
        return tracks_in_sensor_frame(
            floor_from_sensor, ids=np.array([t.track_id for t in tracks], np.int32),
            centers_floor=np.array([[*t.xy_m, h / 2] for t, h in zip(tracks, top)]),
            sizes=np.column_stack([np.maximum(ext[:, 0], 0.2), np.maximum(ext[:, 1], 0.2), top]).astype(np.float32),
            velocities=np.array([t.velocity_mps for t in tracks], np.float32),
            misses=np.array([t.misses for t in tracks], np.int32),
            scores=np.array([np.nanmean(t.history.person_prob[-REPORT_WINDOW_SCANS:]) for t in tracks], np.float32),
            trails_floor_xy=[np.column_stack([r["x"], r["y"]]) for r in (t.history.rows[-50:] for t in tracks)])

    # -- what a run keeps ---------------------------------------------------------------------

    def save_model(self, path: str | Path) -> None:
        """Save the classifier as learned so far (samples included: it can go on learning)."""
        self.classifier.save(path)

    def save(self, out_dir: Path) -> list[Path]:
        path = Path(out_dir) / MODEL_FILE
        self.save_model(path)
        return [path]

    def summary(self) -> dict[str, Any]:
        """The online learning history of the run, for summary.json (`svm_learning`)."""
        learner = self.learner
        decisions = learner.history.decisions
        return {"svm_learning": {
            "trainings": [asdict(r) for r in learner.history.trainings],
            "samples": len(learner.bank),
            "positives": learner.bank.count(1), "negatives": learner.bank.count(0),
            "p_expert_decisions": sum(d.expert == "p_expert" for d in decisions),
            "n_expert_decisions": sum(d.expert == "n_expert" for d in decisions),
            "classifier": {"trained": self.classifier.trained, "layout": self.classifier.layout,
                           "c": self.classifier.c_used, "gamma": self.classifier.gamma_used},
        }}
