"""Labelled samples and their on-disk cache: what ``idenet label`` writes and training reads.

The cache holds **every** co-present vehicle pair of every recording (what ``idenet-tag`` runs on), each
with its combined label, which rules call it positive and the TTC rule's own verdict. The paper's balanced
protocol (every positive and not-sure pair plus as many random negatives per scenario) is drawn from it
when loading (``load_samples(..., balanced=True)``), so one cache serves both the paper's figures and the
every-pair figures users get.

A sample is one vehicle pair over its common frames. Samples of many pairs are stored ragged: one
``features`` array of all steps of all pairs concatenated, plus ``offsets``, so that neither memory nor disk
holds padding, and a cache file is a plain ``.npz`` of numeric and fixed-width string arrays (no pickle)
that loads in well under a second per recording. The cache layout is ``DIR/<scenario>/<recording>.npz``.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TypeVar

import numpy as np

from idenet_infer.files import atomic_write
from idenet_infer.layout import recording_name
from idenet_infer.pairs import FEATURES, agent_features
from idenet_infer.tracks import Tracks
from idenet_train.labels import NEGATIVE, POSITIVE, LabelConfig, label_pairs
from idenet_train.maps import StopZone
from idenet_train.splits import split_of

#: What a caller's labelling returns per recording (:func:`label_scenarios`).
T = TypeVar("T")


def ragged_rows(begin: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The rows ``begin[k] .. begin[k] + lengths[k] - 1`` of every segment k, concatenated (vectorised): how
    pairs (or windows inside them) are cut out of the steps of a ragged table."""
    lengths = np.asarray(lengths, dtype=np.int64)
    starts = np.cumsum(lengths) - lengths
    return np.repeat(np.asarray(begin, dtype=np.int64), lengths) + (
        np.arange(int(lengths.sum())) - np.repeat(starts, lengths)
    )


@dataclass
class Samples:
    """N labelled pairs; S = total steps over all pairs."""

    features: np.ndarray  # float32 [S, 2, F] raw features (idenet_infer.pairs.FEATURES), recording coordinates
    offsets: np.ndarray  # int64 [N+1]; pair i is features[offsets[i]:offsets[i+1]]
    whether: np.ndarray  # int8 [N]: 1, 0 or -100 (not sure)
    when_start: np.ndarray  # int32 [N], step inside the pair (0-based), -1 when no window
    when_end: np.ndarray  # int32 [N], inclusive, -1 when no window
    rules: np.ndarray  # int8 [N]: which rules call the pair positive (labels.RULE_NONE/TTC/STOP/BOTH)
    ttc_whether: np.ndarray  # int8 [N]: the TTC rule's own verdict (what the rules give without a map)
    ttc_start: np.ndarray  # int32 [N]: its window (-1 when none)
    ttc_end: np.ndarray  # int32 [N]
    track_ids: np.ndarray  # str [N, 2]
    first_frame: np.ndarray  # int64 [N]
    scenario: np.ndarray  # str [N]
    recording: np.ndarray  # str [N], e.g. "vehicle_tracks_000"

    def __len__(self) -> int:
        return len(self.whether)

    @property
    def lengths(self) -> np.ndarray:
        """Steps per pair."""
        return np.diff(self.offsets)

    def pair(self, i: int) -> np.ndarray:
        """Features [T, 2, F] of pair ``i``."""
        return self.features[self.offsets[i] : self.offsets[i + 1]]

    def subset(self, idx: np.ndarray | Sequence[int]) -> Samples:
        """The samples at ``idx`` (indices or a boolean mask), in that order."""
        idx = np.asarray(idx)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        idx = idx.astype(np.int64)
        lengths = self.lengths[idx]
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        return Samples(
            features=self.features[ragged_rows(self.offsets[idx], lengths)],
            offsets=offsets,
            **{f.name: getattr(self, f.name)[idx] for f in fields(self) if f.name not in ("features", "offsets")},
        )

    @staticmethod
    def concat(parts: Sequence[Samples]) -> Samples:
        """All samples of ``parts`` in order (an empty list gives empty samples)."""
        if not parts:
            return empty_samples()
        lengths = np.concatenate([p.lengths for p in parts])
        return Samples(
            features=np.concatenate([p.features for p in parts]),
            offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
            **{
                f.name: np.concatenate([getattr(p, f.name) for p in parts])
                for f in fields(Samples)
                if f.name not in ("features", "offsets")
            },
        )


