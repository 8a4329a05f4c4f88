"""Tagging every recording of a dataset in parallel, resumably, into one events table.

Recordings are independent, so the job is embarrassingly parallel: each worker process holds one
:class:`~idenet_infer.tagger.Tagger` (one onnxruntime session with 1 thread, loaded once by the pool's
initializer) and tags whole recordings. One session per process with 1 thread scales better than one
session with N threads, because much of the per-recording time (CSV parsing, pair gathering, decoding)
is single-threaded Python/numpy. More workers than usable cores are capped (with a note in the report).

Resume: every finished recording is written atomically (:func:`~idenet_infer.files.atomic_write`) to
``<out>.parts/<scenario>__<recording>.csv`` and then its entry ``<scenario>__<recording>.json`` records
the input it came from (resolved path, size, modification time) and the part's row count and SHA-256. A
rerun reuses a part only when its entry matches both the input file as it is now and the part's bytes;
any other part (edited input, another folder's recording of the same name, a zero-byte, truncated or
header-only part, a part without an entry) is tagged again. ``manifest.json`` records the model (SHA-256)
and settings; a rerun with different ones is refused rather than mixing results of two models. The merged
table is written in a fixed order, so it does not depend on how often the run was interrupted or how many
workers ran.

One run at a time: the parts folder is locked (``lock``, ``flock``) for the run; a second run into the
same ``out`` is refused with a :class:`DatasetError` naming the holder's pid. Ctrl-C, SIGTERM and SIGHUP
stop the workers at once and end the run with ``KeyboardInterrupt``: every finished part is kept (the
recordings in flight are lost), and the merged table is not written. Workers die with the parent, even
after ``kill -9`` (:mod:`idenet_infer.workers`).

A recording that cannot be tagged (bad file) is reported in :class:`DatasetReport` with its reason and
does not stop the others; it gets no part, so the next run retries it. So is a folder that cannot be read.

This module needs only numpy and onnxruntime. Parquet output uses ``pyarrow`` (extra ``idenet[parquet]``)
and :mod:`idenet_infer.ray` (extra ``idenet[ray]``) is imported only when asked for; a progress bar
belongs to the caller (``progress`` callback), so the SDK does not depend on rich.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from idenet_infer.errors import DatasetError
from idenet_infer.files import same_file
from idenet_infer.pairs import MIN_OVERLAP_S
from idenet_infer.part_store import PartStore, input_identity
from idenet_infer.recordings import Failure, Outcome, Recording, discover_recordings, tag_recording
from idenet_infer.results import EVENT_COLUMNS, frame_columns
from idenet_infer.tables import TABLE_SUFFIXES, read_events, table_writer
from idenet_infer.tagger import Tagger
from idenet_infer.workers import signals_interrupt, stop_pool, usable_cores, worker_pool

#: Columns of the dataset events table: where each row comes from, then the single-file columns.
DATASET_COLUMNS = ("scenario", "recording", *EVENT_COLUMNS)
#: The same with the case of an INTERACTION case file: used when any recording of the dataset is one.
DATASET_CASE_COLUMNS = ("scenario", "recording", "case_id", *EVENT_COLUMNS)


@dataclass(frozen=True)
class DatasetReport:
    """What a :func:`tag_dataset` run did; ``ok`` is False when any recording failed (exit code 1)."""

    out: Path
    parts_dir: Path
    done: tuple[Recording, ...]  # tagged by this run
    skipped: tuple[Recording, ...]  # already tagged by an earlier run (valid part found)
    failed: tuple[Failure, ...]
    rows: int  # rows of the merged table
    notes: tuple[str, ...] = ()  # adjustments made (workers capped), for the caller to show
    warnings: tuple[tuple[Recording, str], ...] = ()  # the readers' warnings, per recording tagged or skipped

    @property
    def ok(self) -> bool:
        return not self.failed


@dataclass(frozen=True)
class ProgressUpdate:
    """Sent to the ``progress`` callback once per recording finished, skipped or failed."""

    total: int  # recordings in the dataset
    finished: int  # recordings finished so far, this one included (done + skipped + failed)
    pairs: int  # pairs tagged so far, cached ones included
    recording: Recording
    status: str  # "done", "skipped" or "failed"


def tag_dataset(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    workers: int = 1,
    model: str | os.PathLike | None = None,
    min_overlap_s: float = MIN_OVERLAP_S,
    progress: Callable[[ProgressUpdate], None] | None = None,
    ray_address: str | None = None,
    agent_types: Iterable[str] = (),
) -> DatasetReport:
    """Tag every recording under ``root`` and write one events table (:data:`DATASET_COLUMNS`) to ``out``.

    Args:
        root: the dataset root, any folder of track files, or one track file.
        out: ``.csv``, ``.json`` or ``.parquet`` (needs pyarrow); its parts go to ``<out>.parts/``.
        workers: recordings tagged at once (processes; 1: in this process), at most the usable cores.
        model: an ONNX model path, or None for the shipped one.
        min_overlap_s: the shortest common time of a tagged pair.
        progress: called with a :class:`ProgressUpdate` per recording.
        ray_address: run on Ray with ``workers`` actors: ``"local"`` starts a local Ray, anything else
            is a cluster address (``"auto"``, ``"ray://head:10001"``).
        agent_types: extra agent types to pair as vehicles (as :func:`~idenet_infer.tracks.load_tracks`).

    Returns:
        A :class:`DatasetReport`; rerunning with the same ``out`` resumes (module docstring). The table
        has :data:`DATASET_COLUMNS`, or :data:`DATASET_CASE_COLUMNS` when a recording is a case file.
        The readers' warnings are in ``report.warnings`` (with every executor, ``workers=1`` too), not
        raised as :class:`~idenet_infer.tracks.TrackWarning`.

    Raises:
        DatasetError: before tagging anything: ``workers`` below 1, ``out`` of another suffix, a missing
            extra (pyarrow for Parquet, ray for ``ray_address``), no ``root`` or no recordings under it,
            two files that are the same recording (``000.csv`` and ``000.csv.gz``), ``out`` naming an
            input, another run on the same ``out``, or parts of another model or settings; or a call while
            a spawned worker imports the calling script (no ``if __name__ == "__main__":`` around it).
        ModelError: ``model`` is not a usable IDE-Net model.
        KeyboardInterrupt: Ctrl-C, SIGTERM or SIGHUP; finished parts are kept, no table is merged.

    Example:
        >>> report = tag_dataset("interaction/", "events.parquet", workers=8)  # doctest: +SKIP
    """
    if getattr(multiprocessing.current_process(), "_inheriting", False):  # multiprocessing's own bootstrap flag
        raise DatasetError(SPAWN_GUARD)
    out = Path(out)
    if workers < 1:
        raise DatasetError(f"workers must be at least 1, got {workers}")
    _check_output(out)
    if ray_address is not None:
        _ray_backend()  # a missing extra is an error before any work, like a missing pyarrow
    parts = out.with_name(out.name + ".parts")
    unreadable: list[Failure] = []
    recordings = discover_recordings(root, exclude=(parts,), unreadable=unreadable)
    recordings = [r for r in recordings if not _is_events_table(r.path)]  # this or another run's output
    for rec in recordings:
        if same_file(rec.path, out):
            raise DatasetError(f"{out}: is the recording {rec.path}; choose an output outside the inputs")
    if not recordings and not unreadable:
        raise DatasetError(f"{root}: no track files (.csv, .csv.gz or Argoverse 2 scenario_*.parquet) found")
    notes = []
    if ray_address in (None, "local") and workers > usable_cores():  # a cluster's cores are its own
        notes.append(f"--workers {workers} is more than the {usable_cores()} usable cores: using {usable_cores()}")
        workers = usable_cores()
    tagger = Tagger(model, threads=1)  # fails fast on a bad model, and tags in-process when workers == 1
    settings = {
        "model_sha256": tagger.sha256,
        "model_version": tagger.info.model_version,
        "min_overlap_s": min_overlap_s,
    }
    agent_types = tuple(agent_types)
    if agent_types:  # only when given, so that the parts of earlier runs stay valid
        settings["agent_types"] = list(agent_types)
    # A fresh run joins Ray first, so that a cluster it cannot reach leaves no parts folder; a resumed run
    # joins it only if a recording is left to tag (a finished run re-merges without the cluster).
    fresh = not parts.exists()
    cluster = contextlib.nullcontext()
    if ray_address is not None and fresh:
        cluster = _ray_backend().session(ray_address, workers)
    with cluster, PartStore(parts, settings) as store, signals_interrupt():
        cached = {r.key: store.valid_rows(r.key, r.path) for r in recordings}
        skipped = [r for r in recordings if cached[r.key] is not None]
        todo = [r for r in recordings if cached[r.key] is None]
        done: list[Recording] = []
        failed: list[Failure] = list(unreadable)
        finished = pairs = 0

        def report(rec: Recording, status: str, n_pairs: int) -> None:
            nonlocal finished, pairs
            finished, pairs = finished + 1, pairs + n_pairs
            if progress is not None:
                progress(ProgressUpdate(len(recordings), finished, pairs, rec, status))

        warned: list[tuple[Recording, str]] = []
        for rec in skipped:
            warned += [(rec, w) for w in store.warnings(rec.key)]
            report(rec, "skipped", cached[rec.key])
        identity = {}
        for rec in todo:
            store.discard(rec.key)  # an invalid part must not survive a failed retag
            try:
                identity[rec.key] = input_identity(rec.path)
            except OSError:
                identity[rec.key] = None
        for rec, outcome in _run(todo, tagger, model, min_overlap_s, workers, ray_address, agent_types):
            if isinstance(outcome, str):
                failed.append(Failure(rec, outcome))
                report(rec, "failed", 0)
            else:
                store.write(rec.key, rec.path, outcome.rows, identity[rec.key], outcome.warnings)
                warned += [(rec, w) for w in outcome.warnings]
                done.append(rec)
                report(rec, "done", len(outcome.rows))

        tagged = {r.key for r in (*done, *skipped)}
        ok = [r for r in recordings if r.key in tagged]
        rows = _merge(store, ok, out)
    order = {r.key: i for i, r in enumerate(recordings)}  # the recordings' order, whatever finished first
    warned.sort(key=lambda item: order[item[0].key])
    return DatasetReport(out, parts, tuple(done), tuple(skipped), tuple(failed), rows, tuple(notes), tuple(warned))


def _run(
    todo: list[Recording],
    tagger: Tagger,
    model: str | os.PathLike | None,
    min_overlap_s: float,
    workers: int,
    ray_address: str | None,
    agent_types: tuple[str, ...] = (),
) -> Iterator[tuple[Recording, Outcome]]:
    """Outcomes as recordings finish, in any order, from the chosen executor."""
    if not todo:
        return iter(())
    if ray_address is not None:
        return _ray_backend().tag_recordings(
            todo,
            model=model,
            min_overlap_s=min_overlap_s,
            workers=workers,
            address=ray_address,
            agent_types=agent_types,
        )
    if workers == 1:
        return ((rec, tag_recording(tagger, rec.path, min_overlap_s, agent_types)) for rec in todo)
    return _run_pool(todo, model, min_overlap_s, workers, agent_types)


def _ray_backend() -> ModuleType:
    """:mod:`idenet_infer.ray`, imported only here so that the SDK never needs ray."""
    try:
        from idenet_infer import ray as backend
    except ImportError:
        raise DatasetError("tagging on Ray needs ray: pip install 'idenet[ray]'") from None
    return backend


# One Tagger per worker process, made once by the pool's initializer.
_worker_tagger: Tagger | None = None


def _init_worker(model: str | None) -> None:
    global _worker_tagger
    _worker_tagger = Tagger(model, threads=1)


def _tag_in_worker(path: Path, min_overlap_s: float, agent_types: tuple[str, ...] = ()) -> Outcome:
    assert _worker_tagger is not None, "pool initializer did not run"
    return tag_recording(_worker_tagger, path, min_overlap_s, agent_types)


#: Why a worker that re-ran the calling script stops: spawned workers import it again, and a call at its top
#: level would start the whole run in each of them (and fail on the run's lock, a misleading reason).
SPAWN_GUARD = (
    "tag_dataset was called while a worker process imported the calling script: call it under "
    '`if __name__ == "__main__":` (workers are spawned, and each imports the script again)'
)


def _run_pool(
    todo: list[Recording],
    model: str | os.PathLike | None,
    min_overlap_s: float,
    workers: int,
    agent_types: tuple[str, ...] = (),
) -> Iterator[tuple[Recording, Outcome]]:
    """Spawned (not forked) workers: onnxruntime's thread pools do not survive a fork safely.

    Note: a worker that dies breaks the pool, so the recordings still queued are reported failed too
    (with that reason); a rerun tags them. On an interrupt the workers are killed at once.
    """
    model_arg = str(Path(model).resolve()) if model is not None else None
    context = multiprocessing.get_context("spawn")
    pool = worker_pool(min(workers, len(todo)), context, _init_worker, (model_arg,))
    try:
        futures = {pool.submit(_tag_in_worker, rec.path, min_overlap_s, agent_types): rec for rec in todo}
        for future in as_completed(futures):
            rec = futures[future]
            try:
                outcome = future.result()
            except BrokenProcessPool:
                outcome = f"{rec.path}: the worker process died (out of memory, killed, or its error above)"
            yield rec, outcome
    except BaseException:  # Ctrl-C, a signal or a failed write: stop the workers now, keep what is written
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _check_output(out: Path) -> None:
    if out.suffix.lower() not in TABLE_SUFFIXES:
        raise DatasetError(f"{out}: the events table must end in {', '.join(TABLE_SUFFIXES)}")
    if out.suffix.lower() == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise DatasetError("writing Parquet needs pyarrow: pip install 'idenet[parquet]', or write .csv") from None


def _is_events_table(path: Path) -> bool:
    """Whether ``path`` is an events or frames table (a dataset's, a part or a single file's), not a recording.

    An ``--out`` inside the dataset, or the output of another run there, is then left out of the
    recordings instead of failing as a track file; one that is a recording is refused by the caller.
    """
    if path.name.endswith(".gz"):
        return False
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            header = fh.readline(4096).rstrip("\r\n")
    except (OSError, UnicodeDecodeError):
        return False
    tables = (DATASET_COLUMNS, DATASET_CASE_COLUMNS, EVENT_COLUMNS, ("case_id", *EVENT_COLUMNS))
    frames = ",".join(frame_columns(())[:5]) + ","  # a --frames table: its type columns are the model's
    return header in {",".join(columns) for columns in tables} or header.startswith((frames, "case_id," + frames))


def _merge(store: PartStore, recordings: list[Recording], out: Path) -> int:
    """Concatenate the parts in dataset order into ``out`` (atomically); returns the row count.

    One recording's rows are in memory at a time (Parquet gets one row group per recording). A
    ``case_id`` column (empty for recordings that are not case files) is there when any part has one.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    with_cases = any(store.has_cases(rec.key) for rec in recordings)
    rows = 0
    with table_writer(out, DATASET_CASE_COLUMNS if with_cases else DATASET_COLUMNS) as write:
        for rec in recordings:
            source = {"scenario": rec.scenario, "recording": rec.name} | ({"case_id": None} if with_cases else {})
            rows += write([source | row for row in store.read(rec.key)])
    return rows


__all__ = [
    "DATASET_CASE_COLUMNS",
    "DATASET_COLUMNS",
    "DatasetError",
    "DatasetReport",
    "Failure",
    "ProgressUpdate",
    "Recording",
    "discover_recordings",
    "read_events",
    "tag_dataset",
    "tag_recording",
]
