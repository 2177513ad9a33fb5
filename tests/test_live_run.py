"""`rrtrack run udp://...` end to end in subprocesses, over 127.0.0.1 only: a replayed scene scores as offline, and however
the run ends (its frames, Ctrl-C, SIGTERM, kill -9) what it wrote is readable and no process of it lives on."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import psutil
import pytest

from rrtrack.replay import read_archive

from conftest import SHARED_DATA, processes_gone

LOOPBACK = "127.0.0.1"
SCENE_S = 3.0  # 30 VLP-16 turns: every subprocess here ends within a few seconds of its sends
RUN_TIMEOUT_S = 60.0  # no run may outlive this; it is killed and the test fails


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """3 s of simulated case 4 as VLP-16 packets with ground truth, and its offline run (`rrtrack run X.pcap`)."""
    from rrtrack.cli.main import main
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.packets import write_packets
    from rrtrack.sim.record import truth_csv_path
    from rrtrack.sim.sensors import vlp_16

    root = tmp_path_factory.mktemp("live")
    pcap = root / "case4.pcap"
    write_packets(build_case("case4", vlp_16(), seed=0, duration_s=SCENE_S), pcap)
    offline = root / "offline"
    assert main(["run", str(pcap), "--sensor", "vlp-16", "-o", str(offline), "--quiet", "--no-rrd", "--no-archive"]) == 0
    frames = json.loads((offline / "summary.json").read_text())["frames"]
    return {"pcap": pcap, "gt": truth_csv_path(pcap), "offline": offline, "frames": frames}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "rrtrack.cli.main", *args]


class LiveRun:
    """`rrtrack run udp://127.0.0.1:PORT --sensor vlp-16 -o OUT --quiet ...` in a subprocess, killed if it outlives the test."""

    def __init__(self, out: Path, *extra: str) -> None:
        self.out = out
        self.port = _free_port()
        self.proc = subprocess.Popen(_cli("run", f"udp://{LOOPBACK}:{self.port}", "--sensor", "vlp-16", "-o", str(out),
                                          "--quiet", *extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.children: list[int] = []

    def wait_receiving(self, timeout_s: float = 30.0) -> None:
        """Until the port is bound and the outputs are open (the receiver starts right after them)."""
        deadline = time.monotonic() + timeout_s
        me = psutil.Process(self.proc.pid)
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, self.proc.communicate()
            bound = any(c.laddr and c.laddr.port == self.port for c in me.net_connections(kind="udp"))
            if bound and (self.out / "tracks.csv").exists():
                self.children = [c.pid for c in me.children(recursive=True)]
                time.sleep(0.5)  # the last outputs opened (the .rrd's blueprint); a datagram early would only wait
                return
            time.sleep(0.05)
        raise AssertionError("the live run never listened")

    def send(self, path: Path, *, rate: str = "1", timeout_s: float = 30.0) -> str:
        """`rrtrack send PATH --to 127.0.0.1:PORT --rate RATE`; its report line."""
        sent = subprocess.run(_cli("send", str(path), "--to", f"{LOOPBACK}:{self.port}", "--rate", rate),
                              capture_output=True, text=True, timeout=timeout_s)
        assert sent.returncode == 0, sent.stderr
        return sent.stdout

    def datagrams(self, *payloads: bytes) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for payload in payloads:
                s.sendto(payload, (LOOPBACK, self.port))

    def wait_frames(self, n: int, timeout_s: float = 30.0) -> None:
        """Until tracks.csv holds a row of frame >= n - 1 (the run has written about n frames)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, self.proc.communicate()
            rows = (self.out / "tracks.csv").read_text().splitlines()[1:]
            if rows and max(int(r.split(",")[0]) for r in rows if r.count(",") >= 9) >= n - 1:
                return
            time.sleep(0.1)
        raise AssertionError(f"the live run did not write {n} frames")

    def end(self, timeout_s: float = RUN_TIMEOUT_S) -> tuple[int, str]:
        try:
            _, err = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        return self.proc.returncode, err

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate(timeout=10)

    def summary(self) -> dict:
        return json.loads((self.out / "summary.json").read_text())


@pytest.fixture
def live(tmp_path: Path) -> object:
    runs: list[LiveRun] = []

    def start(*extra: str, out: str = "out") -> LiveRun:
        runs.append(LiveRun(tmp_path / out, *extra))
        return runs[-1]

    yield start
    for run in runs:
        run.kill()


def _track_rows(path: Path) -> list[str]:
    return (path / "tracks.csv").read_text().splitlines()[1:]


def test_a_scene_sent_at_recorded_pace_scores_as_its_offline_run(scene: dict, live: object) -> None:
    """1x over UDP: the run ends by itself at --frames, exit 0, no scan dropped, and the tracks score as the offline run's."""
    from rrtrack.eval.groundtruth import load_truth
    from rrtrack.eval.match import score_files

    n = scene["frames"]
    run = live("--frames", f"0:{n}", "--duration", "20")  # --duration: a backstop, never reached
    run.wait_receiving()
    report = run.send(scene["pcap"], rate="1")
    assert "1.00x the recorded pace" in report
    code, err = run.end()
    assert code == 0, err
    summary = run.summary()
    assert "stopped" not in summary and summary["frames"] == n  # ended by --frames: every turn arrived
    counters = summary["live"]
    assert (counters["dropped_scans"], counters["lost_packets"], counters["junk_packets"]) == (0, 0, 0), counters
    assert counters["latency_ms"]["scans"] == n
    truth = load_truth(scene["gt"])
    online = score_files(run.out / "tracks.csv", truth, gate_m=0.5)
    offline = score_files(scene["offline"] / "tracks.csv", truth, gate_m=0.5)
    assert offline.f1 > 0.5 and abs(online.f1 - offline.f1) <= 0.01, (online, offline)
    archived = list(read_archive(run.out / "run.mcap"))
    assert [r.frame.index for r in archived] == list(range(n))
    assert processes_gone(run.children + [run.proc.pid])


