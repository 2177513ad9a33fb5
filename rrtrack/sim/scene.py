"""What a simulated recording contains: a room, furniture, moving objects and people.

World frame: floor at z = 0, z up, the sensor at (0, 0, sensor height) looking along +x.
The sensor frame of the recording is this frame shifted down by the sensor height, so the
floor appears at z = -height, as in a real sensor's clouds.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from rrtrack.sim.people import Person
from rrtrack.sim.sensors import LidarModel


@dataclass(frozen=True, slots=True)
class Box:
    """A box standing upright, turned by `yaw_rad` about z.

    Attributes:
        centre_m: (x, y, z) of the box centre, world frame.
        size_m: full lengths along the box's own x, y and z.
        yaw_rad: rotation about z.
        reflectivity: diffuse reflectivity 0..1.
    """

    centre_m: tuple[float, float, float]
    size_m: tuple[float, float, float]
    yaw_rad: float = 0.0
    reflectivity: float = 0.5

    def row(self) -> np.ndarray:
        """float64 (15,) the box in the ray caster's layout (centre, axes rows, half sizes)."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        return np.concatenate([self.centre_m, axes.ravel(), np.asarray(self.size_m) / 2.0])


def floor_box(x: float, y: float, size: tuple[float, float, float], yaw_rad: float = 0.0, refl: float = 0.5,
              z0: float = 0.0) -> Box:
    """A box whose bottom is at height `z0` (on the floor by default)."""
    return Box((x, y, z0 + size[2] / 2.0), size, yaw_rad, refl)


