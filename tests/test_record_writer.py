"""The record writer (`rrtrack.sinks.writer`) and its channel (`rrtrack.ipc`): the same records as
writing them in the run's loop, bounded, errors told as one line, nothing left in /dev/shm."""

from __future__ import annotations

import errno
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import rrtrack
from rrtrack.errors import OutputError
from rrtrack.ipc import Channel
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import write_recording
from rrtrack.sim.sensors import sensor_by_name
from rrtrack.sinks.archive import McapArchiveSink
from rrtrack.sinks.rerun import RerunSink
from rrtrack.sinks.rerun.sink import rerun_binary
from rrtrack.sinks.writer import RecordWriter


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> list:
    path = tmp_path_factory.mktemp("rec") / "case4.mcap"
    write_recording(build_case("case4", sensor_by_name("vlp-16", 1.2), seed=0, duration_s=3.0), path)
    return list(rrtrack.track(path, "voting"))


def _records(out: Path) -> list[tuple[Path, object]]:
    return [(out / "run.mcap", lambda: McapArchiveSink(out / "run.mcap", input_topic="/points", recording_id="r")),
            (out / "run.rrd", lambda: RerunSink(out / "run.rrd", recording_id="r"))]


def named_segments_made(monkeypatch: pytest.MonkeyPatch, log: Path) -> None:
    """Every POSIX shared-memory segment created from now on (here or in a forked child) is written to `log`.

    /dev/shm is the machine's, shared with every other process, so it is not listed: the call
    that makes a named segment is watched instead.
    """
    from multiprocessing import shared_memory

    log.write_text("")
    real = shared_memory._posixshmem.shm_open  # noqa: SLF001

    def watched(name, *args, **kwargs):  # type: ignore[no-untyped-def]
        with log.open("a") as f:
            f.write(f"{name}\n")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(shared_memory._posixshmem, "shm_open", watched)  # noqa: SLF001