def empty_samples() -> Samples:
    return Samples(
        features=np.zeros((0, 2, len(FEATURES)), np.float32),
        offsets=np.zeros(1, np.int64),
        whether=np.zeros(0, np.int8),
        when_start=np.zeros(0, np.int32),
        when_end=np.zeros(0, np.int32),
        rules=np.zeros(0, np.int8),
        ttc_whether=np.zeros(0, np.int8),
        ttc_start=np.zeros(0, np.int32),
        ttc_end=np.zeros(0, np.int32),
        track_ids=np.zeros((0, 2), dtype="<U1"),
        first_frame=np.zeros(0, np.int64),
        scenario=np.zeros(0, dtype="<U1"),
        recording=np.zeros(0, dtype="<U1"),
    )


def _scenario_of(tracks: Tracks) -> str:
    return Path(tracks.source).parent.name


def label_scenarios(
    label: Callable[[str, Path, Tracks, Sequence[StopZone]], T],
    data: str | Path | None = None,
    scenario_names: Sequence[str] | None = None,
    on_recording: Callable[[str, Path, int, int], None] | None = None,
    *,
    yield_signs: bool = False,
) -> Iterator[tuple[str, tuple[StopZone, ...] | None, list[T]]]:
    """Each chosen scenario's recordings run through ``label(scenario, path, tracks, stop_zones)``: the walk
    that ``idenet label`` (:func:`idenet_train.cache.build_cache`) and ``idenet label-stats``
    (:func:`idenet_train.label_stats.label_stats`) share.

    Yields ``(scenario, stop_zones, results)`` once all of a scenario's recordings are done, so a caller can
    replace a scenario's files only when every recording of it has been read; ``stop_zones`` is None when
    the scenario has no map (no stop rule). The root and scenarios resolve as in
    :func:`~idenet_infer.layout.scenario_recordings`; ``yield_signs`` reads yield signs' reference lines as
    stop positions too. ``on_recording(scenario, path, done, total)`` is called before each recording (for
    a progress bar). Raises :class:`~idenet_infer.layout.DataError` for a bad root or scenario and
    :class:`~idenet_infer.tracks.TrackFileError` / ``OSError`` for an unreadable track file or map.
    """
    from idenet_infer.layout import map_path, scenario_recordings
    from idenet_infer.tracks import load_tracks
    from idenet_train.maps import load_map

    root, files = scenario_recordings(data, scenario_names)
    total, done = sum(len(f) for f in files.values()), 0
    for name, paths in files.items():
        found = map_path(root, name)
        zones = tuple(load_map(found, yield_signs=yield_signs).stop_zones) if found is not None else None
        results = []
        for path in paths:
            if on_recording is not None:
                on_recording(name, path, done, total)
            results.append(label(name, path, load_tracks(path), zones or ()))
            done += 1
        yield name, zones, results


def label_recording(
    tracks: Tracks,
    stop_zones: Sequence[StopZone],
    config: LabelConfig | None = None,
    *,
    scenario: str | None = None,
    recording: str | None = None,
) -> Samples:
    """Every co-present vehicle pair of one recording with its rule label and window, before balancing.

    ``scenario``/``recording`` default to the names in the track file's path
    (``.../<scenario>/vehicle_tracks_NNN.csv.gz``).
    """
    rules = label_pairs(tracks, stop_zones, config or LabelConfig())
    pairs, steps, labels = rules.pairs, rules.steps, rules.combined
    ids = np.array(tracks.ids, dtype=str)
    n = len(pairs)
    return Samples(
        features=np.stack([agent_features(tracks, steps.ra), agent_features(tracks, steps.rb)], axis=1),
        offsets=steps.offsets.astype(np.int64),
        whether=labels.whether,
        when_start=labels.start,
        when_end=labels.end,
        rules=rules.rules,
        ttc_whether=rules.ttc.whether,
        ttc_start=rules.ttc.start,
        ttc_end=rules.ttc.end,
        track_ids=np.stack([ids[pairs.a], ids[pairs.b]], axis=1) if n else np.zeros((0, 2), dtype=str),
        first_frame=pairs.first_frame.astype(np.int64),
        scenario=np.full(n, scenario if scenario is not None else _scenario_of(tracks)),
        recording=np.full(n, recording if recording is not None else recording_name(tracks.source)),
    )


def balance(samples: Samples, seed: int = 0) -> Samples:
    """Per scenario, keep every positive and not-sure sample and a seeded random choice of as many
    negatives as there are positives (all negatives when there are fewer); original order is kept."""
    return samples.subset(balanced_index(samples, seed))


