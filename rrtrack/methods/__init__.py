"""The methods, side by side: each a small class on `methods.base.Method`, registered by name.

| name     | paper                                   | module               |
|----------|-----------------------------------------|----------------------|
| `voting` | Gómez, Aycard, Baber 2023               | `methods.voting`     |
| `svm`    | Yan, Duckett, Bellotto 2017 (online SVM) | `methods.svm`        |
| `hybrid` | the online SVM's adaptive clusters as ROIs for the voting classifiers and tracker (the voting paper's Table 3, third row) | `methods.hybrid` |

`make_method(name, config)` builds one; `process(frame) -> FrameResult` runs it on a frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rrtrack.errors import ConfigError
from rrtrack.methods.base import Method
from rrtrack.methods.hybrid import HybridMethod
from rrtrack.methods.svm import SvmMethod
from rrtrack.methods.voting import VotingMethod
from rrtrack.types import METHOD_NAMES

if TYPE_CHECKING:
    from rrtrack.config import Config

#: Every method by name, in the order the CLI lists them (`types.METHOD_NAMES`).
METHODS: dict[str, type[Method]] = {"voting": VotingMethod, "svm": SvmMethod, "hybrid": HybridMethod}
assert tuple(METHODS) == METHOD_NAMES, "types.Method and the registry list the same methods"


def make_method(name: str, config: Config | None = None, *, svm_model: str | Path | None = None) -> Method:
    """The method called `name`, configured.

    Args:
        name: "voting", "svm" or "hybrid".
        config: the resolved configuration (`rrtrack.config.load()`); the defaults when None.
        svm_model: svm only: a saved classifier (a run's `svm_model.npz`) to start from
            instead of the bundled seed.

    Raises:
        ConfigError: an unknown method, or `svm_model` given to another method.
    """
    if name not in METHODS:
        raise ConfigError("--method", f"unknown method {name!r}", "known: " + ", ".join(METHODS))
    if svm_model is not None and name != "svm":
        raise ConfigError("--svm-model", f"only used by --method svm, not {name}")
    if config is None:
        from rrtrack.config import Config

        config = Config()
    if name == "svm":
        return SvmMethod(config, model=svm_model)
    return METHODS[name](config)


__all__ = ["METHODS", "HybridMethod", "Method", "SvmMethod", "VotingMethod", "make_method"]
