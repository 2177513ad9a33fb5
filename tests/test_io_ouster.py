"""Ouster pcap/OSF reading: real captures, metadata discovery, destaggering and error paths.

Tests needing ouster-sdk take the `sdk` fixture (skipped where it is not installed); the
metadata-discovery and error tests need only the standard library and run everywhere.
"""

from __future__ import annotations

import shutil
import struct
import warnings
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from rrtrack.errors import CorruptInputError, EmptyInputError, InputWarning, MissingDependencyError, TopicError
from rrtrack.io import open_source
from rrtrack.io.ouster import FRAME_ID, OusterReader, find_metadata

from conftest import shared_data

CAPTURES = "ouster-sdk-test-captures"
OS1_32 = "OS-1-32-G_v2.1.1_1024x10"
OS0_32 = "OS-0-32-U1_v2.2.0_1024x10"
OS2_32 = "OS-2-32-U0_v2.0.0_1024x10"
OS1_128_JSON = "OS-1-128_v2.3.0_1024x10"
OS1_128 = "OS-1-128_v2.3.0_1024x10_lb_n3"
OSF_10 = "osf_fw_3.2_10scans"

# Valid (RANGE > 0) points per scan, measured with this reader on ouster-sdk 1.0.1 and equal to
# a direct count of `scan.field("RANGE") > 0` through ouster-sdk.
LB_N3_COUNTS = [107_647, 107_357, 107_532]
OSF_10_COUNTS = [6_156, 6_145, 6_180, 6_173, 6_186, 6_151, 6_079, 6_097, 6_085, 6_104]


def _has_sdk() -> bool:
    try:
        import ouster.sdk  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture
def sdk() -> ModuleType:
    """ouster.sdk, or a clean skip where the optional extra is not installed."""
    return pytest.importorskip("ouster.sdk")


def _capture(name: str) -> Path:
    return shared_data(CAPTURES, name)


def _copy(names: list[str], into: Path) -> list[Path]:
    out = []
    for name in names:
        target = into / name
        shutil.copyfile(_capture(name), target)  # copyfile: the shared files are read-only
        out.append(target)
    return out


# --- no ouster-sdk needed --------------------------------------------------------------------


def test_sniff_by_suffix_only(tmp_path: Path) -> None:
    """`.pcap`/`.osf` files (any case) are claimed by suffix; json, bags and folders are not."""
    for name in ("a.pcap", "b.osf", "c.PCAP"):
        (tmp_path / name).write_bytes(b"x")
        assert OusterReader.sniff(tmp_path / name), name
    for name in ("a.json", "b.bag", "c.pcapng"):
        (tmp_path / name).write_bytes(b"x")
        assert not OusterReader.sniff(tmp_path / name), name
    (tmp_path / "d.pcap").mkdir()
    assert not OusterReader.sniff(tmp_path / "d.pcap")


def test_open_source_picks_ouster_reader_without_sdk(tmp_path: Path) -> None:
    """open_source hands a .osf and a .pcap to OusterReader even when ouster-sdk is absent."""
    for name in ("x.osf", "y.pcap"):
        (tmp_path / name).write_bytes(b"not decoded by sniff")
        reader = open_source(tmp_path / name)
        assert type(reader) is OusterReader
        assert reader.format_name == "ouster"


def test_find_metadata_prefers_same_stem(tmp_path: Path) -> None:
    """`<stem>.json` wins over a shorter prefix json in the same folder."""
    pcap = tmp_path / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap"
    for name in (pcap.name, "OS-1-128_v2.3.0_1024x10.json", "OS-1-128_v2.3.0_1024x10_lb_n3.json"):
        (tmp_path / name).write_text("{}")
    assert find_metadata(pcap) == tmp_path / "OS-1-128_v2.3.0_1024x10_lb_n3.json"


def test_find_metadata_longest_prefix(tmp_path: Path) -> None:
    """Without a same-stem json the longest stem that prefixes the pcap's stem is chosen."""
    pcap = tmp_path / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap"
    pcap.write_bytes(b"x")
    for name in ("OS-1-128.json", "OS-1-128_v2.3.0_1024x10.json", "OS-1-128_v2.3.0_2048x10.json", "other.json"):
        (tmp_path / name).write_text("{}")
    assert find_metadata(pcap) == tmp_path / "OS-1-128_v2.3.0_1024x10.json"
    (tmp_path / "OS-1-128_v2.3.0_1024x10.json").unlink()
    assert find_metadata(pcap) == tmp_path / "OS-1-128.json"