def test_the_writer_process_writes_the_records_the_loop_writes(results: list, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The archive byte for byte, the .rrd record by record (`rerun rrd compare`), and the compare can fail."""
    inline, child, fewer = tmp_path / "inline", tmp_path / "child", tmp_path / "fewer"
    for d in (inline, child, fewer):
        d.mkdir()
    sinks = [make() for _, make in _records(inline)]
    for r in results:
        for s in sinks:
            s.write(r)
    for s in sinks:
        s.close()
    made = tmp_path / "segments.txt"
    named_segments_made(monkeypatch, made)
    with RecordWriter(_records(child), slots=2) as writer:
        for r in results:
            writer.write(r)
    assert made.read_text() == "", "the record writer made a named shared-memory segment"
    assert (child / "run.mcap").read_bytes() == (inline / "run.mcap").read_bytes()
    compare = [str(rerun_binary()), "rrd", "compare", "--unordered"]
    same = subprocess.run([*compare, str(inline / "run.rrd"), str(child / "run.rrd")], capture_output=True, timeout=120)
    assert same.returncode == 0, same.stderr[-2000:]
    with RecordWriter(_records(fewer)) as writer:
        for r in results[:-1]:
            writer.write(r)
    assert subprocess.run([*compare, str(inline / "run.rrd"), str(fewer / "run.rrd")], capture_output=True,
                          timeout=120).returncode != 0
    assert (fewer / "run.mcap").read_bytes() != (inline / "run.mcap").read_bytes()


class _SlowSink:
    """Appends each frame index to a file, slowly."""

    def __init__(self, path: Path, delay_s: float) -> None:
        self.path, self.delay_s = path, delay_s
        self.path.write_text("")

    def write(self, result) -> None:  # type: ignore[no-untyped-def]
        time.sleep(self.delay_s)
        with self.path.open("a") as f:
            f.write(f"{result.frame.index}\n")

    def close(self) -> None:
        pass


def test_a_run_ahead_of_its_writer_waits_and_nothing_is_dropped(results: list, tmp_path: Path) -> None:
    """With 2 slots, the run is never more than 2 results (+1 being written) ahead, and every frame arrives in order."""
    log = tmp_path / "written.txt"
    ahead = []
    with RecordWriter([(log, lambda: _SlowSink(log, 0.05))], slots=2) as writer:
        for r in results[:12]:
            writer.write(r)
            ahead.append(r.frame.index + 1 - len(log.read_text().split()))
    assert max(ahead) <= 3
    assert [int(x) for x in log.read_text().split()] == [r.frame.index for r in results[:12]]


class _FailingSink:
    def __init__(self, at: int, err: int) -> None:
        self.at, self.err, self.seen = at, err, 0

    def write(self, result) -> None:  # type: ignore[no-untyped-def]
        if result.frame.index == self.at:
            raise OSError(self.err, os.strerror(self.err))
        self.seen += 1

    def close(self) -> None:
        pass


def test_a_write_error_in_the_writer_is_one_line_naming_the_file_and_frame(results: list, tmp_path: Path) -> None:
    target = tmp_path / "out.bin"
    at = results[5].frame.index
    writer = RecordWriter([(target, lambda: _FailingSink(at, errno.ENOSPC))])
    with pytest.raises(OutputError) as caught:
        for r in results:
            writer.write(r)
        writer.close()
    message = str(caught.value)
    assert message == f"{target}: could not be written at frame {at} (No space left on device)"
    assert "\n" not in message
    writer.abandon()


def test_a_sink_that_cannot_be_made_fails_the_writer_at_once(tmp_path: Path) -> None:
    where = tmp_path / "no" / "such" / "run.mcap"
    with pytest.raises(OutputError, match=r"run\.mcap: cannot be written \(No such file or directory\)"):
        RecordWriter([(where, lambda: McapArchiveSink(where))])


def test_the_channel_carries_arrays_equal_and_big_ones_whole() -> None:
    """Arrays arrive equal and writable; one larger than a slot goes through the pipe; a strided one in-band."""
    import multiprocessing as mp
    import threading

    ctx = mp.get_context("fork")
    channel = Channel(ctx, slots=2, slot_bytes=1 << 16)
    sent = [{"a": np.arange(1000, dtype=np.float32), "b": np.arange(7, dtype=np.uint16)[::2]},
            np.arange(100_000, dtype=np.float64), {"c": np.ones((3, 4), np.int16)}]
    got: list[object] = []
    receiver = threading.Thread(target=lambda: got.extend(channel.recv(timeout_s=10) for _ in sent))
    receiver.start()
    for obj in sent:
        channel.send(obj, timeout_s=1.0)
    receiver.join(20)
    assert len(got) == 3
    assert got[0].keys() == sent[0].keys() and all(np.array_equal(got[0][k], sent[0][k]) for k in sent[0])
    assert got[0]["a"].flags.writeable
    assert np.array_equal(got[1], sent[1]) and np.array_equal(got[2]["c"], sent[2]["c"])
    channel.close()


def test_the_archive_s_zstd_options_change_only_the_compression(results: list, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """Level 3 (one context) writes the bytes of the mcap library's own compression; the default
    (`ZSTD_PARAMS`) and another level write other bytes holding the same messages (channel, times,
    sequence, data), the default within 2 % of level 3's size."""
    from contextlib import nullcontext

    from mcap.reader import make_reader

    import rrtrack.sinks.archive.writer as archive_writer

    ours, three, fast, library = (tmp_path / f"{n}.mcap" for n in ("ours", "three", "fast", "library"))
    for path, level in ((ours, None), (three, 3), (fast, 1)):
        with McapArchiveSink(path, recording_id="r", **({} if level is None else {"zstd_level": level})) as sink:
            for r in results:
                sink.write(r)
    monkeypatch.setattr(archive_writer, "_chunks_compressed_by", lambda zstd: nullcontext())
    with McapArchiveSink(library, recording_id="r") as sink:
        for r in results:
            sink.write(r)

    def messages(path: Path) -> list[tuple[object, ...]]:
        with path.open("rb") as f:
            return [(ch.topic, m.log_time, m.publish_time, m.sequence, m.data)
                    for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]

    assert three.read_bytes() == library.read_bytes()
    assert fast.read_bytes() != library.read_bytes() and ours.read_bytes() != library.read_bytes()
    assert messages(fast) == messages(library) and messages(ours) == messages(library)
    assert ours.stat().st_size <= 1.02 * library.stat().st_size
