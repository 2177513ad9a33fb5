"""The prefetching iterator keeps order, bounds memory and hands errors over in place."""

from __future__ import annotations

import threading
import time

import pytest

from rrtrack.io.prefetch import prefetch


def test_order_and_completeness() -> None:
    """Every item comes out once, in order."""
    assert list(prefetch(range(1000), depth=3)) == list(range(1000))


def test_error_after_items_is_raised_in_place() -> None:
    """Items before a reader error are delivered, then the error is raised."""

    def gen():  # type: ignore[no-untyped-def]
        yield 1
        yield 2
        raise ValueError("damaged at 3")

    out = []
    with pytest.raises(ValueError, match="damaged at 3"):
        for x in prefetch(gen()):
            out.append(x)
    assert out == [1, 2]


def _wait_for(condition, *, timeout_s: float = 5.0) -> bool:  # type: ignore[no-untyped-def]
    """Poll `condition()` until it holds or `timeout_s` passes; whether it held."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_bounded_lookahead_and_early_stop() -> None:
    """The producer runs at most depth + 1 items ahead, and once the consumer stops, its thread ends and reads no more.

    Proves the stop signal: without `stop.set()` in the consumer's `finally` the producer thread
    waits forever on the full queue (still alive after `close()`); without the producer's
    `stop.is_set()` checks it goes on pulling the source to its end. Either fails this test.
    """
    produced: list[int] = []
    threads: list[threading.Thread] = []
    lock = threading.Lock()

    def gen():  # type: ignore[no-untyped-def]
        threads.append(threading.current_thread())
        for i in range(100):
            with lock:
                produced.append(i)
            yield i

    def count() -> int:
        with lock:
            return len(produced)

    depth = 2
    it = prefetch(gen(), depth=depth)
    assert next(it) == 0
    # one item delivered, `depth` waiting in the queue, one more in the producer's hand
    assert _wait_for(lambda: count() == depth + 2), count()
    time.sleep(0.3)  # give an unbounded producer the time to run ahead
    assert count() == depth + 2
    (producer,) = threads
    assert producer.is_alive()  # blocked on the full queue
    it.close()
    producer.join(timeout=5.0)
    assert not producer.is_alive(), "the producer thread is still running after the consumer stopped"
    assert count() == depth + 2, "the producer read further from the source after the consumer stopped"


def test_process_prefetch_delivers_frames_exactly_and_leaves_no_shared_memory(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Frames decoded in the child arrive equal (arrays and metadata); no /dev/shm block is left behind."""
    import os

    import numpy as np

    from rrtrack.io.prefetch import prefetch_process
    from rrtrack.types import Frame

    from conftest import assert_same_frame, organized_frame

    frames = [organized_frame(np.random.default_rng(i), index=i) for i in range(20)]
    before = set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()
    got = list(prefetch_process(lambda: iter(frames), depth=3))
    assert len(got) == 20 and all(isinstance(f, Frame) for f in got)
    for a, b in zip(frames, got):
        assert_same_frame(a, b)
        assert (a.index, a.frame_id) == (b.index, b.frame_id)
    # stopping early unlinks what is still queued
    it = prefetch_process(lambda: iter(frames), depth=3)
    next(it)
    it.close()
    after = set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()
    assert after <= before


def test_process_prefetch_hands_errors_over() -> None:
    """An RrtrackError raised while decoding in the child is raised in the consumer, message intact."""
    from rrtrack.errors import MalformedCloudError
    from rrtrack.io.prefetch import prefetch_process

    def gen():  # type: ignore[no-untyped-def]
        yield 1
        raise MalformedCloudError("x.mcap:/points#1", "data holds 3 bytes", "cut")

    it = prefetch_process(gen)
    assert next(it) == 1
    with pytest.raises(MalformedCloudError, match=r"x\.mcap:/points#1: data holds 3 bytes \(cut\)"):
        next(it)
