"""Options that several ``idenet`` commands share, defined once (typer only, so ``--help`` imports no more)."""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Annotated

import typer

#: The label cache that ``idenet label --out cache/labels`` writes and the training commands read by default.
DEFAULT_CACHE = Path("cache/labels")

#: ``--data`` of the commands that read the label cache.
CacheOption = Annotated[
    Path,
    typer.Option(
        "--data", help="Label cache written by `idenet label` (DIR/<scenario>/<recording>.npz), not the dataset root."
    ),
]


def check_writable(path: Path, option: str, suffixes: Sequence[str], *, make_folder: bool = False) -> None:
    """Fail before any work when ``path`` cannot be an output: wrong suffix, a folder, a missing folder
    (unless the command makes it, ``make_folder``: then the nearest existing folder must be writable)."""
    if path.is_dir():
        raise ValueError(f"{option} {path}: is a folder, not a file")
    if path.suffix.lower() not in suffixes:
        raise ValueError(f"{option} {path}: the file name must end in {' or '.join(suffixes)}")
    parent = _nearest_existing(path.parent) if make_folder else path.parent
    if not parent.is_dir():
        raise ValueError(f"{option} {path}: {why_not_a_folder(parent)}")
    check_can_write_in(parent, option, path)


def check_can_write_in(folder: Path, option: str, path: Path) -> None:
    """Fail before any work when the command cannot create files in ``folder`` (an output ``path`` goes
    there, or the folders it makes do): else the error would come after the minutes of work."""
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {path}: folder {folder} is not writable")


def check_not_input(path: Path, option: str, inputs: Sequence[Path]) -> None:
    """Refuse an output that is (by path, symlink or hard link) one of the inputs: it would replace it."""
    from idenet_infer.files import same_file  # imported here: --help imports typer alone

    for source in inputs:
        if source is not None and same_file(path, source):
            raise ValueError(f"{option} {path}: is the input {source}; writing there would replace it")


def check_report(path: Path, option: str) -> None:
    """A markdown report whose sections a command replaces, found fit before the work: a ``.md`` file in an
    existing folder and, where it exists, UTF-8 text (its other sections are kept)."""
    check_writable(path, option, (".md",))
    if path.exists():
        try:
            path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise ValueError(f"{option} {path}: not a UTF-8 text file; give a markdown report") from None


def check_folder_output(path: Path, option: str) -> None:
    """Fail before any work when ``path`` cannot be an output folder (the command makes it and its parents):
    a file there, or a file where one of its parents would go, or a folder it cannot write in."""
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option} {path}: is a file, not a folder")
    parent = _nearest_existing(path)
    if not parent.is_dir():
        raise ValueError(f"{option} {path}: {why_not_a_folder(parent)}")
    check_can_write_in(parent, option, path)


def why_not_a_folder(path: Path) -> str:
    """Why ``path`` cannot hold an output: a file stands there, or nothing does."""
    return f"{path} is a file, not a folder" if path.exists() else f"folder {path} does not exist"


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest parent that exists: what a command making the missing folders would meet."""
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def parse_pairs(
    text: str, ids: Iterable[str] = (), option: str = "--pairs", *, allow_self: bool = False
) -> list[tuple[str, str]]:
    """``"12-15,3-9"`` -> ``[("12", "15"), ("3", "9")]``; raises ``ValueError`` naming the bad item.

    A track paired with itself is refused unless ``allow_self`` (``idenet-tag --pairs``, where the SDK skips
    it with its reason and tags the others, as it does any pair that cannot be tagged).

    An id may hold a ``-`` itself (``-1--2``, ``A-1-B-2``): the item is split at the ``-`` that leaves two
    of the recording's ``ids`` (given once it is read), else at the first ``-`` that leaves two ids; an item
    that names two pairs of the recording (ids ``1``, ``2-3``, ``1-2``, ``3`` and ``1-2-3``) is refused.
    """
    known = set(ids)
    pairs = []
    for item in (part.strip() for part in text.split(",")):
        splits = [
            (item[:k].strip(), item[k + 1 :].strip())
            for k, c in enumerate(item)
            if c == "-" and item[:k].strip() and item[k + 1 :].strip()
        ]
        if not splits:
            raise ValueError(f"{option}: {item!r} is not TRACK_ID-TRACK_ID (e.g. 12-15,3-9)")
        named = [s for s in splits if s[0] in known and s[1] in known]
        if len(named) > 1:
            readings = " or ".join(f"{a!r} and {b!r}" for a, b in named)
            raise ValueError(f"{option}: {item!r} is ambiguous: it names {readings}")
        a, b = named[0] if named else splits[0]
        if a == b and not allow_self:
            raise ValueError(f"{option}: {item!r} pairs a track with itself")
        pairs.append((a, b))
    return pairs
