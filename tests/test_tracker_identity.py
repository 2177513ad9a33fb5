"""Identity in the voting tracker (issue 15): appearance in the pairing cost, occlusion, reacquisition, the cost record."""

from __future__ import annotations

import numpy as np

from rrtrack.tracking.evidence import Detections
from rrtrack.tracking.tracker import APPEARANCE, Appearance, Tracker, TrackerParams

DT_NS = 100_000_000


def looks(height_m: float, width_m: float = 0.5, density: float = 6.0, intensity: float = 0.0) -> list[float]:
    return [height_m, width_m, density, intensity]


def step(tr: Tracker, k: int, xy: list[tuple[float, float]], features: list[list[float]] | None = None):  # type: ignore[no-untyped-def]
    n = len(xy)
    stamp = k * DT_NS
    tr.predict(stamp)
    feats = np.array(features, float).reshape(n, len(APPEARANCE)) if features is not None else None
    dets = Detections.of(np.array(xy, float).reshape(-1, 2), np.tile([0.5, 0.4, 1.7], (n, 1)), np.ones(n, bool),
                         appearance=feats)
    return tr.update(dets, stamp)


def test_running_mean_and_variance_follow_the_samples() -> None:
    """Appearance.learn gives the plain mean and variance of the first samples, and NaN features are skipped."""
    a = Appearance()
    samples = np.array([[1.70, 0.50, np.nan, 0.1], [1.80, 0.40, np.nan, 0.3], [1.75, 0.60, np.nan, 0.2]])
    for row in samples:
        a.learn(row, forget=0.0)
    np.testing.assert_allclose(a.mean[[0, 1, 3]], samples[:, [0, 1, 3]].mean(axis=0))
    np.testing.assert_allclose(a.var[[0, 1, 3]], samples[:, [0, 1, 3]].var(axis=0), atol=1e-12)
    assert a.count.tolist() == [3, 3, 0, 3] and np.isnan(a.mean[2])


def test_two_tracks_never_share_one_object() -> None:
    """Two confirmed tracks side by side, then one object between them: one track takes it, the other misses."""
    tr = Tracker(TrackerParams())
    for k in range(4):
        step(tr, k, [(2.0 + 0.1 * k, 0.0), (2.0 + 0.1 * k, 0.5)])
    assoc = step(tr, 4, [(2.4, 0.25)])
    assert assoc.track_id.tolist() in ([1], [2])
    assert sorted(t.misses for t in tr.tracks) == [0, 1]


def test_appearance_decides_between_two_equally_near_tracks() -> None:
    """A tall and a short person meet; an object halfway between both predictions goes to the track it looks like."""
    tall, short = looks(1.90), looks(1.55)
    for target, expected in ((tall, 1), (short, 2)):
        tr = Tracker(TrackerParams())
        for k in range(6):
            step(tr, k, [(2.0, 0.0), (2.0, 0.6)], [tall, short])
        assoc = step(tr, 6, [(2.0, 0.3)], [target])
        assert assoc.track_id.tolist() == [expected]
        assert assoc.height_m[0] < 0.01  # its own height: no appearance cost
    tr = Tracker(TrackerParams(height_weight_m=0.0))
    for k in range(6):
        step(tr, k, [(2.0, 0.0), (2.0, 0.6)], [tall, short])
    assert step(tr, 6, [(2.0, 0.3)], [short]).track_id.tolist() == [1]  # distance alone: a tie, the first track wins


def test_the_cost_terms_of_each_pair_are_on_the_record() -> None:
    """Association carries each chosen pair's distance, appearance terms and their sum; NaN for a newborn's object."""
    p = TrackerParams()
    tr = Tracker(p)
    for k in range(5):
        step(tr, k, [(2.0 + 0.1 * k, 0.0)], [looks(1.80)])
    assoc = step(tr, 5, [(2.5, 0.0), (5.0, 2.0)], [looks(1.70), looks(1.70)])
    assert assoc.track_id[0] == 1
    parts = np.array([assoc.distance_m[0], assoc.height_m[0], assoc.width_m[0], assoc.density_m[0], assoc.intensity_m[0]])
    np.testing.assert_allclose(parts.sum(), assoc.cost_m[0], rtol=1e-6)
    np.testing.assert_allclose(assoc.height_m[0], p.height_weight_m * 0.10 / p.height_min_std_m, rtol=1e-3)
    assert assoc.distance_m[0] < 0.05 and assoc.width_m[0] == 0.0
    assert np.isnan(assoc.cost_m[1]) and assoc.track_id[1] > 1  # a new track, not a pairing


def test_hidden_person_coasts_and_is_picked_up_where_they_come_out() -> None:
    """A walker passes behind a nearer standing person: the hidden track never takes the visible person's object,
    1 m behind, is not reported while hidden, and takes the walker back with the same id where they come out."""
    tr = Tracker(TrackerParams())
    stand, walker = looks(1.60), looks(1.85)
    for k in range(5):
        step(tr, k, [(2.0, 0.0), (3.0, -0.5 + 0.1 * k)], [stand, walker])
    assert [t.track_id for t in tr.reported()] == [1, 2]
    tr.set_occluded({2: True})  # the ray-traced occlusion test would say so (no points here)
    for k in range(5, 15):
        assoc = step(tr, k, [(2.0, 0.0)], [stand])
        assert assoc.track_id.tolist() == [1]
        assert [t.track_id for t in tr.reported()] == [1]
        tr.set_occluded({})
    assoc = step(tr, 15, [(2.0, 0.0), (3.0, 0.6)], [stand, walker])
    assert assoc.track_id.tolist() == [1, 2]


def test_a_person_who_turns_back_keeps_their_id() -> None:
    """A walker at 1.5 m/s turns back unseen (two scans missing): constant velocity overshoots out of the gate;
    the track that missed is looked for where it was last seen and keeps its id (no track is born on the person)."""
    tr = Tracker(TrackerParams())
    for k in range(8):
        step(tr, k, [(2.0 + 0.15 * k, 0.0)])
    step(tr, 8, [])
    step(tr, 9, [])
    for k in range(10, 16):
        assoc = step(tr, k, [(3.05 - 0.15 * (k - 7), 0.0)])
        assert assoc.track_id.tolist() == [1]
