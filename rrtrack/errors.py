"""One exception hierarchy whose messages say what went wrong, where and why.

Library code raises these and never prints or exits; `rrtrack.cli` turns them into one line on
stderr and exit code 1. Recoverable trouble (a truncated file whose first frames are fine) is a
`InputWarning` issued with `warnings.warn`, which the CLI prints as one `warning:` line.
"""

from __future__ import annotations

from pathlib import Path


class RrtrackError(Exception):
    """Base of every error rrtrack raises on purpose.

    Args:
        where: the file, folder or config key concerned.
        what: what is wrong, in a few words.
        why: optional explanation or hint on how to fix it.
    """

    def __init__(self, where: str | Path, what: str, why: str | None = None) -> None:
        self.where = str(where)
        self.what = what
        self.why = why
        super().__init__(self.where + ": " + what + (f" ({why})" if why else ""))

    def __reduce__(self):  # type: ignore[no-untyped-def]
        # Rebuilt from its three parts (errors cross from the decoding process to the CLI).
        return (type(self), (self.where, self.what, self.why))


class InputNotFoundError(RrtrackError):
    """The input path does not exist."""


class UnknownFormatError(RrtrackError):
    """No reader recognises the input."""


class EmptyInputError(RrtrackError):
    """The input exists but holds no frames."""


class CorruptInputError(RrtrackError):
    """The input is damaged beyond what can be recovered."""


class MalformedCloudError(RrtrackError):
    """A point cloud message contradicts itself (sizes, fields, types)."""


class TopicError(RrtrackError):
    """The topic asked for (or guessed) is missing, ambiguous or not a point cloud."""


class MissingDependencyError(RrtrackError):
    """An optional dependency needed for this input is not installed."""


class ConfigError(RrtrackError):
    """A configuration file or value is invalid."""


class OutputError(RrtrackError):
    """An output could not be made or written (no space, no permission, a folder that cannot be made).

    `where` is the file or folder, `what` says what failed and at which frame, `why` the system's reason.
    """


class InputWarning(UserWarning):
    """Recoverable trouble with an input: the run goes on with what could be read."""
