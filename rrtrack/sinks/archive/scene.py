"""The archive's Foxglove views: scene updates (ROIs, objects or clusters, tracks) and the floor transform.

Views for other tools, not records: `rrtrack.replay` rebuilds frames from the `rrtrack.*`
records. Each view topic gets a message every frame (an empty entity clears the last one). The
objects view is the records kind's (`VIEWS`); a frame without records gets the empty view of
the kind seen last.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rrtrack.archive.format import (
    FLOOR_FRAME,
    SCENE_OBJECTS_TOPIC,
    SCENE_ROIS_TOPIC,
    SCENE_TRACKS_TOPIC,
    TRANSFORM_TOPIC,
)
from rrtrack.types import FrameResult, SvmRecords, VotingRecords

# RGBA colours of the scene views.
_MOTION_RGBA = (1.0, 0.6, 0.1, 0.25)
_PREDICTED_RGBA = (0.2, 0.5, 1.0, 0.25)
_PERSON_RGBA = (0.1, 0.85, 0.3, 0.45)
_OTHER_RGBA = (0.6, 0.6, 0.6, 0.3)
_TRACK_RGBA = (0.1, 0.85, 0.3, 0.6)
_NOT_PERSON_RGBA = (0.9, 0.3, 0.25, 0.35)
_NOT_HUMAN_SIZE_RGBA = (0.5, 0.5, 0.55, 0.15)

Messages = list[tuple[str, Any]]


def quaternion_xyzw(rot: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rot, np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s)
    norm = float(np.sqrt(sum(c * c for c in q)))
    return tuple(float(c) / norm for c in q)  # type: ignore[return-value]


def _x_to(direction: np.ndarray) -> tuple[float, float, float, float]:
    """Quaternion turning +x onto `direction` (foxglove arrows point along their pose's x)."""
    d = np.asarray(direction, np.float64)
    d = d / max(float(np.linalg.norm(d)), 1e-12)
    if d[0] < -0.999999:
        return (0.0, 0.0, 1.0, 0.0)
    v = np.cross([1.0, 0.0, 0.0], d)
    q = np.array([v[0], v[1], v[2], 1.0 + d[0]])
    q /= np.linalg.norm(q)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


class Scene:
    """Builds foxglove.SceneUpdate messages: one entity per view, replaced every frame."""

    def __init__(self) -> None:
        from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

        self.SceneUpdate = SceneUpdate
        self.LINE_STRIP = LinePrimitive.LINE_STRIP

    def update(self, stamp_ns: int, entities: list[tuple[str, str]]) -> tuple[Any, list[Any]]:
        msg = self.SceneUpdate()
        out = []
        for entity_id, frame_id in entities:
            e = msg.entities.add()
            e.timestamp.FromNanoseconds(stamp_ns)
            e.frame_id = frame_id
            e.id = entity_id
            out.append(e)
        return msg, out

    @staticmethod
    def cube(entity: Any, center: np.ndarray, size: np.ndarray, rgba: tuple[float, float, float, float]) -> None:
        c = entity.cubes.add()
        c.pose.position.x, c.pose.position.y, c.pose.position.z = (float(v) for v in center)
        c.pose.orientation.w = 1.0
        c.size.x, c.size.y, c.size.z = (float(v) for v in size)
        c.color.r, c.color.g, c.color.b, c.color.a = rgba

    @staticmethod
    def text(entity: Any, position: np.ndarray, text: str) -> None:
        t = entity.texts.add()
        t.pose.position.x, t.pose.position.y, t.pose.position.z = (float(v) for v in position)
        t.pose.orientation.w = 1.0
        t.billboard = True
        t.font_size = 12.0
        t.scale_invariant = True
        t.color.r = t.color.g = t.color.b = t.color.a = 1.0
        t.text = text


def _label_above(scene: Scene, entity: Any, center: np.ndarray, size: np.ndarray, text: str) -> None:
    scene.text(entity, center + np.array([0.0, 0.0, size[2] / 2 + 0.2], np.float32), text)


# -- the records' views, by kind ---------------------------------------------------------------------


def voting_views(scene: Scene, stamp_ns: int, sensor: str, records: VotingRecords | None) -> Messages:
    """ROIs and objects, floor frame; objects coloured by the final decision, labelled with the votes."""
    msg_rois, (motion, predicted) = scene.update(stamp_ns, [("rois/motion", FLOOR_FRAME), ("rois/predicted", FLOOR_FRAME)])
    msg_objects, (ent,) = scene.update(stamp_ns, [("objects", FLOOR_FRAME)])
    if records is not None:
        rois = records.rois
        if rois is not None:
            for boxes, entity, rgba in ((rois.motion, motion, _MOTION_RGBA), (rois.predicted, predicted, _PREDICTED_RGBA)):
                for c, s in zip(boxes.centers, boxes.sizes):
                    scene.cube(entity, c, s, rgba)
        objects, votes = records.objects, records.votes
        if objects is not None:
            person = getattr(records.association, "person", None)
            centers, sizes = objects.box_centers, objects.sizes
            for i in range(len(objects)):
                is_person = person is not None and i < len(person) and bool(person[i])
                scene.cube(ent, centers[i], sizes[i], _PERSON_RGBA if is_person else _OTHER_RGBA)
                label = f"#{i} {'person' if is_person else 'not a person'}"
                if votes is not None and i < len(votes):
                    label += " | " + _vote_text(votes, i)
                    if votes.reasons[i]:
                        label += " | " + votes.reasons[i]
                _label_above(scene, ent, centers[i], sizes[i], label)
    return [(SCENE_ROIS_TOPIC, msg_rois), (SCENE_OBJECTS_TOPIC, msg_objects)]


def _vote_text(votes: Any, i: int) -> str:
    sym = {1: "P", 0: "-", -1: "?"}
    return (f"shape {sym.get(int(votes.shape[i]), '?')} normals {sym.get(int(votes.normals[i]), '?')} "
            f"shade {sym.get(int(votes.shade[i]), '?')}")


def svm_views(scene: Scene, stamp_ns: int, sensor: str, records: SvmRecords | None) -> Messages:
    """Clusters: boxes in the sensor frame (where the human-size filter judged them), coloured
    person / not a person / not human size, with the decision as text. No ROIs: no view of them."""
    msg, (ent,) = scene.update(stamp_ns, [("objects", sensor)])
    if records is None:
        return [(SCENE_OBJECTS_TOPIC, msg)]
    clusters, decisions, assoc = records.clusters, records.decisions, records.association
    m = len(clusters)
    prob = decisions.probability if decisions is not None and len(decisions) == m else np.full(m, np.nan, np.float32)
    person = assoc.person if assoc is not None and len(assoc) == m else np.zeros(m, bool)
    track = assoc.track_id if assoc is not None and len(assoc) == m else np.full(m, -1, np.int32)
    centers, sizes = (clusters.mins + clusters.maxs) / 2, clusters.extents_m
    for i in range(m):
        if not clusters.human_size[i]:
            rgba, label = _NOT_HUMAN_SIZE_RGBA, f"#{i} not human size"
        else:
            rgba = _PERSON_RGBA if person[i] else _NOT_PERSON_RGBA
            label = f"#{i} {'person' if person[i] else 'not a person'}"
            label += f" | P {prob[i]:.2f}" if np.isfinite(prob[i]) else " | not classified"
            if track[i] >= 0:
                label += f" | track {int(track[i])}"
        scene.cube(ent, centers[i], sizes[i], rgba)
        _label_above(scene, ent, centers[i], sizes[i], label)
    return [(SCENE_OBJECTS_TOPIC, msg)]


VIEWS = {"voting": voting_views, "svm": svm_views}


# -- what every method has -----------------------------------------------------------------------------


def tracks_view(scene: Scene, result: FrameResult, sensor: str) -> Messages:
    """Tracks in the sensor frame: boxes, ids, velocity arrows (floor-frame velocities turned into
    the sensor frame) and trails."""
    stamp_ns = int(result.frame.stamp_ns)
    msg, (ent,) = scene.update(stamp_ns, [("tracks", sensor)])
    tracks = result.tracks
    rot = np.eye(3) if result.floor_from_sensor is None else np.linalg.inv(result.floor_from_sensor)[:3, :3]
    for i in range(len(tracks)):
        c, s = tracks.centers[i], tracks.sizes[i]
        scene.cube(ent, c, s, _TRACK_RGBA)
        _label_above(scene, ent, c, s, f"id {int(tracks.ids[i])}")
        v = np.array([tracks.velocities[i][0], tracks.velocities[i][1], 0.0])
        speed = float(np.linalg.norm(v))
        if speed > 1e-3:
            a = ent.arrows.add()
            a.pose.position.x, a.pose.position.y, a.pose.position.z = (float(x) for x in c)
            a.pose.orientation.x, a.pose.orientation.y, a.pose.orientation.z, a.pose.orientation.w = _x_to(rot @ v)
            a.shaft_length, a.shaft_diameter, a.head_length, a.head_diameter = speed, 0.04, 0.15, 0.1
            a.color.r, a.color.g, a.color.b, a.color.a = 1.0, 1.0, 0.2, 1.0
        if i < len(tracks.trails) and len(tracks.trails[i]) > 1:
            line = ent.lines.add()
            line.type = scene.LINE_STRIP
            line.thickness, line.scale_invariant = 2.0, True
            line.pose.orientation.w = 1.0
            line.color.r, line.color.g, line.color.b, line.color.a = _TRACK_RGBA[:3] + (1.0,)
            for p in tracks.trails[i]:
                q = line.points.add()
                q.x, q.y, q.z = (float(x) for x in p)
    return [(SCENE_TRACKS_TOPIC, msg)]


def transform_view(frame_transform: Any, result: FrameResult, sensor: str) -> Messages:
    """floor <- sensor as a foxglove.FrameTransform (nothing before the floor is known)."""
    if result.floor_from_sensor is None:
        return []
    m = np.asarray(result.floor_from_sensor, np.float64)
    tf = frame_transform(parent_frame_id=FLOOR_FRAME, child_frame_id=sensor)
    tf.timestamp.FromNanoseconds(int(result.frame.stamp_ns))
    tf.translation.x, tf.translation.y, tf.translation.z = (float(x) for x in m[:3, 3])
    tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = quaternion_xyzw(m[:3, :3])
    return [(TRANSFORM_TOPIC, tf)]


def frame_views(scene: Scene, frame_transform: Any, result: FrameResult, kind: str) -> Messages:
    """The foxglove messages of one frame: the `kind` view of its records, tracks, the transform."""
    sensor = result.frame.frame_id or "sensor"
    records = result.records if result.records is not None and result.records.kind == kind else None
    return (VIEWS[kind](scene, int(result.frame.stamp_ns), sensor, records)  # type: ignore[arg-type]
            + tracks_view(scene, result, sensor) + transform_view(frame_transform, result, sensor))
