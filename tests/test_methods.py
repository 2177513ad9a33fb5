"""The methods side by side: the registry, the typed records each returns, and the Python API of the run loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import rrtrack
from rrtrack.errors import ConfigError
from rrtrack.methods import METHODS, HybridMethod, SvmMethod, VotingMethod, make_method
from rrtrack.types import METHOD_NAMES, FrameResult, SvmRecords, VotingRecords

SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "case1_os1-32_0.7s.mcap"


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 s of one person walking (simulated case 1, OS1-32): long enough for tracks to be confirmed."""
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.record import write_recording
    from rrtrack.sim.sensors import os1_32

    path = tmp_path_factory.mktemp("walk") / "case1.mcap"
    write_recording(build_case("case1", os1_32(), seed=0, duration_s=4.0), path)
    return path


def test_registry_lists_the_three_methods_by_name() -> None:
    """voting, svm and hybrid, each a class on the shared base with its own name."""
    assert tuple(METHODS) == METHOD_NAMES == ("voting", "svm", "hybrid")
    for name, cls in zip(METHOD_NAMES, (VotingMethod, SvmMethod, HybridMethod)):
        method = make_method(name)
        assert type(method) is cls and method.name == name


def test_unknown_method_and_misplaced_model_are_config_errors() -> None:
    """An unknown name, or --svm-model for another method, is refused with the option named."""
    with pytest.raises(ConfigError, match="unknown method 'dbscan'.*known: voting, svm, hybrid"):
        make_method("dbscan")
    with pytest.raises(ConfigError, match="--svm-model.*only used by --method svm, not hybrid"):
        make_method("hybrid", svm_model="x.npz")


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_each_method_returns_its_own_typed_records(name: str) -> None:
    """Every result names its method; voting and hybrid carry VotingRecords, svm SvmRecords, all indexing the frame."""
    results = list(rrtrack.track(SAMPLE, name))
    assert len(results) == 7 and [r.frame.index for r in results] == list(range(7))
    for r in results:
        assert isinstance(r, FrameResult) and r.method == name
        if r.records is None:  # waiting for the floor: no stage ran, and the result says why
            assert any("no floor found yet" in w for w in r.warnings)
            continue
        expected = SvmRecords if name == "svm" else VotingRecords
        assert type(r.records) is expected and r.records.kind == ("svm" if name == "svm" else "voting")
        assert (r.svm is r.records) == (name == "svm") and (r.voting is r.records) == (name != "svm")
        index = r.records.kept if isinstance(r.records, SvmRecords) else r.records.roi_index
        assert index.dtype == np.int32 and (index.size == 0 or int(index.max()) < len(r.frame))
    assert any(r.records is not None for r in results)


def test_background_learning_is_the_voting_records_own() -> None:
    """The first scans of a voting run learn the background; an svm result never says it does."""
    voting = list(rrtrack.track(SAMPLE, "voting"))
    svm = list(rrtrack.track(SAMPLE, "svm"))
    assert [r.background_learning for r in voting if r.records is not None][:2] == [True, True]
    assert not any(r.background_learning for r in svm)


def test_track_takes_a_reader_a_method_object_a_range_and_sinks() -> None:
    """An opened source, a configured method, frames A:B and a sink that sees each result before it is yielded."""
    seen: list[FrameResult] = []

    class Collect:
        def write(self, result: FrameResult) -> None:
            seen.append(result)

    method = rrtrack.make_method("voting", rrtrack.load_config())
    out = list(rrtrack.track(rrtrack.open_source(SAMPLE), method, frames="2:5", sinks=[Collect()]))
    assert [r.frame.index for r in out] == [2, 3, 4] and [id(r) for r in seen] == [id(r) for r in out]


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_the_same_frames_give_the_same_tracks_through_track_and_run(name: str, walk: Path, tmp_path: Path) -> None:
    """`rrtrack.run` (the CLI's job) and `rrtrack.track` (the notebook loop) are one loop: the same people."""
    summary = rrtrack.run(walk, tmp_path, method=name)
    rows = [r.split(",") for r in (tmp_path / "tracks.csv").read_text().splitlines()[1:]]
    people = [(r.frame.index, int(i)) for r in rrtrack.track(walk, name) for i in r.tracks.ids]
    assert summary["frames"] == 40 and len(people) >= 10  # one person, reported in most frames once confirmed
    assert [(int(r[0]), int(r[2])) for r in rows] == people


def test_a_scan_without_a_floor_gives_a_result_without_records() -> None:
    """Before the floor is known no stage runs: records None, no tracks, the wait said in a warning."""
    from rrtrack.types import Frame

    rng = np.random.default_rng(0)
    sky = Frame(stamp_ns=1, frame_id="s", index=0, points_xyz=rng.uniform(5, 9, (500, 3)).astype(np.float32))
    for name in METHOD_NAMES:
        r = make_method(name).process(sky)
        assert r.records is None and len(r.tracks) == 0 and r.method == name
        assert r.warnings == ("no floor found yet in scan 0; waiting for the next scans",)
        assert [s.name for s in r.stages] == ["floor"]


def test_a_result_with_an_unknown_method_is_refused() -> None:
    """FrameResult validates its method tag."""
    frame = next(iter(rrtrack.open_source(SAMPLE).frames()))
    with pytest.raises(ValueError, match="method must be voting, svm or hybrid"):
        FrameResult(frame=frame, method="dbscan")  # type: ignore[arg-type]
