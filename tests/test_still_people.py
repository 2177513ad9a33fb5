"""People who never move (issue 15): the stages that must keep them.

* A seated person (with their chair) passes the shape model's seated alternative; an empty
  chair, a board and a cabinet-sized box do not.
* A head cut off from its body by the intensity rule (skin against a dark shirt, one or two
  voxels at range) rejoins the body instead of being dropped as a fragment.
"""

from __future__ import annotations

import numpy as np

from rrtrack.stages.classify import ShapeParams, seated_test, shape_test
from rrtrack.stages.segments import segment
from rrtrack.stages.voxels import voxelize


def _extents(top: float, bottom: float, major: float, minor: float, thickness: float):  # type: ignore[no-untyped-def]
    a = lambda v: np.array([v], np.float64)  # noqa: E731
    # a window the beams do not limit: top far above, bottom at the floor
    return a(top), a(bottom), a(major), a(minor), a(thickness), a(4.0), a(0.0)


def test_seated_person_passes_the_shape_model() -> None:
    """Head 1.2 m above the floor, knees and chair 0.8 m deep: the upright model says no, the seated one yes."""
    votes, reasons, seated = shape_test(*_extents(1.2, 0.3, 0.8, 0.5, 0.1), ShapeParams(seated=True))
    assert votes[0] == 1 and bool(seated[0]) and reasons[0] == ""
    off, why, _ = shape_test(*_extents(1.2, 0.3, 0.8, 0.5, 0.1), ShapeParams(seated=False))
    assert off[0] == 0 and why[0]  # the upright model alone rejects a seated height


def test_empty_chair_board_and_counter_are_not_seated_people() -> None:
    p = ShapeParams()
    assert not seated_test(*_extents(1.0, 0.05, 0.6, 0.55, 0.12), p)[0]  # office chair, backrest at 1.0 m
    assert not seated_test(*_extents(1.3, 0.05, 0.5, 0.05, 0.02), p)[0]  # a board: a sheet
    assert not seated_test(*_extents(1.05, 0.05, 2.0, 0.6, 0.25), p)[0]  # a counter: too long


def test_standing_person_is_still_upright() -> None:
    votes, reasons, _ = shape_test(*_extents(1.75, 0.1, 0.5, 0.3, 0.08), ShapeParams())
    assert votes[0] == 1 and reasons[0] == ""


