"""Tracker-only evaluation on KITTI pedestrians: detection reading, frame conversion, and MOTA floors on the real data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rrtrack.errors import CorruptInputError
from rrtrack.eval.kitti import (
    AB3DMOT_MIN_SCORE,
    KittiParams,
    camera_to_up,
    evaluate_kitti,
    read_pointrcnn_detections,
    summary,
    track_detections,
    up_xy_to_camera_xz,
)

from conftest import shared_data


def test_camera_and_z_up_frames_round_trip() -> None:
    """(x, y, z)_up = (z_cam, -x_cam, -y_cam), and the bird's-eye plane maps back to camera x-z."""
    cam = np.array([[2.0, 1.5, 10.0], [-3.0, 1.6, 5.0]])
    up = camera_to_up(cam)
    np.testing.assert_allclose(up, [[10.0, -2.0, -1.5], [5.0, 3.0, -1.6]])
    np.testing.assert_allclose(up_xy_to_camera_xz(up[:, :2]), cam[:, [0, 2]])


def test_detection_file_round_trip(tmp_path: Path) -> None:
    """AB3DMOT's comma-separated rows -> frame -> camera xyz, (l, w, h), score; a bad row names its line."""
    path = tmp_path / "0001.txt"
    path.write_text("0,1,432.3,157.4,489.2,253.3,5.8968,1.8464,0.7070,0.9905,-2.9469,1.4038,14.2109,0.8202,1.0247\n"
                    "2,1,1,2,3,4,1.5,1.7,0.6,0.8,1.0,1.5,8.0,0.1,0.2\n")
    d = read_pointrcnn_detections(path)
    assert sorted(d) == [0, 2] and len(d[0]) == 1
    np.testing.assert_allclose(d[0].xyz_cam, [[-2.9469, 1.4038, 14.2109]])
    np.testing.assert_allclose(d[0].size_m, [[0.9905, 0.7070, 1.8464]])
    assert d[2].score.tolist() == [1.5]
    path.write_text("0,1,2,3\n")
    with pytest.raises(CorruptInputError, match=r"0001\.txt:1: 4 fields"):
        read_pointrcnn_detections(path)


def test_a_walker_keeps_one_track_through_a_missed_detection() -> None:
    """One pedestrian walking 0.15 m a frame, undetected in frame 5: one track id, reported from frame 1."""
    dets = {}
    from rrtrack.eval.kitti import Detections

    for f in range(12):
        if f != 5:
            dets[f] = Detections(np.array([[1.0 + 0.15 * f, 1.6, 10.0]]), np.array([[0.9, 0.7, 1.8]]), np.array([5.0]))
    reports = track_detections(dets, num_frames=12, params=KittiParams())
    ids = {int(i) for r in reports.values() for i in r[0]}
    assert ids == {1}
    assert reports[0][0].size == 0 and all(reports[f][0].size == 1 for f in range(1, 12))  # confirmed at the 2nd scan
    np.testing.assert_allclose(reports[11][1], [[1.0 + 0.15 * 11, 10.0]], atol=0.05)


def test_low_scores_continue_but_do_not_start_tracks() -> None:
    """Detections below the birth score never start a track; with birth_min_score=None they do."""
    from rrtrack.eval.kitti import Detections

    dets = {f: Detections(np.array([[0.0, 1.6, 8.0]]), np.array([[0.9, 0.7, 1.8]]), np.array([AB3DMOT_MIN_SCORE - 1]))
            for f in range(5)}
    assert not any(r[0].size for r in track_detections(dets, num_frames=5).values())
    assert track_detections(dets, num_frames=5, params=KittiParams(birth_min_score=None))[4][0].size == 1


