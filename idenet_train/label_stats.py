"""Where the labels come from: per-scenario counts of the two rules *before* balancing.

``idenet label`` reports only what survives balancing (#samples, #positive, #negative, #not-sure). How
many pairs a scenario has, how many negatives balancing throws away, how many stop positions each map
source gives, which rule calls a pair positive (stop, TTC or both), how many pairs the "most positive
verdict wins" precedence moved and how the TTC windows without the paper's ``l_start`` compare with the
others are just as much part of the data description (``docs/DATA.md``),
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

from idenet_infer.layout import recording_name
from idenet_infer.tracks import Tracks
from idenet_train.dataset import balanced_counts, label_scenarios
from idenet_train.labels import (
    NEGATIVE,
    NOT_SURE,
    POSITIVE,
    RULE_BOTH,
    RULE_STOP,
    RULE_TTC,
    START_ACUTE,
    START_NEAR,
    LabelConfig,
    label_pairs,
)
from idenet_train.maps import StopZone, stop_sources


def stop_rule_note(has_map: bool, stop_positions: int) -> str | None:
    """Why a scenario's stop rule labels nothing, if it does not (no map, or no stop positions in it): what
    ``idenet label`` and ``idenet label-stats`` note, in one wording."""
    if not has_map:
        return "no map: the stop rule labels nothing"
    return "the map has no stop positions: the stop rule labels nothing" if stop_positions == 0 else None


@dataclass(frozen=True)
class RecordingLabelStats:
    """Rule counts of one recording, over all its co-present pairs (before balancing)."""

    recording: str
    pairs: int
    positive: int  # final labels: the most positive verdict of the two rules
    negative: int
    not_sure: int
    stop_applies: int
    stop_positive: int
    stop_negative: int
    stop_not_sure: int
    ttc_positive: int  # the TTC rule's verdicts over all pairs
    ttc_not_sure: int
    positive_stop: int  # final positives that only the stop rule calls positive
    positive_ttc: int  # ... only the TTC rule
    positive_both: int  # ... both rules
    #: pairs the stop rule applies to with a less positive verdict than the TTC rule's: before labels v2 the
    #: stop rule decided there, so these are what the precedence change moved; ``_positive``: TTC positive
    precedence_moved: int
    precedence_moved_positive: int
    ttc_no_start: int  # TTC positives without the paper's l_start (one car through before both are near)
    ttc_no_start_acute: int  # ... of which no step has both TTCs within ttc_negative_s either
    windows: np.ndarray = field(repr=False)  # int [#positive]: final when-window length in steps, inclusive
    ttc_windows: np.ndarray = field(repr=False)  # int [#TTC positive]: the TTC rule's window lengths
    ttc_start_kind: np.ndarray = field(repr=False)  # int8 [#TTC positive]: START_* of each TTC window

    def as_dict(self) -> dict[str, int | str]:
        return {k: v for k, v in self.__dict__.items() if not isinstance(v, np.ndarray)}


def window_summary(lengths: np.ndarray) -> dict[str, float | int | None]:
    """Count, median and quartiles of window lengths (steps of 0.1 s); None without any window."""
    if not len(lengths):
        return {"n": 0, "median": None, "q1": None, "q3": None}
    q1, median, q3 = np.percentile(lengths, [25, 50, 75])
    return {"n": len(lengths), "median": float(median), "q1": float(q1), "q3": float(q3)}


@dataclass(frozen=True)
class ScenarioLabelStats:
    """One scenario's rule counts: the sums over its recordings, plus the window lengths of all positives."""

    scenario: str
    #: how many stop positions each source of the map gave (:func:`idenet_train.maps.stop_sources`); None
    #: when the root has no map for the scenario
    stop_sources: dict[str, int] | None
    recordings: list[RecordingLabelStats]

    @property
    def stop_lines(self) -> int | None:
        """Stop positions of the scenario's map, all sources together (None without a map)."""
        return None if self.stop_sources is None else sum(self.stop_sources.values())

    @property
    def note(self) -> str | None:
        """Why the stop rule cannot label anything here, if it cannot (no map, or none of its stop positions)."""
        return stop_rule_note(self.stop_sources is not None, self.stop_lines or 0)

    def total(self, name: str) -> int:
        """The sum of a count field of :class:`RecordingLabelStats` over the recordings."""
        return sum(int(getattr(r, name)) for r in self.recordings)

    def _concat(self, name: str) -> np.ndarray:
        parts = [getattr(r, name) for r in self.recordings]
        return np.concatenate(parts) if parts else np.zeros(0, np.int64)

    @property
    def windows(self) -> np.ndarray:
        return self._concat("windows")

    @property
    def median_window(self) -> float | None:
        """Median *when*-window length of the positives in steps (0.1 s in INTERACTION); None without any."""
        return window_summary(self.windows)["median"]  # type: ignore[return-value]

    def ttc_windows(self, no_start: bool) -> np.ndarray:
        """Lengths of the TTC rule's windows with the paper's ``l_start`` (False) or without it (True)."""
        kind = self._concat("ttc_start_kind")
        return self._concat("ttc_windows")[(kind != START_NEAR) == no_start]

    def balanced(self) -> dict[str, int]:
        """What balancing keeps: every positive and not-sure pair, as many negatives as positives."""
        return balanced_counts(self.total("positive"), self.total("negative"), self.total("not_sure"))

    def as_dict(self) -> dict[str, object]:
        counts = {name: self.total(name) for name in COUNTS}
        ttc_pos = counts["ttc_positive"]
        return {
            "scenario": self.scenario,
            "stop_sources": self.stop_sources,
            "stop_lines": self.stop_lines,
            "note": self.note,
            "n_recordings": len(self.recordings),
            **counts,
            "median_window_steps": self.median_window,
            "windows": window_summary(self.windows),
            "ttc_no_start_share": counts["ttc_no_start"] / ttc_pos if ttc_pos else None,
            "ttc_windows_normal": window_summary(self.ttc_windows(no_start=False)),
            "ttc_windows_no_start": window_summary(self.ttc_windows(no_start=True)),
            "balanced": self.balanced(),
            "recordings": [r.as_dict() for r in self.recordings],
        }


