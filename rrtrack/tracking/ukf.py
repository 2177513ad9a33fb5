"""Multi-target UKF tracker of the online-SVM method (Yan, Duckett, Bellotto, IROS 2017, IV.B).

Every cluster is tracked, not only those the classifier calls human: the trajectories are what
the P-N experts (`rrtrack.tracking.experts`) judge, and the tracker is "independent from and
completely unaffected by the classification performance" (paper III). Whether a track is
reported as a person is a separate decision: `UkfTracker.people` looks at the running mean of
the person probabilities of the clusters a track was matched to.

One filterpy `UnscentedKalmanFilter` per target. Prediction is the paper's 2D constant-velocity
model (eq. 6) with white acceleration noise, dt from the stamps; the observation is the
paper's polar model (eq. 7), bearing and range of the cluster centroid on the ground plane
from the sensor at the origin. Association is the reference's nearest neighbour (LCAS
`bayestracking`, `MultiTracker::dataAssociation` / `AssociationMatrix::computeNN`): every
(detection, track) pair inside the Mahalanobis gate is scored by s^T S^-1 s + ln|S| (S the
UKF's innovation covariance) and the cheapest pairs are taken greedily.

Lifecycle (in the external repository LCAS/online_learning: `bayestracking` `createTracks`, `pruneTracks` and `flobot_tracking.h`):
- birth: detections no track took start or extend a candidate sequence; a detection extends
  a candidate when it arrives no more than `birth_max_gap_s` after the candidate's last one
  and lies inside the gate of it (covariance 2R). A candidate of `birth_observations`
  observations becomes a track, started at its last observation with the velocity between its
  first and last. Every track is therefore confirmed from birth; candidates are the tentative
  stage (`UkfTracker.candidates`).
- death: a track is dropped as soon as sigma_x^2 + sigma_y^2 > `max_position_variance_m2`
  (the reference's `std_limit` 1.0 m, squared). There is no miss counter: misses only let the
  covariance grow, so a well-observed slow target coasts longer than a fast uncertain one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from rrtrack.errors import ConfigError

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class UkfParams:
    """Tracker parameters; defaults are the published code's (LCAS/online_learning).

    Attributes:
        accel_std_mps2: white acceleration noise of the constant-velocity model
            (`cv_noise_params` 1.4 in LCAS/online_learning's `object3d_detector_ol.yaml`).
        bearing_std_rad: bearing noise of the polar observation. The shipped config is
            Cartesian with 0.1 m per axis; 0.03 rad is that 0.1 m across the line of sight at
            3.3 m, a middle range indoors (0.03 m at 1 m, 0.3 m at 10 m -- the paper's reason
            for the polar model is that resolution falls with range).
        range_std_m: range noise of the polar observation (the shipped 0.1 m).
        mahalanobis_gate: gate on the Mahalanobis *distance* sqrt(s^T S^-1 s), not on its
            square. `AssociationMatrix::mahalanobis` returns the square root and
            `AssociationMatrix::gate(2)` is 3.035 = sqrt(9.21), 9.21 being the chi-square 99 %
            quantile for 2 degrees of freedom; so the squared distance is gated at 9.21.
        birth_observations: observations a candidate needs to become a track (`seq_size` 4).
        birth_max_gap_s: largest gap between consecutive observations of a candidate
            (`seq_time` 0.3 s).
        max_position_variance_m2: a track is dropped when sigma_x^2 + sigma_y^2 exceeds this
            (`std_limit` 1.0 m, squared in `isLost`).
        init_position_std_m: initial position std of a new track (0.5 m, the reference's polar
            `initialize`).
        init_velocity_std_mps: initial velocity std of a new track (1.5 m/s, same source).
        sigma_alpha, sigma_beta, sigma_kappa: Van der Merwe sigma points. alpha 1 and
            kappa = 3 - n = -1 give Julier's original points, as Bayes++'s unscented scheme
            (behind `bayestracking`) uses; beta 2 keeps every covariance weight positive, so
            the predicted covariances stay positive definite.
        max_history_frames: frames of history a track keeps (its running totals cover the
            whole track regardless); bounds memory for objects tracked for hours.
    """

    accel_std_mps2: float = 1.4
    bearing_std_rad: float = 0.03
    range_std_m: float = 0.1
    mahalanobis_gate: float = 3.035
    birth_observations: int = 4
    birth_max_gap_s: float = 0.3
    max_position_variance_m2: float = 1.0
    init_position_std_m: float = 0.5
    init_velocity_std_mps: float = 1.5
    sigma_alpha: float = 1.0
    sigma_beta: float = 2.0
    sigma_kappa: float = -1.0
    max_history_frames: int = 3000

    def __post_init__(self) -> None:
        positive = ("accel_std_mps2", "bearing_std_rad", "range_std_m", "mahalanobis_gate",
                    "birth_max_gap_s", "max_position_variance_m2", "init_position_std_m",
                    "init_velocity_std_mps", "sigma_alpha")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"ukf.{name}", f"must be > 0, got {getattr(self, name)}")
        if self.birth_observations < 1:
            raise ConfigError("ukf.birth_observations", f"must be >= 1, got {self.birth_observations}")
        if self.max_history_frames < 1:
            raise ConfigError("ukf.max_history_frames", f"must be >= 1, got {self.max_history_frames}")


_HISTORY_DTYPE = np.dtype([
    ("stamp_ns", np.int64),
    ("x", np.float64), ("y", np.float64),
    ("vx", np.float64), ("vy", np.float64),
    ("variance", np.float64),
    ("detection_index", np.int32),
    ("detection_id", np.int64),
    ("person_prob", np.float64),
])


class TrackHistory:
    """Per-frame record of one track, oldest first, plus running totals over its whole life.

    One row per tracker update the track lived through (matched or coasting): the stamp, the
    filter's posterior position (m) and velocity (m/s), sigma_x^2 + sigma_y^2 (m^2), the index
    of the detection it was matched to in that update's input (-1 when it coasted), the
    caller's id for that detection (-1), and the person probability given for it (NaN when
    coasting or not given). Only the last `max_frames` rows are kept; `path_m_total`,
    `speed_sum_mps`, `variance_sum_m2` and `frames_total` cover every row ever appended.
    """

    def __init__(self, max_frames: int = 3000) -> None:
        self.max_frames = int(max_frames)
        self._buf = np.zeros(min(64, 2 * self.max_frames), _HISTORY_DTYPE)
        self._start = 0
        self._n = 0
        self.frames_total = 0
        self.first_stamp_ns: int | None = None
        self.path_m_total = 0.0
        self.speed_sum_mps = 0.0
        self.variance_sum_m2 = 0.0

    def append(self, stamp_ns: int, xy_m: np.ndarray, velocity_mps: np.ndarray, variance_m2: float, *,
               detection_index: int = -1, detection_id: int = -1, person_prob: float = math.nan) -> None:
        """Add one frame (stamps must not go backwards)."""
        if self._n == self._buf.size:
            if self._buf.size < 2 * self.max_frames:  # grow
                grown = np.zeros(min(2 * self._buf.size, 2 * self.max_frames), _HISTORY_DTYPE)
                grown[: self._n - self._start] = self._buf[self._start: self._n]
                self._n -= self._start
                self._start = 0
                self._buf = grown
            else:  # full at twice the limit: keep the newest max_frames - 1 (amortised O(1))
                keep = self._buf[self._n - (self.max_frames - 1): self._n].copy()
                self._buf[: keep.size] = keep
                self._start, self._n = 0, keep.size
        if self._n > self._start:
            last = self._buf[self._n - 1]
            self.path_m_total += math.hypot(float(xy_m[0]) - last["x"], float(xy_m[1]) - last["y"])
        else:
            self.first_stamp_ns = int(stamp_ns) if self.first_stamp_ns is None else self.first_stamp_ns
        self._buf[self._n] = (int(stamp_ns), float(xy_m[0]), float(xy_m[1]), float(velocity_mps[0]),
                              float(velocity_mps[1]), float(variance_m2), int(detection_index),
                              int(detection_id), float(person_prob))
        self._n += 1
        self.frames_total += 1
        self.speed_sum_mps += math.hypot(float(velocity_mps[0]), float(velocity_mps[1]))
        self.variance_sum_m2 += float(variance_m2)

    def __len__(self) -> int:
        return min(self._n - self._start, self.max_frames)

    @property
    def rows(self) -> np.ndarray:
        """Structured view of the kept rows (fields as in the class docstring); do not modify."""
        return self._buf[self._n - len(self): self._n]

    @property
    def stamp_ns(self) -> np.ndarray:
        """int64 (T,) stamps."""
        return self.rows["stamp_ns"]

    @property
    def xy_m(self) -> np.ndarray:
        """float64 (T, 2) posterior positions."""
        r = self.rows
        return np.stack([r["x"], r["y"]], axis=1)

    @property
    def velocity_mps(self) -> np.ndarray:
        """float64 (T, 2) posterior velocities."""
        r = self.rows
        return np.stack([r["vx"], r["vy"]], axis=1)

    @property
    def variance_m2(self) -> np.ndarray:
        """float64 (T,) sigma_x^2 + sigma_y^2."""
        return self.rows["variance"]

    @property
    def detection_index(self) -> np.ndarray:
        """int32 (T,) matched detection per frame, -1 when coasting."""
        return self.rows["detection_index"]

    @property
    def detection_id(self) -> np.ndarray:
        """int64 (T,) caller's id of the matched detection, -1 when coasting."""
        return self.rows["detection_id"]

    @property
    def person_prob(self) -> np.ndarray:
        """float64 (T,) person probability of the matched detection, NaN when unknown."""
        return self.rows["person_prob"]


