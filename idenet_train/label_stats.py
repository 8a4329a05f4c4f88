"""Where the labels come from: per-scenario counts of the two rules *before* balancing.

``idenet label`` reports only what survives balancing (#samples, #positive, #negative, #not-sure). How
many pairs a scenario has, how many negatives balancing throws away, how often the stop-sign rule decides
a pair and what the TTC rule contributes are just as much part of the data description (``docs/DATA.md``),
and every figure we report has to come from a command anyone can rerun. This module computes them with
the very function the labeller uses (:func:`idenet_train.labels.label_pairs`: the co-present pairs, both
rules and their combination, with the map's stop zones), so a rule change shows up here and in the cache
alike; no rule is re-implemented. It skips what only the cache needs (the features) and keeps only counts
and window lengths of each recording once it is labelled.

Counts after balancing are implied: balancing keeps every positive and not-sure pair and
``min(#positive, #negative)`` negatives per scenario, whatever the seed (only *which* negatives depends on
it), so :meth:`ScenarioLabelStats.balanced` equals the table ``idenet label`` prints.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idenet_infer.tracks import Tracks, load_tracks
from idenet_train.data_root import map_path, recording_name, scenario_recordings
from idenet_train.labels import NEGATIVE, NOT_SURE, POSITIVE, LabelConfig, label_pairs
from idenet_train.maps import StopZone, load_map


@dataclass(frozen=True)
class RecordingLabelStats:
    """Rule counts of one recording, over all its co-present pairs (before balancing)."""

    recording: str
    pairs: int
    positive: int  # final labels (stop rule where it applies, else TTC rule)
    negative: int
    not_sure: int
    stop_applies: int
    stop_positive: int
    stop_negative: int
    stop_not_sure: int
    ttc_positive: int  # TTC verdicts among the pairs where the stop rule does not apply
    ttc_not_sure: int
    ttc_positive_all: int  # TTC positives over all pairs (what the TTC rule alone would give)
    windows: np.ndarray = field(repr=False)  # int [#positive]: when-window length in steps, inclusive

    def as_dict(self) -> dict[str, int | str]:
        return {k: v for k, v in self.__dict__.items() if k != "windows"}


@dataclass(frozen=True)
class ScenarioLabelStats:
    """One scenario's rule counts: the sums over its recordings, plus the window lengths of all positives."""

    scenario: str
    stop_lines: int | None  # stop lines of the scenario's map; None when the root has no map for it
    recordings: list[RecordingLabelStats]

    def total(self, name: str) -> int:
        """The sum of a count field of :class:`RecordingLabelStats` over the recordings."""
        return sum(int(getattr(r, name)) for r in self.recordings)

    @property
    def windows(self) -> np.ndarray:
        return np.concatenate([r.windows for r in self.recordings]) if self.recordings else np.zeros(0, np.int64)

    @property
    def median_window(self) -> float | None:
        """Median *when*-window length of the positives in steps (0.1 s in INTERACTION); None without any."""
        w = self.windows
        return float(np.median(w)) if len(w) else None

    def balanced(self) -> dict[str, int]:
        """What balancing keeps: every positive and not-sure pair, as many negatives as positives."""
        pos, neg, ns = self.total("positive"), self.total("negative"), self.total("not_sure")
        kept = min(pos, neg)
        return {"samples": pos + kept + ns, "positive": pos, "negative": kept, "not_sure": ns}

    def as_dict(self) -> dict[str, object]:
        counts = {name: self.total(name) for name in COUNTS}
        return {
            "scenario": self.scenario,
            "stop_lines": self.stop_lines,
            "n_recordings": len(self.recordings),
            **counts,
            "median_window_steps": self.median_window,
            "balanced": self.balanced(),
            "recordings": [r.as_dict() for r in self.recordings],
        }


