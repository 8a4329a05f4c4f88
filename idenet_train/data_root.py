"""Finding the INTERACTION data: the dataset root, its scenarios (by short or full name), recordings, maps.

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
_RECORDING = re.compile(r"^vehicle_tracks_(\d+)\.csv(\.gz)?$")


class DataError(IdenetError):
    """The data root, a scenario or a recording cannot be found; the message says which and where."""


def resolve_root(data: str | os.PathLike | None = None) -> Path:
    """The dataset root: ``data``, else ``$IDENET_DATA``, else ``../shared/interaction``."""
    if data is not None:
        root, origin = Path(data), "--data"
    elif os.environ.get("IDENET_DATA"):
        root, origin = Path(os.environ["IDENET_DATA"]), "IDENET_DATA"
    else:
        root, origin = DEFAULT_ROOT, "the default location"
    if not (root / "recorded_trackfiles").is_dir():
        raise DataError(f"INTERACTION data root {root} (from {origin}) has no recorded_trackfiles/ folder")
    return root


def scenarios(root: Path) -> list[str]:
    """Full names of the scenarios that have recordings under ``root`` (hidden folders, such as the
    dataset's ``.TestScenarioForScripts``, only by explicit name)."""
    folders = (root / "recorded_trackfiles").iterdir()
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
        raise DataError(f"no scenarios with recordings under {root / 'recorded_trackfiles'}")
    return root, {name: recordings(root, name) for name in dict.fromkeys(chosen)}


def short_name(scenario: str) -> str:
    """``DR_USA_Roundabout_FT`` -> ``FT``."""
    return scenario.split("_")[-1]


def recordings(root: Path, scenario: str) -> list[Path]:
    """The scenario's vehicle track files, by recording number (pedestrian files are not paired)."""
    folder = root / "recorded_trackfiles" / scenario
    if not folder.is_dir():
        return []
    files = [p for p in folder.iterdir() if _RECORDING.match(p.name)]
    return sorted(files, key=lambda p: int(_RECORDING.match(p.name).group(1)))  # type: ignore[union-attr]


def map_path(root: Path, scenario: str) -> Path | None:
    """The scenario's Lanelet2 map, or None when the root has none (the stop rule is then skipped)."""
    path = root / "maps" / f"{scenario}.osm"
    return path if path.is_file() else None
