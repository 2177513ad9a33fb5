"""The `rrtrack` command: subcommands, and the one place errors become exit codes.

Each subcommand lives in its own module under `rrtrack.cli` exposing
`add_parser(subparsers) -> argparse.ArgumentParser` and `run(args) -> int`.
Exit codes (the CLI contract): 0 ok; 1 bad input or configuration (one line on stderr); 2 usage error.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import warnings
from collections.abc import Sequence
from typing import Any

from rrtrack import __version__
from rrtrack.errors import InputWarning, RrtrackError

# Subcommand modules, in the order `rrtrack --help` lists them.
COMMANDS = ("info", "run", "batch", "replay", "send")
_OPTIONAL_COMMANDS = ("sim", "eval", "demo")


def _modules() -> list[object]:
    mods = [importlib.import_module(f"rrtrack.cli.{name}_cmd") for name in COMMANDS]
    for name in _OPTIONAL_COMMANDS:  # commands whose modules land in their own issues
        try:
            mods.append(importlib.import_module(f"rrtrack.cli.{name}_cmd"))
        except ModuleNotFoundError as exc:
            if exc.name != f"rrtrack.cli.{name}_cmd":
                raise
    return mods


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rrtrack",
        description="Detect, classify and track people in 3D LiDAR scans; every stage on the record.",
    )
    parser.add_argument("--version", action="version", version=f"rrtrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in _modules():
        sub_parser = module.add_parser(sub)  # type: ignore[attr-defined]
        sub_parser.set_defaults(_run=module.run)  # type: ignore[attr-defined]
    return parser


def _show_warning(message: warnings.WarningMessage | Warning | str, category: type[Warning], *args: object, **kwargs: object) -> None:
    print(f"warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    previous = _stop_on_sigterm()
    try:
        return _run(args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _stop_on_sigterm() -> Any:
    """SIGTERM ends a command as Ctrl-C does (outputs closed, servers stopped); returns the old handler."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, stop)


def _run(args: argparse.Namespace) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("always", InputWarning)
        warnings.showwarning = _show_warning  # type: ignore[assignment]
        try:
            return int(args._run(args) or 0)
        except RrtrackError as exc:
            print(f"rrtrack {args.command}: error: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print(f"rrtrack {args.command}: interrupted", file=sys.stderr)
            return 130
        except BrokenPipeError:  # `rrtrack info x | head`
            return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
