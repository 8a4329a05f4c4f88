"""Reading INTERACTION track files into columnar numpy arrays.

The reader is numpy-only because both the torch-free SDK and training need it. It accepts the dataset's
``vehicle_tracks_NNN.csv`` and ``pedestrian_tracks_NNN.csv`` forms (plain or ``.gz``), columns in any
order, extra columns ignored, and rejects bad input with a :class:`TrackFileError` that names the file,
row and column, so that a user mistake never surfaces as a traceback from deep inside the tool.

Gaps: a track whose frames jump (e.g. 10, 11, 15) is split into separate tracks at every gap; the pieces
after the first are named ``<id>#1``, ``<id>#2``... Interpolating across a gap would invent motion that
the labelling rules and the network would then treat as observed; INTERACTION itself has no gaps.
"""

from __future__ import annotations

import csv
import gzip
import io
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REQUIRED_COLUMNS = ("track_id", "frame_id", "timestamp_ms", "x", "y", "vx", "vy")
OPTIONAL_COLUMNS = ("agent_type", "psi_rad", "length", "width")
FLOAT_COLUMNS = ("x", "y", "vx", "vy", "psi_rad", "length", "width")
FINITE_COLUMNS = ("x", "y", "vx", "vy")
VEHICLE_TYPES = frozenset({"car", "truck", "bus", "motorcycle", "vehicle"})


class TrackFileError(ValueError):
    """Input that is not a valid track file; the message names file, row and column."""


@dataclass(frozen=True)
class Tracks:
    """All rows of one recording, sorted by track then frame; one array per column.

    ``segments`` holds, for every track, the ``[begin, end)`` row range of its rows, so a track's
    frames are ``frame_id[begin:end]`` (strictly consecutive).
    """

    source: str
    track_id: np.ndarray  # str, one per row
    frame_id: np.ndarray  # int64
    timestamp_ms: np.ndarray  # int64
    agent_type: np.ndarray  # str
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    psi_rad: np.ndarray  # NaN where the file has none (pedestrians): filled from the velocity
    length: np.ndarray
    width: np.ndarray
    frame_interval_ms: int
    ids: tuple[str, ...]  # one per track, in row order
    segments: np.ndarray  # [n_tracks, 2] row ranges

    def __len__(self) -> int:
        return len(self.frame_id)

    @property
    def is_vehicle(self) -> np.ndarray:
        """Per track: whether the track is a vehicle (pedestrians and bicycles are not paired)."""
        first = self.segments[:, 0]
        return np.array([t in VEHICLE_TYPES for t in self.agent_type[first]], dtype=bool)

    def timestamp_of(self, frame: int) -> int:
        """Timestamp of a frame, from the recording's fixed frame interval."""
        return int(self._ts_offset + frame * self.frame_interval_ms)

    @property
    def _ts_offset(self) -> int:
        return int(self.timestamp_ms[0] - self.frame_id[0] * self.frame_interval_ms) if len(self) else 0


def _open_text(path: Path) -> io.TextIOBase:
    if path.suffix == ".gz":
        return io.TextIOWrapper(gzip.open(path, "rb"), encoding="utf-8", newline="")
    return open(path, encoding="utf-8", newline="")


def load_tracks(path: str | os.PathLike) -> Tracks:
    """Read one INTERACTION track file (``.csv`` or ``.csv.gz``).

    Raises :class:`TrackFileError` for anything that is not a well-formed track file.
    """
    path = Path(path)
    if not path.is_file():
        raise TrackFileError(f"{path}: no such file")
    try:
        with _open_text(path) as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, EOFError, csv.Error) as err:
        raise TrackFileError(f"{path}: not a readable CSV track file ({err})") from None
    if not rows:
        raise TrackFileError(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    if not body:
        raise TrackFileError(f"{path}: no data rows below the header")
    index = {name: i for i, name in enumerate(header)}
    missing = [c for c in REQUIRED_COLUMNS if c not in index]
    if missing:
        raise TrackFileError(f"{path}: missing column(s) {', '.join(missing)} (header: {','.join(header)})")
    width = len(header)
    for r, row in enumerate(body):
        if len(row) != width:
            raise TrackFileError(f"{path}: row {r + 2} has {len(row)} fields, the header has {width}")
    table = np.array(body, dtype=str)
    columns = {name: table[:, index[name]] for name in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS) if name in index}
    return tracks_from_columns(columns, source=str(path))


def _numeric(source: str, name: str, values: np.ndarray, dtype: type) -> np.ndarray:
    try:
        out = np.asarray(values).astype(np.float64)
    except (ValueError, TypeError):
        for i, v in enumerate(np.asarray(values, dtype=str)):
            try:
                float(v)
            except ValueError:
                raise TrackFileError(f"{source}: row {i + 2}, column {name}: {str(v)!r} is not a number") from None
        raise TrackFileError(f"{source}: column {name} is not numeric") from None
    if dtype is np.int64:
        bad = ~np.isfinite(out) | (out != np.round(out))
        if bad.any():
            i = int(np.argmax(bad))
            raise TrackFileError(f"{source}: row {i + 2}, column {name}: {str(values[i])!r} is not an integer")
        return out.astype(np.int64)
    return out


