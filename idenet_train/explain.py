"""One pair's rule labels, explained: what each rule of :mod:`idenet_train.labels` read and which choice of
``docs/LABELS.md`` decided the label (``idenet explain``).

The verdicts and windows are those of :func:`~idenet_train.labels.ttc_rule`, :func:`~idenet_train.labels.stop_rule`
and :func:`~idenet_train.labels.combine` on the one pair, so they are the labeller's by construction. What
the rules do not return (each car's TTC at every step, the step of the smallest interval, the stop events
of both cars and when the other car was in the front zone) is read here from the same building blocks
(:func:`~idenet_train.labels.collision_points`, :func:`~idenet_train.labels.stop_events`,
:func:`~idenet_train.maps.front_zone`); ``tests/test_explain.py`` checks that this reading agrees with the
verdict.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from idenet_infer.pairs import Pairs, car_widths, overlap_frames, pairs_by_ids, rows_at
from idenet_infer.tracks import Tracks
from idenet_train.labels import (
    NEGATIVE,
    NOT_SURE,
    POSITIVE,
    RULE_BOTH,
    RULE_NONE,
    RULE_STOP,
    RULE_TTC,
    START_ACUTE,
    START_NEAR,
    START_SOON,
    LabelConfig,
    RuleLabels,
    arc_length,
    collision_points,
    combine,
    pair_steps,
    positive_rules,
    stop_events,
    stop_rule,
    ttc_rule,
)
from idenet_train.maps import FrontZone, StopZone, distance_to_stop_line

VERDICT = {POSITIVE: "positive", NEGATIVE: "negative", NOT_SURE: "not sure"}


class PairError(ValueError):
    """The named pair is not a sample of the recording (unknown track, too short an overlap)."""


@dataclass(frozen=True)
class TtcReading:
    """The TTC rule on one pair: its collision point, each car's TTC per step, the interval, the window."""

    has_point: bool
    #: index (0 or 1) of the car whose first position already lies on the other's path (the other follows it,
    #: or it is past their meeting place): no collision point; None if neither
    on_path: int | None
    points: np.ndarray  # [2, 2] each car's point on its own path (NaN without one)
    to_go_m: np.ndarray  # [T, 2] path length still to drive to the point, per step and car
    ttc_s: np.ndarray  # [T, 2] TTC per step and car (inf where standing or past the point)
    interval_s: np.ndarray  # [T] |TTC_1 - TTC_2| at the steps the rule counts (inf elsewhere)
    min_interval_s: float  # inf without a counted step
    min_step: int  # the step of the smallest interval (-1 without one)
    end: int  # first step one car has reached its point (last step where neither does)
    labels: RuleLabels  # the rule's verdict and window for this pair (one entry each)

    @property
    def start_kind(self) -> int:
        return int(self.labels.start_kind[0]) if self.labels.start_kind is not None else 0


@dataclass(frozen=True)
class StopReading:
    """One standstill of either car at a stop position, and the other car's passage through its front zone."""

    car: int  # 0 or 1: which car of the pair stands
    first_frame: int
    last_frame: int
    duration_s: float
    ahead_m: float
    stop_position: StopZone
    zone: FrontZone
    verdict: int  # what this standstill alone says (POSITIVE, NOT_SURE, NEGATIVE)
    #: frames (first, last) in which the other car is inside the front zone during the standstill; None if never
    pass_frames: tuple[int, int] | None


@dataclass(frozen=True)
class PairExplanation:
    """Everything ``idenet explain`` prints for one pair (steps count from the pair's first common frame)."""

    source: str
    track_ids: tuple[str, str]
    first_frame: int
    n_steps: int
    config: LabelConfig
    ttc: TtcReading
    stops: list[StopReading]
    stop: RuleLabels  # the stop rule's verdict and window (one entry)
    stop_applies: bool
    combined: RuleLabels  # the label (one entry)
    rules: int  # RULE_*: which rules call the pair positive
    step_ms: float = 100.0  # the recording's frame interval: a step is one of its frames

    @property
    def whether(self) -> int:
        return int(self.combined.whether[0])

    @property
    def window(self) -> tuple[int, int] | None:
        """The label's window in steps (inclusive), None unless positive."""
        w = self.combined
        return (int(w.start[0]), int(w.end[0])) if w.whether[0] == POSITIVE else None

    def lines(self) -> list[str]:
        """The explanation as a few lines of text (see :func:`explain_pair`)."""
        return _lines(self)


