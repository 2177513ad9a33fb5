"""The MCAP archive sink: every stage of every frame, in a file Foxglove, Rerun and `rrtrack run` open.

The format (topics, schemas, stage bits, the JSON codec) is `rrtrack.archive.format`, shared
with the reader, `rrtrack.replay`; `writer` holds the sink, `scene` the Foxglove views.
"""

from rrtrack.sinks.archive.writer import McapArchiveSink

__all__ = ["McapArchiveSink"]