def test_find_metadata_ignores_other_folders(tmp_path: Path) -> None:
    """A matching json in a sub-folder does not count: none beside the pcap is an error."""
    pcap = tmp_path / "scan.pcap"
    pcap.write_bytes(b"x")
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "scan.json").write_text("{}")
    with pytest.raises(CorruptInputError, match=r"scan\.pcap: no Ouster metadata \.json beside this pcap"):
        find_metadata(pcap)


@pytest.mark.real_data
def test_pcap_without_json_is_a_clear_error(tmp_path: Path) -> None:
    """A real pcap copied alone raises CorruptInputError naming it and the json to put beside it."""
    (pcap,) = _copy([f"{OS1_32}.pcap"], tmp_path)
    reader = open_source(pcap)
    pattern = rf"{OS1_32}\.pcap: no Ouster metadata \.json beside this pcap.*put that json beside it, named {OS1_32}\.json"
    with pytest.raises(CorruptInputError, match=pattern):
        reader.info()
    with pytest.raises(CorruptInputError, match=pattern):
        reader.frames()


@pytest.mark.real_data
def test_corrupt_json_is_a_clear_error(tmp_path: Path) -> None:
    """Metadata that is not JSON raises one line naming the json, with line and column."""
    (pcap,) = _copy([f"{OS1_32}.pcap"], tmp_path)
    pcap.with_suffix(".json").write_text('{"beam_intrinsics": {,}')
    with pytest.raises(CorruptInputError, match=rf"{OS1_32}\.json: metadata is not valid JSON \(line 1, column 22") as err:
        list(open_source(pcap).frames())
    assert "\n" not in str(err.value)


@pytest.mark.real_data
def test_non_ouster_json_is_a_clear_error(tmp_path: Path) -> None:
    """Valid JSON without any Ouster metadata key is rejected, naming the json and its keys."""
    (pcap,) = _copy([f"{OS1_32}.pcap"], tmp_path)
    pcap.with_suffix(".json").write_text('{"hello": 1, "world": [2]}')
    with pytest.raises(CorruptInputError, match=rf"{OS1_32}\.json: JSON is not Ouster sensor metadata \(top level: hello, world\)"):
        open_source(pcap).info()


@pytest.mark.skipif(_has_sdk(), reason="ouster-sdk is installed here; this checks the venv without it")
def test_missing_sdk_raises_missing_dependency(tmp_path: Path) -> None:
    """Without ouster-sdk, info() and frames() raise MissingDependencyError with the install hint."""
    (tmp_path / "x.osf").write_bytes(b"osf")
    (tmp_path / "y.pcap").write_bytes(b"pcap")
    (tmp_path / "y.json").write_text('{"beam_intrinsics": {}, "lidar_data_format": {}}')
    for name in ("x.osf", "y.pcap"):
        reader = open_source(tmp_path / name)
        for call in (reader.info, reader.frames):
            with pytest.raises(MissingDependencyError, match=r"reading Ouster pcap/OSF needs ouster-sdk") as err:
                call()
            assert err.value.why == "pip install --no-deps 'ouster-sdk>=1.0'"
            assert err.value.where == str(tmp_path / name)


# --- with ouster-sdk -------------------------------------------------------------------------


@pytest.mark.real_data
def test_os1_32_pcap_frame(sdk: ModuleType) -> None:
    """OS1-32 pcap+json: one organized 32x1024 frame of 27,310 points in the README's bounds."""
    reader = open_source(_capture(f"{OS1_32}.pcap"))
    assert type(reader) is OusterReader
    frames = list(reader.frames())
    assert len(frames) == 1
    f = frames[0]
    assert (f.index, f.frame_id, f.shape, len(f)) == (0, FRAME_ID, (32, 1024), 27_310)
    np.testing.assert_allclose(f.points_xyz.min(axis=0), [-204.1, -100.3, -5.1], atol=0.1)
    np.testing.assert_allclose(f.points_xyz.max(axis=0), [117.6, 154.4, 12.1], atol=0.1)
    assert f.row is not None and f.col is not None and f.ring is not None
    assert int(f.row.max()) == 31 and int(f.col.max()) == 1023
    np.testing.assert_array_equal(f.ring, f.row)
    flat = f.row.astype(np.int64) * 1024 + f.col
    assert np.all(np.diff(flat) > 0), "points are in row-major order of the image, each pixel once"
    assert f.fields == ("x", "y", "z", "intensity", "ring", "point_time_s", "row", "col")
    assert f.stamp_ns == 3_577_133_606_620
    # 1024 columns at 10 Hz: the last column is 1023/1024 of 0.1 s after the first.
    assert float(f.point_time_s.min()) == 0.0
    assert float(f.point_time_s.max()) == pytest.approx(0.0999103, abs=2e-6)


