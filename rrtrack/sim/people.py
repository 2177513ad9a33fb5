"""Articulated people: body proportions, joint poses, a gait cycle and scripted actions.

A person is a head, a chest and a pelvis (ellipsoids) and a neck, two-segment arms and legs and
feet (capsules), scaled from a 1.75 m template by the person's height. Segment lengths follow
Winter's anthropometric table (fractions of stature: hip joint 0.53, knee 0.285, shoulder 0.818,
upper arm 0.186, forearm 0.146, thigh 0.245, shank 0.246).

World frame: floor at z = 0, z up, x/y as the sensor's. Angles in radians. Leg angles are
measured from the vertical (thigh forward positive, knee flexion positive backwards); arm
angles are relative to the trunk (flexion forward, abduction outwards); the trunk pitches
forward about the hip axis. Feet are put on the floor after the pose is built (the lower ankle
at ankle height), which also gives walking its natural vertical bob; `lift_m` adds to that (jumps).
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

GRAVITY_MPS2 = 9.81
_TEMPLATE_HEIGHT_M = 1.75


@dataclass(frozen=True, slots=True)
class Body:
    """A person's build and the reflectivity of what they wear.

    Attributes:
        height_m: stature, 1.5..1.95 m.
        girth: lateral and depth scale on top of the height scale (1 = average build).
        skin, hair, shirt, trousers, shoes: diffuse reflectivities in 0..1.
        short_sleeves: forearms show skin instead of the shirt.
    """

    height_m: float
    girth: float = 1.0
    skin: float = 0.45
    hair: float = 0.2
    shirt: float = 0.4
    trousers: float = 0.2
    shoes: float = 0.12
    short_sleeves: bool = False

    @classmethod
    def random(cls, rng: np.random.Generator, *, height_m: float | None = None) -> Body:
        """A plausible adult: height 1.55..1.92 m, dark to light clothes."""
        return cls(
            height_m=float(height_m if height_m is not None else rng.uniform(1.55, 1.92)),
            girth=float(rng.uniform(0.92, 1.12)),
            skin=float(rng.uniform(0.3, 0.6)),
            hair=float(rng.uniform(0.08, 0.35)),
            shirt=float(rng.uniform(0.08, 0.75)),
            trousers=float(rng.uniform(0.05, 0.4)),
            shoes=float(rng.uniform(0.05, 0.3)),
            short_sleeves=bool(rng.uniform() < 0.4),
        )


@dataclass(frozen=True, slots=True)
class Pose:
    """Joint angles (radians) and vertical offset of one body posture."""

    trunk_pitch: float = 0.04
    head_pitch: float = 0.0
    hip_l: float = 0.0
    hip_r: float = 0.0
    knee_l: float = 0.06
    knee_r: float = 0.06
    hip_abd: float = 0.03
    shoulder_flex_l: float = 0.08
    shoulder_flex_r: float = 0.08
    shoulder_abd_l: float = 0.12
    shoulder_abd_r: float = 0.12
    elbow_l: float = 0.25
    elbow_r: float = 0.25
    lift_m: float = 0.0


NEUTRAL = Pose()
_D = math.radians
SEATED = Pose(trunk_pitch=_D(-4), hip_l=_D(86), hip_r=_D(86), knee_l=_D(86), knee_r=_D(86), hip_abd=_D(6),
              shoulder_flex_l=_D(25), shoulder_flex_r=_D(25), elbow_l=_D(60), elbow_r=_D(60))
CROUCHED = Pose(trunk_pitch=_D(38), head_pitch=_D(-25), hip_l=_D(92), hip_r=_D(96), knee_l=_D(128), knee_r=_D(132),
                hip_abd=_D(12), shoulder_flex_l=_D(45), shoulder_flex_r=_D(40), elbow_l=_D(40), elbow_r=_D(40))
BENT = Pose(trunk_pitch=_D(72), head_pitch=_D(-30), hip_l=_D(-8), hip_r=_D(-8), knee_l=_D(28), knee_r=_D(28),
            hip_abd=_D(8), shoulder_flex_l=_D(78), shoulder_flex_r=_D(78), shoulder_abd_l=_D(6), shoulder_abd_r=_D(6),
            elbow_l=_D(5), elbow_r=_D(5))
HOLDING = Pose(trunk_pitch=_D(6), shoulder_flex_l=_D(30), shoulder_flex_r=_D(30), shoulder_abd_l=_D(6),
               shoulder_abd_r=_D(6), elbow_l=_D(70), elbow_r=_D(70))
ARMS_UP = Pose(trunk_pitch=_D(-6), head_pitch=_D(-10), shoulder_flex_l=_D(172), shoulder_flex_r=_D(172),
               shoulder_abd_l=_D(8), shoulder_abd_r=_D(8), elbow_l=_D(5), elbow_r=_D(5))
ARMS_SIDE = Pose(trunk_pitch=_D(0), shoulder_flex_l=_D(0), shoulder_flex_r=_D(0), shoulder_abd_l=_D(90),
                 shoulder_abd_r=_D(90), elbow_l=_D(5), elbow_r=_D(5))
JUMP_LOAD = Pose(trunk_pitch=_D(28), hip_l=_D(42), hip_r=_D(42), knee_l=_D(75), knee_r=_D(75),
                 shoulder_flex_l=_D(-40), shoulder_flex_r=_D(-40), elbow_l=_D(15), elbow_r=_D(15))
JUMP_PUSH = Pose(trunk_pitch=_D(5), knee_l=_D(5), knee_r=_D(5), shoulder_flex_l=_D(140), shoulder_flex_r=_D(140),
                 elbow_l=_D(10), elbow_r=_D(10))
JUMP_AIR = Pose(trunk_pitch=_D(6), hip_l=_D(18), hip_r=_D(18), knee_l=_D(30), knee_r=_D(30),
                shoulder_flex_l=_D(120), shoulder_flex_r=_D(120), elbow_l=_D(15), elbow_r=_D(15))
JACK_OPEN = Pose(trunk_pitch=_D(0), hip_abd=_D(16), shoulder_flex_l=_D(10), shoulder_flex_r=_D(10),
                 shoulder_abd_l=_D(165), shoulder_abd_r=_D(165), elbow_l=_D(5), elbow_r=_D(5))

_POSE_FIELDS = tuple(f.name for f in dataclasses.fields(Pose))


def blend(a: Pose, b: Pose, w: float) -> Pose:
    """Linear blend of two poses, w = 0 gives a, w = 1 gives b."""
    return Pose(*(getattr(a, n) + (getattr(b, n) - getattr(a, n)) * w for n in _POSE_FIELDS))


def smoothstep(u: float) -> float:
    u = min(1.0, max(0.0, u))
    return u * u * (3.0 - 2.0 * u)


def gait_pose(phase_rad: float, amount: float) -> Pose:
    """Walking posture at a gait phase; `amount` scales the swing (1 = 1.3 m/s walk, 0 = standing).

    Left thigh swings as sin(phase), the right leg half a cycle later; the knee flexes most
    early in the swing (cos(phase) > 0 while the thigh moves forward); arms swing against the
    leg on their side.
    """
    g = min(1.2, max(0.0, amount))
    hip_amp, knee_amp, arm_amp = _D(22) * g, _D(58) * g, _D(20) * g

    def knee(p: float) -> float:
        return _D(5) + knee_amp * max(0.0, math.cos(p + 0.25)) ** 2 + _D(10) * g * max(0.0, -math.sin(p - 0.6)) ** 4

    s = math.sin(phase_rad)
    return Pose(
        trunk_pitch=_D(3) + _D(4) * g,
        hip_l=hip_amp * s,
        hip_r=-hip_amp * s,
        knee_l=knee(phase_rad),
        knee_r=knee(phase_rad + math.pi),
        hip_abd=_D(2),
        shoulder_flex_l=-arm_amp * s + _D(3),
        shoulder_flex_r=arm_amp * s + _D(3),
        shoulder_abd_l=_D(8),
        shoulder_abd_r=_D(8),
        elbow_l=_D(18) + _D(12) * g * max(0.0, -s),
        elbow_r=_D(18) + _D(12) * g * max(0.0, s),
    )


# -- forward kinematics ---------------------------------------------------------------------


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _limb_dir(flex: float, abd: float) -> np.ndarray:
    """Unit direction of a limb hanging down (-z), flexed forward (+x) then abducted (+y)."""
    return np.array([math.sin(flex), math.sin(abd) * math.cos(flex), -math.cos(abd) * math.cos(flex)])


@dataclass(frozen=True, slots=True, eq=False)
class BodyParts:
    """A posed body as ray-casting primitives, world frame.

    Attributes:
        ellipsoids: float64 (3, 12) head, chest, pelvis as centre + world-to-unit-sphere map.
        capsules: float64 (11, 7) neck, upper arms, forearms, thighs, shanks, feet (p0, p1, r).
        ellipsoid_reflectivity: float64 (3,).
        capsule_reflectivity: float64 (11,).
        aabb_min, aabb_max: float64 (3,) axis-aligned box of the whole body.
        hands: float64 (2, 3) left and right hand points (forearm ends).
    """

    ellipsoids: np.ndarray
    capsules: np.ndarray
    ellipsoid_reflectivity: np.ndarray
    capsule_reflectivity: np.ndarray
    aabb_min: np.ndarray
    aabb_max: np.ndarray
    hands: np.ndarray


ELLIPSOID_NAMES = ("head", "chest", "pelvis")
CAPSULE_NAMES = ("neck", "upper_arm_l", "upper_arm_r", "forearm_l", "forearm_r", "thigh_l", "thigh_r",
                 "shank_l", "shank_r", "foot_l", "foot_r")


def pose_body(body: Body, x_m: float, y_m: float, heading_rad: float, pose: Pose) -> BodyParts:
    """Place a body in the world: root (x, y) on the floor below the pelvis, facing `heading_rad`."""
    h = body.height_m
    s = h / _TEMPLATE_HEIGHT_M
    g = s * body.girth
    thigh, shank, ankle_h = 0.245 * h, 0.246 * h, 0.039 * h
    upper_arm, forearm = 0.186 * h, 0.146 * h + 0.055 * h  # forearm to the middle of the hand
    hip = np.array([0.0, 0.0, 0.53 * h])
    trunk = _rot_y(pose.trunk_pitch)
    head_rot = _rot_y(pose.trunk_pitch * 0.6 + pose.head_pitch)

    def along_trunk(lateral: float, up: float, forward: float = 0.0) -> np.ndarray:
        return hip + trunk @ np.array([forward, lateral, up])

    # Legs.
    legs = []
    for side, thigh_a, knee_a in ((1.0, pose.hip_l, pose.knee_l), (-1.0, pose.hip_r, pose.knee_r)):
        hip_joint = hip + np.array([0.0, side * 0.085 * g, 0.0])
        knee = hip_joint + thigh * _limb_dir(thigh_a, side * pose.hip_abd)
        ankle = knee + shank * _limb_dir(thigh_a - knee_a, side * pose.hip_abd)
        legs.append((hip_joint, knee, ankle))
    # Arms.
    arms = []
    for side, flex, abd, elbow in (
        (1.0, pose.shoulder_flex_l, pose.shoulder_abd_l, pose.elbow_l),
        (-1.0, pose.shoulder_flex_r, pose.shoulder_abd_r, pose.elbow_r),
    ):
        shoulder = along_trunk(side * 0.19 * g, 0.278 * h)
        elbow_p = shoulder + upper_arm * (trunk @ _limb_dir(flex, side * abd))
        hand = elbow_p + forearm * (trunk @ _limb_dir(flex + elbow, side * abd))
        arms.append((shoulder, elbow_p, hand))
    neck0, neck1 = along_trunk(0.0, 0.285 * h), along_trunk(0.0, 0.345 * h)
    head_c = neck1 + head_rot @ np.array([0.012 * s, 0.0, 0.058 * h])

    # Feet on the floor (lower ankle at ankle height), then any jump lift.
    dz = ankle_h - min(legs[0][2][2], legs[1][2][2]) + pose.lift_m
    rot = _rot_z(heading_rad)
    offset = np.array([x_m, y_m, dz])

    def world(p: np.ndarray) -> np.ndarray:
        return rot @ p + offset

    def ellipsoid(centre: np.ndarray, r_local: np.ndarray, semi: tuple[float, float, float]) -> np.ndarray:
        r_world = rot @ r_local
        a_map = np.diag(1.0 / np.asarray(semi)) @ r_world.T
        return np.concatenate([world(centre), a_map.ravel()])

    ellipsoids = np.stack([
        ellipsoid(head_c, head_rot, (0.098 * s, 0.08 * s, 0.115 * s)),
        ellipsoid(along_trunk(0.0, 0.19 * h, 0.005 * h), trunk, (0.11 * g, 0.155 * g, 0.15 * s)),
        ellipsoid(along_trunk(0.0, 0.04 * h), trunk, (0.10 * g, 0.16 * g, 0.13 * s)),
    ])

    def capsule(a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
        return np.concatenate([world(a), world(b), [r]])

    foot_caps = []
    for _, _, ankle in legs:
        heel = ankle + np.array([-0.025 * s, 0.0, -0.03 * s])
        toe = ankle + np.array([0.15 * s, 0.0, -0.035 * s])
        foot_caps.append(capsule(heel, toe, 0.04 * s))
    capsules = np.stack([
        capsule(neck0, neck1, 0.055 * g),
        capsule(arms[0][0], arms[0][1], 0.047 * g),
        capsule(arms[1][0], arms[1][1], 0.047 * g),
        capsule(arms[0][1], arms[0][2], 0.038 * g),
        capsule(arms[1][1], arms[1][2], 0.038 * g),
        capsule(legs[0][0], legs[0][1], 0.072 * g),
        capsule(legs[1][0], legs[1][1], 0.072 * g),
        capsule(legs[0][1], legs[0][2], 0.052 * g),
        capsule(legs[1][1], legs[1][2], 0.052 * g),
        *foot_caps,
    ])
    forearm_refl = body.skin if body.short_sleeves else body.shirt
    e_refl = np.array([0.5 * (body.hair + body.skin), body.shirt, body.trousers])
    c_refl = np.array([body.skin, body.shirt, body.shirt, forearm_refl, forearm_refl,
                       body.trousers, body.trousers, body.trousers, body.trousers, body.shoes, body.shoes])
    lo, hi = _aabb(ellipsoids, capsules)
    hands = np.stack([world(arms[0][2]), world(arms[1][2])])
    return BodyParts(ellipsoids, capsules, e_refl, c_refl, lo, hi, hands)


def _aabb(ellipsoids: np.ndarray, capsules: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact axis-aligned bounds of ellipsoids and capsules."""
    los, his = [], []
    for e in ellipsoids:
        m = np.linalg.inv(e[3:].reshape(3, 3))  # unit sphere -> world offsets
        half = np.linalg.norm(m, axis=1)
        los.append(e[:3] - half)
        his.append(e[:3] + half)
    for c in capsules:
        los.append(np.minimum(c[:3], c[3:6]) - c[6])
        his.append(np.maximum(c[:3], c[3:6]) + c[6])
    return np.min(los, axis=0), np.max(his, axis=0)


