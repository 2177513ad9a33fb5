"""The three weak classifiers and the vote, on hand-built objects seen by an OS1-32-like scan."""

from __future__ import annotations

import numpy as np

from rrtrack.kernels.image import scatter_min
from rrtrack.stages.classify import ABSTAIN, BACKGROUND, PERSON, NormalsParams, SensorView, ShadeParams, ShapeParams, classify
from rrtrack.stages.segments import segment
from rrtrack.stages.voxels import voxelize

HEIGHT_M = 1.2
ROWS, COLS = 32, 1024
ELEV = np.deg2rad(np.linspace(16.6, -16.6, ROWS))
AZIM = np.linspace(-np.pi, np.pi, COLS, endpoint=False)


def _rays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    e, a = np.meshgrid(ELEV, AZIM, indexing="ij")
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
    rows, cols = np.meshgrid(np.arange(ROWS), np.arange(COLS), indexing="ij")
    return d, rows.reshape(-1).astype(np.int32), cols.reshape(-1).astype(np.int32)


def _hit_cylinder(d: np.ndarray, cx: float, cy: float, radius: float, z0: float, z1: float) -> np.ndarray:
    """Ray distances to an upright cylinder (sensor frame), inf where missed."""
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = -2 * (d[:, 0] * cx + d[:, 1] * cy)
    c = cx**2 + cy**2 - radius**2
    disc = b**2 - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    z = t * d[:, 2]
    return np.where((disc > 0) & (t > 0) & (z >= z0) & (z <= z1), t, np.inf)