@pytest.mark.real_data
def test_os1_32_matches_sdk_destaggered_fields(sdk: ModuleType) -> None:
    """xyz, intensity (SIGNAL) and time equal ouster-sdk's own destaggered images at row/col."""
    from ouster.sdk import core

    pcap, meta = _capture(f"{OS1_32}.pcap"), _capture(f"{OS1_32}.json")
    f = next(iter(open_source(pcap)))
    src = sdk.open_source(str(pcap), meta=[str(meta)], sensor_idx=0)
    info = src.sensor_info[0]
    scan = next(iter(src)).valid_frames()[0]
    xyz = core.destagger(info, core.XYZLut(info)(scan.field("RANGE")))
    signal = core.destagger(info, scan.field("SIGNAL"))
    stamps = core.destagger(info, np.ascontiguousarray(np.broadcast_to(scan.timestamp, (32, 1024))))
    src.close()
    np.testing.assert_allclose(f.points_xyz, xyz[f.row, f.col].astype(np.float32))
    np.testing.assert_array_equal(f.intensity, signal[f.row, f.col].astype(np.float32))
    expected_s = (stamps[f.row, f.col].astype(np.int64) - f.stamp_ns) * 1e-9
    np.testing.assert_allclose(f.point_time_s, expected_s, atol=1e-7)


@pytest.mark.real_data
def test_destaggered_column_is_one_azimuth(sdk: ModuleType) -> None:
    """Points beyond 5 m in one destaggered column lie within 0.2 deg of one azimuth."""
    f = next(iter(open_source(_capture(f"{OS1_128}.pcap"))))
    assert f.col is not None
    far = np.hypot(f.points_xyz[:, 0], f.points_xyz[:, 1]) > 5.0
    azimuth_deg = np.degrees(np.arctan2(f.points_xyz[far, 1], f.points_xyz[far, 0]))
    col = f.col[far].astype(np.int64)
    order = np.argsort(col, kind="stable")
    col, azimuth_deg = col[order], azimuth_deg[order]
    starts = np.flatnonzero(np.r_[True, np.diff(col) > 0])
    reference = np.repeat(azimuth_deg[starts], np.diff(np.r_[starts, col.size]))
    deviation = np.abs((azimuth_deg - reference + 180.0) % 360.0 - 180.0)
    # Staggered columns would spread ~8 deg (pixel shifts up to 24 of 1024 columns).
    assert float(deviation.max()) < 0.2


@pytest.mark.real_data
@pytest.mark.parametrize(
    ("name", "counts", "shape"),
    [
        (f"{OS0_32}.pcap", [21_631], (32, 1024)),
        (f"{OS2_32}.pcap", [28_541], (32, 1024)),
        (f"{OS1_128}.pcap", LB_N3_COUNTS, (128, 1024)),
        (f"{OS1_128}.osf", LB_N3_COUNTS, (128, 1024)),
        (f"{OSF_10}.osf", OSF_10_COUNTS, (8, 2048)),
    ],
)
def test_capture_frame_counts(sdk: ModuleType, name: str, counts: list[int], shape: tuple[int, int]) -> None:
    """Each capture yields its measured number of scans and valid points, with stamps increasing."""
    frames = list(open_source(_capture(name)).frames())
    assert [len(f) for f in frames] == counts
    assert [f.index for f in frames] == list(range(len(counts)))
    assert {f.shape for f in frames} == {shape}
    stamps = [f.stamp_ns for f in frames]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    for f in frames:
        assert f.row is not None and f.col is not None
        assert int(f.row.max()) < shape[0] and int(f.col.max()) < shape[1]
        assert f.intensity is not None and f.intensity.dtype == np.float32


