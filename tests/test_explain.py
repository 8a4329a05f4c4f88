"""``idenet explain``: each rule's reading of one pair, on scenes whose answers are known (tests/scenes.py)
and, when the data is present, on a real pair; the verdicts are always the labeller's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import osm_maps
import pytest
import scenes
from idenet_cli.main import _register, app
from typer.testing import CliRunner

from idenet_infer.tracks import load_tracks, tracks_from_columns
from idenet_train.dataset import label_recording
from idenet_train.explain import PairError, explain_pair
from idenet_train.labels import NEGATIVE, POSITIVE, RULE_BOTH, RULE_TTC, START_NEAR, START_SOON, LabelConfig
from idenet_train.labels import label_pairs as rule_labels
from idenet_train.maps import StopZone

ZONES = [StopZone(id=7, points=scenes.STOP_LINE)]


def explain(columns, ids=("1", "2"), zones=()):
    return explain_pair(tracks_from_columns(columns), ids, zones)


def test_a_crossing_reads_its_point_its_one_second_interval_and_the_papers_window():
    e = explain(scenes.crossing(1.0))
    assert e.ttc.has_point and e.ttc.min_interval_s == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(e.ttc.points, [[-1.0, 0.0], [0.0, -1.0]], atol=1e-6)
    np.testing.assert_allclose(e.ttc.to_go_m[0], [59.0, 67.0], atol=1e-6)  # each car's path to its point
    assert (e.ttc.end, e.ttc.start_kind, e.whether, e.window, e.rules) == (74, START_NEAR, POSITIVE, (59, 74), RULE_TTC)
    text = "\n".join(e.lines())
    assert "minimum TTC interval 1.00 s" in text and "window steps 59-74" in text
    assert "from the paper's l_start" in text and "does not apply" in text


def test_a_pair_without_the_papers_start_names_the_both_ttcs_within_8_s_reading():
    e = explain(scenes.crossing(2.5, speed=10.0))
    assert (e.ttc.start_kind, e.window) == (START_SOON, (19, 74))
    assert e.ttc.ttc_s[19].max() <= 8.0 < e.ttc.ttc_s[18].max()  # the start is where both TTCs are within 8 s
    assert "Windows without the paper's start" in "\n".join(e.lines())


def test_a_rolling_stop_shows_the_standstill_the_zone_pass_and_that_the_ttc_positive_wins():
    e = explain(scenes.rolling_stop(0.5), zones=ZONES)
    (stop,) = e.stops
    assert (stop.car, stop.stop_position.id, stop.verdict) == (0, 7, NEGATIVE)
    assert stop.duration_s == pytest.approx(0.8) and stop.ahead_m == pytest.approx(2.5, abs=0.05)
    assert stop.pass_frames == (31, 35)  # car 2 inside the front zone during the 0.8 s standstill
    assert (e.stop_applies, int(e.stop.whether[0]), e.whether, e.window) == (True, NEGATIVE, POSITIVE, (7, 32))
    assert "the TTC rule's positive, over the stop rule's negative" in e.lines()[-1]


def test_a_wait_both_rules_call_positive_takes_the_stop_rules_window_in_either_pair_order():
    e12 = explain(scenes.stop_and_pass(5.0), zones=ZONES)
    e21 = explain(scenes.stop_and_pass(5.0), ("2", "1"), ZONES)
    assert (e12.rules, e12.window) == (RULE_BOTH, (28, 57)) and e12.stops[0].duration_s == pytest.approx(5.3)
    assert (e21.rules, e21.window, e21.stops[0].car) == (RULE_BOTH, (28, 57), 1)  # car "1" is now the second
    np.testing.assert_allclose(e21.ttc.to_go_m, e12.ttc.to_go_m[:, ::-1])


def test_following_names_the_car_already_on_the_others_path_and_a_driveway_merge_keeps_its_point():
    e = explain(scenes.following(2.0))
    assert (e.ttc.has_point, e.ttc.on_path, e.whether) == (False, 0, NEGATIVE)
    assert "car 2 follows it" in e.lines()[2]
    merge = explain(scenes.driveway_merge(1.0))
    assert merge.ttc.has_point and merge.whether == POSITIVE and merge.ttc.min_interval_s < 3.0


@pytest.mark.parametrize(
    "make", [lambda: scenes.crossing(5.0), lambda: scenes.cut_in(1.0), lambda: scenes.merging(1.0), scenes.far_apart]
)
def test_the_explained_label_is_the_labellers(make):
    tracks = tracks_from_columns(make())
    rules = rule_labels(tracks, ZONES, LabelConfig())
    e = explain_pair(tracks, ("1", "2"), ZONES)
    assert (e.whether, e.rules) == (int(rules.combined.whether[0]), int(rules.rules[0]))


@pytest.mark.parametrize(
    ("ids", "message"),
    [
        (("1", "9"), "track 9 is not in"),
        (("1", "1"), "a pair needs two different tracks"),
    ],
)
def test_an_unknown_pair_is_a_pair_error(ids, message):
    with pytest.raises(PairError, match=message):
        explain(scenes.crossing(1.0), ids)


def test_tracks_sharing_less_than_a_second_are_not_a_sample():
    cols = scenes.crossing(1.0)
    late = (cols["track_id"] == "2") & (cols["frame_id"] < 130)
    with pytest.raises(PairError, match=r"share fewer than 10 frames \(1 s\): not a sample"):
        explain({k: v[~late] for k, v in cols.items()})


runner = CliRunner()
_register()


@pytest.fixture
def stop_scene(tmp_path):
    pytest.importorskip("lanelet2")
    track_file = scenes.write_csv(scenes.rolling_stop(0.5), tmp_path / "vehicle_tracks_000.csv")
    return track_file, osm_maps.right_of_way_stop_sign(tmp_path / "row.osm")


def test_command_prints_each_rules_reading_with_the_map_given(stop_scene):
    track_file, osm = stop_scene
    result = runner.invoke(app, ["explain", str(track_file), "--pair", "2-1", "--map", str(osm)])
    assert result.exit_code == 0, result.output
    assert f"map: {osm} (1 stop positions)" in result.output
    assert "car 1 stands 0.8 s" in result.output and "(sign_ref_line)" in result.output
    assert "label: positive, window steps 7-32" in result.output


def test_command_warns_of_a_map_off_whose_lanes_the_recording_lies(stop_scene, tmp_path):
    track_file, _ = stop_scene

    def roads(shift_m: float) -> Path:  # the scene's two roads, whole, moved by shift_m
        osm, far = osm_maps.OsmWriter(), np.array([[-200.0, 0.0], [200.0, 0.0]]) + shift_m
        west, east, north, south = (np.array(v) for v in ([-2.0, 0.0], [2.0, 0.0], [0.0, 2.0], [0.0, -2.0]))
        osm.lanelet(far[:, ::-1] + west, far[:, ::-1] + east)  # northbound, x in [-2, 2]
        osm.lanelet(far + north, far + south)  # eastbound, y in [-2, 2]
        return osm.write(tmp_path / f"roads{shift_m:g}.osm")

    result = runner.invoke(app, ["explain", str(track_file), "--pair", "2-1", "--map", str(roads(0.0))])
    assert result.exit_code == 0 and "warning" not in result.stderr  # the scene lies on this map
    other = roads(5000.0)  # another scenario's map: its lanes 5 km away
    result = runner.invoke(app, ["explain", str(track_file), "--pair", "2-1", "--map", str(other)])
    assert result.exit_code == 0, result.output
    warning = f"warning: 100% of the positions lie off the lanes of {other}: is it this recording's map?"
    assert result.stderr.splitlines() == [warning]


def test_command_plot_writes_a_picture(stop_scene, tmp_path):
    pytest.importorskip("matplotlib")
    track_file, osm = stop_scene
    out = tmp_path / "pics" / "pair.png"
    result = runner.invoke(app, ["explain", str(track_file), "--pair", "1-2", "--map", str(osm), "--plot", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bare = tmp_path / "pics" / "pair"  # no suffix: matplotlib writes pair.png, and the command says so
    result = runner.invoke(app, ["explain", str(track_file), "--pair", "1-2", "--map", str(osm), "--plot", str(bare)])
    assert result.exit_code == 0 and f"wrote {bare}.png" in result.output


@pytest.mark.parametrize(
    ("plot", "message"),
    [
        ("{tmp}/f.txt/pair.png", "--plot {tmp}/f.txt/pair.png: {tmp}/f.txt is a file, not a folder"),
        ("{tmp}/pair.pt", "--plot {tmp}/pair.pt: matplotlib cannot write .pt images"),
        ("{tmp}", "--plot {tmp}: is a folder; give the picture's file name"),  # idenet-tag's --plot is one
        ("{tmp}/pair.png", "--plot {tmp}/pair.png: is a folder"),
    ],
)
def test_command_plot_that_cannot_be_written_is_one_error_before_the_work(stop_scene, tmp_path, plot, message):
    pytest.importorskip("matplotlib")
    track_file, _ = stop_scene
    (tmp_path / "f.txt").write_text("x")
    (tmp_path / "pair.png").mkdir()
    result = runner.invoke(app, ["explain", str(track_file), "--pair", "1-2", "--plot", plot.format(tmp=tmp_path)])
    assert result.exit_code == 1 and f"error: {message.format(tmp=tmp_path)}" in result.output
    assert "Traceback" not in result.output and "map:" not in result.output  # nothing explained
    assert not (tmp_path.parent / f"{tmp_path.name}.png").exists()


def test_command_plot_takes_any_case_of_a_suffix(stop_scene, tmp_path):
    pytest.importorskip("matplotlib")
    track_file, _ = stop_scene
    for name in ("UP.PNG", "Fig.Svg"):
        result = runner.invoke(app, ["explain", str(track_file), "--pair", "1-2", "--plot", str(tmp_path / name)])
        assert result.exit_code == 0, result.output
        assert (tmp_path / name).stat().st_size > 1000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--pair", "1-9"], "error: track 9 is not in {track}"),
        (["--pair", "12"], "error: --pair: '12' is not TRACK_ID-TRACK_ID"),
        (["--pair", "1-2,1-3"], "error: --pair '1-2,1-3': give one pair of track ids as A-B"),
        (["--pair", "1-1"], "error: --pair: '1-1' pairs a track with itself"),
        (["--pair", "1-2", "--map", "{bad}"], "error: {bad}: not a readable Lanelet2 map"),
        (["--pair", "1-2", "--map", "{missing}"], "error: {missing}: no such map file"),
    ],
)
def test_command_bad_input_is_one_error_line_and_exit_1(stop_scene, tmp_path, args, message):
    track_file, _ = stop_scene
    bad = tmp_path / "bad.osm"
    bad.write_text("garbage<<")
    names = {"track": track_file, "bad": bad, "missing": tmp_path / "missing.osm"}
    result = runner.invoke(app, ["explain", str(track_file), *(a.format(**names) for a in args)])
    assert result.exit_code == 1
    assert result.output.strip() == result.output.strip().splitlines()[0]
    assert result.output.startswith(message.format(**names))


@pytest.mark.realdata
def test_a_real_pair_is_explained_with_the_cached_label(data_root):
    pytest.importorskip("lanelet2")
    from idenet_train.maps import load_map

    scenario = "DR_USA_Intersection_MA"
    tracks = load_tracks(data_root / "recorded_trackfiles" / scenario / "vehicle_tracks_000.csv.gz")
    zones = load_map(data_root / "maps" / f"{scenario}.osm").stop_zones
    e = explain_pair(tracks, ("63", "65"), zones)
    samples = label_recording(tracks, zones)
    (i,) = np.flatnonzero((samples.track_ids[:, 0] == "63") & (samples.track_ids[:, 1] == "65"))
    assert (e.whether, e.window) == (POSITIVE, (int(samples.when_start[i]), int(samples.when_end[i])))
    # car 63 waits 7.3 s at MA's stop line 10036 while car 65 never enters its front zone: the TTC rule decides
    assert [(s.car, round(s.duration_s, 1), s.stop_position.id) for s in e.stops] == [(0, 7.3, 10036), (1, 1.5, 10035)]
    assert e.rules == RULE_TTC and e.ttc.min_interval_s < 0.05


def test_the_explain_picture_labels_its_steps_with_the_recordings_frame_interval():
    pytest.importorskip("matplotlib")
    from idenet_viz.explain_plot import draw_explanation
    from idenet_viz.style import new_figure
    from tests.test_readers import resampled

    tracks = tracks_from_columns(resampled(scenes.crossing(1.0), 25))
    e = explain_pair(tracks, ("1", "2"), [])
    assert e.step_ms == 40.0  # a step of a 25 Hz recording is 0.04 s, not the model's 0.1 s
    fig = new_figure(7.0, 8.0)
    draw_explanation(fig, e, tracks)
    assert any(ax.get_xlabel().startswith("step (0.04 s) from frame") for ax in fig.axes)
