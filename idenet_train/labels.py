"""The paper's two rule labels for the supervised *whether* and *when* tasks (appendix "Labeling Rules").

Every threshold is a field of :class:`LabelConfig` at the paper's default; ``docs/LABELS.md`` explains how
each rule was read where the paper is vague, with a worked example. In short:

* Stop-sign rule (:func:`stop_rule`): a car standing still at a stop line (see :mod:`idenet_train.maps`
  for the stop and its *front zone*) for longer than ``stop_positive_s`` interacts with every car that is
  inside its front zone during the standstill; shorter than ``stop_negative_s`` gives a negative, between
  a not-sure. ``l_start`` = first step of the passer's approach within ``near_m`` of the zone, ``l_end`` =
  last step of its passage through the zone.
* Time-to-collision rule (:func:`ttc_rule`): the potential collision point of a pair is where the two
  recorded paths, during the pair's common frames (the sample), first come within the sum of the half
  widths. Each car's TTC at each step is its remaining path length to that point over its current speed;
  the pair's interval is ``min |TTC_1 - TTC_2|`` over the steps before either car reaches the point.
  ``l_start`` = first step at which both are within ``near_m`` (straight line) of their points, ``l_end``
  = first step at which one has reached it (where one car is through before both are within ``near_m``,
  the window starts when both TTCs are within ``ttc_negative_s``). A pair in which one car *starts* on the
  other's path (same-lane following) has no collision point; merges and cut-ins, which join the other's
  path from off it, keep theirs.
* Pairs that neither rule fires on are negatives. Where both speak, the more positive verdict wins
  (positive over not-sure over negative): neither rule overrides the other. Where both are positive, the
  window is the stop rule's (the wait that was observed).

Everything is vectorised over all pairs and steps of a recording; Python loops run over stop events
(a few per recording) and over chunks of pairs, never over pairs and steps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from idenet_infer.pairs import MIN_OVERLAP_S, Pairs, car_widths, co_present_pairs, overlap_frames, rows_at
from idenet_infer.tracks import Tracks
from idenet_train.maps import FrontZone, StopZone, distance_to_stop_line, front_zone

POSITIVE, NEGATIVE, NOT_SURE = 1, 0, -100
#: How a TTC window's start was found (:attr:`RuleLabels.start_kind`): no window; the paper's ``l_start``
#: (both cars within ``near_m`` of their points); no such step (one car through first), so the first step
#: at which both TTCs are within ``ttc_negative_s``; failing that too, the step of the smallest interval.
START_NONE, START_NEAR, START_SOON, START_ACUTE = 0, 1, 2, 3
#: How positive a verdict is: where verdicts meet, the more positive wins (positive over not-sure over negative).
_RANK = {NEGATIVE: 0, NOT_SURE: 1, POSITIVE: 2}


def _rank(whether: np.ndarray) -> np.ndarray:
    """:data:`_RANK` of every verdict in ``whether`` (vectorised)."""
    return np.select([whether == POSITIVE, whether == NOT_SURE], [_RANK[POSITIVE], _RANK[NOT_SURE]], _RANK[NEGATIVE])


@dataclass(frozen=True)
class LabelConfig:
    """Thresholds of the two rules; the paper's values are the defaults."""

    #: A sample is a pair over the frames both exist; pairs sharing fewer seconds are not samples.
    min_overlap_s: float = MIN_OVERLAP_S
    #: "within 20 m" of both rules: the start of the *when* window.
    near_m: float = 20.0
    #: Stop-sign rule: a standstill longer than this is a wait for others (paper: 3 s).
    stop_positive_s: float = 3.0
    #: Stop-sign rule: a standstill shorter than this is no wait at all (paper: 1 s).
    stop_negative_s: float = 1.0
    #: Speed below which a car stands still (tracker noise on a standing car stays well below it).
    stop_speed_mps: float = 0.5
    #: A standing car is at a stop line when the line lies at most this far ahead of its centre along its
    #: heading (half a car length plus a few metres; the second car of a queue stands farther back).
    stop_reach_m: float = 6.0
    #: Front zone beyond the stop line: its depth along the stopped car's heading and its width. The depth
    #: is sized from the data (docs/LABELS.md, "front zone"): where the other cars cross a waiting car's
    #: heading, the near mode ends at about 20 m in every scenario (GL's main-road lanes lie 10-20 m out).
    front_zone_depth_m: float = 20.0
    front_zone_width_m: float = 4.0
    #: TTC rule: minimum TTC interval below this is an interaction (paper: 3 s) ...
    ttc_positive_s: float = 3.0
    #: ... above this none (paper: 8 s); in between not sure.
    ttc_negative_s: float = 8.0
    #: If set, the interval only counts at steps where both TTCs are at most this many seconds (a filter
    #: against chance agreement of far, slow cars; docs/LABELS.md). None, the default, is the paper's rule:
    #: every step before one car reaches its point counts.
    ttc_imminent_s: float | None = None
    #: Spacing at which recorded paths are resampled to find where they meet.
    path_step_m: float = 0.5
    #: A car slower than this would never arrive: its TTC is infinite.
    min_speed_mps: float = 0.1