# -- scripted actions -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Placement:
    """Where a person stands: root on the floor and heading."""

    x_m: float
    y_m: float
    heading_rad: float


@dataclass(frozen=True, slots=True)
class BodyState:
    """A person at one instant: placement, posture and the name of the action under way."""

    place: Placement
    pose: Pose
    action: str


def _angle_lerp(a: float, b: float, w: float) -> float:
    d = (b - a + math.pi) % (2.0 * math.pi) - math.pi
    return a + d * w


class Action(ABC):
    """One step of a script, starting from the placement the previous step ended in."""

    name: str = "action"

    @abstractmethod
    def duration_s(self, start: Placement) -> float:
        """How long the action takes from `start`."""

    @abstractmethod
    def state(self, t_s: float, start: Placement, body: Body) -> BodyState:
        """The body at `t_s` seconds into the action (0 <= t_s <= duration)."""

    def end(self, start: Placement, body: Body) -> Placement:
        return self.state(self.duration_s(start), start, body).place

    def describe(self) -> dict[str, object]:
        return {"action": self.name}


@dataclass(frozen=True, slots=True)
class Walk(Action):
    """Walk along waypoints at `speed_mps`, speeding up and slowing down at 1.2 m/s^2.

    The stride grows with speed (about 1.4 m per cycle at 1.3 m/s for 1.75 m); the heading
    follows the path, smoothed over +-0.3 m, and turns from the start heading in 0.6 s.
    """

    waypoints: tuple[tuple[float, float], ...]
    speed_mps: float = 1.2
    accel_mps2: float = 1.2
    name: str = "walk"

    def _path(self, start: Placement) -> tuple[np.ndarray, np.ndarray]:
        pts = np.array([(start.x_m, start.y_m), *self.waypoints], np.float64)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        return pts, np.concatenate([[0.0], np.cumsum(seg)])

    def _profile(self, length: float) -> tuple[float, float, float]:
        """Peak speed, ramp time and total time of the trapezoidal speed profile."""
        v, a = self.speed_mps, self.accel_mps2
        if length <= v * v / a:
            v = math.sqrt(max(length, 0.0) * a)
            ramp = v / a
            return v, ramp, 2.0 * ramp
        ramp = v / a
        return v, ramp, 2.0 * ramp + (length - v * ramp) / v

    def duration_s(self, start: Placement) -> float:
        return self._profile(self._path(start)[1][-1])[2]

    def distance_and_speed(self, t: float, length: float) -> tuple[float, float]:
        v, ramp, total = self._profile(length)
        a = v / ramp if ramp > 0 else 0.0
        t = min(max(t, 0.0), total)
        if t < ramp:
            return 0.5 * a * t * t, a * t
        if t > total - ramp:
            r = total - t
            return length - 0.5 * a * r * r, a * r
        return 0.5 * a * ramp * ramp + v * (t - ramp), v

    def state(self, t_s: float, start: Placement, body: Body) -> BodyState:
        pts, cum = self._path(start)
        length = float(cum[-1])
        s, v = self.distance_and_speed(t_s, length)

        def at(d: float) -> np.ndarray:
            d = min(max(d, 0.0), length)
            return np.array([np.interp(d, cum, pts[:, 0]), np.interp(d, cum, pts[:, 1])])

        p = at(s)
        ahead = at(s + 0.3) - at(s - 0.3)
        if length < 1e-6 or not np.any(ahead):
            heading = start.heading_rad
        else:
            heading = math.atan2(ahead[1], ahead[0])
            heading = _angle_lerp(start.heading_rad, heading, smoothstep(t_s / 0.6))
        stride = body.height_m * (0.45 + 0.25 * self.speed_mps)
        pose = gait_pose(2.0 * math.pi * s / stride, v / 1.3)
        return BodyState(Placement(float(p[0]), float(p[1]), heading), pose, "walk" if v > 0.05 else "stand")

    def describe(self) -> dict[str, object]:
        return {"action": "walk", "waypoints": [list(w) for w in self.waypoints], "speed_mps": self.speed_mps}


