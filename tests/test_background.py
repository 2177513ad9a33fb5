"""Background model and floor: learning without a prior map, people kept out, slow adaptation."""

from __future__ import annotations

import numpy as np

from rrtrack.stages.background import BackgroundModel
from rrtrack.stages.floor import estimate_floor, to_floor_frame


def model(**kw) -> BackgroundModel:  # type: ignore[no-untyped-def]
    args = dict(learn_frames=5, margin_m=0.15, margin_per_m=0.01, neighbour_cols=1, adapt_after_s=2.0,
                adapt_tolerance_m=0.1, max_excluded_share=0.25, adapt_unknown_after_s=0.5)
    args.update(kw)
    return BackgroundModel((4, 16), **args)  # type: ignore[arg-type]


def test_person_present_while_learning_stays_foreground() -> None:
    """Pixels on a person in every learning scan stay unknown, so the person is foreground afterwards."""
    bg = model()
    wall = np.full((4, 16), 8.0, np.float32)
    person = np.zeros((4, 16), bool)
    person[:, 5:7] = True
    for _ in range(5):
        img = wall.copy()
        img[person] = 3.0
        bg.learn(img, person)
    assert bg.learned and np.isinf(bg.model_m[person]).all() and (bg.model_m[~person] == 8.0).all()
    row, col = np.array([1, 1], np.int32), np.array([5, 12], np.int32)
    fg = bg.foreground(row, col, np.array([3.0, 8.0], np.float32))
    assert fg.tolist() == [True, False]


def test_model_remembers_where_a_person_stood_while_learning_until_it_adapts() -> None:
    """`person_while_learning` marks the pixels left unknown for a person, and forgets those that adapt."""
    bg = model()
    person = np.zeros((4, 16), bool)
    person[:, 5:7] = True
    for k in range(5):
        img = np.full((4, 16), 8.0, np.float32)
        img[person] = 3.0
        img[0, 12] = np.inf if k % 2 else 8.0  # no return in some scans: not a person's pixel
        bg.learn(img, person)
    assert (bg.person_while_learning == person).all()
    img = np.full((4, 16), 8.0, np.float32)  # the person walked off: the wall shows through
    for _ in range(6):
        bg.adapt(img, np.zeros((4, 16), bool), 0.1)
    assert (bg.model_m[person] == 8.0).all() and not bg.person_while_learning.any()


def test_walker_during_learning_does_not_enter_the_model() -> None:
    """A person crossing a pixel in one of five scans leaves the median at the wall."""
    bg = model()
    for k in range(5):
        img = np.full((4, 16), 8.0, np.float32)
        img[:, k] = 2.0  # moving along the columns
        bg.learn(img, np.zeros((4, 16), bool))
    assert (bg.model_m == 8.0).all()


def test_moved_chair_is_absorbed_but_a_protected_person_is_not() -> None:
    """A new stable range becomes background after adapt_after_s; protected pixels never adapt."""
    bg = model()
    for _ in range(5):
        bg.learn(np.full((4, 16), 8.0, np.float32), np.zeros((4, 16), bool))
    img = np.full((4, 16), 8.0, np.float32)
    img[2, 3] = 4.0  # chair moved in and left there
    img[2, 9] = 4.0  # a person standing still, inside a track's box
    protected = np.zeros((4, 16), bool)
    protected[2, 9] = True
    for _ in range(19):
        bg.adapt(img, protected, 0.1)
    assert bg.model_m[2, 3] == 8.0  # 1.9 s: not yet
    bg.adapt(img, protected, 0.1)
    bg.adapt(img, protected, 0.1)
    assert bg.model_m[2, 3] == 4.0 and bg.model_m[2, 9] == 8.0


def test_foreground_ignores_one_column_of_jitter() -> None:
    """A point nearer than its own pixel but matching a neighbour's background is not foreground."""
    bg = model()
    img = np.full((4, 16), 8.0, np.float32)
    img[:, 8:] = 3.0  # a depth edge between columns 7 and 8
    for _ in range(5):
        bg.learn(img, np.zeros((4, 16), bool))
    fg = bg.foreground(np.array([0, 0], np.int32), np.array([7, 5], np.int32), np.array([3.0, 3.0], np.float32))
    assert fg.tolist() == [False, True]


def test_floor_plane_of_a_tilted_sensor(rng: np.random.Generator) -> None:
    """A floor 1.1 m below a sensor tilted 3 degrees is recovered to 1 cm and 0.3 degrees; heights become metric."""
    tilt = np.deg2rad(3.0)
    xy = rng.uniform(-8, 8, (20000, 2))
    floor = np.column_stack([xy, -1.1 + np.tan(tilt) * xy[:, 0] + rng.normal(0, 0.01, xy.shape[0])])
    table = np.column_stack([rng.uniform(1, 2, (3000, 2)), np.full(3000, -0.35)])  # a table top, higher and smaller
    wall = np.column_stack([np.full(5000, 6.0), rng.uniform(-5, 5, 5000), rng.uniform(-1.1, 1.5, 5000)])
    pts = np.concatenate([floor, table, wall]).astype(np.float32)
    plane = estimate_floor(pts, rng=rng)
    assert abs(plane.sensor_height_m - 1.1 * np.cos(tilt)) < 0.01
    assert np.rad2deg(np.arccos(plane.normal @ np.array([-np.sin(tilt), 0, np.cos(tilt)]))) < 0.3
    heights = to_floor_frame(floor.astype(np.float32), plane.floor_from_sensor)[:, 2]
    assert abs(float(np.median(heights))) < 0.01
