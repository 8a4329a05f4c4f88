"""The label cache: written by :func:`build_cache` (``idenet label``) and read by the training commands, with
one-line errors for the usual mistakes.

``--data`` of ``idenet train|evaluate|experiments`` is the label cache that ``idenet label`` writes
(``DIR/<scenario>/<recording>.npz``), not the INTERACTION root: labelling takes minutes and is done once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from idenet_infer.layout import DataError, is_dataset_root, short_name
from idenet_train.dataset import Samples, load_samples

if TYPE_CHECKING:
    from idenet_infer.tracks import Tracks
    from idenet_train.maps import StopZone

#: Per scenario, the paper's balanced counts: name, #samples, #positive, #negative, #not-sure.
ScenarioCounts = tuple[str, int, int, int, int]


def build_cache(
    out: Path,
    data: str | Path | None = None,
    scenario_names: Sequence[str] | None = None,
    on_recording: Callable[[str, Path, int, int], None] | None = None,
    on_note: Callable[[str], None] | None = None,
) -> list[ScenarioCounts]:
    """Label every co-present vehicle pair of the chosen scenarios' recordings with the rules and save them as
    ``out/<scenario>/<recording>.npz`` (what ``idenet label`` does); returns the paper's statistics table.

    The root and scenarios are resolved as in :func:`~idenet_infer.layout.scenario_recordings`; a
    scenario without a map gets no stop rule. A scenario's files are written only once all its
    recordings are labelled (a bad track file leaves them as they were), each atomically over its old one,
    and files of recordings no longer in the dataset are removed last: an interrupt while writing leaves
    every recording's file whole, old or new, and none missing.
    ``on_recording(scenario, path, done, total)`` is called before each recording, as in
    :func:`idenet_train.label_stats.label_stats` (for a progress bar); ``on_note(text)`` once for each
    scenario whose stop rule can label nothing (no map, or no stop positions in it), which a user labelling
    a dataset without maps would otherwise not learn. Raises
    :class:`~idenet_infer.layout.DataError` for a bad root or scenario and
    :class:`~idenet_infer.tracks.TrackFileError` / ``OSError`` for an unreadable track file or map.
    """
    import numpy as np

    from idenet_train.dataset import balanced_counts, label_recording, label_scenarios, save_samples
    from idenet_train.label_stats import stop_rule_note
    from idenet_train.labels import NEGATIVE, NOT_SURE, POSITIVE, LabelConfig

    config = LabelConfig()

    def label(scenario: str, path: Path, tracks: Tracks, zones: Sequence[StopZone]) -> Samples:
        return label_recording(tracks, zones, config, scenario=scenario)

    stats = []
    for name, zones, parts in label_scenarios(label, data, scenario_names, on_recording):
        note = stop_rule_note(zones is not None, len(zones or ()))
        if note is not None and on_note is not None:
            on_note(f"{short_name(name)}: {note}")
        folder = Path(out) / name
        folder.mkdir(parents=True, exist_ok=True)
        written = set()
        for part in parts:  # each over its old file atomically: an interrupt leaves every file whole
            if len(part):
                save_samples(part, folder / f"{part.recording[0]}.npz")
                written.add(f"{part.recording[0]}.npz")
        for stale in folder.glob("*.npz"):  # recordings gone from the dataset: only once all are written
            if stale.name not in written:
                stale.unlink()
        w = np.concatenate([part.whether for part in parts]) if parts else np.zeros(0, np.int8)
        kept = balanced_counts(*(int((w == k).sum()) for k in (POSITIVE, NEGATIVE, NOT_SURE)))
        stats.append((name, *(kept[k] for k in ("samples", "positive", "negative", "not_sure"))))
    return stats


def resolve_cache(data: str | Path) -> Path:
    """The cache folder; a dataset root or an empty folder is refused with what to run instead."""
    path = Path(data)
    if is_dataset_root(path):
        raise DataError(
            f"{path} is the INTERACTION dataset root, not a label cache: run `idenet label --out cache/labels` "
            "first, then pass --data cache/labels"
        )
    if not path.is_dir():
        raise DataError(f"{path}: no such label cache folder (run `idenet label --out {path}` first)")
    if not any(path.glob("*/*.npz")):
        raise DataError(f"{path}: no <scenario>/<recording>.npz files in it (run `idenet label --out {path}` first)")
    return path


def cached_scenarios(cache: Path) -> list[str]:
    return sorted(p.name for p in cache.iterdir() if p.is_dir() and any(p.glob("*.npz")))


def resolve_scenarios(cache: Path, names: Sequence[str] | None) -> list[str]:
    """Full scenario names for full or short names (``FT``), each once, in the order given; all cached
    scenarios when ``names`` is empty."""
    known = cached_scenarios(cache)
    if not names:
        return known
    chosen = []
    for name in names:
        match = [s for s in known if name.lower() in (s.lower(), short_name(s).lower())]
        if not match:
            raise DataError(f"scenario {name!r} is not in {cache}; cached: {', '.join(map(short_name, known))}")
        chosen.append(match[0])
    return list(dict.fromkeys(chosen))  # MA and DR_USA_Intersection_MA name one scenario, listed once


def load_split(cache: Path, scenarios: Sequence[str], split: str, *, balanced: bool = False) -> Samples:
    """One split's samples of the scenarios (every pair, or the paper's balanced subset); refusing an empty
    result."""
    samples = load_samples(cache, scenarios, split, balanced=balanced)
    if len(samples) == 0:
        raise DataError(f"no {split} samples for {', '.join(map(short_name, scenarios))} in {cache}")
    return samples
