"""`RecordWriter`: the run's records (archive, `.rrd`) written by a child process while the method goes on.

Encoding a frame's records costs more than making them (measured on the 300-frame OS1-32
benchmark: the method ~13 ms a frame, the archive ~14 ms, the `.rrd` ~7 ms), so a run that
wrote them in its own loop ran at a quarter of the method's speed. Here the run hands each
`FrameResult` to a forked child through `rrtrack.ipc.Channel` (arrays through anonymous shared
memory, about 1 ms a frame on each side) and goes on; the child writes it to every sink in the
order they were given, frame after frame, exactly what the sinks would have written in the run's
own loop. At most `slots` results are on their way: a run that produces faster than the child
writes waits for it (a file run never drops a frame).

However the run ends, the records stay readable and nothing is left behind:

* a write error in the child (no space, a file-size limit, ...) is sent back as one line naming
  the file and the frame (`OutputError`, raised by the next `write` or by `close`); the child
  has the failed sink cut its file back to its last complete frame (`stop_at_last_frame`) and
  closes the others normally;
* the run's end (`close`) lets the child finish every result handed over, close its sinks
  (archive summary and footer, `.rrd` flushed) and report their figures (`report`);
* the run killed (`kill -9`): the kernel sends the child SIGTERM (`rrtrack.children`); the child
  writes what it already received, closes its sinks, and ends. No `/dev/shm` entry exists to leak.
"""

from __future__ import annotations

import os
import signal
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from rrtrack.errors import OutputError
from rrtrack.ipc import Channel, ChannelClosed, Packed
from rrtrack.sinks.files import cut_rrd_to_whole_messages, stop_at_last_frame
from rrtrack.types import FrameResult

_END = "end"
_FRAME = "frame"
#: Seconds the child may take to close its sinks once the run has ended (a whole archive's
#: summary and a .rrd flush take well under one; the Rerun sink bounds its flush at 20); past it
#: the kernel ends the child and the run reports the record unfinished.
CLOSE_DEADLINE_S = 30
# Rerun's log level (read when the SDK is first imported, in the child): warnings, but not its file
# writer's failure, which the child reports itself.
_RERUN_LOG = "warn,re_log_encoding::rrd::file_sink=off,re_log_encoding::rrd::encoder=off,re_sdk::recording_stream=off"


class _Stop(Exception):
    """SIGTERM in the child: the run is gone, finish what is here."""


