"""The paper's two rule labels on scenes whose answers are known by construction (see tests/scenes.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scenes

from idenet_infer.pairs import co_present_pairs
from idenet_infer.tracks import load_tracks, tracks_from_columns
from idenet_train.dataset import label_recording
from idenet_train.labels import (
    NEGATIVE,
    NOT_SURE,
    POSITIVE,
    RULE_BOTH,
    RULE_TTC,
    LabelConfig,
    arc_length,
    collision_points,
    label_pairs,
    stop_events,
)
from idenet_train.maps import FrontZone, StopZone, load_map

ZONES = [StopZone(id=1, points=scenes.STOP_LINE)]


def label(columns, zones=(), config=None):
    samples = label_recording(
        tracks_from_columns(columns), list(zones), config or LabelConfig(), scenario="S", recording="r_000"
    )
    assert len(samples) == 1
    return int(samples.whether[0]), int(samples.when_start[0]), int(samples.when_end[0])


def test_crossing_with_one_second_gap_is_positive_with_window_from_20m_to_first_pass():
    # Collision point: the closest path samples within 1.8 m of each other, 1 m before the origin on both
    # paths. Car 2 is 20 m from it at t = 5.875 s (step 59), car 1 reaches it at t = 7.375 s (step 74).
    assert label(scenes.crossing(1.0)) == (POSITIVE, 59, 74)


@pytest.mark.parametrize(("gap", "expected"), [(2.9, POSITIVE), (3.2, NOT_SURE), (7.5, NOT_SURE), (8.5, NEGATIVE)])
def test_ttc_interval_thresholds_at_3_and_8_seconds(gap, expected):
    assert label(scenes.crossing(gap))[0] == expected


def test_crossing_with_twelve_second_gap_is_negative_without_window():
    assert label(scenes.crossing(12.0)) == (NEGATIVE, -1, -1)


def test_stop_of_five_seconds_with_passing_car_is_positive_with_window_from_20m_to_leaving_the_zone():
    # Front zone: x in [-2, 2], y in [-5, 5]. Car 2 (x = -44 + 8 t) is 20 m from it from t = 2.8 s
    # (step 28) and last inside at t = 5.7 s (step 57).
    assert label(scenes.stop_and_pass(5.0), ZONES) == (POSITIVE, 28, 57)


def test_no_rule_overrides_the_other_a_rolling_stop_with_a_close_crossing_is_positive():
    # The stop rule alone says negative (a 0.8 s standstill) ...
    rules = label_pairs(tracks_from_columns(scenes.rolling_stop(0.5)), ZONES, LabelConfig())
    assert rules.stop.applies.tolist() == [True] and rules.stop.labels.whether.tolist() == [NEGATIVE]
    # ... the TTC rule sees the passer cross just ahead of the braking car: the most positive verdict wins,
    # with the TTC window, the same as without the stop line.
    assert rules.ttc.whether.tolist() == [POSITIVE] and rules.rules.tolist() == [RULE_TTC]
    assert label(scenes.rolling_stop(0.5), ZONES) == label(scenes.rolling_stop(0.5)) == (POSITIVE, 7, 32)


def test_where_both_rules_are_positive_the_window_is_the_stop_rules():
    rules = label_pairs(tracks_from_columns(scenes.stop_and_pass(5.0)), ZONES, LabelConfig())
    assert rules.rules.tolist() == [RULE_BOTH]
    assert (rules.ttc.start[0], rules.ttc.end[0]) != (rules.stop.labels.start[0], rules.stop.labels.end[0])
    assert (rules.combined.start[0], rules.combined.end[0]) == (rules.stop.labels.start[0], rules.stop.labels.end[0])


def test_window_when_one_car_is_through_before_both_are_within_20m_starts_when_both_ttcs_are_within_8s():
    # car 1 at the crossing at 7.5 s, car 2 at 10 s (10 m/s): car 2 is still 25 m out when car 1 passes, so
    # the paper's l_start does not exist. Both TTCs (7.5 - t, 10 - t, minus the 1 m to the points) are
    # within 8 s from t = 1.9 s (step 19); car 1 reaches its point at step 74.
    assert label(scenes.crossing(2.5, speed=10.0)) == (POSITIVE, 19, 74)


def test_a_driveway_merge_just_ahead_of_a_faster_car_is_positive():
    # car 2 starts 1 m of path before it is on car 1's lane: it joins from off the path, so it is a merge
    whether, start, end = label(scenes.driveway_merge(1.0))
    assert whether == POSITIVE and 0 <= start < end
    assert label(scenes.driveway_merge(5.0))[0] == NEGATIVE  # 5 s ahead: no conflict


def test_a_lane_change_cut_in_is_positive_and_plain_following_is_not():
    assert label(scenes.cut_in(1.0)) == (POSITIVE, 41, 46)
    assert label(scenes.following(2.0)) == (NEGATIVE, -1, -1)
    assert label(scenes.following(0.5)) == (NEGATIVE, -1, -1)


def test_stop_between_one_and_three_seconds_is_not_sure():
    rules = label_pairs(tracks_from_columns(scenes.stop_and_pass(2.0)), ZONES, LabelConfig())
    assert rules.stop.labels.whether.tolist() == [NOT_SURE]
    assert (rules.stop.labels.start[0], rules.stop.labels.end[0]) == (-1, -1)


def test_stop_duration_counts_standing_frames_including_braking_below_stop_speed():
    tracks = tracks_from_columns(scenes.stop_and_pass(5.0))
    (event,) = stop_events(tracks, ZONES, LabelConfig())
    assert event.track == 0
    assert event.duration_s(100) == pytest.approx(5.3)
    assert event.ahead_m == pytest.approx(2.5, abs=0.05)


def test_stop_rule_needs_a_stop_line_ahead():
    # the same scene with the stop line 20 m away: no stop at a stop line, only the TTC rule
    far_line = StopZone(id=2, points=scenes.STOP_LINE + np.array([0.0, 20.0]))
    assert stop_events(tracks_from_columns(scenes.stop_and_pass(5.0)), [far_line], LabelConfig()) == []


def test_same_lane_following_is_not_a_crossing():
    tracks = tracks_from_columns(scenes.following())
    pairs = co_present_pairs(tracks, 10)
    cp = collision_points(tracks, pairs, arc_length(tracks), LabelConfig())
    # the raw paths touch where the follower starts, on the leader's path ...
    assert np.isfinite(cp.sa[0])
    # ... but a car already on the other's path is following: no collision point, a negative
    assert label(scenes.following()) == (NEGATIVE, -1, -1)


def test_merging_into_a_lane_is_a_collision_point():
    whether, start, end = label(scenes.merging(1.0))
    assert whether == POSITIVE
    assert 0 <= start < end < 86


def test_pair_with_neither_collision_point_nor_stop_is_negative():
    assert label(scenes.far_apart()) == (NEGATIVE, -1, -1)
    tracks = tracks_from_columns(scenes.far_apart())
    cp = collision_points(tracks, co_present_pairs(tracks, 10), arc_length(tracks), LabelConfig())
    assert np.isnan(cp.sa[0])


def test_thresholds_are_config_fields():
    assert label(scenes.crossing(4.0))[0] == NOT_SURE
    assert label(scenes.crossing(4.0), config=replace(LabelConfig(), ttc_positive_s=5.0))[0] == POSITIVE
    assert label(scenes.stop_and_pass(2.0), ZONES, replace(LabelConfig(), stop_positive_s=1.5))[0] == POSITIVE


def test_pairs_overlapping_less_than_a_second_are_not_samples():
    cols = scenes.crossing(1.0)
    late = (cols["track_id"] == "2") & (cols["frame_id"] < 130)
    samples = label_recording(tracks_from_columns({k: v[~late] for k, v in cols.items()}), [], LabelConfig())
    assert len(samples) == 0


def test_front_zone_contains_and_distance():
    zone = FrontZone(origin=np.array([0.0, -5.0]), u=np.array([0.0, 1.0]), depth=10.0, width=4.0)
    x = np.array([0.0, 2.5, 0.0, -25.0])
    y = np.array([0.0, 0.0, -6.0, 0.0])
    np.testing.assert_array_equal(zone.contains(x, y), [True, False, False, False])
    np.testing.assert_allclose(zone.distance(x, y), [0.0, 0.5, 1.0, 23.0])


@pytest.mark.realdata
def test_labelling_ft_000_gives_its_known_counts(data_root):
    """Its speed is tests/bench/test_bench_labels.py's (no timing in a unit test: the machine is shared)."""
    scenario = "DR_USA_Roundabout_FT"
    tracks = load_tracks(data_root / "recorded_trackfiles" / scenario / "vehicle_tracks_000.csv.gz")
    samples = label_recording(tracks, [], LabelConfig())
    assert len(samples) == 1222
    counts = {k: int((samples.whether == k).sum()) for k in (POSITIVE, NEGATIVE, NOT_SURE)}
    # the paper's FT averages 99 per recording; v2's following test (start on the other's path) keeps 2 merges more
    assert counts == {POSITIVE: 102, NEGATIVE: 1065, NOT_SURE: 55}
    filtered = label_recording(tracks, [], LabelConfig(ttc_imminent_s=8.0)).whether
    # counting the interval only where both TTCs are <= 8 s drops far, slow coincidences
    assert {k: int((filtered == k).sum()) for k in (POSITIVE, NEGATIVE, NOT_SURE)} == {
        POSITIVE: 78,
        NEGATIVE: 1082,
        NOT_SURE: 62,
    }
    pos = samples.whether == POSITIVE
    assert np.all((samples.when_start[pos] >= 0) & (samples.when_start[pos] <= samples.when_end[pos]))
    assert np.all(samples.when_end[pos] < np.diff(samples.offsets)[pos])
    assert np.all(samples.when_start[~pos] == -1)


@pytest.mark.realdata
def test_stop_rule_fires_at_the_all_way_stop_of_ma(data_root):
    scenario = "DR_USA_Intersection_MA"
    tracks = load_tracks(data_root / "recorded_trackfiles" / scenario / "vehicle_tracks_000.csv.gz")
    zones = load_map(data_root / "maps" / f"{scenario}.osm").stop_zones
    events = stop_events(tracks, zones, LabelConfig())
    durations = np.array([e.duration_s(100) for e in events])
    assert len(events) == 108
    assert int((durations > 3.0).sum()) == 38
