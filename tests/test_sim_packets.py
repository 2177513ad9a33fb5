"""Simulated VLP-16 packets: layout, firing timing, 2 mm steps, decoded points, same scores as clouds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import velodyne_decoder as vd  # noqa: E402  (a core dependency: missing must fail)

from rrtrack.io.pcap import read_udp
from rrtrack.sim import packets as P
from rrtrack.sim.cases import build_case
from rrtrack.sim.sensors import os1_32, vlp_16
from rrtrack.sim.simulate import START_NS


@pytest.fixture(scope="module")
def short() -> tuple[object, list[P.TurnFirings], list[tuple[int, bytes, int]]]:
    """Case 4 (two people walking) for 0.5 s: every turn as simulated and the packets sent."""
    scenario = build_case("case4", vlp_16(), seed=0, duration_s=0.5)
    turns: list[P.TurnFirings] = []
    sent = list(P.packets(scenario, turns=turns.append))
    return scenario, turns, sent


def _data(sent: list[tuple[int, bytes, int]]) -> tuple[np.ndarray, np.ndarray]:
    stamps = np.array([s for s, _, port in sent if port == P.DATA_PORT], np.int64)
    raw = np.frombuffer(b"".join(p for _, p, port in sent if port == P.DATA_PORT), P.PACKET)
    return stamps, raw


def test_packet_layout(short: tuple) -> None:
    """1206-byte payloads, 12 blocks flagged FF EE, factory bytes 0x37 0x22, position packets of 512 bytes."""
    _, _, sent = short
    data = [p for _, p, port in sent if port == P.DATA_PORT]
    assert data and all(len(p) == 1206 for p in data)
    for p in data[:50]:
        assert all(p[100 * k : 100 * k + 2] == b"\xff\xee" for k in range(12))
        assert p[1204:] == b"\x37\x22"
    position = [(s, p) for s, p, port in sent if port == P.POSITION_PORT]
    assert [len(p) for _, p in position] == [512]  # the capture spans 0.5 s around t = 0
    assert position[0][0] == START_NS


def test_firing_timing_and_azimuth_stagger(short: tuple) -> None:
    """Blocks 110.592 µs apart advance 0.398 deg; lasers within a sequence fire 0.0083 deg apart."""
    scenario, turns, sent = short
    stamps, raw = _data(sent)
    az = raw["blocks"]["azimuth"].astype(np.int64)
    step = (np.diff(az, axis=1) % 36000).ravel()
    expected = 110.592e-6 * scenario.sensor.rate_hz * 36000  # 39.81 hundredths of a degree
    assert set(np.unique(step)) <= {39, 40} and abs(step.mean() - expected) < 0.05
    # Packets' timestamps: µs past the hour of the first firing, 1327.104 µs apart.
    tod = raw["stamp_us"].astype(np.int64)
    assert set(np.unique(np.diff(tod))) <= {1327, 1328}
    first_fire_ns = stamps - P.PACKET_PERIOD_NS  # the pcap stamp is the end of the last firing
    np.testing.assert_array_equal(tod, (first_fire_ns // 1000) % 3_600_000_000)
    # The stagger between rings: laser j fires j x 2.304 µs after laser 0, at a later azimuth.
    f = turns[2]
    stagger = (f.azimuth_deg - f.azimuth_deg[:, :1]) % 360.0
    np.testing.assert_allclose(stagger, np.broadcast_to(np.arange(16) * 2.304e-6 * 3600.0, stagger.shape), atol=1e-9)
    assert np.ptp(stagger[0]) > 0.12  # 0.124 deg across one sequence: the rings are not one column


def test_ranges_in_two_millimetre_steps_and_partial_turns(short: tuple) -> None:
    """Distances are the simulated ranges in 2 mm units; the capture starts and ends mid-turn."""
    scenario, turns, sent = short
    _, raw = _data(sent)
    distance = raw["blocks"]["channels"]["distance"].reshape(-1, 16).astype(np.int64)
    seq = np.concatenate([t.sequence for t in turns])
    rng = np.concatenate([t.range_m for t in turns])[: distance.shape[0]]
    np.testing.assert_array_equal(distance, np.round(rng / 0.002).astype(np.int64))
    steps = np.unique(np.diff(np.sort(np.unique(distance[distance > 0]))))
    assert steps.min() == 1 and 0.3 < (distance > 0).mean() < 1.0
    assert [t.turn for t in turns] == list(range(-1, scenario.frame_count + 1))
    assert turns[0].azimuth_deg[0, 0] == pytest.approx(137.5, abs=0.2)  # starts mid-turn
    assert turns[-1].azimuth_deg[-1, -1] == pytest.approx(42.0, abs=0.3)  # and stops mid-turn
    assert np.all(np.diff(seq) == 1)


def test_decoded_points_match_the_simulated_firings(short: tuple) -> None:
    """velodyne-decoder gives back every return within 2 mm of where the simulation put it."""
    scenario, turns, sent = short
    decoder = vd.StreamDecoder(vd.Config(model=vd.Model.VLP16, cut_angle=0))
    scans = [r for s, p, port in sent if port == P.DATA_PORT and (r := decoder.decode(s * 1e-9, p)) is not None]
    scans.append(decoder.finish())
    seq = np.concatenate([t.sequence for t in turns])
    xyz = np.concatenate([t.xyz for t in turns])
    laser_of_ring = np.argsort(np.asarray(scenario.sensor.firing_order))
    seen = []
    for stamp, pts in scans:
        laser = laser_of_ring[pts[:, 6].astype(int)]
        t_ns = (stamp.device + pts[:, 4].astype(np.float64)) * 1e9 - START_NS
        n = np.round((t_ns - laser * P.FIRING_STEP_NS) / P.SEQUENCE_PERIOD_NS).astype(np.int64)
        row = n - seq[0]
        err = np.linalg.norm(pts[:, :3] - xyz[row, laser], axis=1)
        r = np.linalg.norm(pts[:, :3], axis=1)
        # 2 mm quantisation is already in the simulated range; what is left is velodyne-decoder's
        # azimuth, rounded to 0.01 deg (0.17 mrad) and interpolated from the rounded block azimuths.
        assert np.all(err <= 0.001 + 2.0e-4 * r), float(err.max())
        seen.append(row * 16 + laser)
    seen = np.concatenate(seen)
    whole_packets = len([1 for *_, port in sent if port == P.DATA_PORT]) * P.SEQUENCES_PER_PACKET
    assert np.unique(seen).size == seen.size == np.count_nonzero(np.concatenate([t.range_m for t in turns])[:whole_packets])


def test_reader_gives_one_frame_per_sweep(tmp_path: Path, short: tuple) -> None:
    """The pcap reader drops the partial turns at both ends: frame k is sweep k of the ground truth."""
    from rrtrack.io import velodyne
    scenario, turns, _ = short
    summary = P.write_packets(scenario, tmp_path / "c.pcap")
    assert summary.turns == scenario.frame_count and summary.csv_path == tmp_path / "c.gt.csv"
    assert {p.dst_port for p in read_udp(tmp_path / "c.pcap")} == {2368, 8308}
    frames = list(velodyne.VelodynePcapReader(tmp_path / "c.pcap").frames())
    assert [f.index for f in frames] == list(range(scenario.frame_count))
    for frame, turn in zip(frames, turns[1:-1]):
        assert turn.turn == frame.index
        # The turn's returns, give or take the part of a packet that crosses azimuth 0.
        assert abs(len(frame) - np.count_nonzero(turn.range_m)) < 3 * 24 * 16
    # stamps: the last packet of each turn, about one turn after the sweep's start
    lag = np.array([f.stamp_ns for f in frames]) - (START_NS + np.arange(len(frames)) * 100_000_000)
    assert np.all((lag > 98_000_000) & (lag < 103_000_000))


def test_only_the_vlp16() -> None:
    """Packets are a VLP-16's: another sensor is refused."""
    with pytest.raises(ValueError, match="vlp-16 only"):
        next(P.packets(build_case("case1", os1_32(), seed=0, duration_s=0.2)))


