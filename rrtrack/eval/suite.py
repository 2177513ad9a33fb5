"""`rrtrack eval --suite paper`: every method on the simulated cases and the real captures.

The suite makes (or reuses) the simulated recordings of every case for both sensor presets,
finds the real Jaemin VLP-16 captures when they are at hand, runs each method on each
recording, scores the tracks against the ground truth and hands the results to
`rrtrack.eval.report`, which writes the markdown report and its figures. Everything the
report states comes from `results.json`, which the suite writes first: a report can be
redrawn without running anything again (`rrtrack eval --suite paper --report-only`).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from rrtrack.errors import ConfigError

SUITES = ("paper",)
SENSORS = ("os1-32", "vlp-16")
GATES_M = (0.3, 0.5)
#: The recording whose run is archived, for the bandwidth table (voting paper Table 4).
BANDWIDTH_CASE = "case4"
JAEMIN = "jaemin-vlp16-indoor-people"
JAEMIN_SEQUENCES = ("seq_A_1person", "seq_C_2people")
KITTI = "kitti-tracking-ped-labels"


@dataclass(frozen=True, slots=True)
class SuiteItem:
    """One recording of the suite and its ground truth."""

    name: str
    dataset: str  # "sim" or "jaemin"
    sensor: str
    recording: str
    truth: str
    case: str
    seed: int = 0

    @property
    def key(self) -> str:
        if self.dataset != "sim":
            return f"jaemin_{self.case}"
        return f"{self.case}_{self.sensor}" + (f"_s{self.seed}" if self.seed else "")


def default_work_dir() -> Path:
    """`$XDG_CACHE_HOME/rrtrack/suite`, or `~/.cache/rrtrack/suite`."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rrtrack" / "suite"


def default_data_dir() -> Path | None:
    """The shared real captures (`$RRTRACK_DATA`, else `../shared/data` from the working folder)."""
    for candidate in (os.environ.get("RRTRACK_DATA"), "../shared/data"):
        if candidate and Path(candidate).is_dir():
            return Path(candidate)
    return None


# -- recordings --------------------------------------------------------------------------------------


def _make_recording(case: str, sensor: str, path: str, duration_s: float | None = None, seed: int = 0) -> str:
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.record import write_recording
    from rrtrack.sim.sensors import sensor_by_name

    write_recording(build_case(case, sensor_by_name(sensor, 1.2), seed=seed, duration_s=duration_s), Path(path))
    return path


def sim_items(work_dir: Path, *, sensors: Iterable[str] = SENSORS, cases: Iterable[str] | None = None,
              jobs: int = 2, progress: Callable[[str], None] | None = None,
              duration_s: float | None = None, seeds: Iterable[int] = (0,)) -> list[SuiteItem]:
    """The simulated recordings (default lengths), made in `work_dir/sim` unless present.

    `duration_s` shortens every case (tests); such recordings go in their own folder. `seeds`: the
    scenario seeds (people, speeds, paths, noise); seed 0 keeps the plain names, others add `_s<seed>`.
    """
    from rrtrack.sim.cases import CASES
    from rrtrack.sim.record import truth_csv_path

    rec_dir = work_dir / ("sim" if duration_s is None else f"sim_{duration_s:g}s")
    rec_dir.mkdir(parents=True, exist_ok=True)
    def item(case: str, sensor: str, seed: int) -> SuiteItem:
        stem = f"{case}_{sensor}" + (f"_s{seed}" if seed else "")
        name = f"{case} {sensor}" + (f" seed {seed}" if seed else "")
        rec = rec_dir / f"{stem}.mcap"
        return SuiteItem(name, "sim", sensor, str(rec), str(truth_csv_path(rec)), case, seed)

    items = [item(case, sensor, int(seed)) for seed in seeds for sensor in sensors for case in (cases or CASES)]
    missing = [it for it in items if not (Path(it.recording).is_file() and Path(it.truth).is_file())]
    if missing:
        from tqdm import tqdm

        bar = tqdm(total=len(missing), unit="recording", desc="simulating the cases", disable=None, leave=False)
        try:
            # Fresh worker processes (forkserver), not forks of this one: a process that has run
            # the simulator's parallel raycast holds numba's OpenMP pool, and a forked child that
            # simulates is then terminated ("fork() called from a process already using GNU OpenMP").
            with ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=multiprocessing.get_context("forkserver")) as pool:
                futures = [pool.submit(_make_recording, it.case, it.sensor, it.recording, duration_s, it.seed) for it in missing]
                for it, fut in zip(missing, futures):
                    fut.result()
                    bar.update(1)
                    if progress:
                        progress(f"simulated {it.name}")
        finally:
            bar.close()
    return items


