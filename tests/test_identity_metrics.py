"""Identity in the evaluation: rrtrack's scorer makes CLEAR MOT's correspondences (py-motmetrics'),
and every case's identity numbers (IDF1, switches, HOTA AssA) reach the report."""

from __future__ import annotations

import numpy as np
import pytest

from rrtrack.eval.match import ClearMatcher, score
from rrtrack.eval.metrics import clear_mot, evaluate, prepare_sequence


def _random_sequence(rng: np.random.Generator, *, frames: int = 60) -> tuple[dict, dict]:
    """People walking close to each other (so distances cross), reports with noise, misses,
    new ids, id swaps between neighbours, false alarms, and optional people (few points)."""
    people = int(rng.integers(2, 6))
    start = rng.uniform(-2.0, 2.0, (people, 2))
    vel = rng.normal(0.0, 0.04, (people, 2))
    track_of = {p: 100 + p for p in range(people)}
    next_track = 200
    truth, reports = {}, {}
    for f in range(frames):
        xy = start + f * vel
        alive = [p for p in range(people) if (f + 11 * p) % 45 < 38]
        optional = np.array([rng.random() < 0.08 for _ in alive], bool)
        truth[f] = (np.array(alive, np.int64), xy[alive].reshape(-1, 2), optional)
        if len(alive) >= 2 and rng.random() < 0.05:  # two tracks swap people
            a, b = rng.choice(alive, 2, replace=False)
            track_of[a], track_of[b] = track_of[b], track_of[a]
        rid, rxy = [], []
        for p in alive:
            if rng.random() < 0.1:
                continue  # a miss
            if rng.random() < 0.03:
                track_of[p], next_track = next_track, next_track + 1  # a fragment / new id
            rid.append(track_of[p])
            rxy.append(xy[p] + rng.normal(0, 0.2, 2))
        if rng.random() < 0.3:
            rid.append(900 + f)
            rxy.append(rng.uniform(-3, 3, 2))
        reports[f] = (np.array(rid, np.int64), np.array(rxy).reshape(-1, 2))
    return reports, truth


def test_two_close_people_keep_their_tracks_when_distances_cross() -> None:
    """Two people 0.3 m apart, each report 0.1 m nearer the other person in frame 1: the
    established pairs hold (no switch), where a fresh per-frame assignment would swap them (2)."""
    truth = {f: (np.array([1, 2]), np.array([[0.0, 0.0], [0.3, 0.0]]), np.zeros(2, bool)) for f in range(3)}
    reports = {
        0: (np.array([10, 20]), np.array([[0.0, 0.0], [0.3, 0.0]])),
        1: (np.array([10, 20]), np.array([[0.2, 0.0], [0.1, 0.0]])),
        2: (np.array([10, 20]), np.array([[0.0, 0.0], [0.3, 0.0]])),
    }
    s = score(reports, truth, gate_m=0.5)
    assert (s.tp, s.fp, s.fn, s.id_switches) == (6, 0, 0, 0)


def test_switch_counts_against_the_last_match_however_old() -> None:
    """Person 1: track 10, missed two frames, then track 11: one switch; back to 10: another."""
    truth = {f: (np.array([1]), np.array([[0.0, 0.0]]), np.zeros(1, bool)) for f in range(5)}
    reports = {0: (np.array([10]), np.array([[0.1, 0.0]])), 3: (np.array([11]), np.array([[0.1, 0.0]])),
               4: (np.array([10]), np.array([[0.1, 0.0]]))}
    s = score(reports, truth, gate_m=0.5)
    assert (s.tp, s.fp, s.fn, s.id_switches) == (3, 0, 2, 2)


def test_carry_over_needs_the_gate() -> None:
    """An established pair beyond the gate is not kept: the person takes the nearer new track."""
    m = ClearMatcher(gate_m=0.5)
    assert m.update(np.array([1]), np.array([[0.0, 0.0]]), np.array([10]), np.array([[0.1, 0.0]])) == ([(0, 0)], 0)
    pairs, sw = m.update(np.array([1]), np.array([[0.0, 0.0]]), np.array([10, 11]), np.array([[0.9, 0.0], [0.2, 0.0]]))
    assert pairs == [(1, 0)] and sw == 1


@pytest.mark.parity
def test_switches_and_counts_equal_motmetrics_on_200_random_sequences() -> None:
    """tp, fp, fn and identity switches of `score` equal py-motmetrics' on the same sequences."""
    pytest.importorskip("motmetrics")
    differ = []
    total_switches = 0
    for seed in range(200):
        reports, truth = _random_sequence(np.random.default_rng(seed))
        s = score(reports, truth, gate_m=0.5)
        clear, _ = clear_mot(prepare_sequence(reports, truth, sorted(truth), gate_m=0.5), gate_m=0.5)
        mm = (clear["num_matches"], clear["num_false_positives"], clear["num_misses"], clear["id_switches"])
        total_switches += mm[3]
        if (s.tp, s.fp, s.fn, s.id_switches) != mm:
            differ.append((seed, (s.tp, s.fp, s.fn, s.id_switches), mm))
    assert not differ, differ[:5]
    assert total_switches > 200  # the sequences do switch ids


def test_evaluate_reports_identity_next_to_f1() -> None:
    """`evaluate`'s detection block carries the same switch count as its CLEAR block, and IDF1 and AssA exist."""
    reports, truth = _random_sequence(np.random.default_rng(7))
    g = evaluate(reports, truth, gates_m=(0.5,), range_bands_m=())["gates"]["0.5"]
    assert g["detection"]["id_switches"] == g["clear"]["id_switches"] > 0
    assert g["detection"]["tp"] == g["clear"]["num_matches"]
    assert 0.0 < g["identity"]["idf1"] < 1.0
    if g["hota"] is not None:
        assert 0.0 < g["hota"]["assa"] < 1.0


def test_report_puts_identity_next_to_f1() -> None:
    """Table 2 of the report has IDF1, switches and AssA beside F1; the floors table has the identity floors."""
    from rrtrack.eval import report

    reports, truth = _random_sequence(np.random.default_rng(3))
    metrics = evaluate(reports, truth, gates_m=(0.3, 0.5), range_bands_m=())
    g = metrics["gates"]["0.5"]
    results = {"methods": ["voting"], "items": {"case4_os1-32": {"name": "case4 os1-32", "dataset": "sim", "case": "case4",
                                                                  "sensor": "os1-32"}},
               "runs": {"voting": {"case4_os1-32": {"metrics": metrics, "summary": {"hz": 50.0}}}}}
    t2 = report.table2(results)
    header = t2.splitlines()[0]
    assert header.index("F1") < header.index("IDF1") < header.index("id switches") < header.index("AssA")
    row = next(r for r in t2.splitlines() if r.startswith("| case4 os1-32 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[4] == f"{g['identity']['idf1']:.3f}" and cells[5] == str(g["clear"]["id_switches"])
    if g["hota"] is not None:
        assert cells[6] == f"{g['hota']['assa']:.3f}"
    floors = report.floors_table(results)
    assert "no identity switch" in floors and "IDF1 >= 0.95" in floors and "**fail**" in floors
