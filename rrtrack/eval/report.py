"""The paper suite's report: markdown tables mirroring the voting paper's and PNG figures.

Everything comes from `results.json` (written by `rrtrack.eval.suite.run_suite`) and the runs'
tracks CSVs it points to, so the report can be redrawn without running anything again.

Tables: the floors the issues ask for (pass / fail); Table 2 of the voting paper (precision,
recall, F1 and rate per case); Table 3 (the methods side by side on the real captures and the
simulated cases); tracking metrics (CLEAR MOT, IDF1, HOTA); Table 4 (bandwidth per stage
against the raw cloud); the KITTI tracker-only scores; the online learning history.
Figures: F1 per case and method, bird's-eye ground truth against tracks for every case.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

#: Floors of the issues (gate 0.5 m): item key pattern -> (floor, what).
FLOORS: tuple[tuple[str, tuple[str, ...], float], ...] = (
    ("F1 >= 0.95: cases 1, 3, 4, standing, side by side, trolley",
     ("case1", "case3", "case4", "standing_at_start", "side_by_side", "non_person_motion"), 0.95),
    ("F1 >= 0.85: case 2 (occlusion), case 5 (small room)", ("case2", "case5"), 0.85),
    ("F1 >= 0.95: people still from the first scan to the last, alone and in a crowd; the crowd of eight",
     ("standing_still", "sitting_still", "standing_in_crowd", "sitting_in_crowd", "crowd_of_eight"), 0.95),
)
#: Identity floors of issue 15 (gate 0.5 m): (what, cases, metric, bound, "max" | "min").
IDENTITY_FLOORS: tuple[tuple[str, tuple[str, ...], str, float, str], ...] = (
    ("no identity switch: cases 4, 6, side by side, crossing, following, overtaking",
     ("case4", "case6", "side_by_side", "crossing", "following", "overtaking"), "id_switches", 0, "max"),
    ("at most 6 identity switches: case 5", ("case5",), "id_switches", 6, "max"),
    ("IDF1 >= 0.95: every simulated case but case 5", ("*", "-case5"), "idf1", 0.95, "min"),
)
JAEMIN_FLOOR = 0.90
BANDWIDTH_NOTE = "case4 (its run.mcap archive gives Table 4, so its rate includes writing it)"
SINGLE_PERSON_CASES = ("case1", "case2", "case3", "standing_at_start", "stop_and_stay", "non_person_motion")
METHOD_NAMES = {"voting": "Voting (Gómez et al. 2023)", "svm": "Online SVM (Yan et al. 2017)",
                "hybrid": "Adaptive clustering + voting classifiers"}


def _g(metrics: dict[str, Any], gate: str = "0.5") -> dict[str, Any]:
    return metrics["gates"][gate]


def _f(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def _table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def _runs(results: dict[str, Any], method: str) -> dict[str, Any]:
    return results.get("runs", {}).get(method, {})


def _item_label(results: dict[str, Any], key: str) -> str:
    it = results["items"][key]
    return it["name"]


# -- tables ------------------------------------------------------------------------------------------


def floors_table(results: dict[str, Any]) -> str:
    runs = _runs(results, "voting")
    rows = []
    for what, cases, floor in FLOORS:
        first = True
        for key, run in runs.items():
            it = results["items"][key]
            if it["dataset"] == "sim" and it["case"] in cases:
                f1 = _g(run["metrics"])["detection"]["f1"]
                rows.append([what if first else "", it["name"], _f(f1), "pass" if f1 >= floor else "**fail**"])
                first = False
    first = True
    for key, run in runs.items():
        it = results["items"][key]
        if it["dataset"] == "jaemin":
            f1 = _g(run["metrics"])["detection"]["f1"]
            rows.append(["F1 >= 0.90: real Jaemin captures" if first else "", it["name"], _f(f1),
                         "pass" if f1 >= JAEMIN_FLOOR else "**fail**"])
            first = False
    first = True
    for key, run in runs.items():
        it = results["items"][key]
        if it["dataset"] == "sim" and it["case"] in SINGLE_PERSON_CASES:
            sw = _g(run["metrics"])["detection"]["id_switches"]
            rows.append(["no identity switch, single-person cases" if first else "", it["name"], str(sw),
                         "pass" if sw == 0 else "**fail**"])
            first = False
    for what, cases, metric, bound, kind in IDENTITY_FLOORS:
        first = True
        for key, run in runs.items():
            it = results["items"][key]
            if it["dataset"] != "sim" or not _case_in(it["case"], cases):
                continue
            v = identity_numbers(run["metrics"])[metric]
            ok = v is not None and (v <= bound if kind == "max" else v >= bound)
            rows.append([what if first else "", it["name"], _f(v), "pass" if ok else "**fail**"])
            first = False
    return _table(["floor (voting method, gate 0.5 m)", "recording", "measured", ""], rows)


def _case_in(case: str, cases: tuple[str, ...]) -> bool:
    """`cases` names cases; "*" is every case, "-name" leaves one out."""
    if f"-{case}" in cases:
        return False
    return "*" in cases or case in cases


def identity_numbers(metrics: dict[str, Any], gate: str = "0.5") -> dict[str, Any]:
    """IDF1, identity switches (CLEAR MOT, py-motmetrics' rule) and HOTA's AssA of one run at a gate."""
    m = _g(metrics, gate)
    return {"idf1": (m.get("identity") or {}).get("idf1"), "id_switches": m["clear"].get("id_switches"),
            "assa": (m.get("hota") or {}).get("assa")}


def speed_table(results: dict[str, Any]) -> str:
    """The speed floors, as far as the suite measures them (the benchmarks measure them properly)."""
    rows = []
    for m in results["methods"]:
        runs = {k: r for k, r in _runs(results, m).items()
                if results["items"][k]["dataset"] == "sim" and results["items"][k]["sensor"] == "os1-32"}
        plain = [r["summary"] for r in runs.values() if not r["summary"].get("bandwidth")]
        if not plain:
            continue
        hz = float(np.median([s["hz"] for s in plain]))
        p99s = [s["pipeline_ms"]["p99"] for s in plain]
        p99 = float(np.median(p99s))
        med = float(np.median([s["pipeline_ms"]["median"] for s in plain]))
        rows.append([f"{METHOD_NAMES.get(m, m)}: end to end on 300-frame OS1-32 recordings (floor 150 frames/s, voting)",
                     f"{hz:.0f} frames/s (median of {len(plain)} recordings)",
                     ("pass" if hz >= 150 else "**fail**") if m == "voting" else ""])
        rows.append([f"{METHOD_NAMES.get(m, m)}: pipeline ms per frame (floor p99 15 ms, voting)",
                     f"median {med:.2f}; p99 {p99:.2f} (median over recordings; {min(p99s):.1f}-{max(p99s):.1f})",
                     ("pass" if p99 <= 15 else "**fail**") if m == "voting" else ""])
    c = results.get("clustering_speed")
    if c:
        rows.append([f"adaptive clustering of a 32 x 1024 frame (floor 5 ms), {c['recording']} frames {c['frames']}, "
                     f"{min(c['points_after_ground_removal'])}-{max(c['points_after_ground_removal'])} points",
                     f"{c['cluster_ms_median']:.2f} ms; scikit-learn DBSCAN (eps {c['dbscan_eps_m']:g} m) "
                     f"{c['dbscan_ms_median']:.1f} ms: {c['ratio']:g}x", "pass" if c["cluster_ms_median"] <= 5 else "**fail**"])
    return _table(["speed floor", "measured in this suite", ""], rows) + (
        "\n\nRates here include decoding, the CSV, and numba's first compile in the first recording of a method (the "
        "widest voting and hybrid p99 is that recording's); the online SVM's widest p99 is a frame that retrains the "
        "classifier (grid search over C and γ, in the frame's time). "
        "`benchmarks/bench_pipeline.py` (warm-up excluded, against a numpy/scipy twin) and "
        "`benchmarks/bench_cluster.py` are the proper measurements.")


def table2(results: dict[str, Any], method: str = "voting") -> str:
    rows = []
    for key, run in _runs(results, method).items():
        m = _g(run["metrics"])
        d = m["detection"]
        s = run["summary"]
        ident = identity_numbers(run["metrics"])
        rows.append([_item_label(results, key), _f(d["precision"]), _f(d["recall"]), _f(d["f1"]), _f(ident["idf1"]),
                     _f(d["id_switches"]), _f(ident["assa"]),
                     _f(_g(run["metrics"], "0.3")["detection"]["f1"]), _f(s.get("hz"), 1),
                     _f((s.get("pipeline_ms") or {}).get("median"), 2)])
    return _table(["case", "precision", "recall", "F1", "IDF1", "id switches", "AssA", "F1 @0.3 m", "frames/s (end to end)",
                   "pipeline ms (median)"], rows) + (
        f"\n\nIdentity next to detection: IDF1 (Ristani et al. 2016), identity switches (CLEAR MOT: a person's "
        "matched track differs from its last matched one; rrtrack's scorer and py-motmetrics agree) and HOTA's "
        "association accuracy AssA (Luiten et al. 2021, averaged over the localisation thresholds). "
        f"Frames/s: the whole `rrtrack run` per recording, archive off except on {BANDWIDTH_NOTE}; the first "
        "recording of a method includes numba's compile (or cache load). Identity is not defined on the Jaemin "
        "labels (no track ids).")


def table3(results: dict[str, Any]) -> str:
    methods = [m for m in results["methods"] if _runs(results, m)]
    real = [k for k, it in results["items"].items() if it["dataset"] == "jaemin"]
    header = ["method"]
    for k in real:
        header += [f"{_item_label(results, k)} P", "R", "F1"]
    sensors = sorted({it["sensor"] for it in results["items"].values() if it["dataset"] == "sim"})
    header += [f"sim {s} mean F1" for s in sensors] + ["mean frames/s"]
    rows = []
    for m in methods:
        runs = _runs(results, m)
        row = [METHOD_NAMES.get(m, m)]
        for k in real:
            if k in runs:
                d = _g(runs[k]["metrics"])["detection"]
                row += [_f(d["precision"]), _f(d["recall"]), _f(d["f1"])]
            else:
                row += ["–"] * 3
        for s in sensors:
            f1s = [_g(r["metrics"])["detection"]["f1"] for k, r in runs.items()
                   if results["items"][k]["dataset"] == "sim" and results["items"][k]["sensor"] == s]
            row.append(_f(float(np.mean(f1s))) if f1s else "–")
        hz = [r["summary"].get("hz") for r in runs.values() if r["summary"].get("hz")]
        row.append(_f(float(np.median(hz)), 1) if hz else "–")
        rows.append(row)
    return _table(header, rows)


def tracking_table(results: dict[str, Any], method: str) -> str:
    rows = []
    for key, run in _runs(results, method).items():
        m = _g(run["metrics"])
        c, i, h = m["clear"], m["identity"] or {}, m["hota"] or {}
        mt = "/".join(_f(c.get(k)) for k in ("mostly_tracked", "partially_tracked", "mostly_lost"))
        rows.append([_item_label(results, key), _f(c.get("mota")), _f(c.get("motp_m")), _f(i.get("idf1")),
                     _f(c.get("id_switches")), _f(c.get("fragmentations")), mt, _f(h.get("hota")), _f(h.get("deta")),
                     _f(h.get("assa"))])
    return _table(["recording", "MOTA", "MOTP (m)", "IDF1", "ID sw.", "frag.", "MT/PT/ML", "HOTA", "DetA", "AssA"], rows)


STAGE_ORDER = ("input", "membership", "roi", "voxels", "segments", "clusters", "classify", "tracker", "learning",
               "floor", "frame", "log")
SHORT_METHOD = {"voting": "voting", "svm": "online SVM", "hybrid": "hybrid"}


def bandwidth_table(results: dict[str, Any]) -> str:
    """Stages as rows, one column per archived run: kB per frame (share of the raw cloud)."""
    cols = []
    for m in results["methods"]:
        for key, run in _runs(results, m).items():
            if run["summary"].get("bandwidth"):
                cols.append((f"{SHORT_METHOD.get(m, m)}, {_item_label(results, key)}", run["summary"]["bandwidth"]))
    if not cols:
        return "_no archived run_"
    stages = [st for st in STAGE_ORDER if any(st in bw for _, bw in cols)]
    stages += sorted({st for _, bw in cols for st in bw} - set(stages))
    rows = []
    for st in stages:
        row = [st]
        for _, bw in cols:
            v = bw.get(st)
            share = v.get("share_of_input") if v else None
            row.append("–" if v is None else f"{v['bytes_per_frame'] / 1e3:.1f} kB ({100 * share:.2f} %)" if share is not None
                       else f"{v['bytes_per_frame'] / 1e3:.1f} kB")
        rows.append(row)
    return _table(["stage (as archived)"] + [c for c, _ in cols], rows)


#: AB3DMOT (the external repository `xinshuoweng/AB3DMOT`) on the same detections and scorer
#: (score >= 2.683, bird's-eye gate 0.5 m, py-motmetrics), measured once outside this repository;
#: IDF1 and switches were recorded pooled only.
AB3DMOT_REFERENCE = {"0016": {"mota": 0.698}, "0017": {"mota": 0.885}, "0019": {"mota": 0.707},
                     "pooled": {"mota": 0.720, "idf1": 0.736, "id_switches": 57}}


def kitti_table(results: dict[str, Any]) -> str:
    k = results.get("kitti")
    if not k:
        return "_KITTI data not found: not run._"
    gate = f"{k['gate_m']:g}"
    rows = []
    for seq, r in [*k["sequences"].items(), ("pooled", k["pooled"])]:
        m = r["gates"][gate]
        c, i, h = m["clear"], m["identity"] or {}, m["hota"] or {}
        ref = AB3DMOT_REFERENCE.get(seq, {})
        rows.append([seq, _f(c.get("mota")), _f(c.get("motp_m")), _f(i.get("idf1")), _f(c.get("id_switches")),
                     _f(c.get("fragmentations")), _f(h.get("hota")), _f(ref.get("mota")), _f(ref.get("idf1")),
                     _f(ref.get("id_switches"))])
    return _table(["sequence", "MOTA", "MOTP (m)", "IDF1", "ID sw.", "frag.", "HOTA", "AB3DMOT MOTA", "AB3DMOT IDF1",
                   "AB3DMOT ID sw."], rows)


def kitti_params_note(params: dict[str, Any]) -> str:
    """The KITTI run's settings that differ from rrtrack's defaults, in one line."""
    from dataclasses import asdict

    from rrtrack.tracking.tracker import TrackerParams

    defaults = asdict(TrackerParams())
    changed = [f"`{k} = {v}` (default {defaults[k]})" for k, v in (params.get("tracker") or {}).items()
               if k in defaults and defaults[k] != v]
    extra = [f"`{k} = {v}`" for k, v in params.items() if k != "tracker"]
    return ("Tracker settings for KITTI (outdoor, 10 Hz, detector input instead of the voting classifiers; chosen on these "
            "same three sequences, so slightly optimistic): " + ", ".join(changed + extra) + "; everything else default.")


def learning_table(results: dict[str, Any]) -> str:
    rows = []
    for key, run in _runs(results, "svm").items():
        lh = run["summary"].get("svm_learning")
        if not lh:
            continue
        tr = lh["trainings"]
        rounds = ", ".join(f"{t['index']}: +{t['positives_added']}/+{t['negatives_added']}" for t in tr) or "–"
        rows.append([_item_label(results, key), str(len(tr)), rounds, str(lh["samples"]), str(lh["p_expert_decisions"]),
                     str(lh["n_expert_decisions"]), str(lh["classifier"].get("layout"))])
    return _table(["recording", "trainings", "round: +person/+non-person samples", "samples at the end",
                   "P-expert decisions", "N-expert decisions", "features"], rows)


def bands_table(results: dict[str, Any], method: str = "voting") -> str:
    rows = []
    for key, run in _runs(results, method).items():
        it = results["items"][key]
        if it["dataset"] != "jaemin" and it["case"] not in ("case4", "case5"):
            continue
        for b in run["metrics"].get("bands", []):
            d = b["gates"]["0.5"]["detection"]
            if d["tp"] + d["fp"] + d["fn"] == 0:  # nobody in this band and nothing reported there
                continue
            rows.append([_item_label(results, key), b["label"], str(b["people"]), _f(d["precision"]), _f(d["recall"]), _f(d["f1"])])
    return _table(["recording", "range band", "people (frames × persons)", "precision", "recall", "F1"], rows)


# -- figures -----------------------------------------------------------------------------------------


def _plt():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def f1_figure(results: dict[str, Any], path: Path) -> None:
    plt = _plt()
    methods = [m for m in results["methods"] if _runs(results, m)]
    keys = list(results["items"])
    fig, ax = plt.subplots(figsize=(12, 4.2), dpi=80)
    width = 0.8 / max(len(methods), 1)
    for i, m in enumerate(methods):
        runs = _runs(results, m)
        vals = [_g(runs[k]["metrics"])["detection"]["f1"] if k in runs else np.nan for k in keys]
        ax.bar(np.arange(len(keys)) + (i - (len(methods) - 1) / 2) * width, vals, width, label=METHOD_NAMES.get(m, m))
    ax.axhline(0.95, color="k", lw=0.8, ls="--")
    ax.axhline(0.85, color="k", lw=0.8, ls=":")
    ax.set_xticks(np.arange(len(keys)))
    ax.set_xticklabels([_item_label(results, k).replace(" ", "\n", 1) for k in keys], rotation=90, fontsize=7)
    ax.set_ylim(0, 1.02)
    ax.set_ylabel("F1 (gate 0.5 m)")
    ax.legend(fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=len(methods), frameon=False)
    fig.suptitle("F1 per recording and method (dashed: 0.95 floor, dotted: 0.85 floor)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def birdseye_figure(results: dict[str, Any], method: str, keys: list[str], path: Path, title: str) -> None:
    """Ground truth (grey) against reported tracks (one colour per id) for several recordings."""
    from rrtrack.eval.groundtruth import load_ground_truth, load_reports

    plt = _plt()
    runs = _runs(results, method)
    keys = [k for k in keys if k in runs]
    if not keys:
        return
    cols = min(5, len(keys))
    rows = math.ceil(len(keys) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), dpi=60, squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, key in zip(axes.ravel(), keys):
        ax.set_axis_on()
        truth = load_ground_truth(results["items"][key]["truth"])
        reports = load_reports(runs[key]["tracks_csv"])
        g = np.concatenate([truth[f].xy[~truth[f].optional] for f in truth] or [np.zeros((0, 2))])
        ax.scatter(g[::2, 0], g[::2, 1], s=14, c="0.8", lw=0, label="ground truth")
        ids = np.concatenate([np.asarray(reports[f][0]).reshape(-1) for f in reports] or [np.zeros(0)])
        xy = np.concatenate([np.asarray(reports[f][1]).reshape(-1, 2) for f in reports] or [np.zeros((0, 2))])
        if ids.size:
            ax.scatter(xy[:, 0], xy[:, 1], s=3, c=ids % 10, cmap="tab10", vmin=0, vmax=9, lw=0)
        ax.plot([0], [0], "k^", ms=6)
        d = _g(runs[key]["metrics"])["detection"]
        ax.set_title(f"{_item_label(results, key)}\nF1 {d['f1']:.3f}, {len(np.unique(ids))} track ids", fontsize=8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=6)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# -- the report ---------------------------------------------------------------------------------------


def write_report(results: dict[str, Any], out_dir: Path) -> Path:
    """Write `out_dir/README.md` and its figures; returns the markdown path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    mf = results["machine"]
    t = results.get("timing_s", {})
    methods = [m for m in results["methods"] if _runs(results, m)]
    f1_figure(results, out_dir / "f1_per_case.png")
    figures = []
    for m in methods:
        for sensor in sorted({it["sensor"] for it in results["items"].values() if it["dataset"] == "sim"}):
            keys = [k for k, it in results["items"].items() if it["dataset"] == "sim" and it["sensor"] == sensor]
            name = f"birdseye_{m}_{sensor}.png"
            birdseye_figure(results, m, keys, out_dir / name, f"{METHOD_NAMES.get(m, m)}: simulated cases, {sensor}")
            figures.append((name, f"{METHOD_NAMES.get(m, m)}, simulated {sensor}"))
    real = [k for k, it in results["items"].items() if it["dataset"] == "jaemin"]
    if real:
        for m in methods:
            name = f"birdseye_{m}_jaemin.png"
            birdseye_figure(results, m, real, out_dir / name, f"{METHOD_NAMES.get(m, m)}: real Jaemin VLP-16 captures")
            figures.append((name, f"{METHOD_NAMES.get(m, m)}, real captures"))
    lines = [
        "# rrtrack evaluation report (the papers' tables, reproduced)",
        "",
        f"Regenerate with one command ({_f(t.get('total'), 0)} s on the machine below, simulating the recordings "
        "included; they are cached in `~/.cache/rrtrack/suite` for the next time):",
        "",
        "```",
        "rrtrack eval --suite paper -o docs/report",
        "```",
        "",
        f"**Measured on** {mf.get('cpu')} ({mf.get('cores')} cores, {mf.get('memory_gb')} GB), {mf.get('os')}, Python "
        f"{mf.get('python')}, numpy {mf.get('numpy')}, numba {mf.get('numba')}, rrtrack {mf.get('rrtrack')} at commit "
        f"`{mf.get('commit')}`, {mf.get('date')}. Suite wall time {_f(t.get('total'), 0)} s (recordings "
        f"{_f(t.get('recordings'), 0)} s, runs {_f(t.get('runs'), 0)} s, KITTI {_f(t.get('kitti'), 0)} s).",
        "",
        "**Scoring.** Every report row is matched one-to-one per frame to the ground-truth people by the "
        "bird's-eye distance between box centres; a pair counts only within the **gate: 0.5 m unless a column says "
        "0.3 m**; a pair made in one frame is kept while it stays within the gate (CLEAR MOT's correspondences, as "
        "py-motmetrics makes them), the rest are matched by Hungarian assignment. Ground-truth people with fewer than "
        "10 visible points are optional (matching one is neither a hit nor "
        "a false alarm). Precision / recall / F1 are the voting paper's; CLEAR MOT and IDF1 come from py-motmetrics "
        "with distances in metres, HOTA from trackeval (similarity 1 − d/gate). Rates are frames per second of the "
        "whole `rrtrack run` (decode + method + tracks CSV, archive off except for the bandwidth run) on this shared "
        "2-core machine, numba compile time included in the first recording of each method only.",
        "",
        f"Simulated recordings: `rrtrack sim` cases at seed {', '.join(str(x) for x in results.get('seeds', [0]))}, "
        "default lengths, sensor 1.2 m above the floor, "
        "os1-32 (32 × 1024) and vlp-16. Real: the Jaemin VLP-16 indoor captures, labels as ground truth (no intensity, "
        "no track ids in the labels: MOTA there is MODA and identity metrics are not computed).",
        "",
        "## Floors the issues ask for",
        "",
        floors_table(results),
        "",
        speed_table(results),
        "",
        "## Table 2 — the voting method per case",
        "",
        table2(results, "voting"),
        "",
        "![F1 per case](f1_per_case.png)",
        "",
        "## Table 3 — methods side by side",
        "",
        "The online SVM learns while it runs, starting from the bundled 10-cluster seed; on the real captures it learns "
        "on seq A and starts seq C from the model learned there (`--svm-model`), as the issue asks.",
        "",
        table3(results),
        "",
    ]
    for m in methods:
        if m != "voting":
            lines += [f"### {METHOD_NAMES.get(m, m)} per case", "", table2(results, m), ""]
    lines += ["## Tracking metrics (gate 0.5 m)", ""]
    for m in methods:
        lines += [f"### {METHOD_NAMES.get(m, m)}", "", tracking_table(results, m), ""]
    lines += ["## Results by range (voting method)", "", bands_table(results), "",
              "## Table 4 — bandwidth per stage against the raw cloud", "",
              "Bytes per frame of each stage's output as archived in `run.mcap` (real message sizes), and its share of "
              "the raw cloud (`input`, as recorded); at 10 Hz, 100 kB/frame is 1 MB/s. `membership` is the per-point "
              "stage/object fields added to the archived cloud (the bytes the raw cloud does not already carry).", "",
              bandwidth_table(results), "",
              "## Tracker alone on real detections (KITTI)", "",
              "KITTI tracking sequences 0016, 0017, 0019, PointRCNN pedestrian detections (AB3DMOT's input) through "
              "rrtrack's voting-method tracker alone, scored against KITTI `label_02` Pedestrian boxes by bird's-eye "
              "distance (camera x–z) with gate 0.5 m, all frames, no ego-motion compensation.", "", kitti_table(results), ""]
    k = results.get("kitti") or {}
    if k.get("params"):
        lines += [kitti_params_note(k["params"]), ""]
    if _runs(results, "svm"):
        lines += ["## Online learning (P-N experts)", "", learning_table(results), ""]
    lines += ["## Bird's-eye views: ground truth (grey) against tracks (a colour per track id, sensor ▲)", ""]
    for name, caption in figures:
        if (out_dir / name).is_file():
            lines += [f"**{caption}**", "", f"![{caption}]({name})", ""]
    path = out_dir / "README.md"
    path.write_text("\n".join(lines) + "\n")
    return path
