"""Maps: stop lines and lane boundaries from Lanelet2, in the tracks' metric frame."""

from __future__ import annotations

import numpy as np
import pytest

from idenet_infer.tracks import load_tracks
from idenet_train.maps import StopZone, distance_to_stop_line, load_map


def _map(data_root, scenario):
    return load_map(data_root / "maps" / f"{scenario}.osm")


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("scenario", "n_stop_lines"),
    [
        ("DR_USA_Roundabout_FT", 0),
        ("DR_USA_Roundabout_SR", 0),
        ("DR_USA_Roundabout_EP", 9),
        ("DR_USA_Intersection_MA", 6),
        ("DR_USA_Intersection_GL", 10),
    ],
)
def test_stop_lines_per_scenario_roundabouts_ft_and_sr_have_none(data_root, scenario, n_stop_lines):
    scenario_map = _map(data_root, scenario)
    assert len(scenario_map.stop_zones) == n_stop_lines
    assert len({z.id for z in scenario_map.stop_zones}) == n_stop_lines
    assert len(scenario_map.lane_boundaries) > 50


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
