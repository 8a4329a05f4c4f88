"""The rule labels' windows of given pairs, in frames, for drawing beside IDE-Net's predicted window.

Uses the same rules and thresholds as the training labels (:mod:`idenet_train.labels`), so the picture
shows what the model was trained to reproduce. Needs the recording's map for the stop-sign rule; without
one only the time-to-collision rule runs, as in labelling.
"""

from __future__ import annotations

import os
from collections.abc import Iterable

import numpy as np

from idenet_infer.pairs import pairs_by_ids
from idenet_infer.tracks import Tracks
from idenet_viz.pair_plots import RuleWindows


def rule_windows(
    tracks: Tracks, pair_ids: Iterable[tuple[str, str]], map_path: str | os.PathLike | None
) -> RuleWindows:
    """Per pair ``(track_id_1, track_id_2)``: ``(start_frame, end_frame)`` of the rule window in the input's
    frame ids (as results give them), or None where the rules call the pair not interacting or not sure."""
    from idenet_train.labels import POSITIVE, LabelConfig, combine, pair_steps, stop_rule, ttc_rule
    from idenet_viz.map_layer import load_scenario_map

    wanted = list(dict.fromkeys(pair_ids))
    if not wanted:
        return {}
    pairs = pairs_by_ids(tracks, wanted)
    zones = load_scenario_map(map_path).stop_zones if map_path is not None else ()
    config = LabelConfig()
    labels = combine(
        ttc_rule(tracks, pairs, config, pair_steps(tracks, pairs)), stop_rule(tracks, pairs, zones, config)
    )
    windows: dict[tuple[str, str], tuple[int, int] | None] = {}
    for k, key in enumerate(wanted):
        first = int(pairs.first_frame[k])
        positive = labels.whether[k] == POSITIVE and labels.start[k] >= 0
        ends = tracks.input_frames(np.array([first + labels.start[k], first + labels.end[k]]))  # as results give
        windows[key] = (int(ends[0]), int(ends[1])) if positive else None
    return windows
