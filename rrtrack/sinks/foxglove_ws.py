"""`FoxgloveServerSink`: the run, live, on a Foxglove WebSocket server (foxglove-sdk).

Foxglove connects to `ws://HOST:PORT` and shows the run as it goes; any client of the protocol
(foxglove-sdk's server speaks the ws-protocol v1 messages under the subprotocol
`foxglove.sdk.v1`) can subscribe to the tracks. The channels are the archive's
(`rrtrack.archive.format`), so `blueprints/foxglove.json` lays out the live server and a
`run.mcap` alike:

| topic                          | schema (encoding)                  | holds                                         |
|--------------------------------|------------------------------------|-----------------------------------------------|
| `<input topic>`                | foxglove.PointCloud (protobuf)     | the scan: x y z [intensity], `stage`, `object` |
| `/rrtrack/scene/{rois,objects,tracks}`, `/tf`, `/rrtrack/log` | as in the archive | the archive's Foxglove views (`scene.py`) |
| `/rrtrack/<record>`            | rrtrack.<Record> (json)            | the stage records, the archive's JSON         |
| `/rrtrack/frame`               | rrtrack.FrameRecord (json)         | the frame record: per-stage ms and output bytes |
| `/rrtrack/wire`                | rrtrack.Wire (json)                | bytes this frame put on the wire, per topic and per stage |

The cloud is a foxglove.PointCloud rather than the archive's PointCloud2 (a live viewer needs
no ROS message definition); it carries the same per-point `stage` bits and `object` ids, so one
3D-panel setting colours both. The server's clock is the sensor's (`broadcast_time` with each
frame's stamp), so the timeline reads like the archive's.

Bandwidth on the wire (voting paper, Table 4): a message is built and sent only while a client
subscribes to its channel, and each one costs every subscribed client one unmasked WebSocket
binary frame: its header (2, 4 or 10 bytes), the 13-byte messageData header (opcode,
subscription id, log time) and the payload (the server does not negotiate compression). Those
bytes, counted per topic per frame, are `bytes_per_topic`; `tests/test_foxglove_ws.py` checks
that a client receives exactly that many. A client too slow for the server's backlog loses the
oldest messages (foxglove-sdk drops them), which this count does not see.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from types import TracebackType
from typing import Any

import numpy as np

from rrtrack.archive.codec import encode_message, encode_record, record_jsonschema, record_types
from rrtrack.archive.format import (
    FRAME_SCHEMA,
    FRAME_TOPIC,
    LOG_TOPIC,
    SCENE_OBJECTS_TOPIC,
    SCENE_ROIS_TOPIC,
    SCENE_TRACKS_TOPIC,
    STAGE_OF_TOPIC,
    SVM_STAGE_OF_TOPIC,
    TRACKS,
    TRANSFORM_TOPIC,
    VOTING_CHANNELS,
    RecordChannel,
    encode_frame_record,
    frame_jsonschema,
    frame_records,
    membership,
    record_kind,
)
from rrtrack.errors import MissingDependencyError, RrtrackError
from rrtrack.sinks.archive.scene import Scene, frame_views
from rrtrack.types import FrameResult

WIRE_TOPIC = "/rrtrack/wire"
WIRE_SCHEMA = "rrtrack.Wire"
SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk's server accepts (ws-protocol v1 messages)
MESSAGE_DATA_HEADER = 13  # opcode u8, subscription id u32, log time u64 (ws-protocol "Message Data")
VIEW_TOPICS = (SCENE_ROIS_TOPIC, SCENE_OBJECTS_TOPIC, SCENE_TRACKS_TOPIC, TRANSFORM_TOPIC)
# Bytes per point of the two membership fields (uint8 `stage`, int16 `object`): the "membership"
# share of the cloud's wire bytes, the rest is "input" (the archive's split of bytes_per_stage).
_MEMBERSHIP_BYTES = 3
# foxglove.PackedElementField numeric types of the cloud's numpy field types.
_NUMERIC_TYPE = {"<f4": "FLOAT32", "|u1": "UINT8", "<i2": "INT16"}
_STAGE_OF_TOPIC = {"voting": STAGE_OF_TOPIC, "svm": SVM_STAGE_OF_TOPIC}


class PublishError(RrtrackError):
    """The live server cannot start: the port is taken, or the host is not an address of this machine."""


def websocket_frame_bytes(payload_bytes: int) -> int:
    """Bytes of one unmasked (server to client) WebSocket frame carrying `payload_bytes` (RFC 6455 5.2)."""
    return payload_bytes + (2 if payload_bytes < 126 else 4 if payload_bytes < 1 << 16 else 10)


def message_wire_bytes(data_bytes: int) -> int:
    """Bytes one client receives for a message of `data_bytes`: WebSocket frame + messageData header + data."""
    return websocket_frame_bytes(MESSAGE_DATA_HEADER + data_bytes)


class _Subscribers:
    """The foxglove-sdk server listener: which clients subscribe to which channel (called from the
    server's thread, read from the run's)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._clients: dict[int, set[int]] = defaultdict(set)

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._clients[channel.id].add(client.id)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._clients[channel.id].discard(client.id)

    def count(self, channel_id: int) -> int:
        with self._lock:
            return len(self._clients.get(channel_id, ()))