@pytest.mark.real_data
def test_lb_n3_pcap_pairs_with_prefix_json_and_equals_osf(sdk: ModuleType) -> None:
    """The lb_n3 pcap finds the json by prefix and decodes to the same frames as its OSF twin."""
    pcap = _capture(f"{OS1_128}.pcap")
    assert find_metadata(pcap) == _capture(f"{OS1_128_JSON}.json")
    from_pcap = list(open_source(pcap).frames())
    from_osf = list(open_source(_capture(f"{OS1_128}.osf")).frames())
    assert [f.stamp_ns for f in from_pcap] == [991_587_364_520, 991_687_315_250, 991_787_323_080]
    assert len(from_pcap) == len(from_osf) == 3
    for a, b in zip(from_pcap, from_osf):
        assert a.stamp_ns == b.stamp_ns
        np.testing.assert_array_equal(a.points_xyz, b.points_xyz)
        np.testing.assert_array_equal(a.col, b.col)
        # REFLECTIVITY is the intensity here (the low-bandwidth profile has no SIGNAL).
        np.testing.assert_array_equal(a.intensity, b.intensity)


@pytest.mark.real_data
def test_info_topics_and_notes(sdk: ModuleType) -> None:
    """info() names one sensor topic with msgtype, scan count and notes on fields and intensity."""
    info = open_source(_capture(f"{OS1_128}.pcap")).info()
    assert info.format == "ouster"
    assert len(info.topics) == 1
    topic = info.topics[0]
    assert (topic.name, topic.msgtype, topic.count, topic.is_cloud) == (
        "OS-1-128_122201000998",
        "ouster LidarScan 1024x128 RNG15_RFL8_NIR8",
        3,
        True,
    )
    assert info.topic == topic.name
    notes = "\n".join(info.notes)
    assert "firmware v2.3.0, mode 1024x10" in notes
    assert "fields FLAGS, NEAR_IR, RANGE, REFLECTIVITY" in notes
    assert "intensity = REFLECTIVITY" in notes
    assert f"metadata: {_capture(f'{OS1_128_JSON}.json')}" in notes
    assert "dual-return" not in notes

    osf = open_source(_capture(f"{OSF_10}.osf")).info()
    assert [(t.name, t.msgtype, t.count) for t in osf.topics] == [
        ("OS-0-8_122321000098", "ouster LidarScan 2048x8 RNG19_RFL8_SIG16_NIR16", 10)
    ]
    assert any("TIME_FROM_PTP_1588" in n for n in osf.notes)


@pytest.mark.real_data
def test_dual_return_reads_first_return_and_says_so(sdk: ModuleType) -> None:
    """The OS0-32 dual-return capture is read from RANGE only, with SIGNAL intensity, and noted."""
    reader = open_source(_capture(f"{OS0_32}.pcap"))
    notes = "\n".join(reader.info().notes)
    assert "dual-return profile, first return (RANGE) only" in notes
    assert "intensity = SIGNAL" in notes
    src = sdk.open_source(str(_capture(f"{OS0_32}.pcap")), meta=[str(_capture(f"{OS0_32}.json"))], sensor_idx=0)
    scan = next(iter(src)).valid_frames()[0]
    first, second = int((scan.field("RANGE") > 0).sum()), int((scan.field("RANGE2") > 0).sum())
    src.close()
    assert len(next(iter(reader))) == first == 21_631 != second


