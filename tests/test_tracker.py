"""The tracker's lifecycle rules (voting paper 3.4) on scripted detections."""

from __future__ import annotations

import numpy as np

from rrtrack.tracking.evidence import Detections
from rrtrack.tracking.tracker import Tracker, TrackerParams

DT_NS = 100_000_000
SIZE = np.array([[0.5, 0.4, 1.7]])


def step(tr: Tracker, k: int, xy: list[tuple[float, float]], *, person: list[bool] | None = None,
         rescuable: list[bool] | None = None, strong: list[bool] | None = None, learning: bool = False,
         upright: bool = False, needs_motion: bool = False, there_from_start: bool = False):  # type: ignore[no-untyped-def]
    n = len(xy)
    stamp = k * DT_NS
    tr.predict(stamp)
    centers = np.array(xy, float).reshape(-1, 2)
    person_ = np.array(person if person is not None else [True] * n, bool)
    dets = Detections.of(centers, np.repeat(SIZE, n, axis=0), person_,
                         np.array(rescuable if rescuable is not None else [False] * n, bool),
                         strong=None if strong is None else np.array(strong, bool), upright=np.full(n, upright),
                         needs_motion=np.full(n, needs_motion), there_from_start=np.full(n, there_from_start))
    return tr.update(dets, stamp, learning=learning)


def reported_ids(tr: Tracker) -> list[int]:
    return [t.track_id for t in tr.reported()]


def test_confirmed_after_three_consecutive_person_scans() -> None:
    """Two person scans are not enough; the third consecutive one confirms and reports the track."""
    tr = Tracker(TrackerParams())
    step(tr, 0, [(2.0, 0.0)])
    step(tr, 1, [(2.1, 0.0)])
    assert reported_ids(tr) == []
    step(tr, 2, [(2.2, 0.0)])
    assert reported_ids(tr) == [1]


def test_a_miss_before_confirmation_kills_the_tentative_track() -> None:
    """person, person, miss, person: no track is ever reported from the broken run."""
    tr = Tracker(TrackerParams())
    step(tr, 0, [(2.0, 0.0)])
    step(tr, 1, [(2.1, 0.0)])
    step(tr, 2, [])
    step(tr, 3, [(2.3, 0.0)])
    step(tr, 4, [(2.4, 0.0)])
    assert reported_ids(tr) == []
    assert [t.track_id for t in tr.tracks] == [2]  # a new tentative track, id 2


def test_confirmed_track_dies_after_max_misses() -> None:
    """A confirmed track survives 20 missed scans and is deleted at the 21st; reported only while coasting briefly."""
    p = TrackerParams()
    tr = Tracker(p)
    for k in range(3):
        step(tr, k, [(2.0 + 0.1 * k, 0.0)])
    for k in range(3, 3 + p.max_misses):
        step(tr, k, [])
        assert len(tr.tracks) == 1
        assert (reported_ids(tr) == [1]) == (k - 2 <= p.report_coast_frames)
    step(tr, 3 + p.max_misses, [])
    assert tr.tracks == []


def test_weak_vote_never_starts_a_track() -> None:
    """Objects the strict shape model rejected (strong False) never create or confirm tracks."""
    tr = Tracker(TrackerParams())
    for k in range(6):
        step(tr, k, [(2.0 + 0.1 * k, 0.0)], strong=[False])
    assert tr.tracks == []


def test_confirmed_track_keeps_a_crouching_person() -> None:
    """After confirmation, a background-voted but rescuable object in the gate keeps the track (kept_by_track)."""
    tr = Tracker(TrackerParams())
    for k in range(3):
        step(tr, k, [(2.0, 0.0)])
    for k in range(3, 10):
        assoc = step(tr, k, [(2.0, 0.02)], person=[False], rescuable=[True])
        assert assoc.track_id.tolist() == [1] and assoc.kept_by_track.tolist() == [True] and assoc.person.tolist() == [True]
    assert reported_ids(tr) == [1]
    # ... but not an object outside the gate
    assoc = step(tr, 10, [(3.5, 0.0)], person=[False], rescuable=[True])
    assert assoc.track_id.tolist() == [-1]


def test_two_people_keep_their_ids_through_parallel_walks() -> None:
    """Global nearest neighbour keeps two people 0.6 m apart on their own tracks for 30 scans."""
    tr = Tracker(TrackerParams())
    for k in range(30):
        assoc = step(tr, k, [(1.0 + 0.12 * k, 0.3), (1.0 + 0.12 * k, -0.3)])
        if k >= 2:
            assert assoc.track_id.tolist() == [1, 2]
    v = {t.track_id: t.velocity for t in tr.tracks}
    np.testing.assert_allclose(v[1], [1.2, 0.0], atol=0.05)  # dt from the stamps: 0.12 m per 100 ms


