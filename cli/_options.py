"""Options that several ``idenet`` commands share, defined once (typer only, so ``--help`` imports no more)."""

from __future__ import annotations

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