@pytest.mark.real_data
def test_full_read_issues_no_warning(sdk: ModuleType) -> None:
    """Reading complete captures raises no warning (no deprecated SDK call such as valid_scans)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in (f"{OS1_128}.pcap", f"{OSF_10}.osf"):
            reader = open_source(_capture(name))
            reader.info()
            assert sum(1 for _ in reader.frames()) > 0


@pytest.mark.real_data
def test_truncated_pcap_keeps_partial_scan_and_warns(sdk: ModuleType, tmp_path: Path) -> None:
    """A pcap cut mid-scan yields the full scan, the half scan, and one InputWarning."""
    src = _capture(f"{OS1_128}.pcap").read_bytes()
    pcap = tmp_path / f"{OS1_128}.pcap"
    pcap.write_bytes(src[: len(src) // 2 + 37])
    shutil.copyfile(_capture(f"{OS1_128_JSON}.json"), tmp_path / f"{OS1_128_JSON}.json")
    with pytest.warns(InputWarning, match=r"1 of 2 scans miss columns"):
        frames = list(open_source(pcap).frames())
    assert [len(f) for f in frames] == [107_647, 52_477]
    assert frames[1].col is not None and int(frames[1].col.max()) <= 1023


def _drop_pcap_records(src: Path, dst: Path, *, first: int) -> None:
    """Copy a classic little-endian pcap without its first `first` packet records."""
    data = src.read_bytes()
    assert data[:4] == b"\xd4\xc3\xb2\xa1", "classic little-endian pcap expected"
    out, offset, k = bytearray(data[:24]), 24, 0
    while offset < len(data):
        (incl_len,) = struct.unpack_from("<I", data, offset + 8)
        end = offset + 16 + incl_len
        if k >= first:
            out += data[offset:end]
        offset, k = end, k + 1
    dst.write_bytes(bytes(out))


@pytest.mark.real_data
def test_scan_missing_its_first_packets_is_stamped_at_first_measured_column(sdk: ModuleType, tmp_path: Path) -> None:
    """Without the first 8 packets (128 columns) the stamp is column 128's and times start at 0."""
    full = next(iter(open_source(_capture(f"{OS1_32}.pcap"))))
    pcap = tmp_path / f"{OS1_32}.pcap"
    _drop_pcap_records(_capture(f"{OS1_32}.pcap"), pcap, first=8)
    shutil.copyfile(_capture(f"{OS1_32}.json"), pcap.with_suffix(".json"))
    with pytest.warns(InputWarning, match=r"1 of 1 scans miss columns"):
        (cut,) = list(open_source(pcap).frames())
    assert cut.stamp_ns == 3_577_146_097_930
    # 128 columns of 1024 at 10 Hz later than the full scan's stamp (97.6 us per column).
    assert (cut.stamp_ns - full.stamp_ns) * 1e-9 == pytest.approx(128 * 0.1 / 1024, rel=1e-3)
    assert float(cut.point_time_s.min()) == 0.0
    assert full.point_time_s is not None
    later = full.point_time_s >= (cut.stamp_ns - full.stamp_ns) * 1e-9 - 1e-6
    assert len(cut) == int(later.sum()) == 23_955


@pytest.mark.real_data
def test_json_of_another_sensor_gives_empty_input(sdk: ModuleType, tmp_path: Path) -> None:
    """An OS1-32 pcap paired with the OS1-128 json decodes nothing: EmptyInputError names the json."""
    (pcap,) = _copy([f"{OS1_32}.pcap"], tmp_path)
    shutil.copyfile(_capture(f"{OS1_128_JSON}.json"), pcap.with_suffix(".json"))
    with pytest.raises(EmptyInputError, match=rf"no lidar scans decoded.*may not match the metadata .*{OS1_32}\.json"):
        list(open_source(pcap).frames())


@pytest.mark.real_data
def test_sdk_rejects_incomplete_metadata(sdk: ModuleType, tmp_path: Path) -> None:
    """Ouster-looking JSON missing required fields is rejected with ouster-sdk's first issues."""
    (pcap,) = _copy([f"{OS1_32}.pcap"], tmp_path)
    pcap.with_suffix(".json").write_text('{"beam_intrinsics": {}}')
    with pytest.raises(CorruptInputError, match=r"\.json: ouster-sdk rejects the metadata: .*Missing") as err:
        open_source(pcap).info()
    assert "\n" not in str(err.value)


@pytest.mark.real_data
def test_unknown_topic_is_a_topic_error(sdk: ModuleType) -> None:
    """Asking for a sensor that is not in the file raises TopicError listing the one that is."""
    reader = open_source(_capture(f"{OSF_10}.osf"), topic="OS-1-64_1")
    with pytest.raises(TopicError, match=r"'OS-1-64_1' is not in the recording.*OS-0-8_122321000098"):
        reader.frames()
    named = open_source(_capture(f"{OSF_10}.osf"), topic="OS-0-8_122321000098")
    assert sum(1 for _ in named.frames()) == 10


def test_garbage_osf_is_corrupt(sdk: ModuleType, tmp_path: Path) -> None:
    """A file with an .osf suffix but no OSF header raises CorruptInputError naming it."""
    path = tmp_path / "bad.osf"
    path.write_bytes(b"garbage" * 100)
    with pytest.raises(CorruptInputError, match=r"bad\.osf: ouster-sdk cannot open it: OSF header verification has failed"):
        open_source(path).info()


@pytest.mark.real_data
def test_run_on_osf_does_not_hang_in_a_forked_decoder(sdk: ModuleType, tmp_path: Path) -> None:
    """`rrtrack run x.osf` finishes (ouster-sdk's open OSF reader deadlocked a forked decoder): 3 frames."""
    import subprocess
    import sys

    osf = _capture(OS1_128 + ".osf")
    code = ("from pathlib import Path; from rrtrack.runner import run; "
            f"print(run({str(osf)!r}, Path({str(tmp_path / 'out')!r}), quiet=True)['frames'])")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "3"
    assert not OusterReader.fork_safe