class RecordWriter:
    """Writes results to sinks made in a forked child process.

    Args:
        make_sinks: (path, factory) pairs; each factory is called in the child and gives a sink
            (`write(result)`, `close()`); the path names its file in an error message.
        report: called in the child after the sinks closed: figures to hand back (picklable),
            returned by `close`.
        slots: results on their way at most (the bound on memory and on how far the run runs ahead).
        slot_bytes: array bytes one result may carry through shared memory (larger ones go through
            the pipe).

    Raises (from the constructor, `write`, `close`):
        OutputError: a sink could not be made or could not write; one line naming the file.
    """

    def __init__(self, make_sinks: Sequence[tuple[Path | str, Callable[[], Any]]], *,
                 report: Callable[[Sequence[Any]], Any] | None = None,
                 slots: int = 4, slot_bytes: int = 64 << 20) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        self._make_sinks, self._report = make_sinks, report
        self._channel = Channel(ctx, slots=slots, slot_bytes=slot_bytes)
        self._proc = ctx.Process(target=self._child, args=(os.getpid(),), name="rrtrack-records", daemon=True)
        self._proc.start()
        self._channel.keep_sending_end()
        self.latency_ms: dict[int, float] = {}
        #: CPU seconds the child used (user + system, its threads included), known after `close`.
        self.cpu_s: float | None = None
        self.done_ns: dict[int, int] = {}
        self._error: OutputError | None = None
        self._report_value: Any = None
        self._closed = False
        first = self._next_reply(timeout_s=120.0)
        if first is None or first[0] == "error":
            self._finish_child()
            raise self._error or OutputError("records", "the record writer did not start")

    # -- the run's side -------------------------------------------------------------------------

    def write(self, result: FrameResult, received_ns: int | None = None, *, packed: Packed | None = None) -> None:
        """Hand one result over (waits while `slots` are on their way).

        Args:
            received_ns: for a live run, when the scan's last packet came (`time.monotonic_ns`):
                the child measures the latency to the records written (`latency_ms`).
            packed: `message(result, received_ns)`, made once when several writers get the result.

        Raises:
            OutputError: the child could not write an earlier result (or this one cannot be sent).
        """
        self._take_replies()
        if self._error is not None:
            raise self._error
        try:
            self._channel.send(packed or message(result, received_ns), timeout_s=0.5, alive=self._proc.is_alive)
        except ChannelClosed:
            self._take_replies()
            raise self._error or OutputError("records", f"the record writer died at frame {result.frame.index}") from None

    def close(self) -> Any:
        """Let the child write what it has, close its sinks and end; returns `report`'s figures.

        Raises:
            OutputError: a sink could not write or close.
        """
        if self._closed:
            if self._error is not None:
                raise self._error
            return self._report_value
        self._closed = True
        try:
            self._channel.send((_END, None, None), timeout_s=0.5, alive=self._proc.is_alive)
        except ChannelClosed:
            pass
        while True:
            reply = self._next_reply(timeout_s=1.0)
            if reply is None:
                if not self._proc.is_alive():
                    break
                continue
            if reply[0] == "closed":
                self._report_value, self.cpu_s = reply[1], reply[2]
                break
        self._finish_child(timeout_s=CLOSE_DEADLINE_S + 10.0)
        if self._report_value is None and self._proc.exitcode != 0:  # ended by its closing deadline (or killed)
            if self._error is None:  # the cause looked for before the file is cut
                path = Path(self._make_sinks[0][0]) if len(self._make_sinks) == 1 else Path("records")
                what = f"could not be written (after frame {max(self.done_ns)})" if self.done_ns else "could not be finished"
                self._error = OutputError(path, what, _why(path, f"its writer ended with code {self._proc.exitcode}"))
            for path, _ in self._make_sinks:
                if Path(path).suffix == ".rrd" and Path(path).exists():
                    cut_rrd_to_whole_messages(Path(path))
        if self._error is not None:
            raise self._error
        return self._report_value

    def abandon(self) -> None:
        """End the child at once, keeping only what it wrote (after an error in the run itself)."""
        if not self._closed:
            self._closed = True
            if self._proc.is_alive():
                self._proc.terminate()  # SIGTERM: it closes its sinks on what it has
            self._finish_child(timeout_s=10.0)

    def __enter__(self) -> RecordWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if exc_type is None or issubclass(exc_type, (KeyboardInterrupt, OutputError)):
            try:
                self.close()
            except OutputError:
                if exc_type is None:
                    raise
        else:
            self.abandon()

    def _finish_child(self, timeout_s: float = 60.0) -> None:
        self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5.0)
        self._take_replies()
        self._channel.close()

    def _next_reply(self, timeout_s: float) -> Any:
        try:
            reply = self._channel.wait_reply(timeout_s)
        except ChannelClosed:
            return None
        if reply is not None:
            self._note(reply)
        return reply

    def _take_replies(self) -> None:
        try:
            for reply in self._channel.replies():
                self._note(reply)
        except ChannelClosed:
            pass

    def _note(self, reply: tuple[Any, ...]) -> None:
        kind = reply[0]
        if kind == "error" and self._error is None:
            self._error = OutputError(*reply[1])
        elif kind == "done":
            _, index, done_ns, latency = reply
            self.done_ns[index] = done_ns
            if latency is not None:
                self.latency_ms[index] = latency

    # -- the child's side -----------------------------------------------------------------------

    def _child(self, parent_pid: int) -> None:
        from rrtrack.children import die_with_parent

        # SIGTERM ends the loop between frames, never inside one: a frame half written leaves the
        # mcap writer's state (its open chunk, its indexes) out of step with the file, and the
        # summary written on close then failed its CRC (seen after a `kill -9` of the run).
        writing = {"now": False, "stop": False}

        def stop(signum: int, frame: object) -> None:
            if writing["now"]:
                writing["stop"] = True
            else:
                raise _Stop

        # The run answers Ctrl-C and then closes the writer; SIGTERM (the run's death, or
        # `abandon`) has the child finish with what it holds.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, stop)
        die_with_parent(parent_pid)
        channel = self._channel.keep_receiving_end()
        # A .rrd whose file writer fails (a full disk) is told here, in one line; the Rerun SDK's own
        # log of it (an ERROR and two WARNs from its Rust threads) would add three more.
        os.environ.setdefault("RUST_LOG", _RERUN_LOG)
        sinks: list[tuple[Path, Any]] = []
        frames: list[int] = []  # the last frame every sink wrote
        failed = False
        try:
            for path, make in self._make_sinks:
                try:
                    sinks.append((Path(path), make()))
                except OSError as exc:
                    failed = True
                    channel.reply(("error", _where_what(exc, Path(path), "cannot be written")))
                    return
            channel.reply(("ready", None))
            while True:
                try:
                    kind, result, received_ns = channel.recv()
                except ChannelClosed:
                    break  # the run is gone: close the sinks on what they have
                if kind == _END:
                    break
                if not failed:  # after an error, results are still taken: the run never waits on us
                    writing["now"] = True
                    try:
                        failed = not self._write_all(channel, sinks, result, received_ns)
                    finally:
                        writing["now"] = False
                    if not failed:
                        frames[-1:] = [result.frame.index]
                if writing["stop"]:
                    raise _Stop
        except _Stop:
            pass
        finally:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the sinks close undisturbed ...
            # ... within CLOSE_DEADLINE_S, or not at all: the kernel ends the process (SIG_DFL), since a
            # Python handler never runs while the Rerun SDK blocks in native code (seen: a disconnect
            # after its file writer failed waited for good).
            signal.signal(signal.SIGALRM, signal.SIG_DFL)
            signal.alarm(CLOSE_DEADLINE_S)
            for path, sink in reversed(sinks):
                try:
                    with warnings.catch_warnings(record=True) as said:
                        warnings.simplefilter("always", RuntimeWarning)
                        sink.close()
                    trouble = [w for w in said if issubclass(w.category, RuntimeWarning)]
                    if trouble:  # a sink that warns instead of raising (the Rerun sink: a viewer closed, a file writer stopped)
                        raise RuntimeError(_why(path, str(trouble[0].message)))
                except (OSError, RuntimeError) as exc:
                    if not failed:  # the first error is the one told
                        failed = True
                        what = "could not be finished" if not frames else f"could not be written (after frame {frames[-1]})"
                        channel.reply(("error", _where_what(exc, path, what)))
                    stop_at_last_frame(sink)
                    if path.suffix == ".rrd" and path.exists():
                        cut_rrd_to_whole_messages(path)  # readable up to its last whole message
            report = None
            if self._report is not None and sinks:
                try:
                    report = self._report([s for _, s in sinks])
                except Exception as exc:  # figures only: never worth the records
                    report = {"error": str(exc)}
            import resource

            usage = resource.getrusage(resource.RUSAGE_SELF)
            channel.reply(("closed", report, usage.ru_utime + usage.ru_stime))

    def _write_all(self, channel: Channel, sinks: Sequence[tuple[Path, Any]], result: FrameResult,
                   received_ns: int | None) -> bool:
        for path, sink in sinks:
            try:
                sink.write(result)
            except OSError as exc:
                channel.reply(("error", _where_what(exc, path, f"could not be written at frame {result.frame.index}")))
                stop_at_last_frame(sink)
                return False
        now = time.monotonic_ns()
        latency = None
        if received_ns is not None:
            latency = (now - received_ns) * 1e-6
            for _, sink in sinks:
                write_latency = getattr(sink, "write_latency", None)
                if callable(write_latency):  # on the Rerun timeline too
                    write_latency(result, latency)
        channel.reply(("done", result.frame.index, now, latency))
        return True


def _why(path: Path, message: str) -> str:
    """The likely cause of a write failure a library reported without one (Rerun's file writer)."""
    import resource

    try:
        if os.statvfs(path.parent).f_bavail == 0:
            return "No space left on device"
        limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        if limit != resource.RLIM_INFINITY and path.stat().st_size >= limit - (1 << 20):
            return "File too large"
    except OSError:
        pass
    return message


def message(result: FrameResult, received_ns: int | None = None) -> Packed:
    """What `RecordWriter.write` sends: pickled once, it can go to every writer."""
    return Packed((_FRAME, result, received_ns))


def _where_what(exc: BaseException, path: Path | None, what: str) -> tuple[str, str, str | None]:
    """An OutputError's (where, what, why) for an exception raised writing `path`."""
    where = str(path) if path is not None else str(getattr(exc, "filename", None) or "records")
    why = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
    return where, what, why
