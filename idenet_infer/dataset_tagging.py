"""Tagging every recording of a dataset in parallel, resumably, into one events table.

Recordings are independent, so the job is embarrassingly parallel: each worker process holds one
:class:`~idenet_infer.tagger.Tagger` (one onnxruntime session with 1 thread, loaded once by the pool's
initializer) and tags whole recordings. One session per process with 1 thread scales better than one
session with N threads, because much of the per-recording time (CSV parsing, pair gathering, decoding)
is single-threaded Python/numpy.

Resume: every finished recording is written atomically to ``<out>.parts/<scenario>__<recording>.csv``
(temp file, then rename), so a killed run leaves only complete parts (and perhaps a ``.tmp``, which is
ignored and overwritten). A rerun tags only recordings without a part, then merges all parts in a fixed
order, so the final table does not depend on how often the run was interrupted or how many workers ran.
``manifest.json`` in the parts folder records the model and settings; a rerun with different ones is
refused rather than silently mixing results of two models.

A recording that cannot be tagged (bad file) is reported in :class:`DatasetReport` with its reason and
does not stop the others; it gets no part, so the next run retries it.

This module needs only numpy and onnxruntime. Parquet output uses ``pyarrow`` (extra ``idenet[parquet]``)
and :mod:`idenet_infer.ray` (extra ``idenet[ray]``) is imported only when asked for; a progress bar
belongs to the caller (``progress`` callback), so the SDK does not depend on rich.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from idenet_infer.results import EVENT_COLUMNS
from idenet_infer.tagger import Tagger
from idenet_infer.tracks import TrackFileError

#: Columns of the dataset events table: where each row comes from, then the single-file columns.
DATASET_COLUMNS = ("scenario", "recording", *EVENT_COLUMNS)
TRACK_SUFFIXES = (".csv", ".csv.gz")
_INT_COLUMNS = frozenset({"start_frame", "end_frame", "start_timestamp_ms", "end_timestamp_ms"})

#: A recording's outcome: its event rows, or the reason it could not be tagged.
Outcome = list[dict] | str


class DatasetError(ValueError):
    """A problem with the whole job (no recordings, missing extra, stale parts): nothing was tagged."""


@dataclass(frozen=True)
class Recording:
    """One track file of a dataset; ``key`` names its part file and is unique within the dataset."""

    scenario: str  # the folder of the file relative to the dataset, e.g. DR_USA_Roundabout_FT
    name: str  # the file name without .csv/.csv.gz, e.g. vehicle_tracks_000
    path: Path

    @property
    def key(self) -> str:
        return f"{self.scenario.replace('/', '__')}__{self.name}"


@dataclass(frozen=True)
class Failure:
    recording: Recording
    reason: str


@dataclass(frozen=True)
class DatasetReport:
    """What a :func:`tag_dataset` run did; ``ok`` is False when any recording failed (exit code 1)."""

    out: Path
    parts_dir: Path
    done: tuple[Recording, ...]  # tagged by this run
    skipped: tuple[Recording, ...]  # already tagged by an earlier run (part found)
    failed: tuple[Failure, ...]
    rows: int  # rows of the merged table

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


def discover_recordings(root: str | os.PathLike, exclude: Iterable[Path] = ()) -> list[Recording]:
    """The track files under ``root``, sorted by scenario and name.

    ``root`` is the dataset root in the official layout (``recorded_trackfiles/<scenario>/...``), any
    folder of ``.csv``/``.csv.gz`` track files (searched recursively; the scenario is the file's folder),
    or a single file. ``pedestrian_tracks_*`` files are left out (they hold no vehicles, so no pairs), and
    so are hidden folders.
    Paths under ``exclude`` (the output and its parts, which may sit inside ``root``) are left out.
    """
    root = Path(root)
    if root.is_file():
        return [Recording(root.resolve().parent.name, _stem(root), root)]
    if not root.is_dir():
        raise DatasetError(f"{root}: no such file or folder")
    base = root / "recorded_trackfiles" if (root / "recorded_trackfiles").is_dir() else root
    skip = [p.resolve() for p in exclude]
    found: dict[str, Recording] = {}
    for path in sorted(base.rglob("*")):
        if not path.is_file() or not path.name.endswith(TRACK_SUFFIXES) or path.name.startswith("pedestrian_tracks"):
            continue
        folder = path.parent.relative_to(base).as_posix()
        if any(part.startswith(".") for part in Path(folder).parts):
            continue  # hidden folders, like the official dataset's .TestScenarioForScripts sample
        resolved = path.resolve()
        if any(resolved == s or s in resolved.parents for s in skip):
            continue
        rec = Recording(base.resolve().name if folder == "." else folder, _stem(path), path)
        if rec.key in found:
            raise DatasetError(f"{found[rec.key].path} and {path} are the same recording; keep one of them")
        found[rec.key] = rec
    return sorted(found.values(), key=lambda r: (r.scenario, r.name))


def _stem(path: Path) -> str:
    name = path.name
    for suffix in (".gz", ".csv"):
        name = name.removesuffix(suffix)
    return name


def tag_recording(tagger: Tagger, path: Path, min_overlap_s: float) -> Outcome:
    """Tag one file; a bad file gives its reason instead of raising, so one file never stops a dataset."""
    try:
        return tagger.tag(path, min_overlap_s=min_overlap_s).to_rows()
    except TrackFileError as err:
        return str(err)
    except Exception as err:  # any other failure of one file is reported with the rest of the dataset
        return f"{path}: {type(err).__name__}: {err}"


def tag_dataset(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    workers: int = 1,
    model: str | os.PathLike | None = None,
    min_overlap_s: float = 1.0,
    progress: Callable[[ProgressUpdate], None] | None = None,
    ray_address: str | None = None,
) -> DatasetReport:
    """Tag every recording under ``root`` and write one events table (:data:`DATASET_COLUMNS`) to ``out``.

    ``out`` ends in ``.csv`` or ``.parquet`` (needs pyarrow). ``workers`` processes tag recordings in
    parallel (1: in this process). ``ray_address`` runs the recordings on Ray instead, with ``workers``
    actors: ``"local"`` starts a local Ray with ``workers`` CPUs, anything else is a cluster address
    (``"auto"``, ``"ray://head:10001"``). Rerunning with the same ``out`` resumes (module docstring).
    Raises :class:`DatasetError` (and :class:`~idenet_infer.model_info.ModelError` for a bad model)
    before tagging anything; failures of single recordings are in the report instead.
    """
    out = Path(out)
    if workers < 1:
        raise DatasetError(f"workers must be at least 1, got {workers}")
    _check_output(out)
    if ray_address is not None:
        _ray_backend()  # a missing extra is an error before any work, like a missing pyarrow
    parts = out.with_name(out.name + ".parts")
    recordings = discover_recordings(root, exclude=(out, parts))
    if not recordings:
        raise DatasetError(f"{root}: no track files (.csv or .csv.gz) found")
    tagger = Tagger(model, threads=1)  # fails fast on a bad model, and tags in-process when workers == 1
    _check_manifest(parts, tagger, min_overlap_s)

    skipped = [r for r in recordings if _part_path(parts, r).is_file()]
    todo = [r for r in recordings if not _part_path(parts, r).is_file()]
    done: list[Recording] = []
    failed: list[Failure] = []
    finished = pairs = 0

    def report(rec: Recording, status: str, n_pairs: int) -> None:
        nonlocal finished, pairs
        finished, pairs = finished + 1, pairs + n_pairs
        if progress is not None:
            progress(ProgressUpdate(len(recordings), finished, pairs, rec, status))

    for rec in skipped:
        report(rec, "skipped", _count_rows(_part_path(parts, rec)))
    for rec, outcome in _run(todo, tagger, model, min_overlap_s, workers, ray_address):
        if isinstance(outcome, str):
            failed.append(Failure(rec, outcome))
            report(rec, "failed", 0)
        else:
            _write_part(_part_path(parts, rec), outcome)
            done.append(rec)
            report(rec, "done", len(outcome))

    ok = [r for r in recordings if _part_path(parts, r).is_file()]
    rows = _merge(parts, ok, out)
    return DatasetReport(out, parts, tuple(done), tuple(skipped), tuple(failed), rows)


def _run(
    todo: list[Recording],
    tagger: Tagger,
    model: str | os.PathLike | None,
    min_overlap_s: float,
    workers: int,
    ray_address: str | None,
) -> Iterator[tuple[Recording, Outcome]]:
    """Outcomes as recordings finish, in any order, from the chosen executor."""
    if not todo:
        return iter(())
    if ray_address is not None:
        return _ray_backend().tag_recordings(
            todo, model=model, min_overlap_s=min_overlap_s, workers=workers, address=ray_address
        )
    if workers == 1:
        return ((rec, tag_recording(tagger, rec.path, min_overlap_s)) for rec in todo)
    return _run_pool(todo, model, min_overlap_s, workers)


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


def _tag_in_worker(path: Path, min_overlap_s: float) -> Outcome:
    assert _worker_tagger is not None, "pool initializer did not run"
    return tag_recording(_worker_tagger, path, min_overlap_s)


def _run_pool(
    todo: list[Recording], model: str | os.PathLike | None, min_overlap_s: float, workers: int
) -> Iterator[tuple[Recording, Outcome]]:
    """Spawned (not forked) workers: onnxruntime's thread pools do not survive a fork safely.

    Note: a worker that dies breaks the pool, so the recordings still queued are reported failed too
    (with that reason); a rerun tags them.
    """
    model_arg = str(Path(model).resolve()) if model is not None else None
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        min(workers, len(todo)), mp_context=context, initializer=_init_worker, initargs=(model_arg,)
    )
    try:
        futures = {pool.submit(_tag_in_worker, rec.path, min_overlap_s): rec for rec in todo}
        for future in as_completed(futures):
            rec = futures[future]
            try:
                outcome = future.result()
            except BrokenProcessPool:
                outcome = f"{rec.path}: the worker process died (out of memory or killed)"
            yield rec, outcome
    finally:  # on Ctrl-C, drop the queued recordings instead of tagging them all before exiting
        pool.shutdown(wait=True, cancel_futures=True)


def _check_output(out: Path) -> None:
    if out.suffix not in (".csv", ".parquet"):
        raise DatasetError(f"{out}: the events table must end in .csv or .parquet")
    if out.suffix == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise DatasetError("writing Parquet needs pyarrow: pip install 'idenet[parquet]', or write .csv") from None


def _check_manifest(parts: Path, tagger: Tagger, min_overlap_s: float) -> None:
    """Create the parts folder, or refuse to resume one made with another model or settings."""
    digest = hashlib.sha256(tagger.path.read_bytes()).hexdigest()
    manifest = {"model_sha256": digest, "model_version": tagger.info.model_version, "min_overlap_s": min_overlap_s}
    path = parts / "manifest.json"
    if path.is_file():
        previous = json.loads(path.read_text())
        if previous != manifest:
            raise DatasetError(
                f"{parts} holds results of another model or settings ({previous}); "
                f"delete it to start over, or write to another output"
            )
        return
    parts.mkdir(parents=True, exist_ok=True)
    _atomic_write(path, json.dumps(manifest, indent=1).encode())


def _part_path(parts: Path, rec: Recording) -> Path:
    return parts / f"{rec.key}.csv"


def _format(value: object) -> str:
    if value is None:
        return ""
    return repr(value) if isinstance(value, float) else str(value)


def _write_part(path: Path, rows: list[dict]) -> None:
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(EVENT_COLUMNS)
    writer.writerows([_format(row[c]) for c in EVENT_COLUMNS] for row in rows)
    _atomic_write(path, text.getvalue().encode())


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _count_rows(part: Path) -> int:
    with open(part, encoding="utf-8", newline="") as fh:
        return sum(1 for _ in csv.reader(fh)) - 1


def _parse(column: str, text: str) -> object:
    if column == "interacting":
        return text == "True"
    if column == "p_interacting":
        return float(text)
    if column in _INT_COLUMNS:
        return int(text) if text else None
    return text


def read_events(path: str | os.PathLike) -> list[dict]:
    """Read an events table (a part or a merged ``.csv``/``.parquet``) back into typed row dicts."""
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pylist()
    with open(path, encoding="utf-8", newline="") as fh:
        reader = csv.DictReader(fh)
        return [{k: _parse(k, v) for k, v in row.items()} for row in reader]


def _merge(parts: Path, recordings: list[Recording], out: Path) -> int:
    """Concatenate the parts in dataset order into ``out`` (atomically); returns the row count."""
    tables = ((rec, read_events(_part_path(parts, rec))) for rec in recordings)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    try:
        rows = _write_parquet(tables, tmp) if out.suffix == ".parquet" else _write_csv(tables, tmp)
        os.replace(tmp, out)
    finally:  # a failed merge leaves neither a half table nor its temporary file
        tmp.unlink(missing_ok=True)
    return rows


def _write_csv(tables: Iterable[tuple[Recording, list[dict]]], path: Path) -> int:
    rows = 0
    with open(path, "w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(DATASET_COLUMNS)
        for rec, table in tables:
            writer.writerows([rec.scenario, rec.name, *(_format(r[c]) for c in EVENT_COLUMNS)] for r in table)
            rows += len(table)
    return rows


def _write_parquet(tables: Iterable[tuple[Recording, list[dict]]], path: Path) -> int:
    """One row group per recording, so memory stays bounded by the largest recording."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    kind = {"interacting": pa.bool_(), "p_interacting": pa.float64()} | {c: pa.int64() for c in _INT_COLUMNS}
    schema = pa.schema([(c, kind.get(c, pa.string())) for c in DATASET_COLUMNS])
    rows = 0
    with pq.ParquetWriter(path, schema) as writer:
        for rec, table in tables:
            rows_with_source = [{"scenario": rec.scenario, "recording": rec.name, **r} for r in table]
            writer.write_table(pa.Table.from_pylist(rows_with_source, schema=schema))
            rows += len(table)
    return rows


__all__ = [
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
