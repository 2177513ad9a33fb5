"""The default Rerun layout of an rrtrack record, built from Python.

One screen answers "why was this person missed on this frame": the 3D scene (raw scan coloured
by what became of each point, ROIs, segments, object boxes labelled with their three votes, vote
markers, tracks with velocity and trail), per-stage milliseconds and bytes as time series, the
text log, and the votes of every object of the current frame with the numbers behind them.
Clicking an object box shows all its numbers in the selection panel (collapsed at first, to leave
the views room: the right-hand toggle of the top bar opens it); they are logged as per-instance
values on `world/objects`.

The online-SVM method (`default_blueprint("svm")`, which `RerunSink` switches to on the first
frame with svm records) keeps the scene (clusters boxed and coloured by decision, tracks) and puts
its learning first on the right: the experts' samples so far (total, positives, negatives) and
the trainings done over the whole run, with a marker on every retraining, so scrubbing to a
retraining is one click on the plot; below, the clusters of the current frame with the numbers
behind each decision. The log under the scene has the experts' verdicts and the retrainings. The voting layout keeps a "learning" tab too, for svm records
opened with `blueprints/default.rbl`.

`blueprints/make_default.py` saves the layouts as `blueprints/default.rbl` and `blueprints/svm.rbl`;
`RerunSink` sends them with every recording. Entity paths are those of `rrtrack.sinks.rerun` (the
plumbing in `sink`, the views in `voting` and `svm`).
"""

from __future__ import annotations

from typing import Literal

import rerun.blueprint as rrb

APPLICATION_ID = "rrtrack"
METHODS = ("voting", "svm")

# Where the 3D view looks from (floor frame, metres): behind and above the sensor, which stands
# at the origin; the simulated office spans x -2.5..5.5 m, y -3..3 m.
EYE_POSITION_M = (-2.8, -5.8, 4.3)
EYE_TARGET_M = (2.5, -0.3, 0.7)
SERIES_WINDOW_FRAMES = 50
# One row per frame: each object's label (its three votes in words), the votes as numbers, and
# why the shape model said no.
VOTE_COLUMNS = [
    "frame",
    # Component names with a colon need the explicit form (the "entity:component" string splits once).
    rrb.components.ComponentColumnSelector(entity_path="/world/objects", component="Boxes3D:labels"),
    "/world/votes/shape:vote",
    "/world/votes/normals:vote",
    "/world/votes/shade:vote",
    "/world/objects:shape_reason",
]


def scene_view() -> rrb.Spatial3DView:
    """The 3D scene in the floor frame; voxels start hidden (show them from the blueprint panel)."""
    return rrb.Spatial3DView(
        name="scene (floor frame)",
        origin="/world",
        contents="$origin/**",
        eye_controls=rrb.EyeControls3D(position=EYE_POSITION_M, look_target=EYE_TARGET_M, eye_up=(0.0, 0.0, 1.0)),
        line_grid=rrb.LineGrid3D(visible=True, spacing=1.0),
        overrides={"/world/voxels": rrb.EntityBehavior(visible=False)},
    )


# One row per frame: each cluster's label (decision, track, P) and the numbers behind it.
CLUSTER_COLUMNS = [
    "frame",
    rrb.components.ComponentColumnSelector(entity_path="/world/sensor/clusters", component="Boxes3D:labels"),
    "/world/sensor/clusters:probability",
    "/world/sensor/clusters:human_size",
    "/world/sensor/clusters:n_points",
    "/world/sensor/clusters:track_id",
    "/world/sensor/clusters:gate_distance",
]


def votes_views() -> rrb.Tabs:
    """The votes of this frame's objects: a table (current frame) and a dataframe (all frames);
    a third tab has the svm method's learning (empty for a voting record)."""
    return rrb.Tabs(
        rrb.TextDocumentView(name="votes (this frame)", origin="/votes"),
        rrb.DataframeView(
            name="votes (all frames)",
            origin="/world",
            contents=["/world/objects", "/world/votes/**"],
            query=rrb.archetypes.DataframeQuery(timeline="frame", select=VOTE_COLUMNS),
        ),
        learning_view(),
        active_tab=0,
    )


def learning_view() -> rrb.TimeSeriesView:
    """The svm method's learning over the whole run: expert samples so far (total, positives,
    negatives), trainings done, and a marker at each retraining (click it to go to that frame)."""
    return rrb.TimeSeriesView(name="learning: expert samples so far, trainings done (svm)", origin="/learning",
                              contents=["$origin/samples/**", "$origin/trainings"], plot_legend=rrb.PlotLegend("LeftTop"))


def clusters_views() -> rrb.Tabs:
    """The svm method's clusters: this frame's table and every frame's clusters."""
    return rrb.Tabs(
        rrb.TextDocumentView(name="clusters (this frame)", origin="/votes"),
        rrb.DataframeView(
            name="clusters (all frames)",
            origin="/world/sensor/clusters",
            query=rrb.archetypes.DataframeQuery(timeline="frame", select=CLUSTER_COLUMNS),
        ),
        active_tab=0,
    )


def series_view(name: str, origin: str) -> rrb.TimeSeriesView:
    """A time series of the last `SERIES_WINDOW_FRAMES` frames up to the time cursor.

    A sliding window rather than the whole run: the first frame (kernel compilation, background
    set-up) costs tens of times a normal one and would flatten every later frame.
    """
    window = rrb.VisibleTimeRange("frame", start=rrb.TimeRangeBoundary.cursor_relative(seq=-SERIES_WINDOW_FRAMES),
                                  end=rrb.TimeRangeBoundary.cursor_relative())
    return rrb.TimeSeriesView(name=name, origin=origin, time_ranges=window, plot_legend=rrb.PlotLegend("LeftTop"))


def default_blueprint(method: Literal["voting", "svm"] = "voting") -> rrb.Blueprint:
    """The default layout: scene and log on the left; ms, bytes and votes on the right.

    Args:
        method: "svm" puts the online learning and the clusters on the right instead of the votes.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
    if method == "svm":  # the experts' verdicts and the retrainings are events: beside the warnings
        log = rrb.TextLogView(name="log: warnings, experts, retraining", origin="/", contents=["/log", "/learning/log"])
    else:
        log = rrb.TextLogView(name="log", origin="/log")
    left = rrb.Vertical(scene_view(), log, row_shares=[5, 1])
    if method == "svm":
        right = rrb.Vertical(
            learning_view(),
            rrb.Tabs(series_view("ms per stage", "/stats/ms"),
                     series_view("output bytes per stage (raw = the input scan)", "/stats/bytes"), active_tab=0),
            clusters_views(),
            row_shares=[1, 1, 1.3],
        )
    else:
        right = rrb.Vertical(
            series_view("ms per stage", "/stats/ms"),
            series_view("output bytes per stage (raw = the input scan)", "/stats/bytes"),
            votes_views(),
            row_shares=[1, 1, 1.2],
        )
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        # Collapsed = the compact time bar; "following" shows the newest frame as it arrives.
        rrb.TimePanel(state="collapsed", timeline="frame", play_state="following"),
        auto_views=False,
        auto_layout=False,
    )
