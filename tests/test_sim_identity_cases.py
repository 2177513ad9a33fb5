"""The identity and still-person cases of the simulator: who is in them, how they move, their ground truth."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rrtrack.sim.cases import CASES, EIGHT_LANES_Y, SIX_LANES_Y, build_case
from rrtrack.sim.groundtruth import read_truth_csv
from rrtrack.sim.people import SEATED
from rrtrack.sim.record import truth_csv_path, write_recording
from rrtrack.sim.scene import Scenario
from rrtrack.sim.sensors import os1_32, sensor_by_name, vlp_16

#: case -> (people, ids of those who never move)
NEW_CASES = {
    "crossing": (2, ()),
    "following": (2, ()),
    "group_of_three": (3, ()),
    "overtaking": (2, ()),
    "standing_still": (1, (1,)),
    "sitting_still": (1, (1,)),
    "crowd_of_eight": (8, (7, 8)),
    "standing_in_crowd": (9, (1,)),
    "sitting_in_crowd": (9, (1,)),
}
SEATED_IDS = {"sitting_still": (1,), "sitting_in_crowd": (1,)}


def _track(sc: Scenario) -> tuple[np.ndarray, list[list[object]]]:
    """float (T, P, 3) x, y, heading of every person at every frame time, and their poses."""
    times = np.arange(sc.frame_count) / sc.sensor.rate_hz
    states = [[p.state_at(float(t)) for p in sc.people] for t in times]
    xyh = np.array([[[s.place.x_m, s.place.y_m, s.place.heading_rad] for s in row] for row in states])
    return xyh, [[s.pose for s in row] for row in states]


def _min_pair_distance(xy: np.ndarray) -> float:
    n = xy.shape[1]
    return min(float(np.linalg.norm(xy[:, i] - xy[:, j], axis=1).min()) for i in range(n) for j in range(i + 1, n))


@pytest.mark.parametrize("sensor", ["os1-32", "vlp-16"])
@pytest.mark.parametrize("name", list(NEW_CASES))
def test_case_has_its_people_inside_the_room(name: str, sensor: str) -> None:
    """Registered, builds for both sensors with the people it should have, all inside the room, never walking into
    each other (centres 0.5 m apart at least), nobody still unless meant to be."""
    assert name in CASES
    sc = build_case(name, sensor_by_name(sensor, 1.2), seed=0)
    people, still = NEW_CASES[name]
    assert len(sc.people) == people and sorted(p.track_id for p in sc.people) == list(range(1, people + 1))
    assert sc.duration_s == CASES[name].default_duration_s == 30.0 and sc.frame_count == 300
    xyh, _ = _track(sc)
    xy = xyh[..., :2]
    r = sc.room
    assert xy[..., 0].min() > r.x_min_m + 0.3 and xy[..., 0].max() < r.x_max_m - 0.3
    assert xy[..., 1].min() > r.y_min_m + 0.3 and xy[..., 1].max() < r.y_max_m - 0.3
    assert np.hypot(xy[..., 0], xy[..., 1]).min() > 0.9  # nobody walks into the sensor
    if people > 1:
        assert _min_pair_distance(xy) >= 0.5
    path = np.linalg.norm(np.diff(xy, axis=0), axis=2).sum(axis=0)
    for k, p in enumerate(sc.people):
        if p.track_id in still:
            assert path[k] == 0.0
        else:
            assert path[k] > 12.0, (p.track_id, path[k])  # walking most of the 30 s


@pytest.mark.parametrize("name", ["standing_still", "sitting_still", "crowd_of_eight", "standing_in_crowd", "sitting_in_crowd"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_still_people_never_move(name: str, seed: int) -> None:
    """Placement, heading and posture of a still person are the same from the first scan to the last (and a
    minute past the default length); sitters sit, standers stand."""
    sc = build_case(name, os1_32(), seed=seed, duration_s=60.0)
    xyh, poses = _track(sc)
    for k, p in enumerate(sc.people):
        if p.track_id not in NEW_CASES[name][1]:
            continue
        assert np.all(xyh[:, k] == xyh[0, k])
        assert all(row[k] == poses[0][k] for row in poses)
        if p.track_id in SEATED_IDS.get(name, ()):
            assert poses[0][k] == SEATED
            assert {p.state_at(t).action for t in (0.0, 30.0, 59.9)} == {"sit"}
        else:
            assert {p.state_at(t).action for t in (0.0, 30.0, 59.9)} == {"stand"}


def test_sitter_sits_on_a_chair_at_a_desk() -> None:
    """sitting_still: a chair under the person, facing a desk less than a metre ahead; the body is seat-high."""
    for seed in range(3):
        sc = build_case("sitting_still", vlp_16(), seed=seed)
        p = sc.people[0]
        chairs = [f for f in sc.furniture if f.kind == "chair"]
        assert len(chairs) == 1
        seat = chairs[0].boxes[0].centre_m
        assert math.dist(seat[:2], (p.start.x_m, p.start.y_m)) < 1e-9
        ahead = np.array([p.start.x_m, p.start.y_m]) + 0.8 * np.array([math.cos(p.start.heading_rad), math.sin(p.start.heading_rad)])
        desks = [f for f in sc.furniture if f.name.startswith("desk")]
        assert min(math.dist(ahead, d.boxes[0].centre_m[:2]) for d in desks) < 0.5
        parts = p.parts_at(0.0)
        height = parts.aabb_max[2] - parts.aabb_min[2]
        assert 0.65 * p.body.height_m < height < 0.8 * p.body.height_m  # seated: about 3/4 of the stature


@pytest.mark.parametrize(("name", "lanes"), [("crowd_of_eight", SIX_LANES_Y), ("standing_in_crowd", EIGHT_LANES_Y),
                                             ("sitting_in_crowd", EIGHT_LANES_Y)])
def test_crowd_walks_in_lanes(name: str, lanes: tuple[float, ...]) -> None:
    """Walkers keep to their lanes along the hall (1.2 m apart, a 1.8 m middle gap around someone still), up and
    down over 4 m or more; the still person is in the middle gap."""
    assert np.allclose(np.diff(lanes)[np.abs(np.diff(lanes)) < 1.5], 1.2)
    sc = build_case(name, vlp_16(), seed=1)
    xyh, _ = _track(sc)
    walkers = [k for k, p in enumerate(sc.people) if p.track_id not in NEW_CASES[name][1]]
    assert len(walkers) == len(lanes)
    ys = sorted(float(np.median(xyh[:, k, 1])) for k in walkers)
    assert np.allclose(ys, lanes, atol=0.2)
    for k in walkers:
        assert np.ptp(xyh[:, k, 1]) < 0.3 and np.ptp(xyh[:, k, 0]) > 4.0
    if name != "crowd_of_eight":
        assert abs(xyh[0, 0, 1]) < 0.2


def test_crossing_paths_cross_close_but_apart() -> None:
    """The two paths cross; the people come within 1.2 m of each other on every pass but never closer than 0.5 m."""
    for seed in range(3):
        sc = build_case("crossing", os1_32(), seed=seed)
        xy = _track(sc)[0][..., :2]
        a, b = xy[:, 0], xy[:, 1]
        # the segments between each path's two ends intersect
        (p, q), (r, s) = (a.min(axis=0), a.max(axis=0)), (b.min(axis=0), b.max(axis=0))
        assert p[0] < s[0] and r[0] < q[0]
        d = np.linalg.norm(a - b, axis=1)
        close = d < 1.2
        passes = int(np.sum(close[1:] & ~close[:-1]))
        assert passes >= 4 and d.min() >= 0.5, (seed, passes, d.min())


def test_following_keeps_the_gap() -> None:
    """One behind the other at the same pace: same speed, 0.65..1.55 m apart once walking (less at corners)."""
    for seed in range(3):
        sc = build_case("following", vlp_16(), seed=seed)
        xy = _track(sc)[0][..., :2]
        d = np.linalg.norm(xy[:, 0] - xy[:, 1], axis=1)[20:]
        assert 0.65 <= d.min() and d.max() <= 1.55, (seed, d.min(), d.max())
        speed = np.linalg.norm(np.diff(xy, axis=0), axis=2)[20:] * sc.sensor.rate_hz
        assert abs(np.median(speed[:, 0]) - np.median(speed[:, 1])) < 0.02


def test_group_of_three_stays_together() -> None:
    for seed in range(3):
        sc = build_case("group_of_three", os1_32(), seed=seed)
        xy = _track(sc)[0][..., :2]
        for i, j in ((0, 1), (1, 2), (0, 2)):
            d = np.linalg.norm(xy[:, i] - xy[:, j], axis=1)
            assert 0.5 <= d.min() and d.max() <= 1.7, (seed, i, j)


def test_overtaking_happens_on_every_leg() -> None:
    """The fast walker passes the slow one going the same way at least three times in the 30 s."""
    for seed in range(3):
        sc = build_case("overtaking", vlp_16(), seed=seed)
        xy = _track(sc)[0][..., :2]
        lane = np.array([math.cos(sc.people[0].start.heading_rad), math.sin(sc.people[0].start.heading_rad)])
        s = xy @ lane  # (T, 2) position along the lane
        v = np.gradient(s, axis=0)
        ahead = np.sign(s[:, 1] - s[:, 0])
        moving_same_way = (np.abs(v) > 0.05).all(axis=1) & (np.sign(v[:, 0]) == np.sign(v[:, 1]))
        overtakes = int(np.sum((ahead[1:] != ahead[:-1]) & moving_same_way[1:]))
        assert overtakes >= 3, (seed, overtakes)


def test_seeds_vary_the_cases() -> None:
    for name in NEW_CASES:
        a = build_case(name, vlp_16(), seed=0).describe()["people"]
        b = build_case(name, vlp_16(), seed=1).describe()["people"]
        assert a != b and build_case(name, vlp_16(), seed=0).describe()["people"] == a


@pytest.mark.parametrize(("name", "sensor"), [("standing_still", "vlp-16"), ("sitting_still", "os1-32"),
                                              ("crowd_of_eight", "vlp-16"), ("sitting_in_crowd", "os1-32")])
def test_ground_truth_has_still_people_from_frame_0(tmp_path: Path, name: str, sensor: str) -> None:
    """The recording's ground truth lists every person in every frame from frame 0; a still person's box never moves
    and the sensor sees them (visible points well above the optional threshold of 10)."""
    path = tmp_path / f"{name}.mcap"
    sc = build_case(name, sensor_by_name(sensor, 1.2), seed=0, duration_s=0.5)
    write_recording(sc, path)
    rows = read_truth_csv(truth_csv_path(path))
    assert {r["frame"] for r in rows} == set(range(5))
    for f in range(5):
        assert sorted(r["track_id"] for r in rows if r["frame"] == f) == list(range(1, len(sc.people) + 1))
    for pid in NEW_CASES[name][1]:
        mine = [r for r in rows if r["track_id"] == pid]
        assert mine[0]["frame"] == 0
        assert all(r["visible_points"] >= 30 for r in mine), [r["visible_points"] for r in mine]
        for key in ("x", "y", "z", "length", "width", "height"):
            assert {r[key] for r in mine} == {mine[0][key]}