#: The count fields summed per scenario (everything of :class:`RecordingLabelStats` but names and windows).
COUNTS = (
    "pairs",
    "positive",
    "negative",
    "not_sure",
    "stop_applies",
    "stop_positive",
    "stop_negative",
    "stop_not_sure",
    "ttc_positive",
    "ttc_not_sure",
    "ttc_positive_all",
)


def recording_label_stats(
    tracks: Tracks, stop_zones: Sequence[StopZone], config: LabelConfig | None = None, *, recording: str | None = None
) -> RecordingLabelStats:
    """Rule counts of one recording, from the same :func:`~idenet_train.labels.label_pairs` as
    :func:`idenet_train.dataset.label_recording`; only the per-rule verdicts, which ``label_recording``
    folds into one label, are kept apart here.
    """
    rules = label_pairs(tracks, stop_zones, config or LabelConfig())
    pairs, ttc, stop, final = rules.pairs, rules.ttc, rules.stop, rules.combined
    applies = stop.applies
    sw, tw, w = stop.labels.whether, ttc.whether, final.whether
    pos = w == POSITIVE

    def count(mask: np.ndarray) -> int:
        return int(np.count_nonzero(mask))

    return RecordingLabelStats(
        recording=recording if recording is not None else recording_name(tracks.source),
        pairs=len(pairs),
        positive=count(pos),
        negative=count(w == NEGATIVE),
        not_sure=count(w == NOT_SURE),
        stop_applies=count(applies),
        stop_positive=count(applies & (sw == POSITIVE)),
        stop_negative=count(applies & (sw == NEGATIVE)),
        stop_not_sure=count(applies & (sw == NOT_SURE)),
        ttc_positive=count(~applies & (tw == POSITIVE)),
        ttc_not_sure=count(~applies & (tw == NOT_SURE)),
        ttc_positive_all=count(tw == POSITIVE),
        windows=(final.end[pos] - final.start[pos] + 1).astype(np.int64),
    )


def label_stats(
    data: str | Path | None = None,
    scenario_names: Sequence[str] | None = None,
    config: LabelConfig | None = None,
    on_recording: Callable[[str, Path, int, int], None] | None = None,
) -> list[ScenarioLabelStats]:
    """Per scenario (all under the root, or the named ones: full or short names), the rule counts before
    balancing, over every vehicle recording.

    The root is resolved as ``idenet label`` resolves it (``data``, else ``$IDENET_DATA``, else
    ``../shared/interaction``); a scenario without a map gets no stop rule, as in the labeller.
    ``on_recording(scenario, path, done, total)`` is called before each recording is labelled, with the
    number of recordings done so far and in all (for a progress bar). Raises
    :class:`~idenet_train.data_root.DataError` for a bad root or scenario and
    :class:`~idenet_infer.tracks.TrackFileError` / ``OSError`` for an unreadable track file or map.
    """
    config = config or LabelConfig()
    root, files = scenario_recordings(data, scenario_names)
    total, done = sum(len(f) for f in files.values()), 0
    out = []
    for name, paths in files.items():
        mp = map_path(root, name)
        zones = load_map(mp).stop_zones if mp is not None else ()
        rows = []
        for path in paths:
            if on_recording is not None:
                on_recording(name, path, done, total)
            rows.append(recording_label_stats(load_tracks(path), zones, config, recording=recording_name(path)))
            done += 1
        out.append(ScenarioLabelStats(name, len(zones) if mp is not None else None, rows))
    return out


def totals(stats: Sequence[ScenarioLabelStats]) -> dict[str, object]:
    """Sums over scenarios; the median window is over the positives of all of them together."""
    windows = np.concatenate([s.windows for s in stats]) if stats else np.zeros(0)
    balanced = [s.balanced() for s in stats]
    return {
        "n_recordings": sum(len(s.recordings) for s in stats),
        **{name: sum(s.total(name) for s in stats) for name in COUNTS},
        "median_window_steps": float(np.median(windows)) if len(windows) else None,
        "balanced": {k: sum(b[k] for b in balanced) for k in ("samples", "positive", "negative", "not_sure")},
    }
