"""Live runs: a simulated VLP-16 capture sent over 127.0.0.1 to `rrtrack run udp://...` at 1x to 4x its pace.

Targets (issue 12): at 1x with the `.rrd` and the archive written, 0 dropped scans, latency p99
<= 50 ms (last packet of a scan received -> its outputs written) and F1 within 0.01 of the offline
run of the same capture; at 4x scans are dropped (counted) while memory and latency stay flat.
Printed per run: frames, scans dropped, packets lost, latency median / p99, peak RSS (psutil,
sampled every 0.1 s; also the RSS a third of the way through, to show it flat), F1 against the
ground truth and against the offline run's tracks; then the highest pace without drops, with and
without the records.

Two configurations: records off (`--no-rrd --no-archive`) and records on (both written). The
run and the sender (`rrtrack send`) are subprocesses, as a user runs them; each run is stopped
with SIGINT once the capture is sent and its last scans are written. Speed is printed against
the offline run of the same capture in the same session (`rrtrack run X.pcap`, frames/s), not
asserted. Numba compile is not excluded: a live run pays the cache load on its first scan (the
breakdown below shows it), which is what a user sees. The machine is shared: the load average
is printed beside each run. Only the PASS/FAIL lines judge; the exit code is 0 either way.

`--breakdown` adds one 1x run with the records done in this process (the same source, method and
sinks as `rrtrack run`), timing each part of each scan: the wait in the input queue, decoding,
the method, each sink.

    python benchmarks/bench_live.py [--workdir DIR] [--paces 1,2,3,4] [--repeats 1] [--breakdown]

The capture (`rrtrack sim case4 --sensor vlp-16 --duration 30 --packets X.pcap`, two people
walking, 300 turns, with X.gt.csv) is made in --workdir, or reused from there; without
--workdir a temporary folder is used. Only 127.0.0.1 is sent to.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np
import psutil

CASE, DURATION_S = "case4", 30.0
LOOPBACK = "127.0.0.1"
TARGET_P99_MS, TARGET_DF1 = 50.0, 0.01
CONFIGS = {"records off": ("--no-rrd", "--no-archive"), "records on": ()}


def capture_path(workdir: Path) -> Path:
    return workdir / f"{CASE}_vlp-16_{DURATION_S:g}s.pcap"


def capture(workdir: Path) -> tuple[Path, Path]:
    """The simulated capture and its ground truth (made once per workdir)."""
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.packets import write_packets
    from rrtrack.sim.record import truth_csv_path
    from rrtrack.sim.sensors import vlp_16

    path = capture_path(workdir)
    if not path.exists() or not truth_csv_path(path).exists():  # written under a temporary name, renamed when whole
        write_packets(build_case(CASE, vlp_16(), seed=0, duration_s=DURATION_S), path)
    return path, truth_csv_path(path)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "rrtrack.cli.main", *args]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def offline(pcap: Path, out: Path, flags: tuple[str, ...]) -> dict[str, Any]:
    """`rrtrack run X.pcap` (the baseline): its summary."""
    subprocess.run(_cli("run", str(pcap), "--sensor", "vlp-16", "-o", str(out), "--quiet", *flags), check=True,
                   capture_output=True, timeout=600)
    return json.loads((out / "summary.json").read_text())


class RssSampler:
    """The resident memory of a process and its children, every `period_s`, on a thread."""

    def __init__(self, pid: int, period_s: float = 0.1) -> None:
        self.proc = psutil.Process(pid)
        self.samples: list[tuple[float, int]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(period_s,), daemon=True)
        self._thread.start()

    def _run(self, period_s: float) -> None:
        while not self._stop.wait(period_s):
            try:
                rss = self.proc.memory_info().rss + sum(c.memory_info().rss for c in self.proc.children(recursive=True))
            except psutil.Error:
                return
            self.samples.append((time.monotonic(), rss))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def at(self, t: float) -> int:
        """The last sample taken before monotonic time `t` (0 when none)."""
        before = [rss for ts, rss in self.samples if ts <= t]
        return before[-1] if before else 0


def _wait_listening(proc: subprocess.Popen[bytes], port: int, out: Path, timeout_s: float = 60.0) -> None:
    """Until the run's port is bound and its outputs are open (its receiver starts right after them)."""
    me = psutil.Process(proc.pid)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the live run ended early: {proc.communicate()[1].decode()[-500:]}")
        if any(c.laddr and c.laddr.port == port for c in me.net_connections(kind="udp")) and (out / "tracks.csv").exists():
            time.sleep(0.5)  # the .rrd's blueprint sent; an early datagram would only wait in the socket
            return
        time.sleep(0.05)
    raise RuntimeError("the live run never listened")