@dataclass(frozen=True, slots=True)
class Keyframed(Action):
    """A posture sequence in place: (time, pose) keys blended with smoothstep; `extra` adds lift."""

    keys: tuple[tuple[float, Pose], ...]
    name: str = "pose"

    def duration_s(self, start: Placement) -> float:
        return self.keys[-1][0]

    def pose_at(self, t_s: float) -> Pose:
        keys = self.keys
        if t_s <= keys[0][0]:
            return keys[0][1]
        for (t0, p0), (t1, p1) in zip(keys[:-1], keys[1:]):
            if t_s <= t1:
                return blend(p0, p1, smoothstep((t_s - t0) / (t1 - t0)) if t1 > t0 else 1.0)
        return keys[-1][1]

    def state(self, t_s: float, start: Placement, body: Body) -> BodyState:
        return BodyState(start, self.pose_at(t_s), self.name)


def stand(duration_s: float) -> Keyframed:
    """Stand still (a small settle of the arms, nothing else moves)."""
    return Keyframed(((0.0, NEUTRAL), (duration_s, NEUTRAL)), name="stand")


def sit_still(duration_s: float) -> Keyframed:
    """Sit on a seat the whole time (the person's placement is the seat centre, facing away from the backrest)."""
    return Keyframed(((0.0, SEATED), (duration_s, SEATED)), name="sit")