def _pair(tracks: Tracks, track_ids: tuple[str, str], config: LabelConfig) -> Pairs:
    """The pair as the labeller holds it (lower track index first), or :class:`PairError`."""
    id1, id2 = (str(t) for t in track_ids)
    if id1 == id2:
        raise PairError(f"--pair {id1}-{id2}: a pair needs two different tracks")
    position = {tid: i for i, tid in enumerate(tracks.ids)}
    for tid in (id1, id2):
        if tid not in position:
            raise PairError(f"track {tid} is not in {tracks.source}")
        if not tracks.is_vehicle[position[tid]]:
            raise PairError(
                f"track {tid} of {tracks.source} is not a vehicle: pedestrians and bicycles are never paired"
            )
    ordered = tuple(sorted((id1, id2), key=position.__getitem__))
    min_frames = overlap_frames(config.min_overlap_s, tracks.frame_interval_ms)
    try:
        return pairs_by_ids(tracks, [ordered], min_frames)  # type: ignore[list-item]
    except ValueError:
        raise PairError(
            f"tracks {id1} and {id2} of {tracks.source} share fewer than {min_frames} frames "
            f"({config.min_overlap_s:g} s): not a sample"
        ) from None


def _ttc_reading(tracks: Tracks, pairs: Pairs, config: LabelConfig) -> TtcReading:
    steps = pair_steps(tracks, pairs)
    s_row = arc_length(tracks)
    cp = collision_points(tracks, pairs, s_row, config)
    labels = ttc_rule(tracks, pairs, config, steps)
    has_point = bool(np.isfinite(cp.sa[0]) and not cp.starts_on_path[0])
    on_path = _on_path(tracks, pairs, config) if cp.starts_on_path[0] else None
    rows = np.stack([steps.ra, steps.rb], axis=1)  # [T, 2]
    to_go = np.stack([cp.sa[0] - s_row[steps.ra], cp.sb[0] - s_row[steps.rb]], axis=1)
    speed = np.hypot(tracks.vx[rows], tracks.vy[rows])
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(speed > config.min_speed_mps, to_go / speed, np.inf)
    ttc = np.where(np.isnan(ttc) | (to_go <= 0), np.inf, ttc)
    passed = np.flatnonzero(has_point & (to_go <= 0).any(axis=1))
    end = int(passed[0]) if len(passed) else len(to_go) - 1
    limit = np.inf if config.ttc_imminent_s is None else config.ttc_imminent_s
    counted = has_point & (np.arange(len(to_go)) < end) & (ttc <= limit).all(axis=1)
    with np.errstate(invalid="ignore"):
        interval = np.where(counted, np.abs(ttc[:, 0] - ttc[:, 1]), np.inf)
    interval = np.where(np.isnan(interval), np.inf, interval)
    min_step = int(np.argmin(interval)) if np.isfinite(interval).any() else -1
    return TtcReading(
        has_point=has_point,
        on_path=on_path,
        points=np.stack([cp.xya[0], cp.xyb[0]]),
        to_go_m=to_go,
        ttc_s=ttc,
        interval_s=interval,
        min_interval_s=float(interval[min_step]) if min_step >= 0 else float("inf"),
        min_step=min_step,
        end=end,
        labels=labels,
    )


def _on_path(tracks: Tracks, pairs: Pairs, config: LabelConfig) -> int:
    """Which car's first position lies on the other's path during the pair (the nearer one)."""
    w = car_widths(tracks)
    width = 0.5 * (w[tracks.segments[pairs.a[0], 0]] + w[tracks.segments[pairs.b[0], 0]])
    f0 = pairs.first_frame[0]
    last = f0 + pairs.n_frames[0] - 1
    xy = [
        np.stack([tracks.x, tracks.y], axis=1)[rows_at(tracks, t, np.arange(f0, last + 1))] for t in (pairs.a, pairs.b)
    ]
    d = [np.hypot(*(xy[1 - k] - xy[k][0]).T).min() for k in (0, 1)]  # car k's first position to the other's path
    return int(np.argmin(d)) if min(d) <= width + config.path_step_m else 0


