"""The shape issue 11 gave the tree stays: small method and sink modules, typed results, sinks that never guess."""

from __future__ import annotations

import dataclasses
import re
import typing
from pathlib import Path

import rrtrack.types as types

ROOT = Path(__file__).resolve().parents[1] / "rrtrack"


def test_no_method_or_sink_module_is_over_500_lines() -> None:
    """Each method and each sink view is its own small module."""
    big = {str(p.relative_to(ROOT)): n for folder in ("methods", "sinks") for p in (ROOT / folder).rglob("*.py")
           if (n := len(p.read_text().splitlines())) > 500}
    assert not big, big


def test_frame_result_fields_are_typed() -> None:
    """No field of FrameResult or its records is an untyped `object`."""
    for cls in (types.FrameResult, types.VotingRecords, types.SvmRecords):
        hints = typing.get_type_hints(cls, vars(types) | _stage_names())
        for f in dataclasses.fields(cls):
            assert hints[f.name] is not object and "object" not in str(hints[f.name]), (cls.__name__, f.name)


def _stage_names() -> dict[str, type]:
    from rrtrack.stages.classify import Votes
    from rrtrack.stages.clustering import Clusters
    from rrtrack.stages.roi import Rois
    from rrtrack.stages.segments import Objects
    from rrtrack.stages.svm import SvmDecisions
    from rrtrack.stages.voxels import Voxels
    from rrtrack.tracking.experts import LearnerStep
    from rrtrack.tracking.tracker import Association
    from rrtrack.tracking.ukf import ClusterAssociation

    return {c.__name__: c for c in (Votes, Clusters, Rois, Objects, SvmDecisions, Voxels, LearnerStep, Association,
                                    ClusterAssociation)}


def test_sinks_never_guess_the_method() -> None:
    """No sink inspects a record by hasattr or by its type's name: they dispatch on the records' kind."""
    for p in (ROOT / "sinks").rglob("*.py"):
        text = p.read_text()
        assert "hasattr(" not in text and "type(objects).__name__" not in text, p


def test_library_code_never_imports_the_cli() -> None:
    """The run loop is the library's: no module outside rrtrack/cli imports rrtrack.cli."""
    for p in ROOT.rglob("*.py"):
        if "cli" in p.relative_to(ROOT).parts:
            continue
        assert not re.search(r"^\s*(from|import) rrtrack\.cli", p.read_text(), re.MULTILINE), p
