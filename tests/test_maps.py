"""Maps: stop lines and lane boundaries from Lanelet2 and Argoverse 2 archives, in the tracks' metric frame."""

from __future__ import annotations

import re
import sys

import numpy as np
import osm_maps
import pytest
import scenes

from idenet_infer.layout import map_for
from idenet_infer.tracks import load_tracks, tracks_from_columns
from idenet_train.labels import POSITIVE, RULE_BOTH, LabelConfig, label_pairs
from idenet_train.maps import MapError, StopZone, distance_to_stop_line, load_map, stop_sources
from tests.test_readers import AV2, AV2_SCENARIO


def _map(data_root, scenario):
    return load_map(data_root / "maps" / f"{scenario}.osm")


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("scenario", "sources"),
    [
        # FT's five stop signs stop cars at the virtual or pedestrian-marking reference lines of right_of_way
        # elements, not at stop_line ways; SR has only yield signs
        ("DR_USA_Roundabout_FT", {"stop_line": 0, "sign_ref_line": 5, "yield_lanelet_end": 0}),
        ("DR_USA_Roundabout_SR", {"stop_line": 0, "sign_ref_line": 0, "yield_lanelet_end": 0}),
        ("DR_USA_Roundabout_EP", {"stop_line": 9, "sign_ref_line": 0, "yield_lanelet_end": 0}),
        ("DR_USA_Intersection_MA", {"stop_line": 6, "sign_ref_line": 0, "yield_lanelet_end": 0}),
        # one GL element names its stop line as a right_of_way member: its yielding lanelet's end is read
        ("DR_USA_Intersection_GL", {"stop_line": 10, "sign_ref_line": 0, "yield_lanelet_end": 1}),
    ],
)
def test_stop_positions_per_scenario_and_source(data_root, scenario, sources):
    scenario_map = _map(data_root, scenario)
    assert stop_sources(scenario_map.stop_zones) == sources
    assert len({z.id for z in scenario_map.stop_zones}) == len(scenario_map.stop_zones)
    assert len(scenario_map.lane_boundaries) > 50


@pytest.mark.realdata
def test_yield_signs_are_read_only_on_request(data_root):
    assert (
        stop_sources(load_map(data_root / "maps" / "DR_USA_Roundabout_SR.osm", yield_signs=True).stop_zones)[
            "sign_ref_line"
        ]
        == 4
    )


def test_a_right_of_way_stop_sign_gives_its_reference_line_as_stop_position(tmp_path):
    pytest.importorskip("lanelet2")
    zones = load_map(osm_maps.right_of_way_stop_sign(tmp_path / "row.osm")).stop_zones
    assert [z.source for z in zones] == ["sign_ref_line"]
    np.testing.assert_allclose(zones[0].points, scenes.STOP_LINE, atol=1e-6)
    # a yield sign is not a stop sign unless asked for
    yield_map = osm_maps.right_of_way_stop_sign(tmp_path / "yield.osm", sign="usR1-2")
    assert load_map(yield_map).stop_zones == ()
    assert [z.source for z in load_map(yield_map, yield_signs=True).stop_zones] == ["sign_ref_line"]


def test_a_waiting_car_at_a_right_of_way_stop_sign_is_labelled_by_the_stop_rule(tmp_path):
    pytest.importorskip("lanelet2")
    zones = load_map(osm_maps.right_of_way_stop_sign(tmp_path / "row.osm", ref_line="pedestrian_marking")).stop_zones
    rules = label_pairs(tracks_from_columns(scenes.stop_and_pass(5.0)), zones, LabelConfig())
    assert rules.stop.applies.tolist() == [True]
    assert rules.stop.labels.whether.tolist() == [POSITIVE]
    assert rules.rules.tolist() == [RULE_BOTH]


@pytest.mark.parametrize("content", ["garbage<<", "<osm><node id='1'"])
def test_a_malformed_map_is_one_error_naming_the_file(tmp_path, content):
    pytest.importorskip("lanelet2")
    path = tmp_path / "bad.osm"
    path.write_text(content)
    with pytest.raises(MapError, match=r"bad\.osm: not a readable Lanelet2 map"):
        load_map(path)


def test_a_map_without_stop_positions_is_valid_and_empty(tmp_path):
    pytest.importorskip("lanelet2")
    path = tmp_path / "empty.osm"
    path.write_text("<?xml version='1.0'?><osm version='0.6'></osm>")
    assert load_map(path).stop_zones == ()


@pytest.mark.realdata
def test_all_way_stop_lines_of_ma_are_among_the_stop_lines_once(data_root):
    ids = [z.id for z in _map(data_root, "DR_USA_Intersection_MA").stop_zones]
    # the all_way_stop element of MA refers to 10035, 10036, 10038 and 10040 (some twice)
    assert {10035, 10036, 10038, 10040} <= set(ids)
    assert len(ids) == len(set(ids))


@pytest.mark.realdata
@pytest.mark.parametrize("scenario", ["DR_USA_Roundabout_FT", "DR_USA_Intersection_MA", "DR_USA_Intersection_GL"])
def test_map_is_in_the_metric_frame_of_the_tracks(data_root, scenario):
    import lanelet2
    from lanelet2.projection import UtmProjector
    from matplotlib.path import Path as Polygon

    lmap = lanelet2.io.load(str(data_root / "maps" / f"{scenario}.osm"), UtmProjector(lanelet2.io.Origin(0, 0)))
    polygons = [Polygon(np.array([(p.x, p.y) for p in ll.polygon2d()])) for ll in lmap.laneletLayer]
    tracks = load_tracks(data_root / "recorded_trackfiles" / scenario / "vehicle_tracks_000.csv.gz")
    rows = np.arange(0, len(tracks), 25)

    def on_lanelets(shift: float) -> float:
        xy = np.stack([tracks.x[rows] + shift, tracks.y[rows] + shift], axis=1)
        return float(np.mean(np.any([poly.contains_points(xy) for poly in polygons], axis=0)))

    # nearly every recorded vehicle position lies on a lanelet of the map as loaded ...
    assert on_lanelets(0.0) > 0.95
    # ... and a map off by 10 m in x and y would put far fewer there
    assert on_lanelets(10.0) < on_lanelets(0.0) - 0.15