def test_a_walker_leaving_the_camera_view_is_not_reported_there() -> None:
    """The camera sees about 40 degrees either side (KITTI_CAMERA): a pedestrian walking out to the
    right at 8 m is reported while at least partly in the image and not once the track coasts
    beyond it (`CameraView.margin_m` outside the edge); with camera=None the coasting track is
    reported out there."""
    from rrtrack.eval.kitti import KITTI_CAMERA, Detections, camera_to_up

    edge_x = (KITTI_CAMERA.width_px - KITTI_CAMERA.cx_px) * 8.0 / KITTI_CAMERA.fx_px  # right edge at z 8 m
    assert 6.5 < edge_x < 7.5
    xs = edge_x - 1.0 + 0.15 * np.arange(10)  # the last detection 0.35 m beyond the edge ...
    dets = {f: Detections(np.array([[x, 1.6, 8.0]]), np.array([[0.9, 0.7, 1.8]]), np.array([5.0])) for f, x in enumerate(xs)}
    seen = KITTI_CAMERA.sees(camera_to_up(np.array([[x, 1.6, 8.0] for x in xs]))[:, :2])
    assert seen.tolist() == [True] * 9 + [False]  # ... the others in the image or within 0.3 m of its edge
    reports = track_detections(dets, num_frames=13)  # ... then three frames of coasting further out
    assert [reports[f][0].size for f in range(13)] == [0] + [1] * 8 + [0] * 4
    blind = track_detections(dets, num_frames=13, params=KittiParams(camera=None))
    assert [blind[f][0].size for f in range(13)] == [0] + [1] * 12
    assert not KITTI_CAMERA.sees(np.array([[-1.0, 0.0]]))[0]  # behind the camera


# Measured 2026-12-13 with KittiParams() at a 0.5 m gate: MOTA 0.674 / 0.859 / 0.733, pooled
# 0.730; IDF1 pooled 0.826; 11 ID switches pooled. Floors: measured minus 0.03 (0.05 for IDF1),
# so a deliberate change to the tracker's defaults shows up here first.
FLOORS = {"0016": 0.644, "0017": 0.829, "0019": 0.703, "pooled": 0.700}


@pytest.fixture(scope="module")
def kitti_result() -> dict:
    return evaluate_kitti(shared_data("kitti-tracking-ped-labels"), hota=False)


@pytest.mark.real_data
@pytest.mark.parametrize("seq", list(FLOORS))
def test_kitti_mota_above_floor(kitti_result: dict, seq: str) -> None:
    """rrtrack's tracker on PointRCNN detections keeps each sequence's MOTA above its measured floor."""
    s = summary(kitti_result)[seq]
    assert s["mota"] >= FLOORS[seq], s


@pytest.mark.real_data
def test_kitti_identity_beats_the_ab3dmot_bar(kitti_result: dict) -> None:
    """Pooled IDF1 >= 0.776 and at most 30 ID switches (AB3DMOT: IDF1 0.736, 57 switches)."""
    s = summary(kitti_result)["pooled"]
    assert s["idf1"] >= 0.776 and s["id_switches"] <= 30, s


@pytest.mark.real_data
@pytest.mark.parity
def test_kitti_mota_and_idf1_agree_across_libraries() -> None:
    """On real tracker output, trackeval's MOTA and IDF1 equal py-motmetrics' (sequence 0017)."""
    pytest.importorskip("trackeval")
    from rrtrack.eval.kitti import run_sequence
    from rrtrack.eval.metrics import clear_mot, prepare_sequence, trackeval_metrics

    reports, truth = run_sequence(shared_data("kitti-tracking-ped-labels"), "0017")
    seq = prepare_sequence(reports, truth, list(truth.frame_range()), gate_m=0.5)
    clear, identity = clear_mot(seq, gate_m=0.5)
    te = trackeval_metrics(seq, gate_m=0.5)
    assert te is not None
    assert clear["mota"] == pytest.approx(te["clear"]["mota"], abs=1e-9)
    assert identity["idf1"] == pytest.approx(te["identity"]["idf1"], abs=1e-9)