@dataclass(frozen=True)
class RuleLabels:
    """Per pair: label (1, 0, -100) and the *when* window as inclusive steps (-1 where none)."""

    whether: np.ndarray  # int8 [N]
    start: np.ndarray  # int32 [N]
    end: np.ndarray  # int32 [N]
    #: int8 [N], TTC rule only: which reading gave the window's start (START_*); None for other rules
    start_kind: np.ndarray | None = None


@dataclass(frozen=True)
class _Steps:
    """All steps of all pairs, concatenated: pair index, step inside the pair, rows of both cars."""

    pair: np.ndarray
    step: np.ndarray
    ra: np.ndarray
    rb: np.ndarray
    offsets: np.ndarray  # [N+1]


def pair_steps(tracks: Tracks, pairs: Pairs) -> _Steps:
    """Flatten every pair's common frames into one array of steps (vectorised)."""
    n = pairs.n_frames.astype(np.int64)
    offsets = np.concatenate([[0], np.cumsum(n)])
    pair = np.repeat(np.arange(len(pairs)), n)
    step = np.arange(offsets[-1]) - offsets[:-1][pair]
    frame = pairs.first_frame[pair] + step
    return _Steps(pair, step, rows_at(tracks, pairs.a[pair], frame), rows_at(tracks, pairs.b[pair], frame), offsets)


def _first_step(flag: np.ndarray, steps: _Steps, n_pairs: int) -> np.ndarray:
    """Per pair, the first step where ``flag`` holds (``-1`` where it never does)."""
    big = np.iinfo(np.int64).max
    first = np.full(n_pairs, big)
    if len(flag):
        np.minimum.at(first, steps.pair[flag], steps.step[flag])
    return np.where(first == big, -1, first)


def arc_length(tracks: Tracks) -> np.ndarray:
    """Distance travelled along its own recorded path by each row's track up to that row."""
    ds = np.hypot(np.diff(tracks.x, prepend=tracks.x[:1]), np.diff(tracks.y, prepend=tracks.y[:1]))
    ds[tracks.segments[:, 0]] = 0.0
    total = np.cumsum(ds)
    return total - total[tracks.segments[tracks.track_of_row, 0]]


