"""Detection and tracking metrics of reported tracks against ground truth, as one JSON-able dict.

Everything is measured on the bird's-eye distance between box centres, in metres, with a gate:
a report and a person further apart than `gate_m` never match. Per gate:

* **detection**: precision / recall / F1 of `rrtrack.eval.match.score` (the voting paper's
  Table 2 scorer on CLEAR MOT's correspondences: established pairs carried over, the rest by
  Hungarian), whose hits, misses, false alarms and identity switches equal py-motmetrics'.
* **clear** (CLEAR MOT, Bernardin & Stiefelhagen 2008, computed by py-motmetrics): MOTA,
  MOTP in metres = the **mean centre distance of the matched pairs** (lower is better; not
  motmetrics' squared-distance convention: the distance matrix is built here in metres, NaN
  beyond the gate), ID switches, fragmentations, mostly tracked (> 80 % of its frames) /
  partially tracked / mostly lost (< 20 %) ground-truth tracks, ground-truth track count.
  A fragmentation is motmetrics' own: a tracked -> missed -> tracked change while the person
  is present (trackeval also counts a resumption after the person was out of the ground
  truth, so its Frag can be higher; MOTA, switches and IDF1 agree between the two).
* **identity** (Ristani et al. 2016, py-motmetrics): IDF1, IDP, IDR.
* **hota** (Luiten et al. 2021, trackeval when installed, else None): HOTA, DetA, AssA, LocA.
  trackeval wants similarities in [0, 1]: here similarity = clip(1 - d / gate_m, 0, 1), so
  HOTA's thresholds alpha = 0.05 .. 0.95 are distance thresholds (1 - alpha) * gate_m and
  HOTA averages over them (LocA = 1 - mean matched distance / gate_m).

Optional people (too few visible points): before motmetrics and trackeval see a frame, each
frame is matched as `match.match_frame` does at that gate, and the optional people and the
reports matched to them are removed -- so every metric follows the one rule: finding an
optional person is neither a hit nor a false alarm, missing one is not a miss.

Range bands: a person belongs to the band of their own ground-plane range from the sensor
origin, a report to the band of its own range (so a report just across a band edge from its
person is a false alarm in one band and a miss in the other); each band is evaluated as a
sequence of its own.

Ground truth without identities (`GroundTruth.has_ids` False, e.g. OpenPCDet labels): MOTA
has no identity term then (it equals MODA) and the identity-dependent numbers (switches,
fragmentations, MT/PT/ML, IDF1, HOTA) are None.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rrtrack.errors import CorruptInputError
from rrtrack.eval.match import match_frame, score

INF = math.inf
DEFAULT_GATES_M = (0.3, 0.5)
DEFAULT_RANGE_BANDS_M: tuple[tuple[float, float], ...] = ((0.0, 5.0), (5.0, 10.0), (10.0, INF))

_NO_REPORTS = (np.zeros(0, np.int64), np.zeros((0, 2)))
_NO_TRUTH = (np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, bool))


@dataclass(frozen=True, slots=True, eq=False)
class EvalFrame:
    """One frame as the metric libraries see it (optional people already removed).

    Attributes:
        truth_ids: int64 (G,) required people; truth_xy: float64 (G, 2).
        report_ids: int64 (R,) reports left; report_xy: float64 (R, 2).
    """

    truth_ids: np.ndarray
    truth_xy: np.ndarray
    report_ids: np.ndarray
    report_xy: np.ndarray


def _arrays(reports: Mapping[int, Any], truth: Mapping[int, Any], frame: int) -> tuple[np.ndarray, ...]:
    rid, rxy = reports.get(frame, _NO_REPORTS)
    gid, gxy, gopt = truth.get(frame, _NO_TRUTH)
    return (np.asarray(rid, np.int64).reshape(-1), np.asarray(rxy, np.float64).reshape(-1, 2),
            np.asarray(gid, np.int64).reshape(-1), np.asarray(gxy, np.float64).reshape(-1, 2), np.asarray(gopt, bool).reshape(-1))


def _check_unique(ids: np.ndarray, *, what: str, frame: int) -> None:
    if ids.size != np.unique(ids).size:
        dup = int(next(i for i in ids if (ids == i).sum() > 1))
        raise CorruptInputError(f"{what}, frame {frame}", f"id {dup} appears more than once", "ids must be unique within a frame")


def _in_band(xy: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    r = np.hypot(xy[:, 0], xy[:, 1])
    return (r >= band[0]) & (r < band[1])


def _banded(reports: Mapping[int, Any], truth: Mapping[int, Any], frames: Sequence[int],
            band: tuple[float, float]) -> tuple[dict[int, tuple[np.ndarray, ...]], dict[int, tuple[np.ndarray, ...]]]:
    """Reports and truth restricted to one range band (each by its own range)."""
    rep: dict[int, tuple[np.ndarray, ...]] = {}
    tru: dict[int, tuple[np.ndarray, ...]] = {}
    for f in frames:
        rid, rxy, gid, gxy, gopt = _arrays(reports, truth, f)
        rk, gk = _in_band(rxy, band), _in_band(gxy, band)
        rep[f] = (rid[rk], rxy[rk])
        tru[f] = (gid[gk], gxy[gk], gopt[gk])
    return rep, tru


def prepare_sequence(reports: Mapping[int, Any], truth: Mapping[int, Any], frames: Sequence[int], *, gate_m: float) -> list[EvalFrame]:
    """Per frame: drop optional people and the reports `match_frame` gives them (see module doc)."""
    out = []
    for f in frames:
        rid, rxy, gid, gxy, gopt = _arrays(reports, truth, f)
        m = match_frame(rxy, gxy, gopt, gate_m=gate_m)
        keep_r = np.ones(rid.size, bool)
        keep_r[m.optional_matched] = False
        out.append(EvalFrame(gid[~gopt], gxy[~gopt], rid[keep_r], rxy[keep_r]))
    return out


def _distances(fr: EvalFrame) -> np.ndarray:
    """float (G, R) centre distances in metres."""
    return np.linalg.norm(fr.truth_xy[:, None, :] - fr.report_xy[None, :, :], axis=2)


def clear_mot(seq: Sequence[EvalFrame], *, gate_m: float, has_ids: bool = True) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """CLEAR MOT and identity metrics of a prepared sequence, by py-motmetrics.

    Returns (clear, identity); identity is None when the truth has no ids.
    """
    import motmetrics as mm

    acc = mm.MOTAccumulator(auto_id=False)
    for i, fr in enumerate(seq):
        d = _distances(fr)
        d[d > gate_m] = np.nan  # NaN: may not pair (distances in metres, not squared)
        acc.update(fr.truth_ids.tolist(), fr.report_ids.tolist(), d, frameid=i)
    names = ["num_objects", "num_detections", "num_misses", "num_false_positives", "num_switches", "num_fragmentations",
             "mota", "motp", "mostly_tracked", "partially_tracked", "mostly_lost", "num_unique_objects",
             "idf1", "idp", "idr", "idtp", "idfp", "idfn"]
    row = mm.metrics.create().compute(acc, metrics=names, name="all").iloc[0]
    v = {k: row[k] for k in names}
    objects = int(v["num_objects"])
    clear: dict[str, Any] = {
        "mota": float(v["mota"]) if objects else None,
        "motp_m": float(v["motp"]) if v["num_detections"] else None,
        "num_objects": objects,
        "num_matches": int(v["num_detections"]),  # matched pairs, identity switches included
        "num_misses": int(v["num_misses"]),
        "num_false_positives": int(v["num_false_positives"]),
        "id_switches": int(v["num_switches"]),
        "fragmentations": int(v["num_fragmentations"]),
        "mostly_tracked": int(v["mostly_tracked"]),
        "partially_tracked": int(v["partially_tracked"]),
        "mostly_lost": int(v["mostly_lost"]),
        "num_gt_tracks": int(v["num_unique_objects"]),
    }
    if not has_ids:
        for k in ("id_switches", "fragmentations", "mostly_tracked", "partially_tracked", "mostly_lost", "num_gt_tracks"):
            clear[k] = None
        return clear, None
    identity = {"idf1": float(v["idf1"]), "idp": float(v["idp"]), "idr": float(v["idr"]),
                "idtp": int(v["idtp"]), "idfp": int(v["idfp"]), "idfn": int(v["idfn"])}
    if objects == 0 and not any(fr.report_ids.size for fr in seq):
        identity = {**identity, "idf1": None, "idp": None, "idr": None}
    return clear, identity


def trackeval_available() -> bool:
    try:
        import trackeval  # noqa: F401
    except ImportError:
        return False
    return True


def _trackeval_data(seq: Sequence[EvalFrame], *, gate_m: float) -> dict[str, Any]:
    """The per-sequence dict trackeval's metrics take; ids renumbered 0..n-1."""
    gt_index = {g: i for i, g in enumerate(sorted({int(x) for fr in seq for x in fr.truth_ids}))}
    tr_index = {t: i for i, t in enumerate(sorted({int(x) for fr in seq for x in fr.report_ids}))}
    sims = []
    for fr in seq:
        sims.append(np.clip(1.0 - _distances(fr) / gate_m, 0.0, 1.0))
    return {
        "num_timesteps": len(seq),
        "num_gt_ids": len(gt_index),
        "num_tracker_ids": len(tr_index),
        "num_gt_dets": sum(fr.truth_ids.size for fr in seq),
        "num_tracker_dets": sum(fr.report_ids.size for fr in seq),
        "gt_ids": [np.array([gt_index[int(x)] for x in fr.truth_ids], int) for fr in seq],
        "tracker_ids": [np.array([tr_index[int(x)] for x in fr.report_ids], int) for fr in seq],
        "similarity_scores": sims,
    }


