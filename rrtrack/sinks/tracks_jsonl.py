"""The tracks as JSON lines (`rrtrack run ... --tracks-out -`): one object per frame, for scripts.

    {"frame": 12, "timestamp_ns": 1700000001200000000, "tracks": [{"track_id": 1, "x": 2.104, "y": -0.351,
     "z": 0.874, "length": 0.512, "width": 0.447, "height": 1.702, "score": 0.833}]}

The fields are the tracks CSV's columns (`rrtrack.sinks.tracks_csv.COLUMNS`), the numbers rounded
to the CSV's three decimals, so a line and the CSV rows of its frame hold the same values. A frame
without people is a line with an empty list: a reader sees the time go by. Each line is flushed
as it is written, so `rrtrack run ... --tracks-out - | jq` follows a run live.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from types import TracebackType
from typing import Any, TextIO

from rrtrack.sinks.tracks_csv import COLUMNS
from rrtrack.types import FrameResult

_TRACK_FIELDS = COLUMNS[2:]  # track_id, x, y, z, length, width, height, score


def tracks_line(result: FrameResult) -> dict[str, Any]:
    """One frame's JSON object: frame, timestamp_ns and its tracks with the CSV's columns."""
    t, f = result.tracks, result.frame
    tracks = []
    for i in range(len(t)):
        c, s = t.centers[i], t.sizes[i]
        values = (float(c[0]), float(c[1]), float(c[2]), float(s[0]), float(s[1]), float(s[2]), float(t.scores[i]))
        # round(x, 3) is the value of the CSV's f"{x:.3f}" (both round the double correctly).
        tracks.append(dict(zip(_TRACK_FIELDS, (int(t.ids[i]), *(round(v, 3) for v in values)))))
    return {"frame": int(f.index), "timestamp_ns": int(f.stamp_ns), "tracks": tracks}


class TracksJsonlSink:
    """Writes one JSON line per frame to a stream or a file.

    A reader that goes away (`| head`, a closed pipe) ends the output quietly: the run goes on,
    `pipe_closed` turns True and nothing more is written. On standard output the process's
    stdout is then pointed at /dev/null, so Python's own flush at exit stays quiet too.

    Args:
        out: a text stream (left open on close), "-" for standard output, or a file path.

    Attributes:
        lines: lines written.
        pipe_closed: the reader went away.
    """

    def __init__(self, out: TextIO | str | Path = "-") -> None:
        if isinstance(out, (str, Path)) and str(out) != "-":
            self._stream: TextIO = Path(out).open("w")
            self._owned = True
        else:
            self._stream = sys.stdout if isinstance(out, (str, Path)) else out
            self._owned = False
        self.lines = 0
        self.pipe_closed = False

    def write(self, result: FrameResult) -> None:
        if self.pipe_closed:
            return
        try:
            self._stream.write(json.dumps(tracks_line(result), separators=(",", ":")) + "\n")
            self._stream.flush()
        except BrokenPipeError:
            self._gone()
            return
        self.lines += 1

    def _gone(self) -> None:
        """The reader closed the pipe: write nothing more (Python docs, "Note on SIGPIPE")."""
        self.pipe_closed = True
        if self._stream is sys.stdout:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)

    def close(self) -> None:
        """Close the file the sink opened (a stream given is left open)."""
        if self._owned and not self._stream.closed:
            try:
                self._stream.close()
            except BrokenPipeError:  # a named pipe whose reader left
                self.pipe_closed = True

    def __enter__(self) -> TracksJsonlSink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