def _body_with_bright_head(rng: np.random.Generator, head_points: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A 0.3 m wide body seen at range: dark torso and legs (intensity 6-20) to 1.15 m, a head and
    shoulders of a few bright points (intensity 29) above, as a sensor 7-8 m away sees it."""
    zs = np.arange(0.1, 1.2, 0.14)
    body = np.array([[7.0 + rng.normal(0, 0.005), y, z] for z in zs for y in np.linspace(-0.15, 0.15, 6)])
    inten = np.where(body[:, 2] > 0.9, 6.0, 18.0) + rng.normal(0, 1.0, body.shape[0])
    head = np.array([[7.0, y, z] for z in (1.27, 1.41) for y in np.linspace(-0.05, 0.05, head_points // 2)])
    pts = np.vstack([body, head]).astype(np.float32)
    return pts, np.concatenate([inten, 29.0 + rng.normal(0, 1.0, head.shape[0])]).astype(np.float32)


def _segment(pts: np.ndarray, inten: np.ndarray, *, attach: bool):  # type: ignore[no-untyped-def]
    vox = voxelize(pts, inten, rows=None, size_m=0.2, min_points=2, ground_normal_deg=20.0, ground_max_height_m=0.05)
    return segment(vox, pts, voxel_size_m=0.2, vertical_step_rad=np.deg2rad(1.07), min_voxels=3, min_points=15,
                   intensity_sigmas=3.0, intensity_floor=1.0, attach_fragments=attach)


def test_head_cut_off_by_intensity_rejoins_the_body() -> None:
    pts, inten = _body_with_bright_head(np.random.default_rng(0))
    without = _segment(pts, inten, attach=False)
    with_ = _segment(pts, inten, attach=True)
    assert len(without) == 1 and len(with_) == 1
    assert without.maxs[0, 2] < 1.2  # the head was dropped as a fragment
    assert with_.maxs[0, 2] > 1.35  # now part of the body


def test_lone_fragment_stays_dropped() -> None:
    """A fragment touching no object is no object (min_voxels still holds)."""
    pts, inten = _body_with_bright_head(np.random.default_rng(1))
    stray = np.array([[5.0, 2.0, 1.0], [5.01, 2.0, 1.02], [5.0, 2.01, 1.01]], np.float32)
    objs = _segment(np.vstack([pts, stray]), np.concatenate([inten, [50.0, 50.0, 50.0]]).astype(np.float32), attach=True)
    assert len(objs) == 1
    assert np.all(objs.point_object[-3:] == -1)



def _learning_exclusions(sensor_name: str) -> tuple[float, float]:
    """Shares of a person-sized cabinet's and of a standing person's pixels the voting method
    leaves out of the background it learns (`person_while_learning`)."""
    from rrtrack.methods import make_method
    from rrtrack.sim.cases import office, office_furniture
    from rrtrack.sim.people import Body, plan, stand
    from rrtrack.sim.raycast import FURNITURE_LABEL_BASE, person_label
    from rrtrack.sim.scene import Scenario
    from rrtrack.sim.sensors import sensor_by_name
    from rrtrack.sim.simulate import simulate
    from rrtrack.stages.rangeimage import pixels

    # The office's cabinet (0.5 x 1.0 x 1.9 m by the wall, 5.4 m away; sim case 6): seen by a
    # VLP-16, shape and shade vote for a person in every learning scan, the normals (flat faces)
    # against in three of four. And a person standing from the first scan.
    furniture = office_furniture()
    assert furniture[3].name == "cabinet"
    person = plan(1, Body.random(np.random.default_rng(3)), (3.0, 1.0), 2.5, [stand(3.0)])
    scenario = Scenario("test", "cabinet and a standing person", sensor_by_name(sensor_name), 0, 1.0, office(),
                        furniture=furniture, people=(person,))
    cab_label = FURNITURE_LABEL_BASE + 3
    method = make_method("voting")
    last = None
    for last in simulate(scenario, stop=6):
        method.process(last.frame)
    assert last is not None and method.background is not None and method.background.learned
    row, col = pixels(last.frame, method.geometry)
    plw = method.background.person_while_learning[row, col]
    return float(plw[last.label == cab_label].mean()), float(plw[last.label == person_label(1)].mean())


def test_person_sized_cabinet_is_learned_into_the_background() -> None:
    """Only objects the shape and the normals both call a person are kept out of the background
    while it is learned. A cabinet the majority calls one (shape and shade for, normals against)
    was kept out before: its pixels stayed unknown, every return there foreground, and once a
    walker's track passed it the track held it for good (split runs of sim case 6, VLP-16). A
    person standing from the first scan is still kept out, and so found from the start."""
    cab, person = _learning_exclusions("vlp-16")
    assert cab < 0.05
    assert person > 0.5


def _objects_of(point_object: np.ndarray, m: int):  # type: ignore[no-untyped-def]
    from rrtrack.stages.segments import Objects

    f = np.float32
    z = np.zeros((m, 3), f)
    return Objects(np.zeros(0, np.int32), point_object.astype(np.int32), z, z, z, np.ones(m, np.int32),
                   np.ones(m, np.int32), np.ones(m, f), np.ones(m, f), np.zeros(m, f), np.ones(m, f), np.zeros((m, 3, 3), f))


def test_pieces_of_a_wall_see_nothing_behind_them_a_person_does() -> None:
    """`surface_pieces` on a range image: a wall 4 m away seen obliquely (range growing 2 cm a
    column), a piece of it cut out (0), the same with something nearer hiding its right side (1),
    a person 2.5 m away in front of it (2), and a person with a nearer thing at their right (3)."""
    from rrtrack.tracking.evidence import surface_pieces

    rows, cols = 8, 200
    image = np.tile(4.0 + 0.02 * np.arange(cols, dtype=np.float32), (rows, 1))
    pieces = {0: range(20, 32), 1: range(60, 72), 2: range(110, 118), 3: range(150, 158)}
    image[:, 72:80] = 2.0  # nearer than the wall, right of piece 1
    image[:, 110:118] = 2.5 + 0.01 * np.arange(8)  # person 2
    image[:, 150:158] = 2.5  # person 3 ...
    image[:, 158:165] = 1.5  # ... with something nearer at their right
    image[:, 109] = 3.2  # a mixed return at person 2's left edge
    row, col, obj = [], [], []
    for j, cs in pieces.items():
        for r in range(rows):
            for c in cs:
                row.append(r), col.append(c), obj.append(j)
    row_a, col_a = np.array(row), np.array(col)
    flagged = surface_pieces(_objects_of(np.array(obj), 4), row_a, col_a, image)
    assert flagged.tolist() == [True, True, False, False]


def test_surface_pieces_across_the_azimuth_seam() -> None:
    """An object across column 0 is one run of columns, not one spanning the whole turn."""
    from rrtrack.tracking.evidence import surface_pieces

    rows, cols = 4, 100
    image = np.full((rows, cols), 5.0, np.float32)
    cs = [97, 98, 99, 0, 1, 2]
    image[:, cs] = 2.0  # a person across the seam, the wall behind
    row = np.repeat(np.arange(rows), len(cs))
    col = np.tile(cs, rows)
    assert not surface_pieces(_objects_of(np.zeros(row.size), 1), row, col, image)[0]
    image[:, cs] = 5.0  # now a piece of the wall
    assert surface_pieces(_objects_of(np.zeros(row.size), 1), row, col, image)[0]