def test_cloud_and_packets_score_alike(tmp_path: Path) -> None:
    """Case 1 as a cloud MCAP and as a packet pcap: F1 within 0.01 once tracking runs, same track places."""
    from rrtrack.eval.groundtruth import load_reports, load_truth
    from rrtrack.eval.match import score_files
    from rrtrack.runner import run
    from rrtrack.sim.record import truth_csv_path, write_recording

    scenario = build_case("case1", vlp_16(), seed=0, duration_s=6.0)
    write_recording(scenario, tmp_path / "c.mcap")
    P.write_packets(scenario, tmp_path / "c.pcap", truth=False)
    truth = load_truth(truth_csv_path(tmp_path / "c.mcap"))
    # The first second is the background being learned and the track being confirmed, a frame or
    # two sooner or later with the noise (on the whole 30 s case: F1 0.987 clouds, 0.990 packets).
    settled = range(10, scenario.frame_count)
    f1, reports = {}, {}
    for kind in ("mcap", "pcap"):
        summary = run(tmp_path / f"c.{kind}", tmp_path / kind)
        assert summary["frames"] == scenario.frame_count
        f1[kind] = score_files(tmp_path / kind / "tracks.csv", truth, frames=settled).f1
        reports[kind] = load_reports(tmp_path / kind / "tracks.csv")
    assert f1["mcap"] > 0.9 and abs(f1["pcap"] - f1["mcap"]) <= 0.01, f1
    both = [k for k in settled if len(reports["mcap"].get(k, ((), ()))[1]) == len(reports["pcap"].get(k, ((), ()))[1]) == 1]
    assert len(both) > 0.9 * len(settled)
    gaps = [np.linalg.norm(reports["mcap"][k][1][0] - reports["pcap"][k][1][0]) for k in both]
    assert max(gaps) < 0.15, max(gaps)  # the turn is a full turn later at its end: people move meanwhile