def test_dt_comes_from_the_stamps() -> None:
    """Frames 200 ms apart: the filter's velocity is displacement / 0.2 s, not per frame."""
    tr = Tracker(TrackerParams())
    for k in range(0, 40, 2):
        step(tr, k, [(1.0 + 0.2 * (k // 2), 0.0)])
    np.testing.assert_allclose(tr.tracks[0].velocity, [1.0, 0.0], atol=0.05)


def test_track_born_while_learning_is_reported_only_after_it_moves() -> None:
    """A track born during background learning stays unreported while static, and is released by 1 m of travel."""
    p = TrackerParams()
    tr = Tracker(p)
    for k in range(8):
        step(tr, k, [(2.0, 0.0)], learning=True)
    assert tr.tracks[0].confirmed and reported_ids(tr) == []
    x = 2.0
    for k in range(8, 20):
        x += 0.12
        step(tr, k, [(x, 0.0)])
    assert reported_ids(tr) == [1]


def test_upright_release_needs_a_track_that_was_there_from_the_start() -> None:
    """An upright adult on unknown background is released by standing only if it was there while learning.

    Its tentative track from the learning scans may have died at one miss; a track born after
    them where a person stood then is released like one born while learning.
    """
    p = TrackerParams()
    for from_start, expected in ((True, [1]), (False, [])):
        tr = Tracker(p)
        for k in range(p.upright_release_frames + 2):
            step(tr, k, [(2.0, 0.0)], upright=True, needs_motion=True, there_from_start=from_start)
        assert tr.tracks[0].confirmed and reported_ids(tr) == expected, from_start


def test_hidden_track_is_picked_up_with_the_same_id() -> None:
    """A confirmed track lost behind an occluder keeps its id when the person reappears 2 m away 2 s later."""
    tr = Tracker(TrackerParams())
    for k in range(5):
        step(tr, k, [(2.0, 1.0 - 0.1 * k)])
    for k in range(5, 25):
        tr.set_occluded({1: True})
        step(tr, k, [])
    assert len(tr.tracks) == 1 and reported_ids(tr) == []  # hidden: kept, not reported
    for k in range(25, 28):
        tr.set_occluded({1: False})
        assoc = step(tr, k, [(3.0, -1.0)])
    assert assoc.track_id.tolist() == [1] and reported_ids(tr) == [1]


def test_reset_forgets_everything() -> None:
    """reset() clears tracks and restarts ids at 1."""
    tr = Tracker(TrackerParams())
    for k in range(3):
        step(tr, k, [(2.0, 0.0)])
    tr.reset()
    assert tr.tracks == []
    for k in range(3):
        step(tr, k, [(2.0, 0.0)])
    assert reported_ids(tr) == [1]


def test_a_track_takes_the_person_beside_a_rescuable_thing() -> None:
    """A person 0.25 m from the prediction and a rescuable thing (a trolley) 0.05 m from it: the
    track takes the person; with the rescue cost off it takes the nearer thing."""
    for cost, want in ((TrackerParams().rescue_cost_m, 0), (0.0, 1)):
        tr = Tracker(TrackerParams(rescue_cost_m=cost))
        for k in range(5):
            step(tr, k, [(2.0 + 0.1 * k, 0.0)])
        assoc = step(tr, 5, [(2.5, 0.25), (2.5, 0.05)], person=[True, False], rescuable=[False, True])
        assert assoc.track_id[want] == 1 and assoc.track_id[1 - want] == -1


def test_a_track_on_probation_does_not_grow_its_gate() -> None:
    """A track born while the background is learned (it may be furniture) keeps a 0.5 m gate over its
    misses, so it cannot jump onto a thing 0.9 m away; a released track's gate grows."""
    p = TrackerParams()
    tr = Tracker(p)
    for k in range(6):
        step(tr, k, [(2.0, 0.0)], learning=True)
    (t,) = tr.tracks
    assert t.confirmed and t.born_learning
    for k in range(6, 15):
        step(tr, k, [])
    assert tr.gate_of(t) == p.gate_m
    assoc = step(tr, 15, [(2.9, 0.0)], person=[False], rescuable=[True])
    assert assoc.track_id[0] == -1 and t.max_travel_m < p.static_release_m
    t.born_learning = False
    assert tr.gate_of(t) == min(p.max_gate_m, p.gate_m + p.gate_growth_m_per_miss * t.misses) > p.gate_m


def _step_sized(tr: Tracker, k: int, xy: list[tuple[float, float]], sizes: list[tuple[float, float, float]],
                density: list[float]):  # type: ignore[no-untyped-def]
    stamp = k * DT_NS
    tr.predict(stamp)
    sz = np.array(sizes, float)
    looks = np.full((len(xy), 4), np.nan)
    looks[:, 0], looks[:, 1], looks[:, 2] = sz[:, 2], sz[:, :2].max(axis=1), density
    dets = Detections.of(np.array(xy, float), sz, np.ones(len(xy), bool), appearance=looks)
    return tr.update(dets, stamp, learning=False)


def test_no_track_is_born_on_a_fragment_beside_a_tracked_person() -> None:
    """An arm cut off 0.12 m beside a tracked person, with a fifth of the person's area, never starts
    a track; a second person as visible as the first does, at the same place."""
    person, arm = (0.5, 0.4, 1.7), (0.2, 0.3, 1.0)
    for share, born in ((0.2, False), (1.0, True)):
        tr = Tracker(TrackerParams())
        for k in range(4):
            _step_sized(tr, k, [(2.0, 0.0)], [person], [8.0])
        for k in range(4, 10):
            _step_sized(tr, k, [(2.0, 0.0), (2.0, 0.47)], [person, arm], [8.0, 8.0 + np.log(share)])
        assert [t.track_id for t in tr.tracks if t.confirmed] == ([1, 2] if born else [1])