def balanced_counts(positive: int, negative: int, not_sure: int) -> dict[str, int]:
    """What :func:`balance` keeps of a scenario with these counts, whatever the seed: every positive and
    not-sure pair and ``min(positive, negative)`` negatives."""
    kept = min(positive, negative)
    return {"samples": positive + kept + not_sure, "positive": positive, "negative": kept, "not_sure": not_sure}


def balanced_index(samples: Samples, seed: int = 0) -> np.ndarray:
    """The indices :func:`balance` keeps, in order."""
    rng = np.random.default_rng(seed)
    keep = samples.whether != NEGATIVE
    for name in np.unique(samples.scenario):
        in_scenario = samples.scenario == name
        negatives = np.flatnonzero(in_scenario & (samples.whether == NEGATIVE))
        n_pos = int(np.sum(in_scenario & (samples.whether == POSITIVE)))
        chosen = rng.choice(negatives, size=min(n_pos, len(negatives)), replace=False)
        keep[chosen] = True
    return np.flatnonzero(keep)


def save_samples(samples: Samples, path: str | os.PathLike) -> Path:
    """Write samples to one ``.npz`` (uncompressed: loading speed matters more than disk here)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as fh:  # a file object: np.savez adds no .npz suffix to it
        np.savez(fh, **{f.name: getattr(samples, f.name) for f in fields(Samples)})
    return path


def _load_one(path: Path) -> Samples:
    """One cached recording; a damaged or foreign file is a ``DataError`` naming it (rerun ``idenet label``)."""
    from idenet_infer.layout import DataError

    try:
        with np.load(path, allow_pickle=False) as data:
            samples = Samples(**{f.name: data[f.name] for f in fields(Samples)})
        _check_shapes(samples)
        return samples
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise DataError(f"{path}: not a readable label cache file ({reason}); rerun `idenet label`") from None


def _check_shapes(samples: Samples) -> None:
    """``ValueError`` unless the arrays fit together: features of this version's inputs, offsets from 0 up
    to the features' steps, one value per pair in every other array (a cache of another version, or one
    damaged, would otherwise fail deep inside training, or train on wrong pair boundaries)."""
    from idenet_infer.pairs import FEATURES

    if samples.features.ndim != 3 or samples.features.shape[1:] != (2, len(FEATURES)):
        raise ValueError(f"features of shape {samples.features.shape}, this idenet builds [S, 2, {len(FEATURES)}]")
    offsets = samples.offsets
    n = len(offsets) - 1  # the pairs the offsets cut: every other array holds one value per pair
    if offsets.ndim != 1 or n < 0 or offsets[0] != 0 or offsets[-1] != len(samples.features):
        raise ValueError(f"offsets do not cut the {len(samples.features)} steps into pairs")
    if np.any(np.diff(offsets) < 1):
        raise ValueError("offsets do not cut the steps into pairs of at least one step")
    for f in fields(Samples):
        if f.name not in ("features", "offsets") and len(getattr(samples, f.name)) != n:
            raise ValueError(f"{f.name} holds {len(getattr(samples, f.name))} values for {n} pairs")


def load_samples(
    cache_dir: str | os.PathLike,
    scenarios: Sequence[str] | None = None,
    split: str | None = None,
    *,
    balanced: bool = False,
    seed: int = 0,
) -> Samples:
    """Samples cached under ``cache_dir/<scenario>/<recording>.npz``, optionally only some scenarios (full
    or short names such as ``FT``) and one split (``"train"``, ``"val"``, ``"test"``; see
    :mod:`idenet_train.splits`). Every pair, or with ``balanced`` the paper's balanced subset of them
    (:func:`balance` per scenario over the loaded recordings, ``seed``)."""
    samples = Samples.concat([_load_one(f) for f in cache_files(cache_dir, scenarios, split)])
    return balance(samples, seed) if balanced else samples


def cache_files(
    cache_dir: str | os.PathLike, scenarios: Sequence[str] | None = None, split: str | None = None
) -> list[Path]:
    """The recording files :func:`load_samples` reads: ``cache_dir/<scenario>/<recording>.npz`` of the
    scenarios (full or short names; all by default) and the split (all by default), in loading order."""
    root = Path(cache_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no sample cache (run `idenet label --out {root}`)")
    folders = sorted(p for p in root.iterdir() if p.is_dir())
    if scenarios is not None:
        wanted = {s.lower() for s in scenarios}
        folders = [p for p in folders if p.name.lower() in wanted or p.name.split("_")[-1].lower() in wanted]
    return [f for d in folders for f in sorted(d.glob("*.npz")) if split is None or split_of(f.stem) == split]