def tracks_from_columns(columns: Mapping[str, object], source: str = "<tracks>") -> Tracks:
    """Build validated :class:`Tracks` from a mapping of INTERACTION column names to arrays.

    Works with a dict of lists/arrays or a pandas DataFrame (anything indexable by column name) without
    importing pandas. Rows of different tracks may interleave (tracks keep the order of their first
    row); inside one track frames must increase. The result is sorted by track then frame.
    """
    names = set(columns.keys()) if hasattr(columns, "keys") else set(columns)
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise TrackFileError(f"{source}: missing column(s) {', '.join(missing)}")
    raw_ids = np.asarray(columns["track_id"])
    n = len(raw_ids)
    if n == 0:
        raise TrackFileError(f"{source}: no rows")
    track_id = np.char.strip(raw_ids.astype(str))
    frame_id = _numeric(source, "frame_id", np.asarray(columns["frame_id"]), np.int64)
    timestamp = _numeric(source, "timestamp_ms", np.asarray(columns["timestamp_ms"]), np.int64)
    floats = {}
    for name in FLOAT_COLUMNS:
        if name in names:
            floats[name] = _numeric(source, name, np.asarray(columns[name]), np.float64)
        else:
            floats[name] = np.full(n, np.nan)
    for name in FINITE_COLUMNS:
        bad = ~np.isfinite(floats[name])
        if bad.any():
            i = int(np.argmax(bad))
            raise TrackFileError(f"{source}: row {i + 2}, column {name}: {floats[name][i]} is not finite")
    if "agent_type" in names:
        agent_type = np.char.strip(np.asarray(columns["agent_type"]).astype(str))
    else:  # the pedestrian files carry no psi/length/width; ids like "P1" mark them
        agent_type = np.where(np.char.startswith(track_id, "P"), "pedestrian/bicycle", "car")

    # Keep the file's track order (first appearance) and check frames within each track.
    _, first_row, inverse = np.unique(track_id, return_index=True, return_inverse=True)
    track_rank = np.argsort(np.argsort(first_row))[inverse]
    order = np.lexsort((np.arange(n), track_rank))  # stable: file order inside a track
    rank_sorted = track_rank[order]
    frames_sorted = frame_id[order]
    same_track = rank_sorted[1:] == rank_sorted[:-1]
    step = np.diff(frames_sorted)
    dup = same_track & (step == 0)
    if dup.any():
        i = order[1:][np.argmax(dup)]
        raise TrackFileError(
            f"{source}: row {i + 2}: duplicate (track_id, frame_id) = ({track_id[i]}, {frame_id[i]})"
        )
    back = same_track & (step < 0)
    if back.any():
        i = order[1:][np.argmax(back)]
        raise TrackFileError(
            f"{source}: row {i + 2}: frame_id {frame_id[i]} of track {track_id[i]} is not after the "
            "previous frame of that track (frames must increase inside a track)"
        )

    ts_step = np.diff(timestamp[order])[same_track]
    fr_step = step[same_track]
    interval = int(np.median(ts_step / fr_step)) if len(fr_step) else 100
    if interval <= 0:
        raise TrackFileError(f"{source}: timestamps do not increase with frames")
    off = same_track & (np.diff(timestamp[order]) != step * interval)
    if off.any():
        i = order[1:][np.argmax(off)]
        raise TrackFileError(
            f"{source}: row {i + 2}, column timestamp_ms: {timestamp[i]} is off the recording's frame "
            f"interval of {interval} ms"
        )

    # Split tracks at gaps: a new segment starts at a new track or a frame jump.
    starts = np.flatnonzero(np.r_[True, ~same_track | (step != 1)])
    ends = np.r_[starts[1:], n]
    ids: list[str] = []
    piece_of_track: dict[str, int] = {}
    for s in starts:
        tid = str(track_id[order[s]])
        k = piece_of_track.get(tid, 0)
        piece_of_track[tid] = k + 1
        ids.append(tid if k == 0 else f"{tid}#{k}")
    row_ids = np.repeat(np.array(ids, dtype=str), ends - starts)

    psi = floats["psi_rad"][order]
    no_psi = ~np.isfinite(psi)
    psi[no_psi] = np.arctan2(floats["vy"][order][no_psi], floats["vx"][order][no_psi])
    return Tracks(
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
        frame_interval_ms=interval,
        ids=tuple(ids),
        segments=np.stack([starts, ends], axis=1).astype(np.int64),
    )


def as_tracks(tracks: Tracks | Mapping[str, object] | str | os.PathLike) -> Tracks:
    """Accept what users naturally have: a :class:`Tracks`, a path, or a column mapping/DataFrame."""
    if isinstance(tracks, Tracks):
        return tracks
    if isinstance(tracks, str | os.PathLike):
        return load_tracks(tracks)
    return tracks_from_columns(tracks)