@dataclass(frozen=True, slots=True)
class Room:
    """A closed rectangular room around the sensor (x, y bounds relative to it)."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float
    height_m: float = 2.8
    floor_reflectivity: float = 0.22
    wall_reflectivity: float = 0.65
    ceiling_reflectivity: float = 0.75

    SURFACES = ("floor", "wall_x_min", "wall_x_max", "wall_y_min", "wall_y_max", "ceiling")

    def planes(self) -> np.ndarray:
        """float64 (6, 4) floor, walls x_min, x_max, y_min, y_max, ceiling as (n, d)."""
        return np.array([
            [0.0, 0.0, 1.0, 0.0],
            [1.0, 0.0, 0.0, self.x_min_m],
            [1.0, 0.0, 0.0, self.x_max_m],
            [0.0, 1.0, 0.0, self.y_min_m],
            [0.0, 1.0, 0.0, self.y_max_m],
            [0.0, 0.0, 1.0, self.height_m],
        ])

    def reflectivities(self) -> np.ndarray:
        w = self.wall_reflectivity
        return np.array([self.floor_reflectivity, w, w, w, w, self.ceiling_reflectivity])

    @property
    def size_m(self) -> tuple[float, float]:
        return self.x_max_m - self.x_min_m, self.y_max_m - self.y_min_m


@dataclass(frozen=True, slots=True)
class Furniture:
    """A static object made of boxes (desk, cabinet, chair, the occluding panel)."""

    name: str
    kind: str
    boxes: tuple[Box, ...]


def desk(name: str, x: float, y: float, yaw_rad: float = 0.0, *, size: tuple[float, float] = (1.4, 0.7)) -> Furniture:
    """A desk: 0.75 m top on two side panels and a modesty panel, open below."""
    lx, ly = size
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)

    def at(u: float, v: float) -> tuple[float, float]:
        return x + c * u - s * v, y + s * u + c * v

    top = floor_box(*at(0, 0), (lx, ly, 0.03), yaw_rad, 0.45, z0=0.72)
    left = floor_box(*at(-lx / 2 + 0.015, 0), (0.03, ly, 0.72), yaw_rad, 0.45)
    right = floor_box(*at(lx / 2 - 0.015, 0), (0.03, ly, 0.72), yaw_rad, 0.45)
    back = floor_box(*at(0, ly / 2 - 0.05), (lx - 0.06, 0.02, 0.4), yaw_rad, 0.45, z0=0.3)
    return Furniture(name, "furniture", (top, left, right, back))


def cabinet(name: str, x: float, y: float, size: tuple[float, float, float], yaw_rad: float = 0.0, *,
            kind: str = "furniture", refl: float = 0.5) -> Furniture:
    """A closed box standing on the floor (cabinet, shelf, the occluding panel, a pillar)."""
    return Furniture(name, kind, (floor_box(x, y, size, yaw_rad, refl),))


def chair(name: str, x: float, y: float, facing_rad: float) -> Furniture:
    """An office chair whose seat centre is at (x, y), seat top 0.46 m, backrest behind."""
    c, s = math.cos(facing_rad), math.sin(facing_rad)
    seat = floor_box(x, y, (0.46, 0.46, 0.06), facing_rad, 0.15, z0=0.40)
    back = floor_box(x - 0.25 * c, y - 0.25 * s, (0.05, 0.44, 0.5), facing_rad, 0.15, z0=0.5)
    post = floor_box(x, y, (0.06, 0.06, 0.4), facing_rad, 0.3)
    base = floor_box(x, y, (0.55, 0.55, 0.06), facing_rad + math.pi / 4, 0.1)
    return Furniture(name, "chair", (seat, back, post, base))


class Mover(Protocol):
    """A moving object that is not a person (not in the person ground truth)."""

    name: str
    kind: str

    def boxes_at(self, t_s: float) -> tuple[Box, ...]: ...

    def describe(self) -> dict[str, object]: ...


@dataclass(frozen=True, slots=True)
class Trolley:
    """A pushed trolley (no visible pusher) going back and forth along waypoints.

    Two shelves on four posts with a push handle: 0.9 m long, 0.55 m wide, 0.95 m tall.
    """

    name: str
    waypoints: tuple[tuple[float, float], ...]
    speed_mps: float = 0.7
    start_s: float = 0.0
    pause_s: float = 1.5
    kind: str = "trolley"

    def _pose(self, t_s: float) -> tuple[float, float, float]:
        pts = np.asarray(self.waypoints, np.float64)
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        length = float(cum[-1])
        leg_s = length / self.speed_mps
        cycle = 2.0 * (leg_s + self.pause_s)
        u = max(0.0, t_s - self.start_s) % cycle
        if u < leg_s:
            d, sign = u * self.speed_mps, 1.0
        elif u < leg_s + self.pause_s:
            d, sign = length, 1.0
        elif u < 2 * leg_s + self.pause_s:
            d, sign = length - (u - leg_s - self.pause_s) * self.speed_mps, -1.0
        else:
            d, sign = 0.0, -1.0
        x, y = np.interp(d, cum, pts[:, 0]), np.interp(d, cum, pts[:, 1])
        k = min(int(np.searchsorted(cum, d, side="right")) - 1, len(pts) - 2)
        seg = pts[k + 1] - pts[k]
        yaw = math.atan2(seg[1], seg[0]) + (0.0 if sign > 0 else math.pi)  # pushed from behind both ways
        return float(x), float(y), yaw

    def boxes_at(self, t_s: float) -> tuple[Box, ...]:
        x, y, yaw = self._pose(t_s)
        c, s = math.cos(yaw), math.sin(yaw)
        out = [
            floor_box(x, y, (0.9, 0.55, 0.03), yaw, 0.5, z0=0.15),
            floor_box(x, y, (0.9, 0.55, 0.03), yaw, 0.5, z0=0.75),
            floor_box(x, y, (0.6, 0.4, 0.25), yaw, 0.35, z0=0.78),  # a load on the top shelf
        ]
        for u in (-0.43, 0.43):
            for v in (-0.255, 0.255):
                out.append(floor_box(x + c * u - s * v, y + s * u + c * v, (0.03, 0.03, 0.78), yaw, 0.6, z0=0.02))
        hx, hy = x - c * 0.45, y - s * 0.45  # handle at the back, towards where it is pushed from
        out.append(floor_box(hx, hy, (0.03, 0.55, 0.03), yaw, 0.6, z0=0.95))
        return tuple(out)

    def describe(self) -> dict[str, object]:
        return {"name": self.name, "kind": self.kind, "waypoints": [list(w) for w in self.waypoints],
                "speed_mps": self.speed_mps}


@dataclass(frozen=True, slots=True)
class Door:
    """A door leaf hinged at `hinge_xy`, swinging between `closed_rad` and `open_rad`.

    `cycles` lists (start_s, period_s): each cycle opens in a quarter period, stays open half a
    period and closes in the last quarter.
    """

    name: str
    hinge_xy: tuple[float, float]
    closed_rad: float
    open_rad: float
    cycles: tuple[tuple[float, float], ...]
    width_m: float = 0.9
    kind: str = "door"

    def angle_at(self, t_s: float) -> float:
        w = 0.0
        for start, period in self.cycles:
            u = (t_s - start) / period
            if 0.0 <= u <= 1.0:
                w = min(1.0, 4.0 * u, 4.0 * (1.0 - u))
                w = w * w * (3.0 - 2.0 * w)
        return self.closed_rad + (self.open_rad - self.closed_rad) * w

    def boxes_at(self, t_s: float) -> tuple[Box, ...]:
        a = self.angle_at(t_s)
        cx = self.hinge_xy[0] + 0.5 * self.width_m * math.cos(a)
        cy = self.hinge_xy[1] + 0.5 * self.width_m * math.sin(a)
        return (floor_box(cx, cy, (self.width_m, 0.04, 2.05), a, 0.55, z0=0.01),)

    def describe(self) -> dict[str, object]:
        return {"name": self.name, "kind": self.kind, "hinge_xy": list(self.hinge_xy), "cycles": [list(c) for c in self.cycles]}


@dataclass(frozen=True, slots=True)
class Scenario:
    """Everything needed to render a recording, deterministic given its fields.

    Attributes:
        case: case name (see `rrtrack.sim.cases`).
        description: one line on what happens.
        sensor: the LiDAR and its mounting height.
        seed: seed of the scenario's and the measurement noise's random streams.
        duration_s: recording length.
        room: the room around the sensor.
        furniture: static objects.
        movers: moving objects that are not people.
        people: the people, each with a script.
        tracked_id: for case 6, the track id of the one person to be tracked.
        highlight_s: a representative moment (what `--picture` shows by default).
    """

    case: str
    description: str
    sensor: LidarModel
    seed: int
    duration_s: float
    room: Room
    furniture: tuple[Furniture, ...] = ()
    movers: tuple[Trolley | Door, ...] = ()
    people: tuple[Person, ...] = ()
    tracked_id: int | None = None
    highlight_s: float = 0.0
    notes: tuple[str, ...] = field(default=())

    @property
    def frame_count(self) -> int:
        return max(1, int(round(self.duration_s * self.sensor.rate_hz)))

    def describe(self) -> dict[str, object]:
        """The scenario as a JSON-ready dict (the recording's metadata message)."""
        return {
            "case": self.case,
            "description": self.description,
            "sensor": self.sensor.describe(),
            "seed": self.seed,
            "duration_s": self.duration_s,
            "frames": self.frame_count,
            "room": dataclasses.asdict(self.room),
            "world_to_sensor": {"translation_m": [0.0, 0.0, -self.sensor.height_m]},
            "furniture": [{"name": f.name, "kind": f.kind, "boxes": [dataclasses.asdict(b) for b in f.boxes]}
                          for f in self.furniture],
            "moving_objects": [m.describe() for m in self.movers]
            + [{"name": f"prop_of_{p.track_id}", "kind": "carried_box"} for p in self.people if p.prop is not None],
            "people": [p.describe() for p in self.people],
            "tracked_id": self.tracked_id,
            "notes": list(self.notes),
        }