@dataclass(slots=True, eq=False)
class UkfTrack:
    """One tracked cluster.

    Attributes:
        track_id: unique per tracker (until `reset`), from 1.
        ukf: its filter; state x = [x, vx, y, vy] (see `UkfTracker._new_filter`).
        born_ns: stamp of the update that created it.
        last_matched_ns: stamp of its last matched detection.
        history: per-frame record from its birth frame (the earlier candidate observations are
            in `birth_detections`, as the reference's trajectories start at the track too).
        birth_detections: (stamp_ns, detection_index, detection_id) of the candidate's
            observations before the birth frame.
        hits: matched detections including the candidate's.
        misses: consecutive updates without a match.
    """

    track_id: int
    ukf: UnscentedKalmanFilter
    born_ns: int
    last_matched_ns: int
    history: TrackHistory
    birth_detections: tuple[tuple[int, int, int], ...] = ()
    hits: int = 0
    misses: int = 0
    _prob_sum: float = 0.0
    _prob_count: int = 0

    @property
    def xy_m(self) -> np.ndarray:
        """float64 (2,) position estimate."""
        return np.array([self.ukf.x[0], self.ukf.x[2]])

    @property
    def velocity_mps(self) -> np.ndarray:
        """float64 (2,) velocity estimate."""
        return np.array([self.ukf.x[1], self.ukf.x[3]])

    @property
    def position_cov_m2(self) -> np.ndarray:
        """float64 (2, 2) covariance of (x, y)."""
        return self.ukf.P[np.ix_([0, 2], [0, 2])].copy()

    @property
    def position_variance_m2(self) -> float:
        """sigma_x^2 + sigma_y^2, the quantity the death rule and the N-expert look at."""
        return float(self.ukf.P[0, 0] + self.ukf.P[2, 2])

    @property
    def person_prob(self) -> float:
        """Running mean of the person probabilities given for its matched detections (NaN if none)."""
        return self._prob_sum / self._prob_count if self._prob_count else math.nan

    def _add_prob(self, prob: float) -> None:
        if not math.isnan(prob):
            self._prob_sum += prob
            self._prob_count += 1


