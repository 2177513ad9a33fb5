"""Start-up time: `rrtrack --help` and `rrtrack info FILE`, each in a fresh process, against `import numpy`.

Targets (issue "commands start fast"): `rrtrack --help` <= 0.5 s and `rrtrack info FILE` <= 0.5 s,
FILE a 3 s OS1-32 MCAP of PointCloud2 (`rrtrack sim case1 -o FILE --duration 3`: 30 frames).
Printed as the median wall time of --repeats fresh processes (interleaved, after one untimed
warm-up of each: the page cache), with min, max and the ratio against the baseline measured in the
same run: `python -c "import numpy"`, the floor of any command that touches a point cloud. Only
the PASS/FAIL lines judge; the exit code is 0 either way.

    python benchmarks/bench_startup.py [--work DIR] [--repeats 5] [--bytecode-cache]

The processes inherit this environment. Where it sets PYTHONDONTWRITEBYTECODE (the sandbox the
issue was measured in does), every module is compiled again at each start; --bytecode-cache measures instead the starts
of an installed package, with compiled modules cached (PYTHONPYCACHEPREFIX=DIR/pycache; filled by
the warm-up). The recording is made in --work, or reused from there; without --work a temporary
folder is used.
"""

from __future__ import annotations

import argparse
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASE, SENSOR, DURATION_S = "case1", "os1-32", 3.0
TARGET_S = 0.5


def recording(work: Path) -> Path:
    path = work / f"{CASE}_{SENSOR}_{DURATION_S:g}s.mcap"
    if not path.exists():  # write_recording renames into place when complete: an existing file is whole
        from rrtrack.sim.cases import build_case
        from rrtrack.sim.record import write_recording
        from rrtrack.sim.sensors import sensor_by_name

        write_recording(build_case(CASE, sensor_by_name(SENSOR, 1.2), seed=0, duration_s=DURATION_S), path)
    return path


def rrtrack_command() -> list[str]:
    """The console script beside this interpreter (what a user runs), else `python -m rrtrack.cli.main`."""
    script = Path(sys.executable).parent / "rrtrack"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "rrtrack.cli.main"]


def wall_s(cmd: list[str], env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{shlex.join(cmd)} failed (exit {done.returncode}): {done.stderr.decode()[-2000:]}")
    return wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", "--workdir", type=Path, dest="work")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--bytecode-cache", action="store_true", help="cache compiled modules in WORK/pycache")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rec = recording(work)
        env = dict(os.environ)
        if args.bytecode_cache:
            env.pop("PYTHONDONTWRITEBYTECODE", None)
            env["PYTHONPYCACHEPREFIX"] = str(work / "pycache")
        rrtrack = rrtrack_command()
        commands = {
            'python -c "import numpy"': [sys.executable, "-c", "import numpy"],
            "rrtrack --help": [*rrtrack, "--help"],
            f"rrtrack info {rec.name}": [*rrtrack, "info", str(rec)],
        }
        for cmd in commands.values():  # warm-up: page cache (and the bytecode cache with --bytecode-cache)
            wall_s(cmd, env)
        walls: dict[str, list[float]] = {name: [] for name in commands}
        for _ in range(args.repeats):
            for name, cmd in commands.items():
                walls[name].append(wall_s(cmd, env))
        median = {name: statistics.median(values) for name, values in walls.items()}
        base = median['python -c "import numpy"']
        cached = "cached" if args.bytecode_cache else ("compiled at each start" if env.get("PYTHONDONTWRITEBYTECODE")
                                                       else "as this environment caches it")
        print(f"recording: {rec.name}, {rec.stat().st_size / 1e6:.1f} MB; rrtrack = {shlex.join(rrtrack)}; "
              f"bytecode {cached}; median of {args.repeats} fresh processes (interleaved)")
        print(f"  {'command':<36}{'median s':>10}{'min':>8}{'max':>8}{'x numpy':>9}   runs")
        for name, values in walls.items():
            runs = " ".join(f"{v:.3f}" for v in values)
            print(f"  {name:<36}{median[name]:>10.3f}{min(values):>8.3f}{max(values):>8.3f}{median[name] / base:>9.2f}   {runs}")
        print()
        for name in list(commands)[1:]:
            ok = median[name] <= TARGET_S
            print(f"{'PASS' if ok else 'FAIL'}: {name} starts and ends in {median[name]:.3f} s = {median[name] / base:.2f}x "
                  f"import numpy ({base:.3f} s) (target <= {TARGET_S:g} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
