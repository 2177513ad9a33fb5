"""Decode frames on a background thread while the pipeline works on the previous ones.

The machine rrtrack targets has few cores; decoding (zstd, CDR, numpy views) and the pipeline's
numba kernels both release the GIL for much of their time, so overlapping them shortens a run.
Bounded: at most `depth` decoded frames wait in memory. Errors raised by the reader are
re-raised in the consumer, in order, after the frames decoded before them.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

import numpy as np

T = TypeVar("T")
_END = object()


def prefetch(items: Iterable[T], *, depth: int = 4) -> Iterator[T]:
    """Iterate `items` with up to `depth` of them produced ahead on a daemon thread."""
    q: queue.Queue[object] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in items:
                while not stop.is_set():
                    try:
                        q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(_END)
        except BaseException as exc:  # handed to the consumer, which re-raises it
            q.put(exc)

    thread = threading.Thread(target=produce, name="rrtrack-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                return
            if isinstance(item, BaseException):
                raise item
            yield item  # type: ignore[misc]
    finally:
        stop.set()


_ARRAY_FIELDS = ("points_xyz", "intensity", "ring", "point_time_s", "row", "col")


def _to_shared(frame):  # type: ignore[no-untyped-def]
    """A Frame's arrays copied into one new shared-memory block; returns a small picklable header.

    Pickling ~1 MB of arrays per frame through a pipe costs more than the decoding it overlaps;
    a shared block costs one memcpy on each side.
    """
    from multiprocessing import resource_tracker, shared_memory

    arrays = [(name, getattr(frame, name)) for name in _ARRAY_FIELDS if getattr(frame, name) is not None]
    size = max(1, sum(a.nbytes for _, a in arrays))
    shm = shared_memory.SharedMemory(create=True, size=size)
    # The consumer unlinks the block; the producer's tracker must not "clean it up" at exit.
    resource_tracker.unregister(shm._name, "shared_memory")  # noqa: SLF001
    layout, offset = [], 0
    for name, a in arrays:
        np.ndarray(a.shape, a.dtype, buffer=shm.buf, offset=offset)[...] = a
        layout.append((name, a.dtype.str, a.shape, offset))
        offset += a.nbytes
    header = ("frame", shm.name, layout, frame.stamp_ns, frame.frame_id, frame.index, frame.shape)
    shm.close()
    return header


def _from_shared(header):  # type: ignore[no-untyped-def]
    from multiprocessing import shared_memory

    from rrtrack.types import Frame

    _, name, layout, stamp_ns, frame_id, index, shape = header
    shm = shared_memory.SharedMemory(name=name)
    try:
        fields = {n: np.ndarray(shp, np.dtype(dt), buffer=shm.buf, offset=off).copy() for n, dt, shp, off in layout}
    finally:
        shm.close()
        shm.unlink()
    return Frame(stamp_ns=stamp_ns, frame_id=frame_id, index=index, shape=shape, **fields)


def _produce_into(make_items, q, stop, parent_pid: int | None = None) -> None:  # type: ignore[no-untyped-def]
    from rrtrack.types import Frame

    if parent_pid is not None:  # the forked decoder: it ends when the run does, even on kill -9
        import signal

        from rrtrack.children import die_with_parent

        # The run (the parent) answers Ctrl-C and stops the decoder through `stop`; SIGTERM (the
        # parent's terminate(), or its death) ends the decoder at once, whatever handler the
        # parent had installed.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        die_with_parent(parent_pid)
        import warnings

        def forward(message, category, filename, lineno, file=None, line=None):  # type: ignore[no-untyped-def]
            q.put(_Warning(category, str(message)))  # issued again in the consumer: its filters and handlers see it

        warnings.showwarning = forward
    try:
        for item in make_items():
            if isinstance(item, Frame):
                item = _to_shared(item)
            while not stop.is_set():
                try:
                    q.put(item, timeout=0.1)
                    break
                except queue.Full:
                    continue
            if stop.is_set():
                _unlink(item)  # never handed over (if it was, the consumer drains it)
                return
        q.put(_EndMarker())
    except BaseException as exc:  # handed to the consumer, which re-raises it
        q.put(exc)


def _unlink(item) -> None:  # type: ignore[no-untyped-def]
    from multiprocessing import shared_memory

    if isinstance(item, tuple) and item and item[0] == "frame":
        try:
            shm = shared_memory.SharedMemory(name=item[1])
            shm.close()
            shm.unlink()
        except FileNotFoundError:
            pass


class _EndMarker:
    """Picklable end-of-stream marker for the process queue."""


class _Warning:
    """A warning the decoding process issued, to be issued again by the consumer."""

    def __init__(self, category: type[Warning], message: str) -> None:
        self.category, self.message = category, message


def prefetch_process(make_items, *, depth: int = 4) -> Iterator[T]:  # type: ignore[no-untyped-def]
    """Like `prefetch`, but decoding in a forked child process: true parallelism on two cores.

    Decoding (MCAP parsing, CDR, zstd) is mostly Python and holds the GIL, so a thread barely
    overlaps it with the pipeline; a child process does. `make_items` is called in the child
    (after fork, so it need not be picklable); the items travel pickled. Falls back to the thread
    version where fork is unavailable.
    """
    import multiprocessing as mp

    try:
        ctx = mp.get_context("fork")
    except ValueError:
        yield from prefetch(make_items(), depth=depth)
        return
    q = ctx.Queue(maxsize=depth)
    stop = ctx.Event()
    proc = ctx.Process(target=_produce_into, args=(make_items, q, stop, os.getpid()), name="rrtrack-decode", daemon=True)
    proc.start()
    try:
        while True:
            try:
                item = q.get(timeout=1.0)
            except queue.Empty:
                if not proc.is_alive():
                    raise RuntimeError("the decoding process died without a word") from None
                continue
            if isinstance(item, _EndMarker):
                return
            if isinstance(item, _Warning):
                import warnings

                warnings.warn(item.message, item.category, stacklevel=2)
                continue
            if isinstance(item, BaseException):
                raise item
            if isinstance(item, tuple) and item and item[0] == "frame":
                item = _from_shared(item)
            yield item
    finally:
        stop.set()
        deadline = time.monotonic() + 5.0
        while proc.is_alive() and time.monotonic() < deadline:  # drain so a blocked producer can finish
            _drain_shared(q)
            proc.join(timeout=0.05)
        if proc.is_alive():  # stuck decoding: a frame's block may leak, but the run ends
            proc.terminate()
        _drain_shared(q)


def _drain_shared(q) -> None:  # type: ignore[no-untyped-def]
    """Unlink the blocks of frames still queued when the consumer stops early."""
    while True:
        try:
            item = q.get_nowait()
        except Exception:  # empty, or closed
            return
        _unlink(item)