class FoxgloveServerSink:
    """Serves every frame live over the Foxglove WebSocket protocol while the run goes.

    Use as a context manager: closing stops the server, which frees the port (foxglove-sdk keeps
    one shared runtime of two threads for the process, reused by the next server).

    Args:
        host: address to bind; 127.0.0.1 (this machine only) unless told otherwise, "0.0.0.0"
            exposes the run to the network.
        port: TCP port; 0 picks a free one (see `port`).
        input_topic: topic of the cloud (keep the recording's own, as the archive does).
        name: the server name clients show.
        message_backlog: messages buffered per client; a slower client loses the oldest
            (about ten messages make a frame).

    Attributes:
        url: `ws://host:port` to give Foxglove (`app_url`: the web app's link that opens it).
        port: the port bound.
        bytes_per_topic: topic -> bytes sent on the wire per frame, summed over the clients
            subscribed (one entry per frame, 0 where nobody listened).
        bytes_per_stage: the same per stage, as `McapArchiveSink.bytes_per_stage` names them
            ("input" and "membership" split the cloud; "wire" is `/rrtrack/wire` itself).
        write_ms: wall time of each `write`, ms.

    Raises:
        PublishError: the server cannot bind `host:port`.
        MissingDependencyError: foxglove-sdk is not installed.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, *, input_topic: str = "/points", name: str = "rrtrack",
                 message_backlog: int = 256) -> None:
        try:
            import foxglove
            from foxglove.websocket import Capability
        except ImportError as exc:
            raise MissingDependencyError("--publish", "foxglove-sdk is not installed", 'pip install "foxglove-sdk>=0.30"') from exc
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
        from foxglove_schemas_protobuf.Log_pb2 import Log
        from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
        from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

        self._foxglove = foxglove
        self._context = foxglove.Context()  # its own: the channels reach this server only
        self._subscribers = _Subscribers()
        self._types = record_types()
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._context,
                                                 server_listener=self._subscribers, capabilities=[Capability.Time],
                                                 message_backlog_size=message_backlog)
        except RuntimeError as exc:
            raise PublishError(f"{host}:{port}", "cannot serve the live run", _bind_reason(exc)) from None
        self.host, self.port = host, int(self._server.port)
        self.url = f"ws://[{host}]:{self.port}" if ":" in host else f"ws://{host}:{self.port}"
        self.input_topic = input_topic
        self._closed = False
        self._channels: dict[str, Any] = {}
        self._PointCloud, self._PackedElementField = PointCloud, PackedElementField
        self._Log, self._FrameTransform = Log, FrameTransform
        try:
            self._add_channels()
        except BaseException:
            self._server.stop()
            raise
        self._scene = Scene()
        self._kind = "voting"  # the records kind seen last: the views of a frame without records
        self.frames = 0
        self.bytes_per_topic: dict[str, list[int]] = defaultdict(list)
        self.bytes_per_stage: dict[str, list[int]] = defaultdict(list)
        self.write_ms: list[float] = []

    # -- channels ----------------------------------------------------------------------------------

    def _add_channels(self) -> None:
        """The channels known up front: the cloud and the views (protobuf), the voting records, the frame and wire records."""
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
        from mcap_protobuf.schema import build_file_descriptor_set

        foxglove = self._foxglove
        for cls, topics in ((self._PointCloud, (self.input_topic,)),
                            (SceneUpdate, (SCENE_ROIS_TOPIC, SCENE_OBJECTS_TOPIC, SCENE_TRACKS_TOPIC)),
                            (self._FrameTransform, (TRANSFORM_TOPIC,)), (self._Log, (LOG_TOPIC,))):
            schema = foxglove.Schema(name=cls.DESCRIPTOR.full_name, encoding="protobuf",
                                     data=build_file_descriptor_set(cls).SerializeToString())
            for topic in topics:
                self._channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="protobuf", context=self._context)
        for channel in (*VOTING_CHANNELS, TRACKS):
            self._add_record_channel(channel)
        self._add_json_channel(FRAME_TOPIC, FRAME_SCHEMA, frame_jsonschema())
        self._add_json_channel(WIRE_TOPIC, WIRE_SCHEMA, record_jsonschema(WIRE_SCHEMA, extra={
            "frame": {"type": "integer"}, "stamp_ns": {"type": "integer"},
            "topics": {"type": "object", "description": "topic -> bytes on the wire this frame, all clients"},
            "stages": {"type": "object", "description": "stage -> bytes on the wire this frame, all clients"},
        }))

    def _add_json_channel(self, topic: str, schema_name: str, jsonschema: bytes) -> None:
        schema = self._foxglove.Schema(name=schema_name, encoding="jsonschema", data=jsonschema)
        self._channels[topic] = self._foxglove.Channel(topic, schema=schema, message_encoding="json", context=self._context)

    def _add_record_channel(self, channel: RecordChannel) -> None:
        self._add_json_channel(channel.topic, channel.schema, record_jsonschema(channel.schema, self._types[channel.type_name]))

    def subscribers(self, topic: str) -> int:
        """How many clients subscribe to `topic` now (0 for a topic not served)."""
        channel = self._channels.get(topic)
        return self._subscribers.count(channel.id()) if channel is not None else 0

    @property
    def app_url(self) -> str | None:
        """The Foxglove web app's address opening this server (None once stopped)."""
        return self._server.app_url()

    @property
    def topics(self) -> tuple[str, ...]:
        """The topics served so far (the svm records' appear with the first frame that has them)."""
        return tuple(self._channels)

    def _publish(self, topic: str, data: bytes, stamp_ns: int, sizes: dict[str, int]) -> None:
        clients = self.subscribers(topic)
        if clients:
            self._channels[topic].log(data, log_time=stamp_ns)
            sizes[topic] = sizes.get(topic, 0) + clients * message_wire_bytes(len(data))

    # -- writing -----------------------------------------------------------------------------------

    def write(self, result: FrameResult) -> None:
        """Send one frame to the clients subscribed; a message nobody subscribes to is not built."""
        t0 = time.perf_counter()
        frame = result.frame
        t = int(frame.stamp_ns)
        self._server.broadcast_time(t)
        sizes: dict[str, int] = {}
        self._kind = record_kind(result) or self._kind
        how: dict[str, Any] = {}
        cloud_clients = self.subscribers(self.input_topic)
        if cloud_clients or self.subscribers(FRAME_TOPIC):
            stage, obj, how = membership(result)
            if cloud_clients:
                self._publish(self.input_topic, self._cloud(result, stage, obj), t, sizes)
        present = {}
        for name, channel, record in frame_records(result):
            present[name] = record is not None
            if channel is None or record is None:
                continue
            if channel.topic not in self._channels:
                self._add_record_channel(channel)
            if self.subscribers(channel.topic):
                data = encode_message(encode_record(record, packed=channel.packed, exclude=channel.per_point))
                self._publish(channel.topic, data, t, sizes)
        if any(self.subscribers(topic) for topic in VIEW_TOPICS):
            for topic, msg in frame_views(self._scene, self._FrameTransform, result, self._kind):
                if self.subscribers(topic):
                    self._publish(topic, msg.SerializeToString(), t, sizes)
        if self.subscribers(LOG_TOPIC):
            for text in result.warnings:
                log = self._Log(level=self._Log.WARNING, message=text, name="rrtrack")
                log.timestamp.FromNanoseconds(t)
                self._publish(LOG_TOPIC, log.SerializeToString(), t, sizes)
        if self.subscribers(FRAME_TOPIC):
            self._publish(FRAME_TOPIC, encode_message(encode_frame_record(result, present, how)), t, sizes)
        stage_bytes = self._stage_bytes(sizes, len(frame) * _MEMBERSHIP_BYTES * cloud_clients)
        if self.subscribers(WIRE_TOPIC):  # what this frame cost on the wire, without this message itself
            wire = {"frame": int(frame.index), "stamp_ns": t, "topics": dict(sizes), "stages": dict(stage_bytes)}
            self._publish(WIRE_TOPIC, encode_message(wire), t, sizes)
            stage_bytes["wire"] = sizes[WIRE_TOPIC]
        self.frames += 1
        _append_row(self.bytes_per_topic, sizes, self.frames)
        _append_row(self.bytes_per_stage, stage_bytes, self.frames)
        self.write_ms.append((time.perf_counter() - t0) * 1e3)

    def _stage_bytes(self, sizes: dict[str, int], membership_bytes: int) -> dict[str, int]:
        """Wire bytes per stage: the cloud split into "input" and "membership", the rest by `STAGE_OF_TOPIC`."""
        stage_of = _STAGE_OF_TOPIC[self._kind]
        out: dict[str, int] = defaultdict(int)
        for topic, n in sizes.items():
            if topic == self.input_topic:
                out["input"] += n - membership_bytes
                out["membership"] += membership_bytes
            else:
                out[stage_of.get(topic, "wire")] += n
        return dict(out)

    def _cloud(self, result: FrameResult, stage: np.ndarray, obj: np.ndarray) -> bytes:
        """The frame as a serialized foxglove.PointCloud: float32 x y z [intensity], uint8 stage, int16 object."""
        frame = result.frame
        names = ["x", "y", "z"] + (["intensity"] if frame.intensity is not None else []) + ["stage", "object"]
        dtype = np.dtype({"names": names, "formats": ["<f4"] * (len(names) - 2) + ["u1", "<i2"]})  # packed: no padding
        points = np.empty(len(frame), dtype)
        xyz = np.asarray(frame.points_xyz, np.float32)
        points["x"], points["y"], points["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        if frame.intensity is not None:
            points["intensity"] = frame.intensity
        points["stage"], points["object"] = stage, obj
        msg = self._PointCloud(frame_id=frame.frame_id or "sensor", point_stride=dtype.itemsize, data=points.tobytes())
        msg.timestamp.FromNanoseconds(int(frame.stamp_ns))
        msg.pose.orientation.w = 1.0
        for name in names:
            kind, offset = dtype.fields[name]
            msg.fields.add(name=name, offset=offset, type=self._PackedElementField.NumericType.Value(_NUMERIC_TYPE[kind.str]))
        return msg.SerializeToString()

    # -- closing -----------------------------------------------------------------------------------

    def mean_bytes_per_frame(self) -> dict[str, float]:
        """Mean wire bytes per frame of each topic (all clients), over the frames written."""
        return {topic: round(sum(v) / len(v), 1) for topic, v in self.bytes_per_topic.items() if v}

    def close(self) -> None:
        """Stop the server: clients are disconnected and the port is free (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for channel in self._channels.values():
            channel.close()
        self._server.stop()

    def __enter__(self) -> FoxgloveServerSink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def _bind_reason(exc: RuntimeError) -> str:
    """Why foxglove-sdk could not start, in rrtrack's words ("FoxgloveError: Failed to bind port: ...")."""
    text = str(exc).removeprefix("FoxgloveError: ")
    if "in use" in text:
        return "the port is already in use by another server; choose another port (0: any free one)"
    if "assign requested address" in text:
        return "the host is not an address of this machine; 127.0.0.1 serves this machine only, 0.0.0.0 every interface"
    if "lookup address" in text:
        return "the host name does not resolve"
    return text


def _append_row(table: dict[str, list[int]], row: dict[str, int], frames: int) -> None:
    """Append this frame's sizes; a key seen for the first time is back-filled with zeros."""
    for key in set(table) | set(row):
        column = table[key]
        column.extend([0] * (frames - 1 - len(column)))
        column.append(row.get(key, 0))
