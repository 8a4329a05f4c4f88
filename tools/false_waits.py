"""What tells a model's false waits from its stop positives: the map, and not the recording around the pair?

Run from the repository root::

    python tools/false_waits.py --checkpoint models/idenet.pt --data cache/labels --split val

For every pair of the split with a standstill longer than the stop rule's ``stop_positive_s`` (the longest
of either car): the model's call and the rules' label sort it into false positives, stop-rule positives
the model calls and negatives it leaves alone. For each group, six readings of the standing car:

- **the map** (what the rule reads and the model does not): the distance along its heading to the map's
  stop line at the standstill's first step: within the rule's ``stop_reach_m`` (at the line), up to
  ``stop_reach_m + front_zone_depth_m`` short of it, farther, or no line ahead;
- **the spot's stop rate** (map-free, from the whole recording): the share of the recording's other
  vehicles that pass within ``SPOT_M`` of where it stands, heading within ``SPOT_DEG``, and drop below
  ``STOP_MPS`` there (near 1 where everyone stops, as at a stop sign; lower at a yield line);
- **queued** (map-free): a third vehicle stands in the ``QUEUE_M`` x 3 m box ahead of it on more than half
  of its standstill's seconds;
- **stands again ahead** (map-free, from its own track): after the standstill it stands again, for at
  least ``AGAIN_S``, within ``stop_reach_m + front_zone_depth_m`` of driving (a car waiting short of the
  line would move up and stop at it);
- **where the other crosses ahead** (map-free, from the pair alone, what the network's path inputs see):
  how far along the standing car's heading the other car passes closest to that line during the
  standstill (within ``CROSS_M`` of it); a car standing short of the line would see the traffic it waits
  for pass farther ahead;
- **others stop ahead** (map-free, from the whole recording: a stop line learnt from where the traffic
  stops): of the other vehicles' first-in-queue stops (a standstill of at least ``AGAIN_S`` with no vehicle
  standing in the ``QUEUE_M`` box ahead) in its lane (within ``SPOT_M`` of its heading line, heading within
  ``SPOT_DEG``), the share lying ``AT_SPOT_M`` to ``AHEAD_M`` ahead of it rather than within ``AT_SPOT_M``
  of its spot; near 1 where the traffic stops at a line farther on, as for a car waiting short of it.

Then the best F1 that vetoes of the model's calls by the map-free readings reach (the spot's stop rate,
standing again, the crossing distance, the others' stops ahead), and the F1 of the others-stop-ahead share
stacked on ``p_whether`` by a logistic regression fitted on the other recordings (``stacked_calls``; needs
scikit-learn, the ``viz`` extra). If the map-free readings separated the groups, a recording-level input
could buy precision; the table says whether they do. About 1.5 minutes for the validation split on the
2-core VM (the recordings are read from the INTERACTION root, ``--root``, as ``.csv`` or ``.csv.gz``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from idenet_cli.evaluate_cmd import markdown_head, markdown_row  # noqa: E402

from idenet_infer.layout import (  # noqa: E402
    TRACKS,
    is_dataset_root,
    map_path,
    recording_name,
    recordings,
    resolve_root,
    short_name,
)
from idenet_train.cache import DataError, load_split, resolve_cache, resolve_scenarios  # noqa: E402
from idenet_train.dataset import Samples  # noqa: E402
from idenet_train.evaluate import detection_metrics  # noqa: E402
from idenet_train.features import STEP_S  # noqa: E402
from idenet_train.labels import NEGATIVE, POSITIVE, RULE_STOP, LabelConfig  # noqa: E402
from tools._cli import interruptible  # noqa: E402

#: The spot: other vehicles passing within this many metres, heading within this many degrees.
SPOT_M, SPOT_DEG = 2.0, 30.0
#: A vehicle that drops below this speed (m/s) at the spot stopped there.
STOP_MPS = 1.0
#: A spot passed by fewer vehicles than this has no stop rate; a lane with fewer first-in-queue stops (at
#: the spot and ahead together) no others-stop-ahead share.
MIN_PASSING = 4
#: Depth (m) of the box ahead in which a standing third vehicle makes the car queued.
QUEUE_M = 10.0
#: A later standstill counts when it lasts at least this long (s).
AGAIN_S = 1.0
#: The other car crosses the standing car's heading line when it passes within this many metres of it.
CROSS_M = 3.0
#: Another vehicle's first-in-queue stop is at the car's spot within this many metres along its heading ...
AT_SPOT_M = 4.0
#: ... and ahead of it from ``AT_SPOT_M`` to here (the stop rule's reach plus its front zone, 26 m).
AHEAD_M = LabelConfig().stop_reach_m + LabelConfig().front_zone_depth_m


def longest_standstills(samples: Samples, longer_s: float, stop_mps: float) -> np.ndarray:
    """Per pair: (agent, first step, end step) of the longest standstill longer than ``longer_s`` of
    either car (car 1's on a tie, the earliest of a car's equally long ones; end exclusive), or -1s where
    there is none."""
    from idenet_train.baselines import longest_runs

    standing = np.hypot(samples.features[..., 2], samples.features[..., 3]) < stop_mps  # [S, 2]
    runs = [longest_runs(standing[:, agent], samples.offsets) for agent in range(2)]
    lengths = np.stack([np.where(start >= 0, end - start + 1, 0) for start, end in runs], axis=1)  # [N, 2]
    agent = (lengths[:, 1] > lengths[:, 0]).astype(np.int64)
    pick = np.arange(len(samples))
    start = np.where(agent == 0, runs[0][0], runs[1][0])
    found = np.stack([agent, start, start + lengths[pick, agent]], axis=1)
    found[lengths[pick, agent] * STEP_S <= longer_s] = -1
    return found


def data_root(given: Path | None) -> Path:
    """The INTERACTION root the recordings are read from: ``--root``, else ``$IDENET_DATA``, else the
    default location (:func:`~idenet_infer.layout.resolve_root`); :class:`DataError` naming ``--root``."""
    if given is not None and not is_dataset_root(given):
        raise DataError(f"--root {given}: not an INTERACTION data root (it has no {TRACKS}/ folder)")
    try:
        return resolve_root(given)
    except DataError as err:
        raise DataError(f"{err}; give the INTERACTION root with --root") from None


def recording_file(root: Path, scenario: str, recording: str) -> Path:
    """The track file of one cached recording under the INTERACTION ``root``, ``.csv`` or ``.csv.gz``
    (:func:`~idenet_infer.layout.recordings`); :class:`DataError` naming ``--root`` where it has none."""
    for path in recordings(root, scenario):
        if recording_name(path) == recording:
            return path
    raise DataError(
        f"--root {root}: no {TRACKS}/{scenario}/{recording}.csv or .csv.gz; give the INTERACTION root the "
        "label cache was made from"
    )


def readings(samples: Samples, standstills: np.ndarray, root: Path, rule: LabelConfig) -> dict[str, np.ndarray]:
    """Per pair with a standstill: the map's distance to the stop line ahead, the spot's stop rate, the
    queued share and the driving distance to its next standstill (inf: none; NaN where no standstill)."""
    from idenet_infer.tracks import load_tracks
    from idenet_train.maps import distance_to_stop_line, load_map

    n = len(samples)
    keys = ("line_m", "spot_rate", "queued", "again_m", "cross_m", "stops_ahead")
    out = {key: np.full(n, np.nan) for key in keys}
    cos_spot = np.cos(np.radians(SPOT_DEG))
    zones_of: dict[str, tuple] = {}  # each scenario's map is read once
    for scenario, recording in sorted(set(zip(samples.scenario, samples.recording, strict=True))):
        tracks = load_tracks(recording_file(root, scenario, recording))
        if scenario not in zones_of:
            found = map_path(root, scenario)
            zones_of[scenario] = tuple(load_map(found).stop_zones) if found is not None else ()
        zones = zones_of[scenario]
        track = tracks.track_of_row
        vehicle = tracks.is_vehicle[track]
        ids = np.array(tracks.ids, dtype=str)[track]
        speed = np.hypot(tracks.vx, tracks.vy)
        order = np.argsort(tracks.frame_id, kind="stable")
        frames, first = np.unique(tracks.frame_id[order], return_index=True)
        bounds = np.r_[first, len(order)]
        stops = first_in_queue_stops(tracks, rule)
        for i in np.flatnonzero((samples.scenario == scenario) & (samples.recording == recording)):
            agent, a, b = standstills[i]
            if agent < 0:
                continue
            f = samples.pair(i)
            x, y, c, s = f[a, agent, 0], f[a, agent, 1], f[a, agent, 4], f[a, agent, 5]
            ahead, _ = distance_to_stop_line(zones, np.array([x]), np.array([y]), np.array([np.arctan2(s, c)]))
            out["line_m"][i] = ahead[0]
            out["cross_m"][i] = crossing_ahead_m(f[a:b, 1 - agent, :2] - (x, y), c, s)
            pair_ids = samples.track_ids[i]
            out["stops_ahead"][i] = stops_ahead_share(stops, x, y, c, s, pair_ids[agent])
            near = vehicle & (np.abs(tracks.x - x) < SPOT_M) & (np.abs(tracks.y - y) < SPOT_M)
            near &= np.hypot(tracks.x - x, tracks.y - y) < SPOT_M
            near &= np.cos(tracks.psi_rad - np.arctan2(s, c)) > cos_spot
            near &= ids != pair_ids[agent]
            passing, which = np.unique(track[near], return_inverse=True)
            if len(passing) >= MIN_PASSING:
                slowest = np.full(len(passing), np.inf)
                np.minimum.at(slowest, which, speed[near])
                out["spot_rate"][i] = float((slowest < STOP_MPS).mean())
            seconds = range(a, b, round(1 / STEP_S))
            queued = 0
            for k in seconds:
                j = np.searchsorted(frames, samples.first_frame[i] + k)
                rows = order[bounds[j] : bounds[j + 1]] if j < len(frames) else order[:0]
                rows = rows[vehicle[rows] & ~np.isin(ids[rows], pair_ids) & (speed[rows] < rule.stop_speed_mps)]
                dx, dy = tracks.x[rows] - f[k, agent, 0], tracks.y[rows] - f[k, agent, 1]
                lon, lat = dx * c + dy * s, dy * c - dx * s
                queued += bool(((lon > 0) & (lon < QUEUE_M) & (np.abs(lat) < 1.5)).any())
            out["queued"][i] = queued / len(seconds)
            own = np.flatnonzero(ids == pair_ids[agent])
            own = own[np.argsort(tracks.frame_id[own], kind="stable")]
            out["again_m"][i] = next_standstill_m(
                tracks.x[own],
                tracks.y[own],
                speed[own] < rule.stop_speed_mps,
                int(np.searchsorted(tracks.frame_id[own], samples.first_frame[i] + b)),
            )
    return out


def first_in_queue_stops(tracks, rule: LabelConfig) -> dict[str, np.ndarray]:
    """Every vehicle's standstills of at least :data:`AGAIN_S` that no standing vehicle queues it behind
    (none in the :data:`QUEUE_M` x 3 m box ahead at its first step): their first step's position and
    heading, and the track's id."""
    track = tracks.track_of_row
    vehicle = tracks.is_vehicle[track]
    standing = vehicle & (np.hypot(tracks.vx, tracks.vy) < rule.stop_speed_mps)
    order = np.lexsort((tracks.frame_id, track))
    t, fr, st = track[order], tracks.frame_id[order], standing[order]
    run_start = np.r_[True, (t[1:] != t[:-1]) | (st[1:] != st[:-1]) | (np.diff(fr) != 1)]
    starts = np.flatnonzero(run_start)
    lengths = np.diff(np.r_[starts, len(order)])
    rows = order[starts[st[starts] & (lengths * STEP_S >= AGAIN_S)]]
    stood = np.flatnonzero(standing)
    stood = stood[np.argsort(tracks.frame_id[stood], kind="stable")]
    stood_frames = tracks.frame_id[stood]
    front = np.ones(len(rows), bool)
    for k, row in enumerate(rows):
        a, b = (
            np.searchsorted(stood_frames, tracks.frame_id[row], side="left"),
            np.searchsorted(stood_frames, tracks.frame_id[row], side="right"),
        )
        others = stood[a:b][track[stood[a:b]] != track[row]]
        c, s = np.cos(tracks.psi_rad[row]), np.sin(tracks.psi_rad[row])
        dx, dy = tracks.x[others] - tracks.x[row], tracks.y[others] - tracks.y[row]
        lon, lat = dx * c + dy * s, dy * c - dx * s
        front[k] = not ((lon > 0) & (lon < QUEUE_M) & (np.abs(lat) < 1.5)).any()
    rows = rows[front]
    ids = np.array(tracks.ids, dtype=str)[track[rows]]
    return {"x": tracks.x[rows], "y": tracks.y[rows], "psi": tracks.psi_rad[rows], "id": ids}


