"""Per-pair tagging results as plain dataclasses, and the decisions drawn from the network's probabilities.

Decisions (thresholds come from the model file):

* ``interacting``: ``p_interacting > whether_threshold``;
* the window: inside an interacting pair, the longest run of consecutive frames with
  ``p_when > when_threshold`` (the earliest on ties). An interacting pair with no such frame has no
  window and an empty pattern: the heads disagree and we do not invent a window;
* the per-frame type: the most probable type on frames inside the window, ``None`` elsewhere;
* the pattern: the window's types in order of appearance, consecutive repeats merged, joined by ``>``
  (``caution>yielding``, ``noticing>caution``).

Tables come out as row dicts (:meth:`TagResults.to_rows`, :meth:`TagResults.frame_rows`), as numpy columns
(:meth:`TagResults.event_table`, :meth:`TagResults.frame_table`), or as a pandas/pyarrow table
(:meth:`TagResults.to_pandas`, :meth:`TagResults.to_arrow`: those libraries are imported only there).
Results of an INTERACTION case file carry a ``case_id`` column in front of every table.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np

#: Columns of :meth:`TagResults.to_rows`, the events table.
EVENT_COLUMNS = (
    "track_id_1",
    "track_id_2",
    "interacting",
    "p_interacting",
    "start_frame",
    "end_frame",
    "start_timestamp_ms",
    "end_timestamp_ms",
    "pattern",
)


def frame_columns(type_names: Sequence[str]) -> tuple[str, ...]:
    """Columns of :meth:`TagResults.frame_rows`, the frames table, for a model's type names.

    Args:
        type_names: the model's type names in output order (:attr:`ModelInfo.type_names`).

    Returns:
        The column names: ids, frame and time, ``p_when``, one ``p_<type>`` per type in order, then
        ``type``. Without ``case_id``: :attr:`TagResults.frame_columns` puts it first for a case file.

    Example:
        >>> frame_columns(("caution", "yielding"))
        ('track_id_1', 'track_id_2', 'frame_id', 'timestamp_ms', 'p_when', 'p_caution', 'p_yielding', 'type')
    """
    return ("track_id_1", "track_id_2", "frame_id", "timestamp_ms", "p_when", *(f"p_{t}" for t in type_names), "type")


@dataclass(frozen=True)
class Window:
    """The predicted interaction window, inclusive at both ends.

    Attributes:
        start_frame: the window's first frame, as the input's frame id.
        end_frame: its last frame (inclusive), as the input's frame id.
        start_timestamp_ms: the time of ``start_frame`` (ms, on the input's clock).
        end_timestamp_ms: the time of ``end_frame`` (ms).

    Example:
        >>> Window(10, 39, 1000, 3900).duration_s
        2.9
    """

    start_frame: int
    end_frame: int
    start_timestamp_ms: int
    end_timestamp_ms: int

    @property
    def duration_s(self) -> float:
        """Seconds from the first frame's timestamp to the last's (0 for a one-frame window)."""
        return (self.end_timestamp_ms - self.start_timestamp_ms) / 1000.0

    def iou(self, other: Window) -> float:
        """Intersection over union of the two windows' frames (the paper's *when* score, IoU > 0.6)."""
        return window_iou((self.start_frame, self.end_frame), (other.start_frame, other.end_frame))


def window_iou(a: tuple[int, int], b: tuple[int, int]) -> float:
    """IoU of two inclusive (start, end) windows of steps or frames, any sign. The step windows' "no window",
    (-1, -1), overlaps no window of steps (IoU 0)."""
    inter = min(a[1], b[1]) - max(a[0], b[0]) + 1
    union = max(a[1], b[1]) - min(a[0], b[0]) + 1
    return max(inter, 0) / union


@dataclass(frozen=True)
class PairResult:
    """Everything IDE-Net says about one pair over its common frames.

    ``pruned`` pairs never came within the model's proximity distance: they are reported not interacting
    without running the network, so their ``p_when`` is 0 and their ``p_types`` are NaN (not computed).

    Attributes:
        track_id_1: the first track's id, as the input's ids (int, or str for text ids and gap pieces).
        track_id_2: the second track's id.
        frames: int64 ``[T]``, the input's frame ids of the ``T`` common frames (consecutive unless the
            input was resampled or sampled every k-th frame).
        timestamps_ms: int64 ``[T]``, the time of each frame (ms, on the input's clock).
        p_interacting: the network's probability that the pair interacts (0 when pruned).
        interacting: ``p_interacting`` above the model's ``whether_threshold``.
        window: the predicted interaction window, or None (not interacting, or no frame above
            ``when_threshold``).
        p_when: float32 ``[T]``, per frame the probability of lying inside the window.
        p_types: float32 ``[T, C]``, per frame the probability of each of the ``C`` types, columns in
            ``type_names`` order.
        type_names: the model's ``C`` type names.
        types: ``T`` entries: the most probable type on frames inside the window, None elsewhere.
        pattern: the window's types in order, repeats merged (``caution>yielding``); ``""`` without a window.
        min_distance_m: the pair's closest approach over its common frames (m).
        pruned: True when the network did not run (closest approach above ``proximity_m``).
        case_id: the case of an INTERACTION case file, else None.
    """

    track_id_1: object
    track_id_2: object
    frames: np.ndarray
    timestamps_ms: np.ndarray
    p_interacting: float
    interacting: bool
    window: Window | None
    p_when: np.ndarray
    p_types: np.ndarray
    type_names: tuple[str, ...]
    types: tuple[str | None, ...]
    pattern: str
    min_distance_m: float
    pruned: bool
    case_id: object = None

    def __repr__(self) -> str:
        w = self.window
        window = f", window {w.start_frame}-{w.end_frame}, {self.pattern or '-'}" if w else ""
        case = f"case {self.case_id}, " if self.case_id is not None else ""
        return (
            f"PairResult({case}{self.track_id_1!r}-{self.track_id_2!r}: "
            f"{'interacting' if self.interacting else 'not interacting'} p={self.p_interacting:.3f}, "
            f"{len(self.frames)} frames{window})"
        )

    def to_row(self) -> dict:
        """One events-table row (:data:`EVENT_COLUMNS`, ``case_id`` first when set); window fields are None
        without a window."""
        w = self.window
        case = {"case_id": self.case_id} if self.case_id is not None else {}
        return case | {
            "track_id_1": self.track_id_1,
            "track_id_2": self.track_id_2,
            "interacting": self.interacting,
            "p_interacting": round(self.p_interacting, 4),
            "start_frame": w.start_frame if w else None,
            "end_frame": w.end_frame if w else None,
            "start_timestamp_ms": w.start_timestamp_ms if w else None,
            "end_timestamp_ms": w.end_timestamp_ms if w else None,
            "pattern": self.pattern,
        }

    def frame_rows(self) -> list[dict]:
        """One row per frame (:func:`frame_columns`); NaN type probabilities of pruned pairs become None."""
        names = [f"p_{t}" for t in self.type_names]
        probs = np.round(self.p_types.astype(np.float64), 4).tolist()
        when = np.round(self.p_when.astype(np.float64), 4).tolist()
        case = {"case_id": self.case_id} if self.case_id is not None else {}
        rows = []
        for i, frame in enumerate(self.frames.tolist()):
            row = case | {
                "track_id_1": self.track_id_1,
                "track_id_2": self.track_id_2,
                "frame_id": frame,
                "timestamp_ms": int(self.timestamps_ms[i]),
                "p_when": when[i],
            }
            row.update((n, None if math.isnan(p) else p) for n, p in zip(names, probs[i], strict=True))
            row["type"] = self.types[i]
            rows.append(row)
        return rows


@dataclass(frozen=True, repr=False)
class TagResults:
    """The results of one tagging call, in pair order; iterate it or turn it into tables.

    Attributes:
        source: the recording tagged (its path, or the ``source`` name of a table).
        model_version: :attr:`ModelInfo.model_version` of the model that tagged it.
        type_names: the model's type names, in output order (the ``p_<type>`` columns).
        pairs: one :class:`PairResult` per pair, in pair order (case by case for a case file).
        warnings: the reader's and resampler's (also sent to stderr as :class:`TrackWarning`).
        skipped: the requested pairs that could not be tagged, as ``(track_id_1, track_id_2, reason)``.

    Example:
        >>> results = tag_pairs("vehicle_tracks_000.csv.gz")  # doctest: +SKIP
        >>> rows = results.to_rows()  # doctest: +SKIP
        >>> df = results.to_pandas(frames=True)  # doctest: +SKIP
    """

    source: str
    model_version: str
    type_names: tuple[str, ...]
    pairs: tuple[PairResult, ...]
    warnings: tuple[str, ...] = ()
    skipped: tuple[tuple[object, object, str], ...] = ()

    def __iter__(self) -> Iterator[PairResult]:
        return iter(self.pairs)

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, i: int) -> PairResult:
        return self.pairs[i]

    def __repr__(self) -> str:
        extra = f", {len(self.skipped)} skipped" if self.skipped else ""
        return (
            f"TagResults({self.source!r}: {len(self)} pairs, {len(self.interacting)} interacting{extra}, "
            f"{len(self.warnings)} warnings, model {self.model_version})"
        )

    @property
    def metadata(self) -> dict:
        """What produced these results: source, model, type names, warnings and skipped pairs."""
        return {
            "source": self.source,
            "model_version": self.model_version,
            "type_names": list(self.type_names),
            "warnings": list(self.warnings),
            "skipped": [list(s) for s in self.skipped],
        }

    @property
    def has_cases(self) -> bool:
        """Whether any pair comes from a case file (then every table has a ``case_id`` column first)."""
        return any(p.case_id is not None for p in self.pairs)

    @property
    def event_columns(self) -> tuple[str, ...]:
        """Columns of :meth:`to_rows`: :data:`EVENT_COLUMNS`, with ``case_id`` first for a case file."""
        return ("case_id", *EVENT_COLUMNS) if self.has_cases else EVENT_COLUMNS

    @property
    def frame_columns(self) -> tuple[str, ...]:
        """Columns of :meth:`frame_rows`, with ``case_id`` first for a case file."""
        columns = frame_columns(self.type_names)
        return ("case_id", *columns) if self.has_cases else columns

    @property
    def interacting(self) -> tuple[PairResult, ...]:
        """The interacting pairs, most confident first."""
        return tuple(sorted((p for p in self.pairs if p.interacting), key=lambda p: -p.p_interacting))

    def to_rows(self) -> list[dict]:
        """The events table: one dict per pair with keys :attr:`event_columns`."""
        return [p.to_row() for p in self.pairs]

    def frame_rows(self) -> list[dict]:
        """The frames table: one dict per pair and frame with keys :attr:`frame_columns`."""
        return [row for p in self.pairs for row in p.frame_rows()]

    def event_table(self) -> dict[str, np.ndarray]:
        """The events table as columns (numpy arrays; object arrays where a cell may be None)."""
        rows = self.to_rows()
        return {c: np.array([r[c] for r in rows], dtype=_EVENT_DTYPES.get(c, object)) for c in self.event_columns}

    def frame_table(self) -> dict[str, np.ndarray]:
        """The frames table as columns: one numpy array per column of :attr:`frame_columns`, built without a
        dict per row. Probabilities are float32 (NaN for the types of pruned pairs), ``type`` is an object
        array with None outside the window."""
        pairs = self.pairs
        n = np.array([len(p.frames) for p in pairs], dtype=np.int64)
        concat = lambda parts, dtype: np.concatenate(parts) if parts else np.empty(0, dtype)  # noqa: E731
        table: dict[str, np.ndarray] = {}
        if self.has_cases:
            table["case_id"] = np.repeat(np.array([p.case_id for p in pairs], dtype=object), n)
        table["track_id_1"] = np.repeat(_id_array([p.track_id_1 for p in pairs]), n)
        table["track_id_2"] = np.repeat(_id_array([p.track_id_2 for p in pairs]), n)
        table["frame_id"] = concat([p.frames for p in pairs], np.int64)
        table["timestamp_ms"] = concat([p.timestamps_ms for p in pairs], np.int64)
        table["p_when"] = concat([p.p_when for p in pairs], np.float32)
        probs = concat([p.p_types for p in pairs], np.float32).reshape(-1, len(self.type_names))
        for k, name in enumerate(self.type_names):
            table[f"p_{name}"] = probs[:, k]
        types = np.empty(int(n.sum()), dtype=object)
        types[:] = [t for p in pairs for t in p.types]
        table["type"] = types
        return table

    def to_pandas(self, frames: bool = False):
        """The events table (or with ``frames=True`` the frames table) as a pandas DataFrame."""
        import pandas as pd

        return pd.DataFrame(self.frame_table() if frames else self.event_table())

    def to_arrow(self, frames: bool = False):
        """The events table (or with ``frames=True`` the frames table) as a pyarrow Table."""
        import pyarrow as pa

        table = self.frame_table() if frames else self.event_table()
        return pa.table({c: pa.array(_one_type(v) if v.dtype == object else v) for c, v in table.items()})

    def with_case(self, case_id: object) -> TagResults:
        """These results with every pair marked as belonging to ``case_id``."""
        return replace(self, pairs=tuple(replace(p, case_id=case_id) for p in self.pairs))

    @classmethod
    def concat(cls, source: str, parts: Sequence[TagResults], warnings: Sequence[str] = ()) -> TagResults:
        """One result of several (the cases of a case file), in order."""
        first = parts[0]
        return cls(
            source,
            first.model_version,
            first.type_names,
            tuple(p for part in parts for p in part.pairs),
            tuple(dict.fromkeys([*warnings, *(w for part in parts for w in part.warnings)])),
            tuple(s for part in parts for s in part.skipped),
        )


def _one_type(values: np.ndarray) -> list:
    """An object column as a list Arrow can type: integer ids beside a gap piece's ``"2#1"`` all as text,
    as the Parquet writer stores them."""
    items = values.tolist()
    if len({type(v) for v in items if v is not None}) > 1:
        return [None if v is None else str(v) for v in items]
    return items


_EVENT_DTYPES = {"interacting": bool, "p_interacting": np.float64}


def _id_array(ids: list) -> np.ndarray:
    """Ids as int64 when all are ints (the input's integer ids), else as an object array."""
    if ids and all(isinstance(i, int) for i in ids):
        return np.array(ids, dtype=np.int64)
    out = np.empty(len(ids), dtype=object)
    out[:] = ids
    return out


def longest_run(above: np.ndarray) -> tuple[int, int] | None:
    """``[start, end]`` (inclusive) of the longest run of True in ``above``, earliest on ties; None if none."""
    edges = np.diff(np.r_[0, above.astype(np.int8), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if len(starts) == 0:
        return None
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k]) - 1


def pattern_of(types: Sequence[str | None]) -> str:
    """Types in order of appearance, consecutive repeats merged: ``caution>noticing>yielding``."""
    seq: list[str] = []
    for t in types:
        if t is not None and (not seq or seq[-1] != t):
            seq.append(t)
    return ">".join(seq)
