"""Objects from one process to a forked other, their arrays through shared memory that has no name.

The decoder (`rrtrack.io.prefetch.prefetch_process`) hands frames to the run, and the run hands
results to its record writer (`rrtrack.sinks.writer`), each across a process boundary. Pickling
a megabyte of arrays per frame through a pipe costs more than the work it overlaps, so the arrays
travel through shared memory: one memcpy on each side.

`Channel` is one direction of that. It maps `slots` blocks of anonymous shared memory
(`mmap(-1, ...)`, MAP_SHARED) *before* the fork, so both processes hold the mapping from the
start and there is nothing to name, to unlink, or to leave behind in `/dev/shm` however either
side ends (`kill -9` included). An object is pickled with protocol 5: its contiguous arrays
(out-of-band buffers) are copied into a free slot, the rest (a few kB) goes through a pipe
with the slot's number. The receiver copies the arrays out, which frees the slot, and says so on
a pipe going back. Slots are taken and freed in order, so at most `slots` objects are on their
way: a sender that runs ahead of its receiver waits (`send` blocks), nothing is dropped, memory
stays bounded. An object whose arrays do not fit a slot travels whole through the pipe (slower,
same result).

The pipe back also carries the receiver's own messages to the sender (`reply` / `replies`):
the record writer reports a write error or its final figures that way.
"""

from __future__ import annotations

import mmap
import pickle
from collections import deque
from typing import Any

_ALIGN = 64
_FREED = "freed"


class ChannelClosed(EOFError):
    """The other end is gone (it ended or was killed)."""


