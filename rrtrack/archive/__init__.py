"""The rrtrack MCAP archive: one format (`format`), written by `rrtrack.sinks.archive.McapArchiveSink`
and read back by `rrtrack.replay.read_archive`; `source` names the recording a stages archive
was made from (path and `content_hash`)."""
