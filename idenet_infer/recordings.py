"""The recordings of a dataset, and tagging one of them without ever raising.

Shared by the two executors of :func:`idenet_infer.dataset_tagging.tag_dataset`: its process pool and the
Ray actors of :mod:`idenet_infer.ray`, which import this module and not each other. Needs only numpy and
onnxruntime.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from idenet_infer.errors import DatasetError, IdenetError
from idenet_infer.layout import AV2_PREFIX, AV2_SUFFIX, TRACK_SUFFIXES, TRACKS, is_dataset_root, recording_name
from idenet_infer.readers import is_meta_file
from idenet_infer.tagger import Tagger
from idenet_infer.tracks import TrackFileError, TrackWarning, load_tracks


@dataclass(frozen=True)
class Tagged:
    """A recording tagged: its event rows, and what the reader warned about it (gaps, resampling, no
    vehicles), which a worker cannot print: the caller reports it as the single-file command does."""

    rows: list[dict]
    warnings: tuple[str, ...] = ()


#: A recording's outcome: tagged, or the reason it could not be tagged.
Outcome = Tagged | str


@dataclass(frozen=True)
class Recording:
    """One track file of a dataset; ``key`` names its part file and is unique within the dataset."""

    scenario: str  # the folder of the file relative to the dataset, e.g. DR_USA_Roundabout_FT
    name: str  # the file name without .csv/.csv.gz, e.g. vehicle_tracks_000
    path: Path

    @property
    def key(self) -> str:
        """``scenario__name``, each ``/`` of a nested scenario as ``__``: the dataset's own names unchanged
        (resume keeps its parts), and one-to-one because :func:`_key_part` leaves no ``__`` inside a part
        and no ``_`` at its ends (``a/b`` and ``a__b``, ``x_/y`` and ``x/_y`` never share a part)."""
        return "__".join(map(_key_part, [*self.scenario.split("/"), self.name]))


def _key_part(text: str) -> str:
    text = text.replace("%", "%25").replace("__", "%5F%5F")
    if text.startswith("_"):
        text = "%5F" + text[1:]
    return text[:-1] + "%5F" if text.endswith("_") else text


@dataclass(frozen=True)
class Failure:
    recording: Recording
    reason: str


def discover_recordings(
    root: str | os.PathLike, exclude: Iterable[Path] = (), unreadable: list[Failure] | None = None
) -> list[Recording]:
    """The track files under ``root``, sorted by scenario and name.

    ``root`` is the dataset root in the official layout (``recorded_trackfiles/<scenario>/...``), any
    folder of ``.csv``/``.csv.gz`` track files or Argoverse 2 ``scenario_<id>.parquet`` files (searched
    recursively, following symlinked folders once; the scenario is the file's folder), or a single file.
    ``pedestrian_tracks_*`` files are left out (they hold no vehicles, so no pairs), and so are levelXdata's
    ``XX_tracksMeta.csv``/``XX_recordingMeta.csv`` (read beside their ``XX_tracks.csv``) and hidden
    folders. Paths under ``exclude`` (the output and its parts, which may sit inside ``root``) are left
    out. A folder that cannot be listed is appended to ``unreadable`` (when given, else it is a
    :class:`DatasetError`): never skipped without a word.
    """
    root = Path(root)
    if root.is_file():
        return [Recording(root.resolve().parent.name, recording_name(root), root)]
    if not root.is_dir():
        raise DatasetError(f"{root}: no such file or folder")
    base = root / TRACKS if is_dataset_root(root) else root
    skip = [p.resolve() for p in exclude]
    found: dict[str, Recording] = {}
    problems: list[Failure] = []

    def refuse(err: OSError) -> None:
        folder = Path(err.filename) if err.filename else base
        scenario = folder.relative_to(base).as_posix() if folder.is_relative_to(base) else str(folder)
        reason = f"{folder}: folder cannot be read ({err.strerror or err})"
        problems.append(Failure(Recording(scenario, "(folder)", folder), reason))

    seen: set[str] = set()
    for dirpath, dirnames, filenames in os.walk(base, onerror=refuse, followlinks=True):
        real = os.path.realpath(dirpath)
        if real in seen:  # a symlink loop, or two links to one folder: list it once
            dirnames.clear()
            continue
        seen.add(real)
        folder = Path(dirpath).relative_to(base).as_posix()
        if any(part.startswith(".") for part in Path(folder).parts):
            dirnames.clear()  # hidden folders, like the official dataset's .TestScenarioForScripts sample
            continue
        dirnames.sort()
        for name in sorted(filenames):
            path = Path(dirpath) / name
            if not _is_track_file_name(name) or not path.is_file():
                continue
            resolved = path.resolve()
            if any(resolved == s or s in resolved.parents for s in skip):
                continue
            rec = Recording(base.resolve().name if folder == "." else folder, recording_name(path), path)
            if rec.key in found:
                raise DatasetError(f"{found[rec.key].path} and {path} are the same recording; keep one of them")
            found[rec.key] = rec
    if problems and unreadable is None:
        raise DatasetError(problems[0].reason)
    if unreadable is not None:
        unreadable.extend(problems)
    return sorted(found.values(), key=lambda r: (r.scenario, r.name))


def _is_track_file_name(name: str) -> bool:
    if name.startswith("pedestrian_tracks") or is_meta_file(Path(name)):
        return False
    lower = name.lower()  # a .CSV is a .csv: single-file mode reads it, so a folder must not skip it
    return lower.endswith(TRACK_SUFFIXES) or (name.startswith(AV2_PREFIX) and lower.endswith(AV2_SUFFIX))


def tag_recording(tagger: Tagger, path: Path, min_overlap_s: float, agent_types: Iterable[str] = ()) -> Outcome:
    """Tag one file; a bad file gives its reason instead of raising, so one file never stops a dataset.

    The rows of an INTERACTION case file carry their ``case_id``; the reader's warnings come back in the
    :class:`Tagged` outcome instead of going to stderr.
    """
    try:
        # returned, not printed (a worker's stderr is no place for them); catch_warnings swaps the process's
        # filters: harmless in the pool's and Ray's workers, brief in a workers=1 run in the caller's process
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TrackWarning)
            results = tagger.tag(load_tracks(path, agent_types=agent_types), min_overlap_s=min_overlap_s)
        return Tagged(results.to_rows(), tuple(results.warnings))
    except (TrackFileError, IdenetError) as err:
        return str(err)
    except Exception as err:  # any other failure of one file is reported with the rest of the dataset
        return f"{path}: {type(err).__name__}: {err}"
