"""The events and frames tables on disk: one writer, one reader, one cell format for every mode.

``idenet-tag FILE --out``, ``--frames`` and folder mode (its parts and the merged table) all write through
:func:`write_table`, so a table means the same in every mode and :func:`read_events` reads each of them
back into the rows :meth:`~idenet_infer.results.TagResults.to_rows` gave. The format, by suffix:

* ``.csv``: a header, then one line per row; booleans ``true``/``false``, floats in Python's shortest
  round-trip form (``0.9731``), a missing value (no window) an empty cell, quoting as ``csv.writer``'s
  minimal quoting.
* ``.json``: a list of objects with the same keys; missing values ``null``. Always valid JSON: a NaN or
  infinity is refused (:class:`TableError`), never written as ``NaN``.
* ``.parquet`` (needs pyarrow): one typed column per name (bool, float64, int64, string), nulls for
  missing values; rows are written in row groups as they come, so a merge holds one recording at a time.

The writer takes row dicts, or :class:`~idenet_infer.results.PairResult` items standing for their frame
rows (:meth:`~idenet_infer.results.PairResult.frame_rows`): a CSV frames table is then built column by
column (:func:`_frame_lines`, about 4x faster than a dict per frame), byte for byte what the dicts give.

Column types are fixed by name (:func:`column_kind`), so the reader needs no schema from the writer.
Ids (``track_id_1``, ``track_id_2``, ``case_id``) are text columns: integer ids of a table input are
written as their digits and read back as text from ``.csv`` and ``.parquet`` (``.json`` keeps numbers).
"""

from __future__ import annotations

import contextlib
import csv
import functools
import io
import itertools
import json
import math
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from idenet_infer.errors import IdenetError
from idenet_infer.files import atomic_write
from idenet_infer.results import EVENT_COLUMNS, PairResult, frame_columns

TABLE_SUFFIXES = (".csv", ".json", ".parquet")
_INT_COLUMNS = frozenset(
    {"start_frame", "end_frame", "start_timestamp_ms", "end_timestamp_ms", "frame_id", "timestamp_ms"}
)


#: Text columns whose empty cell is None: a frame's ``type`` outside the window (a pattern is "" there).
_NULLABLE_TEXT = frozenset({"type"})


class TableError(IdenetError):
    """A table that cannot be written (a NaN) or read (cut mid-row, a bad cell); names file and row."""


def column_kind(name: str) -> str:
    """``"bool"``, ``"float"``, ``"int"`` or ``"str"``: the type of a column, from its name alone."""
    if name == "interacting":
        return "bool"
    if name in _INT_COLUMNS:
        return "int"
    if name.startswith("p_"):
        return "float"
    return "str"