def jaemin_items(data_dir: Path | None) -> list[SuiteItem]:
    """The real VLP-16 captures with person boxes, when `data_dir` holds them."""
    if data_dir is None or not (data_dir / JAEMIN).is_dir():
        return []
    out = []
    for seq in JAEMIN_SEQUENCES:
        folder = data_dir / JAEMIN / seq
        if (folder / "points").is_dir() and (folder / "labels").is_dir():
            out.append(SuiteItem(f"Jaemin {seq}", "jaemin", "vlp-16", str(folder), str(folder / "labels"), seq))
    return out


# -- runs --------------------------------------------------------------------------------------------


def _run_one(item: SuiteItem, method: str, out_dir: Path, *, archive: bool, extra: dict[str, Any]) -> dict[str, Any]:
    from rrtrack.runner import run

    summary = run(item.recording, out_dir, quiet=True, method=method, archive=archive, **extra)
    return summary


def score_run(tracks_csv: Path, truth_path: str) -> dict[str, Any]:
    """Detection and tracking metrics of one run at every gate of the suite."""
    from rrtrack.eval.groundtruth import load_ground_truth, load_reports
    from rrtrack.eval.metrics import evaluate

    return evaluate(load_reports(tracks_csv), load_ground_truth(truth_path), gates_m=GATES_M)


def run_suite(out_dir: Path, *, work_dir: Path | None = None, data_dir: Path | None = None,
              methods: Iterable[str] = ("voting",), sensors: Iterable[str] = SENSORS, cases: Iterable[str] | None = None,
              jobs: int = 2, progress: Callable[[str], None] | None = None, duration_s: float | None = None,
              kitti: bool = True, seeds: Iterable[int] = (0,)) -> dict[str, Any]:
    """Run the paper suite; writes `out_dir/results.json` and returns its content.

    `seeds`: simulate every case at these seeds (default seed 0 only).
    """
    from tqdm import tqdm

    work_dir = work_dir or default_work_dir()
    methods = tuple(methods)
    seeds = tuple(int(x) for x in seeds)
    t0 = time.perf_counter()
    say = progress or (lambda _msg: None)
    items = sim_items(work_dir, sensors=sensors, cases=cases, jobs=jobs, progress=say, duration_s=duration_s, seeds=seeds)
    items += jaemin_items(data_dir)
    t_sim = time.perf_counter() - t0
    results: dict[str, Any] = {"suite": "paper", "machine": machine_facts(), "gates_m": list(GATES_M),
                               "methods": list(methods), "seeds": list(seeds), "items": {}, "runs": {}, "kitti": None,
                               "timing_s": {"recordings": round(t_sim, 1)}}
    for it in items:
        results["items"][it.key] = asdict(it)
    jobs_list = [(it, m) for m in methods for it in items]
    bar = tqdm(total=len(jobs_list), unit="run", desc="rrtrack eval --suite paper", disable=None, leave=False)
    t1 = time.perf_counter()
    try:
        for it, method in jobs_list:
            run_dir = work_dir / ("runs" if duration_s is None else f"runs_{duration_s:g}s") / method / it.key
            extra = _method_options(method, it, run_dir.parent)
            archive = it.dataset == "sim" and it.case == BANDWIDTH_CASE and it.seed == 0
            summary = _run_one(it, method, run_dir, archive=archive, extra=extra)
            metrics = score_run(run_dir / "tracks.csv", it.truth)
            results["runs"].setdefault(method, {})[it.key] = {"summary": _slim(summary), "metrics": metrics,
                                                               "tracks_csv": str(run_dir / "tracks.csv")}
            bar.update(1)
            say(f"{method} {it.name}: F1 {metrics['gates']['0.5']['detection']['f1']:.3f}")
    finally:
        bar.close()
    results["timing_s"]["runs"] = round(time.perf_counter() - t1, 1)
    speed_item = next((it for it in items if it.dataset == "sim" and it.sensor == "os1-32" and it.case == BANDWIDTH_CASE
                       and it.seed == 0), None)
    if speed_item is not None:
        t3 = time.perf_counter()
        results["clustering_speed"] = clustering_speed(speed_item.recording)
        results["timing_s"]["clustering_speed"] = round(time.perf_counter() - t3, 1)
    if kitti and data_dir is not None and (data_dir / KITTI).is_dir():
        from rrtrack.eval.kitti import evaluate_kitti

        t2 = time.perf_counter()
        results["kitti"] = evaluate_kitti(data_dir / KITTI)
        results["timing_s"]["kitti"] = round(time.perf_counter() - t2, 1)
    results["timing_s"]["total"] = round(time.perf_counter() - t0, 1)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(json.dumps(_rounded(results), separators=(",", ":"), default=_json_default))
    return results


