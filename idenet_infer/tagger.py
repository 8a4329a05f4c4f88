"""Tagging pairs of a recording with an IDE-Net ONNX model on onnxruntime.

:class:`Tagger` holds one onnxruntime session; build it once and call :meth:`Tagger.tag` for every
recording. It is thread-safe: after construction it holds no mutable state, and onnxruntime documents
``InferenceSession.run`` as safe to call concurrently, so threads may share one Tagger (give each a
share of the cores with ``threads``, or use one Tagger per process).

Proximity pruning (``pairs=None`` only): a pair whose closest approach over its common frames exceeds the
model's ``proximity_m`` is reported not interacting without running the network. The distance is stored
in the model file by the export (60 m for the shipped model: every rule-positive pair in a sample of
15 recordings came within 52 m; see ``export/metadata.py``), so it travels with the labels the model
learnt from. Explicitly requested pairs always run the network.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnxruntime as ort

from idenet_infer.batching import length_buckets
from idenet_infer.errors import IdenetError, escaped
from idenet_infer.inventory import usable_pairs
from idenet_infer.model_info import INPUT_NAMES, OUTPUT_NAMES, ModelError, ModelInfo, check_no_external_data
from idenet_infer.pairs import (
    FEATURES,
    MIN_OVERLAP_S,
    Pairs,
    check_pairs,
    co_present_pairs,
    min_distance,
    overlap_frames,
    padded_batch,
)
from idenet_infer.readers import Cases
from idenet_infer.resample import to_interval
from idenet_infer.results import PairResult, TagResults, Window, longest_run, pattern_of
from idenet_infer.tracks import Tracks, as_tracks

#: The trained model that ships inside the package.
DEFAULT_MODEL = Path(__file__).resolve().parent / "model" / "idenet.onnx"
DEFAULT_BATCH_SIZE = 64
#: Padded steps per network call: bounds the activations of a batch of long pairs. One pair longer than
#: this still runs alone; the graph compares its steps block by block, so its memory grows with its length
#: only (peak 188 MB for a 30-minute pair, 504 MB for 2 hours: docs/BENCHMARKS.md).
DEFAULT_MAX_BATCH_STEPS = 4096
#: The most threads one session may use (onnxruntime takes a 32-bit count; no machine here has more cores).
MAX_THREADS = 1024
#: Exports before 75e6333 fail on a one-step batch (the first arc length was a slice of an empty step axis):
#: batches are padded (masked) to this, so that every model file this SDK can load runs one-step pairs.
_MIN_BATCH_STEPS = 2

TracksLike = Tracks | Cases | Mapping[str, object] | str | os.PathLike
PairsLike = Pairs | Iterable[tuple[object, object]] | None
Progress = Callable[[int, int], None]


class Tagger:
    """One onnxruntime session of an IDE-Net model and the decoding of its outputs: load once, tag many
    recordings (thread-safe; :func:`tag_pairs` keeps a few of these cached).

    Args:
        model: an exported IDE-Net ``.onnx``; ``None`` for the shipped model.
        threads: onnxruntime's intra-op threads, 1 to :data:`MAX_THREADS`.
        batch_size: pairs per network call.
        max_batch_steps: padded steps per network call (long pairs go in smaller batches).

    Raises:
        ModelError: the file is missing, unreadable, or not an IDE-Net graph this SDK can run.
        IdenetError: a bad ``threads``, ``batch_size`` or ``max_batch_steps``.

    Example:
        >>> tagger = Tagger(threads=2)  # doctest: +SKIP
        >>> results = tagger.tag("vehicle_tracks_000.csv.gz", pairs=[("12", "15")])  # doctest: +SKIP
    """

    def __init__(
        self,
        model: str | os.PathLike | None = None,
        *,
        threads: int = 1,
        batch_size: int = DEFAULT_BATCH_SIZE,
        max_batch_steps: int = DEFAULT_MAX_BATCH_STEPS,
    ) -> None:
        for name, value in (("threads", threads), ("batch_size", batch_size), ("max_batch_steps", max_batch_steps)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer):  # 2.5 would reach onnxruntime
                raise IdenetError(f"{name} must be a whole number, got {value!r}")
        if not 1 <= threads <= MAX_THREADS:
            raise IdenetError(f"threads must be from 1 to {MAX_THREADS}, got {threads}")
        if batch_size < 1 or max_batch_steps < 1:
            raise IdenetError("batch_size and max_batch_steps must be at least 1")
        path = Path(model) if model is not None else DEFAULT_MODEL
        if not path.is_file():
            raise ModelError(f"{path}: no such model file")
        self.path = path
        self.threads, self.batch_size, self.max_batch_steps = threads, batch_size, max_batch_steps
        model_bytes = _read_model(path)
        self.sha256 = hashlib.sha256(model_bytes).hexdigest()  # what folder mode ties its parts to
        self._session = _session(model_bytes, path, threads)
        self.info = ModelInfo.from_metadata(self._session.get_modelmeta().custom_metadata_map, str(path))
        inputs = tuple(i.name for i in self._session.get_inputs())
        outputs = tuple(o.name for o in self._session.get_outputs())
        if inputs != INPUT_NAMES or outputs != OUTPUT_NAMES:
            raise ModelError(f"{path}: graph maps {inputs} -> {outputs}, expected {INPUT_NAMES} -> {OUTPUT_NAMES}")
        if self.info.features != FEATURES:
            raise ModelError(f"{path}: model reads features {self.info.features}, this idenet_infer builds {FEATURES}")
        types = self._session.get_outputs()[OUTPUT_NAMES.index("p_what")].shape[-1]
        if isinstance(types, int) and types != len(self.type_names):  # else every batch would fail, or a pruned
            raise ModelError(  # recording write frames with the wrong columns
                f"{path}: metadata names {len(self.type_names)} types, the graph's p_what has {types}"
            )

    @property
    def type_names(self) -> tuple[str, ...]:
        return self.info.type_names

    def run(self, raw: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One network call on a padded batch: ``raw`` [B,T,2,F] float32, ``mask`` [B,T] bool ->
        ``p_whether`` [B], ``p_when`` [B,T], ``p_what`` [B,T,C]."""
        feeds = {"raw": np.ascontiguousarray(raw, dtype=np.float32), "mask": np.ascontiguousarray(mask, dtype=bool)}
        try:
            p_whether, p_when, p_what = self._session.run(list(OUTPUT_NAMES), feeds)
        except Exception as err:  # onnxruntime's own exception types: a graph that fails on valid input
            reason = (str(err).strip().splitlines() or [type(err).__name__])[0]
            raise ModelError(
                f"{self.path}: the model failed on a batch of shape {raw.shape} ({reason[:200]})"
            ) from None
        B, T = mask.shape
        expected = {"p_whether": (B,), "p_when": (B, T), "p_what": (B, T, len(self.type_names))}
        for name, value in zip(OUTPUT_NAMES, (p_whether, p_when, p_what), strict=True):
            if np.shape(value) != expected[name]:
                raise ModelError(
                    f"{self.path}: output {name} has shape {np.shape(value)}, expected {expected[name]} "
                    f"for a batch of {B} pairs x {T} steps"
                )
        return p_whether, p_when, p_what

    def tag(
        self,
        tracks: TracksLike,
        pairs: PairsLike = None,
        *,
        min_overlap_s: float = MIN_OVERLAP_S,
        progress: Progress | None = None,
    ) -> TagResults:
        """Tag ``pairs`` of a recording (see :func:`tag_pairs`); ``progress(done, total)`` is called after
        every network batch with counts of pairs (with cases: of cases)."""
        tracks = tracks if isinstance(tracks, Cases) else as_tracks(tracks)
        try:
            seconds = float(min_overlap_s)
        except (TypeError, ValueError):
            seconds = math.nan
        if not 0 <= seconds < math.inf:  # also rejects NaN
            raise IdenetError(f"min_overlap_s must be a finite number of seconds >= 0, got {min_overlap_s}")
        if isinstance(tracks, Cases):
            return self._tag_cases(tracks, pairs, seconds, progress)
        given = tracks
        tracks = to_interval(tracks, self.info.frame_interval_ms)  # results keep the input's frame ids
        if isinstance(pairs, Pairs):
            check_pairs(tracks, pairs, resampled_from=None if tracks is given else given.frame_interval_ms)
        min_frames = overlap_frames(seconds, tracks.frame_interval_ms)
        skipped: list[tuple[object, object, str]] = []
        if pairs is not None and not isinstance(pairs, Pairs):
            pairs, skipped = usable_pairs(tracks, pairs, min_frames, seconds)
        if pairs is None:
            chosen = co_present_pairs(tracks, min_frames)
            distance = min_distance(tracks, chosen)
            run = distance <= self.info.proximity_m
        else:
            chosen = pairs
            distance = min_distance(tracks, chosen)
            run = np.ones(len(chosen), dtype=bool)
        outputs = self._run_pairs(tracks, chosen.subset(run), progress)
        results = self._results(tracks, chosen, distance, run, outputs)
        return replace(results, warnings=tracks.warnings, skipped=tuple(skipped))

    def _tag_cases(self, cases: Cases, pairs: PairsLike, min_overlap_s: float, progress: Progress | None) -> TagResults:
        """Each case of a case file on its own (its pairs never meet another case's), ``case_id`` on each."""
        if pairs is not None:
            raise IdenetError(
                f"{cases.source}: a case file holds {len(cases.tracks)} cases; pairs= needs one recording"
            )
        parts = []
        for done, (case_id, tracks) in enumerate(cases, start=1):
            parts.append(self.tag(tracks, min_overlap_s=min_overlap_s).with_case(case_id))
            if progress is not None:
                progress(done, len(cases.tracks))
        return TagResults.concat(cases.source, parts, cases.warnings)

    def _run_pairs(
        self, tracks: Tracks, pairs: Pairs, progress: Progress | None
    ) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        """Network outputs per pair, batching pairs of similar length: one ``run`` per batch."""
        n = len(pairs)
        p_whether = np.zeros(n, dtype=np.float32)
        p_when: list[np.ndarray] = [np.empty(0, np.float32)] * n
        p_what: list[np.ndarray] = [np.empty((0, len(self.type_names)), np.float32)] * n
        done = 0
        for batch in length_buckets(pairs.n_frames, self.batch_size, self.max_batch_steps):
            sub = pairs.subset(batch)
            raw, mask = padded_batch(tracks, sub, max(_MIN_BATCH_STEPS, int(sub.n_frames.max())))
            whether, when, what = self.run(raw, mask)
            _check_finite(tracks, sub, mask, whether, when, what)
            p_whether[batch] = whether
            for row, i in enumerate(batch):
                length = int(sub.n_frames[row])
                p_when[i], p_what[i] = when[row, :length], what[row, :length]
            done += len(batch)
            if progress is not None:
                progress(done, n)
        return p_whether, p_when, p_what

    def _results(
        self,
        tracks: Tracks,
        pairs: Pairs,
        distance: np.ndarray,
        run: np.ndarray,
        outputs: tuple[np.ndarray, list[np.ndarray], list[np.ndarray]],
    ) -> TagResults:
        p_whether, p_when, p_what = outputs
        position = np.cumsum(run) - 1  # index among the pairs that ran the network
        clock = _Clock(tracks)
        n_types = len(self.type_names)
        results = []
        for i in range(len(pairs)):
            n = int(pairs.n_frames[i])
            if run[i]:
                k = int(position[i])
                probs = (float(p_whether[k]), p_when[k], p_what[k])
            else:  # read-only broadcast views: a pruned pair costs no memory per frame
                probs = (0.0, np.broadcast_to(_ZERO, (n,)), np.broadcast_to(_NAN, (n, n_types)))
            results.append(self._decode(tracks, pairs, clock, i, float(distance[i]), not run[i], *probs))
        return TagResults(tracks.source, self.info.model_version, self.type_names, tuple(results))

    def _decode(
        self,
        tracks: Tracks,
        pairs: Pairs,
        clock: _Clock,
        i: int,
        distance: float,
        pruned: bool,
        p_whether: float,
        p_when: np.ndarray,
        p_what: np.ndarray,
    ) -> PairResult:
        """The decisions of one pair (rules in :mod:`idenet_infer.results`)."""
        first, n = int(pairs.first_frame[i]), int(pairs.n_frames[i])
        frames, timestamps = clock.frames(first, n), clock.timestamps(first, n)  # the input's frame ids
        interacting = p_whether > self.info.whether_threshold
        run = longest_run(p_when > self.info.when_threshold) if interacting else None
        types: tuple[str | None, ...] = _nones(n)
        window = None
        if run is not None:
            s, e = run
            best = np.argmax(p_what[s : e + 1], axis=1)
            types = (*types[:s], *(self.type_names[c] for c in best.tolist()), *types[e + 1 :])
            window = Window(int(frames[s]), int(frames[e]), int(timestamps[s]), int(timestamps[e]))
        return PairResult(
            track_id_1=tracks.ids[int(pairs.a[i])],
            track_id_2=tracks.ids[int(pairs.b[i])],
            frames=frames,
            timestamps_ms=timestamps,
            p_interacting=p_whether,
            interacting=bool(interacting),
            window=window,
            p_when=p_when,
            p_types=p_what,
            type_names=self.type_names,
            types=types,
            pattern=pattern_of(types) if window is not None else "",
            min_distance_m=distance,
            pruned=pruned,
        )