def format_cell(value: object) -> str:
    """The CSV text of one value: the one cell format of every table."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{value} is not a finite number")
        return repr(value)
    return str(value)


def parse_cell(name: str, text: str) -> object:
    """The value of one CSV cell of column ``name`` (inverse of :func:`format_cell`)."""
    kind = column_kind(name)
    if kind == "str":  # a frame's type outside the window is None, as JSON and Parquet keep it
        return None if text == "" and name in _NULLABLE_TEXT else text
    if text == "":
        return None
    if kind == "bool":
        if text not in ("true", "false", "True", "False"):  # True/False: tables of idenet before 0.2
            raise ValueError(f"{text!r} is not true or false")
        return text in ("true", "True")
    return int(text) if kind == "int" else float(text)


def _cells(row: dict, columns: Sequence[str]) -> dict:
    """The values of ``columns`` in ``row`` as plain Python (a numpy scalar as its ``.item()``: its repr would
    be ``np.float64(0.5)`` in a CSV cell, and json cannot write it), each float finite."""
    if not isinstance(row, dict):
        raise ValueError(f"a row is a {type(row).__name__}, not a dict of column values")
    missing = [c for c in columns if c not in row]
    if missing:
        raise ValueError(f"a row of pair {row.get('track_id_1')}-{row.get('track_id_2')} has no column {missing[0]}")
    cells = {c: row[c].item() if isinstance(row[c], np.generic) else row[c] for c in columns}
    for c, v in cells.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"column {c} of pair {row.get('track_id_1')}-{row.get('track_id_2')} is {v}")
    return cells


@contextlib.contextmanager
def table_writer(
    path: str | os.PathLike, columns: Sequence[str]
) -> Iterator[Callable[[Iterable[dict | PairResult]], int]]:
    """Write a table (format by suffix) atomically; yields ``write(rows) -> rows written``, call it often.

    ``rows`` are dicts with at least ``columns``, or :class:`PairResult` items, each standing for its
    :meth:`~PairResult.frame_rows` (``columns`` must then be those rows' columns: a frames table).

    Raises :class:`TableError` (nothing written, the old file kept) for a row with a NaN or infinity.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in TABLE_SUFFIXES:
        raise TableError(f"{path}: a table must end in {', '.join(TABLE_SUFFIXES)}")
    try:
        if suffix == ".parquet":
            with atomic_write(path, "wb") as fh, _parquet_writer(fh, columns) as write:
                yield write
        else:
            with atomic_write(path, "w") as fh:
                write, close = _csv_writer(fh, columns) if suffix == ".csv" else _json_writer(fh, columns)
                yield write
                close()
    except ValueError as err:
        if isinstance(err, IdenetError):
            raise
        raise TableError(f"{path}: not written: {err}") from None


def write_table(path: str | os.PathLike, rows: Iterable[dict | PairResult], columns: Sequence[str]) -> int:
    """Write ``rows`` (dicts with at least ``columns``, or pairs for their frame rows) to ``path``; returns
    the row count."""
    with table_writer(path, columns) as write:
        return write(rows)


def write_events(path: str | os.PathLike, rows: Iterable[dict], columns: Sequence[str] | None = None) -> int:
    """Write an events table (:data:`~idenet_infer.results.EVENT_COLUMNS`, or a dataset's columns).

    Args:
        path: ``.csv``, ``.json`` or ``.parquet``; written atomically.
        rows: :meth:`TagResults.to_rows` (or those rows with ``scenario`` and ``recording`` in front).
        columns: the column order; by default the first row's keys (a case file's rows keep their
            ``case_id``), :data:`~idenet_infer.results.EVENT_COLUMNS` for no rows.

    Returns:
        The number of rows written.

    Raises:
        TableError: a row holds a NaN or infinity (nothing is written).

    Example:
        >>> write_events("events.csv", tag_pairs(tracks).to_rows())  # doctest: +SKIP
    """
    if columns is None:
        rows = iter(rows)
        first = next(rows, None)
        columns = list(first) if isinstance(first, dict) else EVENT_COLUMNS
        rows = itertools.chain([] if first is None else [first], rows)
    return write_table(path, rows, columns)


def _csv_writer(fh: io.TextIOBase, columns: Sequence[str]):
    writer = csv.writer(fh, lineterminator="\n")
    writer.writerow(columns)

    def write(rows: Iterable[dict | PairResult]) -> int:
        n = 0
        for row in rows:
            if isinstance(row, PairResult):
                lines = _frame_lines(row, columns)
                fh.writelines(lines)
                n += len(lines)
                continue
            writer.writerow([format_cell(v) for v in _cells(row, columns).values()])
            n += 1
        return n

    return write, lambda: None


def _dict_rows(rows: Iterable[dict | PairResult]) -> Iterator[dict]:
    """``rows`` with each :class:`PairResult` replaced by its frame rows (for the JSON and Parquet writers)."""
    for row in rows:
        if isinstance(row, PairResult):
            yield from row.frame_rows()
        else:
            yield row


def _frame_lines(pair: PairResult, columns: Sequence[str]) -> list[str]:
    """The CSV lines of ``pair.frame_rows()``, byte for byte what the row path writes, built column by column.

    The same cells (:func:`format_cell` of the same rounded values), the same refusal of a NaN or infinity
    (a NaN type probability of a pruned pair is a missing value, an empty cell), the same quoting.
    """
    if len(pair.frames) == 0:
        return []
    case = ("case_id",) if pair.case_id is not None else ()
    if tuple(columns) != (*case, *frame_columns(pair.type_names)):
        raise ValueError(f"pair {pair.track_id_1}-{pair.track_id_2} has frame columns, not {', '.join(columns)}")
    ids = (pair.case_id,) * len(case) + (pair.track_id_1, pair.track_id_2)
    head = _cells(dict(zip(columns[: len(ids)], ids, strict=True)), columns[: len(ids)])  # on every line
    names = ("p_when", *(f"p_{t}" for t in pair.type_names))
    when = pair.p_when.astype(np.float64).reshape(-1, 1)
    probs = np.round(np.hstack([when, pair.p_types.astype(np.float64)]), 4)  # as frame_rows rounds them
    bad = np.isinf(probs)
    bad[:, 0] |= np.isnan(probs[:, 0])  # frame_rows makes a NaN type probability None, not a NaN p_when
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"column {names[j]} of pair {pair.track_id_1}-{pair.track_id_2} is {float(probs[i, j])}")
    prefix = ",".join(_csv_text(format_cell(v)) for v in head.values()) + ","
    cells = (
        pair.frames.tolist(),
        pair.timestamps_ms.tolist(),
        map(",".join, _probability_cells(probs)),
        ["" if t is None else _csv_text(format_cell(t)) for t in pair.types],
    )
    return [f"{prefix}{f},{t},{p},{type_}\n" for f, t, p, type_ in zip(*cells, strict=True)]


@functools.cache
def _probability_table() -> tuple[np.ndarray, np.ndarray]:
    """k / 10,000 for k = 0 .. 10,000 (every probability rounded to 4 decimals) and its cells."""
    values = np.arange(10_001) / 10_000
    return values, np.array([format_cell(v) for v in values.tolist()], dtype=object)


