"""Commands start fast: `rrtrack --help`, `rrtrack info` and `rrtrack run` import only what they use.

Behaviour, not timings (`benchmarks/bench_startup.py` times them): each command runs in a fresh
interpreter, which then lists the modules it has imported. The parsers' choice lists are literal
copies (so that building them imports nothing); they are checked here against the real lists.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "case1_os1-32_0.7s.mcap"  # what write_recording writes

#: Never needed to show help or describe a recording of decoded clouds.
HEAVY = ("numba", "rerun", "sklearn", "matplotlib", "velodyne_decoder", "rosbags", "scipy", "dask", "distributed",
         "dpkt", "pandas")


def imported_after(code: str) -> set[str]:
    """Top-level packages imported in a fresh interpreter once `code` has run (its SystemExit ignored)."""
    script = textwrap.dedent("""
        import contextlib, io, json, sys
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            try:
        {code}
            except SystemExit:
                pass
        print(json.dumps(sorted({{name.split(".")[0] for name in sys.modules}})))
    """).format(code=textwrap.indent(textwrap.dedent(code).strip(), " " * 8))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    return set(json.loads(done.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["info", "--help"]])
def test_help_imports_only_argparse_and_constants(argv: list[str]) -> None:
    """Building every subcommand's parser needs no reader, no method and not even numpy."""
    modules = imported_after(f"from rrtrack.cli.main import build_parser\nbuild_parser().parse_args({argv!r})")
    assert not modules & {*HEAVY, "numpy", "mcap", "tqdm"}, sorted(modules & {*HEAVY, "numpy", "mcap", "tqdm"})


def test_info_on_an_mcap_imports_no_other_reader_and_no_method() -> None:
    """`rrtrack info` of a PointCloud2 MCAP: the MCAP reader, and neither rosbags, velodyne-decoder nor numba."""
    modules = imported_after(f"from rrtrack.cli.main import main\nassert main(['info', {str(SAMPLE)!r}]) == 0")
    assert "mcap" in modules  # the command did run
    assert not modules & set(HEAVY), sorted(modules & set(HEAVY))


@pytest.fixture(scope="module")
def run_modules(tmp_path_factory: pytest.TempPathFactory) -> set[str]:
    """What `rrtrack run --method voting --no-rrd --no-archive` has imported when its first frame reaches the method."""
    out = tmp_path_factory.mktemp("run")
    return imported_after(f"""
        from rrtrack import runner
        from rrtrack.cli.main import main

        class FirstFrame(Exception):
            pass

        frames_of = runner.frames_of

        def first_frame(*args, **kwargs):
            for _ in frames_of(*args, **kwargs):
                raise FirstFrame
            raise AssertionError("no frame")

        runner.frames_of = first_frame
        try:
            main(["run", {str(SAMPLE)!r}, "-o", {str(out)!r}, "--method", "voting", "--no-rrd", "--no-archive", "--quiet"])
        except FirstFrame:
            pass
        else:
            raise AssertionError("the run never reached its first frame")
    """)


def test_run_voting_without_records_imports_no_viewer_plots_cluster_or_packet_decoder(run_modules: set[str]) -> None:
    assert "numba" in run_modules  # the voting kernels: the run did get as far as its method
    unused = {"rerun", "matplotlib", "dask", "distributed", "velodyne_decoder", "dpkt", "rosbags"}
    assert not run_modules & unused, sorted(run_modules & unused)


def test_run_voting_imports_no_scikit_learn(run_modules: set[str]) -> None:
    assert "sklearn" not in run_modules


# ------------------------------------------------------------------ the literal lists are the real ones


def _subparsers() -> dict[str, object]:
    import argparse

    from rrtrack.cli.main import build_parser

    action = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _choices(command: str, option: str) -> list[str]:
    parser = _subparsers()[command]
    action = next(a for a in parser._actions if option in a.option_strings)  # type: ignore[attr-defined]
    return list(action.choices)


def test_the_parsers_choice_lists_are_the_real_ones() -> None:
    from rrtrack.cli import common
    from rrtrack.io import formats
    from rrtrack.io.velodyne import SENSORS
    from rrtrack.types import METHOD_NAMES

    assert common.METHODS == METHOD_NAMES
    assert sorted(common.FORMATS) == sorted(formats())
    assert common.VELODYNE_SENSORS == tuple(SENSORS)
    for command in ("run", "batch", "replay"):
        assert _choices(command, "--method") == list(METHOD_NAMES), command
    for command in ("run", "info"):
        assert _choices(command, "--format") == sorted(formats()), command
        assert _choices(command, "--sensor") == sorted(SENSORS), command


def test_the_sim_help_names_the_simulated_sensors() -> None:
    from rrtrack.sim.sensors import SENSORS

    parser = _subparsers()["sim"]
    action = next(a for a in parser._actions if "--sensor" in a.option_strings)  # type: ignore[attr-defined]
    assert set(SENSORS) == {"os1-32", "vlp-16"} and all(name in action.help for name in SENSORS)


@pytest.mark.parametrize("xdg", [None, "/some/cache"])
def test_the_demo_help_folder_is_the_demos(xdg: str | None, monkeypatch: pytest.MonkeyPatch) -> None:
    from rrtrack import demo
    from rrtrack.cli import demo_cmd

    if xdg is None:
        monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    else:
        monkeypatch.setenv("XDG_CACHE_HOME", xdg)
    assert demo_cmd.default_dir() == demo.default_dir()


def test_velodyne_constants_are_velodyne_decoders() -> None:
    """The packet sizes and --sensor models, written out so that the module imports without the decoder."""
    import velodyne_decoder as vd

    from rrtrack.io import velodyne

    assert (velodyne.PACKET_BYTES, velodyne.POSITION_PACKET_BYTES) == (vd.PACKET_SIZE, vd.TELEMETRY_PACKET_SIZE)
    models = {"vlp-16": vd.Model.VLP16, "puck-lite": vd.Model.VLP16, "puck-hi-res": vd.Model.PuckHiRes,
              "vlp-32a": vd.Model.VLP32A, "vlp-32b": vd.Model.VLP32B, "vlp-32c": vd.Model.VLP32C, "hdl-32e": vd.Model.HDL32E,
              "hdl-64e-s1": vd.Model.HDL64E_S1, "hdl-64e-s2": vd.Model.HDL64E_S2, "hdl-64e-s3": vd.Model.HDL64E_S3,
              "vls-128": vd.Model.VLS128}
    assert dict(velodyne.SENSORS) == models and list(velodyne.SENSORS) == list(models)
    assert "vlp-16" in velodyne.SENSORS and "VLP-16" not in velodyne.SENSORS
    assert velodyne.sensor_model("VLP_16") is vd.Model.VLP16


def test_the_registry_lists_every_reader_in_the_order_the_cli_always_did(tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    from rrtrack.cli.main import main
    from rrtrack.io.registry import description, formats

    assert all(description(name) == text for name, text in formats().items())
    with pytest.raises(KeyError):
        description("nope")
    (tmp_path / "notes.txt").write_text("x")
    assert main(["info", str(tmp_path / "notes.txt")]) == 1
    assert ("no reader recognises this file (known formats: velodyne-pcap, velodyne-mcap, arrays, mcap, ouster, pcd, "
            "rosbag; use --format to choose one)") in capsys.readouterr().err