_ZERO = np.zeros((), np.float32)
_NAN = np.full((), np.nan, np.float32)


@functools.lru_cache(maxsize=1024)
def _nones(n: int) -> tuple[None, ...]:
    """``(None,) * n``, shared between the pairs of one length (most of a recording's pairs have no window)."""
    return (None,) * n


class _Clock:
    """Frame ids (the input's own: :meth:`Tracks.input_frames`) and timestamps of the whole recording once;
    each pair's are read-only views into them."""

    def __init__(self, tracks: Tracks) -> None:
        self.first = int(tracks.frame_id.min()) if len(tracks) else 0
        last = int(tracks.frame_id.max()) if len(tracks) else 0
        steps = np.arange(last + 1 - self.first, dtype=np.int64)
        self._frames = tracks.input_frames(self.first + steps)
        self._timestamps = tracks.timestamps_of(self.first + steps)
        self._frames.setflags(write=False)
        self._timestamps.setflags(write=False)

    def frames(self, first: int, n: int) -> np.ndarray:
        return self._frames[first - self.first : first - self.first + n]

    def timestamps(self, first: int, n: int) -> np.ndarray:
        return self._timestamps[first - self.first : first - self.first + n]


def _check_finite(
    tracks: Tracks, pairs: Pairs, mask: np.ndarray, p_whether: np.ndarray, p_when: np.ndarray, p_what: np.ndarray
) -> None:
    """Never a NaN in a result: a pair whose probabilities are not finite is an error naming it.

    The network gives NaN when an input overflows float32 (a coordinate or speed beyond 3e38, or relative
    positions of 1e30 m): such a file is wrong, and its pair has no answer to write.
    """
    bad = ~np.isfinite(p_whether)
    bad |= (~np.isfinite(p_when) & mask).any(axis=1)
    bad |= (~np.isfinite(p_what).all(axis=2) & mask).any(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        a, b = tracks.ids[int(pairs.a[i])], tracks.ids[int(pairs.b[i])]
        raise IdenetError(
            f"{tracks.source}: pair {escaped(a)}-{escaped(b)}: the network gave non-finite probabilities "
            f"(positions, speeds or widths beyond what float32 holds?); {int(bad.sum())} pair(s) of this batch affected"
        )


def tag_pairs(
    tracks: TracksLike,
    pairs: PairsLike = None,
    *,
    model: str | os.PathLike | Tagger | None = None,
    threads: int = 1,
    batch_size: int = DEFAULT_BATCH_SIZE,
    min_overlap_s: float = MIN_OVERLAP_S,
) -> TagResults:
    """Tag vehicle pairs of a recording: whether, when and what they interact.

    Sessions are cached per (model, threads, batch_size), so repeated calls do not reload the model.

    Args:
        tracks: a :class:`Tracks` from :func:`load_tracks`, a track file path, or any mapping of
            INTERACTION column names to arrays (a pandas DataFrame works; pandas is not imported here).
        pairs: ``None`` for every co-present vehicle pair sharing at least ``min_overlap_s`` seconds,
            pruned by proximity (see the module docstring); or ``(track_id_1, track_id_2)`` tuples; or a
            :class:`Pairs`.
        model: a model path, a :class:`Tagger` (which brings its own threads and batch size), or ``None``
            for the shipped model.
        threads: onnxruntime's intra-op threads (1 to :data:`MAX_THREADS`); not with a :class:`Tagger`.
        batch_size: pairs per network call; not with a :class:`Tagger`.
        min_overlap_s: the shortest common time of a pair, in seconds (:data:`~idenet_infer.pairs.MIN_OVERLAP_S`).

    Returns:
        :class:`TagResults`: one :class:`PairResult` per pair (``.interacting`` the positive ones,
        ``.to_rows()`` the events table), in pair order; a named pair that cannot be tagged (unknown id, a
        track with itself, too short, named before in either order) is in ``.skipped`` with its reason.

    Raises:
        TrackFileError: ``tracks`` is a path to a malformed track file.
        ModelError: the model cannot be read or is not an IDE-Net graph this SDK can run.
        IdenetError: a bad option value, or ``pairs`` of which no pair can be tagged (the others go to
            ``.skipped``).

    Example:
        >>> results = tag_pairs("vehicle_tracks_000.csv.gz")  # doctest: +SKIP
        >>> [(p.track_id_1, p.track_id_2, p.window) for p in results.interacting]  # doctest: +SKIP
    """
    if isinstance(model, Tagger) and (threads, batch_size) != (1, DEFAULT_BATCH_SIZE):  # they would do nothing
        raise IdenetError("threads and batch_size belong to the Tagger given as model: set them when making it")
    tagger = (
        model
        if isinstance(model, Tagger)
        else _cached_tagger(
            str(Path(model).resolve()) if model is not None else str(DEFAULT_MODEL), threads, batch_size
        )
    )
    return tagger.tag(tracks, pairs, min_overlap_s=min_overlap_s)


@functools.lru_cache(maxsize=4)
def _cached_tagger(model: str, threads: int, batch_size: int) -> Tagger:
    return Tagger(model, threads=threads, batch_size=batch_size)


def _read_model(path: Path) -> bytes:
    """The model file's bytes, refused when it points at external data files (see ``check_no_external_data``)."""
    try:
        model = path.read_bytes()
    except OSError as err:
        raise ModelError(f"{path}: cannot read the model ({err.strerror or err})") from None
    check_no_external_data(model, str(path))
    return model


def _session(model: bytes, path: Path, threads: int, profile_prefix: str | None = None) -> ort.InferenceSession:
    """A CPU session using ``threads`` cores for each call, one call at a time inside it; with
    ``profile_prefix``, onnxruntime's profiler on (``tools/profile_graph.py``: the SDK's own session)."""
    opts = ort.SessionOptions()
    if profile_prefix is not None:
        opts.enable_profiling, opts.profile_file_prefix = True, profile_prefix
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    # Waiting threads sleep instead of spinning: on a machine that is busy anyway (training, parallel
    # workers), spinning threads made 2-thread runs twice as slow as 1-thread runs.
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.log_severity_level = 3  # errors only: warnings would clutter the command line's stderr
    try:  # from the bytes already checked: no second read of a file that may have changed
        return ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception types for a foreign or broken file
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ModelError(f"{path}: not a readable ONNX model ({reason[:200]})") from None
