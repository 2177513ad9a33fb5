"""Configuration: the stages' parameter sections assembled into one `Config`, TOML in and out.

Each section is a frozen `*Params` dataclass defined beside the stage it configures (the
`[floor]` section is `rrtrack.stages.floor.FloorParams`, and so on); this module only assembles
them, reads and writes TOML, and checks what it reads: unknown keys and values of the wrong type
are refused. Every parameter is a field with its unit in the name. Starting values come from
the papers and their published reference code (external repositories:
`baberjunaid/LiDAR_Tracking_3D` for the voting method, `LCAS/online_learning` for the online
SVM), adjusted where measured; the comments beside the fields say which.
`rrtrack run --config FILE.toml` overrides any subset; the resolved config is written next to
the outputs so a run can be repeated exactly.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

from rrtrack.errors import ConfigError
from rrtrack.methods.svm import OnlineParams
from rrtrack.sensors import SensorParams
from rrtrack.stages.background import BackgroundParams
from rrtrack.stages.classify import NormalsParams, ShadeParams, ShapeParams
from rrtrack.stages.clustering import ClusteringParams
from rrtrack.stages.floor import FloorParams
from rrtrack.stages.roi import RoiParams
from rrtrack.stages.segments import SegmentParams
from rrtrack.stages.svm import SvmParams
from rrtrack.stages.voxels import VoxelParams
from rrtrack.tracking.evidence import TrackingParams
from rrtrack.tracking.experts import ExpertParams, LearnerParams
from rrtrack.tracking.ukf import UkfParams


@dataclass(frozen=True, slots=True)
class Config:
    """The whole pipeline configuration."""

    sensor: SensorParams = field(default_factory=SensorParams)
    floor: FloorParams = field(default_factory=FloorParams)
    background: BackgroundParams = field(default_factory=BackgroundParams)
    roi: RoiParams = field(default_factory=RoiParams)
    voxels: VoxelParams = field(default_factory=VoxelParams)
    segments: SegmentParams = field(default_factory=SegmentParams)
    shape: ShapeParams = field(default_factory=ShapeParams)
    normals: NormalsParams = field(default_factory=NormalsParams)
    shade: ShadeParams = field(default_factory=ShadeParams)
    tracking: TrackingParams = field(default_factory=TrackingParams)
    # The online-SVM method (--method svm; its clustering also feeds --method hybrid).
    clustering: ClusteringParams = field(default_factory=ClusteringParams)
    svm: SvmParams = field(default_factory=SvmParams)
    ukf: UkfParams = field(default_factory=UkfParams)
    experts: ExpertParams = field(default_factory=ExpertParams)
    learning: LearnerParams = field(default_factory=LearnerParams)
    online: OnlineParams = field(default_factory=OnlineParams)


def _coerce(section: str, name: str, kind: Any, value: Any) -> Any:
    args = get_args(kind)
    if type(None) in args:  # X | None
        inner = [a for a in args if a is not type(None)]
        return _coerce(section, name, inner[0], value)
    if get_origin(kind) is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{section}.{name}", f"expected a list, got {value!r}")
        return tuple(_coerce(section, name, args[0], v) for v in value)
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{section}.{name}", f"expected true/false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{section}.{name}", f"expected an integer, got {value!r}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{section}.{name}", f"expected a number, got {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{section}.{name}", f"expected a string, got {value!r}")
        return value
    raise ConfigError(f"{section}.{name}", f"unsupported type {kind}")


def _merge(obj: Any, table: dict[str, Any], section: str) -> Any:
    hints = get_type_hints(type(obj))
    known = {f.name for f in fields(obj)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(section or "config", f"unknown key(s) {', '.join(unknown)}", "known: " + ", ".join(sorted(known)))
    changes = {}
    for key, value in table.items():
        where = f"{section}.{key}" if section else key
        current = getattr(obj, key)
        if is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(where, "expected a table")
            changes[key] = _merge(current, value, where)
        else:
            changes[key] = _coerce(section or "config", key, hints[key], value)
    return replace(obj, **changes)


def load(path: str | Path | None = None, *, overrides: dict[str, Any] | None = None) -> Config:
    """Defaults, updated by the TOML file at `path` (if any), then by `overrides`.

    Raises:
        ConfigError: unreadable TOML, unknown keys or values of the wrong type.
    """
    cfg = Config()
    if path is not None:
        p = Path(path)
        try:
            table = tomllib.loads(p.read_text())
        except FileNotFoundError as exc:
            raise ConfigError(p, "config file not found") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(p, "not valid TOML", str(exc)) from exc
        try:
            cfg = _merge(cfg, table, "")
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc.where}", exc.what, exc.why) from exc
    if overrides:
        cfg = _merge(cfg, overrides, "")
    return cfg


def to_dict(cfg: Any) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def dumps(cfg: Config) -> str:
    """The config as TOML (every field, so the file documents the run completely)."""
    lines = ["# rrtrack resolved configuration (units in the names)"]

    def emit(table: dict[str, Any], prefix: str) -> None:
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        if scalars:
            lines.append(f"\n[{prefix}]")
            for k, v in scalars.items():
                # TOML has no null: an unset optional field is written as a comment.
                lines.append(f"# {k} = (not set)" if v is None else f"{k} = {_toml_value(v)}")
        for k, v in table.items():
            if isinstance(v, dict):
                emit(v, f"{prefix}.{k}")

    for name, table in to_dict(cfg).items():
        emit(table, name)
    return "\n".join(lines) + "\n"


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise TypeError(f"cannot write {v!r} as TOML")