@pytest.mark.realdata
def test_lane_boundaries_of_the_map_are_polylines_in_metres(data_root):
    bounds = load_map(data_root / "maps" / "DR_USA_Roundabout_FT.osm").lane_boundaries
    assert all(b.points.ndim == 2 and b.points.shape[1] == 2 and len(b.points) >= 2 for b in bounds)
    assert {b.kind for b in bounds} >= {"line_thin", "curbstone"}
    span = np.ptp(np.concatenate([b.points for b in bounds]), axis=0)
    assert np.all((span > 50) & (span < 500))


def test_distance_to_stop_line_along_heading():
    zone = StopZone(id=1, points=np.array([[-2.0, 0.0], [2.0, 0.0]]))
    x = np.array([0.0, 0.0, 0.0, 3.0])
    y = np.array([-4.0, -4.0, 1.0, -4.0])
    psi = np.array([np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2])
    dist, which = distance_to_stop_line([zone], x, y, psi)
    np.testing.assert_allclose(dist, [4.0, np.inf, np.inf, np.inf])
    np.testing.assert_array_equal(which, [0, -1, -1, -1])


def test_an_argoverse2_map_archive_gives_its_lane_boundaries_and_outlines_and_no_stop_lines(tmp_path, monkeypatch):
    left, right = np.array([[0.0, 2.0], [50.0, 2.0]]), np.array([[0.0, -2.0], [50.0, -2.0]])
    area = np.array([[0.0, -5.0], [50.0, -5.0], [50.0, 5.0], [0.0, 5.0]])
    path = osm_maps.argoverse2_archive(
        tmp_path / "log_map_archive_x.json", [(left, right, "SOLID_WHITE", None)], [area]
    )
    monkeypatch.setitem(sys.modules, "lanelet2", None)  # no lanelet2 needed: the archive is JSON
    scenario_map = load_map(path)
    assert scenario_map.stop_zones == ()  # the format has no stop lines: the stop rule labels nothing here
    assert [b.kind for b in scenario_map.lane_boundaries] == ["solid_white", "virtual", "road_border"]
    np.testing.assert_array_equal(scenario_map.lane_boundaries[0].points, left)
    np.testing.assert_array_equal(scenario_map.lane_boundaries[2].points, np.concatenate([area, area[:1]]))  # closed


NOT_AN_ARCHIVE = "not an Argoverse 2 map archive"


def _one_lane(left: str) -> str:
    """An archive of one lane segment whose left boundary is the JSON text ``left``."""
    marks = '"left_lane_mark_type": "NONE", "right_lane_mark_type": "NONE"'
    lane = f'{{"id": 1, {marks}, "left_lane_boundary": {left}, "right_lane_boundary": [{{"x": 0, "y": 0}}]}}'
    return f'{{"lane_segments": {{"1": {lane}}}, "drivable_areas": {{}}}}'


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        ("{not json", "(Expecting"),
        ('{"lane_segments": {}}', "(missing 'drivable_areas')"),
        ('{"lane_segments": [], "drivable_areas": {}}', "('list' object has no attribute 'values')"),
        (_one_lane('[{"x": NaN, "y": 0}]'), "(a point that is not finite)"),  # JSON as Python writes it
        (_one_lane('[{"x": 1' + "0" * 400 + ', "y": 0}]'), "(int too large to convert to float)"),
        (_one_lane("[]"), "(a polyline without points)"),
        ("[" * 100_000 + "]" * 100_000, "(maximum recursion depth"),
    ],
)
def test_a_json_that_is_no_argoverse2_map_archive_is_one_error_naming_the_file(tmp_path, content, reason):
    path = tmp_path / "other.json"
    path.write_text(content)
    with pytest.raises(MapError, match=r"other\.json: " + re.escape(f"{NOT_AN_ARCHIVE} {reason}")):
        load_map(path)


def test_an_argoverse2_scenario_finds_the_map_archive_beside_it(tmp_path):
    scenario = tmp_path / "scenario_abc.parquet"
    scenario.write_bytes(b"")
    assert map_for(scenario) is None
    archive = osm_maps.argoverse2_archive(tmp_path / "log_map_archive_abc.json", [], [])
    assert map_for(scenario) == archive


@pytest.mark.skipif(not AV2_SCENARIO.is_file(), reason=f"Argoverse 2 scenario not found at {AV2}")
def test_the_real_argoverse2_map_lies_under_its_scenario():
    pytest.importorskip("pyarrow")
    from idenet_viz.map_layer import off_map_share

    scenario = AV2_SCENARIO
    path = map_for(scenario)
    assert path == AV2 / scenario.name.replace("scenario_", "log_map_archive_").replace(".parquet", ".json")
    kinds = [b.kind for b in load_map(path).lane_boundaries]
    assert (len(kinds), kinds.count("virtual"), kinds.count("road_border")) == (144, 92, 2)
    tracks = load_tracks(scenario)
    # cropped around the scenario: most positions lie on its lanes, but not all (the CLI does not check it)
    assert off_map_share(path, tracks.x, tracks.y) == pytest.approx(0.088, abs=0.001)
    assert off_map_share(path, tracks.x + 500.0, tracks.y) == 1.0
