"""Write a scenario as a recording: MCAP (clouds + ground truth + metadata) and a ground-truth CSV.

The MCAP holds ROS 2 `sensor_msgs/msg/PointCloud2` on the sensor driver's usual topic
(`/ouster/points`, `/velodyne_points`), one JSON ground-truth message per sweep on
`/rrtrack/ground_truth` and one JSON metadata message (case, sensor, seed, room, people's
scripts, moving objects that are not people, the tracked id) on `/rrtrack/sim_metadata`.
Next to it, `<name>.gt.csv` holds the person ground truth as a ground-truth CSV (`rrtrack.sim.groundtruth`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rrtrack.io.write import CloudMcapWriter
from rrtrack.sim.groundtruth import TruthCsvWriter, json_payload
from rrtrack.sim.raycast import label_names
from rrtrack.sim.scene import Scenario
from rrtrack.sim.simulate import START_NS, simulate

GROUND_TRUTH_TOPIC = "/rrtrack/ground_truth"
METADATA_TOPIC = "/rrtrack/sim_metadata"


def truth_csv_path(recording_path: str | Path) -> Path:
    """`run.mcap` (or the packets, `run.pcap`) -> `run.gt.csv`, in the same folder."""
    p = Path(recording_path)
    stem = next((p.name[: -len(s)] for s in (".mcap", ".pcap") if p.name.endswith(s)), p.name)
    return p.with_name(stem + ".gt.csv")


@dataclass(frozen=True, slots=True)
class RecordingSummary:
    """What `write_recording` wrote."""

    mcap_path: Path
    csv_path: Path
    frames: int
    points: int
    person_rows: int


def metadata(scenario: Scenario) -> dict[str, object]:
    """The metadata message: the scenario plus topics and the label table of the simulator."""
    d = scenario.describe()
    d["topics"] = {"points": scenario.sensor.topic, "ground_truth": GROUND_TRUTH_TOPIC}
    d["labels"] = {str(k): v for k, v in label_names(scenario).items()}
    d["ground_truth_box"] = "axis-aligned box of the whole body at the sweep's stamp, sensor frame"
    return d


def write_recording(
    scenario: Scenario,
    path: str | Path,
    *,
    csv_path: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RecordingSummary:
    """Render every sweep of `scenario` into an MCAP file and a ground-truth CSV.

    Files are written under a temporary name and renamed when complete, so an interrupted
    run never leaves a file that looks finished.

    Args:
        scenario: what to record.
        path: the MCAP file to write.
        csv_path: the CSV to write (default: `truth_csv_path(path)`).
        progress: called as progress(done, total) after each sweep.
    """
    path = Path(path)
    csv_out = Path(csv_path) if csv_path is not None else truth_csv_path(path)
    tmp_mcap = path.with_name(path.name + ".partial")
    tmp_csv = csv_out.with_name(csv_out.name + ".partial")
    total = scenario.frame_count
    frames = points = rows = 0
    try:
        with CloudMcapWriter(tmp_mcap, topic=scenario.sensor.topic) as mcap, TruthCsvWriter(tmp_csv) as csv:
            mcap.write_json(METADATA_TOPIC, metadata(scenario), log_time_ns=START_NS, schema_name="rrtrack.SimMetadata")
            for sim in simulate(scenario):
                mcap.write(sim.frame)
                mcap.write_json(GROUND_TRUTH_TOPIC, json_payload(sim.truth), log_time_ns=sim.frame.stamp_ns,
                                schema_name="rrtrack.GroundTruth")
                csv.write(sim.truth)
                frames += 1
                points += len(sim.frame)
                rows += len(sim.truth.people)
                if progress is not None:
                    progress(frames, total)
        os.replace(tmp_mcap, path)
        os.replace(tmp_csv, csv_out)
    finally:
        for tmp in (tmp_mcap, tmp_csv):
            if tmp.exists():
                tmp.unlink()
    return RecordingSummary(path, csv_out, frames, points, rows)