def crouch(duration_s: float = 3.0) -> Keyframed:
    """Go down into a squat in 0.9 s, hold, come back up in 0.9 s."""
    d = max(duration_s, 2.0)
    return Keyframed(((0.0, NEUTRAL), (0.9, CROUCHED), (d - 0.9, CROUCHED), (d, NEUTRAL)), name="crouch")


def stretch(duration_s: float = 4.0) -> Keyframed:
    """Arms straight up, hold, then arms out to the sides, then down."""
    d = max(duration_s, 3.2)
    return Keyframed(
        ((0.0, NEUTRAL), (0.8, ARMS_UP), (d / 2 - 0.4, ARMS_UP), (d / 2 + 0.4, ARMS_SIDE), (d - 0.8, ARMS_SIDE), (d, NEUTRAL)),
        name="stretch",
    )


@dataclass(frozen=True, slots=True)
class Jump(Keyframed):
    """Counter-movement jumps: load 0.35 s, push 0.1 s, flight 0.5 s (about 0.3 m), land."""

    name: str = "jump"

    @classmethod
    def times(cls, count: int = 2) -> Jump:
        keys: list[tuple[float, Pose]] = [(0.0, NEUTRAL)]
        for k in range(count):
            t = 1.4 * k
            keys += [(t + 0.35, JUMP_LOAD), (t + 0.45, JUMP_PUSH), (t + 0.7, JUMP_AIR), (t + 0.95, JUMP_PUSH),
                     (t + 1.1, JUMP_LOAD), (t + 1.4, NEUTRAL)]
        return cls(keys=tuple(keys))

    def state(self, t_s: float, start: Placement, body: Body) -> BodyState:
        pose = self.pose_at(t_s)
        u = (t_s % 1.4 - 0.45) / 0.5  # flight: 0.45..0.95 s of each 1.4 s jump
        if 0.0 < u < 1.0 and t_s < self.keys[-1][0]:
            flight_s = 0.5
            pose = dataclasses.replace(pose, lift_m=GRAVITY_MPS2 * flight_s**2 / 8.0 * 4.0 * u * (1.0 - u))
        return BodyState(start, pose, self.name)


