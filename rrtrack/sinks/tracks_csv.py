"""The tracks CSV (`frame,timestamp_ns,track_id,x,y,z,length,width,height,score`): one row per reported person per frame."""

from __future__ import annotations

import csv
from pathlib import Path
from types import TracebackType

from rrtrack.types import FrameResult

COLUMNS = ("frame", "timestamp_ns", "track_id", "x", "y", "z", "length", "width", "height", "score")


class TracksCsvSink:
    """Writes `frame,timestamp_ns,track_id,x,y,z,length,width,height,score` rows.

    Rows are flushed every frame, so an interrupted run keeps every frame processed so far.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = self.path.open("w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(COLUMNS)
        self.rows = 0

    def write(self, result: FrameResult) -> None:
        t, f = result.tracks, result.frame
        for i in range(len(t)):
            c, s = t.centers[i], t.sizes[i]
            self._csv.writerow([f.index, f.stamp_ns, int(t.ids[i]), f"{c[0]:.3f}", f"{c[1]:.3f}", f"{c[2]:.3f}",
                                f"{s[0]:.3f}", f"{s[1]:.3f}", f"{s[2]:.3f}", f"{t.scores[i]:.3f}"])
        self.rows += len(t)
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> TracksCsvSink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