def stops_ahead_share(stops: dict[str, np.ndarray], x: float, y: float, cos: float, sin: float, own: str) -> float:
    """Of the other vehicles' first-in-queue ``stops`` in the lane of a car standing at ``(x, y)`` heading
    ``(cos, sin)``, the share :data:`AT_SPOT_M` to :data:`AHEAD_M` ahead of it rather than at its spot (NaN
    where fewer than :data:`MIN_PASSING` are either)."""
    dx, dy = stops["x"] - x, stops["y"] - y
    lon, lat = dx * cos + dy * sin, dy * cos - dx * sin
    lane = (np.abs(lat) < SPOT_M) & (np.cos(stops["psi"] - np.arctan2(sin, cos)) > np.cos(np.radians(SPOT_DEG)))
    lane &= stops["id"] != own
    ahead = int((lane & (lon > AT_SPOT_M) & (lon <= AHEAD_M)).sum())
    here = int((lane & (np.abs(lon) <= AT_SPOT_M)).sum())
    return ahead / (ahead + here) if ahead + here >= MIN_PASSING else np.nan


def crossing_ahead_m(rel: np.ndarray, cos: float, sin: float) -> float:
    """Distance ahead along the heading ``(cos, sin)`` at which the other car, at positions ``rel`` relative
    to the standing car, passes closest to its heading line (NaN when it never comes within :data:`CROSS_M`
    of the line ahead)."""
    lon = rel[:, 0] * cos + rel[:, 1] * sin
    lat = np.abs(rel[:, 1] * cos - rel[:, 0] * sin)
    ahead = np.flatnonzero((lon > 0) & (lat < CROSS_M))
    return float(lon[ahead[np.argmin(lat[ahead])]]) if len(ahead) else np.nan


