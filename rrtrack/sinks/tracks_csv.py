"""The tracks CSV (`frame,timestamp_ns,track_id,x,y,z,length,width,height,score`): one row per reported person per frame."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from types import TracebackType

from rrtrack.sinks.files import WholeFile
from rrtrack.types import FrameResult

COLUMNS = ("frame", "timestamp_ns", "track_id", "x", "y", "z", "length", "width", "height", "score")


class TracksCsvSink:
    """Writes `frame,timestamp_ns,track_id,x,y,z,length,width,height,score` rows.

    Each frame's rows are written in one piece as the frame comes, so an interrupted run keeps
    every frame processed so far, and a write error (a full disk) leaves the file at the end of
    the last whole frame (OSError raised; the file is cut back there).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = WholeFile(self.path)
        self._text = io.StringIO()
        self._csv = csv.writer(self._text)
        self._csv.writerow(COLUMNS)
        self._put()
        self.rows = 0

    def write(self, result: FrameResult) -> None:
        t, f = result.tracks, result.frame
        for i in range(len(t)):
            c, s = t.centers[i], t.sizes[i]
            self._csv.writerow([f.index, f.stamp_ns, int(t.ids[i]), f"{c[0]:.3f}", f"{c[1]:.3f}", f"{c[2]:.3f}",
                                f"{s[0]:.3f}", f"{s[1]:.3f}", f"{s[2]:.3f}", f"{t.scores[i]:.3f}"])
        self.rows += len(t)
        self._put()

    def _put(self) -> None:
        data = self._text.getvalue()
        self._text.seek(0)
        self._text.truncate()
        if not data:
            return
        good = self._file.tell()
        try:
            self._file.write(data.encode())
        except OSError:
            self._file.cut(good)  # the file ends with the last whole frame
            raise

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TracksCsvSink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