@dataclass(frozen=True, slots=True)
class Jacks(Keyframed):
    """Jumping jacks (aerobics): arms up over the head and legs apart, twice a second hop."""

    name: str = "jacks"

    @classmethod
    def times(cls, count: int = 4) -> Jacks:
        keys: list[tuple[float, Pose]] = [(0.0, NEUTRAL)]
        for k in range(count):
            keys += [(k + 0.5, JACK_OPEN), (k + 1.0, NEUTRAL)]
        return cls(keys=tuple(keys))

    def state(self, t_s: float, start: Placement, body: Body) -> BodyState:
        pose = self.pose_at(t_s)
        if t_s < self.keys[-1][0]:
            pose = dataclasses.replace(pose, lift_m=0.06 * abs(math.sin(2.0 * math.pi * t_s)))
        return BodyState(start, pose, self.name)


@dataclass(frozen=True, slots=True)
class Sit(Action):
    """Turn to face `facing_rad` in front of a seat, sit down on it, stay, stand up again.

    The person starts (and ends) 0.35 m in front of the seat centre.
    """

    seat_xy: tuple[float, float]
    facing_rad: float
    hold_s: float = 10.0
    name: str = "sit"

    def front(self) -> Placement:
        return Placement(self.seat_xy[0] + 0.35 * math.cos(self.facing_rad),
                         self.seat_xy[1] + 0.35 * math.sin(self.facing_rad), self.facing_rad)

    def duration_s(self, start: Placement) -> float:
        return 1.0 + 1.2 + self.hold_s + 1.2

    def state(self, t_s: float, start: Placement, body: Body) -> BodyState:
        front = self.front()
        seat = Placement(self.seat_xy[0], self.seat_xy[1], self.facing_rad)
        total = self.duration_s(start)
        if t_s < 1.0:  # step and turn into place
            w = smoothstep(t_s)
            place = Placement(start.x_m + (front.x_m - start.x_m) * w, start.y_m + (front.y_m - start.y_m) * w,
                              _angle_lerp(start.heading_rad, self.facing_rad, w))
            return BodyState(place, NEUTRAL, "sit")
        if t_s < 2.2:
            w = smoothstep((t_s - 1.0) / 1.2)
        elif t_s < total - 1.2:
            w = 1.0
        else:
            w = 1.0 - smoothstep((t_s - (total - 1.2)) / 1.2)
        place = Placement(front.x_m + (seat.x_m - front.x_m) * w, front.y_m + (seat.y_m - front.y_m) * w, self.facing_rad)
        return BodyState(place, blend(NEUTRAL, SEATED, w), "sit")

    def describe(self) -> dict[str, object]:
        return {"action": "sit", "seat_xy": list(self.seat_xy), "hold_s": self.hold_s}