def _hit_box(d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = lo / d, hi / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((tmax >= tmin) & (tmin > 0), tmin, np.inf)


def _scan(shapes: list[np.ndarray], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hit over shapes + floor; returns points (sensor frame), rows, cols, ranges."""
    d, rows, cols = _rays()
    with np.errstate(divide="ignore"):
        floor = np.where(d[:, 2] < 0, -HEIGHT_M / d[:, 2], np.inf)
    t = np.minimum.reduce([floor, *[s(d) for s in shapes]])
    t = t + rng.normal(0, 0.01, t.shape)
    ok = np.isfinite(t) & (t < 30)
    return (d[ok] * t[ok, None]).astype(np.float32), rows[ok], cols[ok], t[ok].astype(np.float32)


def _classify_scene(shapes: list, keep_xy: tuple[float, float, float, float], rng: np.random.Generator,  # type: ignore[no-untyped-def]
                    *, split_gap_m: float = 0.2):
    pts, rows, cols, rng_m = _scan(shapes, rng)
    image = scatter_min(rows, cols, rng_m, (ROWS, COLS))
    floor = pts.copy()
    floor[:, 2] += HEIGHT_M
    x0, x1, y0, y1 = keep_xy
    roi = (floor[:, 0] > x0) & (floor[:, 0] < x1) & (floor[:, 1] > y0) & (floor[:, 1] < y1) & (floor[:, 2] > 0.1)
    p = floor[roi]
    vox = voxelize(p, None, rows=rows[roi], size_m=0.2, min_points=2, ground_normal_deg=20, ground_max_height_m=0.3)
    objs = segment(vox, p, voxel_size_m=0.2, vertical_step_rad=np.deg2rad(33.2 / 31), min_voxels=3, min_points=15,
                   intensity_sigmas=3, intensity_floor=1, split_min_major_m=0.7, split_gap_m=split_gap_m,
                   azimuth_step_rad=2 * np.pi / COLS)
    view = SensorView(HEIGHT_M, float(ELEV.max()), float(ELEV.min()))
    votes = classify(objs, vox, p, point_range_m=rng_m[roi], point_row=rows[roi], point_col=cols[roi], range_image_m=image,
                     view=view, shape_params=ShapeParams(), normals_params=NormalsParams(), shade_params=ShadeParams())
    return objs, votes


def _person(cx: float, cy: float, top: float = 1.75):  # type: ignore[no-untyped-def]
    """Legs, torso and head as stacked cylinders (sensor frame: floor at -1.2)."""
    f = -HEIGHT_M
    parts = [(cx, cy - 0.1, 0.08, f, f + 0.85), (cx, cy + 0.1, 0.08, f, f + 0.85),
             (cx, cy, 0.19, f + 0.85, f + top - 0.25), (cx, cy, 0.11, f + top - 0.25, f + top)]
    return [lambda d, p=p: _hit_cylinder(d, *p) for p in parts]


def test_standing_person_is_a_person(rng: np.random.Generator) -> None:
    """A 1.75 m person 3 m away: shape and normals say person, shade abstains, label person."""
    objs, votes = _classify_scene(_person(3.0, 0.0), (2.0, 4.0, -1.0, 1.0), rng)
    assert len(objs) == 1
    assert votes.shape[0] == PERSON and votes.normals[0] == PERSON and votes.shade[0] == ABSTAIN
    assert bool(votes.label[0])
    assert 1.6 < votes.top_m[0] < 1.8
    # the lowest beam meets the legs at 1.2 - 3 tan(16.6 deg) = 0.31 m: chopped at the bottom
    assert abs(votes.bottom_m[0] - votes.window_bottom_m[0]) < 0.1 and bool(votes.chopped_bottom[0])
    assert votes.reasons[0] == ""


def test_wall_panel_is_background(rng: np.random.Generator) -> None:
    """A person-sized flat panel (1.8 m x 0.5 m, 3 cm thick): normals vote background, label background."""
    panel = lambda d: _hit_box(d, np.array([3.0, -0.25, -HEIGHT_M]), np.array([3.03, 0.25, 0.6]))  # noqa: E731
    objs, votes = _classify_scene([panel], (2.0, 4.0, -1.0, 1.0), rng)
    assert len(objs) == 1
    assert votes.normals[0] == BACKGROUND
    assert votes.wall_share[0] > NormalsParams().wall_share and votes.thickness_m[0] < NormalsParams().wall_thickness_m
    assert not bool(votes.label[0])


def test_cabinet_corner_is_background(rng: np.random.Generator) -> None:
    """A 0.5 x 0.6 x 1.8 m box seen on its corner: two faces at right angles -> the box test says background."""
    # Seen from the origin, the box's near face (x = 3.0) and side face (y = 0.3) both show.
    box = lambda d: _hit_box(d, np.array([3.0, 0.3, -HEIGHT_M]), np.array([3.5, 0.9, 0.6]))  # noqa: E731
    objs, votes = _classify_scene([box], (2.5, 4.0, 0.0, 1.2), rng)
    assert len(objs) == 1
    assert votes.box_share[0] > NormalsParams().box_share
    assert votes.normals[0] == BACKGROUND and not bool(votes.label[0])


def test_person_half_hidden_behind_a_box_is_judged_on_completed_shape(rng: np.random.Generator) -> None:
    """Behind a 1.0 m box only the upper body shows: shape says no, shade completes it to the floor and says person."""
    box = lambda d: _hit_box(d, np.array([2.0, -0.6, -HEIGHT_M]), np.array([2.3, 0.6, -HEIGHT_M + 1.0]))  # noqa: E731
    objs, votes = _classify_scene([*_person(4.0, 0.0), box], (3.5, 4.5, -1.0, 1.0), rng)
    assert len(objs) == 1
    assert votes.bottom_m[0] > 0.5  # legs hidden
    assert votes.shape[0] == BACKGROUND and "bottom" in votes.reasons[0]
    assert votes.hidden_below_share[0] >= ShadeParams().min_below_share
    assert votes.shade[0] == PERSON and votes.completed_bottom_m[0] == 0.0
    assert votes.normals[0] == PERSON and bool(votes.label[0])


def test_person_chopped_at_close_range_is_a_person(rng: np.random.Generator) -> None:
    """At 1 m the beams see only 0.9-1.5 m above the floor: the shape model judges what the window shows."""
    objs, votes = _classify_scene(_person(1.0, 0.0), (0.5, 1.5, -1.0, 1.0), rng)
    assert len(objs) == 1
    assert bool(votes.chopped_top[0]) and bool(votes.chopped_bottom[0])
    assert votes.shape[0] == PERSON and bool(votes.label[0])


def test_too_tall_object_is_not_a_person(rng: np.random.Generator) -> None:
    """A 2.6 m pillar-like cylinder fails the shape model with the reason stated."""
    pillar = lambda d: _hit_cylinder(d, 5.0, 0.0, 0.2, -HEIGHT_M, 1.4)  # noqa: E731
    objs, votes = _classify_scene([pillar], (4.0, 6.0, -1.0, 1.0), rng)
    assert len(objs) == 1 and votes.shape[0] == BACKGROUND
    assert votes.reasons[0].startswith("top") and "above 2.20" in votes.reasons[0]


def test_two_people_side_by_side_are_split(rng: np.random.Generator) -> None:
    """Two people 0.55 m apart chain into one object, which the valley cut splits into two persons."""
    objs, votes = _classify_scene([*_person(3.0, -0.28), *_person(3.0, 0.27)], (2.0, 4.0, -1.0, 1.0), rng)
    assert len(objs) == 2
    assert votes.label.all()
    assert sorted(round(float(v), 1) for v in objs.centroids[:, 1]) == [-0.3, 0.3]


def _trolley(x0: float, y0: float):  # type: ignore[no-untyped-def]
    """A 0.6 x 1.0 m trolley, 0.95 m tall, its near corner at (x0, y0) (sensor frame)."""
    return lambda d: _hit_box(d, np.array([x0, y0, -HEIGHT_M]), np.array([x0 + 0.6, y0 + 1.0, -HEIGHT_M + 0.95]))


def test_person_beside_a_trolley_is_cut_free_at_the_empty_band(rng: np.random.Generator) -> None:
    """A person 0.25 m from a trolley: the voxels chain them into one object 1.6 m long, too long for a
    person; the band without points between them cuts it, though the trolley is not body-tall."""
    scene = [*_person(3.0, -0.05), _trolley(2.8, 0.39)]
    objs, votes = _classify_scene(scene, (2.0, 4.0, -1.0, 1.5), rng, split_gap_m=0.0)
    assert len(objs) == 1 and not bool(votes.label[0]) and "major" in votes.reasons[0]
    objs, votes = _classify_scene(scene, (2.0, 4.0, -1.0, 1.5), rng)
    assert len(objs) == 2
    person = int(np.argmin(np.abs(objs.centroids[:, 1] + 0.05)))
    assert bool(votes.label[person]) and not bool(votes.label[1 - person])
    assert abs(float(objs.centroids[person, 1]) + 0.05) < 0.05 and float(objs.maxs[1 - person, 1]) > 1.2


def test_an_arm_held_out_leaves_no_empty_band(rng: np.random.Generator) -> None:
    """An arm held out sideways at shoulder height joins the body: no band without points, one person."""
    arm = lambda d: _hit_box(d, np.array([2.95, 0.15, 0.15]), np.array([3.05, 0.75, 0.25]))  # noqa: E731
    objs, votes = _classify_scene([*_person(3.0, 0.0), arm], (2.0, 4.0, -1.0, 1.5), rng)
    assert len(objs) == 1 and bool(votes.label[0])
    assert float(objs.maxs[0, 1]) > 0.7


def _hidden_shares_one_by_one(obj, row, col, near_r, image, k, nearer_m, m):  # type: ignore[no-untyped-def]
    """The shade classifier's boundary shares object by object (as it was computed before it was
    vectorised): the reference the vectorised form must equal exactly."""
    rows, cols = image.shape
    side, below = np.zeros(m), np.zeros(m)
    offs = np.arange(1, k + 1)
    for i in range(m):
        mask = obj == i
        r, c = row[mask].astype(np.int64), col[mask].astype(np.int64)
        if c.max() - c.min() > cols // 2:
            c = np.where(c < cols // 2, c + cols, c)
        limit = near_r[i] - nearer_m
        ur = np.unique(r)
        cmin, cmax = np.full(rows, np.iinfo(np.int64).max), np.full(rows, np.iinfo(np.int64).min)
        np.minimum.at(cmin, r, c)
        np.maximum.at(cmax, r, c)
        left = image[ur[:, None], (cmin[ur][:, None] - offs) % cols]
        right = image[ur[:, None], (cmax[ur][:, None] + offs) % cols]
        side[i] = 0.5 * ((left < limit).any(axis=1).mean() + (right < limit).any(axis=1).mean())
        uc = np.unique(c)
        rmax = np.full(uc.size, -1)
        np.maximum.at(rmax, np.searchsorted(uc, c), r)
        below_rows = rmax[:, None] + offs
        valid = below_rows < rows
        vals = np.where(valid, image[np.minimum(below_rows, rows - 1), uc[:, None] % cols], np.inf)
        has_room = valid.any(axis=1)
        below[i] = (vals < limit).any(axis=1)[has_room].mean() if has_room.any() else 0.0
    return side, below


def test_shade_boundary_shares_equal_the_object_by_object_reference() -> None:
    """Vectorised over objects, the hidden side / below shares are bit for bit the per-object
    ones, on random objects: small and wide, across the azimuth seam, more than half a turn wide,
    reaching the bottom row."""
    from rrtrack.stages.classify import _hidden_shares

    rng = np.random.default_rng(7)
    for _ in range(300):
        rows, cols = int(rng.integers(4, 40)), int(rng.integers(16, 400))
        image = rng.uniform(0.5, 8.0, (rows, cols)).astype(np.float32)
        image[rng.random((rows, cols)) < 0.1] = np.inf
        m = int(rng.integers(1, 6))
        obj, row, col = [], [], []
        for i in range(m):
            n = int(rng.integers(1, 60))
            c0, width = int(rng.integers(0, cols)), int(rng.integers(1, cols))
            obj += [i] * n
            row += rng.integers(0, rows, n).tolist()
            col += ((c0 + rng.integers(0, width, n)) % cols).tolist()
        obj_a, row_a, col_a = np.array(obj), np.array(row, np.int32), np.array(col, np.int32)
        near_r = rng.uniform(0.5, 8.0, m)
        k = int(rng.integers(1, 4))
        got = _hidden_shares(obj_a, row_a, col_a, near_r, image, ShadeParams(boundary_px=k, nearer_m=0.3), m)
        want = _hidden_shares_one_by_one(obj_a, row_a, col_a, near_r, image, k, 0.3, m)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