#: The count fields summed per scenario (everything of :class:`RecordingLabelStats` but names and arrays).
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
    "positive_stop",
    "positive_ttc",
    "positive_both",
    "precedence_moved",
    "precedence_moved_positive",
    "ttc_no_start",
    "ttc_no_start_acute",
)

_RANK = {NEGATIVE: 0, NOT_SURE: 1, POSITIVE: 2}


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
    pos, ttc_pos = w == POSITIVE, tw == POSITIVE
    rank = np.vectorize(_RANK.__getitem__, otypes=[np.int8])
    moved = applies & (rank(sw) < rank(tw)) if len(w) else np.zeros(0, bool)
    kind = ttc.start_kind if ttc.start_kind is not None else np.zeros(len(w), np.int8)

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
        ttc_positive=count(ttc_pos),
        ttc_not_sure=count(tw == NOT_SURE),
        positive_stop=count(rules.rules == RULE_STOP),
        positive_ttc=count(rules.rules == RULE_TTC),
        positive_both=count(rules.rules == RULE_BOTH),
        precedence_moved=count(moved),
        precedence_moved_positive=count(moved & ttc_pos),
        ttc_no_start=count(ttc_pos & (kind != START_NEAR)),
        ttc_no_start_acute=count(ttc_pos & (kind == START_ACUTE)),
        windows=(final.end[pos] - final.start[pos] + 1).astype(np.int64),
        ttc_windows=(ttc.end[ttc_pos] - ttc.start[ttc_pos] + 1).astype(np.int64),
        ttc_start_kind=kind[ttc_pos],
    )


def label_stats(
    data: str | Path | None = None,
    scenario_names: Sequence[str] | None = None,
    config: LabelConfig | None = None,
    on_recording: Callable[[str, Path, int, int], None] | None = None,
    *,
    yield_signs: bool = False,
) -> list[ScenarioLabelStats]:
    """Per scenario (all under the root, or the named ones: full or short names), the rule counts before
    balancing, over every vehicle recording.

    The root is resolved as ``idenet label`` resolves it (``data``, else ``$IDENET_DATA``, else
    ``../shared/interaction``); a scenario without a map gets no stop rule, as in the labeller, and
    ``yield_signs`` reads yield signs' reference lines as stop positions too (off in the labeller).
    ``on_recording(scenario, path, done, total)`` is called before each recording is labelled, with the
    number of recordings done so far and in all (for a progress bar). Raises
    :class:`~idenet_infer.layout.DataError` for a bad root or scenario and
    :class:`~idenet_infer.tracks.TrackFileError` / ``OSError`` for an unreadable track file or map.
    """
    config = config or LabelConfig()

    def label(scenario: str, path: Path, tracks: Tracks, zones: Sequence[StopZone]) -> RecordingLabelStats:
        return recording_label_stats(tracks, zones, config, recording=recording_name(path))

    walk = label_scenarios(label, data, scenario_names, on_recording, yield_signs=yield_signs)
    return [
        ScenarioLabelStats(name, stop_sources(zones) if zones is not None else None, rows) for name, zones, rows in walk
    ]


def totals(stats: Sequence[ScenarioLabelStats]) -> dict[str, object]:
    """Sums over scenarios; the median window is over the positives of all of them together."""
    windows = np.concatenate([s.windows for s in stats]) if stats else np.zeros(0)
    normal = np.concatenate([s.ttc_windows(no_start=False) for s in stats]) if stats else np.zeros(0)
    no_start = np.concatenate([s.ttc_windows(no_start=True) for s in stats]) if stats else np.zeros(0)
    balanced = [s.balanced() for s in stats]
    counts = {name: sum(s.total(name) for s in stats) for name in COUNTS}
    return {
        "n_recordings": sum(len(s.recordings) for s in stats),
        **counts,
        "median_window_steps": window_summary(windows)["median"],
        "windows": window_summary(windows),
        "ttc_no_start_share": counts["ttc_no_start"] / counts["ttc_positive"] if counts["ttc_positive"] else None,
        "ttc_windows_normal": window_summary(normal),
        "ttc_windows_no_start": window_summary(no_start),
        "balanced": {k: sum(b[k] for b in balanced) for k in ("samples", "positive", "negative", "not_sure")},
    }
