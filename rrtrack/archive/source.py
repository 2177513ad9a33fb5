"""The recording an archive was made from: its content hash, and how a stages archive names it.

A stages archive (`rrtrack run --archive stages`) keeps every stage record but not the input
clouds; its `rrtrack.archive` metadata names the recording instead (`Source.metadata`): the path
as given and resolved, the content hash, and how it was read (reader, topic, sensor model), so
`rrtrack replay` re-opens it as the run did and joins the two (`Source.locate` finds it and
checks the hash). `content_hash` is also what `rrtrack batch` compares to skip unchanged inputs.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Any

from rrtrack.errors import CorruptInputError, InputNotFoundError

_CHUNK_BYTES = 1 << 20  # files are hashed 1 MiB at a time: never a whole recording in memory
_KEY = "source_"  # prefix of the source's keys in the archive metadata


def _update_with_file(h: Any, path: Path) -> None:
    with path.open("rb") as f:
        while chunk := f.read(_CHUNK_BYTES):
            h.update(chunk)


def content_hash(path: str | Path) -> str:
    """sha256 (hex) of a recording's content, streamed in 1 MiB chunks.

    A file: the sha256 of its bytes (what `sha256sum` prints). A folder (a ROS 2 bag, a folder of
    PCD or .npy files): the sha256 over every file below it, in sorted order of their relative
    POSIX names, each as its name's length (8 bytes, little-endian), the name (UTF-8), its size
    (8 bytes) and its bytes -- so a renamed, added, removed or changed file changes the hash, and
    the folder's own location does not.

    Raises:
        InputNotFoundError: no such file or folder.
    """
    path = Path(path)
    h = hashlib.sha256()
    if path.is_file():
        _update_with_file(h, path)
        return h.hexdigest()
    if not path.is_dir():
        raise InputNotFoundError(path, "no such file or folder")
    files = sorted((p.relative_to(path).as_posix(), p) for p in path.rglob("*") if p.is_file())
    for name, p in files:
        raw = name.encode("utf-8")
        h.update(len(raw).to_bytes(8, "little"))
        h.update(raw)
        h.update(p.stat().st_size.to_bytes(8, "little"))
        _update_with_file(h, p)
    return h.hexdigest()


@dataclasses.dataclass(frozen=True, slots=True)
class Source:
    """The recording a stages archive was made from, and how the run read it.

    Attributes:
        path: the input's path as the run was given it.
        abspath: the same, resolved to an absolute path when the run started.
        sha256: `content_hash` of the input when the run started.
        format: the reader that read it (`rrtrack.io` format name: the same reader again).
        topic: the topic the run was asked for ("" when it was left to the reader to pick).
        chosen_topic: the topic the reader read (checked on replay).
        sensor: the raw-packet sensor model the run was given ("" for none).
    """

    path: str
    abspath: str
    sha256: str
    format: str
    topic: str = ""
    chosen_topic: str = ""
    sensor: str = ""

    @classmethod
    def of(cls, path: str | Path, *, format: str, topic: str | None = None, chosen_topic: str | None = None,
           sensor: str | None = None, sha256: str | None = None) -> Source:
        """The source of a run over `path` (hashes its content now, unless its `sha256` is given).

        Raises:
            InputNotFoundError: no such file or folder (a live source has no content to name).
        """
        return cls(path=str(path), abspath=str(Path(path).resolve()), sha256=sha256 or content_hash(path), format=format,
                   topic=topic or "", chosen_topic=chosen_topic or "", sensor=sensor or "")

    def metadata(self) -> dict[str, str]:
        """The keys this source adds to the archive's `rrtrack.archive` metadata record."""
        return {_KEY + f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_metadata(cls, meta: dict[str, str]) -> Source | None:
        """The source an archive's metadata names, or None when it names none (a full archive)."""
        if not meta.get(_KEY + "sha256"):
            return None
        return cls(**{f.name: meta.get(_KEY + f.name, "") for f in dataclasses.fields(cls)})

    def locate(self, *, archive: str | Path, override: str | Path | None = None) -> Path:
        """Where the source is now, its content checked against the hash the archive holds.

        Looks at `override` when given (the source was moved), else at the absolute path the run
        resolved, then at the path as given (relative to the current folder).

        Raises:
            InputNotFoundError: the source is not there (the archive holds no input clouds).
            CorruptInputError: its content hash is not the one the archive names.
        """
        if override is not None:
            found = Path(override)
            if not found.exists():
                raise InputNotFoundError(found, "no such file or folder",
                                         f"--source must name the recording {archive} was made from")
        else:
            found = next((p for p in (Path(self.abspath), Path(self.path)) if p.exists()), None)  # type: ignore[assignment]
            if found is None:
                raise InputNotFoundError(archive, f"its source {self.abspath} is missing",
                                         "a stages archive holds no input clouds; give the recording's new place "
                                         "with --source PATH")
        digest = content_hash(found)
        if digest != self.sha256:
            raise CorruptInputError(found, f"content changed since the run that wrote {archive}: sha256 {digest[:12]}..., "
                                           f"the archive names {self.sha256[:12]}...",
                                    "the stage records join only the very recording they were made from")
        return found
