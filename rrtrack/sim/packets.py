"""A simulated VLP-16 as raw UDP packets: every laser cast at its own firing time and azimuth.

The cloud recording (`rrtrack.sim.simulate`) freezes the scene at each sweep's start and puts
the 16 beams of a column at one azimuth. A real VLP-16 does neither, and a reader of its
packets sees that: this module casts each laser firing on the real timing and encodes the
returns as the sensor's single-return data packets.

Timing (VLP-16 user manual 63-9243 Rev. E, section 9: "Firing timing"): a firing sequence
fires the 16 lasers one after the other 2.304 µs apart (laser ids 0..15, elevations -15, +1,
-13, +3, ...), a sequence starts every 55.296 µs, two sequences per data block, 12 blocks per
packet (1.327 ms). The head turns at `rate_hz` (10 Hz: 3600 deg/s), so each laser fires at a
later azimuth than the one before it (0.0083 deg per laser, 0.2 deg per sequence): the azimuth
stagger between rings. Azimuth 0 is the sensor's +x at scenario time k / rate_hz, the start of
sweep k of the cloud recording; azimuths grow clockwise seen from above (the driver's and
`rrtrack.sim.sensors` convention). The capture starts mid-turn before sweep 0 and ends mid-turn
after the last sweep (`Capture`), as a recording started and stopped at random moments does:
its first and last turns are partial, and the whole turns between them are the sweeps.

Scene motion: people, props and moving objects are posed once per packet, at the middle of
its firings (people move about 2 mm in a packet's 1.3 ms at walking speed); each ray is cast
along its own direction from its laser's own origin (`laser_offsets_m`). Noise, quantisation to the 2 mm range step, dropouts, mixed pixels and
intensity come from `rrtrack.sim.measure`, applied per turn on the (laser, sequence) grid with
the turn's own random stream `default_rng([seed, 2, turn + 1])`.

Packet layout (manual section 9.3, single return, 1206-byte UDP payload): 12 blocks of
(flag 0xFFEE, azimuth uint16 in 0.01 deg of the block's first firing, 32 x (distance uint16 in
2 mm, reflectivity uint8)), the first 16 channels the block's first sequence and the next 16
its second; then a uint32 timestamp (µs past the hour of the packet's first firing) and two
factory bytes, 0x37 (strongest return) and 0x22 (VLP-16). Little-endian throughout. The pcap
stamp of a packet (its arrival time) is the end of its last firing. Once a second the sensor
also sends a 512-byte position packet to port 8308 (no GPS: timestamp only).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rrtrack.io.pcap import write_pcap
from rrtrack.kernels.raycast import Primitives, cast_rays
from rrtrack.sim.groundtruth import TruthCsvWriter
from rrtrack.sim.measure import measure
from rrtrack.sim.raycast import LABEL_NONE, MOVER_LABEL_BASE, IdealScan, SceneSnapshot, snapshot
from rrtrack.sim.record import truth_csv_path
from rrtrack.sim.scene import Scenario
from rrtrack.sim.sensors import LidarModel
from rrtrack.sim.simulate import START_NS, render_frame

PACKET_BYTES = 1206
POSITION_PACKET_BYTES = 512
DATA_PORT = 2368
POSITION_PORT = 8308
BLOCKS_PER_PACKET = 12
SEQUENCES_PER_BLOCK = 2
SEQUENCES_PER_PACKET = BLOCKS_PER_PACKET * SEQUENCES_PER_BLOCK
LASERS = 16
FIRING_STEP_NS = 2304  # between two lasers of a sequence
SEQUENCE_PERIOD_NS = 55296  # between two firing sequences
PACKET_PERIOD_NS = SEQUENCES_PER_PACKET * SEQUENCE_PERIOD_NS
RANGE_STEP_M = 0.002
BLOCK_FLAG = 0xEEFF  # bytes FF EE on the wire, read little-endian
RETURN_STRONGEST = 0x37
PRODUCT_VLP16 = 0x22
_HOUR_US = 3_600_000_000
VLP16_FOCAL_DISTANCE_M = 41.91e-3

# One data packet as numpy sees it (manual section 9.3).
CHANNEL = np.dtype([("distance", "<u2"), ("reflectivity", "u1")])
BLOCK = np.dtype([("flag", "<u2"), ("azimuth", "<u2"), ("channels", CHANNEL, (2 * LASERS,))])
PACKET = np.dtype([("blocks", BLOCK, (BLOCKS_PER_PACKET,)), ("stamp_us", "<u4"), ("return_mode", "u1"), ("product", "u1")])
assert PACKET.itemsize == PACKET_BYTES


@dataclass(frozen=True, slots=True, eq=False)
class TurnFirings:
    """Every firing sequence of one turn as simulated, before encoding (what a decoder should give back).

    S sequences, 16 lasers each, laser ids in firing order (laser j fires j x 2.304 µs into
    its sequence; `LidarModel.firing_order[j]` is its ring).

    Attributes:
        turn: the sweep (the cloud recording's frame) this turn is; -1 and `frame_count` are
            the partial turns before the first and after the last sweep (`Capture`).
        sequence: int64 (S,) global firing-sequence number; sequence n starts n x 55.296 µs
            after the scenario's start (START_NS).
        azimuth_deg: float64 (S, 16) azimuth of each firing, clockwise from +x, [0, 360).
        range_m: float64 (S, 16) reported range (a multiple of 2 mm), 0 where no return.
        reflectivity: uint8 (S, 16) calibrated reflectivity.
        label: int32 (S, 16) what each firing hit (`rrtrack.sim.raycast` labels, -1 none).
        xyz: float64 (S, 16, 3) the return in the sensor frame, from the laser's own origin
            (`laser_offsets_m`); 0 where no return.
    """

    turn: int
    sequence: np.ndarray
    azimuth_deg: np.ndarray
    range_m: np.ndarray
    reflectivity: np.ndarray
    label: np.ndarray
    xyz: np.ndarray

    def firing_time_ns(self) -> np.ndarray:
        """int64 (S, 16) firing time of each laser after the scenario's start."""
        return self.sequence[:, None] * SEQUENCE_PERIOD_NS + np.arange(LASERS)[None, :] * FIRING_STEP_NS


def _check_sensor(sensor: LidarModel) -> None:
    if sensor.name != "vlp-16":
        raise ValueError(f"packets are simulated for the vlp-16 only, not {sensor.name}")


def _laser_elevations_rad(sensor: LidarModel) -> np.ndarray:
    return np.deg2rad(np.asarray(sensor.elevations_deg, np.float64)[list(sensor.firing_order)])


def laser_offsets_m(sensor: LidarModel) -> np.ndarray:
    """float64 (16,) height of each laser's beam origin above the sensor origin, laser-id order.

    The beams of a VLP-16 do not start at one point: they leave the lens as if from a focal
    point 41.91 mm behind it, so a beam at elevation e passes the axis at 41.91 mm x tan(-e)
    (up to 11.2 mm; velodyne-decoder's default VLP-16 calibration, src/calib_db.cpp, which the
    decoder adds back as `vert_offset_correction`).
    """
    return VLP16_FOCAL_DISTANCE_M * np.tan(-_laser_elevations_rad(sensor))


def azimuth_deg(sensor: LidarModel, time_ns: np.ndarray) -> np.ndarray:
    """Azimuth (deg, clockwise from +x, [0, 360)) of the head at scenario time `time_ns`."""
    return np.mod(np.asarray(time_ns, np.float64) * 1e-9 * sensor.rate_hz * 360.0, 360.0)


@dataclass(frozen=True, slots=True)
class Capture:
    """Where a simulated capture starts and stops, around the scenario's sweeps.

    The capture starts mid-turn in the turn before sweep 0 (turn -1), at `start_azimuth_deg`,
    and goes on after the last sweep into turn `frame_count` until `end_azimuth_deg`: both are
    partial turns (a reader that keeps only whole turns drops them), so turn k of the capture is
    sweep k of the cloud recording and frame k of its ground truth. The scene before 0 and after
    the scenario's end is the scene at those instants.
    """

    start_azimuth_deg: float = 137.5
    end_azimuth_deg: float = 42.0

    def __post_init__(self) -> None:
        for name in ("start_azimuth_deg", "end_azimuth_deg"):
            if not 0.0 <= getattr(self, name) < 360.0:
                raise ValueError(f"{name} must be in [0, 360), got {getattr(self, name)}")

    def span_ns(self, sensor: LidarModel, frame_count: int) -> tuple[float, float]:
        """Start and end of the capture, ns after the scenario's start."""
        period_ns = 1e9 / sensor.rate_hz
        return (-(1.0 - self.start_azimuth_deg / 360.0) * period_ns, (frame_count + self.end_azimuth_deg / 360.0) * period_ns)

    def sequences(self, sensor: LidarModel, frame_count: int, turn: int) -> np.ndarray:
        """Global numbers of the firing sequences that start inside turn `turn` (-1 .. frame_count)."""
        period_ns = 1e9 / sensor.rate_hz
        start, end = self.span_ns(sensor, frame_count)
        lo = math.ceil(max(turn * period_ns, start) / SEQUENCE_PERIOD_NS)
        hi = math.ceil(min((turn + 1) * period_ns, end) / SEQUENCE_PERIOD_NS)
        return np.arange(lo, hi, dtype=np.int64)

    def first_sequence(self, sensor: LidarModel, frame_count: int) -> int:
        return math.ceil(self.span_ns(sensor, frame_count)[0] / SEQUENCE_PERIOD_NS)


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    """Run the ray caster's parallel loop on the calling thread only: a turn makes hundreds of small casts.

    Each parallel launch waits for the pool's threads to be scheduled: on a loaded 2-core
    machine that cost 1-8 ms per call, 50 times the work of a 24-ray cast. (Only numba's thread count is touched
    here; a `threads` argument of `rrtrack.kernels.raycast.cast_rays` would be the tidier home.)
    """
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


def _split(scene: SceneSnapshot) -> tuple[tuple[Primitives, np.ndarray, np.ndarray], tuple[Primitives, np.ndarray, np.ndarray]]:
    """The scene's still part (room, furniture) and moving part (people, props, moving objects).

    Each as (primitives, label, reflectivity) in that part's own primitive order.
    """
    prims = scene.primitives
    n_planes, n_boxes = prims.planes.shape[0], prims.boxes.shape[0]
    box_label = scene.label[n_planes : n_planes + n_boxes]
    box_refl = scene.reflectivity[n_planes : n_planes + n_boxes]
    still = box_label < MOVER_LABEL_BASE
    none = {"ellipsoids": np.zeros((0, 12)), "capsules": np.zeros((0, 7)), "groups": np.zeros((0, 4)),
            "group_ranges": np.zeros((0, 4), np.int64)}
    static = Primitives(planes=prims.planes, boxes=prims.boxes[still], **none)
    moving = Primitives(planes=np.zeros((0, 4)), boxes=prims.boxes[~still], ellipsoids=prims.ellipsoids,
                        capsules=prims.capsules, groups=prims.groups, group_ranges=prims.group_ranges)
    rest = slice(n_planes + n_boxes, None)
    return ((static, np.concatenate([scene.label[:n_planes], box_label[still]]),
             np.concatenate([scene.reflectivity[:n_planes], box_refl[still]])),
            (moving, np.concatenate([box_label[~still], scene.label[rest]]),
             np.concatenate([box_refl[~still], scene.reflectivity[rest]])))


def _moving_spheres(scene: SceneSnapshot) -> np.ndarray:
    """float64 (M, 4) bounding spheres (centre, radius) of the moving part, world frame."""
    prims = scene.primitives
    n_planes = prims.planes.shape[0]
    boxes = prims.boxes[scene.label[n_planes : n_planes + prims.boxes.shape[0]] >= MOVER_LABEL_BASE]
    box_spheres = np.column_stack([boxes[:, :3], np.linalg.norm(boxes[:, 12:15], axis=1)])
    return np.vstack([prims.groups, box_spheres])


def _azimuth_windows(start: np.ndarray, end: np.ndarray, *, margin_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre and half width (deg) of the azimuths each moving object covers between two instants.

    Spheres that hold the sensor's vertical axis cover every azimuth (half width 180).
    """
    def window(spheres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = np.hypot(spheres[:, 0], spheres[:, 1])
        centre = np.mod(np.degrees(np.arctan2(-spheres[:, 1], spheres[:, 0])), 360.0)
        half = np.where(d > spheres[:, 3], np.degrees(np.arcsin(np.minimum(spheres[:, 3] / np.maximum(d, 1e-9), 1.0))), 180.0)
        return centre, half

    c0, h0 = window(start)
    c1, h1 = window(end)
    gap = (c1 - c0 + 180.0) % 360.0 - 180.0  # the short way round from start to end
    lo, hi = np.minimum(-h0, gap - h1), np.maximum(h0, gap + h1)
    return np.mod(c0 + (lo + hi) / 2.0, 360.0), np.minimum((hi - lo) / 2.0 + margin_deg, 180.0)


def simulate_turn(scenario: Scenario, turn: int, *, capture: Capture = Capture()) -> TurnFirings:
    """Cast and measure every firing of one turn, the moving part of the scene posed once per packet.

    The room and furniture do not move: every firing of the turn is cast against them in one
    go. People, their props and moving objects are posed at each packet's middle and cast only
    for the packets whose azimuths they can cover during the turn (their bounding spheres at
    the turn's start and end, 1 degree to spare); the nearer hit wins.
    """
    sensor = scenario.sensor
    _check_sensor(sensor)
    seq = capture.sequences(sensor, scenario.frame_count, turn)
    first = capture.first_sequence(sensor, scenario.frame_count)
    t_ns = seq[:, None] * SEQUENCE_PERIOD_NS + np.arange(LASERS)[None, :] * FIRING_STEP_NS
    az = azimuth_deg(sensor, t_ns)
    el = _laser_elevations_rad(sensor)[None, :]
    a = np.deg2rad(az)
    dirs = np.stack([np.cos(el) * np.cos(a), -np.cos(el) * np.sin(a), np.sin(el) * np.ones_like(a)], axis=-1)
    rng_m = np.full(az.shape, np.inf)
    label = np.full(az.shape, LABEL_NONE, np.int32)
    refl = np.zeros(az.shape)
    cos = np.zeros(az.shape)
    offsets = laser_offsets_m(sensor)
    origins = [np.array([0.0, 0.0, sensor.height_m + offsets[j]]) for j in range(LASERS)]  # each laser's own
    max_range = sensor.max_range_m * 1.5
    clock = lambda ns: min(max(float(ns) * 1e-9, 0.0), scenario.duration_s)  # noqa: E731

    def cast_into(rows: np.ndarray, part: tuple[Primitives, np.ndarray, np.ndarray]) -> None:
        prims, part_label, part_refl = part
        for j in range(LASERS):
            hits = cast_rays(origins[j], np.ascontiguousarray(dirs[rows, j]), prims, max_range_m=max_range)
            nearer = hits.range_m < rng_m[rows, j]
            take, index = rows[nearer], hits.index[nearer]
            rng_m[take, j] = hits.range_m[nearer]
            label[take, j] = part_label[index]
            refl[take, j] = part_refl[index]
            cos[take, j] = hits.cos_incidence[nearer]

    begin, end = snapshot(scenario, clock(t_ns[0, 0])), snapshot(scenario, clock(t_ns[-1, -1]))
    centre, half = _azimuth_windows(_moving_spheres(begin), _moving_spheres(end), margin_deg=1.0)
    near = (np.abs((az[:, :, None] - centre + 180.0) % 360.0 - 180.0) <= half).any(axis=(1, 2))
    packet = (seq - first) // SEQUENCES_PER_PACKET
    with _one_thread():
        cast_into(np.arange(seq.size), _split(begin)[0])
        for p in np.unique(packet[near]):
            mid_ns = (first + (p + 0.5) * SEQUENCES_PER_PACKET) * SEQUENCE_PERIOD_NS
            cast_into(np.flatnonzero(packet == p), _split(snapshot(scenario, clock(mid_ns)))[1])
    # measure() works on (rows, columns) with columns the horizontal neighbours: lasers x sequences.
    returns = measure(sensor, IdealScan(rng_m.T, label.T, refl.T, cos.T), np.random.default_rng([scenario.seed, 2, turn + 1]))
    r = returns.range_m.T
    xyz = np.where(r[..., None] > 0, r[..., None] * dirs + np.stack([0 * offsets, 0 * offsets, offsets], axis=-1), 0.0)
    return TurnFirings(turn, seq, az, r, returns.intensity.T.astype(np.uint8), returns.label.T.copy(), xyz)


def encode(sensor: LidarModel, sequence: np.ndarray, range_m: np.ndarray, reflectivity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Data packets from whole packets' worth of firing sequences.

    Args:
        sensor: the VLP-16 (its rotation rate sets the azimuths).
        sequence: int64 (24 P,) consecutive global sequence numbers.
        range_m: float64 (24 P, 16) ranges, 0 for no return.
        reflectivity: uint8 (24 P, 16).

    Returns:
        The packets as a `PACKET` array (P,) and int64 (P,) time of each packet's first firing
        after the scenario's start, ns.
    """
    n = sequence.size // SEQUENCES_PER_PACKET
    if n * SEQUENCES_PER_PACKET != sequence.size:
        raise ValueError("encode takes whole packets (24 sequences each)")
    out = np.zeros(n, PACKET)
    seq = sequence.reshape(n, BLOCKS_PER_PACKET, SEQUENCES_PER_BLOCK)
    blocks = out["blocks"]
    blocks["flag"] = BLOCK_FLAG
    blocks["azimuth"] = np.round(azimuth_deg(sensor, seq[:, :, 0] * SEQUENCE_PERIOD_NS) * 100.0).astype(np.int64) % 36000
    distance = np.round(np.asarray(range_m) / RANGE_STEP_M)
    if distance.max(initial=0) > 65535:
        raise ValueError("a range beyond 131 m does not fit the packet's distance field")
    blocks["channels"]["distance"] = distance.astype(np.uint16).reshape(n, BLOCKS_PER_PACKET, 2 * LASERS)
    blocks["channels"]["reflectivity"] = np.asarray(reflectivity, np.uint8).reshape(n, BLOCKS_PER_PACKET, 2 * LASERS)
    first_ns = seq[:, 0, 0] * SEQUENCE_PERIOD_NS
    out["stamp_us"] = ((START_NS + first_ns) // 1000) % _HOUR_US
    out["return_mode"] = RETURN_STRONGEST
    out["product"] = PRODUCT_VLP16
    return out, first_ns


def position_packet(time_ns: int) -> bytes:
    """A 512-byte position packet without GPS: µs past the hour at byte 198, PPS absent (manual 9.4)."""
    raw = bytearray(POSITION_PACKET_BYTES)
    raw[198:202] = int(((START_NS + time_ns) // 1000) % _HOUR_US).to_bytes(4, "little")
    return bytes(raw)


def packets(scenario: Scenario, *, capture: Capture = Capture(), position: bool = True,
            turns: Callable[[TurnFirings], None] | None = None) -> Iterator[tuple[int, bytes, int]]:
    """The capture of a scenario: `(arrival stamp_ns, payload, UDP port)` in arrival order.

    Args:
        scenario: a VLP-16 scenario.
        capture: where the capture starts and ends (partial turns before sweep 0 and after the last).
        position: also send a position packet to port 8308 once a second.
        turns: called with each simulated turn (ground truth and tests use it).
    """
    sensor = scenario.sensor
    _check_sensor(sensor)
    carry_seq = np.zeros(0, np.int64)
    carry_r = np.zeros((0, LASERS))
    carry_i = np.zeros((0, LASERS), np.uint8)
    start_ns = capture.first_sequence(sensor, scenario.frame_count) * SEQUENCE_PERIOD_NS
    next_position_ns = -(-start_ns // 1_000_000_000) * 1_000_000_000  # the first whole second of the capture
    for turn in range(-1, scenario.frame_count + 1):
        if capture.sequences(sensor, scenario.frame_count, turn).size == 0:
            continue  # a capture that ends exactly at a sweep's end has no tail
        f = simulate_turn(scenario, turn, capture=capture)
        if turns is not None:
            turns(f)
        seq = np.concatenate([carry_seq, f.sequence])
        r = np.concatenate([carry_r, f.range_m])
        i = np.concatenate([carry_i, f.reflectivity])
        whole = seq.size // SEQUENCES_PER_PACKET * SEQUENCES_PER_PACKET
        raw, first_ns = encode(sensor, seq[:whole], r[:whole], i[:whole])
        carry_seq, carry_r, carry_i = seq[whole:], r[whole:], i[whole:]  # the rest goes into the next turn's packets
        arrival = START_NS + first_ns + PACKET_PERIOD_NS  # sent when its last block is complete
        for k in range(raw.size):
            while position and START_NS + next_position_ns <= arrival[k]:
                yield START_NS + next_position_ns, position_packet(next_position_ns), POSITION_PORT
                next_position_ns += 1_000_000_000
            yield int(arrival[k]), raw[k].tobytes(), DATA_PORT
    # the sequences of an unfinished last packet are never sent (the capture stops there)


@dataclass(frozen=True, slots=True)
class PacketSummary:
    """What `write_packets` wrote."""

    pcap_path: Path
    csv_path: Path | None
    turns: int  # whole turns (the sweeps); the partial ones at both ends are not counted
    data_packets: int
    position_packets: int
    points: int


def write_packets(scenario: Scenario, path: str | Path, *, csv_path: str | Path | None = None, truth: bool = True,
                  capture: Capture = Capture(), progress: Callable[[int, int], None] | None = None) -> PacketSummary:
    """Write a VLP-16 scenario as a pcap of its UDP packets, and its ground-truth CSV.

    The CSV is the cloud recording's (`rrtrack.sim.record.write_recording`), row for row: frame k
    is sweep k, stamped at its start, with `visible_points` counted in the cloud sweep. Files
    are written under a temporary name and renamed when complete.

    Args:
        scenario: a scenario with the vlp-16 sensor.
        path: the pcap file to write.
        csv_path: the CSV to write (default: `truth_csv_path(path)`).
        truth: write the CSV (the CLI skips it when the cloud recording writes the same one).
        capture: where the capture starts and ends around the sweeps.
        progress: called as progress(done, total) after each turn.
    """
    path = Path(path)
    csv_out = (Path(csv_path) if csv_path is not None else truth_csv_path(path)) if truth else None
    tmp_pcap = path.with_name(path.name + ".partial")
    tmp_csv = csv_out.with_name(csv_out.name + ".partial") if csv_out is not None else None
    counts = {"turns": 0, "whole": 0, "points": 0}
    total = scenario.frame_count

    def on_turn(f: TurnFirings) -> None:
        counts["turns"] += 1
        counts["whole"] += 0 <= f.turn < total
        counts["points"] += int(np.count_nonzero(f.range_m))
        if progress is not None:
            progress(min(counts["turns"], total), total)

    ports: list[int] = []

    def tally(stream: Iterator[tuple[int, bytes, int]]) -> Iterator[tuple[int, bytes, int]]:
        for item in stream:
            ports.append(item[2])
            yield item

    try:
        if tmp_csv is not None:
            with TruthCsvWriter(tmp_csv) as csv:
                for k in range(total):
                    csv.write(render_frame(scenario, k).truth)
        write_pcap(tmp_pcap, tally(packets(scenario, capture=capture, turns=on_turn)), port=DATA_PORT)
        os.replace(tmp_pcap, path)
        if tmp_csv is not None and csv_out is not None:
            os.replace(tmp_csv, csv_out)
    finally:
        for tmp in (tmp_pcap, tmp_csv):
            if tmp is not None and tmp.exists():
                tmp.unlink()
    return PacketSummary(path, csv_out, counts["whole"], ports.count(DATA_PORT), ports.count(POSITION_PORT), counts["points"])
