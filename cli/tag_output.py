"""Writing ``idenet-tag`` tables: CSV, JSON or Parquet, all files of one run replaced together at the end.

The format is :mod:`idenet_infer.tables` (the one writer of every mode). Every output is first written
to a temporary file beside its target; only when all of them are complete are they moved into place
(:func:`idenet_infer.files.atomic_write`, fsynced). A failure at any point removes the temporary files,
so an existing output is never truncated or half overwritten.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from idenet_infer.tables import table_writer

if TYPE_CHECKING:
    from idenet_infer.results import PairResult


def write_tables(tables: Sequence[tuple[Path, Iterable[dict | PairResult], Sequence[str]]]) -> list[int]:
    """Write each ``(path, rows, columns)`` (format by suffix), replacing all targets only when all are written;
    returns the row counts. ``rows`` may be pairs, standing for their frame rows (:func:`table_writer`)."""
    with contextlib.ExitStack() as stack:
        return [stack.enter_context(table_writer(path, columns))(rows) for path, rows, columns in tables]
