"""Multi-person tracker of the voting method (paper 3.4), with its classification feedback.

Lifecycle: a track is born tentative from a confident person classification (the strict shape
model agreed), confirmed after `confirm_hits` consecutive such scans, and deleted after `max_misses` scans without a match
(a tentative track dies at its first miss: the paper's "three consecutive scans"). Prediction is
constant velocity (filterpy), dt from the stamps. Association is global nearest neighbour
(Hungarian, scipy) inside a gate of `gate_m` around each prediction, widening by
`gate_growth_m_per_miss` per missed scan -- it never shrinks with the covariance.

Identity (issue 15): the cost of pairing a track and an object is the distance from the
prediction plus what tells people apart (DeepSORT's motion-plus-appearance cost, with the
appearance of a point cloud): each track learns a running mean and variance of its objects'
`APPEARANCE` features from the scans where it was alone, and each feature adds
`weight x |z|` metres, z its difference from the track's mean in standard deviations (capped).
The gate stays on distance alone. Every chosen pair's terms come back on the `Association`
record, so a viewer can show why it was made.

The interaction that fixes classification errors (paper Fig. 7): a confirmed track also takes
an object the vote called background when that object is still human-compatible (crouching,
jumping, partly hidden) and lies inside its gate; such objects come back marked
`kept_by_track`. Unconfirmed people never reach the output.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from rrtrack.tracking import motion
from rrtrack.types import Boxes

if TYPE_CHECKING:
    from rrtrack.tracking.evidence import Detections, OcclusionScene

#: The appearance features a track learns, the columns of `Detections.appearance`
#: (`tracking.evidence.appearance` says how each is measured).
APPEARANCE = ("height", "width", "density", "intensity")


@dataclass(frozen=True, slots=True)
class TrackerParams:
    confirm_hits: int = 3
    max_misses: int = 20
    gate_m: float = 0.5
    gate_growth_m_per_miss: float = 0.05
    max_gate_m: float = 1.5
    accel_std_mps2: float = 2.0
    measurement_std_m: float = 0.08
    position_std_m: float = 0.15
    velocity_std_mps: float = 1.0
    report_coast_frames: int = 3
    # A track pays this much (metres of distance) for taking a background-voted object it may
    # keep (`Detections.rescuable`) instead of a person: beside a trolley or a chair, a track
    # takes the thing only when no person is near (sim non_person_motion OS1-32 seed 1: a track
    # left its person for the trolley, 77 false reports).
    rescue_cost_m: float = 0.3
    # No track is born on a fragment: a person object within `fragment_gap_m` (footprint to
    # footprint) of one a confirmed track took this scan, with under `fragment_share` of its
    # visible area (`evidence.appearance`'s density) -- close to the sensor a swinging arm is cut
    # off the body (sim case 4 OS1-32, 600 s: a track born on an arm at 2 m later took another
    # person's identity, IDF1 0.65). Off where the density is unknown (detections from boxes
    # alone, as KITTI's); 0 switches it off.
    fragment_gap_m: float = 0.15
    fragment_share: float = 0.3
    new_track_min_distance_m: float = 0.45
    trail_length: int = 50
    # A track born without evidence of motion -- while the background was being learned, or on
    # pixels whose background is unknown -- is reported (and protects its pixels from
    # adaptation) only once it has moved this far, or has looked like an upright adult for
    # `upright_release_frames` scans (only if born while the background was being learned, or
    # later where a person stood while it was learned: `Detections.there_from_start`): until
    # then it may be furniture that looks like a person.
    static_release_m: float = 1.0
    upright_release_frames: int = 10
    # ... or has been seen moving (points in front of what its pixels saw a moment before)
    # steadily: a decaying count (x motion_decay per scan, +1 when moving) reaching
    # `motion_release_score` -- a person jumping or turning on the spot moves without
    # travelling, while furniture flickers into "motion" only now and then.
    motion_decay: float = 0.8
    motion_release_score: float = 2.5
    # Occlusion (the shade idea applied to tracks): a confirmed track whose position is hidden
    # behind a nearer object is kept for up to `max_occluded_misses` scans instead of
    # `max_misses`, and may be picked up again by a confident person anywhere within
    # `gate_m + occluded_speed_mps * time hidden` of where it was last seen (capped), so a
    # person who walks behind a cabinet comes out with the same id.
    max_occluded_misses: int = 100
    # A hidden track may still be reported at its prediction for this many scans. Off: measured
    # on the simulated cases, predictions behind occluders stray more than 0.5 m often enough
    # to cost more false alarms than the misses they save (case 2 F1 0.969 -> 0.925 at 10).
    report_hidden_frames: int = 0
    occluded_speed_mps: float = 1.2
    max_occluded_gate_m: float = 4.0
    # Appearance in the pairing cost (module docstring): metres of distance one standard
    # deviation of difference costs, per feature (APPEARANCE order), and the smallest standard
    # deviation each is judged with (a track seen a few times has a variance near 0; below this
    # the sensor's own spread would count as a difference). 0 switches a term off.
    # Measured (simulated case4/case6/side_by_side, seeds 0 and 2, both sensors, with the
    # last-seen reacquisition on): all four at 0 -> 11 id switches; all four at 0.05 -> 0. The
    # four were not yet measured one by one (0.05 each is a first, untuned value).
    height_weight_m: float = 0.05
    width_weight_m: float = 0.05
    density_weight_m: float = 0.05
    intensity_weight_m: float = 0.05
    height_min_std_m: float = 0.05
    width_min_std_m: float = 0.08
    density_min_std: float = 0.2
    intensity_min_std: float = 0.1
    # |z| is capped here: one odd scan (a beam missing the head, an arm out) costs at most this.
    appearance_max_z: float = 3.0
    # A feature counts once the track has learned it from this many scans; the running mean and
    # variance then forget at this rate per scan (about the last 1/rate scans), so a slow change
    # (a person turning, walking away) is followed.
    appearance_min_scans: int = 3
    appearance_forget: float = 0.05

    @property
    def appearance_weights(self) -> np.ndarray:
        return np.array([self.height_weight_m, self.width_weight_m, self.density_weight_m, self.intensity_weight_m])

    @property
    def appearance_min_stds(self) -> np.ndarray:
        return np.array([self.height_min_std_m, self.width_min_std_m, self.density_min_std, self.intensity_min_std])


@dataclass(slots=True, eq=False)
class Appearance:
    """Running mean and variance of one track's appearance features (`APPEARANCE` order).

    Attributes:
        mean, var: float64 (K,) NaN / 0 where nothing was learned yet.
        count: int (K,) scans each feature was learned from.
    """

    mean: np.ndarray = field(default_factory=lambda: np.full(len(APPEARANCE), np.nan))
    var: np.ndarray = field(default_factory=lambda: np.zeros(len(APPEARANCE)))
    count: np.ndarray = field(default_factory=lambda: np.zeros(len(APPEARANCE), np.int64))

    def learn(self, features: np.ndarray, *, forget: float) -> None:
        """Fold one scan's features (NaN: not measured) into the mean and variance (Welford's
        update with weight max(1/n, forget): a plain mean at first, then an exponential one)."""
        ok = np.isfinite(features)
        self.count[ok] += 1
        a = np.maximum(1.0 / self.count[ok], forget)
        first = self.count[ok] == 1
        d = np.where(first, 0.0, features[ok] - np.nan_to_num(self.mean[ok]))
        self.mean[ok] = np.where(first, features[ok], self.mean[ok] + a * d)
        self.var[ok] = np.where(first, 0.0, (1.0 - a) * (self.var[ok] + a * d * d))

    def z(self, features: np.ndarray, params: TrackerParams) -> np.ndarray:
        """float64 (C, K) |difference| of each object's features from this track, in standard
        deviations, capped; 0 where either side does not know the feature yet."""
        std = np.sqrt(self.var + params.appearance_min_stds**2)
        known = self.count >= params.appearance_min_scans
        z = np.abs(features - self.mean[None, :]) / std[None, :]
        z = np.where(known[None, :] & np.isfinite(z), z, 0.0)
        return np.minimum(z, params.appearance_max_z)


@dataclass(slots=True, eq=False)
class Track:
    """One tracked person. Positions are floor-frame metres."""

    track_id: int
    kf: KalmanFilter
    born_ns: int
    last_ns: int
    size_m: np.ndarray
    confirmed: bool = False
    streak: int = 1
    hits: int = 1
    misses: int = 0
    age: int = 1
    born_learning: bool = False
    upright_may_release: bool = False
    upright_streak: int = 0
    motion_score: float = 0.0
    occluded: bool = False
    hidden_misses: int = 0
    last_seen_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    origin_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    max_travel_m: float = 0.0
    trail: list[tuple[float, float]] = field(default_factory=list)
    looks: Appearance = field(default_factory=Appearance)

    @property
    def xy(self) -> np.ndarray:
        return self.kf.x[:2].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.kf.x[2:4].copy()


@dataclass(frozen=True, slots=True, eq=False)
class Association:
    """Result of one update, per object of the frame (M rows).

    Why a pair was made: the pairing cost and its terms, in metres (module docstring), NaN for
    an object no track took (a newborn track's object too). A track picked up again after being
    hidden measures its distance from where it was last seen.

    Attributes:
        track_id: int32 (M,) track the object was assigned to, -1 for none.
        kept_by_track: bool (M,) a background-voted object a confirmed track kept as a person.
        person: bool (M,) the final person decision after the tracker's correction.
        cost_m: float32 (M,) the pair's total cost: the sum of the terms below.
        distance_m: float32 (M,) distance from the track's prediction.
        height_m, width_m, density_m, intensity_m: float32 (M,) the appearance terms
            (weight x |z|, `TrackerParams`); 0 for a feature the track has not learned yet.
        contested: bool (M,) the object lay inside the gates of two or more tracks.
    """

    track_id: np.ndarray
    kept_by_track: np.ndarray
    person: np.ndarray
    cost_m: np.ndarray | None = None
    distance_m: np.ndarray | None = None
    height_m: np.ndarray | None = None
    width_m: np.ndarray | None = None
    density_m: np.ndarray | None = None
    intensity_m: np.ndarray | None = None
    contested: np.ndarray | None = None


class Tracker:
    """Global-nearest-neighbour tracker with track-confirmed classification correction."""

    def __init__(self, params: TrackerParams) -> None:
        self.params = params
        self.tracks: list[Track] = []
        self._next_id = 1
        self._last_ns: int | None = None

    def reset(self) -> None:
        self.tracks = []
        self._next_id = 1
        self._last_ns = None

    def gate_of(self, track: Track) -> float:
        """The track's gate: it grows while the track misses, except for one still on probation
        (`Track.born_learning`: it may be furniture, and a grown gate lets it jump onto another
        thing and count the jump as travel -- sim following VLP-16 seed 2: a thing by the wall
        jumped 0.9 m onto a chair and was then reported for 60 scans)."""
        p = self.params
        if track.born_learning:
            return p.gate_m
        return min(p.max_gate_m, p.gate_m + p.gate_growth_m_per_miss * track.misses)

    def set_occluded(self, flags: dict[int, bool]) -> None:
        """Mark which tracks are hidden behind a nearer object this scan (by track id)."""
        for t in self.tracks:
            t.occluded = bool(flags.get(t.track_id, False))

    def predict(self, stamp_ns: int) -> Boxes:
        """Advance every track to `stamp_ns`; returns each track's gate as a box (predicted ROI)."""
        if self._last_ns is not None:
            dt = (stamp_ns - self._last_ns) * 1e-9
            for t in self.tracks:
                motion.predict(t.kf, dt, accel_std_mps2=self.params.accel_std_mps2)
        self._last_ns = stamp_ns
        if not self.tracks:
            return Boxes.empty()
        centers = np.array([[*t.xy, t.size_m[2] / 2] for t in self.tracks], np.float32)
        sizes = np.array([[2 * self.gate_of(t) + t.size_m[0], 2 * self.gate_of(t) + t.size_m[1],
                           t.size_m[2] + 0.4] for t in self.tracks], np.float32)
        return Boxes(centers, sizes)

    def update(
        self, detections: Detections, stamp_ns: int, *, learning: bool = False, scene: OcclusionScene | None = None,
    ) -> Association:
        """Associate this frame's objects with the (already predicted) tracks.

        Args:
            detections: the scan's objects with the evidence the tracker weighs
                (`tracking.evidence`): positions, sizes, person votes, rescue, upright, motion,
                appearance.
            stamp_ns: the scan's time.
            learning: the background is still being learned (tracks born now start
                unreleased, as do tracks born from objects that `needs_motion`).
            scene: the scan to ray-trace occlusion in: the confirmed tracks left unmatched are
                checked for being hidden behind something nearer, and only those.
        """
        p = self.params
        centers_xy, sizes_m, person, rescuable = detections.centers_xy, detections.sizes_m, detections.person, detections.rescuable
        looks = detections.appearance
        assert looks is not None
        m = centers_xy.shape[0]
        strong = detections.strong & person
        upright, moving, needs_motion = detections.upright, detections.moving, detections.needs_motion
        from_start = detections.there_from_start
        track_of = np.full(m, -1, np.int32)
        kept = np.zeros(m, bool)
        taken = np.zeros(m, bool)
        terms = np.full((m, 1 + len(APPEARANCE)), np.nan)  # distance, then the appearance terms
        matched: set[int] = set()
        # Which objects lie in which visible track's gate: an object in two gates is contested,
        # and a track learns its appearance only from an object that is its alone.
        visible = [t for t in self.tracks if t.hidden_misses == 0]
        in_gate = self._in_gates(visible, centers_xy)
        contested = in_gate.sum(axis=0) >= 2
        alone = {t.track_id: in_gate[k].sum() == 1 for k, t in enumerate(visible)}

        def assign(tracks: list[Track], candidates: np.ndarray) -> None:
            idx = np.flatnonzero(candidates & ~taken)
            if not tracks or idx.size == 0:
                return
            pred = np.array([t.xy for t in tracks])
            dist = np.linalg.norm(pred[:, None, :] - centers_xy[None, idx, :], axis=2)
            gates = np.array([self.gate_of(t) for t in tracks])
            pair = self._pair_terms(tracks, dist, looks[idx])
            big = 1e6
            rescue = np.where(person[idx], 0.0, p.rescue_cost_m)
            cost = np.where(dist <= gates[:, None], pair.sum(axis=2) + rescue[None, :], big)
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols):
                if cost[r, c] >= big:
                    continue
                obj = idx[c]
                t = tracks[r]
                t.kf.update(centers_xy[obj])
                t.max_travel_m = max(t.max_travel_m, float(np.linalg.norm(t.kf.x[:2] - t.origin_xy)))
                t.size_m = 0.7 * t.size_m + 0.3 * np.asarray(sizes_m[obj], np.float64)
                if alone.get(t.track_id, False) and not contested[obj]:
                    t.looks.learn(looks[obj], forget=p.appearance_forget)
                t.last_ns = stamp_ns
                t.hits += 1
                t.streak = t.streak + 1 if person[obj] else t.streak
                t.motion_score = p.motion_decay * t.motion_score + float(moving[obj])
                t.upright_streak += int(upright[obj])  # a count, not a run: the visible top flickers by a beam
                t.misses = 0
                t.hidden_misses = 0
                t.last_seen_xy = np.asarray(centers_xy[obj], np.float64).copy()
                track_of[obj] = t.track_id
                kept[obj] = not person[obj]
                taken[obj] = True
                terms[obj] = pair[r, c]
                matched.add(t.track_id)

        confirmed = [t for t in self.tracks if t.confirmed and t.hidden_misses == 0]
        hidden = [t for t in self.tracks if t.confirmed and t.hidden_misses > 0]
        tentative = [t for t in self.tracks if not t.confirmed]
        assign(confirmed, person | rescuable)
        # A track that missed is looked for again where it was last seen, like a hidden one: a
        # person who turned or stopped is no longer where constant velocity put them. Only a
        # released person seen in most of its scans: a track still on probation (it may be
        # furniture) or a thing seen now and then must not live on by taking what lies near
        # (measured on the real Jaemin seq A: 59 false reports of a 1.2 m object without this
        # rule, F1 0.743 against 0.969; the simulated switches it removes stay removed).
        lost = [t for t in confirmed if t.misses > 0 and t.track_id not in matched and not t.born_learning
                and t.hits >= 0.8 * t.age]
        self._reacquire(hidden + lost, centers_xy, looks, strong & ~taken, stamp_ns, track_of, taken, terms, matched)
        assign(tentative, strong)
        # Lifecycle.
        unmatched = [t for t in self.tracks if t.confirmed and t.track_id not in matched]
        if scene is not None and unmatched:
            self.set_occluded(scene.hidden(unmatched))
        survivors = []
        for t in self.tracks:
            t.age += 1
            if t.track_id not in matched:
                t.misses += 1
                t.streak = 0
                # Hidden from the scan it was lost behind something nearer; it stays hidden (its
                # path there is unknown) until it is picked up again or times out.
                if t.confirmed and (t.occluded or t.hidden_misses > 0) and t.misses <= p.max_occluded_misses:
                    t.hidden_misses += 1  # gone behind something: kept, not reported
                    t.kf.x[2:4] *= 0.8  # it may stop or turn where it cannot be seen
                elif not t.confirmed or t.misses > p.max_misses:
                    continue
            elif not t.confirmed and t.streak >= p.confirm_hits:
                t.confirmed = True
            t.trail.append((float(t.kf.x[0]), float(t.kf.x[1])))
            del t.trail[: -p.trail_length]
            survivors.append(t)
        self.tracks = survivors
        # Births: person objects nobody took, not on top of an existing track, not a fragment.
        confirmed_ids = [t.track_id for t in self.tracks if t.confirmed]
        held = np.flatnonzero(taken & np.isin(track_of, confirmed_ids))
        for obj in np.flatnonzero(strong & ~taken):
            if any(np.linalg.norm(t.xy - centers_xy[obj]) < p.new_track_min_distance_m for t in self.tracks if t.hidden_misses == 0):
                continue
            if p.fragment_gap_m > 0 and held.size and self._fragment_of(obj, held, centers_xy, sizes_m, looks[:, 2]):
                continue
            kf = motion.constant_velocity_filter(centers_xy[obj], position_std_m=p.position_std_m,
                                                 velocity_std_mps=p.velocity_std_mps, measurement_std_m=p.measurement_std_m)
            t = Track(self._next_id, kf, stamp_ns, stamp_ns, np.asarray(sizes_m[obj], np.float64),
                      last_seen_xy=np.asarray(centers_xy[obj], np.float64).copy(),
                      born_learning=bool(learning or needs_motion[obj]), upright_may_release=bool(learning or from_start[obj]),
                      upright_streak=int(upright[obj]), motion_score=float(moving[obj]), origin_xy=np.asarray(centers_xy[obj], np.float64).copy())
            if not contested[obj]:
                t.looks.learn(looks[obj], forget=p.appearance_forget)
            t.trail.append((float(centers_xy[obj][0]), float(centers_xy[obj][1])))
            t.confirmed = p.confirm_hits <= 1
            self._next_id += 1
            self.tracks.append(t)
            track_of[obj] = t.track_id
        f32 = terms.astype(np.float32)
        return Association(track_of, kept, person | kept, cost_m=f32.sum(axis=1), distance_m=f32[:, 0],
                           height_m=f32[:, 1], width_m=f32[:, 2], density_m=f32[:, 3], intensity_m=f32[:, 4],
                           contested=contested)

    def _fragment_of(self, obj: int, held: np.ndarray, centers_xy: np.ndarray, sizes_m: np.ndarray,
                     density: np.ndarray) -> bool:
        """Object `obj` lies beside one of the `held` objects with a small share of its area."""
        p = self.params
        half = 0.5 * (sizes_m[obj, :2][None, :] + sizes_m[held, :2])
        gap = np.max(np.abs(centers_xy[held] - centers_xy[obj][None, :]) - half, axis=1)
        small = density[obj] <= density[held] + np.log(p.fragment_share)
        return bool(np.any((gap <= p.fragment_gap_m) & small))

    def _in_gates(self, tracks: list[Track], centers_xy: np.ndarray) -> np.ndarray:
        """bool (T, M): object j lies inside track i's gate around its prediction."""
        if not tracks or centers_xy.shape[0] == 0:
            return np.zeros((len(tracks), centers_xy.shape[0]), bool)
        pred = np.array([t.xy for t in tracks])
        gates = np.array([self.gate_of(t) for t in tracks])
        return np.linalg.norm(pred[:, None, :] - centers_xy[None, :, :], axis=2) <= gates[:, None]

    def _pair_terms(self, tracks: list[Track], dist_m: np.ndarray, looks: np.ndarray) -> np.ndarray:
        """float64 (T, C, 1 + K) the cost terms of pairing each track with each object: the
        distance, then weight x |z| for every appearance feature (`Appearance.z`)."""
        w = self.params.appearance_weights
        z = np.stack([t.looks.z(looks, self.params) for t in tracks]) if tracks else np.zeros((0, *looks.shape))
        return np.concatenate([dist_m[:, :, None], z * w[None, None, :]], axis=2)

    def people(self) -> list[Track]:
        """Confirmed tracks that are people: born moving, or moved since, or clearly upright adults."""
        p = self.params
        for t in self.tracks:
            # Travel counts only for a track seen in most of its scans: a static thing seen now and
            # then lets the gate grow and the track jump, which is not motion.
            moved = t.max_travel_m >= p.static_release_m and t.hits >= 0.8 * t.age
            # Standing still as an upright adult releases only a track that was there from the
            # start (a person present while the background was learned: born while learning, or
            # later on the pixels such a person covered). One born later on other unknown
            # background must move: the unknown pixels will fill in if it is furniture.
            upright = t.upright_may_release and t.upright_streak >= p.upright_release_frames
            seen_moving = t.motion_score >= p.motion_release_score
            if t.born_learning and (moved or upright or seen_moving):
                t.born_learning = False  # released for good
        return [t for t in self.tracks if t.confirmed and not t.born_learning]

    def reported(self) -> list[Track]:
        """People to output this frame: matched, coasting for a few scans, or briefly hidden."""
        p = self.params
        return [t for t in self.people()
                if (t.hidden_misses == 0 and t.misses <= p.report_coast_frames)
                or (0 < t.hidden_misses <= p.report_hidden_frames)]

    def _reacquire(self, hidden: list[Track], centers_xy: np.ndarray, looks: np.ndarray, candidates: np.ndarray,
                   stamp_ns: int, track_of: np.ndarray, taken: np.ndarray, terms: np.ndarray, matched: set[int]) -> None:
        """Hidden tracks take confident people near where they were last seen (cheapest first:
        distance from there plus appearance)."""
        p = self.params
        visible = [t for t in self.tracks if t.confirmed and t.hidden_misses == 0 and t.misses == 0]
        # A person right next to a visible track is that track's business, not a hidden one's.
        near_visible = np.array([any(np.linalg.norm(v.xy - centers_xy[i]) < p.new_track_min_distance_m for v in visible)
                                 for i in range(centers_xy.shape[0])], bool) if visible else np.zeros(centers_xy.shape[0], bool)
        idx = np.flatnonzero(candidates & ~near_visible)
        if not hidden or idx.size == 0:
            return
        last = np.array([t.last_seen_xy for t in hidden])
        hidden_s = np.array([(stamp_ns - t.last_ns) * 1e-9 for t in hidden])
        gates = np.minimum(p.max_occluded_gate_m, p.gate_m + p.occluded_speed_mps * hidden_s)
        dist = np.linalg.norm(last[:, None, :] - centers_xy[None, idx, :], axis=2)
        pair = self._pair_terms(hidden, dist, looks[idx])
        cost = np.where(dist <= gates[:, None], pair.sum(axis=2), 1e6)
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols):
            if cost[r, c] >= 1e6:
                continue
            t, obj = hidden[r], idx[c]
            # Restart the filter where the person reappeared (the hidden path is unknown).
            t.kf.x[:] = [centers_xy[obj][0], centers_xy[obj][1], 0.0, 0.0]
            t.kf.P = np.diag([p.position_std_m**2] * 2 + [p.velocity_std_mps**2] * 2)
            t.last_ns, t.last_seen_xy = stamp_ns, np.asarray(centers_xy[obj], np.float64).copy()
            t.hits += 1
            t.misses = t.hidden_misses = 0
            track_of[obj] = t.track_id
            taken[obj] = True
            terms[obj] = pair[r, c]
            matched.add(t.track_id)