def trackeval_metrics(seq: Sequence[EvalFrame], *, gate_m: float) -> dict[str, Any] | None:
    """HOTA, and trackeval's own CLEAR / Identity (used to cross-check motmetrics), or None
    when trackeval is not installed.

    Similarity = clip(1 - d / gate_m, 0, 1); CLEAR and Identity match at similarity > 0 (a
    threshold of 1e-9), i.e. d < gate_m, motmetrics' gate.
    """
    if not trackeval_available():
        return None
    from trackeval.metrics import CLEAR, HOTA, Identity

    data = _trackeval_data(seq, gate_m=gate_m)
    if data["num_gt_dets"] == 0 and data["num_tracker_dets"] == 0:
        return None  # nothing to score: not 0, not 1
    cfg = {"THRESHOLD": 1e-9, "PRINT_CONFIG": False}  # library code never prints
    h = HOTA().eval_sequence(data)
    c = CLEAR(cfg).eval_sequence(data)
    i = Identity(cfg).eval_sequence(data)
    return {
        "hota": float(np.mean(h["HOTA"])), "deta": float(np.mean(h["DetA"])), "assa": float(np.mean(h["AssA"])),
        "loca": float(np.mean(h["LocA"])),
        "clear": {"mota": float(c["MOTA"]), "id_switches": int(c["IDSW"]), "fragmentations": int(c["Frag"]),
                  "mostly_tracked": int(c["MT"]), "partially_tracked": int(c["PT"]), "mostly_lost": int(c["ML"])},
        "identity": {"idf1": float(i["IDF1"]), "idp": float(i["IDP"]), "idr": float(i["IDR"])},
    }


