"""Readers for the trajectory datasets IDE-Net tags, chosen by the file's name and columns.

Each dataset's layout is known here and nowhere else; every reader ends in
:func:`idenet_infer.tracks.tracks_from_columns`, so all of them share one set of checks and warnings.

* INTERACTION recordings (``vehicle_tracks_NNN.csv[.gz]``): the dataset's own columns.
* INTERACTION v1.2 case files (a ``case_id`` column; 4 s cases of the prediction challenge): every case is
  a recording of its own (:class:`Cases`); pedestrian and bicycle rows may leave ``psi_rad``, ``length`` and
  ``width`` empty.
* levelXdata highD, inD, rounD, exiD (``XX_tracks.csv`` beside ``XX_tracksMeta.csv`` with each track's class
  and size, and ``XX_recordingMeta.csv`` with ``frameRate``): heading in degrees (inD/rounD/exiD) or from
  the velocity (highD); highD's ``x, y`` are the bounding box's corner and its ``width``/``height`` are the
  box's extent along x/y, i.e. a vehicle's length and width.
* Argoverse 2 motion forecasting (``scenario_<id>.parquet``, 10 Hz, ``timestep`` instead of timestamps:
  ``timestamp_ms = 100 * timestep``): needs pyarrow (extra ``idenet[parquet]``), imported only here.
"""

from __future__ import annotations

import csv
import gzip
import math
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from idenet_infer import track_csv
from idenet_infer.track_csv import csv_lines, read_csv_columns, read_header, read_interaction_csv
from idenet_infer.tracks import (
    REQUIRED_COLUMNS,
    TrackFileError,
    Tracks,
    TrackWarning,
    tracks_from_columns,
    whole_numbers,
)

#: Argoverse 2 scenarios are sampled at 10 Hz.
AV2_FRAME_INTERVAL_MS = 100
#: Argoverse 2 object types as the vehicle classes of :data:`idenet_infer.tracks.VEHICLE_TYPES`.
AV2_TYPES = {"motorcyclist": "motorcycle"}
LEVELX_META_SUFFIXES = ("_tracksMeta.csv", "_recordingMeta.csv", "_tracksMeta.csv.gz", "_recordingMeta.csv.gz")


@dataclass(frozen=True, repr=False)
class Cases:
    """The cases of an INTERACTION v1.2 case file, each tagged as a recording of its own."""

    source: str
    case_ids: tuple  # int where the file's ids are whole numbers
    tracks: tuple[Tracks, ...]
    warnings: tuple[str, ...] = ()

    def __iter__(self) -> Iterator[tuple[object, Tracks]]:
        return iter(zip(self.case_ids, self.tracks, strict=True))

    def __len__(self) -> int:
        return sum(len(t) for t in self.tracks)

    @property
    def ids(self) -> tuple:
        """Track ids of all cases (a track id may recur in several cases)."""
        return tuple(i for t in self.tracks for i in t.ids)

    def __repr__(self) -> str:
        return f"Cases({self.source!r}: {len(self.tracks)} cases, {len(self)} rows, {len(self.warnings)} warnings)"


def is_meta_file(path: Path) -> bool:
    """levelXdata's per-track and per-recording meta files, which hold no trajectories."""
    return path.name.lower().endswith(tuple(s.lower() for s in LEVELX_META_SUFFIXES))


def read_recording(path: Path, *, agent_types: Iterable[str] = ()) -> Tracks | Cases:
    """The reader this file needs, by name and header (module docstring)."""
    if path.suffix.lower() == ".parquet":
        return read_argoverse2(path, agent_types=agent_types)
    if is_meta_file(path):
        raise TrackFileError(f"{path}: a levelXdata meta file; give the {_levelx_stem(path)}_tracks.csv beside it")
    header = read_header(path)
    if "case_id" in header:
        return read_interaction_cases(path, agent_types=agent_types)
    if "xCenter" in header or ("xVelocity" in header and "laneId" in header):
        return read_levelx(path, agent_types=agent_types)
    columns = read_interaction_csv(path)
    return tracks_from_columns(columns, source=str(path), agent_types=agent_types, row_numbers=csv_lines(columns))


