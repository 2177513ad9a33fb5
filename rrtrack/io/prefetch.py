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
from collections.abc import Iterable, Iterator
from typing import TypeVar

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


def _produce_into(make_items, channel, stop, parent_pid: int | None = None) -> None:  # type: ignore[no-untyped-def]
    channel.keep_sending_end()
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
            channel.send(_Warning(category, str(message)))  # issued again in the consumer: its filters and handlers see it

        warnings.showwarning = forward
    from rrtrack.ipc import ChannelClosed

    try:
        try:
            for item in make_items():
                channel.send(item, timeout_s=0.1, alive=lambda: not stop.is_set())
                if stop.is_set():
                    return
            channel.send(_EndMarker(), timeout_s=0.1, alive=lambda: not stop.is_set())
        except ChannelClosed:
            return  # the consumer stopped early or is gone
        except BaseException as exc:  # handed to the consumer, which re-raises it
            channel.send(exc, timeout_s=0.1, alive=lambda: not stop.is_set())
    except ChannelClosed:
        return


class _EndMarker:
    """Picklable end-of-stream marker."""


class _Warning:
    """A warning the decoding process issued, to be issued again by the consumer."""

    def __init__(self, category: type[Warning], message: str) -> None:
        self.category, self.message = category, message


def prefetch_process(make_items, *, depth: int = 4) -> Iterator[T]:  # type: ignore[no-untyped-def]
    """Like `prefetch`, but decoding in a forked child process: true parallelism on two cores.

    Decoding (MCAP parsing, CDR, zstd) is mostly Python and holds the GIL, so a thread barely
    overlaps it with the pipeline; a child process does. `make_items` is called in the child
    (after fork, so it need not be picklable). Frames travel through `rrtrack.ipc.Channel`:
    their arrays through anonymous shared memory mapped before the fork (one memcpy on each
    side; nothing in /dev/shm to leak however either process ends), at most `depth` on their
    way. Falls back to the thread version where fork is unavailable.
    """
    import multiprocessing as mp

    from rrtrack.ipc import Channel, ChannelClosed

    try:
        ctx = mp.get_context("fork")
    except ValueError:
        yield from prefetch(make_items(), depth=depth)
        return
    channel = Channel(ctx, slots=max(1, depth), slot_bytes=64 << 20)
    stop = ctx.Event()
    proc = ctx.Process(target=_produce_into, args=(make_items, channel, stop, os.getpid()), name="rrtrack-decode", daemon=True)
    proc.start()
    channel.keep_receiving_end()
    try:
        while True:
            try:
                item = channel.recv(timeout_s=1.0)
            except TimeoutError:
                if not proc.is_alive():
                    raise RuntimeError("the decoding process died without a word") from None
                continue
            except ChannelClosed:
                raise RuntimeError("the decoding process died without a word") from None
            if isinstance(item, _EndMarker):
                return
            if isinstance(item, _Warning):
                import warnings

                warnings.warn(item.message, item.category, stacklevel=2)
                continue
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        channel.close()  # a producer waiting for a slot sees the channel closed
        proc.join(timeout=5.0)
        if proc.is_alive():  # stuck decoding: end it (it holds nothing that outlives it)
            proc.terminate()
            proc.join(timeout=5.0)
