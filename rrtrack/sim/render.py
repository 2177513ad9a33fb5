"""Pictures of one simulated sweep: top view, side view and each person as the sensor sees them.

Points are coloured by what they hit (each person its own colour, movers purple, mixed pixels
orange, the room grey); ground-truth boxes are drawn in the person's colour. The close-ups
project a person's neighbourhood onto the plane facing the sensor and draw the heights of the
top and bottom beams at the person's distance, so vertical-FOV chopping can be checked by eye.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rrtrack.errors import MissingDependencyError
from rrtrack.sim.raycast import (
    FURNITURE_LABEL_BASE,
    LABEL_MIXED,
    MOVER_LABEL_BASE,
    PERSON_LABEL_BASE,
    PROP_LABEL_BASE,
    person_label,
)
from rrtrack.sim.scene import Scenario
from rrtrack.sim.simulate import SimFrame

_PERSON_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b")


def _colours(scenario: Scenario, label: np.ndarray) -> np.ndarray:
    """An RGBA colour per point from its label."""
    from matplotlib.colors import to_rgba

    out = np.tile(np.array(to_rgba("#b0b0b0", 0.35)), (len(label), 1))
    out[label == 0] = to_rgba("#c8b68a", 0.35)  # floor
    furniture = (label >= FURNITURE_LABEL_BASE) & (label < MOVER_LABEL_BASE)
    out[furniture] = to_rgba("#606060", 0.5)
    for i, f in enumerate(scenario.furniture):
        if f.kind == "occluder":
            out[label == FURNITURE_LABEL_BASE + i] = to_rgba("#7a4a1a", 0.7)
    out[(label >= MOVER_LABEL_BASE) & (label < PERSON_LABEL_BASE)] = to_rgba("#a040c0", 0.9)
    out[(label >= PROP_LABEL_BASE) & (label < PERSON_LABEL_BASE)] = to_rgba("#e040a0", 0.9)
    out[label == LABEL_MIXED] = to_rgba("#ffa500", 0.9)
    for p in scenario.people:
        out[label == person_label(p.track_id)] = to_rgba(_PERSON_COLOURS[(p.track_id - 1) % len(_PERSON_COLOURS)], 1.0)
    return out


def draw_frame(scenario: Scenario, sim: SimFrame, path: str | Path) -> Path:
    """Write a PNG of one sweep (top view, side view, one close-up per person).

    Raises:
        MissingDependencyError: matplotlib is not installed.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.patches import Rectangle
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise MissingDependencyError("--picture", "matplotlib is needed for pictures", "pip install matplotlib") from exc

    sensor, xyz, label = scenario.sensor, sim.frame.points_xyz, sim.label
    colours = _colours(scenario, label)
    is_person = label >= PERSON_LABEL_BASE
    n_people = len(scenario.people)
    fig = plt.figure(figsize=(16, 10), dpi=100)
    grid = fig.add_gridspec(2, max(3, n_people), height_ratios=(1.25, 1.0))
    top = fig.add_subplot(grid[0, : max(3, n_people) // 2 + 1])
    side = fig.add_subplot(grid[0, max(3, n_people) // 2 + 1:])
    room = scenario.room

    order = np.argsort(is_person, kind="stable")  # people drawn last, on top
    top.scatter(xyz[order, 0], xyz[order, 1], s=np.where(is_person[order], 3.0, 0.6), c=colours[order], linewidths=0)
    top.add_patch(Rectangle((room.x_min_m, room.y_min_m), *room.size_m, fill=False, ec="k", lw=0.8))
    top.plot([0], [0], marker="^", color="k", ms=9)
    side.scatter(xyz[order, 0], xyz[order, 2], s=np.where(is_person[order], 3.0, 0.6), c=colours[order], linewidths=0)
    side.axhline(-sensor.height_m, color="#c8b68a", lw=0.8)
    side.plot([0], [0], marker=">", color="k", ms=9)
    # Beam fan in the side view: where the top and bottom beams run.
    far = room.x_max_m
    for el in (max(sensor.elevations_deg), min(sensor.elevations_deg)):
        side.plot([0, far], [0, far * np.tan(np.deg2rad(el))], color="k", lw=0.5, ls=":")
    for truth in sim.truth.people:
        colour = _PERSON_COLOURS[(truth.track_id - 1) % len(_PERSON_COLOURS)]
        (cx, cy, cz), (lx, ly, lz) = truth.centre_m, truth.size_m
        top.add_patch(Rectangle((cx - lx / 2, cy - ly / 2), lx, ly, fill=False, ec=colour, lw=1.4))
        top.annotate(f"{truth.track_id}", (cx + lx / 2, cy + ly / 2), color=colour, fontsize=10, weight="bold")
        side.add_patch(Rectangle((cx - lx / 2, cz - lz / 2), lx, lz, fill=False, ec=colour, lw=1.4))
    top.set_aspect("equal")
    top.set_xlim(room.x_min_m - 0.3, room.x_max_m + 0.3)
    top.set_ylim(room.y_min_m - 0.3, room.y_max_m + 0.3)
    top.set_title("top view (sensor frame, x forward)")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    side.set_aspect("equal")
    side.set_xlim(room.x_min_m - 0.3, room.x_max_m + 0.3)
    side.set_ylim(-sensor.height_m - 0.2, room.height_m - sensor.height_m + 0.2)
    side.set_title("side view (x-z)")
    side.set_xlabel("x [m]")
    side.set_ylabel("z [m]")

    for k, truth in enumerate(sim.truth.people):
        ax = fig.add_subplot(grid[1, k])
        colour = _PERSON_COLOURS[(truth.track_id - 1) % len(_PERSON_COLOURS)]
        c, size = np.asarray(truth.centre_m), np.asarray(truth.size_m)
        rho = float(np.hypot(c[0], c[1]))
        u = c[:2] / max(rho, 1e-9)
        t_axis = np.array([-u[1], u[0]])
        lo, hi = c - size / 2 - 0.5, c + size / 2 + 0.5
        near = np.all((xyz >= lo) & (xyz <= hi), axis=1)
        tang = xyz[near, :2] @ t_axis
        ax.scatter(tang, xyz[near, 2], s=np.where(is_person[near], 6.0, 2.0), c=colours[near], linewidths=0)
        corners = np.array([[c[0] + sx * size[0] / 2, c[1] + sy * size[1] / 2] for sx in (-1, 1) for sy in (-1, 1)])
        ct = corners @ t_axis
        ax.add_patch(Rectangle((ct.min(), c[2] - size[2] / 2), ct.max() - ct.min(), size[2], fill=False, ec=colour, lw=1.4))
        mine = label == person_label(truth.track_id)
        # Beam heights at the person's nearest return (or the box's near edge when unseen).
        near_rho = (float(np.hypot(xyz[mine, 0], xyz[mine, 1]).min()) if mine.any()
                    else max(rho - size[:2].max() / 2, 0.0))
        for fn, name in ((sensor.top_beam_height_m, "top beam"), (sensor.bottom_beam_height_m, "bottom beam")):
            z = float(fn(near_rho)) - sensor.height_m
            ax.axhline(z, color="k", lw=0.6, ls="--")
            ax.annotate(name, (ct.max() + 0.05, z), fontsize=7, va="bottom")
        ax.set_aspect("equal")
        ax.set_xlim(ct.min() - 0.6, ct.max() + 0.6)
        ax.set_ylim(-sensor.height_m - 0.1, c[2] + size[2] / 2 + 0.4)
        ax.set_title(f"person {truth.track_id}{'' if truth.tracked else ' (not tracked)'}: {rho:.1f} m, "
                     f"{truth.action}, {truth.visible_points} pts", fontsize=9, color=colour)
        ax.set_xlabel("across the line of sight [m]")
        ax.set_ylabel("z [m]")
    fig.suptitle(f"{scenario.case} / {sensor.name} / seed {scenario.seed} / frame {sim.frame.index} "
                 f"(t = {sim.frame.index / sensor.rate_hz:.1f} s): {scenario.description}", fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out
