"""Shared fixtures: synthetic frames and the location of the real captures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rrtrack.types import Frame

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared_data(*parts: str) -> Path:
    """A path under ../shared/data, skipping the test cleanly when it is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real capture not available: {path}")
    return path


def organized_frame(rng: np.random.Generator, *, rows: int = 8, cols: int = 64, index: int = 0, drop: float = 0.2) -> Frame:
    """An Ouster-like organized frame with a fraction of no-return pixels removed."""
    n = rows * cols
    keep = np.flatnonzero(rng.random(n) > drop)
    xyz = rng.uniform(-20, 20, (keep.size, 3)).astype(np.float32)
    return Frame(
        stamp_ns=1_700_000_000_000_000_000 + index * 100_000_000,
        frame_id="os_sensor",
        index=index,
        points_xyz=xyz,
        intensity=rng.uniform(0, 3000, keep.size).astype(np.float32),
        ring=(keep // cols).astype(np.uint16),
        point_time_s=((keep % cols) * (0.1 / cols)).astype(np.float32),
        shape=(rows, cols),
        row=(keep // cols).astype(np.uint16),
        col=(keep % cols).astype(np.uint16),
    )


def unorganized_frame(rng: np.random.Generator, *, n: int = 500, index: int = 0, rings: int = 16) -> Frame:
    """A Velodyne-like unorganized frame with ring and per-point time."""
    return Frame(
        stamp_ns=1_700_000_000_000_000_000 + index * 100_000_000,
        frame_id="velodyne",
        index=index,
        points_xyz=rng.uniform(-20, 20, (n, 3)).astype(np.float32),
        intensity=rng.uniform(0, 255, n).astype(np.float32),
        ring=rng.integers(0, rings, n).astype(np.uint16),
        point_time_s=np.sort(rng.uniform(0, 0.1, n)).astype(np.float32),
    )


def assert_same_frame(a: Frame, b: Frame, *, atol: float = 0.0, absent_in_b: tuple[str, ...] = ()) -> None:
    """Points and every optional attribute agree, presence included (time to 1 us, since encodings round it).

    `absent_in_b` names attributes `a` has and `b` must lack (a format that cannot carry them);
    the caller says why in a comment. Anything else missing on one side only is a failure.
    """
    optional = ("intensity", "ring", "row", "col", "point_time_s")
    unknown = set(absent_in_b) - set(optional)
    assert not unknown, f"absent_in_b names no optional attribute: {sorted(unknown)}"
    np.testing.assert_allclose(a.points_xyz, b.points_xyz, atol=atol)
    assert a.stamp_ns == b.stamp_ns
    assert a.shape == b.shape
    for name in optional:
        x, y = getattr(a, name), getattr(b, name)
        if name in absent_in_b:
            assert x is not None and y is None, f"{name}: expected present in a and absent in b"
            continue
        assert (x is None) == (y is None), f"{name}: present in {'a' if x is not None else 'b'} only"
        if x is not None:
            tol = 1e-6 if name == "point_time_s" else atol
            np.testing.assert_allclose(x, y, atol=tol, err_msg=name)


def processes_gone(pids: list[int], timeout_s: float = 10.0) -> bool:
    """True once none of `pids` is alive (zombies count as gone), within `timeout_s`."""
    import time

    import psutil

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not [p for p in pids if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]:
            return True
        time.sleep(0.1)
    return False


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)
