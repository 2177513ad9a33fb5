"""rrtrack: detect, classify and track people in 3D LiDAR scans, with every stage on the record.

The Python API is the one the `rrtrack` command uses::

    import rrtrack

    source = rrtrack.open_source("recording.mcap")           # any input `rrtrack run` reads
    method = rrtrack.make_method("voting", rrtrack.load_config("my.toml"))  # or "svm", "hybrid"
    for result in rrtrack.track(source, method, frames="0:100"):
        print(result.frame.index, result.tracks.ids, result.tracks.centers)

    with rrtrack.RerunSink("run.rrd") as rrd:               # sinks see every result
        for result in rrtrack.track("recording.mcap", "svm", sinks=[rrd]):
            ...

    summary = rrtrack.run("recording.mcap", "out", method="hybrid", archive=True, rrd=True)

Names are imported on first use, so `import rrtrack` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> (module, attribute)
_API = {
    "open_source": ("rrtrack.io", "open_source"),
    "load_config": ("rrtrack.config", "load"),
    "Config": ("rrtrack.config", "Config"),
    "make_method": ("rrtrack.methods", "make_method"),
    "METHODS": ("rrtrack.types", "METHOD_NAMES"),
    "track": ("rrtrack.runner", "track"),
    "run": ("rrtrack.runner", "run"),
    "read_archive": ("rrtrack.replay", "read_archive"),
    "RerunSink": ("rrtrack.sinks.rerun", "RerunSink"),
    "McapArchiveSink": ("rrtrack.sinks.archive", "McapArchiveSink"),
    "TracksCsvSink": ("rrtrack.sinks.tracks_csv", "TracksCsvSink"),
    "SummarySink": ("rrtrack.sinks.summary", "SummarySink"),
    "Frame": ("rrtrack.types", "Frame"),
    "FrameResult": ("rrtrack.types", "FrameResult"),
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'rrtrack' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