@dataclass(frozen=True, slots=True)
class PickUp(Keyframed):
    """Pick an object up from the floor in front, hold it at the chest, put it back down.

    The object rests on the floor where the hands reach in the bent pose; it follows the hands
    while held (1.3 s after the start until 1.1 s before the end).
    """

    hold_s: float = 1.5
    name: str = "pickup"

    @classmethod
    def lasting(cls, hold_s: float = 1.5) -> PickUp:
        d = 1.1 + 0.4 + 0.9 + hold_s + 1.0 + 0.3 + 0.9
        keys = ((0.0, NEUTRAL), (1.1, BENT), (1.5, BENT), (2.4, HOLDING), (2.4 + hold_s, HOLDING),
                (d - 1.2, BENT), (d - 0.9, BENT), (d, NEUTRAL))
        return cls(keys=keys, hold_s=hold_s)

    def holding(self, t_s: float) -> bool:
        return 1.3 <= t_s <= self.keys[-1][0] - 1.1

    def rest_xy(self, start: Placement, body: Body) -> tuple[float, float]:
        hands = pose_body(body, start.x_m, start.y_m, start.heading_rad, BENT).hands.mean(axis=0)
        return float(hands[0]), float(hands[1])


@dataclass(frozen=True, slots=True)
class Prop:
    """A small object a person handles (a box picked up from the floor)."""

    size_m: tuple[float, float, float] = (0.32, 0.24, 0.2)
    reflectivity: float = 0.55


