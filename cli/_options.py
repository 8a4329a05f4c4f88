"""Options that several ``idenet`` commands share, defined once (typer only, so ``--help`` imports no more)."""

from __future__ import annotations

from collections.abc import Iterable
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


def parse_pairs(text: str, ids: Iterable[str] = (), option: str = "--pairs") -> list[tuple[str, str]]:
    """``"12-15,3-9"`` -> ``[("12", "15"), ("3", "9")]``; raises ``ValueError`` naming the bad item.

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
        if a == b:
            raise ValueError(f"{option}: {item!r} pairs a track with itself")
        pairs.append((a, b))
    return pairs