def next_standstill_m(x: np.ndarray, y: np.ndarray, standing: np.ndarray, after: int) -> float:
    """Driving distance from the first moving step at or after ``after`` to the first step of the track's
    next standstill of at least :data:`AGAIN_S` (inf where none follows, or the car never moves again: a
    standstill cut off by the end of the pair's common time goes on at ``after``)."""
    need = round(AGAIN_S / STEP_S)
    moving = np.flatnonzero(~standing[after:])
    if not len(moving):
        return np.inf
    start = after + int(moving[0])
    rest = standing[start:].astype(np.int64)
    if len(rest) < need:
        return np.inf
    full = np.flatnonzero(np.convolve(rest, np.ones(need, np.int64), "valid") == need)
    if not len(full):
        return np.inf
    k = start + int(full[0])
    return float(np.hypot(np.diff(x[start : k + 1]), np.diff(y[start : k + 1])).sum())


def group_rows(groups: dict[str, np.ndarray], read: dict[str, np.ndarray], rule: LabelConfig) -> list[list[str]]:
    """One table row per group: pairs, the map's line bands, the spot's stop rate quartiles, queued share,
    share standing again ahead, where the other crosses ahead (quartiles, share of the group crossing),
    share whose lane's first-in-queue stops lie mostly ahead (over half, of pairs with a share)."""
    rows = []
    zone_end = rule.stop_reach_m + rule.front_zone_depth_m
    for name, member in groups.items():
        line, rate, queued = read["line_m"][member], read["spot_rate"][member], read["queued"][member]
        bands = [line <= rule.stop_reach_m, (line > rule.stop_reach_m) & (line <= zone_end)]
        bands += [(line > zone_end) & np.isfinite(line), np.isinf(line)]
        rated = rate[~np.isnan(rate)]
        quartiles = " / ".join(f"{q:.2f}" for q in np.percentile(rated, [25, 50, 75])) if len(rated) else "n/a"
        share = [f"{band.mean():.2f}" if len(line) else "n/a" for band in bands]
        empty = not member.any()  # a group without pairs has no shares
        again = "n/a" if empty else f"{(read['again_m'][member] <= zone_end).mean():.2f}"
        cross = read["cross_m"][member]
        cross = cross[~np.isnan(cross)]
        crossing = " / ".join(f"{q:.1f}" for q in np.percentile(cross, [25, 50, 75])) if len(cross) else "n/a"
        crossing += f" ({len(cross) / max(1, int(member.sum())):.2f})"
        queue = "n/a" if empty else f"{(queued > 0.5).mean():.2f}"
        ahead = read["stops_ahead"][member]
        ahead = ahead[~np.isnan(ahead)]
        mostly = f"{(ahead > 0.5).mean():.2f} ({len(ahead) / max(1, int(member.sum())):.2f})" if len(ahead) else "n/a"
        rows.append([name, str(int(member.sum())), *share, quartiles, queue, again, crossing, mostly])
    return rows