def _probability_cells(rounded: np.ndarray) -> list:
    """:func:`format_cell` of each float of ``rounded`` (any shape, no infinities), the empty cell for NaN, as
    nested lists; looked up in a table where the value equals a table value exactly (so has the same
    ``repr``), else formatted one by one."""
    values, texts = _probability_table()
    k = np.rint(rounded * 10_000.0)
    index = np.where((k >= 0) & (k <= 10_000), k, 0).astype(np.int64)  # NaN compares False
    hit = (values[index] == rounded) & ~np.signbit(rounded)  # -0.0 == 0.0, but its cell is "-0.0"
    cells = texts[index]
    miss = ~hit
    if miss.any():
        cells[miss] = ["" if math.isnan(v) else format_cell(v) for v in rounded[miss].tolist()]
    return cells.tolist()


def _csv_text(text: str) -> str:
    """``text`` as a cell of ``csv.writer`` (minimal quoting): as it is unless it holds a character the
    writer may quote (``,`` ``"`` or a line break), then what the writer itself makes of it."""
    if not any(c in text for c in ',"\r\n'):
        return text
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow([text])
    return buffer.getvalue()[:-1]


def _json_writer(fh: io.TextIOBase, columns: Sequence[str]):
    count = 0
    fh.write("[")

    def write(rows: Iterable[dict | PairResult]) -> int:
        nonlocal count
        n = 0
        for row in _dict_rows(rows):
            record = json.dumps(_cells(row, columns), allow_nan=False)
            fh.write(("," if count else "") + "\n " + record)
            count, n = count + 1, n + 1
        return n

    return write, lambda: fh.write("\n]\n")


@contextlib.contextmanager
def _parquet_writer(fh, columns: Sequence[str]):
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise TableError("writing Parquet needs pyarrow: pip install 'idenet[parquet]', or write .csv") from None
    kinds = {"bool": pa.bool_(), "float": pa.float64(), "int": pa.int64(), "str": pa.string()}
    schema = pa.schema([(c, kinds[column_kind(c)]) for c in columns])
    with pq.ParquetWriter(fh, schema) as writer:

        def write(rows: Iterable[dict | PairResult]) -> int:
            rows = [{c: _parquet_value(c, v) for c, v in _cells(r, columns).items()} for r in _dict_rows(rows)]
            writer.write_table(pa.Table.from_pylist(rows, schema=schema))
            return len(rows)

        yield write


def _parquet_value(name: str, value: object) -> object:
    """A text column's value as text (integer track or case ids, as a CSV cell holds them)."""
    return str(value) if value is not None and column_kind(name) == "str" else value


def read_events(path: str | os.PathLike) -> list[dict]:
    """Read a table written by :func:`write_table` (any suffix, any mode) back into typed row dicts.

    Args:
        path: a ``.csv``, ``.json`` or ``.parquet`` events (or frames) table.

    Returns:
        One dict per row, keys in the file's column order; ``read_events(p) == rows`` for the rows written.

    Raises:
        TableError: the file is not such a table (another suffix, cut mid-row, a bad cell, not JSON); names
            file and row.
        OSError: it cannot be read (``FileNotFoundError`` when it does not exist).

    Example:
        >>> rows = read_events("events.csv")  # doctest: +SKIP
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in TABLE_SUFFIXES:  # as the writer: a .txt is no table of ours, whatever it holds
        raise TableError(f"{path}: a table ends in {', '.join(TABLE_SUFFIXES)}")
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such table")
    if suffix == ".parquet":
        try:
            import pyarrow.parquet as pq
        except ImportError:
            raise TableError("reading Parquet needs pyarrow: pip install 'idenet[parquet]'") from None
        try:
            return pq.read_table(path).to_pylist()
        except (OSError, ValueError) as err:  # pyarrow: ArrowIOError is an OSError, ArrowInvalid a ValueError
            raise TableError(f"{path}: not a readable Parquet table ({err})") from None
    if suffix == ".json":
        try:
            rows = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise TableError(f"{path}: not a JSON table ({err})") from None
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise TableError(f"{path}: not a JSON table (a list of objects expected)")
        return rows
    return _read_csv(path)


def _read_csv(path: Path) -> list[dict]:
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            text = fh.read()
    except UnicodeDecodeError as err:
        raise TableError(f"{path}: not a UTF-8 table ({err})") from None
    if text and not text.endswith("\n"):
        raise TableError(f"{path}: cut mid-row (no line end after the last row)")
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        raise TableError(f"{path}: empty file, not a table")
    rows = []
    for line, cells in enumerate(reader, start=2):
        if len(cells) != len(header):
            raise TableError(f"{path}: row {line} has {len(cells)} cells, the header has {len(header)}")
        try:
            rows.append({name: parse_cell(name, cell) for name, cell in zip(header, cells, strict=True)})
        except ValueError as err:
            raise TableError(f"{path}: row {line}: {err}") from None
    return rows
