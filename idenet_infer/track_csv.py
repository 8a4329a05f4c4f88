"""Reading a CSV track file's columns: bounded in memory, parsed by numpy's C reader, the bad row named.

Every CSV layout (INTERACTION here, highD/inD/rounD/exiD in :mod:`idenet_infer.readers`) comes through
:func:`read_csv_columns`: the file is read once into memory (bounded by :data:`MAX_FILE_BYTES`, checked
before reading a plain file and while decompressing a gzip one), parsed by ``np.loadtxt`` into one
structured array of the used columns, so memory is O(file) and text cells are capped at
:data:`MAX_CELL_CHARS` (a longer id or agent type is an error, not gigabytes). When the C reader refuses a
file, a streaming ``csv`` pass finds the first bad row and names it in a :class:`TrackFileError`.
"""

from __future__ import annotations

import csv
import gzip
import io
import warnings
import zlib
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from idenet_infer.tracks import MAX_CELL_CHARS, OPTIONAL_COLUMNS, REQUIRED_COLUMNS, TrackFileError

#: The largest track file read (uncompressed bytes): about 8 million INTERACTION rows, 60 times the largest
#: INTERACTION recording. A larger file is refused before it is read; split it by time.
MAX_FILE_BYTES = 512 * 2**20

#: What reading a damaged file raises: a truncated gzip stream EOFError, a corrupt one zlib.error.
_UNREADABLE = (OSError, EOFError, gzip.BadGzipFile, zlib.error)


def _reason(err: Exception) -> str:
    """The library's message, naming gzip damage as such."""
    if isinstance(err, EOFError):
        return f"truncated gzip file: {err}"
    if isinstance(err, (zlib.error, gzip.BadGzipFile)):
        return f"corrupt gzip file: {err}"
    return str(err)


def check_size(path: Path, size: int | None = None) -> None:
    """Refuse a track file over :data:`MAX_FILE_BYTES` (``size``: its contents' bytes, default the file's)."""
    if (path.stat().st_size if size is None else size) > MAX_FILE_BYTES:
        limit = MAX_FILE_BYTES // 2**20
        raise TrackFileError(f"{path}: larger than the {limit} MiB a track file may hold (MAX_FILE_BYTES); split it")


def _read_bytes(path: Path) -> bytes:
    """The file's text, refusing one over :data:`MAX_FILE_BYTES`: a plain file before reading it, a gzip
    file while decompressing (its ISIZE trailer is no guide: a truncated file ends in arbitrary bytes)."""
    check_size(path)
    limit = MAX_FILE_BYTES
    try:
        if path.name.lower().endswith(".gz"):
            with gzip.open(path, "rb") as gz:
                data = gz.read(limit + 1)  # bounded whatever the file claims
        else:
            data = path.read_bytes()
    except _UNREADABLE as err:
        raise TrackFileError(f"{path}: not a readable CSV track file ({_reason(err)})") from None
    check_size(path, len(data))
    return data.removeprefix(b"\xef\xbb\xbf")  # a UTF-8 byte-order mark (spreadsheet exports)


def read_header(path: Path) -> list[str]:
    """The header cells of a CSV track file (for choosing its reader)."""
    try:
        opener = gzip.open if path.name.lower().endswith(".gz") else open
        with opener(path, "rb") as fh:
            line = fh.readline(65536)
    except _UNREADABLE as err:
        raise TrackFileError(f"{path}: not a readable CSV track file ({_reason(err)})") from None
    try:
        text = line.removeprefix(b"\xef\xbb\xbf").decode("utf-8")
    except UnicodeDecodeError as err:
        raise TrackFileError(f"{path}: not a readable CSV track file ({err})") from None
    return [h.strip() for h in next(csv.reader([text]), [])]


TEXT_COLUMNS = frozenset({"track_id", "agent_type", "case_id"})


def csv_lines(columns: dict[str, np.ndarray]) -> np.ndarray | None:
    """Each row's line in the CSV file ``columns`` were read from (the header is line 1), what messages
    name; None for a file without rows (the table's own checks say so)."""
    n = len(next(iter(columns.values()))) if columns else 0
    return np.arange(2, n + 2) if n else None


def read_interaction_csv(path: Path) -> dict[str, np.ndarray]:
    """The INTERACTION columns of a CSV track file as arrays (numeric ones float64, text ones str)."""
    return read_csv_columns(path, REQUIRED_COLUMNS, (*OPTIONAL_COLUMNS, "case_id"), TEXT_COLUMNS)