def _wait_quiet(out: Path, quiet_s: float = 1.5, timeout_s: float = 20.0) -> None:
    """Until tracks.csv has not grown for `quiet_s` (the last queued scans written)."""
    path = out / "tracks.csv"
    size, since = -1, time.monotonic()
    deadline = since + timeout_s
    while time.monotonic() < deadline:
        now_size = path.stat().st_size if path.exists() else 0
        if now_size != size:
            size, since = now_size, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return
        time.sleep(0.1)


def f1_against(tracks: Path, reference: Path, frames: int) -> float:
    """F1 of a tracks CSV against another run's tracks taken as the truth (every frame counts)."""
    from rrtrack.eval.groundtruth import load_reports
    from rrtrack.eval.match import score

    ref = load_reports(reference)
    empty = (np.zeros(0, int), np.zeros((0, 2)))
    truths = {f: (*ref.get(f, empty), np.zeros(len(ref.get(f, empty)[0]), bool)) for f in range(frames)}
    return score(load_reports(tracks), truths, gate_m=0.5).f1


def live(pcap: Path, gt: Path, out: Path, *, pace: float, flags: tuple[str, ...], reference: dict[str, Any]) -> dict[str, Any]:
    """One live run at `pace` (subprocesses: `rrtrack run udp://...` and `rrtrack send`), stopped with SIGINT at the end."""
    from rrtrack.eval.groundtruth import load_truth
    from rrtrack.eval.match import score_files

    port = _free_port()
    load = os.getloadavg()[0]
    proc = subprocess.Popen(_cli("run", f"udp://{LOOPBACK}:{port}", "--sensor", "vlp-16", "-o", str(out), "--quiet", *flags),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait_listening(proc, port, out)
        rss = RssSampler(proc.pid)
        t0 = time.monotonic()
        sent = subprocess.run(_cli("send", str(pcap), "--to", f"{LOOPBACK}:{port}", "--rate", f"{pace:g}"), check=True,
                              capture_output=True, text=True, timeout=DURATION_S / pace + 60)
        t_sent = time.monotonic()
        _wait_quiet(out)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        rss.stop()
        if proc.returncode != 0:
            raise RuntimeError(f"live run exit {proc.returncode}: {err.decode()[-500:]}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    s = json.loads((out / "summary.json").read_text())
    lv = s["live"]
    truth = load_truth(gt)
    f1 = score_files(out / "tracks.csv", truth, gate_m=0.5).f1
    return {
        "pace": pace, "achieved": float(sent.stdout.split(", ")[-1].split("x")[0]), "frames": s["frames"],
        "scans": lv.get("scans_received", s["frames"] + lv["dropped_scans"]), "dropped": lv["dropped_scans"],
        "lost": lv["lost_packets"], "junk": lv["junk_packets"],
        "lat_median": lv["latency_ms"]["median"], "lat_p99": lv["latency_ms"]["p99"],
        "rss_third_mb": rss.at(t0 + (t_sent - t0) / 3) / 1e6, "rss_peak_mb": max((r for _, r in rss.samples), default=0) / 1e6,
        "f1": f1, "df1": f1 - reference["f1"], "f1_vs_offline": f1_against(out / "tracks.csv", reference["tracks"],
                                                                           reference["frames"]),
        "load": load,
    }


def warm_up(work: Path) -> float:
    """The fix proposed for `rrtrack run` on a live source: before listening, run the method and both record sinks on the
    bundled 7-frame sample (numba cache load, first-write set-up); seconds taken."""
    from rrtrack import config as config_mod
    from rrtrack.io import open_source
    from rrtrack.methods import make_method
    from rrtrack.sinks.archive import McapArchiveSink
    from rrtrack.sinks.rerun import RerunSink

    t = time.perf_counter()
    sample = Path(__file__).resolve().parents[1] / "recordings" / "case1_os1-32_0.7s.mcap"
    method = make_method("voting", config_mod.load())
    with RerunSink(work / "warm.rrd") as rrd, McapArchiveSink(work / "warm.mcap", input_topic="warm") as archive:
        for frame in open_source(sample).frames():
            result = method.process(frame)
            rrd.write(result)
            archive.write(result)
    return time.perf_counter() - t


def breakdown(pcap: Path, out: Path, *, warm: bool) -> None:
    """One 1x run with the records in this (fresh) process: where each scan's latency goes."""
    from rrtrack import config as config_mod
    from rrtrack.io.udp import VelodyneUdpSource
    from rrtrack.methods import make_method
    from rrtrack.sinks.archive import McapArchiveSink
    from rrtrack.sinks.rerun import RerunSink
    from rrtrack.sinks.summary import SummarySink
    from rrtrack.sinks.tracks_csv import TracksCsvSink

    out.mkdir(parents=True, exist_ok=True)
    warm_s = warm_up(out) if warm else 0.0
    method = make_method("voting", config_mod.load())
    rows: list[dict[str, float]] = []
    with ExitStack() as stack:
        # The same source as `rrtrack run udp://`, ending 5 s after the last datagram.
        source = stack.enter_context(VelodyneUdpSource(f"udp://{LOOPBACK}:0", sensor="vlp-16", idle_timeout_s=5.0))
        sinks = {"csv": stack.enter_context(TracksCsvSink(out / "tracks.csv")),
                 "summary": stack.enter_context(SummarySink(out / "summary.json")),
                 "archive": stack.enter_context(McapArchiveSink(out / "run.mcap", input_topic="udp")),
                 "rerun": stack.enter_context(RerunSink(out / "run.rrd"))}
        sender = subprocess.Popen(_cli("send", str(pcap), "--to", f"{LOOPBACK}:{source.port}", "--rate", "1"),
                                  stdout=subprocess.DEVNULL)
        stack.callback(lambda: sender.poll() is None and sender.kill())
        watchdog = threading.Timer(DURATION_S + 60, source.stop)
        watchdog.start()
        stack.callback(watchdog.cancel)
        frames = source.frames()
        while True:
            asked = time.monotonic_ns()
            frame = next(frames, None)
            if frame is None:
                break
            got = time.monotonic_ns()
            arrival = source.received_ns.pop(frame.index)
            # Waiting for the sensor is not latency: a scan waits in the queue only once it has arrived.
            row = {"index": frame.index, "wait": max(0, asked - arrival) / 1e6, "decode": (got - max(asked, arrival)) / 1e6}
            t = time.perf_counter()
            result = method.process(frame)
            row["method"] = (time.perf_counter() - t) * 1e3
            for name, sink in sinks.items():
                t = time.perf_counter()
                sink.write(result)
                row[name] = (time.perf_counter() - t) * 1e3
            row["latency"] = (time.monotonic_ns() - arrival) / 1e6
            rows.append(row)
        dropped = source.dropped_scans
    cols = ["wait", "decode", "method", "csv", "summary", "archive", "rerun", "latency"]
    how = f"warmed up first ({warm_s:.2f} s)" if warm else "cold, as `rrtrack run` starts today"
    lat = [r["latency"] for r in rows]
    print(f"\nbreakdown, 1x with the records, {how}: {len(rows)} frames, {dropped} scans dropped, "
          f"latency median {np.median(lat):.1f} ms, p99 {np.percentile(lat, 99):.1f} ms; ms per scan:")
    print("  first scans: " + "  ".join(f"{c}" for c in ["#"] + cols))
    for r in rows[:8]:
        print(f"  {r['index']:>3}  " + "  ".join(f"{r[c]:7.1f}" for c in cols))
    later = rows[10:]
    for label, pick in (("median, scan 10 on", np.median), ("p99, scan 10 on", lambda a: np.percentile(a, 99))):
        print(f"  {label:<20}" + "".join(f"{c} {pick([r[c] for r in later]):6.1f}  " for c in cols))
    slow = [r for r in rows if r["latency"] > TARGET_P99_MS]
    print(f"  scans over {TARGET_P99_MS:g} ms: {len(slow)} of {len(rows)}: "
          + ", ".join(f"#{r['index']} {r['latency']:.0f}" for r in slow[:12]))


def _table(rows: list[dict[str, Any]]) -> None:
    print(f"  {'pace':>5} {'sent':>5} {'frames':>6} {'scans':>5} {'dropped':>7} {'lost':>4} {'lat med':>8} {'lat p99':>8} "
          f"{'RSS 1/3':>8} {'RSS peak':>8} {'F1 gt':>6} {'dF1':>7} {'F1 vs off':>9} {'load':>5}")
    for r in rows:
        print(f"  {r['pace']:>4g}x {r['achieved']:>4.2f}x {r['frames']:>6} {r['scans']:>5} {r['dropped']:>7} {r['lost']:>4} "
              f"{r['lat_median']:>6.1f}ms {r['lat_p99']:>6.1f}ms {r['rss_third_mb']:>6.0f}MB {r['rss_peak_mb']:>6.0f}MB "
              f"{r['f1']:>6.3f} {r['df1']:>+7.3f} {r['f1_vs_offline']:>9.3f} {r['load']:>5.1f}")


def _median_row(runs: list[dict[str, Any]]) -> dict[str, Any]:
    return {k: statistics.median(r[k] for r in runs) if isinstance(runs[0][k], (int, float)) else runs[0][k] for k in runs[0]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path)
    ap.add_argument("--paces", default="1,2,3,4", help="paces to send at, times the recorded one (default 1,2,3,4)")
    ap.add_argument("--repeats", type=int, default=1, help="runs per pace and configuration (the table shows medians)")
    ap.add_argument("--breakdown", action="store_true", help="also time each part of each scan at 1x with the records, "
                    "cold and warmed up (each in a fresh process)")
    ap.add_argument("--breakdown-one", choices=("cold", "warm"), help=argparse.SUPPRESS)  # the fresh process of --breakdown
    args = ap.parse_args()
    if args.breakdown_one:  # before anything else is imported: a fresh process, as `rrtrack run` starts
        breakdown(capture_path(args.workdir), args.workdir / f"breakdown_{args.breakdown_one}", warm=args.breakdown_one == "warm")
        return 0
    from rrtrack.eval.groundtruth import load_truth
    from rrtrack.eval.match import score_files

    paces = [float(p) for p in args.paces.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        work = args.workdir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        pcap, gt = capture(work)
        print(f"capture: {pcap.name}, {pcap.stat().st_size / 1e6:.1f} MB; {os.cpu_count()} cores; "
              f"load average before: {os.getloadavg()[0]:.1f}")
        best: dict[str, float | None] = {}
        verdicts: list[str] = []
        for name, flags in CONFIGS.items():
            tag = name.replace(" ", "_")
            base = offline(pcap, work / f"offline_{tag}", flags)
            reference = {"tracks": work / f"offline_{tag}" / "tracks.csv", "frames": base["frames"],
                         "f1": score_files(work / f"offline_{tag}" / "tracks.csv", load_truth(gt), gate_m=0.5).f1}
            print(f"\n{name}: offline run {base['frames']} frames at {base['hz']:.1f} frames/s "
                  f"({base['hz'] / 10:.2f}x a 10 Hz sensor's pace), F1 {reference['f1']:.3f}")
            rows = []
            for pace in paces:
                runs = [live(pcap, gt, work / f"live_{tag}_{pace:g}x_{k}", pace=pace, flags=flags, reference=reference)
                        for k in range(args.repeats)]
                rows.append(_median_row(runs))
            _table(rows)
            clean = [r["pace"] for r in rows if r["dropped"] == 0]
            best[name] = max(clean) if clean else None
            first = next((r for r in rows if r["pace"] == 1), None)
            if first is not None and name == "records on":
                ok = first["dropped"] == 0 and first["lat_p99"] <= TARGET_P99_MS and abs(first["df1"]) <= TARGET_DF1
                verdicts.append(f"{'PASS' if ok else 'FAIL'}: 1x with the records: {first['dropped']} dropped (target 0), "
                                f"latency p99 {first['lat_p99']:.1f} ms (target <= {TARGET_P99_MS:g}), "
                                f"F1 {first['df1']:+.3f} from offline (target within {TARGET_DF1:g})")
            last = rows[-1]
            if last["pace"] >= 4 and name == "records on":  # records off keeps up with 4x here: nothing to drop
                flat = last["rss_peak_mb"] <= 1.2 * last["rss_third_mb"] and last["lat_p99"] <= 3 * max(last["lat_median"], 1.0)
                verdicts.append(f"{'PASS' if last['dropped'] > 0 and flat else 'FAIL'}: {last['pace']:g}x, {name}: "
                                f"{last['dropped']} dropped (counted), RSS {last['rss_third_mb']:.0f} -> {last['rss_peak_mb']:.0f} MB, "
                                f"latency median {last['lat_median']:.0f} / p99 {last['lat_p99']:.0f} ms (flat: peak RSS <= 1.2x the "
                                "third-way one, p99 <= 3x median)")
        print()
        for name, pace in best.items():
            print(f"highest pace without drops, {name}: {f'{pace:g}x' if pace is not None else 'none of ' + args.paces}")
        for line in verdicts:
            print(line)
        if args.breakdown:
            for how in ("cold", "warm"):
                subprocess.run([sys.executable, __file__, "--workdir", str(work), "--breakdown-one", how], check=True,
                               timeout=DURATION_S + 120)
    return 0


if __name__ == "__main__":
    sys.exit(main())
