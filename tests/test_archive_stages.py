"""Light archives (`--archive stages`): every stage record, no input cloud, the source named by path and hash; replay joins them."""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from test_mcap_archive import assert_same

from rrtrack.archive import source as source_mod
from rrtrack.archive.source import Source, content_hash
from rrtrack.cli.main import main
from rrtrack.errors import ConfigError, CorruptInputError, InputNotFoundError
from rrtrack.io.write import write_mcap
from rrtrack.replay import archive_metadata, read_archive
from rrtrack.runner import run
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import write_recording
from rrtrack.sim.sensors import os1_32
from rrtrack.sinks.archive import McapArchiveSink

from behaviour_digest import frozen_stage_clock, rrd_digest

SECONDS = 3.0  # 30 frames: the floor is found and people tracked, and a run takes about 2 s


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("stages") / "case4.mcap"
    write_recording(build_case("case4", os1_32(), seed=0, duration_s=SECONDS), path)
    return path


@pytest.fixture(scope="module", params=["voting", "svm"])
def runs(request: pytest.FixtureRequest, recording: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The same run twice, stage clock frozen: one writing a full archive, one a stages archive, each with its .rrd."""
    root = tmp_path_factory.mktemp(f"runs-{request.param}")
    with frozen_stage_clock():  # stage ms are the only values two runs may differ in
        for kind in ("full", "stages"):
            run(recording, root / kind, method=request.param, archive=kind, rrd=True, prefetch_depth=0)
    return {"full": root / "full", "stages": root / "stages", "method": Path(request.param)}


def _topics_and_schemas(path: Path) -> tuple[set[str], set[str]]:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    return {c.topic for c in summary.channels.values()}, {s.name for s in summary.schemas.values()}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_stages_archive_has_no_cloud_and_names_its_source(runs: dict[str, Path], recording: Path) -> None:
    """No PointCloud2 schema or input channel; metadata names the input as given, resolved, its sha256 and how it was read."""
    full_topics, full_schemas = _topics_and_schemas(runs["full"] / "run.mcap")
    topics, schemas = _topics_and_schemas(runs["stages"] / "run.mcap")
    assert os1_32().topic in full_topics and "sensor_msgs/msg/PointCloud2" in full_schemas
    assert os1_32().topic not in topics and "sensor_msgs/msg/PointCloud2" not in schemas
    assert topics == full_topics - {os1_32().topic}  # every stage's channel is there
    meta = archive_metadata(runs["stages"] / "run.mcap")
    assert meta is not None and meta["keep_input"] == "false"
    assert meta["source_path"] == str(recording) and meta["source_abspath"] == str(recording.resolve())
    assert meta["source_sha256"] == _sha(recording)
    assert (meta["source_format"], meta["source_chosen_topic"]) == ("mcap", os1_32().topic)
    assert "source_sha256" not in archive_metadata(runs["full"] / "run.mcap")  # type: ignore[operator]
    size = {k: (runs[k] / "run.mcap").stat().st_size for k in ("full", "stages")}
    assert size["stages"] < 0.15 * size["full"]  # measured 0.04 (voting), 0.05 (svm) on 300 frames of this case


def test_summary_says_the_archive_kind_and_the_floor(runs: dict[str, Path]) -> None:
    """summary.json: the archive's kind and size, and floor_from_sensor of the last frame that had one (4x4 lists)."""
    import json

    last = next(r.floor_from_sensor for r in reversed(list(read_archive(runs["full"] / "run.mcap")))
                if r.floor_from_sensor is not None)
    for kind in ("full", "stages"):
        s = json.loads((runs[kind] / "summary.json").read_text())
        assert s["archive"]["kind"] == kind and s["archive"]["bytes"] == (runs[kind] / "run.mcap").stat().st_size
        assert np.array_equal(np.asarray(s["floor_from_sensor"]), last) and np.asarray(s["floor_from_sensor"]).shape == (4, 4)


def test_replay_of_stages_equals_replay_of_full(runs: dict[str, Path], tmp_path: Path) -> None:
    """The stages archive reads back into the very FrameResults of the full one, and replays into the same Rerun content."""
    full = list(read_archive(runs["full"] / "run.mcap"))
    stages = list(read_archive(runs["stages"] / "run.mcap"))
    assert len(full) == len(stages) == round(SECONDS * 10)
    assert any(r.records is not None and len(r.tracks) for r in full)  # people were tracked: the test can fail
    for a, b in zip(full, stages):
        assert_same(a, b)
    for kind in ("full", "stages"):
        assert main(["replay", str(runs[kind] / "run.mcap"), "--save", str(tmp_path / f"{kind}.rrd"), "--quiet"]) == 0
    assert rrd_digest(tmp_path / "stages.rrd") == rrd_digest(tmp_path / "full.rrd") == rrd_digest(runs["stages"] / "run.rrd")


def test_stages_archive_of_a_frame_range(recording: Path, tmp_path: Path) -> None:
    """--frames A:B: the archived frames are taken from the source by index (the ones before A skipped)."""
    with frozen_stage_clock():
        for kind in ("full", "stages"):
            run(recording, tmp_path / kind, archive=kind, frames="12:24", prefetch_depth=0)
    full, stages = (list(read_archive(tmp_path / k / "run.mcap")) for k in ("full", "stages"))
    assert [r.frame.index for r in stages] == list(range(12, 24))
    for a, b in zip(full, stages, strict=True):
        assert_same(a, b)


@pytest.fixture
def moved(recording: Path, tmp_path: Path) -> dict[str, Path]:
    """A stages run over a copy of the recording, then the copy moved elsewhere."""
    copy = tmp_path / "here" / "rec.mcap"
    copy.parent.mkdir()
    shutil.copyfile(recording, copy)
    run(copy, tmp_path / "out", archive="stages", rrd=True, frames="0:10", prefetch_depth=0)
    there = tmp_path / "there" / "rec.mcap"
    there.parent.mkdir()
    copy.rename(there)
    return {"archive": tmp_path / "out" / "run.mcap", "rrd": tmp_path / "out" / "run.rrd", "there": there}


def test_missing_source_is_one_line_exit_1_and_writes_nothing(moved: dict[str, Path], tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """Source gone: exit 1, one line naming the archive, the missing path and --source; no .rrd, the archive untouched."""
    before = _sha(moved["archive"])
    out = tmp_path / "x.rrd"
    assert main(["replay", str(moved["archive"]), "--save", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing" in err[0] and str(moved["archive"]) in err[0] and "--source" in err[0], err
    assert str(tmp_path / "here" / "rec.mcap") in err[0]
    assert not out.exists() and _sha(moved["archive"]) == before
    with pytest.raises(InputNotFoundError, match="source .* is missing"):
        next(read_archive(moved["archive"]))


def test_source_option_reads_a_moved_copy(moved: dict[str, Path], tmp_path: Path) -> None:
    """--source PATH: the moved recording (same content) replays into the run's own Rerun content."""
    out = tmp_path / "x.rrd"
    assert main(["replay", str(moved["archive"]), "--source", str(moved["there"]), "--save", str(out), "--quiet"]) == 0
    assert rrd_digest(out) == rrd_digest(moved["rrd"])
    assert len(list(read_archive(moved["archive"], source=moved["there"]))) == 10


def test_changed_source_is_one_line_exit_1(moved: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One byte flipped in a copy of the source: exit 1, one line saying its content changed; nothing written."""
    data = bytearray(moved["there"].read_bytes())
    data[len(data) // 2] ^= 1
    flipped = tmp_path / "flipped.mcap"
    flipped.write_bytes(bytes(data))
    out = tmp_path / "x.rrd"
    assert main(["replay", str(moved["archive"]), "--source", str(flipped), "--save", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "content changed" in err[0] and str(flipped) in err[0], err
    assert not out.exists()
    with pytest.raises(CorruptInputError, match="content changed"):
        next(read_archive(moved["archive"], source=flipped))
    assert main(["replay", str(moved["archive"]), "--source", str(tmp_path / "nope.mcap"), "--save", str(out)]) == 1
    assert "no such file" in capsys.readouterr().err


def test_frames_that_do_not_line_up_are_refused(recording: Path, tmp_path: Path) -> None:
    """A source with the named hash whose frame stamps differ from the archived ones: one error naming the frame."""
    from rrtrack.io import open_source
    from rrtrack.runner import track

    results = list(track(recording, "voting", frames="0:4"))
    shifted = tmp_path / "shifted.mcap"  # the same clouds, every stamp 1 ns later
    write_mcap(shifted, [dataclasses.replace(r.frame, stamp_ns=r.frame.stamp_ns + 1) for r in results], topic=os1_32().topic)
    out = tmp_path / "forged.mcap"
    with McapArchiveSink(out, keep_input=False, source=Source.of(shifted, format="mcap")) as sink:
        for r in results:
            sink.write(r)
    assert next(iter(open_source(shifted).frames())).stamp_ns == results[0].frame.stamp_ns + 1
    with pytest.raises(CorruptInputError, match="frame #0 .* does not line up"):
        next(read_archive(out))


def test_archive_kinds_and_live_sources(recording: Path, tmp_path: Path) -> None:
    """archive=True is "full" (backwards compatible); an unknown kind, or stages of a live source, fail before writing."""
    run(recording, tmp_path / "true", archive=True, frames="0:2", prefetch_depth=0)
    assert archive_metadata(tmp_path / "true" / "run.mcap")["keep_input"] == "true"  # type: ignore[index]
    with pytest.raises(ConfigError, match="not an archive kind"):
        run(recording, tmp_path / "bad", archive="light")
    with pytest.raises(ConfigError, match="live source"):
        run("udp://127.0.0.1:0", tmp_path / "live", archive="stages")
    assert not (tmp_path / "bad").exists() and not (tmp_path / "live").exists()
    with pytest.raises(SystemExit):  # usage error (exit 2): the two options contradict each other
        main(["run", str(recording), "-o", str(tmp_path / "x"), "--archive", "stages", "--no-archive"])
    with pytest.raises(ValueError, match="keep_input=False"):
        McapArchiveSink(tmp_path / "y.mcap", source=Source.of(recording, format="mcap"))


def test_content_hash_of_a_file_is_its_sha256_read_in_chunks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A file hashes to the sha256 of its bytes, read chunk by chunk (never the whole file at once)."""
    path = tmp_path / "f.bin"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 1000, np.uint8).tobytes())
    expected = hashlib.sha256(path.read_bytes()).hexdigest()
    monkeypatch.setattr(source_mod, "_CHUNK_BYTES", 64)
    sizes: list[int] = []
    real_open = Path.open

    def spying_open(self: Path, *args: object, **kwargs: object) -> object:
        f = real_open(self, *args, **kwargs)  # type: ignore[arg-type]
        real_read = f.read

        def read(n: int = -1) -> bytes:
            sizes.append(n)
            return real_read(n)

        f.read = read  # type: ignore[method-assign]
        return f

    monkeypatch.setattr(Path, "open", spying_open)
    assert content_hash(path) == expected
    assert sizes and set(sizes) == {64}


def test_content_hash_of_a_folder(tmp_path: Path) -> None:
    """A folder: the same wherever it is; a flipped byte, a renamed, added or emptied file changes it."""
    a = tmp_path / "a"
    (a / "sub").mkdir(parents=True)
    (a / "0001.pcd").write_bytes(b"one")
    (a / "sub" / "0002.pcd").write_bytes(b"two")
    shutil.copytree(a, tmp_path / "b")
    digest = content_hash(a)
    assert content_hash(tmp_path / "b") == digest and len(digest) == 64
    (tmp_path / "b" / "0001.pcd").write_bytes(b"onE")
    assert content_hash(tmp_path / "b") != digest
    changes = {"renamed": lambda d: (d / "0001.pcd").rename(d / "0003.pcd"),
               "added": lambda d: (d / "extra").write_bytes(b""),
               "emptied": lambda d: (d / "sub" / "0002.pcd").write_bytes(b"")}
    for name, change in changes.items():
        d = tmp_path / name
        shutil.copytree(a, d)
        change(d)
        assert content_hash(d) != digest, name
    with pytest.raises(InputNotFoundError):
        content_hash(tmp_path / "nope")
