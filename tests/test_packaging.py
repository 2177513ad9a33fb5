"""The wheel built from this tree holds every module, the SVM seed and the `rrtrack` script, and works installed.

Every other test imports the source tree; this one builds the wheel the way `pip install .`
does, installs it into a throw-away virtual environment and runs it from outside the repo.
"""

from __future__ import annotations

import configparser
import os
import shutil
import site
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], *, cwd: Path, timeout_s: float = 120) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s, check=False)
    assert done.returncode == 0, f"{' '.join(cmd)} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """rrtrack's wheel, built offline by the [build-system] backend installed here (the dev extra's setuptools)."""
    src = tmp_path_factory.mktemp("src")
    # Build from a copy of what the build reads, so the build/ and *.egg-info it leaves behind
    # stay out of the work tree (and out of the way of a concurrent build).
    for name in ("pyproject.toml", "README.md", *(p.name for p in ROOT.glob("LICEN[CS]E*"))):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "rrtrack", src / "rrtrack", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q", str(src),
          "-w", str(dist)], cwd=src)
    (whl,) = dist.glob("rrtrack-*.whl")
    return whl


def test_wheel_holds_every_module_the_seed_and_the_script(wheel: Path) -> None:
    """Every rrtrack/**/*.py of the source tree, rrtrack/data/svm_seed.npz and the console script are in the wheel."""
    names = set(zipfile.ZipFile(wheel).namelist())
    modules = {p.relative_to(ROOT).as_posix() for p in (ROOT / "rrtrack").rglob("*.py") if "__pycache__" not in p.parts}
    assert len(modules) > 50, modules  # the source tree was found
    assert not modules - names, f"modules missing from the wheel: {sorted(modules - names)}"
    assert "rrtrack/data/svm_seed.npz" in names
    (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    parser = configparser.ConfigParser()
    parser.read_string(zipfile.ZipFile(wheel).read(entry_points).decode())
    assert dict(parser["console_scripts"]) == {"rrtrack": "rrtrack.cli.main:main"}


# Run in the installed environment: the package is imported from there, the CLI parser builds,
# and the online-SVM seed is read from the installed package data (found wherever SEED_PATH
# is defined, as the module holding it moves).
_PROBE = """
import pathlib, importlib, rrtrack, rrtrack.cli.main
root = pathlib.Path(rrtrack.__file__).parent
print(rrtrack.__file__)
for p in sorted(root.rglob("*.py")):
    if "\\nSEED_PATH = " in p.read_text():
        mod = importlib.import_module(".".join(("rrtrack",) + p.relative_to(root).with_suffix("").parts))
        x, y = mod.load_seed()
        print(mod.__name__, pathlib.Path(mod.SEED_PATH).resolve(), len(x), int(y.sum()))
"""


def test_installed_wheel_runs_outside_the_repo(wheel: Path, tmp_path: Path) -> None:
    """Installed with --no-deps --no-index into a fresh venv, `rrtrack --help` runs and rrtrack and its seed load from there."""
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    # The dependencies come from the environment running the tests, through a .pth of plain
    # paths: it puts them after the new venv's own site-packages and runs none of their .pth
    # files, so an editable rrtrack there is not picked up. (Not --system-site-packages: from
    # inside a venv that exposes the base interpreter's site-packages, not this venv's.) Written
    # after the install, or pip would see the rrtrack installed there (CI installs one) and
    # install nothing.
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", "--no-index", str(wheel)], cwd=tmp_path)
    purelib = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=tmp_path).stdout.strip())
    assert (purelib / "rrtrack" / "__init__.py").is_file(), sorted(p.name for p in purelib.iterdir())
    (purelib / "_rrtrack_test_deps.pth").write_text("".join(f"{p}\n" for p in site.getsitepackages()))
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    helped = _run([str(env_dir / "bin" / "rrtrack"), "--help"], cwd=outside)
    assert "usage: rrtrack" in helped.stdout and "run" in helped.stdout, helped.stdout
    init, *seeds = _run([str(py), "-c", _PROBE], cwd=outside).stdout.splitlines()
    assert Path(init).resolve().is_relative_to(env_dir.resolve()), init
    assert not Path(init).resolve().is_relative_to(ROOT), init
    assert seeds, "no module of the installed package defines SEED_PATH"
    for line in seeds:
        module, seed, n, positives = line.split()
        assert seed == str(Path(init).resolve().parent / "data" / "svm_seed.npz"), line
        assert int(n) > 0 and 0 < int(positives) < int(n), line