class Channel:
    """One-way, ordered, bounded: `send` in one process, `recv` in the other (create it before the fork).

    Args:
        ctx: the multiprocessing context whose pipes to use (fork).
        slots: objects that may be on their way at once.
        slot_bytes: array bytes one slot holds (the mapping is `slots * slot_bytes` of virtual
            memory; only pages written to are ever resident).
    """

    def __init__(self, ctx: Any, *, slots: int = 4, slot_bytes: int = 32 << 20) -> None:
        self.slots = max(1, int(slots))
        self.slot_bytes = int(slot_bytes)
        self._mem = mmap.mmap(-1, self.slots * self.slot_bytes)
        self._recv_conn, self._send_conn = ctx.Pipe(duplex=False)  # objects: sender -> receiver
        self._back_recv, self._back_send = ctx.Pipe(duplex=False)  # slots freed, replies: receiver -> sender
        self._free: deque[int] = deque(range(self.slots))
        self._replies: deque[Any] = deque()

    # -- the sending side -----------------------------------------------------------------------

    def send(self, obj: Any, *, timeout_s: float | None = None, alive: Any = None) -> None:
        """Hand `obj` (or a `Packed` one, pickled once for several channels) over; waits while every slot is on its way.

        Args:
            timeout_s: wait at most this long for a slot at a time, then ask `alive()`.
            alive: called while waiting; False ends the wait with `ChannelClosed`.

        Raises:
            ChannelClosed: the receiver is gone.
        """
        packed = obj if isinstance(obj, Packed) else Packed(obj)
        head, views = packed.head, packed.views
        total = sum(_aligned(v.nbytes) for v in views)
        if total > self.slot_bytes:  # too big for a slot: whole through the pipe
            self._send_bytes(pickle.dumps((None, (), pickle.dumps(packed.obj, protocol=5))))
            return
        while not self._free:
            self._wait_back(timeout_s, alive)
        slot = self._free.popleft()
        offset = slot * self.slot_bytes
        layout = []
        for v in views:
            n = v.nbytes
            self._mem[offset:offset + n] = v
            layout.append((offset, n))
            offset += _aligned(n)
        self._send_bytes(pickle.dumps((slot, layout, head)))

    def replies(self) -> list[Any]:
        """The receiver's messages that have arrived (not waiting for more)."""
        self._take_back(block=False)
        out = list(self._replies)
        self._replies.clear()
        return out

    def wait_reply(self, timeout_s: float | None = None) -> Any:
        """The receiver's next message; None when `timeout_s` passed first.

        Raises:
            ChannelClosed: the receiver is gone and said nothing more.
        """
        while not self._replies:
            if not self._back_recv.poll(timeout_s):
                return None
            self._take_back(block=True)
        return self._replies.popleft()

    def _send_bytes(self, data: bytes) -> None:
        try:
            self._send_conn.send_bytes(data)
        except (BrokenPipeError, ConnectionResetError, OSError) as exc:
            raise ChannelClosed("the receiving process is gone") from exc

    def _wait_back(self, timeout_s: float | None, alive: Any) -> None:
        if not self._back_recv.poll(timeout_s):
            if alive is not None and not alive():
                raise ChannelClosed("the receiving process is gone")
            return
        self._take_back(block=True)

    def _take_back(self, *, block: bool) -> None:
        while block or self._back_recv.poll(0):
            block = False
            try:
                kind, value = self._back_recv.recv()
            except (EOFError, OSError) as exc:
                raise ChannelClosed("the receiving process is gone") from exc
            if kind == _FREED:
                self._free.append(value)
            else:
                self._replies.append(value)

    # -- the receiving side ---------------------------------------------------------------------

    def recv(self, timeout_s: float | None = None) -> Any:
        """The next object (its arrays copied out of shared memory; the slot is free again).

        Raises:
            TimeoutError: nothing came within `timeout_s`.
            ChannelClosed: the sender is gone.
        """
        if timeout_s is not None and not self._recv_conn.poll(timeout_s):
            raise TimeoutError
        try:
            data = self._recv_conn.recv_bytes()
        except (EOFError, OSError) as exc:
            raise ChannelClosed("the sending process is gone") from exc
        slot, layout, head = pickle.loads(data)
        if slot is None:
            return pickle.loads(head)
        buffers = []
        with memoryview(self._mem) as mem:
            for offset, n in layout:
                buf = bytearray(n)
                buf[:] = mem[offset:offset + n]
                buffers.append(buf)
        try:
            self._back_send.send((_FREED, slot))
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass  # the sender has finished and gone (after its last object): no slot to free
        return pickle.loads(head, buffers=buffers)

    def reply(self, message: Any) -> None:
        """A message back to the sender (`replies` / `wait_reply` there); never blocks for long."""
        try:
            self._back_send.send(("reply", message))
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass  # the sender is gone: nobody to tell

    # -- both ---------------------------------------------------------------------------------

    def keep_sending_end(self) -> Channel:
        """In the sending process after the fork: close the receiver's ends here, so that its death is seen."""
        self._recv_conn.close()
        self._back_send.close()
        return self

    def keep_receiving_end(self) -> Channel:
        """In the receiving process after the fork: close the sender's ends here."""
        self._send_conn.close()
        self._back_recv.close()
        return self

    def close(self) -> None:
        """Close this process's ends and its mapping (the other side sees ChannelClosed)."""
        for conn in (self._recv_conn, self._send_conn, self._back_recv, self._back_send):
            if not conn.closed:
                conn.close()
        try:
            self._mem.close()
        except BufferError:  # a view still exported: the mapping goes with the process
            pass


class Packed:
    """An object pickled (protocol 5) with its arrays apart, ready for `Channel.send` to any number of channels."""

    def __init__(self, obj: Any) -> None:
        buffers: list[pickle.PickleBuffer] = []
        self.obj = obj
        self.head = pickle.dumps(obj, protocol=5, buffer_callback=buffers.append)
        self.views = [b.raw() for b in buffers]


def _aligned(n: int) -> int:
    return (n + _ALIGN - 1) // _ALIGN * _ALIGN


__all__ = ["Channel", "ChannelClosed", "Packed"]
