"""``idenet_train.label_stats`` and ``idenet label-stats``: rule counts before balancing on a generated root.

The fake root has one scenario with a stop line in its map, one whose map has no stop positions and one
without a map; every recording holds one scene of ``tests/scenes.py`` whose label is known by construction
(``tests/test_labels.py`` checks each one and its window), so every count below follows from the scene
list, not from running the code.
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from idenet_cli.main import _register, app
from typer.testing import CliRunner

from idenet_infer.layout import DataError, map_path, recording_name, recordings
from idenet_infer.tracks import load_tracks
from idenet_train.dataset import label_recording, load_samples
from idenet_train.label_stats import COUNTS, label_stats, recording_label_stats, totals
from idenet_train.labels import NEGATIVE, NOT_SURE, POSITIVE
from idenet_train.maps import load_map
from tests import scenes

pytest.importorskip("lanelet2", reason="the stop line comes from a Lanelet2 map (pip install 'idenet[train]')")

STOP = "DR_USA_Intersection_SS"  # has a map with scenes.STOP_LINE
NOMAP = "DR_USA_Roundabout_RR"  # no map: the stop rule never applies
EMPTY = "DR_USA_Roundabout_FT"  # a map without stop positions: a note, not an error
#: Per scenario, one scene per recording (vehicle_tracks_000, _001, ...) and its known final label.
LAYOUT = {
    STOP: (
        (scenes.stop_and_pass, 5.0),  # both rules positive: the stop rule's window, steps 28..57 (30 steps)
        (scenes.rolling_stop, 0.5),  # stop rule negative, TTC positive: positive, TTC window 7..32 (26)
        (scenes.stop_and_pass, 2.0),  # stop rule not sure, TTC positive: positive, TTC window (26)
        (scenes.crossing, 1.0),  # no stop (car 2 drives through the line): TTC positive, steps 59..74 (16)
        (scenes.far_apart, None),  # negative
    ),
    NOMAP: (
        (scenes.crossing, 1.0),  # TTC positive, 16 steps
        (scenes.crossing, 5.0),  # TTC not sure
        (scenes.following, None),  # negative (following is no crossing)
        (scenes.far_apart, None),  # negative
    ),
    EMPTY: (
        # car 1 is through before car 2 is within 20 m: no paper l_start, window 19..74 (56 steps)
        (partial(scenes.crossing, 2.5, speed=10.0), None),
    ),
}


def write_stop_map(path: Path, lines: list[np.ndarray]) -> Path:
    """A Lanelet2 map holding only ``stop_line`` line strings, given in the tracks' metric frame (the
    lat/lon are the exact inverse of the projection ``idenet_train.maps.load_map`` applies)."""
    import lanelet2
    from lanelet2.core import BasicPoint3d
    from lanelet2.projection import UtmProjector

    projector = UtmProjector(lanelet2.io.Origin(0, 0))
    nodes, ways, node_id = [], [], 1
    for k, line in enumerate(lines):
        refs = []
        for x, y in line:
            gps = projector.reverse(BasicPoint3d(float(x), float(y), 0.0))
            nodes.append(f'<node id="{node_id}" lat="{gps.lat!r}" lon="{gps.lon!r}"/>')
            refs.append(f'<nd ref="{node_id}"/>')
            node_id += 1
        ways.append(f'<way id="{1000 + k}">{"".join(refs)}<tag k="type" v="stop_line"/></way>')
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f'<?xml version="1.0"?><osm version="0.6">{"".join(nodes + ways)}</osm>')
    return path


def fake_root(tmp_path: Path) -> Path:
    root = tmp_path / "interaction"
    for scenario, items in LAYOUT.items():
        folder = root / "recorded_trackfiles" / scenario
        folder.mkdir(parents=True)
        for i, (make, arg) in enumerate(items):
            scene = make() if arg is None else make(arg)
            scenes.write_csv(scene, folder / f"vehicle_tracks_{i:03d}.csv{'.gz' if i % 2 else ''}")
        scenes.write_csv(scenes.crossing(1.0), folder / "pedestrian_tracks_000.csv")  # never paired
    write_stop_map(root / "maps" / f"{STOP}.osm", [scenes.STOP_LINE])
    write_stop_map(root / "maps" / f"{EMPTY}.osm", [])
    return root


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return fake_root(tmp_path_factory.mktemp("label_stats"))


def test_the_map_puts_the_stop_line_where_the_scenes_expect_it(root):
    (zone,) = load_map(root / "maps" / f"{STOP}.osm").stop_zones
    np.testing.assert_allclose(zone.points, scenes.STOP_LINE, atol=1e-6)


def test_counts_per_scenario_follow_from_the_scenes(root):
    stop, empty, nomap = label_stats(root)
    assert (stop.scenario, stop.stop_lines, len(stop.recordings), stop.note) == (STOP, 1, 5, None)
    assert stop.stop_sources == {"stop_line": 1, "sign_ref_line": 0, "yield_lanelet_end": 0}
    assert {k: stop.total(k) for k in COUNTS} == {
        "pairs": 5,
        # the most positive verdict wins: the rolling stop (stop -) and the short stop (stop ?) are TTC positives
        "positive": 4,
        "negative": 1,
        "not_sure": 0,
        "stop_applies": 3,
        "stop_positive": 1,
        "stop_negative": 1,
        "stop_not_sure": 1,
        # all four scenes whose paths cross: at constant current speed a car braking for the stop line
        # looks as if it would run it
        "ttc_positive": 4,
        "ttc_not_sure": 0,
        "positive_stop": 0,
        "positive_ttc": 3,
        "positive_both": 1,
        # before v2 the stop rule decided these two: one negative, one not sure
        "precedence_moved": 2,
        "precedence_moved_positive": 2,
        "ttc_no_start": 0,
        "ttc_no_start_acute": 0,
    }
    assert stop.windows.tolist() == [30, 26, 26, 16]
    assert stop.median_window == 26.0
    assert stop.balanced() == {"samples": 5, "positive": 4, "negative": 1, "not_sure": 0}

    assert (nomap.scenario, nomap.stop_sources, nomap.stop_lines, len(nomap.recordings)) == (NOMAP, None, None, 4)
    assert nomap.note == "no map: the stop rule labels nothing"
    counts = {k: nomap.total(k) for k in COUNTS}
    assert (counts["pairs"], counts["positive"], counts["negative"], counts["not_sure"]) == (4, 1, 2, 1)
    assert (counts["stop_applies"], counts["positive_ttc"], counts["precedence_moved"]) == (0, 1, 0)
    assert nomap.median_window == 16.0
    assert nomap.balanced() == {"samples": 3, "positive": 1, "negative": 1, "not_sure": 1}

    assert (empty.stop_lines, empty.note) == (0, "the map has no stop positions: the stop rule labels nothing")
    assert (empty.total("ttc_positive"), empty.total("ttc_no_start"), empty.total("ttc_no_start_acute")) == (1, 1, 0)
    assert empty.ttc_windows(no_start=True).tolist() == [56] and empty.ttc_windows(no_start=False).tolist() == []

    total = totals([stop, empty, nomap])
    assert (total["n_recordings"], total["pairs"], total["negative"], total["median_window_steps"]) == (10, 10, 3, 26.0)
    assert total["balanced"] == {"samples": 9, "positive": 6, "negative": 2, "not_sure": 1}
    assert total["ttc_no_start_share"] == pytest.approx(1 / 6)
    assert total["ttc_windows_normal"] == {"n": 5, "median": 26.0, "q1": 16.0, "q3": 26.0}
    assert total["ttc_windows_no_start"] == {"n": 1, "median": 56.0, "q1": 56.0, "q3": 56.0}


def test_per_recording_verdicts_and_scenario_filter_by_short_name(root):
    (stop,) = label_stats(root, ["ss"])
    rows = {r.recording: r for r in stop.recordings}
    assert list(rows) == [f"vehicle_tracks_{i:03d}" for i in range(5)]
    assert (rows["vehicle_tracks_000"].stop_positive, rows["vehicle_tracks_000"].windows.tolist()) == (1, [30])
    assert (rows["vehicle_tracks_001"].stop_negative, rows["vehicle_tracks_001"].ttc_positive) == (1, 1)
    assert (rows["vehicle_tracks_001"].positive, rows["vehicle_tracks_001"].precedence_moved_positive) == (1, 1)
    assert (rows["vehicle_tracks_002"].stop_not_sure, rows["vehicle_tracks_002"].positive_ttc) == (1, 1)
    assert (rows["vehicle_tracks_003"].ttc_positive, rows["vehicle_tracks_003"].stop_applies) == (1, 0)
    assert rows["vehicle_tracks_004"].negative == 1
    with pytest.raises(DataError, match="unknown scenario 'QQ'"):
        label_stats(root, ["QQ"])


def test_final_counts_are_those_of_the_labeller_on_a_recording_of_many_pairs(root):
    # All scenes of a scenario side by side in one recording: cross-scene pairs too, whatever they are.
    from tests.dataset_helpers import combine

    cols = combine(*(make() if arg is None else make(arg) for make, arg in LAYOUT[STOP]))
    (root.parent / "many").mkdir(exist_ok=True)
    path = scenes.write_csv(cols, root.parent / "many" / "vehicle_tracks_000.csv")
    tracks = load_tracks(path)
    zones = load_map(map_path(root, STOP)).stop_zones  # type: ignore[arg-type]
    stats = recording_label_stats(tracks, zones)
    w = label_recording(tracks, zones).whether
    assert stats.pairs == len(w) > 5
    assert (stats.positive, stats.negative, stats.not_sure) == tuple(
        int((w == k).sum()) for k in (POSITIVE, NEGATIVE, NOT_SURE)
    )
    assert stats.stop_applies == stats.stop_positive + stats.stop_negative + stats.stop_not_sure
    assert stats.positive == stats.positive_stop + stats.positive_ttc + stats.positive_both
    assert stats.positive_stop + stats.positive_both == stats.stop_positive
    assert stats.positive_ttc + stats.positive_both == stats.ttc_positive


runner = CliRunner()
_register()


def test_label_notes_each_scenario_whose_stop_rule_labels_nothing_as_label_stats_does(root, tmp_path):
    result = runner.invoke(app, ["label", "--data", str(root), "--out", str(tmp_path / "labels")])
    assert result.exit_code == 0, result.output
    notes = [line for line in result.stderr.splitlines() if line.startswith("note: ")]
    assert notes == [
        "note: FT: the map has no stop positions: the stop rule labels nothing",
        "note: RR: no map: the stop rule labels nothing",
    ]


def test_tables_redirected_to_a_file_keep_every_cell_whole_and_the_progress_stays_on_stderr(root):
    result = runner.invoke(app, ["label-stats", "--data", str(root)], env={"COLUMNS": "40"})  # not a terminal
    assert result.exit_code == 0, result.output
    assert "labelled" not in result.stdout and "…" not in result.stdout
    lines = [" ".join(line.replace("│", " ").split()) for line in result.stdout.splitlines()]
    assert "SS 5 5 1 3 1 / 1 / 1 4 / 0 0 / 3 / 1 2 (2) 26" in lines


def test_command_prints_both_tables_and_writes_json_that_matches_the_label_cache(root, tmp_path):
    out = tmp_path / "stats" / "label_stats.json"
    result = runner.invoke(app, ["label-stats", "--data", str(root), "--json", str(out)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "Before balancing" in result.output and "Labelled samples" in result.output
    assert "Stop positions per map source" in result.output and "TTC windows" in result.output
    assert "note: FT: the map has no stop positions: the stop rule labels nothing" in result.output
    assert "note: RR: no map: the stop rule labels nothing" in result.output
    lines = [" ".join(line.replace("│", " ").split()) for line in result.output.splitlines()]
    assert "SS 5 5 1 3 1 / 1 / 1 4 / 0 0 / 3 / 1 2 (2) 26" in lines
    assert "RR 4 4 2 0 (no map) – 1 / 1 0 / 1 / 0 0 (0) 16" in lines
    assert "FT 1 0 – 1 1.00 56 [56–56] 0" in lines  # the no-start window beside none with l_start
    payload = json.loads(out.read_text())
    by_name = {s["scenario"]: s for s in payload["scenarios"]}
    assert by_name[STOP]["stop_positive"] == 1 and by_name[STOP]["median_window_steps"] == 26.0
    assert by_name[STOP]["stop_sources"]["stop_line"] == 1 and by_name[EMPTY]["stop_lines"] == 0
    assert by_name[STOP]["ttc_windows_normal"] == {"n": 4, "median": 26.0, "q1": 23.5, "q3": 26.0}
    assert by_name[NOMAP]["stop_lines"] is None
    assert [r["recording"] for r in by_name[NOMAP]["recordings"]] == [
        recording_name(p) for p in recordings(root, NOMAP)
    ]
    assert payload["total"]["balanced"]["samples"] == 9

    # What `idenet label` caches, balanced when loaded, is what label-stats says balancing keeps (any seed).
    cache = tmp_path / "cache"
    assert runner.invoke(app, ["label", "--data", str(root), "--out", str(cache)]).exit_code == 0
    for name, s in by_name.items():
        assert len(load_samples(cache, scenarios=[name])) == s["pairs"]  # the cache holds every pair
        w = load_samples(cache, scenarios=[name], balanced=True, seed=5).whether
        kept = {"samples": len(w), "positive": int((w == 1).sum()), "negative": int((w == 0).sum())}
        assert kept == {k: s["balanced"][k] for k in kept}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--data", "{tmp}/missing"],
            "error: INTERACTION data root {tmp}/missing (from --data) has no recorded_trackfiles/",
        ),
        (["--scenario", "QQ"], "error: unknown scenario 'QQ'"),
        (["--json", "{tmp}"], "error: --json {tmp}: is a folder, not a file"),
        (["--json", "{tmp}/stats.txt"], "error: --json {tmp}/stats.txt: the file name must end in .json"),
    ],
)
def test_command_bad_input_is_one_error_line_and_exit_1(root, tmp_path, args, message):
    args = [a.format(tmp=tmp_path) for a in args]
    if "--data" not in args:
        args += ["--data", str(root)]
    result = runner.invoke(app, ["label-stats", *args])
    assert result.exit_code == 1
    assert message.format(tmp=tmp_path) in result.output
    assert result.output.strip().splitlines() == [result.output.strip()]  # one line, no progress bar
    assert result.output.startswith("error: ")
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