@dataclass(frozen=True, slots=True)
class Person:
    """A person with a body and a script.

    Attributes:
        track_id: ground-truth id (from 1).
        body: build and clothes.
        start: placement at t = 0.
        actions: the script, run back to back from t = 0; after the last action the person
            stays in its final posture.
        prop: the object `PickUp` actions handle, if any.
    """

    track_id: int
    body: Body
    start: Placement
    actions: tuple[Action, ...]
    prop: Prop | None = None

    def _timeline(self) -> list[tuple[float, float, Action, Placement]]:
        out, t, place = [], 0.0, self.start
        for a in self.actions:
            d = a.duration_s(place)
            out.append((t, t + d, a, place))
            t += d
            place = a.end(place, self.body)
        return out

    def script_duration_s(self) -> float:
        line = self._timeline()
        return line[-1][1] if line else 0.0

    def state_at(self, t_s: float) -> BodyState:
        """Placement, posture and action at time `t_s` of the recording."""
        line = self._timeline()
        if not line:
            return BodyState(self.start, NEUTRAL, "stand")
        for t0, t1, action, place in line:
            if t_s < t1:
                return action.state(max(t_s - t0, 0.0), place, self.body)
        t0, t1, action, place = line[-1]
        state = action.state(t1 - t0, place, self.body)
        return BodyState(state.place, state.pose, "stand")

    def parts_at(self, t_s: float) -> BodyParts:
        s = self.state_at(t_s)
        return pose_body(self.body, s.place.x_m, s.place.y_m, s.place.heading_rad, s.pose)

    def prop_box_at(self, t_s: float) -> tuple[np.ndarray, float] | None:
        """The prop's box (centre, size, yaw) as (7,) array and whether held, or None.

        Before the first pick-up and after each put-down the prop rests where the first
        `PickUp` finds it; while held it follows the midpoint of the hands.
        """
        if self.prop is None:
            return None
        line = [(t0, t1, a, p) for t0, t1, a, p in self._timeline() if isinstance(a, PickUp)]
        if not line:
            return None
        t0, t1, action, place = line[0]
        sx, sy, sz = self.prop.size_m
        rx, ry = action.rest_xy(place, self.body)
        centre, yaw = np.array([rx, ry, sz / 2]), place.heading_rad
        for t0, t1, a, p in line:
            assert isinstance(a, PickUp)
            if t0 <= t_s <= t1 and a.holding(t_s - t0):
                hands = self.parts_at(t_s).hands.mean(axis=0)
                centre = np.array([hands[0], hands[1], max(sz / 2, hands[2] - 0.02)])
                yaw = self.state_at(t_s).place.heading_rad
        return np.array([*centre, sx, sy, sz, yaw]), self.prop.reflectivity

    def describe(self) -> dict[str, object]:
        return {
            "track_id": self.track_id,
            "body": dataclasses.asdict(self.body),
            "start": dataclasses.asdict(self.start),
            "script": [a.describe() for a in self.actions],
            "script_duration_s": round(self.script_duration_s(), 3),
        }


def plan(track_id: int, body: Body, start_xy: Sequence[float], heading_rad: float, actions: Sequence[Action],
         *, prop: Prop | None = None) -> Person:
    """A person from a start point and an action list (the cases' shorthand)."""
    return Person(track_id, body, Placement(float(start_xy[0]), float(start_xy[1]), float(heading_rad)), tuple(actions), prop)
