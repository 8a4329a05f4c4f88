"""The INTERACTION dataset's layout, in one place: the root, its scenarios (by short or full name),
recordings and maps. Standard library only, so the SDK, training, export, pictures and tests all read it.

The root is in the dataset's official layout (``maps/<scenario>.osm``,
``recorded_trackfiles/<scenario>/vehicle_tracks_NNN.csv[.gz]``). It is taken from an explicit argument,
else the ``IDENET_DATA`` environment variable, else ``../shared/interaction`` beside the repository, so
that commands run without arguments here and anywhere else with one variable.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

from idenet_infer.errors import IdenetError

REPO = Path(__file__).resolve().parents[1]
DEFAULT_ROOT = REPO.parent / "shared" / "interaction"
#: The root's folders of track files (one per scenario) and of Lanelet2 maps.
TRACKS, MAPS = "recorded_trackfiles", "maps"
TRACK_SUFFIXES = (".csv", ".csv.gz")
#: Argoverse 2 scenarios (``scenario_<id>.parquet``); other ``.parquet`` files (an events table) are not tracks.
AV2_PREFIX, AV2_SUFFIX = "scenario_", ".parquet"
#: An Argoverse 2 scenario's vector map, beside it: ``log_map_archive_<id>.json``.
AV2_MAP_PREFIX = "log_map_archive_"
_RECORDING = re.compile(r"^vehicle_tracks_(\d+)\.csv(\.gz)?$")


class DataError(IdenetError):
    """The data root, a scenario or a recording cannot be found; the message says which and where."""


def is_dataset_root(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a dataset root in the official layout (it has ``recorded_trackfiles/``)."""
    return (Path(path) / TRACKS).is_dir()


def _candidate_root(data: str | os.PathLike | None) -> tuple[Path, str]:
    if data is not None:
        return Path(data), "--data"
    if os.environ.get("IDENET_DATA"):
        return Path(os.environ["IDENET_DATA"]), "IDENET_DATA"
    return DEFAULT_ROOT, "the default location"


def resolve_root(data: str | os.PathLike | None = None) -> Path:
    """The dataset root: ``data``, else ``$IDENET_DATA``, else ``../shared/interaction``; :class:`DataError`
    naming where it looked when that is no dataset root."""
    root, origin = _candidate_root(data)
    if not is_dataset_root(root):
        raise DataError(f"INTERACTION data root {root} (from {origin}) has no {TRACKS}/ folder")
    return root


def find_root(data: str | os.PathLike | None = None) -> Path | None:
    """The dataset root as :func:`resolve_root` finds it, or None where there is none (for work that runs
    without the data: export parity on generated pairs only, tests that skip)."""
    root, _ = _candidate_root(data)
    return root if is_dataset_root(root) else None


def scenarios(root: Path) -> list[str]:
    """Full names of the scenarios that have recordings under ``root`` (hidden folders, such as the
    dataset's ``.TestScenarioForScripts``, only by explicit name)."""
    folders = (root / TRACKS).iterdir()
    return sorted(p.name for p in folders if p.is_dir() and not p.name.startswith(".") and recordings(root, p.name))


def resolve_scenario(root: Path, name: str) -> str:
    """Full scenario name for a full name (``DR_USA_Roundabout_FT``) or its short suffix (``FT``, any case)."""
    if recordings(root, name):
        return name
    known = scenarios(root)
    matches = [s for s in known if s.split("_")[-1].lower() == name.lower()]
    if len(matches) == 1:
        return matches[0]
    raise DataError(f"unknown scenario {name!r} under {root}; known: {', '.join(short_name(s) for s in known)}")


def scenario_recordings(
    data: str | os.PathLike | None, names: Sequence[str] | None
) -> tuple[Path, dict[str, list[Path]]]:
    """The root (as :func:`resolve_root`) and, per scenario (the named ones, full or short, else all), its
    recordings: the selection that ``idenet label`` and ``idenet label-stats`` both work on."""
    root = resolve_root(data)
    chosen = [resolve_scenario(root, s) for s in names] if names else scenarios(root)
    if not chosen:
        raise DataError(f"no scenarios with recordings under {root / TRACKS}")
    return root, {name: recordings(root, name) for name in dict.fromkeys(chosen)}


def short_name(scenario: str) -> str:
    """``DR_USA_Roundabout_FT`` -> ``FT``."""
    return scenario.split("_")[-1]


def recordings(root: Path, scenario: str) -> list[Path]:
    """The scenario's vehicle track files, by recording number (pedestrian files are not paired)."""
    folder = root / TRACKS / scenario
    if not folder.is_dir():
        return []
    files = [p for p in folder.iterdir() if _RECORDING.match(p.name)]
    return sorted(files, key=lambda p: int(_RECORDING.match(p.name).group(1)))  # type: ignore[union-attr]


def recording_name(path: str | os.PathLike) -> str:
    """A track file's recording name, its file name without ``.csv``, ``.csv.gz`` or ``.parquet``:
    ``.../vehicle_tracks_007.csv.gz`` -> ``vehicle_tracks_007``."""
    name = Path(path).name
    for suffix in (".gz", ".csv", AV2_SUFFIX):
        if name.lower().endswith(suffix):  # any case: a .CSV from another tool is the same file type
            name = name[: -len(suffix)]
    return name


def map_path(root: Path, scenario: str) -> Path | None:
    """The scenario's Lanelet2 map, or None when the root has none (the stop rule is then skipped)."""
    path = root / MAPS / f"{scenario}.osm"
    return path if path.is_file() else None


def map_for(track_file: str | os.PathLike) -> Path | None:
    """The map of a recording in the dataset's layout (``ROOT/recorded_trackfiles/<scenario>/...`` next to
    ``ROOT/maps/<scenario>.osm``; an Argoverse 2 ``scenario_<id>.parquet`` beside its
    ``log_map_archive_<id>.json``), or None when the recording is elsewhere or the map is missing."""
    path = Path(track_file)
    if path.name.startswith(AV2_PREFIX) and path.name.endswith(AV2_SUFFIX):
        archive = path.with_name(f"{AV2_MAP_PREFIX}{path.name[len(AV2_PREFIX) : -len(AV2_SUFFIX)]}.json")
        return archive if archive.is_file() else None
    if len(path.parents) < 3 or path.parents[1].name != TRACKS:
        return None
    return map_path(path.parents[2], path.parent.name)
