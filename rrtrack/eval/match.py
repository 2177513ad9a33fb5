"""One-to-one matching of reported people to ground truth by bird's-eye distance.

The scorer of the voting paper's precision / recall / F1 (Table 2): in every frame, reports and
ground-truth people are matched one-to-one on the ground-plane distance between box centres, a
match counting only within `gate_m`. Ground-truth people with fewer than `min_visible_points`
returns are optional: matching one is neither a hit nor a false alarm, missing one is not a miss.

Over a sequence the correspondences are CLEAR MOT's (Bernardin & Stiefelhagen 2008), made the way
py-motmetrics makes them, so hits, misses, false alarms and identity switches equal its numbers:

1. optional people and the reports `match_frame` pairs with them are set aside (the rule above);
2. a person keeps the track it was last matched to when that track is reported this frame
   within the gate (the carry-over: an established pair is not re-decided by distance);
3. the people and reports left are matched by Hungarian assignment (most pairs, then the least
   summed distance);
4. an identity switch is a match whose track differs from the person's last matched track (the
   last match, however many frames ago).

The carry-over is what a per-frame Hungarian alone lacks: without it, two people close together
flip between their tracks whenever the distances cross, and every flip counts as two switches.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment


@dataclass(frozen=True, slots=True)
class FrameMatch:
    """Outcome of one frame: index pairs (report, truth) and the unmatched rows."""

    pairs: list[tuple[int, int]]
    false_alarms: list[int]
    misses: list[int]
    optional_matched: list[int]


def match_frame(
    report_xy: np.ndarray, truth_xy: np.ndarray, truth_optional: np.ndarray, *, gate_m: float
) -> FrameMatch:
    """Match one frame's reports (R, 2) to ground truth (G, 2); optional truths are (G,) bool."""
    r, g = report_xy.shape[0], truth_xy.shape[0]
    if r == 0 or g == 0:
        return FrameMatch([], list(range(r)), [j for j in range(g) if not truth_optional[j]], [])
    dist = np.linalg.norm(report_xy[:, None, :] - truth_xy[None, :, :], axis=2)
    # Required truths first: a small bonus makes the assignment prefer them over optional ones.
    cost = np.where(dist <= gate_m, dist - 1e-3 * (~truth_optional)[None, :], 1e6)
    rows, cols = linear_sum_assignment(cost)
    pairs: list[tuple[int, int]] = []
    opt: list[int] = []
    matched_r, matched_g = set(), set()
    for i, j in zip(rows.tolist(), cols.tolist()):
        if dist[i, j] > gate_m:
            continue
        matched_r.add(i)
        matched_g.add(j)
        if truth_optional[j]:
            opt.append(i)
        else:
            pairs.append((i, j))
    return FrameMatch(
        pairs=pairs,
        false_alarms=[i for i in range(r) if i not in matched_r],
        misses=[j for j in range(g) if j not in matched_g and not truth_optional[j]],
        optional_matched=opt,
    )


@dataclass(frozen=True, slots=True)
class DetectionScore:
    tp: int
    fp: int
    fn: int
    id_switches: int = 0

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 1.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 1.0

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0


class ClearMatcher:
    """CLEAR MOT correspondences frame after frame (steps 2-4 of the module doc), py-motmetrics' rule.

    Call `update` once per frame, in order, with the required people only.
    """

    def __init__(self, *, gate_m: float) -> None:
        self.gate_m = float(gate_m)
        self.last_track_of: dict[int, int] = {}

    def update(self, truth_ids: np.ndarray, truth_xy: np.ndarray, report_ids: np.ndarray,
               report_xy: np.ndarray) -> tuple[list[tuple[int, int]], int]:
        """Pairs (report index, truth index) of one frame and how many of them are identity switches."""
        g, r = len(truth_ids), len(report_ids)
        if g == 0 or r == 0:
            return [], 0
        dist = np.linalg.norm(np.asarray(truth_xy, float)[:, None, :] - np.asarray(report_xy, float)[None, :, :], axis=2)
        dist[dist > self.gate_m] = np.nan  # may not pair
        tids, rids = [int(x) for x in truth_ids], [int(x) for x in report_ids]
        t_used, r_used = np.zeros(g, bool), np.zeros(r, bool)
        pairs: list[tuple[int, int]] = []
        for j, person in enumerate(tids):  # carry-over of established pairs
            if person not in self.last_track_of:
                continue
            cand = [i for i in range(r) if not r_used[i] and rids[i] == self.last_track_of[person]]
            if cand and np.isfinite(dist[j, cand[0]]):
                i = cand[0]
                t_used[j] = r_used[i] = True
                pairs.append((i, j))
        switches = 0
        cost = dist.copy()
        cost[t_used, :] = np.nan
        cost[:, r_used] = np.nan
        valid = np.isfinite(cost)
        if valid.any():
            big = 2 * min(cost.shape) * (np.abs(cost[valid]).max() + 1) + 1  # most pairs first, as motmetrics' solver
            rows, cols = linear_sum_assignment(np.where(valid, cost, big))
            for j, i in zip(rows.tolist(), cols.tolist()):
                if not valid[j, i]:
                    continue
                person, track = tids[j], rids[i]
                if person in self.last_track_of and self.last_track_of[person] != track:
                    switches += 1
                self.last_track_of[person] = track
                t_used[j] = r_used[i] = True
                pairs.append((i, j))
        return pairs, switches


def score(
    reports: dict[int, tuple[np.ndarray, np.ndarray]],
    truths: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]],
    *,
    gate_m: float = 0.5,
) -> DetectionScore:
    """Precision / recall / F1 and identity switches over a sequence (CLEAR MOT correspondences).

    Args:
        reports: frame -> (track ids (R,), xy (R, 2)).
        truths: frame -> (person ids (G,), xy (G, 2), optional (G,) bool).
    """
    tp = fp = fn = switches = 0
    clear = ClearMatcher(gate_m=gate_m)
    for frame in sorted(set(reports) | set(truths)):
        rid, rxy = reports.get(frame, (np.zeros(0, int), np.zeros((0, 2))))
        gid, gxy, gopt = truths.get(frame, (np.zeros(0, int), np.zeros((0, 2)), np.zeros(0, bool)))
        rid, gid = np.asarray(rid).reshape(-1), np.asarray(gid).reshape(-1)
        rxy, gxy, gopt = np.asarray(rxy, float).reshape(-1, 2), np.asarray(gxy, float).reshape(-1, 2), np.asarray(gopt, bool).reshape(-1)
        m = match_frame(rxy, gxy, gopt, gate_m=gate_m)
        keep = np.ones(rid.size, bool)
        keep[m.optional_matched] = False
        pairs, sw = clear.update(gid[~gopt], gxy[~gopt], rid[keep], rxy[keep])
        tp += len(pairs)
        fp += int(keep.sum()) - len(pairs)
        fn += int((~gopt).sum()) - len(pairs)
        switches += sw
    return DetectionScore(tp, fp, fn, switches)


def score_files(tracks_csv: str | Path, truth: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]], *, gate_m: float = 0.5,
                frames: range | None = None) -> DetectionScore:
    """Score a tracks CSV against loaded ground truth (every ground-truth frame counts)."""
    from rrtrack.eval.groundtruth import load_reports

    reports = load_reports(tracks_csv)
    if frames is not None:
        truth = {f: v for f, v in truth.items() if f in frames}
        reports = {f: v for f, v in reports.items() if f in frames}
    return score(reports, truth, gate_m=gate_m)
