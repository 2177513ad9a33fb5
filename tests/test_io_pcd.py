"""Tests for rrtrack.io.pcd: PCD header/body parsing, LZF, the folder reader and write_pcd."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rrtrack.errors import CorruptInputError, EmptyInputError, MalformedCloudError, TopicError
from rrtrack.io import open_source, pcd
from rrtrack.io.pcd import (
    PcdReader,
    lzf_decompress,
    lzf_decompress_python,
    lzf_literal_stream,
    pcd_name,
    read_frame,
    read_header,
    stamp_from_name,
    write_pcd,
)
from rrtrack.types import Frame

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
LCAS = DATA / "lcas-single-frame" / "1464001237.774877000.pcd"
VLP16 = DATA / "nebula-velodyne-packet-bags" / "vlp16" / "1673400472138016708.pcd"
VLP32 = DATA / "nebula-velodyne-packet-bags" / "vlp32" / "1713492677464078412.pcd"
KINDS = ("ascii", "binary", "binary_compressed")


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real capture not present: {path}")
    return path


def _header(fields: str, sizes: str, types: str, counts: str, width: int, height: int, data: str) -> bytes:
    return (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {fields}\nSIZE {sizes}\nTYPE {types}\nCOUNT {counts}\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {width * height}\nDATA {data}\n"
    ).encode()


def _xyz_file(path: Path, n: int, *, data: str = "binary", seed: int = 0) -> np.ndarray:
    """A minimal x y z float32 binary PCD of n points; returns the points."""
    xyz = np.random.default_rng(seed).uniform(1.0, 10.0, (n, 3)).astype(np.float32)
    path.write_bytes(_header("x y z", "4 4 4", "F F F", "1 1 1", n, 1, data) + xyz.tobytes())
    return xyz


def _frame(rng: np.random.Generator, *, organized: bool, attributes: bool) -> tuple[Frame, np.ndarray]:
    """A frame to write, containing no-return points, and the mask of points that must survive."""
    if organized:
        rows, cols = 4, 16
        flat = np.sort(rng.choice(rows * cols, 40, replace=False))
        n = flat.size
        extra = {"shape": (rows, cols), "row": (flat // cols).astype(np.uint16), "col": (flat % cols).astype(np.uint16)}
    else:
        n = 200
        extra = {}
    xyz = rng.uniform(-20.0, 20.0, (n, 3)).astype(np.float32)
    keep = np.ones(n, bool)
    xyz[[3, 17], :] = np.nan  # NaN returns
    xyz[[5], 1] = np.inf
    keep[[3, 17, 5]] = False
    if not organized:  # explicit (0, 0, 0) no-returns; organized frames get them from empty pixels
        xyz[[0, 50, 199]] = 0.0
        keep[[0, 50, 199]] = False
    if attributes:
        extra["intensity"] = rng.uniform(0.0, 255.0, n).astype(np.float32)
        extra["ring"] = extra["row"] if organized else rng.integers(0, 16, n).astype(np.uint16)
        extra["point_time_s"] = rng.uniform(0.0, 0.1, n).astype(np.float32)
    frame = Frame(stamp_ns=1_700_000_000_123_456_789, frame_id="lidar", index=0, points_xyz=xyz, **extra)
    return frame, keep


@pytest.mark.parametrize("data", KINDS)
@pytest.mark.parametrize("organized", [False, True])
@pytest.mark.parametrize("attributes", [False, True])
def test_round_trip(tmp_path: Path, data: str, organized: bool, attributes: bool) -> None:
    """write_pcd then read_frame returns the valid points, attributes and pixels; no-returns are dropped."""
    rng = np.random.default_rng(7)
    frame, keep = _frame(rng, organized=organized, attributes=attributes)
    path = write_pcd(tmp_path / pcd_name(frame.stamp_ns), frame, data=data)
    back = read_frame(path, index=3)
    want = frame.select(keep)
    atol = 1e-5 if data == "ascii" else 0.0

    assert len(back) == int(keep.sum()) == len(frame) - (3 if organized else 6)
    assert back.index == 3
    assert back.stamp_ns == frame.stamp_ns
    assert back.frame_id == ""
    np.testing.assert_allclose(back.points_xyz, want.points_xyz, rtol=0, atol=atol)
    assert read_header(path).data == data
    if attributes:
        assert back.intensity is not None and back.ring is not None and back.point_time_s is not None
        np.testing.assert_allclose(back.intensity, want.intensity, rtol=0, atol=atol)
        np.testing.assert_array_equal(back.ring, want.ring)
        np.testing.assert_allclose(back.point_time_s, want.point_time_s, rtol=0, atol=1e-6)
    else:
        assert back.intensity is None and back.ring is None and back.point_time_s is None
    if organized:
        assert back.shape == (4, 16)
        assert read_header(path).height == 4 and read_header(path).points == 64
        np.testing.assert_array_equal(back.row, want.row)
        np.testing.assert_array_equal(back.col, want.col)
    else:
        assert back.shape is None and back.row is None and back.col is None
        assert read_header(path).height == 1 and read_header(path).points == 200


@pytest.mark.parametrize("data", KINDS)
def test_empty_frame_round_trip(tmp_path: Path, data: str) -> None:
    """A frame of zero points writes POINTS 0 and reads back as an empty frame with the same fields."""
    empty = Frame(stamp_ns=0, frame_id="", index=0, points_xyz=np.zeros((0, 3), np.float32),
                  intensity=np.zeros(0, np.float32))
    path = write_pcd(tmp_path / "empty.pcd", empty, data=data)
    assert read_header(path).points == 0
    back = read_frame(path)
    assert len(back) == 0 and back.fields == ("x", "y", "z", "intensity")


def test_compressed_written_without_python_lzf_reads_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Without python-lzf the writer emits a literal-only LZF stream and the pure-Python decoder reads it."""
    monkeypatch.setattr(pcd, "_lzf", None)
    frame, keep = _frame(np.random.default_rng(3), organized=False, attributes=True)
    path = write_pcd(tmp_path / "a.pcd", frame, data="binary_compressed")
    body = path.read_bytes()[read_header(path).body_offset :]
    compressed, uncompressed = (int(v) for v in np.frombuffer(body[:8], "<u4"))
    assert uncompressed == 200 * (12 + 4 + 2 + 4)  # x y z intensity ring time, field by field
    assert compressed == uncompressed + -(-uncompressed // 32)  # one control byte per 32 literals
    back = read_frame(path)
    np.testing.assert_array_equal(back.points_xyz, frame.points_xyz[keep])
    np.testing.assert_array_equal(back.ring, frame.ring[keep])


def test_compressed_with_python_lzf_is_smaller(tmp_path: Path) -> None:
    """With python-lzf installed a sparse organized frame (zero pixels) compresses to under half its binary size."""
    pytest.importorskip("lzf")
    rng = np.random.default_rng(4)
    flat = np.sort(rng.choice(16 * 128, 200, replace=False))
    frame = Frame(
        stamp_ns=0, frame_id="", index=0, points_xyz=rng.uniform(1, 9, (200, 3)).astype(np.float32),
        shape=(16, 128), row=(flat // 128).astype(np.uint16), col=(flat % 128).astype(np.uint16),
    )
    binary = write_pcd(tmp_path / "b.pcd", frame, data="binary").stat().st_size
    compressed = write_pcd(tmp_path / "c.pcd", frame, data="binary_compressed").stat().st_size
    assert compressed < 0.5 * binary
    assert len(read_frame(tmp_path / "c.pcd")) == 200


def test_lzf_fallback_matches_python_lzf() -> None:
    """The pure-Python LZF decoder gives byte-identical output to lzf.decompress on random and repetitive data."""
    lzf = pytest.importorskip("lzf")
    rng = np.random.default_rng(11)
    blocks = [
        rng.integers(0, 4, 50_000, dtype=np.uint8).tobytes(),  # many short matches
        np.repeat(rng.integers(0, 256, 300, dtype=np.uint8), 97).tobytes(),  # long runs (length byte used)
        (b"abc" * 5000) + rng.bytes(3000),  # overlapping back-references, then literals
        rng.uniform(-30, 30, (5000, 3)).astype(np.float32).tobytes(),  # random floats: barely compressible
    ]
    packed_sizes = []
    for raw in blocks:
        packed = lzf.compress(raw, 2 * len(raw))  # the default max size gives None for incompressible data
        assert packed is not None
        packed_sizes.append(len(packed) / len(raw))
        assert lzf_decompress_python(packed, len(raw)) == lzf.decompress(packed, len(raw)) == raw
    assert max(packed_sizes[:3]) < 0.7  # back-references were really exercised


def test_lzf_fallback_hand_stream() -> None:
    """A hand-built stream: literal 'ab', overlapping back-reference of 6, and a long reference of 7 + 3 + 2."""
    stream = bytes([0x01]) + b"ab" + bytes([0x80, 0x01]) + bytes([0xE0, 0x03, 0x07])
    # 0x80: length 4 + 2 = 6, distance 1 + 1 = 2 -> "ababab"; 0xE0 0x03: length 7 + 3 + 2 = 12, distance 8.
    out = lzf_decompress_python(stream, 20)
    assert out == b"abababab" + b"abababababab"
    assert lzf_decompress(stream, 20) == out


def test_lzf_literal_stream_round_trips() -> None:
    """The literal-only encoder's output (33 bytes per 32, plus a short tail run) decodes to the input."""
    raw = np.random.default_rng(5).bytes(32 * 10 + 7)
    stream = lzf_literal_stream(raw)
    assert len(stream) == 10 * 33 + 8
    assert lzf_decompress_python(stream, len(raw)) == raw
    assert lzf_literal_stream(b"") == b""


@pytest.mark.parametrize(
    ("stream", "size", "why"),
    [
        (bytes([0x05]) + b"abc", 6, "past the end"),
        (bytes([0x00]) + b"a" + bytes([0x20, 0x05]), 4, "before the start"),
        (bytes([0x01]) + b"ab", 5, "unpacks to 2 bytes, expected 5"),
        (bytes([0x03]) + b"abcd", 2, "exceed 2 bytes"),
    ],
)
def test_lzf_fallback_rejects_corrupt(stream: bytes, size: int, why: str) -> None:
    """Corrupt LZF streams raise CorruptInputError saying why, rather than returning garbage."""
    with pytest.raises(CorruptInputError, match=why):
        lzf_decompress_python(stream, size)


@pytest.mark.parametrize("layout", ["pcl", "with_padding"])
def test_padding_fields_in_every_kind(tmp_path: Path, layout: str) -> None:
    """`_` padding fields (L-CAS layout) are skipped in binary, ascii and both compressed layouts alike."""
    rng = np.random.default_rng(2)
    n = 50
    record = np.dtype({"names": ["x", "y", "z", "intensity", "ring"], "formats": ["<f4"] * 4 + ["<u2"],
                       "offsets": [0, 4, 8, 16, 20], "itemsize": 32})
    points = np.zeros(n, record)
    for c in "xyz":
        points[c] = rng.uniform(-5, 5, n)
    points["intensity"] = rng.integers(0, 119, n)
    points["ring"] = rng.integers(0, 16, n)
    raw = bytearray(points.tobytes())
    raw_array = np.frombuffer(raw, np.uint8).reshape(n, 32)
    raw_array[:, 12:16] = 0xAB  # padding bytes hold junk, as PCL's do
    head = ("x y z _ intensity ring _", "4 4 4 1 4 2 1", "F F F U F U U", "1 1 1 4 1 1 10")
    (tmp_path / "bin.pcd").write_bytes(_header(*head, n, 1, "binary") + bytes(raw))

    widths = [4, 4, 4, 4, 4, 2, 10]
    starts = np.cumsum([0] + widths[:-1])
    kept = [i for i in range(7) if layout == "with_padding" or i not in (3, 6)]
    columns = b"".join(raw_array[:, starts[i] : starts[i] + widths[i]].tobytes() for i in kept)
    block = lzf_literal_stream(columns)
    sizes = np.array([len(block), len(columns)], "<u4").tobytes()
    (tmp_path / "lzf.pcd").write_bytes(_header(*head, n, 1, "binary_compressed") + sizes + block)

    lines = [
        f"{p['x']:.9g} {p['y']:.9g} {p['z']:.9g} 0 0 0 0 {p['intensity']:.9g} {p['ring']} " + " ".join(["0"] * 10)
        for p in points
    ]
    (tmp_path / "txt.pcd").write_bytes(_header(*head, n, 1, "ascii") + ("\n".join(lines) + "\n").encode())

    frames = [read_frame(tmp_path / name) for name in ("bin.pcd", "lzf.pcd", "txt.pcd")]
    want_xyz = np.stack([points[c] for c in "xyz"], axis=1)
    for frame in frames:
        assert frame.fields == ("x", "y", "z", "intensity", "ring")
        np.testing.assert_array_equal(frame.points_xyz, want_xyz)
        np.testing.assert_array_equal(frame.intensity, points["intensity"])
        np.testing.assert_array_equal(frame.ring, points["ring"])


def test_ascii_integers_written_as_floats(tmp_path: Path) -> None:
    """An ascii body printing an integer field as '7.0' is still read (parsed as float, then rounded)."""
    body = b"1 2 3 7.0\n4 5 6 12.0\n"
    (tmp_path / "a.pcd").write_bytes(_header("x y z ring", "4 4 4 2", "F F F U", "1 1 1 1", 2, 1, "ascii") + body)
    frame = read_frame(tmp_path / "a.pcd")
    np.testing.assert_array_equal(frame.points_xyz, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(frame.ring, [7, 12])


def test_old_header_defaults(tmp_path: Path) -> None:
    """A v.6-style header with 'VERSION .7', no COUNT, no HEIGHT and no VIEWPOINT reads as unorganized."""
    text = b"VERSION .6\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n"
    (tmp_path / "old.pcd").write_bytes(text)
    header = read_header(tmp_path / "old.pcd")
    assert (header.version, header.counts, header.height, header.msgtype) == ("0.6", (1, 1, 1), 1, "PCD ascii v0.6")
    assert len(read_frame(tmp_path / "old.pcd")) == 2


@pytest.mark.parametrize(
    ("name", "stamp_ns"),
    [
        ("1464001237.774877000.pcd", 1_464_001_237_774_877_000),
        ("1464001237.5.pcd", 1_464_001_237_500_000_000),
        ("1673400472138016708.pcd", 1_673_400_472_138_016_708),
        ("1673400472138016.pcd", 1_673_400_472_138_016_000),
        ("1673400472138.pcd", 1_673_400_472_138_000_000),
        ("1673400472.pcd", 1_673_400_472_000_000_000),
        ("000042.pcd", None),
        ("scan_0001.pcd", None),
        ("1464001237.7748770001.pcd", None),
    ],
)
def test_stamp_from_name(name: str, stamp_ns: int | None) -> None:
    """File names that are stamps give ns since the epoch; frame counters and other names give None."""
    assert stamp_from_name(name) == stamp_ns


@pytest.mark.real_data
def test_lcas_frame() -> None:
    """The L-CAS PCL frame (padding fields `_`) decodes to its published point count, ranges and rings."""
    path = _need(LCAS)
    header = read_header(path)
    assert header.points == 26_669 and header.point_step == 32
    frame = read_frame(path)
    assert len(frame) == 26_669  # measured: no NaN or (0, 0, 0) point in this frame, so all survive
    assert frame.stamp_ns == 1_464_001_237_774_877_000
    assert frame.fields == ("x", "y", "z", "intensity", "ring")
    assert (frame.intensity.min(), frame.intensity.max()) == (0.0, 118.0)
    np.testing.assert_array_equal(np.unique(frame.ring), np.arange(16))
    np.testing.assert_allclose(frame.points_xyz.min(axis=0), [-29.61, -30.17, -1.0], atol=0.01)
    np.testing.assert_allclose(frame.points_xyz.max(axis=0), [46.71, 13.86, 7.76], atol=0.01)
    assert frame.shape is None


@pytest.mark.real_data
def test_lcas_frame_as_pcl_compressed(tmp_path: Path) -> None:
    """The L-CAS points re-packed the way PCL writes binary_compressed (pads left out) decode identically."""
    path = _need(LCAS)
    header = read_header(path)
    raw = path.read_bytes()
    records = np.frombuffer(raw, np.uint8, header.points * 32, header.body_offset).reshape(-1, 32)
    spans = [(0, 4), (4, 8), (8, 12), (16, 20), (20, 22)]  # x y z intensity ring; pads at 12..16, 22..32
    columns = b"".join(records[:, a:b].tobytes() for a, b in spans)
    block = pcd.lzf_compress(columns)
    head = raw[: header.body_offset].replace(b"DATA binary", b"DATA binary_compressed")
    out = tmp_path / LCAS.name
    out.write_bytes(head + np.array([len(block), len(columns)], "<u4").tobytes() + block)
    a, b = read_frame(path), read_frame(out)
    assert len(b) == 26_669
    np.testing.assert_array_equal(a.points_xyz, b.points_xyz)
    np.testing.assert_array_equal(a.intensity, b.intensity)
    np.testing.assert_array_equal(a.ring, b.ring)


@pytest.mark.real_data
def test_lcas_info_reads_header_only() -> None:
    """info() on the L-CAS file names the file, kind and version, and lists the fields without padding."""
    info = PcdReader(_need(LCAS)).info()
    assert info.format == "pcd"
    assert info.topic == LCAS.name
    assert [(t.name, t.msgtype, t.count, t.is_cloud) for t in info.topics] == [(LCAS.name, "PCD binary v0.7", 1, True)]
    assert "fields: x y z intensity ring (2 padding field(s) '_' skipped)" in info.notes
    assert "stamps from file names" in info.notes


@pytest.mark.real_data
def test_nebula_vlp16_reference() -> None:
    """nebula's VLP-16 reference PCD: 14,831 points, ring from `channel` (15 of 16 lasers), time from `time_stamp`."""
    frame = read_frame(_need(VLP16))
    assert len(frame) == 14_831
    assert frame.stamp_ns == 1_673_400_472_138_016_708
    np.testing.assert_array_equal(np.unique(frame.ring), np.arange(1, 16))
    assert frame.point_time_s is not None and 0.0 <= frame.point_time_s.min() < frame.point_time_s.max() < 0.1
    assert (frame.intensity.min(), frame.intensity.max()) == (0.0, 119.0)
    ranges_m = np.linalg.norm(frame.points_xyz, axis=1)
    assert 0.49 <= ranges_m.min() and ranges_m.max() <= 14.7  # the README's 0.5-14.6 m


@pytest.mark.real_data
def test_nebula_vlp32_reference() -> None:
    """nebula's VLP-32C reference PCD holds x y z only: 26,216 points and no intensity or ring."""
    frame = read_frame(_need(VLP32))
    assert len(frame) == 26_216
    assert frame.fields == ("x", "y", "z")
    assert frame.stamp_ns == 1_713_492_677_464_078_412


def test_folder_of_stamped_files(tmp_path: Path) -> None:
    """A folder of stamp-named PCDs is picked by open_source and read in stamp order, one frame per file."""
    stamps = [1_464_001_237_774_877_000, 1_464_001_237_874_877_000, 1_464_001_238_001_000_000]
    sizes = [5, 7, 9]
    for stamp, n in zip(stamps[::-1], sizes[::-1]):  # written out of order
        _xyz_file(tmp_path / pcd_name(stamp), n, seed=n)
    (tmp_path / "notes.txt").write_text("not a cloud")
    reader = open_source(tmp_path)
    assert isinstance(reader, PcdReader)
    info = reader.info()
    assert (info.topic, info.topics[0].count, info.topics[0].msgtype) == (tmp_path.name, 3, "PCD binary v0.7")
    frames = list(reader)
    assert [f.index for f in frames] == [0, 1, 2]
    assert [f.stamp_ns for f in frames] == stamps
    assert [len(f) for f in frames] == sizes


def test_folder_without_stamps(tmp_path: Path) -> None:
    """Unstamped names are read in natural order (2 before 10) and stamped 100 ms apart, with a note."""
    for name, n in (("scan_10.pcd", 10), ("scan_2.pcd", 2), ("scan_1.pcd", 1)):
        _xyz_file(tmp_path / name, n)
    reader = PcdReader(tmp_path)
    frames = list(reader.frames())
    assert [len(f) for f in frames] == [1, 2, 10]
    assert [f.stamp_ns for f in frames] == [0, 100_000_000, 200_000_000]
    assert any(note.startswith("stamps assumed") for note in reader.info().notes)


def test_sniff(tmp_path: Path) -> None:
    """sniff accepts a .pcd file or a folder holding .pcd files, nothing else."""
    (tmp_path / "clouds").mkdir()
    _xyz_file(tmp_path / "clouds" / "a.PCD", 3)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "a.txt").write_text("x")
    (tmp_path / "nested").mkdir()
    (tmp_path / "nested" / "inner").mkdir()
    _xyz_file(tmp_path / "nested" / "inner" / "b.pcd", 3)
    assert PcdReader.sniff(tmp_path / "clouds") and PcdReader.sniff(tmp_path / "clouds" / "a.PCD")
    assert not PcdReader.sniff(tmp_path / "other")
    assert not PcdReader.sniff(tmp_path / "other" / "a.txt")
    assert not PcdReader.sniff(tmp_path / "nested")


def test_broken_file_in_folder_names_it(tmp_path: Path) -> None:
    """Frames before a broken file are yielded; the broken one raises with its own file name."""
    _xyz_file(tmp_path / "scan_1.pcd", 4)
    _xyz_file(tmp_path / "scan_2.pcd", 4)
    broken = tmp_path / "scan_2.pcd"
    broken.write_bytes(broken.read_bytes()[:-10])
    frames = PcdReader(tmp_path).frames()
    assert len(next(frames)) == 4
    match = r"scan_2\.pcd: binary body holds 38 bytes but POINTS 4 x point size 12 = 48"
    with pytest.raises(MalformedCloudError, match=match):
        next(frames)


def test_info_does_not_decode_points(tmp_path: Path) -> None:
    """info() reads only the header, so a truncated body is reported by frames(), not info()."""
    _xyz_file(tmp_path / "a.pcd", 10)
    (tmp_path / "a.pcd").write_bytes((tmp_path / "a.pcd").read_bytes()[:-50])
    reader = PcdReader(tmp_path / "a.pcd")
    assert reader.info().topics[0].count == 1
    with pytest.raises(MalformedCloudError, match="holds 70 bytes but POINTS 10"):
        list(reader)


def test_missing_header_key(tmp_path: Path) -> None:
    """A header without POINTS is rejected, naming the file and the missing key."""
    text = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n"
    (tmp_path / "nopoints.pcd").write_bytes(text)
    with pytest.raises(MalformedCloudError, match=r"nopoints\.pcd: PCD header has no POINTS line"):
        read_frame(tmp_path / "nopoints.pcd")


def test_not_a_pcd(tmp_path: Path) -> None:
    """A binary file named .pcd (e.g. a Kodak Photo CD) is rejected as not ASCII header text."""
    (tmp_path / "photo.pcd").write_bytes(bytes(range(128, 256)) * 8)
    with pytest.raises(MalformedCloudError, match="header line 1 is not ASCII text"):
        read_header(tmp_path / "photo.pcd")


def test_unknown_data_kind(tmp_path: Path) -> None:
    """DATA other than ascii/binary/binary_compressed is rejected, quoting the kind."""
    (tmp_path / "a.pcd").write_bytes(_header("x y z", "4 4 4", "F F F", "1 1 1", 1, 1, "binary_lz4") + bytes(12))
    with pytest.raises(MalformedCloudError, match="unknown DATA kind 'binary_lz4'"):
        read_frame(tmp_path / "a.pcd")


@pytest.mark.parametrize(
    ("head", "match"),
    [
        (("x y z", "4 4", "F F F", "1 1 1", 2, 1), "SIZE has 2 entries but FIELDS has 3"),
        (("x y z", "4 4 4", "F F Q", "1 1 1", 2, 1), "field 'z' has unknown TYPE 'Q'"),
        (("x y z", "4 4 2", "F F F", "1 1 1", 2, 1), "field 'z' has TYPE F with SIZE 2"),
        (("x y z", "4 4 4", "F F F", "1 1 0", 2, 1), "field 'z' has COUNT 0"),
        (("x y i", "4 4 4", "F F F", "1 1 1", 2, 1), "cloud has no z field"),
    ],
)
def test_inconsistent_field_table(tmp_path: Path, head: tuple, match: str) -> None:
    """Field tables that contradict themselves or lack x/y/z are rejected with the reason."""
    (tmp_path / "a.pcd").write_bytes(_header(*head, "binary") + bytes(24))
    with pytest.raises(MalformedCloudError, match=match):
        read_frame(tmp_path / "a.pcd")


def test_points_disagree_with_width_height(tmp_path: Path) -> None:
    """POINTS must equal WIDTH x HEIGHT."""
    text = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 4\nHEIGHT 2\nPOINTS 7\nDATA binary\n" + bytes(84)
    (tmp_path / "a.pcd").write_bytes(text)
    with pytest.raises(MalformedCloudError, match="WIDTH 4 x HEIGHT 2 = 8 but POINTS is 7"):
        read_frame(tmp_path / "a.pcd")


def test_truncated_binary_body(tmp_path: Path) -> None:
    """A binary body shorter than POINTS x point size says how many bytes there are and were expected."""
    _xyz_file(tmp_path / "a.pcd", 10)
    (tmp_path / "a.pcd").write_bytes((tmp_path / "a.pcd").read_bytes()[:-1])
    match = r"a\.pcd: binary body holds 119 bytes but POINTS 10 x point size 12 = 120"
    with pytest.raises(MalformedCloudError, match=match):
        read_frame(tmp_path / "a.pcd")


def test_truncated_ascii_body(tmp_path: Path) -> None:
    """An ascii body with a missing line, or a short line, is rejected."""
    head = _header("x y z", "4 4 4", "F F F", "1 1 1", 3, 1, "ascii")
    (tmp_path / "short.pcd").write_bytes(head + b"1 2 3\n4 5 6\n")
    (tmp_path / "ragged.pcd").write_bytes(head + b"1 2 3\n4 5\n7 8 9\n")
    with pytest.raises(MalformedCloudError, match="ascii body holds 2 points but POINTS is 3"):
        read_frame(tmp_path / "short.pcd")
    with pytest.raises(MalformedCloudError, match="ascii body"):
        read_frame(tmp_path / "ragged.pcd")


def test_truncated_compressed_block(tmp_path: Path) -> None:
    """A binary_compressed block cut short, or with no size header, is rejected with both sizes."""
    frame, _ = _frame(np.random.default_rng(1), organized=False, attributes=False)
    path = write_pcd(tmp_path / "a.pcd", frame, data="binary_compressed")
    raw = path.read_bytes()
    header = read_header(path)
    compressed = int(np.frombuffer(raw, "<u4", 1, header.body_offset)[0])
    path.write_bytes(raw[:-100])
    match = f"compressed block holds {compressed - 100} bytes but its header says {compressed}"
    with pytest.raises(MalformedCloudError, match=match):
        read_frame(path)
    path.write_bytes(raw[: header.body_offset + 5])
    with pytest.raises(MalformedCloudError, match="holds 5 bytes, less than its 8-byte size header"):
        read_frame(path)


def test_corrupt_compressed_block(tmp_path: Path) -> None:
    """A compressed block whose sizes are right but whose LZF stream is garbage raises CorruptInputError."""
    head = _header("x y z", "4 4 4", "F F F", "1 1 1", 4, 1, "binary_compressed")
    block = bytes([0xFF]) * 20  # back-references before the start of the output
    (tmp_path / "a.pcd").write_bytes(head + np.array([20, 48], "<u4").tobytes() + block)
    with pytest.raises(CorruptInputError, match=r"a\.pcd: LZF block"):
        read_frame(tmp_path / "a.pcd")


def test_compressed_size_disagrees_with_fields(tmp_path: Path) -> None:
    """An uncompressed size that fits neither field layout is rejected before decompressing."""
    head = _header("x y z", "4 4 4", "F F F", "1 1 1", 4, 1, "binary_compressed")
    (tmp_path / "a.pcd").write_bytes(head + np.array([4, 40], "<u4").tobytes() + bytes(4))
    with pytest.raises(MalformedCloudError, match="unpacks to 40 bytes but POINTS 4 x 12 bytes of fields = 48"):
        read_frame(tmp_path / "a.pcd")


def test_folder_without_pcd_files(tmp_path: Path) -> None:
    """Forcing the pcd format on a folder with no .pcd file raises EmptyInputError."""
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(EmptyInputError, match="folder holds no .pcd file"):
        open_source(tmp_path, format="pcd").info()


def test_wrong_topic(tmp_path: Path) -> None:
    """Asking for a topic other than the file's own name raises TopicError listing the one there is."""
    _xyz_file(tmp_path / "a.pcd", 3)
    with pytest.raises(TopicError, match=r"topic '/points' is not in the recording.*a\.pcd"):
        list(PcdReader(tmp_path / "a.pcd", topic="/points"))


def test_write_rejects_unknown_kind(tmp_path: Path) -> None:
    """write_pcd refuses a data kind PCD does not have."""
    frame, _ = _frame(np.random.default_rng(0), organized=False, attributes=False)
    with pytest.raises(ValueError, match="got 'binary_lz4'"):
        write_pcd(tmp_path / "a.pcd", frame, data="binary_lz4")  # type: ignore[arg-type]