@dataclass(slots=True, eq=False)
class BirthCandidate:
    """A run of unmatched observations that may become a track.

    Attributes:
        stamps_ns, xy_m, z: per observation its stamp, position (m) and polar observation
            (bearing rad, range m).
        detection_index, detection_id, person_prob: per observation, as given to `update`.
    """

    stamps_ns: list[int] = field(default_factory=list)
    xy_m: list[np.ndarray] = field(default_factory=list)
    z: list[np.ndarray] = field(default_factory=list)
    detection_index: list[int] = field(default_factory=list)
    detection_id: list[int] = field(default_factory=list)
    person_prob: list[float] = field(default_factory=list)

    def add(self, stamp_ns: int, xy: np.ndarray, z: np.ndarray, index: int, det_id: int, prob: float) -> None:
        self.stamps_ns.append(int(stamp_ns))
        self.xy_m.append(np.asarray(xy, np.float64).copy())
        self.z.append(np.asarray(z, np.float64).copy())
        self.detection_index.append(int(index))
        self.detection_id.append(int(det_id))
        self.person_prob.append(float(prob))

    def __len__(self) -> int:
        return len(self.stamps_ns)


@dataclass(frozen=True, slots=True, eq=False)
class UkfAssociation:
    """What one `UkfTracker.update` did with each of its M detections.

    Attributes:
        track_id: int32 (M,) track the detection updated or created, -1 for none.
        born: bool (M,) the detection completed a candidate and started a new track.
        candidate: bool (M,) the detection started or extended a birth candidate (not yet a track).
        gate_distance: float64 (M,) Mahalanobis distance to the track it updated, NaN otherwise.
        ended_track_ids: ids of the tracks dropped in this update (variance too large).
    """

    track_id: np.ndarray
    born: np.ndarray
    candidate: np.ndarray
    gate_distance: np.ndarray
    ended_track_ids: tuple[int, ...] = ()

    def __len__(self) -> int:
        return int(self.track_id.shape[0])


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(angle_rad) + math.pi) % _TWO_PI - math.pi


