"""The live Foxglove WebSocket server: a protocol client receives the run's tracks, cloud and figures as they are made."""

from __future__ import annotations

import json
import os
import socket
import struct
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import websockets.exceptions as websockets_exceptions  # noqa: E402  (the test extra: missing must fail)
import websockets.sync.client as websockets_sync  # noqa: E402

import rrtrack
from rrtrack.archive.codec import decode_record, encode_message, encode_record, record_types
from rrtrack.archive.format import FRAME_TOPIC, TRACKS_TOPIC, membership
from rrtrack.sinks.archive import McapArchiveSink
from rrtrack.sinks.foxglove_ws import (
    SUBPROTOCOL,
    WIRE_TOPIC,
    FoxgloveServerSink,
    PublishError,
    websocket_frame_bytes,
)
from rrtrack.types import FrameResult

LAYOUT = Path(__file__).resolve().parents[1] / "blueprints" / "foxglove.json"
TIMEOUT_S = 10.0


class _CountingSocket(socket.socket):
    """A TCP socket that keeps every byte it receives: what reached the client, on the wire."""

    def __init__(self) -> None:
        super().__init__(socket.AF_INET, socket.SOCK_STREAM)
        self.received = bytearray()

    def recv(self, bufsize: int, flags: int = 0) -> bytes:  # type: ignore[override]
        data = super().recv(bufsize, flags)
        self.received += data
        return data


