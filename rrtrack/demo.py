"""The demo: the main job on a simulated recording that needs no data of the user's.

`ensure_recording` makes (or reuses) a 20 s simulated case-1 recording of one person walking
in an office, seen by an OS1-32 at 1.2 m, with its ground truth beside it; `run_demo` runs the
voting method on it through the library's run loop (`rrtrack.runner.run`), with the archive
and the Rerun record, and scores the tracks against the ground truth.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rrtrack.sim.cases import build_case
from rrtrack.sim.record import truth_csv_path, write_recording
from rrtrack.sim.sensors import os1_32

DEMO_CASE, DEMO_SEED, DEMO_DURATION_S = "case1", 0, 20.0


def default_dir() -> Path:
    """`$XDG_CACHE_HOME/rrtrack/demo`, or `~/.cache/rrtrack/demo`."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rrtrack" / "demo"


def ensure_recording(out_dir: Path, *, force: bool = False,
                     progress: Callable[[int, int], None] | None = None) -> tuple[Path, bool]:
    """The demo recording in `out_dir`, made unless present; returns (path, made_now)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{DEMO_CASE}_os1-32_seed{DEMO_SEED}_{DEMO_DURATION_S:g}s.mcap"
    if not force and path.is_file() and truth_csv_path(path).is_file():
        return path, False
    write_recording(build_case(DEMO_CASE, os1_32(), seed=DEMO_SEED, duration_s=DEMO_DURATION_S), path, progress=progress)
    return path, True


def run_demo(recording: Path, out_dir: Path) -> dict[str, Any]:
    """Run the voting method on the demo recording into `out_dir/run`, score it, return the summary."""
    from rrtrack.eval.groundtruth import load_truth
    from rrtrack.eval.match import score_files
    from rrtrack.runner import run

    run_dir = out_dir / "run"
    summary = run(str(recording), run_dir, archive=True, rrd=True, quiet=True)
    s = score_files(run_dir / "tracks.csv", load_truth(truth_csv_path(recording)), gate_m=0.5)
    summary["score"] = {"gate_m": 0.5, "precision": round(s.precision, 4), "recall": round(s.recall, 4),
                        "f1": round(s.f1, 4), "id_switches": s.id_switches}
    return summary