def read_interaction_cases(path: Path, *, agent_types: Iterable[str] = ()) -> Cases:
    """An INTERACTION v1.2 case file: one :class:`Tracks` per ``case_id``, in the file's order of cases."""
    columns = read_interaction_csv(path)
    case_text = columns.pop("case_id")
    values, first, inverse = np.unique(case_text, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rows_of = np.argsort(inverse, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(inverse, minlength=len(values)))]
    case_ids, tracks, seen = [], [], {}
    with warnings.catch_warnings(record=True) as caught:  # one line per kind of warning, not one per case
        warnings.simplefilter("always", TrackWarning)
        for k in order.tolist():
            rows = rows_of[bounds[k] : bounds[k + 1]]
            case_id = _whole(values[k])
            sub = {name: column[rows] for name, column in columns.items()}
            source, lines = f"{path} case {case_id}", rows + 2  # messages name the file's own lines
            tracks.append(tracks_from_columns(sub, source=source, agent_types=agent_types, row_numbers=lines))
            case_ids.append(case_id)
    for w in caught:
        text = str(w.message)
        kind = text.split(": ", 1)[-1]
        seen.setdefault(kind, text)
    found = tuple(seen.values())
    for message in found:
        warnings.warn(message, TrackWarning, stacklevel=3)
    return Cases(str(path), tuple(case_ids), tuple(tracks), found)


def _whole(text: str) -> object:
    try:
        number = float(text)
    except ValueError:
        return text
    return int(number) if number.is_integer() else text


def _beside(path: Path, name: str) -> Path:
    """The file ``name`` in ``path``'s folder, matched in any case (``01_tracksMeta.CSV`` beside
    ``01_tracks.CSV``) and gzipped or not; ``name`` itself when none is there (reading it then names the
    missing file)."""
    for wanted in (name, name + ".gz"):
        exact = path.with_name(wanted)
        if exact.is_file():
            return exact
        found = [p for p in path.parent.glob(f"{name.split('_')[0]}_*") if p.name.lower() == wanted.lower()]
        if len(found) == 1:
            return found[0]
    return path.with_name(name)


def _levelx_stem(path: Path) -> str:
    return path.name.split("_")[0]