def _stop_readings(tracks: Tracks, pairs: Pairs, zones: Sequence[StopZone], config: LabelConfig) -> list[StopReading]:
    cars = (int(pairs.a[0]), int(pairs.b[0]))
    out = []
    for ev in stop_events(tracks, zones, config):
        if ev.track not in cars:
            continue
        k = cars.index(ev.track)
        r = rows_at(tracks, np.int64(ev.track), np.int64(ev.first_frame))
        _, which = distance_to_stop_line(tuple(zones), tracks.x[[r]], tracks.y[[r]], tracks.psi_rad[[r]])
        zone = ev.front_zone(tracks, config)
        duration = ev.duration_s(tracks.frame_interval_ms)
        verdict = ev.verdict(tracks.frame_interval_ms, config)
        b0, b1 = tracks.segments[cars[1 - k]]
        frames = tracks.frame_id[b0:b1]
        inside = (
            zone.contains(tracks.x[b0:b1], tracks.y[b0:b1]) & (frames >= ev.first_frame) & (frames <= ev.last_frame)
        )
        hit = frames[inside]
        out.append(
            StopReading(
                car=k,
                first_frame=ev.first_frame,
                last_frame=ev.last_frame,
                duration_s=duration,
                ahead_m=ev.ahead_m,
                stop_position=zones[int(which[0])],
                zone=zone,
                verdict=verdict,
                pass_frames=(int(hit[0]), int(hit[-1])) if len(hit) else None,
            )
        )
    return out


def explain_pair(
    tracks: Tracks, track_ids: tuple[str, str], stop_zones: Sequence[StopZone] = (), config: LabelConfig | None = None
) -> PairExplanation:
    """Each rule's reading of one pair of ``tracks`` and the label the labeller gives it.

    Args:
        tracks: the recording.
        track_ids: the two track ids, in either order (the explanation keeps this order: car 1, car 2).
        stop_zones: the map's stop positions (``load_map(path).stop_zones``); none: only the TTC rule speaks.
        config: the rules' thresholds (default ``LabelConfig()``, the labeller's).

    Returns:
        A :class:`PairExplanation`; ``.lines()`` is the text ``idenet explain`` prints.

    Raises:
        PairError: an unknown or non-vehicle track, or two tracks sharing less than ``config.min_overlap_s``.

    Example:
        >>> e = explain_pair(load_tracks("vehicle_tracks_000.csv.gz"), ("12", "15"), load_map(m).stop_zones)
        >>> print("\\n".join(e.lines()))
    """
    config = config or LabelConfig()
    pairs = _pair(tracks, tuple(track_ids), config)  # type: ignore[arg-type]
    ttc = _ttc_reading(tracks, pairs, config)
    stop = stop_rule(tracks, pairs, stop_zones, config)
    combined = combine(ttc.labels, stop)
    flipped = tracks.ids[pairs.a[0]] != str(track_ids[0])  # the user's car 1 is the labeller's second car
    explanation = PairExplanation(
        source=tracks.source,
        track_ids=(str(track_ids[0]), str(track_ids[1])),
        first_frame=int(pairs.first_frame[0]),
        n_steps=int(pairs.n_frames[0]),
        config=config,
        ttc=_flip_ttc(ttc) if flipped else ttc,
        stops=[_flip_stop(s) if flipped else s for s in _stop_readings(tracks, pairs, stop_zones, config)],
        stop=stop.labels,
        stop_applies=bool(stop.applies[0]),
        combined=combined,
        rules=int(positive_rules(ttc.labels, stop)[0]),
        step_ms=float(tracks.frame_interval_ms),
    )
    return explanation


def _flip_ttc(t: TtcReading) -> TtcReading:
    on_path = None if t.on_path is None else 1 - t.on_path
    return replace(t, on_path=on_path, points=t.points[::-1], to_go_m=t.to_go_m[:, ::-1], ttc_s=t.ttc_s[:, ::-1])


def _flip_stop(s: StopReading) -> StopReading:
    return replace(s, car=1 - s.car)


def _fmt_s(v: float) -> str:
    return "∞" if not np.isfinite(v) else f"{v:.2f} s"