def to_polar(xy_m: np.ndarray) -> np.ndarray:
    """float64 (M, 2) [bearing rad, range m] of ground-plane positions (M, 2), sensor at the origin."""
    xy = np.asarray(xy_m, np.float64).reshape(-1, 2)
    return np.stack([np.arctan2(xy[:, 1], xy[:, 0]), np.hypot(xy[:, 0], xy[:, 1])], axis=1)


def _upper_cholesky(a: np.ndarray) -> np.ndarray:
    # filterpy takes the rows of the upper factor (scipy's convention); numpy's is faster.
    return np.linalg.cholesky(a).T


def _fx(x: np.ndarray, dt: float) -> np.ndarray:
    # Paper eq. 6, state [x, vx, y, vy].
    return np.array([x[0] + dt * x[1], x[1], x[2] + dt * x[3], x[3]])


def _hx(x: np.ndarray) -> np.ndarray:
    # Paper eq. 7: bearing, range of the centroid's projection on the (x, y) plane.
    return np.array([math.atan2(x[2], x[0]), math.hypot(x[0], x[2])])


def _residual_z(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.subtract(a, b)
    d[0] = (d[0] + math.pi) % _TWO_PI - math.pi
    return d


def _z_mean(sigmas: np.ndarray, weights: np.ndarray) -> np.ndarray:
    # Weighted mean of bearings taken relative to the central sigma point, so points on both
    # sides of +-pi average to ~pi, not ~0. Exact for the linear weights (also the negative
    # central weight of Julier's points), unlike the sin/cos mean.
    ref = sigmas[0, 0]
    bearing = ref + float(np.dot(weights, (sigmas[:, 0] - ref + math.pi) % _TWO_PI - math.pi))
    return np.array([(bearing + math.pi) % _TWO_PI - math.pi, float(np.dot(weights, sigmas[:, 1]))])


def _polar_unscented_transform(sigmas: np.ndarray, Wm: np.ndarray, Wc: np.ndarray, noise_cov: np.ndarray,
                               mean_fn: object = None, residual_fn: object = None) -> tuple[np.ndarray, np.ndarray]:
    """filterpy's unscented transform for the polar observation, vectorised (same result)."""
    zp = _z_mean(sigmas, Wm)
    res = sigmas - zp
    res[:, 0] = (res[:, 0] + math.pi) % _TWO_PI - math.pi
    return zp, (res.T * Wc) @ res + noise_cov


@dataclass(frozen=True, slots=True, eq=False)
class ClusterAssociation:
    """What the UKF tracker did with each cluster of one scan.

    Attributes:
        track_id: int32 (C,) the track the cluster updated or started, -1 for none (not human
            size, outside every gate, or a birth candidate).
        person: bool (C,) the cluster is on a track reported as a person this scan.
        gate_distance: float32 (C,) Mahalanobis distance to the track it updated, NaN otherwise.
    """

    track_id: np.ndarray
    person: np.ndarray
    gate_distance: np.ndarray

    def __len__(self) -> int:
        return int(self.track_id.shape[0])


class _PolarUKF(UnscentedKalmanFilter):
    """filterpy's UKF with the state/observation cross covariance vectorised (same result)."""

    def cross_variance(self, x: np.ndarray, z: np.ndarray, sigmas_f: np.ndarray, sigmas_h: np.ndarray) -> np.ndarray:
        dz = sigmas_h - z
        dz[:, 0] = (dz[:, 0] + math.pi) % _TWO_PI - math.pi
        return ((sigmas_f - x).T * self.Wc) @ dz


class UkfTracker:
    """UKF + nearest-neighbour multi-target tracker on the ground plane (sensor frame).

    Args:
        params: see `UkfParams`.

    Attributes:
        tracks: live tracks, oldest first.
        candidates: birth candidates (tentative, not tracks yet).
        ended: tracks dropped by the last `update`, for whoever judges whole trajectories.
    """

    def __init__(self, params: UkfParams | None = None) -> None:
        self.params = params if params is not None else UkfParams()
        p = self.params
        self._R = np.diag([p.bearing_std_rad**2, p.range_std_m**2])
        self._points = MerweScaledSigmaPoints(4, alpha=p.sigma_alpha, beta=p.sigma_beta, kappa=p.sigma_kappa,
                                              sqrt_method=_upper_cholesky)
        self.reset()

    def reset(self) -> None:
        """Forget every track and candidate; ids start again at 1."""
        self.tracks: list[UkfTrack] = []
        self.candidates: list[BirthCandidate] = []
        self.ended: list[UkfTrack] = []
        self._next_id = 1
        self._last_ns: int | None = None

    def people(self, threshold: float = 0.5) -> list[UkfTrack]:
        """Tracks whose mean person probability over their matched clusters is >= threshold.

        0.5 is the online detector's `human_probability`.
        """
        return [t for t in self.tracks if t._prob_count and t.person_prob >= threshold]

    def update(
        self,
        detections_xy: np.ndarray,
        stamp_ns: int,
        *,
        detection_ids: np.ndarray | None = None,
        person_prob: np.ndarray | None = None,
    ) -> UkfAssociation:
        """Predict every track to `stamp_ns`, associate, update, drop lost tracks, start new ones.

        Args:
            detections_xy: float (M, 2) cluster centroids on the ground plane, sensor frame, m.
            stamp_ns: the scan's stamp; dt to the previous update comes from it. Equal stamps
                skip the prediction; an earlier stamp is an error.
            detection_ids: int (M,) the caller's ids for the detections (stored in the track
                histories); defaults to the row index.
            person_prob: float (M,) the classifier's person probability per detection (NaN for
                unknown); kept per track as a running mean and in its history.

        Returns:
            which detection went to which track (see `UkfAssociation`).

        Raises:
            ValueError: on wrong shapes or a stamp earlier than the previous one.
        """
        p = self.params
        xy = np.asarray(detections_xy, np.float64)
        if xy.size == 0:
            xy = xy.reshape(0, 2)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"detections_xy: shape {xy.shape}, expected (M, 2)")
        m = xy.shape[0]
        ids = np.arange(m, dtype=np.int64) if detection_ids is None else np.asarray(detection_ids, np.int64)
        probs = np.full(m, np.nan) if person_prob is None else np.asarray(person_prob, np.float64)
        if ids.shape != (m,) or probs.shape != (m,):
            raise ValueError(f"detection_ids {ids.shape} / person_prob {probs.shape}: expected ({m},)")
        stamp_ns = int(stamp_ns)
        if self._last_ns is not None:
            if stamp_ns < self._last_ns:
                raise ValueError(f"stamp_ns {stamp_ns} is earlier than the previous update's {self._last_ns}")
            dt_s = (stamp_ns - self._last_ns) * 1e-9
            # White acceleration noise, G q G^T with G = [dt^2/2, dt] per axis (bayestracking
            # CVModel); order_by_dim=True matches the [x, vx, y, vy] layout. One dt per scan.
            q = Q_discrete_white_noise(dim=2, dt=dt_s, var=p.accel_std_mps2**2, block_size=2) if dt_s > 0 else None
            for t in self.tracks:
                if q is not None:
                    t.ukf.Q = q
                    t.ukf.predict(dt=dt_s)
                    t.ukf.P = 0.5 * (t.ukf.P + t.ukf.P.T)
                else:  # same stamp again: update() must see sigma points of the current state
                    t.ukf.sigmas_f = self._points.sigma_points(t.ukf.x, t.ukf.P)
        self._last_ns = stamp_ns

        z = to_polar(xy)
        track_of = np.full(m, -1, np.int32)
        gate_distance = np.full(m, np.nan)
        born = np.zeros(m, bool)
        in_candidate = np.zeros(m, bool)

        # Nearest neighbour inside the gate, cheapest s'S^-1 s + ln|S| first (bayestracking NN).
        pairs: list[tuple[float, int, int, float]] = []
        gate2 = p.mahalanobis_gate**2
        for ti, t in enumerate(self.tracks):
            if m == 0:
                break
            zp, S = self._predicted_observation(t.ukf)
            s_inv = np.linalg.inv(S)
            res = z - zp
            res[:, 0] = wrap_angle(res[:, 0])
            d2 = np.einsum("mi,ij,mj->m", res, s_inv, res)
            log_det = math.log(np.linalg.det(S))
            for mi in np.flatnonzero(d2 <= gate2):
                pairs.append((float(d2[mi]) + log_det, ti, int(mi), math.sqrt(float(d2[mi]))))
        pairs.sort()
        matched: dict[int, int] = {}
        taken = np.zeros(m, bool)
        for _, ti, mi, dist in pairs:
            if ti in matched or taken[mi]:
                continue
            matched[ti] = mi
            taken[mi] = True
            gate_distance[mi] = dist

        survivors: list[UkfTrack] = []
        self.ended = []
        for ti, t in enumerate(self.tracks):
            mi = matched.get(ti, -1)
            if mi >= 0:
                t.ukf.update(z[mi], UT=_polar_unscented_transform)
                t.ukf.P = 0.5 * (t.ukf.P + t.ukf.P.T)
                t.hits += 1
                t.misses = 0
                t.last_matched_ns = stamp_ns
                t._add_prob(float(probs[mi]))
                track_of[mi] = t.track_id
            else:
                t.misses += 1
            if t.position_variance_m2 > p.max_position_variance_m2:
                self.ended.append(t)
                if mi >= 0:
                    track_of[mi] = -1
                continue
            t.history.append(stamp_ns, t.xy_m, t.velocity_mps, t.position_variance_m2,
                             detection_index=mi, detection_id=int(ids[mi]) if mi >= 0 else -1,
                             person_prob=float(probs[mi]) if mi >= 0 else math.nan)
            survivors.append(t)
        self.tracks = survivors

        self._births(np.flatnonzero(~taken), xy, z, ids, probs, stamp_ns, track_of, born, in_candidate)
        return UkfAssociation(track_of, born, in_candidate, gate_distance, tuple(t.track_id for t in self.ended))

    # -- internals ---------------------------------------------------------------------------

    def _predicted_observation(self, ukf: UnscentedKalmanFilter) -> tuple[np.ndarray, np.ndarray]:
        """Predicted polar observation and innovation covariance S, as `ukf.update` computes them."""
        sig = ukf.sigmas_f
        sigmas_h = np.stack([np.arctan2(sig[:, 2], sig[:, 0]), np.hypot(sig[:, 0], sig[:, 2])], axis=1)
        return _polar_unscented_transform(sigmas_h, ukf.Wm, ukf.Wc, self._R)

    def _new_filter(self, xy: np.ndarray, velocity: np.ndarray) -> UnscentedKalmanFilter:
        """A filter at `xy` (m) moving at `velocity` (m/s).

        State layout: x = [x, vx, y, vy] (m, m/s, m, m/s), sensor frame, as the paper's eq. 6 and
        the reference's `MultiTracker<FilterType, 4>`. Observation z = [bearing, range]
        (rad, m), eq. 7, with R = diag(bearing_std^2, range_std^2). Q is rebuilt from the
        actual dt at every prediction (`update`). The bearing is wrapped in the residual
        (`residual_z`) and averaged around the central sigma point (`z_mean_fn`); `update`
        passes the same transform vectorised (`_polar_unscented_transform`).
        """
        p = self.params
        ukf = _PolarUKF(dim_x=4, dim_z=2, dt=0.1, hx=_hx, fx=_fx, points=self._points,
                        z_mean_fn=_z_mean, residual_z=_residual_z)
        ukf.x = np.array([xy[0], velocity[0], xy[1], velocity[1]], np.float64)
        ukf.P = np.diag([p.init_position_std_m**2, p.init_velocity_std_mps**2] * 2)
        ukf.R = self._R.copy()
        # update() reads the sigma points of the last prediction: a new filter starts from its
        # own, so a track born this scan can be associated next scan even if dt is 0.
        ukf.sigmas_f = self._points.sigma_points(ukf.x, ukf.P)
        return ukf

    def _births(self, free: np.ndarray, xy: np.ndarray, z: np.ndarray, ids: np.ndarray, probs: np.ndarray,
                stamp_ns: int, track_of: np.ndarray, born: np.ndarray, in_candidate: np.ndarray) -> None:
        """Extend candidates with the free detections (nearest first), start tracks from full ones."""
        p = self.params
        gap_ns = p.birth_max_gap_s * 1e9
        self.candidates = [c for c in self.candidates if stamp_ns - c.stamps_ns[-1] <= gap_ns]
        # Observation-to-observation gate with covariance R + R (bayestracking createTracks).
        two_r_inv = np.linalg.inv(2.0 * self._R)
        gate2 = p.mahalanobis_gate**2
        pairs: list[tuple[float, int, int]] = []
        for ci, c in enumerate(self.candidates):
            if c.stamps_ns[-1] == stamp_ns:
                continue
            res = z[free] - c.z[-1]
            res[:, 0] = wrap_angle(res[:, 0])
            d2 = np.einsum("mi,ij,mj->m", res, two_r_inv, res)
            pairs.extend((float(d2[k]), ci, int(free[k])) for k in np.flatnonzero(d2 <= gate2))
        pairs.sort()
        used_c: set[int] = set()
        used_d: set[int] = set()
        for _, ci, mi in pairs:
            if ci in used_c or mi in used_d:
                continue
            used_c.add(ci)
            used_d.add(mi)
            self.candidates[ci].add(stamp_ns, xy[mi], z[mi], mi, int(ids[mi]), float(probs[mi]))
            in_candidate[mi] = True
        for mi in free:
            if int(mi) not in used_d:
                c = BirthCandidate()
                c.add(stamp_ns, xy[mi], z[mi], int(mi), int(ids[mi]), float(probs[mi]))
                self.candidates.append(c)
                in_candidate[mi] = True
        still: list[BirthCandidate] = []
        for c in self.candidates:
            if len(c) < p.birth_observations:
                still.append(c)
                continue
            dt_s = (c.stamps_ns[-1] - c.stamps_ns[0]) * 1e-9
            velocity = (c.xy_m[-1] - c.xy_m[0]) / dt_s if dt_s > 0 else np.zeros(2)
            t = UkfTrack(self._next_id, self._new_filter(c.xy_m[-1], velocity), stamp_ns, stamp_ns,
                         TrackHistory(p.max_history_frames),
                         birth_detections=tuple(zip(c.stamps_ns[:-1], c.detection_index[:-1], c.detection_id[:-1])),
                         hits=len(c))
            self._next_id += 1
            for prob in c.person_prob:
                t._add_prob(prob)
            mi = c.detection_index[-1]
            t.history.append(stamp_ns, t.xy_m, t.velocity_mps, t.position_variance_m2, detection_index=mi,
                             detection_id=c.detection_id[-1], person_prob=c.person_prob[-1])
            self.tracks.append(t)
            track_of[mi] = t.track_id
            born[mi] = True
            in_candidate[mi] = False
        self.candidates = still