def _read_meta(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        raise TrackFileError(f"{path}: not found; a levelXdata recording needs its meta files beside the tracks")
    opener = gzip.open if path.name.lower().endswith(".gz") else open
    try:
        with opener(path, "rt", encoding="utf-8-sig", newline="") as fh:
            return [row for row in csv.DictReader(fh) if row]
    except (OSError, UnicodeDecodeError, csv.Error) as err:  # gzip's BadGzipFile is an OSError
        raise TrackFileError(f"{path}: not a readable meta file ({err})") from None


def read_levelx(path: Path, *, agent_types: Iterable[str] = ()) -> Tracks:
    """A highD/inD/rounD/exiD ``XX_tracks.csv`` with its ``XX_tracksMeta.csv`` and ``XX_recordingMeta.csv``."""
    stem = _levelx_stem(path)
    recording_path, tracks_path = _beside(path, f"{stem}_recordingMeta.csv"), _beside(path, f"{stem}_tracksMeta.csv")
    recording_meta, tracks_meta = _read_meta(recording_path), _read_meta(tracks_path)
    try:
        frame_rate = float(recording_meta[0]["frameRate"])
    except (IndexError, KeyError, ValueError):
        raise TrackFileError(f"{recording_path}: no frameRate") from None
    if not 0 < frame_rate < math.inf:
        raise TrackFileError(f"{recording_path}: frameRate {frame_rate} is not a positive number")
    highd = "xCenter" not in read_header(path)
    id_column = "id" if highd else "trackId"
    if highd:  # bounding box corner and extent; no heading
        names = ("frame", id_column, "x", "y", "width", "height", "xVelocity", "yVelocity")
    else:
        names = ("frame", id_column, "xCenter", "yCenter", "heading", "width", "length", "xVelocity", "yVelocity")
    cols = read_csv_columns(path, names)
    classes = {}
    for row in tracks_meta:  # a short row reads None for the cells it lacks
        key, kind = row.get(id_column) or row.get("id"), (row.get("class") or "").strip()
        try:
            classes[int(float(key))] = kind  # type: ignore[arg-type]
        except (TypeError, ValueError):
            kind = ""
        if not kind:
            raise TrackFileError(f"{tracks_path}: rows need {id_column} and class")
    track_id = cols[id_column].astype(np.int64)
    frame = cols["frame"]
    timestamp = np.round(frame * (1000.0 / frame_rate))
    ids, rank = np.unique(track_id, return_inverse=True)
    unlisted = sorted(set(ids.tolist()) - classes.keys())
    agent_type = np.array([classes.get(int(t), "unknown") for t in ids], dtype=str)[rank.reshape(-1)]
    if highd:
        length, width = cols["width"], cols["height"]
        x, y = cols["x"] + length / 2, cols["y"] + width / 2
        psi = np.arctan2(cols["yVelocity"], cols["xVelocity"])
    else:
        x, y, length, width = cols["xCenter"], cols["yCenter"], cols["length"], cols["width"]
        psi = np.deg2rad(cols["heading"])
    # inD and rounD give pedestrians and bicycles size 0.0: no size, not a bad one
    length, width = (np.where(v > 0, v, np.nan) for v in (length, width))
    table = {
        "track_id": track_id,
        "frame_id": frame,
        "timestamp_ms": timestamp,
        "agent_type": agent_type,
        "x": x,
        "y": y,
        "vx": cols["xVelocity"],
        "vy": cols["yVelocity"],
        "psi_rad": psi,
        "length": length,
        "width": width,
    }
    interval = 1000 / frame_rate
    tracks = tracks_from_columns(
        table, source=str(path), agent_types=agent_types, frame_interval_ms=interval, row_numbers=csv_lines(cols)
    )
    if not unlisted:
        return tracks
    # "unknown" is no vehicle class: those tracks would never be paired, without a word
    shown = ", ".join(map(str, unlisted[:5])) + (", ..." if len(unlisted) > 5 else "")
    note = f"{path}: {len(unlisted)} tracks are not in {tracks_path.name} ({shown}): type unknown, not paired"
    warnings.warn(note, TrackWarning, stacklevel=3)
    return replace(tracks, warnings=(note, *tracks.warnings))


def read_argoverse2(path: Path, *, agent_types: Iterable[str] = ()) -> Tracks:
    """An Argoverse 2 motion-forecasting ``scenario_<id>.parquet`` (no sizes: cars get the default width)."""
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise TrackFileError(f"{path}: reading Parquet needs pyarrow: pip install 'idenet[parquet]'") from None
    wanted = ("track_id", "object_type", "timestep", "position_x", "position_y", "heading", "velocity_x", "velocity_y")
    track_csv.check_size(path)  # the limit of every track file, before reading
    try:
        table = pq.read_table(path)
    except Exception as err:  # pyarrow raises its own ArrowInvalid/OSError family for a foreign file
        raise TrackFileError(f"{path}: not a readable Parquet file ({str(err).splitlines()[0][:200]})") from None
    missing = [c for c in wanted if c not in table.column_names]
    if missing:
        raise TrackFileError(f"{path}: not an Argoverse 2 scenario: missing column(s) {', '.join(missing)}")
    col = {c: table.column(c).to_numpy(zero_copy_only=False) for c in wanted}
    for name in ("track_id", "timestep"):
        nulls = table.column(name).is_null().to_numpy(zero_copy_only=False)
        if nulls.any():
            raise TrackFileError(f"{path}: row {int(np.argmax(nulls))}, column {name}: empty")
    timestep = _whole_numbers(path, "timestep", col["timestep"])
    kinds = np.array([AV2_TYPES.get(str(t), str(t)) for t in col["object_type"]], dtype=str)
    columns = {
        "track_id": col["track_id"].astype(str),
        "frame_id": timestep,
        "timestamp_ms": timestep * AV2_FRAME_INTERVAL_MS,
        "agent_type": kinds,
        "x": col["position_x"],
        "y": col["position_y"],
        "vx": col["velocity_x"],
        "vy": col["velocity_y"],
        "psi_rad": col["heading"],
    }
    rows = np.arange(len(timestep))  # a table's rows from 0, as pyarrow and pandas count them
    return tracks_from_columns(columns, source=str(path), agent_types=agent_types, row_numbers=rows)


def _whole_numbers(path: Path, name: str, values: np.ndarray) -> np.ndarray:
    """``values`` as int64, refusing (with the table row) a value that is not a whole number (text too: a
    cast would raise without the file's name)."""
    try:
        numbers = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        numbers = np.array([_float_or_nan(v) for v in values], dtype=np.float64)
    return whole_numbers(numbers, values, lambda i: f"{path}: row {i}, column {name}")


def _float_or_nan(value: object) -> float:
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return float("nan")


__all__ = [
    "REQUIRED_COLUMNS",
    "Cases",
    "is_meta_file",
    "read_argoverse2",
    "read_interaction_cases",
    "read_levelx",
    "read_recording",
]
