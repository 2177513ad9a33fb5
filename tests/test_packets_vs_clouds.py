"""A person standing while the background is learned is reported alike from VLP-16 clouds and packets."""

from __future__ import annotations

from pathlib import Path

from rrtrack.sim import packets as P
from rrtrack.sim.cases import build_case
from rrtrack.sim.sensors import vlp_16


def test_person_standing_at_start_is_reported_from_both_forms(tmp_path: Path) -> None:
    """standing_at_start, 4 s (the person stands throughout): released by the upright evidence in both forms.

    The packets' segmentation cuts the person in two in other learning scans than the cloud's
    does, so their tentative tracks die at other scans; the track that survives is born after
    learning in the packets. Before the fix it could then only be released by walking: packets
    F1 0.0 against 0.79 for the cloud on these 4 s (0.76 vs 0.96 on the whole 20 s case).
    Measured after it: first reported at frame 14 (cloud) and 16 (packets); from frame 20 on,
    F1 1.0 both.
    """
    from rrtrack.eval.groundtruth import load_reports, load_truth
    from rrtrack.eval.match import score_files
    from rrtrack.runner import run
    from rrtrack.sim.record import truth_csv_path, write_recording

    scenario = build_case("standing_at_start", vlp_16(), seed=0, duration_s=4.0)
    write_recording(scenario, tmp_path / "c.mcap")
    P.write_packets(scenario, tmp_path / "c.pcap", truth=False)
    truth = load_truth(truth_csv_path(tmp_path / "c.mcap"))
    # Two seconds: learning (4 scans) plus upright_release_frames of upright evidence, with a
    # few scans' slack for the person's segmentation flickering.
    settled = range(20, scenario.frame_count)
    f1, first = {}, {}
    for kind in ("mcap", "pcap"):
        run(tmp_path / f"c.{kind}", tmp_path / kind)
        f1[kind] = score_files(tmp_path / kind / "tracks.csv", truth, frames=settled).f1
        reports = load_reports(tmp_path / kind / "tracks.csv")
        first[kind] = min((k for k, (_, centers) in reports.items() if len(centers)), default=None)
    assert f1["mcap"] > 0.95 and abs(f1["pcap"] - f1["mcap"]) <= 0.01, f1
    assert first["mcap"] is not None and first["pcap"] is not None, first
    assert abs(first["pcap"] - first["mcap"]) <= 3 and max(first.values()) < 20, first
