"""The cost per person: the voting pipeline's time per frame with eight people against one, in the same hall.

Recordings (made in --workdir or a temporary folder, 30 s at 10 Hz, both from `rrtrack.sim`):
`crowd_of_eight` (a 12 m hall: six walking in lanes 1.2 m apart, two standing still) and the
same hall with one of those walkers alone (same seed, same lane, same furniture). Each is run
through the voting method in memory (decoded once, compile excluded by a warm-up pass); per-frame
pipeline time is the sum of the FrameResult stage times (what summary.json reports), median and
p99 over the frames after background learning, medians of --repeats passes. Printed: both, their
ratio, and the cost of each further person ((eight - one) / 7) in ms and as a share of one
person's frame. Issue 15 asks for the number, not a target; the exit code is 0.

    python benchmarks/bench_crowd.py [--workdir DIR] [--repeats 3] [--sensor os1-32]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
from pathlib import Path

import numpy as np

from rrtrack.io import open_source
from rrtrack.methods import make_method
from rrtrack.sim.cases import build_case
from rrtrack.sim.record import write_recording
from rrtrack.sim.sensors import sensor_by_name

DURATION_S = 30.0


def recordings(workdir: Path, sensor: str) -> dict[str, Path]:
    model = sensor_by_name(sensor, 1.2)
    crowd = build_case("crowd_of_eight", model, seed=0, duration_s=DURATION_S)
    one = dataclasses.replace(crowd, case="one_in_the_hall", people=crowd.people[:1])
    out = {}
    for scenario in (one, crowd):
        path = workdir / f"{scenario.case}_{sensor}.mcap"
        if not path.exists():
            write_recording(scenario, path)
        out[scenario.case] = path
    return out


def frame_ms(path: Path) -> list[float]:
    """Pipeline ms of each frame after background learning (one in-memory pass)."""
    frames = list(open_source(path).frames())
    method = make_method("voting")
    out = []
    for f in frames:
        result = method.process(f)
        if not result.background_learning:
            out.append(sum(s.ms for s in result.stages))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sensor", default="os1-32")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.workdir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        recs = recordings(work, args.sensor)
        frame_ms(recs["one_in_the_hall"])  # numba compile / cache load
        med: dict[str, list[float]] = {name: [] for name in recs}
        p99: dict[str, list[float]] = {name: [] for name in recs}
        for _ in range(args.repeats):
            for name, path in recs.items():  # interleaved
                ms = frame_ms(path)
                med[name].append(statistics.median(ms))
                p99[name].append(float(np.percentile(ms, 99)))
        one, eight = (statistics.median(med[n]) for n in ("one_in_the_hall", "crowd_of_eight"))
        print(f"voting pipeline, {args.sensor}, {DURATION_S:g} s hall recordings, after background learning; "
              f"medians of {args.repeats}:")
        for name in recs:
            print(f"  {name:<18} {statistics.median(med[name]):6.2f} ms/frame median, p99 {statistics.median(p99[name]):6.2f} ms")
        per = (eight - one) / 7
        print(f"  eight / one: {eight / one:.2f}x; each further person {per:.2f} ms a frame ({per / one:.0%} of one person's frame)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
