"""ruff, with pyproject.toml's [tool.ruff] rules, finds nothing in rrtrack, tests and benchmarks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _ruff(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ruff", *args], cwd=ROOT, input=stdin, capture_output=True, text=True,
                          timeout=120, check=False)


def test_ruff_check_is_clean() -> None:
    """`ruff check rrtrack tests benchmarks` exits 0; its findings are the failure message."""
    done = _ruff("check", "--no-cache", "rrtrack", "tests", "benchmarks")
    assert done.returncode == 0, f"ruff check rrtrack tests benchmarks:\n{done.stdout}{done.stderr}"


def test_ruff_uses_the_project_rules() -> None:
    """The clean check above means something: an unused import and a misplaced import block are reported."""
    source = "import sys\nimport numpy as np\nimport os\n\nprint(np.pi)\n"
    done = _ruff("check", "--no-cache", "--output-format", "concise", "--stdin-filename", "rrtrack/_lint_probe.py", "-",
                 stdin=source)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "F401" in done.stdout and "I001" in done.stdout, done.stdout