def _scope(reports: Mapping[int, Any], truth: Mapping[int, Any], frames: Sequence[int], *, gates_m: Iterable[float],
           has_ids: bool, hota: bool) -> dict[str, Any]:
    """Every metric at every gate for one (possibly band-restricted) sequence."""
    out: dict[str, Any] = {}
    truth_in = {f: truth[f] for f in frames if f in truth}
    reports_in = {f: reports[f] for f in frames if f in reports}
    for gate in gates_m:
        s = score(reports_in, truth_in, gate_m=gate)
        seq = prepare_sequence(reports, truth, frames, gate_m=gate)
        clear, identity = clear_mot(seq, gate_m=gate, has_ids=has_ids)
        h = trackeval_metrics(seq, gate_m=gate) if (hota and has_ids) else None
        out[f"{gate:g}"] = {
            "gate_m": float(gate),
            "detection": {"tp": s.tp, "fp": s.fp, "fn": s.fn, "precision": s.precision, "recall": s.recall, "f1": s.f1,
                          "id_switches": s.id_switches if has_ids else None},
            "clear": clear,
            "identity": identity,
            "hota": None if h is None else {k: h[k] for k in ("hota", "deta", "assa", "loca")},
        }
    return out


def _band_label(band: tuple[float, float]) -> str:
    hi = "inf" if math.isinf(band[1]) else f"{band[1]:g}"
    return f"{band[0]:g}-{hi} m"


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def evaluate(
    reports: Mapping[int, tuple[np.ndarray, np.ndarray]],
    truth: Mapping[int, Any],
    *,
    gates_m: Sequence[float] = DEFAULT_GATES_M,
    range_bands_m: Sequence[tuple[float, float]] = DEFAULT_RANGE_BANDS_M,
    frames: Iterable[int] | None = None,
    hota: bool = True,
) -> dict[str, Any]:
    """Detection, CLEAR MOT, identity and HOTA metrics, overall and per range band.

    Args:
        reports: frame -> (track ids (R,), xy (R, 2)), e.g. `load_reports(tracks_csv)`.
        truth: a `GroundTruth` (or any frame -> (ids (G,), xy (G, 2), optional (G,) bool)
            mapping, taken as having person ids).
        gates_m: match gates, metres (bird's-eye centre distance).
        range_bands_m: (min, max) ranges from the sensor origin, metres (max may be inf);
            empty for no split.
        frames: the frames that count; default every frame of the truth's sequence
            (`GroundTruth.frame_range()`) and every frame with reports.
        hota: compute HOTA when trackeval is installed.

    Returns:
        A JSON-able dict: `frames`, `truth` and `reports` counts, `conventions` (the rules in
        words), `gates` {"0.5": {detection, clear, identity, hota}}, and `bands` [{label,
        range_m [min, max|None], gates}]. Numbers that do not exist (MOTA without people,
        identity metrics without ids, HOTA without trackeval) are None.

    Raises:
        CorruptInputError: an id appears twice in one frame.
    """
    has_ids = bool(getattr(truth, "has_ids", True))
    if frames is None:
        known = set(truth.frame_range()) if hasattr(truth, "frame_range") else set(truth)
        frame_list = sorted(known | set(truth) | set(reports))
    else:
        frame_list = sorted(set(frames))
    for f in frame_list:
        rid, _, gid, _, _ = _arrays(reports, truth, f)
        _check_unique(rid, what="reports", frame=f)
        if has_ids:
            _check_unique(gid, what="ground truth", frame=f)
    gates = [float(g) for g in gates_m]
    if not gates or any(g <= 0 for g in gates):
        raise ValueError(f"gates_m must be positive, got {list(gates_m)}")
    with_hota = hota and has_ids and trackeval_available()
    truth_rows = [_arrays(reports, truth, f)[2:] for f in frame_list]
    result: dict[str, Any] = {
        "frames": len(frame_list),
        "truth": {
            "format": getattr(truth, "format", ""),
            "source": getattr(truth, "source", ""),
            "has_ids": has_ids,
            "plane": getattr(truth, "plane", ""),
            "people": int(sum((~o).sum() for _, _, o in truth_rows)),
            "optional": int(sum(o.sum() for _, _, o in truth_rows)),
            "tracks": len({int(i) for ids, _, o in truth_rows for i in ids[~o]}) if has_ids else None,
        },
        "reports": {
            "rows": int(sum(np.asarray(reports[f][0]).size for f in frame_list if f in reports)),
            "tracks": len({int(i) for f in frame_list if f in reports for i in np.asarray(reports[f][0]).reshape(-1)}),
        },
        "conventions": {
            "distance": "bird's-eye distance between box centres, metres; no match beyond the gate",
            "motp_m": "mean centre distance of matched pairs, metres (lower is better)",
            "optional": "optional people and the reports matched to them are removed before CLEAR/identity/HOTA",
            "range": "people by their own ground-plane range from the sensor origin, reports by theirs",
            "hota": ("trackeval HOTA with similarity clip(1 - d/gate, 0, 1)" if with_hota else
                     "not computed (" + ("no ground-truth ids" if not has_ids else "trackeval not installed" if hota else "off") + ")"),
            "ids": "person ids from the ground truth" if has_ids else "no ground-truth ids: MOTA = MODA, identity metrics None",
        },
        "gates": _scope(reports, truth, frame_list, gates_m=gates, has_ids=has_ids, hota=with_hota),
        "bands": [],
    }
    for band in range_bands_m:
        lo, hi = float(band[0]), float(band[1])
        rep, tru = _banded(reports, truth, frame_list, (lo, hi))
        result["bands"].append({
            "label": _band_label((lo, hi)),
            "range_m": [lo, None if math.isinf(hi) else hi],
            "people": int(sum((~t[2]).sum() for t in tru.values())),
            "gates": _scope(rep, tru, frame_list, gates_m=gates, has_ids=has_ids, hota=with_hota),
        })
    return _jsonable(result)


