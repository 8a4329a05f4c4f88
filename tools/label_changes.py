"""What each change of labels v2 (issue 11) moved on the shared recordings, one change at a time.

Run from the repository root: ``python tools/label_changes.py [--data ROOT] [--scenario FT ...] [--json OUT]``.
Every recording is labelled with today's rules and, for each change, with that change alone reverted to
its v1 reading (all else as today), and the final labels are compared pair by pair:

* ``stop_signs``: stop positions from ``stop_line`` ways only (v1's map reader; MA's ``all_way_stop`` lines
  are ``stop_line`` ways), not from the reference lines of stop-sign elements (FT) or the ends of their
  yielding lanelets (GL);
* ``precedence``: where the stop rule applies, its verdict and window decide (v1's ``combine``);
* ``front_zone``: a front zone 10 m deep instead of 20 m;
* ``following``: v1's following test, no collision point with less than 3 m of path ahead of either car
  at the pair's start, instead of "one car starts on the other's path" (merges and cut-ins);

``no-start windows`` change windows, not labels: ``idenet label-stats`` gives their share and lengths, and
``tools/label_diff.py`` compares them with v1's windows. The reverts are emulated here (the v1 following
test by replacing :func:`idenet_train.labels.collision_points`' ``starts_on_path`` while this tool runs),
so this measures each change against today's code, not against a v1 checkout; ``tools/label_diff.py``
does the latter, for all changes together. This is how the tables "what each change moved" of
docs/DATA.md and docs/LABELS.md were made.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np

from idenet_infer.layout import map_path, scenario_recordings, short_name
from idenet_infer.pairs import co_present_pairs, rows_at
from idenet_infer.tracks import load_tracks
from idenet_train import labels
from idenet_train.labels import LabelConfig, RuleLabels, StopLabels, combine
from idenet_train.maps import load_map

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools._cli import interruptible

CHANGES = ("stop_signs", "precedence", "front_zone", "following")
#: v1's following test: a collision point needs this much path ahead of both cars at the pair's start.
V1_MIN_APPROACH_M = 3.0
NAME = {1: "+", 0: "-", -100: "?"}


@contextmanager
def v1_following() -> Iterator[None]:
    """While active, :func:`idenet_train.labels.ttc_rule` applies v1's 3 m approach test instead of v2's."""
    original = labels.collision_points

    def patched(tracks, pairs, s_row, config, *args, **kwargs):  # type: ignore[no-untyped-def]
        cp = original(tracks, pairs, s_row, config, *args, **kwargs)
        s0a = s_row[rows_at(tracks, pairs.a, pairs.first_frame)]
        s0b = s_row[rows_at(tracks, pairs.b, pairs.first_frame)]
        with np.errstate(invalid="ignore"):
            enough = (cp.sa - s0a >= V1_MIN_APPROACH_M) & (cp.sb - s0b >= V1_MIN_APPROACH_M)
        return replace(cp, starts_on_path=~enough)

    labels.collision_points = patched
    try:
        yield
    finally:
        labels.collision_points = original


def v1_combine(ttc: RuleLabels, stop: StopLabels) -> RuleLabels:
    """v1's precedence: the stop rule's verdict and window wherever it applies."""
    use = stop.applies
    return RuleLabels(
        whether=np.where(use, stop.labels.whether, ttc.whether).astype(np.int8),
        start=np.where(use, stop.labels.start, ttc.start).astype(np.int32),
        end=np.where(use, stop.labels.end, ttc.end).astype(np.int32),
    )


def recording_changes(path: Path, zones: tuple, config: LabelConfig) -> dict[str, Counter]:
    """Per change, the transitions ``v1 reading>today`` of the final label over the recording's pairs."""
    tracks = load_tracks(path)
    min_frames = max(1, round(config.min_overlap_s * 1000 / tracks.frame_interval_ms))
    pairs = co_present_pairs(tracks, min_frames)
    steps = labels.pair_steps(tracks, pairs)
    ttc = labels.ttc_rule(tracks, pairs, config, steps)
    stop = labels.stop_rule(tracks, pairs, zones, config)
    today = combine(ttc, stop).whether
    with v1_following():
        ttc_v1 = labels.ttc_rule(tracks, pairs, config, steps)
    line_zones = tuple(z for z in zones if z.source == "stop_line")
    stop_lines_only = stop if len(line_zones) == len(zones) else labels.stop_rule(tracks, pairs, line_zones, config)
    reverted = {
        "stop_signs": combine(ttc, stop_lines_only).whether,
        "precedence": v1_combine(ttc, stop).whether,
        "front_zone": combine(
            ttc, labels.stop_rule(tracks, pairs, zones, replace(config, front_zone_depth_m=10.0))
        ).whether,
        "following": combine(ttc_v1, stop).whether,
    }
    return {
        change: Counter(f"{NAME[int(a)]}>{NAME[int(b)]}" for a, b in zip(before, today, strict=True) if a != b)
        | Counter({"pairs": len(today)})
        for change, before in reverted.items()
    }


@interruptible("--json was not written")
def main() -> int | None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--scenario", action="append")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    config = LabelConfig()
    root, files = scenario_recordings(args.data, args.scenario)
    table: dict[str, dict[str, Counter]] = {}
    for name, paths in files.items():
        mp = map_path(root, name)
        zones = load_map(mp).stop_zones if mp is not None else ()
        per = {c: Counter() for c in CHANGES}
        for path in paths:
            for change, counts in recording_changes(path, zones, config).items():
                per[change].update(counts)
        table[short_name(name)] = per
        print(short_name(name), {c: dict(sorted(per[c].items())) for c in CHANGES}, flush=True)
    if args.json:
        args.json.write_text(
            json.dumps({s: {c: dict(v) for c, v in p.items()} for s, p in table.items()}, indent=2) + "\n"
        )


if __name__ == "__main__":
    raise SystemExit(main())
