"""What `rrtrack batch INPUT...` names: recordings, each with a unique output name.

An INPUT is a recording (a file, or a folder a reader takes whole: a ROS 2 bag, a folder of
PCDs, a capture folder), a folder searched for recordings, a glob (`'day*/*.mcap'`, `**`
recursive), or a text file (`.txt`, `.list`) naming one INPUT per line (`#` comments; relative
paths are taken from the list's folder). Files in a searched folder count when their suffix is a
recording's (`RECORDING_SUFFIXES`): a junk `.mcap` is listed, and fails as a row of the batch
summary, rather than being skipped unseen.

Output names are the recordings' stems; when two share one, the parent folders' names are put in
front until they differ (`mon/sensor.mcap`, `tue/sensor.mcap` -> `mon_sensor`, `tue_sensor`).
The same inputs give the same names, in the same order, every time: a rerun finds its outputs.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass
from pathlib import Path

from rrtrack.errors import InputNotFoundError

#: Suffixes of the files a folder search takes as recordings.
RECORDING_SUFFIXES = (".mcap", ".bag", ".pcap", ".pcapng", ".osf", ".pcd", ".npy", ".bin")
#: Suffixes of text files that list INPUTs.
LIST_SUFFIXES = (".txt", ".list")
_GLOB_CHARS = set("*?[")


@dataclass(frozen=True, slots=True)
class Recording:
    """One recording of a batch: its absolute path and its output folder's name."""

    path: Path
    name: str


def find_recordings(inputs: list[str | Path]) -> list[Recording]:
    """The recordings the INPUT arguments name, each once, in a stable order, with unique names.

    Raises:
        InputNotFoundError: an INPUT (or a line of a list file) names nothing, or a glob or a
            folder search finds no recording.
    """
    paths: list[Path] = []
    for item in inputs:
        paths.extend(_expand(str(item), base=Path.cwd()))
    # Once each (a file named twice, or through a link), under the name it was given (a link's own).
    first: dict[Path, Path] = {}
    for p in paths:
        first.setdefault(p.resolve(), Path(os.path.abspath(p)))
    unique = list(first.values())
    return [Recording(p, n) for p, n in zip(unique, unique_names(unique))]


def unique_names(paths: list[Path]) -> list[str]:
    """Output folder names: stems, lengthened by parent folder names where two would clash."""
    depth = [0] * len(paths)

    def name(i: int) -> str:
        p = paths[i]
        parts = [p.stem if p.suffix.lower() in RECORDING_SUFFIXES or p.is_file() else p.name]
        parts[:0] = [a.name for a in p.parents][: depth[i]][::-1]
        return "_".join(x for x in parts if x) or "recording"

    while True:
        names = [name(i) for i in range(len(paths))]
        seen: dict[str, list[int]] = {}
        for i, n in enumerate(names):
            seen.setdefault(n, []).append(i)
        clashes = [idx for idx in seen.values() if len(idx) > 1]
        if not clashes:
            return names
        grew = False
        for idx in clashes:
            for i in idx:
                if depth[i] < len(paths[i].parents) - 1:
                    depth[i] += 1
                    grew = True
        if not grew:  # the same path twice cannot happen (deduplicated); numbered as a last resort
            for idx in clashes:
                for k, i in enumerate(idx[1:], start=2):
                    names[i] = f"{names[i]}_{k}"
            return names


def _expand(item: str, *, base: Path) -> list[Path]:
    if _GLOB_CHARS & set(item):
        pattern = item if os.path.isabs(item) else str(base / item)
        hits = sorted(Path(p) for p in glob.glob(pattern, recursive=True))
        found = [r for h in hits for r in (_search(h) if h.is_dir() and not _is_recording_folder(h) else [h])]
        if not found:
            raise InputNotFoundError(item, "the pattern matches no recording")
        return found
    path = Path(item) if os.path.isabs(item) else base / item
    if not path.exists():
        raise InputNotFoundError(item, "no such file or folder")
    if path.is_file() and path.suffix.lower() in LIST_SUFFIXES:
        return _read_list(path)
    if path.is_dir() and not _is_recording_folder(path):
        found = _search(path)
        if not found:
            raise InputNotFoundError(item, "the folder holds no recording",
                                     "recordings are " + ", ".join(RECORDING_SUFFIXES) + " files and bag / PCD folders")
        return found
    return [path]


def _read_list(path: Path) -> list[Path]:
    out: list[Path] = []
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        entry = line.split("#", 1)[0].strip()
        if not entry:
            continue
        try:
            out.extend(_expand(entry, base=path.parent))
        except InputNotFoundError as exc:
            raise InputNotFoundError(f"{path}:{number}", f"{entry!r}: {exc.what}", exc.why) from None
    if not out:
        raise InputNotFoundError(path, "the list names no recording")
    return out


def _search(folder: Path) -> list[Path]:
    """Recordings under a folder: recording folders whole, recording files by suffix."""
    found: list[Path] = []
    for entry in sorted(folder.iterdir()):
        if entry.name.startswith("."):
            continue
        if entry.is_dir():
            found.extend([entry] if _is_recording_folder(entry) else _search(entry))
        elif entry.suffix.lower() in RECORDING_SUFFIXES:
            found.append(entry)
    return found


def _is_recording_folder(path: Path) -> bool:
    """A folder one of the folder readers takes whole (a ROS 2 bag, PCD frames, a capture)."""
    from rrtrack.io.registry import detect

    return path.is_dir() and detect(path) is not None
