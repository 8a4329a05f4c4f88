"""Track files as validated columnar numpy arrays: the :class:`Tracks` every reader returns, and its checks.

Numpy-only because both the torch-free SDK and training need it. :func:`load_tracks` hands a file to
:mod:`idenet_infer.readers`, which picks the reader by the file's name and header (INTERACTION tracks and case
files, highD/inD/rounD/exiD, Argoverse 2); every reader ends in :func:`tracks_from_columns` here. Columns may
come in any order; extra columns are ignored. Bad input is a :class:`TrackFileError` naming the file, row and
column, so that a user mistake never surfaces as a traceback from deep inside the tool.

Parsing: :mod:`idenet_infer.track_csv` reads a CSV file's columns (bounded in memory, numpy's C parser,
the bad row named); this module turns columns from any reader into validated :class:`Tracks`. Text cells
are capped at :data:`MAX_CELL_CHARS` (a longer id or agent type is an error, not gigabytes).

Gaps: a track whose frames jump (e.g. 10, 11, 15) is split into separate tracks at every gap; the pieces
after the first are named ``<id>#1``, ``<id>#2``... (skipping a name the file already uses). Interpolating
across a gap would invent motion that the labelling rules and the network would then treat as observed;
INTERACTION itself has no gaps. A recording sampled every ``k``-th frame (every frame id a multiple step
of ``k``) is not a recording full of gaps: its frames are numbered ``k`` input frames apart
(:attr:`Tracks.frame_step`), and results come back in the input's own frame ids.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from idenet_infer.columns import table_columns
from idenet_infer.errors import IdenetError

if TYPE_CHECKING:
    from idenet_infer.readers import Cases

REQUIRED_COLUMNS = ("track_id", "frame_id", "timestamp_ms", "x", "y", "vx", "vy")
OPTIONAL_COLUMNS = ("agent_type", "psi_rad", "length", "width")
FLOAT_COLUMNS = ("x", "y", "vx", "vy", "psi_rad", "length", "width")
FINITE_COLUMNS = ("x", "y", "vx", "vy")
#: Agent types paired as vehicles, compared in lower case: the classes of INTERACTION, highD/inD/rounD/exiD
#: and Argoverse 2. Others (``--agent-types``) are added with :meth:`Tracks.with_vehicle_types`.
VEHICLE_TYPES = frozenset({"car", "van", "truck", "bus", "truck_bus", "trailer", "motorcycle", "vehicle"})
#: Agent types known not to be vehicles: not paired, and not reported as unrecognised.
NON_VEHICLE_TYPES = frozenset(
    {
        "pedestrian/bicycle",
        "pedestrian",
        "bicycle",
        "cyclist",
        "motorcyclist",
        "riderless_bicycle",
        "static",
        "background",
        "construction",
        "unknown",
    }
)
#: The longest track id or agent type (characters).
MAX_CELL_CHARS = 64
#: |x|, |y| beyond this (metres) are not coordinates on Earth (UTM northings stay below 1e7 m).
MAX_COORDINATE_M = 1e8
#: Plausibility limits: beyond them a warning names the track and row.
MAX_SPEED_MPS = 100.0
MAX_LENGTH_M = 50.0
#: Timestamps may be this far (ms) off the recording's frame interval (rounding of the recorder's clock).
TIMESTAMP_TOLERANCE_MS = 1


class TrackFileError(IdenetError):
    """Input that is not a valid track file; the message names file, row and column."""


class TrackWarning(UserWarning):
    """Input that reads but looks wrong (degrees for radians, no vehicles, ...); also in ``Tracks.warnings``."""


@dataclass(frozen=True, repr=False)
class Tracks:
    """All rows of one recording, sorted by track then frame; one array per column.

    ``segments`` holds, for every track, the ``[begin, end)`` row range of its rows, so a track's
    frames are ``frame_id[begin:end]`` (strictly consecutive). ``ids`` keep the type of the input's ids
    (an integer column gives ints; a file's text gives str; gap pieces are str ``"<id>#k"``).
    Frame ``k`` here is input frame ``round(frame_origin + k * frame_step)`` (identity unless the input
    was resampled or sampled every ``frame_step`` frames): :meth:`input_frames`.

    Attributes:
        source: the file's path (or the name given to :func:`tracks_from_columns`), used in messages.
        track_id: str ``[R]``, the track's id on each of the ``R`` rows (gap pieces ``"<id>#k"``).
        frame_id: int64 ``[R]``, the frame number here (see above; the input's frame id by default).
        timestamp_ms: int64 ``[R]``, the time of each row (ms, on the input's clock).
        agent_type: str ``[R]``, the file's agent type (``"car"`` or, for ids starting with ``P``,
            ``"pedestrian/bicycle"`` when the file has no such column).
        x: float64 ``[R]``, position (m) in the recording's coordinates.
        y: float64 ``[R]``, position (m).
        vx: float64 ``[R]``, velocity (m/s).
        vy: float64 ``[R]``, velocity (m/s).
        psi_rad: float64 ``[R]``, heading (rad); the velocity's direction where the file has none
            (pedestrians).
        length: float64 ``[R]``, agent length (m), NaN where the file has none.
        width: float64 ``[R]``, agent width (m), NaN where the file has none.
        frame_interval_ms: the time between frames here (ms): whole for most datasets, 33.33... at 30 Hz.
        ids: one per track, in row order: int (an integer id column) or str.
        segments: int64 ``[n_tracks, 2]``, each track's ``[begin, end)`` row range.
        warnings: the reader's and resampler's warnings (also sent as :class:`TrackWarning`).
        vehicle_types: the agent types (lower case) paired as vehicles.
        frame_origin: the input frame id of frame 0 here (fractional after resampling).
        frame_step: input frames per frame here.
        input_frame_interval_ms: the input's own frame interval (ms) before resampling; None when not
            resampled.

    Example:
        >>> tracks = load_tracks("vehicle_tracks_000.csv.gz")  # doctest: +SKIP
        >>> begin, end = tracks.segments[0]  # doctest: +SKIP
        >>> tracks.ids[0], tracks.x[begin:end]  # doctest: +SKIP
    """

    source: str
    track_id: np.ndarray
    frame_id: np.ndarray
    timestamp_ms: np.ndarray
    agent_type: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    psi_rad: np.ndarray
    length: np.ndarray
    width: np.ndarray
    frame_interval_ms: float
    ids: tuple
    segments: np.ndarray
    warnings: tuple[str, ...] = ()
    vehicle_types: frozenset[str] = VEHICLE_TYPES
    frame_origin: float = 0.0
    frame_step: float = 1.0
    input_frame_interval_ms: float | None = None

    def __len__(self) -> int:
        return len(self.frame_id)

    def __repr__(self) -> str:
        return (
            f"Tracks({self.source!r}: {len(self.ids)} tracks, {len(self)} rows, "
            f"{self.frame_interval_ms:g} ms frames, {len(self.warnings)} warnings)"
        )

    @property
    def track_of_row(self) -> np.ndarray:
        """Per row: the index of its track in ``segments`` (int64), for per-track values read row by row."""
        return np.repeat(np.arange(len(self.segments)), self.segments[:, 1] - self.segments[:, 0])

    @property
    def is_vehicle(self) -> np.ndarray:
        """Per track: whether the track is a vehicle (pedestrians and bicycles are not paired)."""
        first = self.segments[:, 0]
        return np.array([t.lower() in self.vehicle_types for t in self.agent_type[first]], dtype=bool)

    def with_vehicle_types(self, agent_types: Iterable[str]) -> Tracks:
        """These tracks with more agent types (any case) paired as vehicles, e.g. ``["passenger_car"]``."""
        return replace(self, vehicle_types=self.vehicle_types | {t.strip().lower() for t in agent_types})

    def timestamps_of(self, frames: np.ndarray) -> np.ndarray:
        """Timestamps (whole ms, int64) of these frames, from the recording's fixed frame interval."""
        return np.round(self._ts_offset + np.asarray(frames) * self.frame_interval_ms).astype(np.int64)

    def input_frames(self, frames: np.ndarray) -> np.ndarray:
        """The input's own frame ids of these frames (int64)."""
        return np.floor(self.frame_origin + np.asarray(frames) * self.frame_step + 0.5).astype(np.int64)

    def frames_of(self, input_frames: np.ndarray) -> np.ndarray:
        """These tracks' own frame numbers of the input's frame ids (the inverse of :meth:`input_frames`;
        they differ where the input counts every second frame, or from another origin)."""
        return np.floor((np.asarray(input_frames) - self.frame_origin) / self.frame_step + 0.5).astype(np.int64)

    @property
    def _ts_offset(self) -> float:
        return float(self.timestamp_ms[0] - self.frame_id[0] * self.frame_interval_ms) if len(self) else 0.0


def _warn(found: list[str], message: str) -> None:
    found.append(message)
    warnings.warn(message, TrackWarning, stacklevel=3)


def load_tracks(path: str | os.PathLike, *, agent_types: Iterable[str] = ()) -> Tracks | Cases:
    """Read one recording: an INTERACTION track file here, any other known layout through
    :func:`idenet_infer.readers.read_recording`.

    Args:
        path: ``.csv`` or ``.csv.gz`` (INTERACTION, highD/inD/rounD/exiD), or an Argoverse 2 ``.parquet``.
        agent_types: extra agent types to pair as vehicles (beyond :data:`VEHICLE_TYPES`).

    Returns:
        :class:`Tracks`; an INTERACTION v1.2 case file gives :class:`idenet_infer.readers.Cases`.

    Raises:
        TrackFileError: anything that is not a well-formed track file, naming row and column; a table
            instead of a path (:func:`tracks_from_columns` reads tables).

    Example:
        >>> tracks = load_tracks("vehicle_tracks_000.csv.gz")  # doctest: +SKIP
    """
    if not isinstance(path, str | os.PathLike):
        raise TrackFileError(
            f"load_tracks reads a track file, not a {type(path).__name__}: pass a table to tag_pairs or "
            "tracks_from_columns"
        )
    path = Path(path)
    if not path.is_file():
        raise TrackFileError(f"{path}: no such file")
    from idenet_infer import readers  # readers build on this module

    return readers.read_recording(path, agent_types=agent_types)


# ---- columns to validated Tracks -----------------------------------------------------------------------


@dataclass(frozen=True)
class _Where:
    """Where a value sits, for messages: the source's name, and what it calls each row."""

    source: str
    lines: np.ndarray | None = None  # None: the row's position from 0 (a table in memory: df.iloc[i])

    def __str__(self) -> str:
        return self.source

    def row(self, i: int) -> str:
        return f"row {int(self.lines[i]) if self.lines is not None else i}"


def _same_length(get: Callable[[str], np.ndarray], source: str, n: int) -> Callable[[str], np.ndarray]:
    """``get`` refusing a column that is not one value per row of ``track_id``: a short column would
    index out of range deep inside the checks, a long one would be cut without a word."""

    def column(name: str) -> np.ndarray:
        values = get(name)
        if values.ndim != 1 or len(values) != n:
            found = f"{len(values)} values" if values.ndim == 1 else f"shape {values.shape}"
            raise TrackFileError(f"{source}: column {name} has {found}, track_id has {n}")
        return values

    return column


def _numeric(source: _Where, name: str, values: np.ndarray, dtype: type) -> np.ndarray:
    kind = np.asarray(values).dtype.kind
    if kind in "mM":  # a cast would give raw nanoseconds or microseconds, read as milliseconds or metres
        what = "dates and times" if kind == "M" else "durations"
        raise TrackFileError(f"{source}: column {name} holds {what}; give plain numbers (e.g. milliseconds)")
    if kind == "c":
        raise TrackFileError(f"{source}: column {name} holds complex numbers")
    try:
        out = np.asarray(values).astype(np.float64)
    except (ValueError, TypeError):
        for i, v in enumerate(np.asarray(values, dtype=object)):
            try:
                float(v)
            except (ValueError, TypeError):
                raise TrackFileError(f"{source}: {source.row(i)}, column {name}: {str(v)!r} is not a number") from None
        raise TrackFileError(f"{source}: column {name} is not numeric") from None
    if dtype is np.int64:
        return whole_numbers(out, values, lambda i: f"{source}: {source.row(i)}, column {name}")
    return out


def whole_numbers(numbers: np.ndarray, values: np.ndarray, where: Callable[[int], str]) -> np.ndarray:
    """``numbers`` (float64, NaN where a cell was no number) as int64, refusing the first that is not a whole
    number float64 holds exactly (a cast would truncate 1.7 to 1); ``where(i)`` names row ``i`` of
    ``values`` (the cells as read) in the message."""
    bad = ~np.isfinite(numbers) | (numbers != np.round(numbers)) | (np.abs(numbers) > 2**53)
    if bad.any():
        i = int(np.argmax(bad))
        raise TrackFileError(f"{where(i)}: {str(values[i])!r} is not a whole number")
    return numbers.astype(np.int64)


def _text(source: _Where, name: str, values: np.ndarray) -> np.ndarray:
    """A text column as str, refusing a cell over :data:`MAX_CELL_CHARS` before converting the rest."""
    if values.dtype.kind == "O":
        longest = max(map(len, map(str, values)), default=0)
        if longest > MAX_CELL_CHARS:
            i = next(i for i, v in enumerate(values) if len(str(v)) > MAX_CELL_CHARS)
            raise TrackFileError(f"{source}: {source.row(i)}, column {name}: longer than {MAX_CELL_CHARS} characters")
    elif values.dtype.kind in "US" and values.dtype.itemsize // (4 if values.dtype.kind == "U" else 1) > 4096:
        values = values.astype(object)
        return _text(source, name, values)
    return np.char.strip(values.astype(str))


def _refuse_absent(source: _Where, name: str, values: np.ndarray) -> None:
    """``TrackFileError`` naming the first cell of column ``name`` that holds no value: NaN in a float column;
    None, NaN or a missing-value marker (pandas' NA, whose truth is undefined) in an object column."""
    if values.dtype.kind == "f":
        absent = np.isnan(values)
    elif values.dtype.kind == "O":

        def missing(v: object) -> bool:
            return v is None or type(v).__name__ in ("NAType", "NaTType") or (isinstance(v, float) and v != v)

        absent = np.fromiter((missing(v) for v in values), dtype=bool, count=len(values))
    else:
        return
    if absent.any():
        raise TrackFileError(f"{source}: {source.row(int(np.argmax(absent)))}, column {name}: empty")


def _typed_ids(raw: np.ndarray, text: np.ndarray) -> tuple[np.ndarray, bool]:
    """Per-row id keys (str) and whether the ids are integers (then they come back as ints)."""
    if raw.dtype.kind in "iu":
        return text, True
    if raw.dtype.kind == "f":
        return text, bool(np.isfinite(raw).all() and (raw == np.round(raw)).all())
    if raw.dtype.kind == "O" and all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in raw):
        return text, True
    return text, False


def tracks_from_columns(
    columns: Mapping[str, object] | object,
    source: str = "<tracks>",
    *,
    agent_types: Iterable[str] = (),
    row_numbers: np.ndarray | None = None,
    frame_interval_ms: float | None = None,
) -> Tracks:
    """Build validated :class:`Tracks` from a table of INTERACTION column names to arrays.

    Args:
        columns: a dict of lists/arrays, a pandas/polars/pyarrow table or a numpy structured array
            (:mod:`idenet_infer.columns`; those libraries are not imported here).
        source: the name used in messages.
        agent_types: extra agent types to pair as vehicles.
        row_numbers: what messages call each row (the file readers pass its line in the file); by
            default its position from 0, as ``df.iloc[i]`` of the table given.
        frame_interval_ms: the frame interval where the source states it (a levelXdata recordingMeta's
            frame rate: at 29.97 Hz an interval estimated from whole-ms timestamps drifts 2 ms over two
            minutes); by default estimated from the timestamps. They are checked against it either way.

    Returns:
        :class:`Tracks`, sorted by track then frame. Rows of different tracks may interleave (tracks keep
        the order of their first row); inside one track frames must increase. Integer ids stay ints.

    Raises:
        TrackFileError: a missing or duplicated column, a bad value (naming row and column), frames or
            timestamps that do not fit one frame interval.

    Example:
        >>> tracks = tracks_from_columns(pandas.read_csv("vehicle_tracks_000.csv"))  # doctest: +SKIP
        >>> tracks = tracks_from_columns(
        ...     {"track_id": [1, 1], "frame_id": [1, 2], "timestamp_ms": [100, 200],
        ...      "x": [0.0, 1.0], "y": [0.0, 0.0], "vx": [10.0, 10.0], "vy": [0.0, 0.0]}
        ... )
        >>> tracks.ids, tracks.frame_interval_ms
        ((1,), 100)
    """
    names, get = table_columns(columns, source)
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise TrackFileError(f"{source}: column {dup} appears twice")
    present = set(names)
    missing = [c for c in REQUIRED_COLUMNS if c not in present]
    if missing:
        raise TrackFileError(f"{source}: missing column(s) {', '.join(missing)}")
    raw_ids = get("track_id")
    if raw_ids.ndim != 1:
        raise TrackFileError(f"{source}: column track_id has shape {raw_ids.shape}, not one value per row")
    n = len(raw_ids)
    if n == 0:
        raise TrackFileError(f"{source}: no rows")
    get = _same_length(get, source, n)
    if row_numbers is not None and np.shape(row_numbers) != (n,):
        raise TrackFileError(f"{source}: {np.size(row_numbers)} row numbers for {n} rows")
    where = _Where(source, None if row_numbers is None else np.asarray(row_numbers, dtype=np.int64))
    _refuse_absent(where, "track_id", raw_ids)  # as text "nan" they would make a track of their own
    if raw_ids.dtype.kind == "f" and np.isfinite(raw_ids).all() and (raw_ids == np.round(raw_ids)).all():
        id_text = raw_ids.astype(np.int64).astype(str)
    else:
        id_text = _text(where, "track_id", raw_ids)
    empty = id_text == ""  # _text strips the cells
    if empty.any():  # an empty id would merge unrelated rows into one track named ''
        raise TrackFileError(f"{where}: {where.row(int(np.argmax(empty)))}, column track_id: empty")
    track_id, int_ids = _typed_ids(raw_ids, id_text)
    frame_id = _numeric(where, "frame_id", get("frame_id"), np.int64)
    timestamp = _numeric(where, "timestamp_ms", get("timestamp_ms"), np.int64)
    floats = {}
    for name in FLOAT_COLUMNS:
        floats[name] = _numeric(where, name, get(name), np.float64) if name in present else np.full(n, np.nan)
    for name in FINITE_COLUMNS:
        bad = ~np.isfinite(floats[name])
        if bad.any():
            i = int(np.argmax(bad))
            raise TrackFileError(f"{where}: {where.row(i)}, column {name}: {floats[name][i]} is not finite")
    if "agent_type" in present:
        raw_types = get("agent_type")
        _refuse_absent(where, "agent_type", raw_types)  # as text "None": a type nobody pairs, with no word why
        agent_type = _text(where, "agent_type", raw_types)
    else:  # the pedestrian files carry no psi/length/width; ids like "P1" mark them
        agent_type = np.where(np.char.startswith(track_id, "P"), "pedestrian/bicycle", "car")
    _check_values(where, floats, track_id)

    # Keep the file's track order (first appearance) and check frames within each track.
    _, first_row, inverse = np.unique(track_id, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    track_rank = np.argsort(np.argsort(first_row))[inverse]
    order = np.lexsort((np.arange(n), track_rank))  # stable: file order inside a track
    rank_sorted = track_rank[order]
    frames_sorted = frame_id[order]
    same_track = rank_sorted[1:] == rank_sorted[:-1]
    step = np.diff(frames_sorted)
    sorted_rows = _TrackOrder(order, same_track, step, track_id, frame_id)
    _check_frame_order(where, sorted_rows)
    stride = _stride(step[same_track])
    if stride > 1 and ((frame_id - frame_id.min()) % stride).any():
        stride = 1  # tracks sampled at different phases: not one coarser recording
    interval = _check_timestamps(where, sorted_rows, timestamp, frame_interval_ms)
    origin = 0
    if stride > 1:  # sampled every stride-th frame: number the samples, remember the input's ids
        origin = int(frames_sorted.min())
        frames_sorted = (frames_sorted - origin) // stride
        step = np.diff(frames_sorted)

    found: list[str] = []
    starts = np.flatnonzero(np.r_[True, ~same_track | (step != 1)])
    ends = np.r_[starts[1:], n]
    ids = _piece_ids(track_id, order, starts, int_ids)
    pieces = len(starts) - len(first_row)
    if pieces > 0:
        _warn(found, f"{source}: {pieces} gaps in the tracks' frames; each gap starts a new track (<id>#k)")
    row_ids = np.repeat(np.array([str(i) for i in ids], dtype=str), ends - starts)

    psi = floats["psi_rad"][order]
    no_psi = ~np.isfinite(psi)
    psi[no_psi] = np.arctan2(floats["vy"][order][no_psi], floats["vx"][order][no_psi])
    tracks = Tracks(
        source=source,
        track_id=row_ids,
        frame_id=frames_sorted,
        timestamp_ms=timestamp[order],
        agent_type=agent_type[order],
        x=floats["x"][order],
        y=floats["y"][order],
        vx=floats["vx"][order],
        vy=floats["vy"][order],
        psi_rad=psi,
        length=floats["length"][order],
        width=floats["width"][order],
        frame_interval_ms=interval * stride,
        ids=tuple(ids),
        segments=np.stack([starts, ends], axis=1).astype(np.int64),
        frame_origin=float(origin),
        frame_step=float(stride),
    )
    if agent_types:
        tracks = tracks.with_vehicle_types(agent_types)
    _plausibility(tracks, found, order, where)
    return replace(tracks, warnings=tuple(found))


@dataclass(frozen=True)
class _TrackOrder:
    """The rows sorted track by track (file order inside a track), as the frame and timestamp checks read
    them; ``track_id`` and ``frame_id`` stay per input row, so a message names the input's row."""

    order: np.ndarray  # [n] input row of each sorted row
    same_track: np.ndarray  # [n - 1] sorted row k + 1 continues row k's track
    step: np.ndarray  # [n - 1] frame_id step from sorted row k to k + 1
    track_id: np.ndarray  # [n]
    frame_id: np.ndarray  # [n]


def _check_frame_order(source: _Where, rows: _TrackOrder) -> None:
    order, same_track, step, track_id, frame_id = rows.order, rows.same_track, rows.step, rows.track_id, rows.frame_id
    dup = same_track & (step == 0)
    if dup.any():
        i = order[1:][np.argmax(dup)]
        raise TrackFileError(
            f"{source}: {source.row(i)}: duplicate (track_id, frame_id) = ({track_id[i]}, {frame_id[i]})"
        )
    back = same_track & (step < 0)
    if back.any():
        i = order[1:][np.argmax(back)]
        raise TrackFileError(
            f"{source}: {source.row(i)}: frame_id {frame_id[i]} of track {track_id[i]} is not after the "
            "previous frame of that track (frames must increase inside a track)"
        )


def _stride(steps: np.ndarray) -> int:
    """The sampling step of the frame ids: > 1 only when every step inside every track is a multiple of it
    and the most common step is it (every other frame missing everywhere, not a few gaps)."""
    if len(steps) == 0:
        return 1
    common = int(np.bincount(np.minimum(steps, 1000)).argmax())
    return common if common > 1 and not (steps % common).any() else 1


def _check_timestamps(source: _Where, rows: _TrackOrder, timestamp: np.ndarray, known: float | None = None) -> float:
    """The frame interval (ms, whole where the clock is: 33.33... at 30 Hz, whose timestamps are rounded to
    the ms; ``known`` where the source states it); refuses timestamps more than 1 ms off it, within a track
    or between tracks."""
    order, same_track, track_id, frame_id = rows.order, rows.same_track, rows.track_id, rows.frame_id
    ts_sorted = timestamp[order]
    frames = frame_id[order]
    last = np.r_[~same_track, True]  # last row of each track
    first = np.r_[True, ~same_track]
    span = frames[last] - frames[first]
    long = span > 0  # over a whole track, 1 ms of clock jitter cannot move the interval
    ratio = (ts_sorted[last] - ts_sorted[first])[long] / span[long]
    estimate = float(np.median(ratio)) if long.any() else 100.0
    interval = estimate if known is None else float(known)
    if interval <= 0:
        raise TrackFileError(f"{source}: timestamps do not increase with frames")
    # a whole number of ms unless the clock says otherwise over the longest track (rounding moves it < 1 ms)
    longest = int(span.max()) if len(span) else 0
    if known is None and (abs(interval - round(interval)) * max(longest, 1) < 1 or longest < 2):
        interval = round(interval)  # an int, as the timestamps are
    elif interval == round(interval):
        interval = round(interval)
    offset = np.round(ts_sorted - frames * interval).astype(np.int64)  # one value per recording, within jitter
    values, counts = np.unique(offset, return_counts=True)
    reference = int(values[np.argmax(counts)])  # the most common: one odd track cannot move it
    off = np.abs(offset - reference) > TIMESTAMP_TOLERANCE_MS
    if off.any():
        k = int(np.argmax(off))
        i = order[k]
        if k > 0 and same_track[k - 1] and abs(offset[k] - offset[k - 1]) > TIMESTAMP_TOLERANCE_MS:
            raise TrackFileError(
                f"{source}: {source.row(i)}, column timestamp_ms: {timestamp[i]} is off the recording's frame "
                f"interval of {interval:g} ms"
            )
        raise TrackFileError(
            f"{source}: {source.row(i)}, column timestamp_ms: track {track_id[i]} is {int(offset[k] - reference)} ms "
            f"off the other tracks (frame {frame_id[i]} at {timestamp[i]} ms, the recording puts it at "
            f"{round(reference + frame_id[i] * interval)} ms)"
        )
    return interval


def _piece_ids(track_id: np.ndarray, order: np.ndarray, starts: np.ndarray, int_ids: bool) -> list:
    """One id per segment: the track's own id, then ``<id>#k`` for pieces after gaps, never a taken name."""
    taken = set(np.unique(track_id).tolist())
    ids: list = []
    pieces: dict[str, int] = {}
    for s in starts.tolist():
        tid = str(track_id[order[s]])
        if tid not in pieces:
            pieces[tid] = 0
            ids.append(int(tid) if int_ids else tid)
            continue
        k = pieces[tid] + 1
        while f"{tid}#{k}" in taken:
            k += 1
        pieces[tid] = k
        taken.add(f"{tid}#{k}")
        ids.append(f"{tid}#{k}")
    return ids


def _check_values(source: _Where, floats: dict[str, np.ndarray], track_id: np.ndarray) -> None:
    """Errors for values no recording can hold: coordinates off the Earth, negative sizes."""
    for name in ("x", "y"):
        bad = np.abs(floats[name]) > MAX_COORDINATE_M
        if bad.any():
            i = int(np.argmax(bad))
            raise TrackFileError(
                f"{source}: {source.row(i)}, column {name} (track {track_id[i]}): {floats[name][i]:g} m is not a "
                f"coordinate (|{name}| above {MAX_COORDINATE_M:g} m)"
            )
    for name in ("vx", "vy"):
        bad = np.abs(floats[name]) > 1e4
        if bad.any():
            i = int(np.argmax(bad))
            raise TrackFileError(
                f"{source}: {source.row(i)}, column {name} (track {track_id[i]}): "
                f"{floats[name][i]:g} m/s is not a speed"
            )
    for name in ("length", "width"):
        bad = floats[name] <= 0
        if bad.any():
            i = int(np.argmax(bad))
            raise TrackFileError(
                f"{source}: {source.row(i)}, column {name} (track {track_id[i]}): {floats[name][i]:g} m is not a size"
            )


def _plausibility(tracks: Tracks, found: list[str], order: np.ndarray, source: _Where) -> None:
    """Warnings for input that reads but is probably wrong; each names a track and the input's row."""
    row_of = lambda i: f"{source.row(int(order[i]))}, track {tracks.track_id[i]}"  # noqa: E731
    speed = np.hypot(tracks.vx, tracks.vy)
    if (speed > MAX_SPEED_MPS).any():
        i = int(np.argmax(speed))
        _warn(found, f"{source}: speed {speed[i]:.0f} m/s above {MAX_SPEED_MPS:g} m/s ({row_of(i)})")
    step = np.hypot(np.diff(tracks.x), np.diff(tracks.y)) / (tracks.frame_interval_ms / 1000)
    inside = np.ones(len(tracks) - 1 if len(tracks) else 0, dtype=bool)
    inside[tracks.segments[:-1, 1] - 1] = False  # no step across two tracks
    jumps = step * inside > MAX_SPEED_MPS
    if jumps.any():
        i = int(np.argmax(step * inside)) + 1
        _warn(
            found,
            f"{source}: a jump of {step[i - 1] * tracks.frame_interval_ms / 1000:.0f} m in one frame ({row_of(i)})",
        )
    for name in ("length", "width"):
        values = getattr(tracks, name)
        if (values > MAX_LENGTH_M).any():
            i = int(np.nanargmax(values))
            _warn(found, f"{source}: {name} {values[i]:g} m above {MAX_LENGTH_M:g} m ({row_of(i)})")
    psi = tracks.psi_rad
    if (np.abs(psi) > 2 * np.pi + 1e-6).any():
        i = int(np.argmax(np.abs(psi)))
        _warn(found, f"{source}: heading {psi[i]:g} outside ±2π: degrees in psi_rad? ({row_of(i)})")
    if np.isfinite(tracks.width).any() and np.isfinite(tracks.length).any():
        w, ln = np.nanmedian(tracks.width), np.nanmedian(tracks.length)
        if w > ln:
            _warn(found, f"{source}: median width {w:.2f} m above median length {ln:.2f} m: width and length swapped?")
    first_types = tracks.agent_type[tracks.segments[:, 0]]
    seen = sorted(set(first_types.tolist()))
    known = tracks.vehicle_types | NON_VEHICLE_TYPES
    unknown = [t for t in seen if t.lower() not in known]
    if not tracks.is_vehicle.any():
        _warn(
            found,
            f"{source}: no vehicle among the agent types {', '.join(map(repr, seen))}; "
            "name yours with --agent-types (agent_types=...)",
        )
    elif unknown:
        _warn(
            found,
            f"{source}: agent types {', '.join(map(repr, unknown))} are not vehicles to IDE-Net and are "
            "not paired; add them with --agent-types (agent_types=...)",
        )


def as_tracks(tracks: Tracks | Mapping[str, object] | str | os.PathLike) -> Tracks:
    """Accept what users naturally have: a :class:`Tracks`, a path, or a table (dict, DataFrame, Arrow)."""
    if isinstance(tracks, Tracks):
        return tracks
    if isinstance(tracks, str | os.PathLike):
        return load_tracks(tracks)
    return tracks_from_columns(tracks)


__all__ = [
    "VEHICLE_TYPES",
    "TrackFileError",
    "TrackWarning",
    "Tracks",
    "as_tracks",
    "load_tracks",
    "tracks_from_columns",
    "whole_numbers",
]
