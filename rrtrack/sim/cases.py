"""The simulated cases: Table 1 of the voting paper (section 4) and reported failure cases.

Each case is a function of (sensor, seed, duration_s) returning a deterministic `Scenario`.
The seed varies what a real recording would: people's heights, builds and clothes, walking
speeds (0.8..1.5 m/s) and their paths (waypoints jittered by about 15 cm), and the noise.

Rooms follow the paper: cases 1-4 and 6 in an office (here 8 m x 6 m; the paper's was up to
10-12 m x 5-6 m), case 5 in a small room (4 m x 4 m), the sensor 1.2 m above the floor. People
stay within about 1..6 m of the sensor and pass close to it, where the 33.2 degree vertical
field of view chops them (paper, section 2.1).

The identity cases (crossing, following, a group of three, overtaking) and the still-person
cases (standing or sitting still from the first scan to the last, alone or among walkers) are
reported failure modes of trackers, not paper cases; the crowds are in a 12 m x 12 m hall,
walkers going up and down lanes along the hall 1.2 m apart.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from rrtrack.errors import ConfigError
from rrtrack.sim.people import (
    Action,
    Body,
    Jacks,
    Jump,
    PickUp,
    Placement,
    Prop,
    Sit,
    Walk,
    crouch,
    plan,
    sit_still,
    stand,
    stretch,
)
from rrtrack.sim.scene import Door, Furniture, Room, Scenario, Trolley, cabinet, chair, desk
from rrtrack.sim.sensors import LidarModel

Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class CaseSpec:
    """A named case.

    Attributes:
        name: as `rrtrack sim` spells it.
        description: one line.
        default_duration_s: length of the full recording.
        build: (sensor, seed, duration_s) -> Scenario.
    """

    name: str
    description: str
    default_duration_s: float
    build: Callable[[LidarModel, int, float], Scenario]


# -- building blocks ------------------------------------------------------------------------


def office() -> Room:
    """An 8 m x 6 m office, the sensor 2.5 m from one end and centred across."""
    return Room(-2.5, 5.5, -3.0, 3.0, height_m=2.8)


def small_room() -> Room:
    """A 4 m x 4 m rest area, the sensor 1 m from one wall (case 5)."""
    return Room(-1.0, 3.0, -2.0, 2.0, height_m=2.7)


def office_furniture() -> tuple[Furniture, ...]:
    return (
        desk("desk_1", 1.6, 2.6),
        desk("desk_2", 3.4, 2.6),
        desk("desk_3", 2.6, -2.6, math.pi),
        cabinet("cabinet", 5.2, -1.6, (0.5, 1.0, 1.9)),
        cabinet("bookshelf", -2.2, 1.2, (0.5, 1.4, 1.8)),
        cabinet("sideboard", -1.0, -2.75, (1.2, 0.45, 0.9)),
    )


def _jitter(rng: np.random.Generator, points: Sequence[Point], sigma_m: float = 0.15) -> list[Point]:
    return [(float(x + rng.normal(0, sigma_m)), float(y + rng.normal(0, sigma_m))) for x, y in points]


def _loop(points: Sequence[Point], speed_mps: float, duration_s: float) -> tuple[Point, ...]:
    """Waypoints going round `points` often enough to last `duration_s` at `speed_mps`."""
    pts = list(points)
    closed = pts + pts[:1]
    length = sum(math.dist(a, b) for a, b in zip(closed[:-1], closed[1:]))
    laps = max(1, math.ceil((speed_mps * duration_s + 5.0) / max(length, 1e-6)))
    return tuple((pts * laps)[1:] + pts[:1])


def _speed(rng: np.random.Generator, lo: float = 0.8, hi: float = 1.5) -> float:
    return float(rng.uniform(lo, hi))


def _scenario(name: str, description: str, sensor: LidarModel, seed: int, duration_s: float, room: Room, **kw: object) -> Scenario:
    return Scenario(case=name, description=description, sensor=sensor, seed=seed, duration_s=duration_s, room=room, **kw)  # type: ignore[arg-type]


# -- Table 1 --------------------------------------------------------------------------------

CASE1_LOOP: tuple[Point, ...] = ((4.6, -1.8), (4.6, 1.6), (1.8, 1.5), (0.9, 0.3), (1.2, -1.2), (3.0, -1.9))


def case1(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    v = _speed(rng)
    start, *rest = _jitter(rng, CASE1_LOOP)
    person = plan(1, Body.random(rng), start, math.pi / 2, [Walk(_loop([*rest, start], v, duration_s), v)])
    return _scenario("case1", "one person walking around an office, passing 1 m from the sensor", sensor, seed,
                     duration_s, office(), furniture=office_furniture(), people=(person,), highlight_s=2.0)


OCCLUDER = cabinet("occluder", 2.6, 0.0, (0.6, 1.6, 1.9), kind="occluder", refl=0.5)


def case2(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    v = _speed(rng)
    loop = _jitter(rng, ((1.4, 1.9), (4.7, 1.9), (4.4, 0.3), (4.6, -1.9), (1.4, -1.9), (1.7, 0.0)), 0.1)
    person = plan(1, Body.random(rng), loop[0], 0.0, [Walk(_loop(loop[1:] + loop[:1], v, duration_s), v)])
    return _scenario("case2", "one person walking behind a large occluder (1.6 m x 1.9 m cabinet 2.3 m ahead)",
                     sensor, seed, duration_s, office(), furniture=(*office_furniture(), OCCLUDER), people=(person,),
                     highlight_s=4.5)


def _pose_routine(rng: np.random.Generator, spots: Sequence[Point], v: float) -> list[Action]:
    """Walk between spots doing crouch, jump, stretch and pick-and-place at them."""
    acts: list[Action] = []
    moves: list[Callable[[], Action]] = [
        lambda: crouch(float(rng.uniform(2.5, 4.0))),
        lambda: Jump.times(int(rng.integers(2, 4))),
        lambda: stretch(float(rng.uniform(3.5, 5.0))),
        lambda: PickUp.lasting(float(rng.uniform(1.0, 2.0))),
    ]
    for k, spot in enumerate(spots):
        acts.append(Walk((spot,), v))
        acts.append(moves[k % len(moves)]())
        acts.append(stand(float(rng.uniform(0.5, 1.5))))
    return acts


def case3(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    v = _speed(rng, 0.8, 1.2)
    spots = _jitter(rng, [(3.0, 0.8), (3.6, -1.0), (2.2, -0.6), (2.4, 1.3)] * 4, 0.2)
    person = plan(1, Body.random(rng), (4.5, 1.8), math.pi, _pose_routine(rng, spots, v), prop=Prop())
    return _scenario("case3", "one person with extreme poses: crouch, jump, stretch, pick up and put down a box",
                     sensor, seed, duration_s, office(), furniture=office_furniture(), people=(person,),
                     highlight_s=4.2)


CASE4_LOOPS: tuple[tuple[Point, ...], ...] = (
    ((4.7, -1.9), (4.7, 1.8), (1.5, 1.8), (1.5, -1.9)),
    ((1.2, 0.9), (3.2, -1.2), (4.0, 0.6), (2.2, 0.3)),
)


def _walkers(rng: np.random.Generator, loops: Sequence[Sequence[Point]], duration_s: float, *, first_id: int = 1) -> tuple:
    people = []
    for k, loop in enumerate(loops):
        v = _speed(rng)
        pts = _jitter(rng, loop)
        people.append(plan(first_id + k, Body.random(rng), pts[0], 0.0, [Walk(_loop(pts[1:] + pts[:1], v, duration_s), v)]))
    return tuple(people)


def case4(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    return _scenario("case4", "two people walking around an office, crossing paths", sensor, seed, duration_s,
                     office(), furniture=office_furniture(), people=_walkers(rng, CASE4_LOOPS, duration_s), highlight_s=3.0)


def case5(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    room = small_room()
    seat, facing = (2.35, 1.35), -math.pi / 2 - 0.4
    furniture = (
        cabinet("pillar", 1.3, -0.9, (0.45, 0.45, 2.7), kind="occluder", refl=0.55),
        cabinet("vending_machine", 2.65, -1.55, (0.6, 0.8, 1.85)),
        chair("chair", *seat, facing),
        desk("table", 0.8, 1.7, size=(1.2, 0.6)),
    )
    v1 = _speed(rng, 0.8, 1.2)
    loop = _jitter(rng, [(2.5, 0.3), (1.3, 0.9), (0.8, -1.4), (2.0, -1.35)], 0.06)
    walker = plan(1, Body.random(rng), loop[0], math.pi, [Walk(_loop(loop[1:] + loop[:1], v1, duration_s), v1)])
    v2 = _speed(rng, 0.8, 1.1)
    sitter_acts: list[Action] = []
    sit = Sit(seat, facing, hold_s=float(rng.uniform(5.0, 8.0)))
    for _ in range(max(1, math.ceil(duration_s / 20.0))):
        sitter_acts += [Walk(((sit.front().x_m, sit.front().y_m),), v2), sit, Walk(((0.45, 1.0),), v2), crouch(3.0)]
    sitter = plan(2, Body.random(rng), (2.0, 0.8), 1.0, sitter_acts)
    mover_acts: list[Action] = []
    for _ in range(max(1, math.ceil(duration_s / 16.0))):
        mover_acts += [Jump.times(2), Jacks.times(4), stretch(4.0), Walk(((2.1, -1.25),), 0.9), stand(1.5),
                       Walk(((1.75, 0.1),), 0.9)]
    aerobics = plan(3, Body.random(rng), (1.75, 0.1), math.pi, mover_acts)
    return _scenario("case5", "three people in a small room: walking, sitting, crouching, jumping, aerobics; a pillar occludes",
                     sensor, seed, duration_s, room, furniture=furniture, people=(walker, sitter, aerobics), highlight_s=3.0)


def case6(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    people = _walkers(rng, (CASE4_LOOPS[0], ((2.0, 1.0), (4.2, 1.0), (4.2, -1.0), (2.0, -1.0))), duration_s)
    return _scenario("case6", "two people walking; only person 1 is to be tracked (tracked_id in the metadata)",
                     sensor, seed, duration_s, office(), furniture=office_furniture(), people=people, tracked_id=1,
                     highlight_s=3.0)


# -- reported failure cases -----------------------------------------------------------------


def standing_at_start(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    v = _speed(rng)
    loop = _jitter(rng, CASE4_LOOPS[0])
    first = float(rng.uniform(5.0, 7.0))
    person = plan(1, Body.random(rng), (3.0, 0.8), math.pi, [stand(first), Walk(_loop(loop, v, duration_s), v)])
    return _scenario("standing_at_start", f"a person stands still for the first {first:.1f} s (while the background is learned), then walks",
                     sensor, seed, duration_s, office(), furniture=office_furniture(), people=(person,), highlight_s=1.0)


def stop_and_stay(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    v = _speed(rng)
    seat, facing = (3.2, -1.3), math.pi / 2
    sit = Sit(seat, facing, hold_s=10.0)
    acts: list[Action] = [
        Walk(tuple(_jitter(rng, [(4.5, 1.5), (2.8, 1.2)])), v), stand(10.0),
        Walk(((4.2, -0.4), (sit.front().x_m, sit.front().y_m)), v), sit,
        Walk(_loop(_jitter(rng, CASE4_LOOPS[0]), v, duration_s), v),
    ]
    person = plan(1, Body.random(rng), (1.6, -1.6), 0.5, acts)
    furniture = (*office_furniture(), chair("chair", *seat, facing))
    return _scenario("stop_and_stay", "a person walks, stands still for 10 s, walks, sits for 10 s, walks on",
                     sensor, seed, duration_s, office(), furniture=furniture, people=(person,), highlight_s=12.0)


def side_by_side(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    v = _speed(rng, 0.9, 1.3)
    a, b = np.array([1.3, -1.6]) + rng.normal(0, 0.1, 2), np.array([4.6, 1.5]) + rng.normal(0, 0.1, 2)
    d = (b - a) / np.linalg.norm(b - a)
    n = np.array([-d[1], d[0]]) * 0.25  # centres 0.5 m apart
    people = []
    for k, sign in enumerate((1.0, -1.0)):
        p0, p1 = tuple(a + sign * n), tuple(b + sign * n)
        people.append(plan(k + 1, Body.random(rng), p0, math.atan2(d[1], d[0]),
                           [Walk(_loop([p1, p0], v, duration_s), v, accel_mps2=0.8)]))
    return _scenario("side_by_side", "two people walking side by side, centres 0.5 m apart, back and forth",
                     sensor, seed, duration_s, office(), furniture=office_furniture(), people=tuple(people), highlight_s=2.5)


def non_person_motion(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    trolley = Trolley("trolley", tuple(_jitter(rng, [(1.5, -1.7), (4.4, -1.7), (4.4, 0.6)], 0.1)),
                      speed_mps=float(rng.uniform(0.5, 0.9)))
    period = 8.0
    door = Door("door", (0.4, 2.96), 0.0, -math.pi / 2 + 0.15,
                tuple((1.0 + period * k, 6.0) for k in range(max(1, math.ceil(duration_s / period)))))
    v = _speed(rng)
    person = plan(1, Body.random(rng), (4.8, 2.0), math.pi,
                  [stand(3.0), Walk(_loop(_jitter(rng, [(1.8, 1.6), (2.6, 0.6), (4.9, 1.3)]), v, duration_s), v)])
    return _scenario("non_person_motion", "a trolley moves with nobody visible pushing it and a door opens and closes; one person walks",
                     sensor, seed, duration_s, office(), furniture=office_furniture(), movers=(trolley, door),
                     people=(person,), highlight_s=3.0)


# -- identity: paths that cross, follow, go together, overtake ---------------------------------


def crossing(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    v = _speed(rng, 0.9, 1.4)
    centre = np.array([3.1, 0.0]) + rng.normal(0, 0.15, 2)
    half = float(rng.uniform(1.8, 2.1))  # each walks 2 * half m, back and forth
    a0 = float(rng.uniform(-0.15, 0.15))
    spread = float(rng.uniform(1.1, 1.9))  # angle between the two paths
    # The second person sets off a little later, so the two pass the crossing point about a
    # metre apart (people do not walk into each other): every pass is a near crossing.
    lag_s = float(rng.uniform(0.6, 0.9)) / (v * math.cos(spread / 2))  # closest approach v * lag * cos(spread / 2)
    people = []
    for k, ang in enumerate((a0 + spread / 2, a0 - spread / 2)):
        d = np.array([math.cos(ang), math.sin(ang)])
        p0, p1 = tuple(centre - half * d), tuple(centre + half * d)
        acts: list[Action] = [stand(lag_s)] if k == 1 else []
        acts.append(Walk(_loop([p0, p1], v, duration_s), v))
        people.append(plan(k + 1, Body.random(rng), p0, ang, acts))
    return _scenario("crossing", f"two people walking back and forth on paths crossing at {math.degrees(spread):.0f} degrees, "
                     f"the second {lag_s:.1f} s behind", sensor, seed, duration_s, office(), furniture=office_furniture(),
                     people=tuple(people), highlight_s=1.5 + lag_s)


def _along(points: Sequence[Point], distance_m: float) -> tuple[Point, int]:
    """The point `distance_m` along a polyline and the index of the next vertex."""
    for k in range(len(points) - 1):
        a, b = np.asarray(points[k]), np.asarray(points[k + 1])
        seg = float(np.linalg.norm(b - a))
        if distance_m <= seg:
            p = a + (b - a) * (distance_m / max(seg, 1e-9))
            return (float(p[0]), float(p[1])), k + 1
        distance_m -= seg
    return tuple(points[-1]), len(points) - 1  # type: ignore[return-value]


def following(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    v = _speed(rng, 0.9, 1.4)
    gap = float(rng.uniform(1.0, 1.5))
    loop = _jitter(rng, ((1.4, -1.7), (4.4, -1.7), (4.4, 1.6), (1.4, 1.6)), 0.1)
    if rng.uniform() < 0.5:
        loop = loop[::-1]
    path = _loop(loop, v, duration_s + 2.0 * gap / v)  # the first point last: starts and ends at loop[0]
    path = (tuple(loop[0]), *path)
    leader_start, nxt = _along(path, gap)
    follower = plan(2, Body.random(rng), path[0], 0.0, [Walk(path[1:], v)])
    leader = plan(1, Body.random(rng), leader_start, 0.0, [Walk(path[nxt:], v)])
    return _scenario("following", f"two people walking one behind the other round the office, {gap:.2f} m apart at {v:.2f} m/s",
                     sensor, seed, duration_s, office(), furniture=office_furniture(), people=(leader, follower),
                     highlight_s=2.0)


def group_of_three(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    v = _speed(rng, 0.8, 1.3)
    a, b = np.array([1.5, -1.1]) + rng.normal(0, 0.1, 2), np.array([4.6, 0.9]) + rng.normal(0, 0.1, 2)
    d = (b - a) / np.linalg.norm(b - a)
    n = np.array([-d[1], d[0]])
    spacing = float(rng.uniform(0.6, 0.8))
    if rng.uniform() < 0.5:  # three abreast
        offsets = [(-spacing, 0.0), (0.0, 0.0), (spacing, 0.0)]
        shape = "abreast"
    else:  # two in front, one behind between them
        offsets = [(-spacing / 2, 0.0), (spacing / 2, 0.0), (0.0, -float(rng.uniform(0.6, 0.9)))]
        shape = "two in front, one behind"
    people = []
    for k, (lat, lon) in enumerate(offsets):
        off = lat * n + lon * d
        p0, p1 = tuple(a + off), tuple(b + off)
        people.append(plan(k + 1, Body.random(rng), p0, math.atan2(d[1], d[0]), [Walk(_loop([p1, p0], v, duration_s), v)]))
    return _scenario("group_of_three", f"three people walking together back and forth ({shape}, {spacing:.2f} m apart)",
                     sensor, seed, duration_s, office(), furniture=office_furniture(), people=tuple(people), highlight_s=2.0)


def hall() -> Room:
    """A 12 m x 12 m hall, the sensor 2 m from one end and centred across."""
    return Room(-2.0, 10.0, -6.0, 6.0, height_m=3.5)


def hall_furniture() -> tuple[Furniture, ...]:
    return (
        cabinet("counter", -1.4, -4.6, (0.6, 2.0, 1.05)),
        cabinet("shelf_1", 9.6, -3.0, (0.5, 1.6, 1.9)),
        cabinet("shelf_2", 9.6, 2.5, (0.5, 1.6, 1.9)),
        desk("table", 8.8, 5.3, size=(1.6, 0.8)),
        cabinet("bench", 3.0, 5.75, (1.8, 0.4, 0.45)),
    )


def overtaking(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    ang = float(rng.uniform(-0.35, 0.35))
    d = np.array([math.cos(ang), math.sin(ang)])
    n = np.array([-d[1], d[0]])
    start = np.array([2.4, 0.0]) + rng.normal(0, 0.15, 2)
    length = float(rng.uniform(5.5, 6.5))
    lane = float(rng.uniform(0.6, 0.8)) * (1.0 if rng.uniform() < 0.5 else -1.0)  # the fast one's lane, to the side
    v_slow, v_fast = _speed(rng, 0.7, 0.9), _speed(rng, 1.35, 1.6)
    ends = {"slow": (tuple(start), tuple(start + length * d)), "fast": (tuple(start + lane * n), tuple(start + lane * n + length * d))}
    # Up and down the hall, leg after leg: both set off from the same end, the fast one a
    # little later, passes the slow one on the way and waits for it at the other end.
    acts: dict[str, list[Action]] = {"slow": [], "fast": []}
    t, leg = 0.0, 0
    while t < duration_s:
        (s0, s1), (f0, f1) = (ends["slow"], ends["fast"]) if leg % 2 == 0 else (ends["slow"][::-1], ends["fast"][::-1])
        w_slow, w_fast = Walk((s1,), v_slow), Walk((f1,), v_fast)
        t_slow = w_slow.duration_s(Placement(*s0, 0.0))
        t_fast = w_fast.duration_s(Placement(*f0, 0.0))
        delay = float(rng.uniform(0.6, 1.4))
        pause = float(rng.uniform(0.5, 1.5))
        acts["slow"] += [w_slow, stand(pause)]
        acts["fast"] += [stand(delay), w_fast, stand(max(0.0, t_slow + pause - delay - t_fast))]
        t += t_slow + pause
        leg += 1
    slow = plan(1, Body.random(rng), ends["slow"][0], ang, acts["slow"])
    fast = plan(2, Body.random(rng), ends["fast"][0], ang, acts["fast"])
    return _scenario("overtaking", f"two people walking up and down a hall, one at {v_fast:.2f} m/s overtaking the other at "
                     f"{v_slow:.2f} m/s {abs(lane):.2f} m to the side on every leg", sensor, seed, duration_s, hall(),
                     furniture=hall_furniture(), people=(slow, fast), highlight_s=3.0)


# -- people who never move, alone and in a crowd ----------------------------------------------


def standing_still(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    spot = (float(rng.uniform(2.2, 4.2)), float(rng.uniform(-1.2, 1.2)))
    person = plan(1, Body.random(rng), spot, float(rng.uniform(-math.pi, math.pi)), [stand(duration_s + 1.0)])
    return _scenario("standing_still", f"one person standing still at ({spot[0]:.1f}, {spot[1]:.1f}) m from the first scan to the last",
                     sensor, seed, duration_s, office(), furniture=office_furniture(), people=(person,), highlight_s=1.0)


def _seat_at(desk_xy: Point, facing_rad: float, rng: np.random.Generator) -> tuple[Point, float]:
    """A seat in front of a desk side, facing it (a person at a workbench)."""
    along = float(rng.uniform(-0.35, 0.35))
    back = 0.35 + 0.45  # desk half depth + chair to desk
    x = desk_xy[0] - back * math.cos(facing_rad) - along * math.sin(facing_rad)
    y = desk_xy[1] - back * math.sin(facing_rad) + along * math.cos(facing_rad)
    return (x, y), facing_rad + float(rng.normal(0, 0.1))


def sitting_still(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    desks = office_furniture()[:3]
    k = int(rng.integers(0, 3))
    desk_xy = {0: (1.6, 2.6), 1: (3.4, 2.6), 2: (2.6, -2.6)}[k]
    seat, facing = _seat_at(desk_xy, math.pi / 2 if desk_xy[1] > 0 else -math.pi / 2, rng)
    person = plan(1, Body.random(rng), seat, facing, [sit_still(duration_s + 1.0)])
    return _scenario("sitting_still", f"one person sitting still at {desks[k].name} from the first scan to the last", sensor, seed,
                     duration_s, office(), furniture=(*office_furniture(), chair("chair", *seat, facing)), people=(person,),
                     highlight_s=1.0)


def _lane_walkers(rng: np.random.Generator, lanes_y: Sequence[float], duration_s: float, *, first_id: int = 1) -> tuple:
    """One person per lane walking up and down the hall (along x), from a random point and way."""
    people = []
    for k, y in enumerate(lanes_y):
        v = _speed(rng)
        near, far = (float(rng.uniform(1.3, 1.8)), float(y + rng.normal(0, 0.05))), (float(rng.uniform(6.6, 7.6)), float(y + rng.normal(0, 0.05)))
        u = float(rng.uniform(0.0, 1.0))
        start = (near[0] + u * (far[0] - near[0]), near[1] + u * (far[1] - near[1]))
        ends = [near, far] if rng.uniform() < 0.5 else [far, near]  # the end it goes to last, then first
        heading = math.atan2(ends[1][1] - start[1], ends[1][0] - start[0])
        people.append(plan(first_id + k, Body.random(rng), start, heading, [Walk(_loop(ends, v, duration_s), v)]))
    return tuple(people)


SIX_LANES_Y = (-3.0, -1.8, -0.6, 0.6, 1.8, 3.0)
#: Eight lanes 1.2 m apart with a wider middle gap (1.8 m) for someone among them.
EIGHT_LANES_Y = (-4.5, -3.3, -2.1, -0.9, 0.9, 2.1, 3.3, 4.5)


def crowd_of_eight(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    walkers = _lane_walkers(rng, SIX_LANES_Y, duration_s)
    standers = []
    for k, side in enumerate((-1.0, 1.0)):
        spot = (float(rng.uniform(2.0, 6.5)), side * float(rng.uniform(4.0, 4.4)))
        standers.append(plan(7 + k, Body.random(rng), spot, float(rng.uniform(-math.pi, math.pi)), [stand(duration_s + 1.0)]))
    return _scenario("crowd_of_eight", "eight people in a hall: six walking up and down lanes 1.2 m apart, two standing still "
                     "beside them the whole time", sensor, seed, duration_s, hall(), furniture=hall_furniture(),
                     people=(*walkers, *standers), highlight_s=2.0)


def _still_spot(rng: np.random.Generator) -> Point:
    return float(rng.uniform(3.0, 5.0)), float(rng.uniform(-0.15, 0.15))


def standing_in_crowd(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    spot = _still_spot(rng)
    still = plan(1, Body.random(rng), spot, float(rng.uniform(-math.pi, math.pi)), [stand(duration_s + 1.0)])
    walkers = _lane_walkers(rng, EIGHT_LANES_Y, duration_s, first_id=2)
    return _scenario("standing_in_crowd", f"one person standing still at ({spot[0]:.1f}, {spot[1]:.1f}) m the whole time among "
                     "eight walking up and down lanes", sensor, seed, duration_s, hall(), furniture=hall_furniture(),
                     people=(still, *walkers), highlight_s=2.0)


def sitting_in_crowd(sensor: LidarModel, seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng([seed, 0])
    seat = _still_spot(rng)
    facing = (math.pi if rng.uniform() < 0.5 else 0.0) + float(rng.uniform(-0.4, 0.4))  # along the gap between lanes
    still = plan(1, Body.random(rng), seat, facing, [sit_still(duration_s + 1.0)])
    walkers = _lane_walkers(rng, EIGHT_LANES_Y, duration_s, first_id=2)
    return _scenario("sitting_in_crowd", f"one person sitting still on a chair at ({seat[0]:.1f}, {seat[1]:.1f}) m the whole time "
                     "among eight walking up and down lanes", sensor, seed, duration_s, hall(),
                     furniture=(*hall_furniture(), chair("chair", *seat, facing)), people=(still, *walkers), highlight_s=2.0)


CASES: dict[str, CaseSpec] = {
    spec.name: spec
    for spec in (
        CaseSpec("case1", "one person walking (paper Table 1, case 1)", 30.0, case1),
        CaseSpec("case2", "one person walking with a large occluder (case 2)", 30.0, case2),
        CaseSpec("case3", "one person with extreme poses: crouch, jump, stretch, pick up (case 3)", 40.0, case3),
        CaseSpec("case4", "two people walking (case 4)", 30.0, case4),
        CaseSpec("case5", "three people, occlusion and complex poses in a small room (case 5)", 40.0, case5),
        CaseSpec("case6", "two people walking, one of them to be tracked (case 6)", 30.0, case6),
        CaseSpec("standing_at_start", "a person stands in the room while the background is learned, then walks", 20.0, standing_at_start),
        CaseSpec("stop_and_stay", "a person walks, stands 10 s, sits 10 s, walks again", 45.0, stop_and_stay),
        CaseSpec("side_by_side", "two people walking side by side 0.5 m apart", 30.0, side_by_side),
        CaseSpec("non_person_motion", "a pushed trolley and an opening door (not people), plus one person", 30.0, non_person_motion),
        CaseSpec("crossing", "two people whose paths cross, back and forth", 30.0, crossing),
        CaseSpec("following", "two people walking one behind the other at the same pace, 1-1.5 m apart", 30.0, following),
        CaseSpec("group_of_three", "three people walking together", 30.0, group_of_three),
        CaseSpec("overtaking", "one person overtaking another in a hall", 30.0, overtaking),
        CaseSpec("standing_still", "one person standing still from the first scan to the last", 30.0, standing_still),
        CaseSpec("sitting_still", "one person sitting still at a desk from the first scan to the last", 30.0, sitting_still),
        CaseSpec("crowd_of_eight", "a hall: six walking in lanes 1.2 m apart, two standing still the whole time", 30.0,
                 crowd_of_eight),
        CaseSpec("standing_in_crowd", "one person standing still the whole time among eight walkers in a hall", 30.0,
                 standing_in_crowd),
        CaseSpec("sitting_in_crowd", "one person sitting still the whole time among eight walkers in a hall", 30.0,
                 sitting_in_crowd),
    )
}

MAX_DURATION_S = 3600.0


def build_case(name: str, sensor: LidarModel, *, seed: int = 0, duration_s: float | None = None) -> Scenario:
    """The scenario of a named case.

    Raises:
        ConfigError: unknown case, or a duration that is not in (0, 3600] s.
    """
    if name not in CASES:
        raise ConfigError("CASE", f"unknown case {name!r}", "known cases: " + ", ".join(CASES))
    spec = CASES[name]
    d = spec.default_duration_s if duration_s is None else float(duration_s)
    if not (0.0 < d <= MAX_DURATION_S) or math.isnan(d):
        raise ConfigError("--duration", f"duration {duration_s!r} s is not in (0, {MAX_DURATION_S:g}] s")
    return spec.build(sensor, int(seed), d)