def _fmt(x: Any, *, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


TABLE_COLUMNS = ("scope", "gate", "GT", "P", "R", "F1", "MOTA", "MOTP m", "IDF1", "IDsw", "Frag", "MT/PT/ML", "HOTA", "DetA", "AssA")


def format_table(result: Mapping[str, Any]) -> str:
    """A plain-text, column-aligned table of an `evaluate` result: one row per scope and gate."""
    rows: list[tuple[str, ...]] = [TABLE_COLUMNS]
    scopes = [("all", result["gates"])] + [(b["label"], b["gates"]) for b in result.get("bands", [])]
    for name, gates in scopes:
        for key, g in gates.items():
            d, c, i, h = g["detection"], g["clear"], g["identity"] or {}, g["hota"] or {}
            mtpl = "-" if c["mostly_tracked"] is None else f"{c['mostly_tracked']}/{c['partially_tracked']}/{c['mostly_lost']}"
            if d["tp"] + d["fp"] + d["fn"] == 0:  # nobody there and nothing reported: no score, not a perfect one
                d = {**d, "precision": None, "recall": None, "f1": None}
            rows.append((name, key, str(c["num_objects"]), _fmt(d["precision"]), _fmt(d["recall"]), _fmt(d["f1"]),
                         _fmt(c["mota"]), _fmt(c["motp_m"]), _fmt(i.get("idf1")), _fmt(c["id_switches"]),
                         _fmt(c["fragmentations"]), mtpl, _fmt(h.get("hota")), _fmt(h.get("deta")), _fmt(h.get("assa"))))
    widths = [max(len(r[k]) for r in rows) for k in range(len(TABLE_COLUMNS))]
    lines = []
    for n, r in enumerate(rows):
        cells = [r[0].ljust(widths[0]), r[1].ljust(widths[1])] + [c.rjust(w) for c, w in zip(r[2:], widths[2:])]
        lines.append("  ".join(cells).rstrip())
        if n == 0:
            lines.append("  ".join("-" * w for w in widths))
    t = result["truth"]
    lines.append(f"{result['frames']} frames, {t['people']} required + {t['optional']} optional people"
                 + (f", {t['tracks']} ground-truth track(s)" if t["tracks"] is not None else ", no ground-truth ids")
                 + f"; {result['reports']['rows']} reports in {result['reports']['tracks']} track(s)")
    lines.append("MOTP: mean matched centre distance (m). " + result["conventions"]["hota"] + ".")
    return "\n".join(lines)