def _resampled_paths(tracks: Tracks, s_row: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Each track's path resampled every ``step_m`` metres of arc: points [P, 2] and per-track start [K+1]."""
    total = s_row[tracks.segments[:, 1] - 1]
    count = np.floor(total / step_m).astype(np.int64) + 1
    start = np.concatenate([[0], np.cumsum(count)])
    track = np.repeat(np.arange(len(count)), count)
    s = (np.arange(start[-1]) - start[:-1][track]) * step_m
    # One global interpolation: shift each track's arc lengths so that tracks do not overlap.
    shift = np.concatenate([[0.0], np.cumsum(total + 1.0)])[:-1]
    xp = s_row + shift[tracks.track_of_row]
    q = s + shift[track]
    return np.stack([np.interp(q, xp, tracks.x), np.interp(q, xp, tracks.y)], axis=1), start


@dataclass(frozen=True)
class CollisionPoints:
    """Per pair, where on each car's path the potential collision point lies (NaN where there is none)."""

    sa: np.ndarray  # [N] arc length along car a's recorded path
    sb: np.ndarray  # [N] arc length along car b's recorded path
    xya: np.ndarray  # [N, 2] the point on car a's path
    xyb: np.ndarray  # [N, 2] the point on car b's path
    #: [N] one car's first position already lies on the other's path (within the half widths): following
    starts_on_path: np.ndarray


def collision_points(
    tracks: Tracks, pairs: Pairs, s_row: np.ndarray, config: LabelConfig, chunk_elems: int = 4_000_000
) -> CollisionPoints:
    """The pair's potential collision point on each car's path (see :class:`CollisionPoints`).

    Only the path each car drives during the pair's common frames counts (what the pair's sample holds, so
    the label is a function of the network's input); the point is the pair of path samples
    within the sum of half widths that minimises the summed distance to go (the first place the paths
    meet, for crossings and merges alike). Pairs are processed in chunks of similar path lengths, each as
    one dense distance tensor.
    """
    n = len(pairs)
    sa = np.full(n, np.nan)
    sb = np.full(n, np.nan)
    xya = np.full((n, 2), np.nan)
    xyb = np.full((n, 2), np.nan)
    on_path = np.zeros(n, dtype=bool)
    if n == 0:
        return CollisionPoints(sa, sb, xya, xyb, on_path)
    step = config.path_step_m
    pts, start = _resampled_paths(tracks, s_row, step)
    count = np.diff(start)
    r0a = rows_at(tracks, pairs.a, pairs.first_frame)
    r0b = rows_at(tracks, pairs.b, pairs.first_frame)
    last = pairs.first_frame + pairs.n_frames - 1
    ia0 = np.minimum(np.ceil(s_row[r0a] / step).astype(np.int64), count[pairs.a] - 1)
    ib0 = np.minimum(np.ceil(s_row[r0b] / step).astype(np.int64), count[pairs.b] - 1)
    ia1 = np.floor(s_row[rows_at(tracks, pairs.a, last)] / step).astype(np.int64)  # last sample inside the pair
    ib1 = np.floor(s_row[rows_at(tracks, pairs.b, last)] / step).astype(np.int64)
    na, nb = np.maximum(ia1 - ia0 + 1, 1), np.maximum(ib1 - ib0 + 1, 1)
    width = car_widths(tracks)
    thr = 0.5 * (width[tracks.segments[pairs.a, 0]] + width[tracks.segments[pairs.b, 0]])

    # Bounding boxes of the whole paths rule out most pairs cheaply.
    lo = np.minimum.reduceat(pts, start[:-1], axis=0)
    hi = np.maximum.reduceat(pts, start[:-1], axis=0)
    margin = thr[:, None]
    overlap = np.all((lo[pairs.a] <= hi[pairs.b] + margin) & (lo[pairs.b] <= hi[pairs.a] + margin), axis=1)
    cand = np.flatnonzero(overlap)
    cand = cand[np.argsort(na[cand] * nb[cand], kind="stable")]

    begin = 0
    while begin < len(cand):
        stop = begin + 1
        while (
            stop < len(cand)
            and (stop - begin + 1) * na[cand[begin : stop + 1]].max() * nb[cand[begin : stop + 1]].max() <= chunk_elems
        ):
            stop += 1
        chunk = cand[begin:stop]
        begin = stop
        ma, mb = int(na[chunk].max()), int(nb[chunk].max())
        ja = np.arange(ma)[None, :]
        jb = np.arange(mb)[None, :]
        va, vb = ja < na[chunk, None], jb < nb[chunk, None]
        ga = start[pairs.a[chunk], None] + ia0[chunk, None] + np.minimum(ja, na[chunk, None] - 1)
        gb = start[pairs.b[chunk], None] + ib0[chunk, None] + np.minimum(jb, nb[chunk, None] - 1)
        pa, pb = pts[ga].astype(np.float32), pts[gb].astype(np.float32)
        d2 = (pa[:, :, None, 0] - pb[:, None, :, 0]) ** 2 + (pa[:, :, None, 1] - pb[:, None, :, 1]) ** 2
        close = (d2 <= (thr[chunk] ** 2)[:, None, None]) & va[:, :, None] & vb[:, None, :]
        on_path[chunk] = close[:, 0, :].any(axis=1) | close[:, :, 0].any(axis=1)
        # Summed distance to go, ties broken towards the closer sample pair (the true crossing).
        tie = d2 / (thr[chunk] ** 2 + 1e-6)[:, None, None] * 0.999
        score = np.where(close, ja[:, :, None] + jb[:, None, :] + tie, np.inf)
        flat = score.reshape(len(chunk), -1).argmin(axis=1)
        hit = close.reshape(len(chunk), -1)[np.arange(len(chunk)), flat]
        i, j = np.divmod(flat, mb)
        sa[chunk] = np.where(hit, (ia0[chunk] + i) * step, np.nan)
        sb[chunk] = np.where(hit, (ib0[chunk] + j) * step, np.nan)
        xya[chunk] = np.where(hit[:, None], pa[np.arange(len(chunk)), i], np.nan)
        xyb[chunk] = np.where(hit[:, None], pb[np.arange(len(chunk)), j], np.nan)
    return CollisionPoints(sa, sb, xya, xyb, on_path)


def ttc_rule(tracks: Tracks, pairs: Pairs, config: LabelConfig, steps: _Steps | None = None) -> RuleLabels:
    """The time-to-collision rule for every pair (see the module docstring)."""
    n = len(pairs)
    steps = steps if steps is not None else pair_steps(tracks, pairs)
    s_row = arc_length(tracks)
    cp = collision_points(tracks, pairs, s_row, config)
    sa, sb = cp.sa, cp.sb
    # A car that already stands on the other's path when the pair begins is following it (or has already
    # passed the place where they meet): no collision point. A merging or cutting-in car joins the other's
    # path from off it, so merges keep their point however short the approach.
    has_point = np.isfinite(sa) & ~cp.starts_on_path

    speed = np.hypot(tracks.vx, tracks.vy)
    p = steps.pair
    da = sa[p] - s_row[steps.ra]
    db = sb[p] - s_row[steps.rb]
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc_a = np.where(speed[steps.ra] > config.min_speed_mps, da / speed[steps.ra], np.inf)
        ttc_b = np.where(speed[steps.rb] > config.min_speed_mps, db / speed[steps.rb], np.inf)
        gap = np.abs(ttc_a - ttc_b)
    gap = np.where(np.isnan(gap), np.inf, gap)

    passed = has_point[p] & ((da <= 0) | (db <= 0))
    first_pass = _first_step(passed, steps, n)
    end = np.where(first_pass >= 0, first_pass, pairs.n_frames - 1)
    # With ttc_imminent_s, only steps at which both cars are at most that far (in time) from the point:
    # under the paper's constant-speed assumption this leaves every interval below it unchanged, but it
    # drops chance coincidences of two slow cars far away (TTCs of 15 s and 14 s).
    limit = np.inf if config.ttc_imminent_s is None else config.ttc_imminent_s
    imminent = (ttc_a <= limit) & (ttc_b <= limit)
    before = has_point[p] & (steps.step < end[p]) & imminent
    ea = np.hypot(tracks.x[steps.ra] - cp.xya[p, 0], tracks.y[steps.ra] - cp.xya[p, 1])
    eb = np.hypot(tracks.x[steps.rb] - cp.xyb[p, 0], tracks.y[steps.rb] - cp.xyb[p, 1])
    near = before & (ea <= config.near_m) & (eb <= config.near_m)
    min_gap = np.full(n, np.inf)  # over all steps before one car reaches the point (the paper's interval)
    np.minimum.at(min_gap, p[before], gap[before])
    # When window: from the first step both are within near_m of their points. Where they never are
    # before one passes (a car through its point before the other is within near_m), from the first step at
    # which both are at most ttc_negative_s from their points (the rule's own horizon: the conflict is
    # imminent for both); failing that, from the step of the smallest interval.
    first_near = _first_step(near, steps, n)
    soon = before & (ttc_a <= config.ttc_negative_s) & (ttc_b <= config.ttc_negative_s)
    first_soon = _first_step(soon, steps, n)
    acute = _first_step(before & (gap == min_gap[p]), steps, n)
    start = np.where(
        first_near >= 0, first_near, np.where(first_soon >= 0, first_soon, np.where(acute >= 0, acute, end))
    )

    whether = np.full(n, NEGATIVE, dtype=np.int8)
    whether[has_point & (min_gap <= config.ttc_negative_s)] = NOT_SURE
    whether[has_point & (min_gap < config.ttc_positive_s)] = POSITIVE
    pos = whether == POSITIVE
    kind = np.where(first_near >= 0, START_NEAR, np.where(first_soon >= 0, START_SOON, START_ACUTE))
    return RuleLabels(
        whether=whether,
        start=np.where(pos, start, -1).astype(np.int32),
        end=np.where(pos, end, -1).astype(np.int32),
        start_kind=np.where(pos, kind, START_NONE).astype(np.int8),
    )


@dataclass(frozen=True)
class StopEvent:
    """A standstill of one car at a stop line: track index, first and last frame (inclusive)."""

    track: int
    first_frame: int
    last_frame: int
    ahead_m: float  # distance from the car's centre to the stop line along its heading, at the first frame

    def duration_s(self, frame_interval_ms: int) -> float:
        return (self.last_frame - self.first_frame + 1) * frame_interval_ms / 1000.0

    def verdict(self, frame_interval_ms: int, config: LabelConfig) -> int:
        """The stop rule's verdict for this standstill: a wait (positive), no wait (negative) or not sure."""
        duration = self.duration_s(frame_interval_ms)
        if duration > config.stop_positive_s:
            return POSITIVE
        return NEGATIVE if duration < config.stop_negative_s else NOT_SURE

    def front_zone(self, tracks: Tracks, config: LabelConfig) -> FrontZone:
        """The front zone of the standing car, from its pose at the standstill's first frame."""
        r = rows_at(tracks, np.int64(self.track), np.int64(self.first_frame))
        return front_zone(
            tracks.x[r],
            tracks.y[r],
            tracks.psi_rad[r],
            self.ahead_m,
            config.front_zone_depth_m,
            config.front_zone_width_m,
        )


def stop_events(tracks: Tracks, stop_zones: Sequence[StopZone], config: LabelConfig) -> list[StopEvent]:
    """Every maximal run of frames in which a vehicle stands still with a stop line just ahead."""
    if not stop_zones:
        return []
    vehicle_row = tracks.is_vehicle[tracks.track_of_row]
    standing = vehicle_row & (np.hypot(tracks.vx, tracks.vy) < config.stop_speed_mps)
    rows = np.flatnonzero(standing)
    ahead, _ = distance_to_stop_line(tuple(stop_zones), tracks.x[rows], tracks.y[rows], tracks.psi_rad[rows])
    at_line = np.zeros(len(tracks), dtype=bool)
    at_line[rows[ahead <= config.stop_reach_m]] = True
    ahead_all = np.full(len(tracks), np.inf)
    ahead_all[rows] = ahead
    seg_of_row = tracks.track_of_row
    edge = np.diff(np.r_[0, at_line.astype(np.int8), 0])
    run_start = np.flatnonzero(edge == 1)
    run_end = np.flatnonzero(edge == -1)  # exclusive
    events: list[StopEvent] = []
    # A run never spans two tracks' rows unless a track ends standing and the next starts standing.
    for r0, r1 in zip(run_start, run_end, strict=True):
        cut = np.flatnonzero(np.diff(seg_of_row[r0:r1])) + r0 + 1
        for a, b in zip(np.r_[r0, cut], np.r_[cut, r1], strict=True):
            events.append(
                StopEvent(int(seg_of_row[a]), int(tracks.frame_id[a]), int(tracks.frame_id[b - 1]), float(ahead_all[a]))
            )
    return events


@dataclass(frozen=True)
class StopLabels:
    """Stop-rule verdicts: per pair whether the rule applies, its label and its window."""

    applies: np.ndarray  # bool [N]
    labels: RuleLabels


def stop_rule(tracks: Tracks, pairs: Pairs, stop_zones: Sequence[StopZone], config: LabelConfig) -> StopLabels:
    """The stop-sign rule for every pair (see the module docstring).

    Where several standstills concern one pair, the most positive verdict wins (positive over not-sure
    over negative), and among equals the earliest window.
    """
    n = len(pairs)
    applies = np.zeros(n, dtype=bool)
    whether = np.full(n, NEGATIVE, dtype=np.int8)
    start = np.full(n, -1, dtype=np.int32)
    end = np.full(n, -1, dtype=np.int32)
    events = stop_events(tracks, stop_zones, config)
    if not events or n == 0:
        return StopLabels(applies, RuleLabels(whether, start, end))
    index = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(pairs.a, pairs.b, strict=True))}
    seg_of_row = tracks.track_of_row
    vehicle_row = tracks.is_vehicle[seg_of_row]
    for ev in events:
        verdict = ev.verdict(tracks.frame_interval_ms, config)
        zone = ev.front_zone(tracks, config)
        inside = zone.contains(tracks.x, tracks.y) & vehicle_row & (seg_of_row != ev.track)
        during = inside & (tracks.frame_id >= ev.first_frame) & (tracks.frame_id <= ev.last_frame)
        for other in np.unique(seg_of_row[during]):
            key = (min(ev.track, int(other)), max(ev.track, int(other)))
            if key not in index:
                continue
            i = index[key]
            b0, b1 = tracks.segments[other]
            frames = tracks.frame_id[b0:b1]
            ins = inside[b0:b1]
            near = zone.distance(tracks.x[b0:b1], tracks.y[b0:b1]) <= config.near_m
            k = int(np.flatnonzero(during[b0:b1])[0])
            k_end = k + int(np.argmin(ins[k:])) - 1 if not ins[k:].all() else len(ins) - 1
            outside_near = np.flatnonzero(~near[: k + 1])
            k_start = int(outside_near[-1]) + 1 if len(outside_near) else 0
            f0 = pairs.first_frame[i]
            last = pairs.n_frames[i] - 1
            s0 = int(np.clip(frames[k_start] - f0, 0, last))
            s1 = int(np.clip(frames[k_end] - f0, 0, last))
            better = (
                not applies[i]
                or _RANK[verdict] > _RANK[int(whether[i])]
                or (_RANK[verdict] == _RANK[int(whether[i])] and verdict == POSITIVE and s0 < start[i])
            )
            if better:
                applies[i] = True
                whether[i] = verdict
                start[i], end[i] = (s0, s1) if verdict == POSITIVE else (-1, -1)
    return StopLabels(applies, RuleLabels(whether, start, end))