def _lines(e: PairExplanation) -> list[str]:
    c = e.config
    t = e.ttc
    id1, id2 = e.track_ids
    car = (f"car {id1}", f"car {id2}")
    out = [
        f"pair {id1}-{id2} of {e.source}: {e.n_steps} common frames from frame {e.first_frame} (step 0)",
        "TTC rule (docs/LABELS.md, rule 2):",
    ]
    if not t.has_point and t.on_path is not None:
        ahead, other = car[t.on_path], car[1 - t.on_path]
        out.append(
            f"  no collision point: at step 0 {ahead} already lies on {other}'s path (within the half widths): "
            f"{other} follows it (LABELS.md, 'Following and merges')"
        )
    elif not t.has_point:
        out.append("  no collision point: the paths never come within the sum of the half widths")
    else:
        p1, p2 = t.points
        out.append(
            f"  collision point: {car[0]} at ({p1[0]:.1f}, {p1[1]:.1f}) after {t.to_go_m[0, 0]:.1f} m of path, "
            f"{car[1]} at ({p2[0]:.1f}, {p2[1]:.1f}) after {t.to_go_m[0, 1]:.1f} m"
        )
        if t.min_step >= 0:
            k = t.min_step
            out.append(
                f"  minimum TTC interval {_fmt_s(t.min_interval_s)} at step {k} (TTC {_fmt_s(t.ttc_s[k, 0])} and "
                f"{_fmt_s(t.ttc_s[k, 1])}, {t.to_go_m[k, 0]:.1f} m and {t.to_go_m[k, 1]:.1f} m to go); "
                f"one car reaches its point at step {t.end}"
            )
        else:
            out.append(f"  no step counts: one car is standing or at its point from the start (step {t.end})")
    verdict = int(t.labels.whether[0])
    bands = f"< {c.ttc_positive_s:g} s positive, <= {c.ttc_negative_s:g} s not sure, else negative"
    line = f"  verdict: {VERDICT[verdict]} ({bands})"
    if verdict == POSITIVE:
        start, end = int(t.labels.start[0]), int(t.labels.end[0])
        how = {
            START_NEAR: f"from the paper's l_start (the first step both are within {c.near_m:g} m of their points)",
            START_SOON: (
                f"no step has both within {c.near_m:g} m before one passes, so from the first step both TTCs are "
                f"within {c.ttc_negative_s:g} s (LABELS.md, 'Windows without the paper's start')"
            ),
            START_ACUTE: (
                f"no paper l_start and no step with both TTCs within {c.ttc_negative_s:g} s: from the step of the "
                "smallest interval (LABELS.md, 'Windows without the paper's start')"
            ),
        }[t.start_kind]
        line += f", window steps {start}-{end}: {how}, to the first step one car reaches its point"
    out.append(line)

    out.append("stop rule (docs/LABELS.md, rule 1):")
    if not e.stops:
        out.append("  no standstill of either car at a stop position (none in the map, or neither car waits at one)")
    for s in e.stops:
        sp = s.stop_position
        passing = (
            f"{car[1 - s.car]} in the front zone frames {s.pass_frames[0]}-{s.pass_frames[1]}"
            if s.pass_frames
            else f"{car[1 - s.car]} never in the front zone during it"
        )
        out.append(
            f"  {car[s.car]} stands {s.duration_s:.1f} s (frames {s.first_frame}-{s.last_frame}) {s.ahead_m:.1f} m "
            f"before stop position {sp.id} ({sp.source}); {passing} "
            f"({c.front_zone_depth_m:g} m x {c.front_zone_width_m:g} m): {VERDICT[s.verdict]} by duration"
        )
    if e.stop_applies:
        sw = int(e.stop.whether[0])
        extra = f", window steps {int(e.stop.start[0])}-{int(e.stop.end[0])}" if sw == POSITIVE else ""
        out.append(f"  verdict: {VERDICT[sw]}{extra}")
    else:
        out.append("  verdict: does not apply (no standstill with the other car passing the front zone)")

    label = f"label: {VERDICT[e.whether]}"
    if e.window is not None:
        f0 = e.first_frame
        label += f", window steps {e.window[0]}-{e.window[1]} (frames {f0 + e.window[0]}-{f0 + e.window[1]})"
    why = {
        RULE_BOTH: "both rules call it positive: the stop rule's window (the wait that was observed)",
        RULE_STOP: "the stop rule's positive",
        RULE_TTC: "the TTC rule's positive",
        RULE_NONE: "neither rule calls it positive: the most positive verdict of the two",
    }[e.rules]
    if e.rules == RULE_TTC and e.stop_applies:
        why += f", over the stop rule's {VERDICT[int(e.stop.whether[0])]}"
    out.append(f"{label}; {why} (LABELS.md, 'Neither rule, both rules': the most positive verdict wins)")
    return out