@pytest.mark.parametrize("how", ["SIGINT", "SIGTERM"])
def test_a_signal_ends_a_waiting_live_run_cleanly(how: str, scene: dict, live: object) -> None:
    """Ctrl-C or SIGTERM while the run waits for packets: exit 0, summary says stopped, archive and .rrd whole, nothing left."""
    from rerun.chunk import RrdReader

    run = live()
    run.wait_receiving()
    run.send(scene["pcap"], rate="2")
    run.wait_frames(scene["frames"] - 2)
    time.sleep(0.5)  # the last turn written: the run now waits for packets that do not come
    run.proc.send_signal(getattr(signal, how))
    code, err = run.end(timeout_s=20)
    assert code == 0, err
    summary = run.summary()
    frames = summary["frames"]
    assert summary["stopped"] == f"interrupted ({how}) after {frames} frame(s)" and frames >= scene["frames"] - 2
    assert summary["live"]["dropped_scans"] == 0, summary["live"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # finished: no damage warning
        archived = list(read_archive(run.out / "run.mcap"))
    assert len(archived) == frames
    chunks = list(RrdReader(run.out / "run.rrd").stream().to_chunks())
    assert any("world/tracks" in str(c.entity_path) for c in chunks)
    assert all(int(r.split(",")[0]) <= archived[-1].frame.index for r in _track_rows(run.out))
    assert processes_gone(run.children + [run.proc.pid])


def test_kill_9_of_a_live_run_leaves_every_frame_written(scene: dict, live: object) -> None:
    """kill -9 of a live run runs no cleanup in it: its record writer finishes the archive with every frame handed over,
    summary.json says the run never finished, no process is left."""
    run = live()
    run.wait_receiving()
    run.send(scene["pcap"], rate="2")
    run.wait_frames(scene["frames"] - 2)
    time.sleep(0.5)  # every received turn written
    written = sorted({int(r.split(",")[0]) for r in _track_rows(run.out)})
    os.kill(run.proc.pid, signal.SIGKILL)
    run.end(timeout_s=10)
    assert run.proc.returncode == -signal.SIGKILL
    assert json.loads((run.out / "summary.json").read_text())["running"] is True
    archived = [r.frame.index for r in read_archive(run.out / "run.mcap")]  # whole: no damage warning
    assert set(written) <= set(archived) and len(archived) >= scene["frames"] - 2
    assert processes_gone(run.children + [run.proc.pid])


def test_a_port_in_use_is_one_line_and_exit_1(tmp_path: Path) -> None:
    """Another socket on the port: exit 1 at once, one line naming the address, nothing written."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind((LOOPBACK, 0))
        port = holder.getsockname()[1]
        proc = subprocess.run(_cli("run", f"udp://{LOOPBACK}:{port}", "--sensor", "vlp-16", "-o", str(tmp_path / "out")),
                              capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"rrtrack run: error: udp://127.0.0.1:{port}: UDP port already in use"), lines
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_another_sensors_packets_junk_and_loss_are_counted(scene: dict, live: object, tmp_path: Path) -> None:
    """Ouster packets, junk datagrams and a capture with 5 packets cut: counted as junk and lost, the turns still come."""
    from rrtrack.io.pcap import read_udp, write_pcap

    ouster = SHARED_DATA / "ouster-sdk-test-captures" / "OS-1-32-G_v2.1.1_1024x10.pcap"
    lossy = tmp_path / "lossy.pcap"
    kept = [(p.stamp_ns, p.payload) for k, p in enumerate(read_udp(scene["pcap"], dst_port=2368)) if not 1000 <= k < 1005]
    write_pcap(lossy, kept)
    run = live("--no-rrd")
    run.wait_receiving()
    run.datagrams(b"hello", bytes(1206))  # too short; the right size without block flags
    ouster_packets = 0
    if ouster.exists():  # another sensor's capture, as a misconfigured network would deliver it
        ouster_packets = int(run.send(ouster, rate="max").split()[1])
    run.send(lossy, rate="2")
    run.wait_frames(scene["frames"] - 2)
    time.sleep(0.5)
    run.proc.send_signal(signal.SIGINT)
    code, err = run.end(timeout_s=20)
    assert code == 0, err
    counters = run.summary()["live"]
    assert counters["junk_packets"] >= 2 + ouster_packets, counters
    assert counters["lost_packets"] == 5 and counters["dropped_scans"] == 0, counters
    assert run.summary()["frames"] >= scene["frames"] - 2
    if not ouster.exists():
        pytest.skip(f"the Ouster capture is absent ({ouster}): junk datagrams and loss checked only")
