"""Output files that a full disk cannot leave half-written (`WholeFile`)."""

from __future__ import annotations

import os
from pathlib import Path


class WholeFile:
    """A file written in whole pieces: each `write` lands whole or raises OSError.

    Python's buffered file raises on a full disk too, but after the error it still holds the
    unwritten bytes and writes them at close, past wherever the file was cut back to; and the
    mcap writer ignores a short write's count. Nothing is buffered here: the archive hands over
    whole chunks, the tracks CSV whole frames, and `cut` puts the file back at a frame boundary.
    """

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        self._pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data).cast("B")
        total = view.nbytes
        while view.nbytes:
            n = os.write(self.fd, view)
            view = view[n:]
            self._pos += n
        return total

    def write_at(self, offset: int, data: bytes) -> None:
        os.lseek(self.fd, offset, os.SEEK_SET)
        self._pos = offset
        self.write(data)

    def cut(self, size: int) -> None:
        os.ftruncate(self.fd, size)
        os.lseek(self.fd, size, os.SEEK_SET)
        self._pos = size

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass  # nothing buffered

    def close(self) -> None:
        if self.fd >= 0:
            fd, self.fd = self.fd, -1
            os.close(fd)


def cut_rrd_to_whole_messages(path: Path) -> int | None:
    """Cut an `.rrd` whose writing stopped mid-message back to its last whole message; returns its new size.

    For a record whose writer failed (a full disk): the Rerun SDK writes the file from its own
    thread and leaves a partial message at the end, which its readers refuse ("message payload
    exceeds file size"). An RRD stream is a 12-byte header (`RRF2`, version, options) and then
    messages, each a little-endian u64 kind and u64 length before its payload; the end message
    (kind 0, the manifest) and the footer never came. Cut after the last whole message, the
    file reads as a record without a footer (the SDK's reader scans it; the viewer opens it).
    None when the file is not an RRD stream (left as it is).
    """
    import struct

    with open(path, "r+b") as f:
        size = os.fstat(f.fileno()).st_size
        if f.read(4) != b"RRF2" or size < 12:
            return None
        offset = 12
        while offset + 16 <= size:
            f.seek(offset)
            _kind, length = struct.unpack("<QQ", f.read(16))
            if offset + 16 + length > size:
                break
            offset += 16 + length
        f.truncate(offset)
        return offset


def stop_at_last_frame(sink: object) -> None:
    """After a write error: a sink that can cut its file back to its last whole frame does (best effort)."""
    stop = getattr(sink, "stop_at_last_frame", None)
    if callable(stop):
        try:
            stop()
        except OSError:
            pass