def read_csv_columns(
    path: Path, required: Iterable[str], optional: Iterable[str] = (), text: Iterable[str] = ()
) -> dict[str, np.ndarray]:
    """Columns of a CSV file by name: ``text`` ones as str, the rest float64 (NaN in an empty ``optional``
    cell). numpy's C parser reads the whole text; a file it refuses is streamed once to name the bad row.
    Raises :class:`TrackFileError` naming file, row and column."""
    required, optional, text = tuple(required), tuple(optional), frozenset(text)
    data = _read_bytes(path)
    if not data.strip():
        raise TrackFileError(f"{path}: empty file")
    end = data.find(b"\n")
    head = (data if end < 0 else data[:end]).decode("utf-8", errors="replace")
    header = [h.strip() for h in next(csv.reader([head]), [])]
    _check_header(path, header, required)
    if end < 0 or not data[end + 1 :].strip():
        raise TrackFileError(f"{path}: no data rows below the header")
    wanted = [c for c in (*required, *optional) if c in header]
    dtype = np.dtype([(c, f"S{MAX_CELL_CHARS + 1}" if c in text else "f8") for c in wanted])
    bad_row = lambda: _name_bad_row(path, data, header, wanted, optional, text)  # noqa: E731
    usecols = [header.index(c) for c in wanted]
    filled = data
    try:
        try:
            table = _loadtxt(data, usecols, dtype)
        except ValueError:
            filled = _fill_empty_cells(data)  # empty cells: only then pay for the copy
            if filled is data:
                raise
            table = _loadtxt(filled, usecols, dtype)
    except ValueError as err:
        bad_row()
        raise TrackFileError(f"{path}: not a readable CSV track file ({err})") from None
    if b'"' not in data and data.count(b",") != (len(table) + 1) * (len(header) - 1):
        bad_row()  # a row with more (or fewer) fields than the header
    blank = filled is not data  # an empty cell became NaN: fine in an optional column, not in the rest
    if blank and any(c not in text and c not in optional and np.isnan(table[c]).any() for c in wanted):
        bad_row()
    return {
        c: _decode_text(path, c, table[c], filled is not data) if c in text else np.ascontiguousarray(table[c])
        for c in wanted
    }


def _loadtxt(data: bytes, usecols: list[int], dtype: np.dtype) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # loadtxt warns about an empty input; the callers check for it
        return np.loadtxt(
            io.BytesIO(data), delimiter=",", skiprows=1, usecols=usecols, dtype=dtype, quotechar='"', ndmin=1
        )


def _check_header(path: Path, header: list[str], required: tuple[str, ...]) -> None:
    seen: set[str] = set()
    for name in header:
        if name in seen:
            raise TrackFileError(f"{path}: column {name} appears twice in the header")
        seen.add(name)
    missing = [c for c in required if c not in seen]
    if missing:
        raise TrackFileError(f"{path}: missing column(s) {', '.join(missing)} (header: {','.join(header)})")


def _fill_empty_cells(data: bytes) -> bytes:
    """``nan`` in every empty cell (C-speed ``bytes.replace``), so optional columns may be blank."""
    if b",," not in data and b",\n" not in data and b",\r" not in data and b"\n," not in data:
        return data
    out = data.replace(b",,", b",nan,").replace(b",,", b",nan,")
    out = out.replace(b",\r\n", b",nan\r\n").replace(b",\n", b",nan\n").replace(b"\n,", b"\nnan,")
    return out + b"nan" if out.endswith(b",") else out


def _decode_text(path: Path, name: str, cells: np.ndarray, filled: bool) -> np.ndarray:
    """Text cells as str, decoding each distinct value once; refuses a cell over :data:`MAX_CELL_CHARS`."""
    too_long = np.char.str_len(cells) > MAX_CELL_CHARS
    if too_long.any():
        i = int(np.argmax(too_long))
        raise TrackFileError(f"{path}: row {i + 2}, column {name}: longer than {MAX_CELL_CHARS} characters")
    cells = cells.astype(f"S{max(1, int(np.char.str_len(cells).max(initial=1)))}")  # short strings sort fast
    values, inverse = np.unique(cells, return_inverse=True)
    try:
        decoded = [v.decode("utf-8").strip() for v in values.tolist()]
    except UnicodeDecodeError as err:
        raise TrackFileError(f"{path}: column {name}: not UTF-8 text ({err})") from None
    if filled:
        decoded = ["" if t == "nan" else t for t in decoded]
    return np.array(decoded, dtype=str)[inverse.reshape(-1)]


def _name_bad_row(
    path: Path, data: bytes, header: list[str], wanted: list[str], optional: tuple[str, ...], text: frozenset[str]
) -> None:
    """Stream the rows with the csv module and raise a :class:`TrackFileError` for the first bad one."""
    index = {c: header.index(c) for c in wanted if c not in text}
    reader = csv.reader(io.StringIO(data.decode("utf-8", errors="replace"), newline=""))
    next(reader)
    for r, row in enumerate(reader, start=2):
        if not row:
            continue  # blank lines (a trailing one) carry nothing
        if len(row) != len(header):
            raise TrackFileError(f"{path}: row {r} has {len(row)} fields, the header has {len(header)}")
        for c, i in index.items():
            cell = row[i].strip()
            if cell == "" and c in optional:
                continue
            try:
                float(cell)
            except ValueError:
                raise TrackFileError(f"{path}: row {r}, column {c}: {cell!r} is not a number") from None