#: Which rules call a pair positive (:func:`positive_rules`): neither, TTC only, stop only, both.
RULE_NONE, RULE_TTC, RULE_STOP, RULE_BOTH = 0, 1, 2, 3


def combine(ttc: RuleLabels, stop: StopLabels) -> RuleLabels:
    """The most positive verdict of the two rules (positive over not-sure over negative); no rule overrides
    the other. Where both call a pair positive, the window is the stop rule's: it is the wait that was
    observed, where TTC at constant current speed describes a braking car as if it would run the line."""
    stop_w = np.where(stop.applies, stop.labels.whether, NEGATIVE)
    # ties go to the stop rule only where it applies (a non-applying stop rule has no verdict of its own)
    use_stop = stop.applies & (_rank(stop_w) >= _rank(ttc.whether))
    return RuleLabels(
        whether=np.where(use_stop, stop_w, ttc.whether).astype(np.int8),
        start=np.where(use_stop, stop.labels.start, ttc.start).astype(np.int32),
        end=np.where(use_stop, stop.labels.end, ttc.end).astype(np.int32),
    )


def positive_rules(ttc: RuleLabels, stop: StopLabels) -> np.ndarray:
    """Per pair, which rules call it positive: :data:`RULE_NONE`, ``RULE_TTC``, ``RULE_STOP`` or ``RULE_BOTH``."""
    by_ttc = ttc.whether == POSITIVE
    by_stop = stop.applies & (stop.labels.whether == POSITIVE)
    return (by_ttc * RULE_TTC + by_stop * RULE_STOP).astype(np.int8)


@dataclass(frozen=True)
class RecordingLabels:
    """Every co-present vehicle pair of one recording, each rule's verdicts and the combined label."""

    pairs: Pairs
    steps: _Steps
    ttc: RuleLabels
    stop: StopLabels
    combined: RuleLabels
    rules: np.ndarray  # int8 [N]: which rules call the pair positive (RULE_*)


def label_pairs(tracks: Tracks, stop_zones: Sequence[StopZone], config: LabelConfig) -> RecordingLabels:
    """Both rules on the pairs sharing at least ``config.min_overlap_s``: what the dataset and the label
    statistics are both built from."""
    min_frames = overlap_frames(config.min_overlap_s, tracks.frame_interval_ms)
    pairs = co_present_pairs(tracks, min_frames)
    steps = pair_steps(tracks, pairs)
    ttc = ttc_rule(tracks, pairs, config, steps)
    stop = stop_rule(tracks, pairs, stop_zones, config)
    return RecordingLabels(pairs, steps, ttc, stop, combine(ttc, stop), positive_rules(ttc, stop))