@interruptible()
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=REPO / "models" / "idenet.pt")
    parser.add_argument("--data", type=Path, default=Path("cache/labels"), help="label cache (idenet label)")
    parser.add_argument("--root", type=Path, default=None, help="INTERACTION root (default: $IDENET_DATA)")
    parser.add_argument("--split", choices=("train", "val", "test"), default="val")
    args = parser.parse_args(argv)
    try:
        import sklearn  # noqa: F401  (stacked_calls' logistic regression), missed before the minutes of reading
    except ImportError:
        print("error: tools/false_waits.py needs scikit-learn: pip install '.[train,viz]'", file=sys.stderr)
        return 1
    try:
        import torch

        from idenet_train.baselines import network
        from idenet_train.checkpoint import load_checkpoint

        cache = resolve_cache(args.data)
        root = data_root(args.root)
        model = load_checkpoint(args.checkpoint).model.eval()
        samples = load_split(cache, resolve_scenarios(cache, None), args.split)
        for scenario, recording in sorted(set(zip(samples.scenario, samples.recording, strict=True))):
            recording_file(root, scenario, recording)  # every recording found before the minutes of reading
        torch.set_num_threads(1)
        with torch.no_grad():
            decisions, predictions = network(model, samples)
        decided, p_whether = decisions.decided, predictions.p_whether
        rule = LabelConfig()
        standstills = longest_standstills(samples, rule.stop_positive_s, rule.stop_speed_mps)
        read = readings(samples, standstills, root, rule)
    except (DataError, ValueError, OSError) as err:  # a damaged track file or map: TrackFileError, a ValueError
        print(f"error: {err}", file=sys.stderr)
        return 1
    waits = standstills[:, 0] >= 0
    stop_positive = (samples.whether == POSITIVE) & ((samples.rules & RULE_STOP) > 0)
    groups = {
        "false positives": waits & decided & (samples.whether == NEGATIVE),
        "stop-rule positives called": waits & decided & stop_positive,
        "negatives not called": waits & ~decided & (samples.whether == NEGATIVE),
    }
    where = f"{args.split}: " + ", ".join(sorted({short_name(s) for s in samples.scenario}))
    print(f"{where}; {int(waits.sum()):,} of {len(samples):,} pairs with a standstill > {rule.stop_positive_s:g} s")
    false = decided & (samples.whether == NEGATIVE)
    print(f"{int((false & waits).sum()):,} of the model's {int(false.sum()):,} false positives are such waits")
    print()
    bands = [
        f"line <= {rule.stop_reach_m:g} m",
        f"{rule.stop_reach_m:g}-{rule.stop_reach_m + rule.front_zone_depth_m:g} m",
    ]
    print(
        markdown_head(
            [
                "group",
                "pairs",
                *bands,
                "farther",
                "no line ahead",
                "spot stop rate (quartiles)",
                "queued",
                "stands again ahead",
                "other crosses ahead, m (quartiles; share crossing)",
                "others stop ahead (share with a share)",
            ]
        )
    )
    for row in group_rows(groups, read, rule):
        print(markdown_row(row))
    base = detection_metrics(samples.whether, decided)["f1"]
    zone_end = rule.stop_reach_m + rule.front_zone_depth_m
    cut, spot_f1 = best_veto(samples.whether, decided, lambda c: read["spot_rate"] < c, np.arange(0.05, 0.501, 0.05))
    again = detection_metrics(samples.whether, decided & ~(read["again_m"] <= zone_end))["f1"]
    # NaN (no crossing, no share) is never vetoed
    best_m, far_f1 = best_veto(samples.whether, decided, lambda m: read["cross_m"] > m, range(10, 31, 2))
    best_ahead, ahead_f1 = best_veto(
        samples.whether, decided, lambda c: read["stops_ahead"] > c, np.arange(0.5, 0.951, 0.05)
    )
    print()
    print(f"every-pair F1 {base:.4f}; best veto by the spot's stop rate (cut {cut:.2f}): {spot_f1:.4f}; ", end="")
    print(f"veto where the car stands again ahead: {again:.4f}; ", end="")
    print(f"best veto where the other crosses farther ahead (beyond {best_m} m): {far_f1:.4f}; ", end="")
    print(f"best veto where the others stop ahead (share above {best_ahead:.2f}): {ahead_f1:.4f}")
    with_share, without = (stacked_calls(samples, p_whether, decided, read["stops_ahead"], s) for s in (True, False))
    print(
        f"stacked on p_whether, fitted on the other recordings: with the others-stop-ahead share "
        f"{detection_metrics(samples.whether, with_share)['f1']:.4f}, p_whether alone "
        f"{detection_metrics(samples.whether, without)['f1']:.4f}"
    )
    return 0