class ProtocolClient:
    """A minimal Foxglove WebSocket client (ws-protocol v1 messages, the `websockets` package):
    reads serverInfo and advertise, subscribes to topics, and keeps every messageData frame."""

    def __init__(self, port: int) -> None:
        self.sock = _CountingSocket()
        self.sock.settimeout(TIMEOUT_S)
        self.sock.connect(("127.0.0.1", port))
        # foxglove-sdk's server accepts the subprotocol foxglove.sdk.v1 (the Foxglove app offers it),
        # with the messages of ws-protocol v1 (foxglove.websocket.v1, which it refuses alone).
        # Entered at once (websockets >= 17.1 wants a context manager); no keepalive pings, so the
        # socket reads only the server's frames.
        self.ws = websockets_sync.connect(f"ws://127.0.0.1:{port}", sock=self.sock, subprotocols=[SUBPROTOCOL],
                                          max_size=None, open_timeout=TIMEOUT_S, ping_interval=None).__enter__()
        first = self.ws.recv(timeout=TIMEOUT_S)
        self.server_info = json.loads(first)
        self.channels: dict[str, dict[str, Any]] = {}
        self.frames_seen: list[bytes | str] = [first]  # every WebSocket message received
        self.messages: dict[str, list[tuple[int, bytes]]] = defaultdict(list)  # topic -> (log time, payload)
        self.wire_bytes: dict[str, int] = defaultdict(int)
        self.times: list[int] = []
        self._by_subscription: dict[int, str] = {}
        self._lock = threading.Lock()
        self._reader: threading.Thread | None = None

    def wait_for_advertise(self, topics: set[str]) -> None:
        deadline = time.monotonic() + TIMEOUT_S
        while not topics <= set(self.channels):
            msg = self.ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            self.frames_seen.append(msg)
            op = json.loads(msg)
            if op["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in op["channels"]})

    def subscribe(self, topics: list[str]) -> None:
        subs = [{"id": i, "channelId": self.channels[t]["id"]} for i, t in enumerate(topics, 1)]
        self._by_subscription = {s["id"]: t for s, t in zip(subs, topics)}
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for msg in self.ws:
                with self._lock:
                    self.frames_seen.append(msg)
                    if isinstance(msg, str):
                        continue
                    if msg[0] == 0x01:  # messageData: subscription id u32, log time u64, payload
                        sub, log_time = struct.unpack_from("<IQ", msg, 1)
                        topic = self._by_subscription[sub]
                        self.messages[topic].append((log_time, bytes(msg[13:])))
                        self.wire_bytes[topic] += websocket_frame_bytes(len(msg))
                    elif msg[0] == 0x02:  # time: u64
                        self.times.append(struct.unpack_from("<Q", msg, 1)[0])
        except Exception:  # the server went away: the reader ends
            return

    def wait_for(self, topic: str, count: int) -> None:
        deadline = time.monotonic() + TIMEOUT_S
        while len(self.messages[topic]) < count and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(self.messages[topic]) >= count, f"{topic}: {len(self.messages[topic])} of {count} messages"

    def close(self) -> None:
        self.ws.close()
        if self._reader is not None:
            self._reader.join(TIMEOUT_S)


def _wait_until(cond: Any, what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 s of one person walking (simulated case 1, OS1-32): long enough for a confirmed track."""
    from rrtrack.sim.cases import build_case
    from rrtrack.sim.record import write_recording
    from rrtrack.sim.sensors import os1_32

    path = tmp_path_factory.mktemp("walk") / "case1.mcap"
    write_recording(build_case("case1", os1_32(), seed=0, duration_s=4.0), path)
    return path


@pytest.fixture(scope="module")
def live(walk: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One live run with a client subscribed to every channel, and the archive of the same run."""
    archive_path = tmp_path_factory.mktemp("live") / "run.mcap"
    with FoxgloveServerSink(port=0, input_topic="/ouster/points", message_backlog=4096) as sink:
        client = ProtocolClient(sink.port)
        topics = sorted(sink.topics)
        client.wait_for_advertise(set(topics))
        client.subscribe(topics)
        _wait_until(lambda: all(sink.subscribers(t) == 1 for t in topics), "the subscriptions")
        with McapArchiveSink(archive_path, input_topic="/ouster/points") as archive:
            results = list(rrtrack.track(walk, "voting", sinks=[sink, archive]))
        client.wait_for(WIRE_TOPIC, len(results))
        raw = bytes(client.sock.received)
        frames_seen = list(client.frames_seen)
        client.close()
    return {"sink": sink, "client": client, "results": results, "archive": archive_path, "raw": raw,
            "frames_seen": frames_seen, "topics": topics}


def _tracks_equal(a: Any, b: Any) -> None:
    for name in ("ids", "centers", "sizes", "velocities", "misses", "scores"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert len(a.trails) == len(b.trails)
    for x, y in zip(a.trails, b.trails):
        np.testing.assert_array_equal(x, y)


def test_a_protocol_client_receives_the_tracks_of_a_live_run(live: dict[str, Any]) -> None:
    """Every frame's tracks reach the client on /rrtrack/tracks, stamped with the frame's time and equal to the FrameResult's."""
    results: list[FrameResult] = live["results"]
    received = live["client"].messages[TRACKS_TOPIC]
    assert len(received) == len(results) == 40
    assert sum(len(r.tracks) for r in results) > 0, "the run has no tracks: the test would prove nothing"
    types = record_types()
    for result, (log_time, payload) in zip(results, received):
        assert log_time == result.frame.stamp_ns
        _tracks_equal(decode_record(json.loads(payload), types), result.tracks)
        # The archive's very JSON (rrtrack.Tracks record).
        assert payload == encode_message(encode_record(result.tracks))
    assert live["client"].times == [r.frame.stamp_ns for r in results]  # the server clock is the sensor's


def test_the_channels_are_the_archives_with_their_schemas(live: dict[str, Any]) -> None:
    """The client is told each channel's schema: foxglove schemas over protobuf, rrtrack records over JSON."""
    channels = live["client"].channels
    assert channels["/ouster/points"]["schemaName"] == "foxglove.PointCloud"
    assert channels["/ouster/points"]["encoding"] == "protobuf"
    for topic in ("/rrtrack/scene/rois", "/rrtrack/scene/objects", "/rrtrack/scene/tracks"):
        assert channels[topic]["schemaName"] == "foxglove.SceneUpdate"
    assert channels["/tf"]["schemaName"] == "foxglove.FrameTransform"
    assert channels["/rrtrack/log"]["schemaName"] == "foxglove.Log"
    assert channels[TRACKS_TOPIC]["schemaName"] == "rrtrack.Tracks" and channels[TRACKS_TOPIC]["encoding"] == "json"
    assert json.loads(channels[TRACKS_TOPIC]["schema"])["title"] == "rrtrack.Tracks"
    assert live["client"].server_info["name"] == "rrtrack"


def test_the_cloud_carries_the_points_and_their_membership(live: dict[str, Any]) -> None:
    """The foxglove.PointCloud of a frame holds its points and the archive's per-point stage bits and object ids."""
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

    results: list[FrameResult] = live["results"]
    clouds = live["client"].messages["/ouster/points"]
    assert len(clouds) == len(results)
    result = results[-1]
    msg = PointCloud.FromString(clouds[-1][1])
    names = [f.name for f in msg.fields]
    assert names == ["x", "y", "z", "intensity", "stage", "object"]
    dtype = np.dtype({"names": names, "formats": ["<f4"] * 4 + ["u1", "<i2"],
                      "offsets": [f.offset for f in msg.fields], "itemsize": msg.point_stride})
    points = np.frombuffer(msg.data, dtype)
    stage, obj, _ = membership(result)
    assert msg.frame_id == result.frame.frame_id and msg.timestamp.ToNanoseconds() == result.frame.stamp_ns
    np.testing.assert_array_equal(np.stack([points["x"], points["y"], points["z"]], 1), result.frame.points_xyz)
    np.testing.assert_array_equal(points["stage"], stage)
    np.testing.assert_array_equal(points["object"], obj)
    assert (points["stage"] & 4).any(), "no point on a person in the last frame"


def test_bytes_per_topic_are_the_bytes_the_client_received(live: dict[str, Any]) -> None:
    """Per topic, the sink's count equals what arrived, and the frames add up to every byte the socket read."""
    sink, client = live["sink"], live["client"]
    for topic in live["topics"]:
        assert sum(sink.bytes_per_topic.get(topic, [0])) == client.wire_bytes[topic], topic
    assert all(len(v) == len(live["results"]) for v in sink.bytes_per_topic.values())
    # On the wire: after the HTTP handshake the socket read exactly the frames of the messages the
    # client saw (no compression, no other frames), so the frame arithmetic is the real one.
    raw = live["raw"]
    body = raw[raw.index(b"\r\n\r\n") + 4:]
    assert len(body) == sum(websocket_frame_bytes(len(m.encode() if isinstance(m, str) else m)) for m in live["frames_seen"])
    means = sink.mean_bytes_per_frame()
    assert means["/ouster/points"] > 30_000 * 19  # the cloud dominates, ~19 bytes a point
    stages = {k: sum(v) for k, v in sink.bytes_per_stage.items()}
    assert stages["membership"] == sum(len(r.frame) for r in live["results"]) * 3
    assert sum(stages.values()) == sum(sum(v) for v in sink.bytes_per_topic.values())


def test_wire_record_reports_each_frames_bytes(live: dict[str, Any]) -> None:
    """/rrtrack/wire says, per frame, the bytes of the other topics as the sink counted them."""
    sink, client = live["sink"], live["client"]
    wire = [json.loads(p) for _, p in client.messages[WIRE_TOPIC]]
    assert [w["frame"] for w in wire] == [r.frame.index for r in live["results"]]
    for i, w in enumerate(wire):
        assert w["topics"][TRACKS_TOPIC] == sink.bytes_per_topic[TRACKS_TOPIC][i]
        assert w["stages"]["input"] == sink.bytes_per_stage["input"][i]
    frames = [json.loads(p) for _, p in client.messages[FRAME_TOPIC]]
    assert [s["name"] for s in frames[-1]["stages"]] == [s.name for s in live["results"][-1].stages]


def test_nothing_is_sent_to_nobody(walk: Path) -> None:
    """Without a client the server builds and sends nothing; the counts are zeros."""
    with FoxgloveServerSink(port=0) as sink:
        results = list(rrtrack.track(walk, "voting", frames="0:5", sinks=[sink]))
    assert len(results) == 5 and sink.frames == 5
    assert all(v == [0] * 5 for v in sink.bytes_per_topic.values())


def test_a_port_in_use_is_one_clear_line() -> None:
    """Binding a port another server holds raises PublishError naming host:port and why, on one line."""
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(PublishError, match=rf"^127\.0\.0\.1:{port}: cannot serve the live run \(the port is already in use") as err:
            FoxgloveServerSink(port=port)
    assert "\n" not in str(err.value) and "FoxgloveError" not in str(err.value)
    assert isinstance(err.value, rrtrack.errors.RrtrackError)


def _listening_address(port: int) -> str | None:
    """The local address of the socket listening on `port`, from /proc/net/tcp (None if not found)."""
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if int(p, 16) == port and state == "0A":
            return socket.inet_ntoa(struct.pack("<I", int(addr, 16)))
    return None


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")
def test_the_server_binds_loopback_unless_told() -> None:
    """By default only this machine can connect: the listening socket is 127.0.0.1's."""
    with FoxgloveServerSink(port=0) as sink:
        assert sink.url == f"ws://127.0.0.1:{sink.port}"
        assert _listening_address(sink.port) == "127.0.0.1"


def test_closing_stops_the_server() -> None:
    """After close the client is disconnected, the port is free again, and no thread is left behind."""
    def threads() -> int:
        return len(os.listdir("/proc/self/task")) if Path("/proc/self/task").exists() else threading.active_count()

    with FoxgloveServerSink(port=0):
        pass  # the first server starts foxglove-sdk's runtime, shared by every later one
    before = threads()
    for _ in range(3):
        sink = FoxgloveServerSink(port=0)
        client = ProtocolClient(sink.port)
        sink.close()
        sink.close()  # idempotent
        with pytest.raises(websockets_exceptions.ConnectionClosed):
            for _ in range(100):  # what the server sent before it stopped (advertise), then the close
                client.ws.recv(timeout=TIMEOUT_S)
        client.sock.close()
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection(("127.0.0.1", sink.port), timeout=TIMEOUT_S).close()
        with socket.socket() as again:
            again.bind(("127.0.0.1", sink.port))
        _wait_until(lambda: threads() <= before, f"the threads to end ({threads()} now, {before} before)")


def _layout_topics(layout: dict[str, Any]) -> tuple[set[str], set[str]]:
    """(cloud topics, every other topic) a layout names: 3D-panel topics, plot paths, log topic."""
    clouds, others = set(), set()
    for panel_id, config in layout["configById"].items():
        kind = panel_id.split("!")[0]
        if kind == "3D":
            for topic, settings in config["topics"].items():
                (clouds if "colorField" in settings else others).add(topic)
        elif kind == "Plot":
            others.update(p["value"].split(".")[0] for p in config["paths"])
        elif kind == "RosOut":
            others.add(config["topicToRender"])
    return clouds, others


def test_the_foxglove_layout_names_only_topics_that_exist(live: dict[str, Any]) -> None:
    """blueprints/foxglove.json is an exported Foxglove layout whose every topic the live server or the archive has."""
    from mcap.reader import make_reader

    layout = json.loads(LAYOUT.read_text())
    assert set(layout) >= {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}

    def panels(node: Any) -> set[str]:  # the mosaic tree's leaves are panel ids
        return {node} if isinstance(node, str) else panels(node["first"]) | panels(node["second"])

    assert panels(layout["layout"]) == set(layout["configById"])
    kinds = {p.split("!")[0] for p in layout["configById"]}
    assert kinds == {"3D", "Plot", "RosOut"}
    with open(live["archive"], "rb") as f:
        archived = {c.topic for c in make_reader(f).get_summary().channels.values()}
    clouds, others = _layout_topics(layout)
    live_topics = set(live["topics"])
    for topic in others:
        assert topic in live_topics and (topic in archived or topic == WIRE_TOPIC), topic
    # The cloud keeps the recording's topic: the layout shows the default and the drivers' usual ones.
    assert "/ouster/points" in clouds and "/ouster/points" in live_topics and "/ouster/points" in archived
    assert clouds <= {"/points", "/ouster/points", "/velodyne_points"}
    three_d = next(c for p, c in layout["configById"].items() if p.startswith("3D!"))
    assert three_d["followTf"] == "floor"
    assert {"/rrtrack/scene/rois", "/rrtrack/scene/objects", "/rrtrack/scene/tracks"} <= set(three_d["topics"])
