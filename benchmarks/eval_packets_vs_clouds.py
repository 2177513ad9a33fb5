"""Every simulated case written both ways, a VLP-16 cloud MCAP and the same scene as a packet pcap: F1 of each.

    python benchmarks/eval_packets_vs_clouds.py [--cases a,b] [--seed 0] [--method voting] [--work DIR] [--jobs 2]

The two forms of a case share one scene and one ground truth (`rrtrack sim CASE --sensor vlp-16
--packets`); the packets fire every laser at its own time and azimuth, the cloud freezes the
scene at the sweep's start. Scored with rrtrack's evaluation (bird's-eye centre gate 0.5 m). Prints
one row per case and the largest |F1 clouds - F1 packets| (the live issue's gate: 0.01).
Recordings are kept in --work (default a temporary folder) and reused when present.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def one_case(case: str, seed: int, method: str, work: Path) -> tuple[str, float, float]:
    from rrtrack.eval.groundtruth import load_truth
    from rrtrack.eval.match import score_files
    from rrtrack.runner import run
    from rrtrack.sim import packets
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.record import truth_csv_path, write_recording
    from rrtrack.sim.sensors import vlp_16

    cloud, pcap = work / f"{case}_s{seed}.mcap", work / f"{case}_s{seed}.pcap"
    if not (cloud.exists() and pcap.exists()):
        scenario = build_case(case, vlp_16(), seed=seed)
        write_recording(scenario, cloud)
        packets.write_packets(scenario, pcap, truth=False)
    truth = load_truth(truth_csv_path(cloud))
    f1 = []
    for path in (cloud, pcap):
        out = work / f"{path.stem}_{path.suffix[1:]}_{method}"
        run(path, out, method=method, archive=False, rrd=False)
        f1.append(score_files(out / "tracks.csv", truth).f1)
    return case, f1[0], f1[1]


def main(argv: list[str] | None = None) -> int:
    from rrtrack.sim.cases import CASES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--method", default="voting")
    ap.add_argument("--work", type=Path)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    cases = [c for c in args.cases.split(",") if c]
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(one_case, cases, [args.seed] * len(cases), [args.method] * len(cases), [work] * len(cases)))
    print(f"{'case':<20} {'clouds':>7} {'packets':>7} {'diff':>7}   (VLP-16, seed {args.seed}, {args.method}, gate 0.5 m)")
    for case, a, b in rows:
        print(f"{case:<20} {a:7.3f} {b:7.3f} {b - a:+7.3f}")
    worst = max(abs(b - a) for _, a, b in rows)
    print(f"largest |difference| {worst:.4f} (gate 0.01: {'met' if worst <= 0.01 else 'NOT met'})")
    return 0 if worst <= 0.01 else 1


if __name__ == "__main__":
    sys.exit(main())