def _rounded(value: Any, digits: int = 5) -> Any:
    """Floats rounded for the results file (metrics are reported to 3 digits)."""
    if isinstance(value, float):
        return round(value, digits)
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_rounded(v, digits) for v in value]
    return value


def clustering_speed(recording: str, *, frames: tuple[int, ...] = (10, 60, 110), repeats: int = 20,
                     dbscan_repeats: int = 3) -> dict[str, Any]:
    """Adaptive clustering vs scikit-learn DBSCAN on the same ground-removed 32 x 1024 frames (ms, medians).

    The quick version of benchmarks/bench_cluster.py, so the report shows the issue's 5 ms floor
    measured in the same run as everything else; JIT compile excluded (one warm-up call).
    """
    import itertools
    import statistics

    import numpy as np
    from sklearn.cluster import DBSCAN

    from rrtrack.io import open_source
    from rrtrack.methods.base import guess_sensor
    from rrtrack.stages.clustering import ClusteringParams, cluster, remove_ground, ring_tolerances
    from rrtrack.stages.floor import estimate_floor

    reader = open_source(recording)
    wanted = set(frames)
    picked = [f for f in itertools.islice(reader.frames(), max(frames) + 1) if f.index in wanted]
    params = ClusteringParams()
    sensor = guess_sensor(picked[0])
    edges, tol = ring_tolerances(sensor, params)
    ms_cluster, ms_dbscan, points = [], [], []
    for f in picked:
        floor = estimate_floor(f.points_xyz, rng=np.random.default_rng(0))
        kept, _ = remove_ground(f.points_xyz, floor_z_m=-floor.offset_m, params=params)
        cluster(kept, sensor=sensor, params=params)  # warm-up (JIT / cache load)
        points.append(len(kept))
        for _ in range(repeats):
            t0 = time.perf_counter()
            cluster(kept, sensor=sensor, params=params)
            ms_cluster.append((time.perf_counter() - t0) * 1e3)
        db = DBSCAN(eps=float(tol[0]), min_samples=1)
        for _ in range(dbscan_repeats):
            t0 = time.perf_counter()
            db.fit(kept)
            ms_dbscan.append((time.perf_counter() - t0) * 1e3)
    mc, md = statistics.median(ms_cluster), statistics.median(ms_dbscan)
    return {"recording": Path(recording).name, "frames": list(frames), "points_after_ground_removal": points,
            "cluster_ms_median": round(mc, 3), "dbscan_ms_median": round(md, 2), "dbscan_eps_m": float(tol[0]),
            "ratio": round(md / mc, 1), "repeats": repeats, "dbscan_repeats": dbscan_repeats}


def _method_options(method: str, item: SuiteItem, runs_dir: Path) -> dict[str, Any]:
    """Per-method run options (the online SVM learns on Jaemin A and is scored on C)."""
    if method != "svm" or item.dataset != "jaemin":
        return {}
    # Runs go in order (A before C): C starts from what was learned on A.
    model = runs_dir / f"jaemin_{JAEMIN_SEQUENCES[0]}" / "svm_model.npz"
    if item.case == JAEMIN_SEQUENCES[0]:
        return {}
    return {"svm_model": model} if model.is_file() else {}


def _slim(summary: dict[str, Any]) -> dict[str, Any]:
    keep = ("frames", "hz", "wall_s", "duration_s", "pipeline_ms", "stages", "tracks_total", "bandwidth", "method",
            "svm_learning")
    return {k: summary[k] for k in keep if k in summary}


def _json_default(value: object) -> object:
    if hasattr(value, "tolist"):
        return value.tolist()  # type: ignore[no-any-return]
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def machine_facts() -> dict[str, Any]:
    """What the numbers were measured on: CPU, cores, memory, Python and library versions, commit."""
    import numba
    import numpy
    import rerun

    import rrtrack

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = None
    try:
        mem_gb = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        pass
    commit = None
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                                cwd=Path(rrtrack.__file__).parent).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gb": mem_gb, "os": platform.platform(),
            "python": sys.version.split()[0], "rrtrack": rrtrack.__version__, "commit": commit,
            "numpy": numpy.__version__, "numba": numba.__version__, "rerun_sdk": rerun.__version__,
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}


def check_suite(name: str) -> None:
    if name not in SUITES:
        raise ConfigError("--suite", f"unknown suite {name!r}", "known suites: " + ", ".join(SUITES))
