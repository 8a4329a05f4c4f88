"""Figures render headless from synthetic scenes and arrays: files exist, have sensible sizes, are not blank.

No trained model is needed: per-pair results are built by hand with a known window and type sequence.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from idenet_infer.results import PairResult, TagResults, Window, pattern_of
from idenet_infer.tracks import tracks_from_columns
from idenet_viz import pair_plots, plot_pair_results
from idenet_viz.style import NONE_COLOUR, type_colour
from tests import scenes

TYPES = ("noticing", "yielding", "caution")


def fake_result(tracks, id1="1", id2="2", window=(0.3, 0.8), interacting=True) -> PairResult:
    """A pair result over the pair's common frames: window over the given fraction, N then Y then C."""
    rows = [tracks.frame_id[tracks.track_id == tid] for tid in (id1, id2)]
    frames = np.arange(max(r[0] for r in rows), min(r[-1] for r in rows) + 1)
    T = len(frames)
    s, e = int(window[0] * T), int(window[1] * T)
    inside = (np.arange(T) >= s) & (np.arange(T) <= e)
    which = np.clip((np.arange(T) - s) * 3 // max(1, e - s + 1), 0, 2)
    p_types = np.full((T, 3), 0.05, dtype=np.float32)
    p_types[np.arange(T), which] = 0.9
    types = tuple(TYPES[w] if i else None for w, i in zip(which, inside, strict=True))
    ts = frames * 100
    return PairResult(
        track_id_1=id1,
        track_id_2=id2,
        frames=frames,
        timestamps_ms=ts,
        p_interacting=0.93 if interacting else 0.1,
        interacting=interacting,
        window=Window(int(frames[s]), int(frames[e]), int(ts[s]), int(ts[e])),
        p_when=np.where(inside, 0.9, 0.1).astype(np.float32),
        p_types=p_types,
        type_names=TYPES,
        types=types,
        pattern=pattern_of(types),
        min_distance_m=3.0,
        pruned=False,
    )


def image_stats(path) -> tuple[float, float]:
    """(pixel standard deviation, fraction of non-white pixels) of an image's first frame."""
    from PIL import Image

    with Image.open(path) as im:
        pixels = np.asarray(im.convert("RGB"), dtype=np.float64)
    return float(pixels.std()), float((pixels.min(axis=2) < 245).mean())


def assert_drawn(path, min_bytes=5_000, max_bytes=5_000_000) -> None:
    assert path.is_file()
    assert min_bytes < path.stat().st_size < max_bytes
    std, ink = image_stats(path)
    assert std > 10 and 0.02 < ink < 0.9, (std, ink)


def test_type_colours_are_by_name_and_stable():
    assert type_colour("Yielding") == type_colour("yielding") != type_colour("caution")
    assert type_colour("none") == NONE_COLOUR
    assert type_colour("type_7") == type_colour("type_7")


@pytest.mark.parametrize("scene", [scenes.stop_and_pass, scenes.crossing])
def test_pair_picture_without_map(tmp_path, scene):
    tracks = tracks_from_columns(scene(), source="DR_TEST/vehicle_tracks_000.csv")
    results = TagResults("DR_TEST", "test-model", TYPES, (fake_result(tracks),))
    written = plot_pair_results(tracks, results, tmp_path, rule_windows={("1", "2"): (20, 60)})
    assert written == [tmp_path / "1-2.png"]
    assert_drawn(written[0])


def test_pair_picture_and_gif(tmp_path, monkeypatch):
    monkeypatch.setattr(pair_plots, "MAX_GIF_FRAMES", 12)  # rendering GIF frames dominates the test time
    tracks = tracks_from_columns(scenes.crossing(), source="x.csv")
    results = [fake_result(tracks), fake_result(tracks, interacting=False)]
    written = plot_pair_results(tracks, results, tmp_path / "out", gif=True, interacting_only=True)
    assert [p.name for p in written] == ["1-2.png", "1-2.gif"]
    from PIL import Image

    with Image.open(written[1]) as im:
        assert 10 <= im.n_frames <= 12
    assert_drawn(written[1], min_bytes=20_000)


def write_osm(path, ways: dict[str, list[np.ndarray]]) -> None:
    """A tiny Lanelet2 map: per ``type`` tag, line strings given in metres (about 111 km per degree at the
    equator; exactness does not matter for a picture). Pairs of ``line_thin`` ways form lanelets."""
    nodes, way_xml, node_id, way_id = [], [], 1, 1000
    way_ids: dict[str, list[int]] = {}
    for kind, lines in ways.items():
        for line in lines:
            refs = []
            for x, y in line:
                nodes.append(f'<node id="{node_id}" lat="{y / 111_000:.9f}" lon="{x / 111_000:.9f}"/>')
                refs.append(f'<nd ref="{node_id}"/>')
                node_id += 1
            way_xml.append(f'<way id="{way_id}">{"".join(refs)}<tag k="type" v="{kind}"/></way>')
            way_ids.setdefault(kind, []).append(way_id)
            way_id += 1
    lanes = way_ids.get("line_thin", [])
    relations = [
        f'<relation id="{5000 + i}"><member type="way" ref="{left}" role="left"/>'
        f'<member type="way" ref="{right}" role="right"/><tag k="type" v="lanelet"/>'
        f'<tag k="subtype" v="road"/></relation>'
        for i, (left, right) in enumerate(zip(lanes[::2], lanes[1::2], strict=True))
    ]
    path.write_text(f'<?xml version="1.0"?><osm version="0.6">{"".join(nodes + way_xml + relations)}</osm>')


def test_pair_picture_with_map(tmp_path):
    pytest.importorskip("lanelet2")
    east = [np.array([[-70.0, y], [90.0, y]]) for y in (2.0, -2.0)]
    north = [np.array([[x, -40.0], [x, 40.0]]) for x in (-2.0, 2.0)]
    osm = tmp_path / "scene.osm"
    write_osm(osm, {"line_thin": east + north, "stop_line": [scenes.STOP_LINE]})
    tracks = tracks_from_columns(scenes.stop_and_pass(), source="scene.csv")
    plain = plot_pair_results(tracks, [fake_result(tracks)], tmp_path / "plain")[0]
    mapped = plot_pair_results(tracks, [fake_result(tracks)], tmp_path / "map", map_path=osm)[0]
    assert_drawn(mapped)
    assert image_stats(mapped)[1] > image_stats(plain)[1]  # the map added ink


def test_missing_map_is_a_clear_error(tmp_path):
    tracks = tracks_from_columns(scenes.crossing(), source="x.csv")
    with pytest.raises(FileNotFoundError, match="no such map"):
        plot_pair_results(tracks, [fake_result(tracks)], tmp_path, map_path=tmp_path / "none.osm")