def best_veto(
    whether: np.ndarray, decided: np.ndarray, vetoed: Callable[[float], np.ndarray], cuts: Iterable[float]
) -> tuple[float, float]:
    """The cut whose veto of the model's ``decided`` calls (``vetoed(cut)``: the pairs it takes back) scores
    the best every-pair F1, the first on a tie, and that F1."""
    scored = {cut: detection_metrics(whether, decided & ~vetoed(cut))["f1"] for cut in cuts}
    best = max(scored, key=lambda k: scored[k])
    return best, scored[best]


def stacked_calls(
    samples: Samples, p_whether: np.ndarray, decided: np.ndarray, share: np.ndarray, use_share: bool
) -> np.ndarray:
    """The model's calls with each wait that has an others-stop-ahead share called again by a logistic
    regression on the logit of ``p_whether`` (and, with ``use_share``, the share and their product) fitted
    on the other recordings' waits, at the threshold of the best F1 there: what an input telling the
    network where the recording's traffic stops could buy at most, roughly. Without the share it is the
    same refit of the waits alone, the control."""
    from sklearn.linear_model import LogisticRegression

    labelled = np.isin(samples.whether, (POSITIVE, NEGATIVE))
    use = ~np.isnan(share) & labelled
    logit = np.log(np.clip(p_whether, 1e-6, 1 - 1e-6)) - np.log(np.clip(1 - p_whether, 1e-6, 1))
    features = np.stack([logit, np.nan_to_num(share), logit * np.nan_to_num(share)], 1) if use_share else logit[:, None]
    positive = samples.whether == POSITIVE
    recording = np.char.add(samples.scenario.astype(str), samples.recording.astype(str))
    calls = decided.copy()
    for held in np.unique(recording[use]):
        fit, held_out = use & (recording != held), use & (recording == held)
        if len(np.unique(positive[fit])) < 2:
            continue  # one class left to fit on: the model's calls stand
        model = LogisticRegression(max_iter=1000).fit(features[fit], positive[fit])
        q = model.predict_proba(features[fit])[:, 1]
        cut = max(np.arange(0.2, 0.8, 0.02), key=lambda t: detection_metrics(samples.whether[fit], q > t)["f1"])
        calls[held_out] = model.predict_proba(features[held_out])[:, 1] > cut
    return calls


if __name__ == "__main__":
    raise SystemExit(main())
