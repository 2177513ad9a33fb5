"""The Rerun sink: every stage of every frame, scrubbable on the `frame` and `sensor_time` timelines.

Coordinates. The scene is drawn in the **floor frame** (`world`: z up from the floor,
RIGHT_HAND_Z_UP), the frame the voting records are in. The raw scan is sensor-frame and is
logged unchanged under `world/sensor`, whose `Transform3D` is the frame's `floor_from_sensor`
(logged when it changes), so the viewer places it; tracks, which are few, are converted to the
floor frame by the sink (their sizes and velocities are floor-frame already); the svm method's
clusters stay in the sensor frame, under `world/sensor`.

Modules: `sink` (the `RerunSink`: recording stream, file / viewer / web, static facts,
timelines, points, tracks, stats, text log), one view per records kind -- `voting` (ROIs,
voxels, objects and votes) and `svm` (clusters, learning) -- picked by `records.kind`, and
`common` (class ids, colours, typed columns). Each module's docstring lists its entities.

The same FrameResults always give the same record (`rerun rrd compare` equal), so a replayed
archive can be checked against the live run: the logging-time and log-tick timelines are off,
a file-only record is cut into chunks by size and rows, not by a wall-clock tick, and NaN is
logged as null (the comparison finds NaN != NaN). Two processes may still write the chunks of one
entity in another order (the SDK's batcher): compare records of different processes with
`--unordered`.
"""

from rrtrack.sinks.rerun.sink import VIEWS, RerunSink, SinkCost, rerun_binary

__all__ = ["VIEWS", "RerunSink", "SinkCost", "rerun_binary"]
