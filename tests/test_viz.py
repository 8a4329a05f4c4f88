"""Figures render headless from synthetic scenes and arrays: files exist, have sensible sizes, are not blank.

No trained model is needed: per-pair results are built by hand with a known window and type sequence.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from idenet_infer.results import PairResult, TagResults, Window, pattern_of
from idenet_infer.tracks import tracks_from_columns
from idenet_viz import pair_plots, plot_pair_results
from idenet_viz.style import KNOWN_TYPE_COLOURS, NONE_COLOUR, type_colour, type_colours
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
    assert len({type_colour(f"type_{c}") for c in range(3)}) == 3


def test_a_models_type_colours_are_distinct_where_names_share_a_hashed_slot():
    assert type_colour("waiting") == type_colour("passing") == type_colour("crossing")  # one crc32 slot
    palette = type_colours(("waiting", "passing", "crossing"))
    assert len(set(palette.values())) == 3
    assert palette["waiting"] == type_colour("waiting")  # the first keeps its own slot
    paper = type_colours(("Yielding", "noticing", "caution"))
    assert paper == {"Yielding": KNOWN_TYPE_COLOURS["yielding"], "noticing": KNOWN_TYPE_COLOURS["noticing"],
                     "caution": KNOWN_TYPE_COLOURS["caution"]}  # fmt: skip


def test_a_long_pairs_snapshots_show_its_window_and_a_short_pairs_the_whole_pair():
    tracks = tracks_from_columns(scenes.crossing(), source="x.csv")
    short = fake_result(tracks, window=(0.3, 0.8))
    assert pair_plots.snapshot_steps(short).tolist() == np.linspace(0, len(short.frames) - 1, 8).round().tolist()
    T = 3000  # a parked car and one circling it: a 30-step window at steps 2000-2029
    types = tuple("yielding" if 2000 <= t < 2030 else None for t in range(T))
    long = replace_types(short, T, types)
    steps = pair_plots.snapshot_steps(long)
    assert steps.tolist() == np.linspace(1970, 2059, 8).round().tolist()  # the window, 30 steps each side
    assert ((steps >= 2000) & (steps < 2030)).sum() >= 2
    blink = replace_types(short, T, tuple("yielding" if t == 2000 else None for t in range(T)))
    assert pair_plots.snapshot_steps(blink).tolist() == np.linspace(1992, 2008, 8).round().tolist()  # 8 distinct
    none = replace_types(short, T, (None,) * T)
    assert pair_plots.snapshot_steps(none).tolist() == np.linspace(0, T - 1, 8).round().tolist()


def replace_types(result: PairResult, n_frames: int, types: tuple) -> PairResult:
    """``result`` stretched to ``n_frames`` frames with the given per-frame types."""
    from dataclasses import replace

    frames = np.arange(n_frames)
    return replace(result, frames=frames, timestamps_ms=frames * 100, types=types,
                   p_when=np.zeros(n_frames, np.float32), p_types=np.zeros((n_frames, 3), np.float32))  # fmt: skip


@pytest.mark.parametrize("scene", [scenes.stop_and_pass, scenes.crossing])
def test_pair_picture_without_map(tmp_path, scene):
    tracks = tracks_from_columns(scene(), source="DR_TEST/vehicle_tracks_000.csv")
    results = TagResults("DR_TEST", "test-model", TYPES, (fake_result(tracks),))
    written = plot_pair_results(tracks, results, tmp_path, rule_windows={("1", "2"): (20, 60)})
    assert written == [tmp_path / "1-2.png"]
    assert_drawn(written[0])


def test_pair_picture_and_gif(tmp_path, monkeypatch):
    monkeypatch.setattr(pair_plots, "MAX_GIF_FRAMES", 8)  # rendering GIF frames dominates the test time
    tracks = tracks_from_columns(scenes.crossing(), source="x.csv")
    results = [fake_result(tracks), fake_result(tracks, interacting=False)]
    written = plot_pair_results(tracks, results, tmp_path / "out", gif=True, interacting_only=True)
    assert [p.name for p in written] == ["1-2.png", "1-2.gif"]
    from PIL import Image

    with Image.open(written[1]) as im:
        assert 6 <= im.n_frames <= 8
    assert_drawn(written[1], min_bytes=20_000)


def test_a_picture_or_gif_that_fails_midway_leaves_the_old_file_and_no_temporary_one(tmp_path, monkeypatch):
    from matplotlib.animation import PillowWriter

    monkeypatch.setattr(pair_plots, "MAX_GIF_FRAMES", 8)
    tracks = tracks_from_columns(scenes.crossing(), source="x.csv")
    result = fake_result(tracks)
    for name in ("1-2.png", "1-2.gif"):
        (tmp_path / name).write_bytes(b"the old picture")
    calls = []

    def fails_on_the_third_frame(self, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("disk full")
        return real_grab(self, **kwargs)

    real_grab = PillowWriter.grab_frame
    monkeypatch.setattr(PillowWriter, "grab_frame", fails_on_the_third_frame)
    with pytest.raises(RuntimeError, match="disk full"):
        pair_plots.animate_pair(tracks, result, tmp_path / "1-2.gif")
    import matplotlib.figure

    def savefig_fails(self, fh, **kwargs):
        fh.write(b"half a picture")
        raise OSError("disk full")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig_fails)
    with pytest.raises(OSError, match="disk full"):
        pair_plots.plot_pair(tracks, result, tmp_path / "1-2.png")
    old = {name: b"the old picture" for name in ("1-2.png", "1-2.gif")}
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == old  # and no temporary file beside them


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


def synthetic_steps(n: int = 500, seed: int = 0, with_features: bool = True):
    """In-window steps whose three types sit in different regions of distance/speed and feature space."""
    from idenet_viz.analysis import StepTypes

    rng = np.random.default_rng(seed)
    types = rng.integers(0, 3, n)
    centre_d, centre_v = np.array([30.0, 8.0, 15.0])[types], np.array([8.0, 5.0, 1.5])[types]
    features = rng.normal(size=(n, 16)) + 4.0 * np.eye(16)[types] if with_features else None
    patterns = tuple(rng.choice(["N-Y-C", "Y-C", "N-Y", "Y", "C", "N"], size=n // 10))
    return StepTypes(
        distance=np.abs(centre_d + rng.normal(0, 3, n)),
        rel_speed=np.abs(centre_v + rng.normal(0, 1, n)),
        type_index=types,
        features=features,
        patterns=patterns,
    )


def test_analysis_figures_from_arrays(tmp_path):
    pytest.importorskip("scipy")
    pytest.importorskip("sklearn")
    from idenet_viz import analysis

    names = ["Caution", "Noticing", "Yielding"]  # not in the paper's order: colours follow the names
    test, train = synthetic_steps(), synthetic_steps(seed=1, with_features=False)
    records = [
        {
            "epoch": e,
            "train": {"loss": 3 / e, "when": 1 / e},
            "val": {"whether_acc": 0.5 + e / 20, "type_shares": [0.3, 0.3, 0.4], "n_positive": 5},
        }
        for e in range(1, 6)
    ]
    written = [
        analysis.plot_distance_speed(test, names, tmp_path / "ds.png", "test"),
        analysis.plot_tsne(test, names, tmp_path / "tsne.png", "test", max_points=150),
        analysis.plot_type_distribution(train, test, names, tmp_path / "types.png", "shares"),
        analysis.plot_training_curves(records, tmp_path / "curves.png", "run", names),
    ]
    for path in written:
        assert_drawn(path, min_bytes=10_000)


def test_pattern_codes_and_order():
    from idenet_viz.analysis import canonical_order, pattern_code

    names = ["type_9", "Caution", "Yielding", "Noticing"]
    assert [names[c] for c in canonical_order(names)] == ["Noticing", "Yielding", "Caution", "type_9"]
    assert pattern_code([3, 3, 2, 2, 1, 3], names) == "N-Y-C-N"
    assert pattern_code([1, 0, 0], names) == "C-T9"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (None, "no metrics log"),
        ('{"epoch": 1}\nnot json\n', "line 2"),
        ("[1, 2]\n", "line 1: not a JSON object"),
        ('{"epoch": "one", "train": [1], "val": {"note": "x"}}\n', "no numeric train or val entries"),
    ],
)
def test_a_metrics_log_that_is_missing_or_not_a_log_is_refused_naming_why(tmp_path, text, message):
    from idenet_viz.analysis import read_metrics_log

    path = tmp_path / "metrics.jsonl"
    if text is not None:
        path.write_text(text)
    with pytest.raises(FileNotFoundError if text is None else ValueError, match=message):
        read_metrics_log(path)


def test_a_metrics_log_with_one_numeric_entry_is_read(tmp_path):
    from idenet_viz.analysis import read_metrics_log

    (tmp_path / "metrics.jsonl").write_text('{"epoch": "one", "train": {"loss": 0.5}}\n')
    assert read_metrics_log(tmp_path / "metrics.jsonl") == [{"epoch": "one", "train": {"loss": 0.5}}]


def test_analyze_command_end_to_end(tmp_path):
    """A random model whose when head is biased on (every step in the window) on a tiny cache."""
    torch = pytest.importorskip("torch")
    pytest.importorskip("sklearn")
    from idenet_cli.main import _register, app
    from typer.testing import CliRunner

    from idenet_train.checkpoint import Checkpoint, save_checkpoint
    from idenet_train.dataset import save_samples
    from idenet_train.model import PRESETS, IDENet
    from tests.synthetic_samples import make_samples

    torch.manual_seed(0)
    model = IDENet(PRESETS["small"]).eval()
    with torch.no_grad():
        model.when_head[-1].bias.fill_(6.0)
    run = tmp_path / "run"
    save_checkpoint(run / "best.pt", Checkpoint(model, type_names=["Noticing", "Yielding", "Caution"]))
    (run / "metrics.jsonl").write_text('{"epoch": 1, "train": {"loss": 2.0}}\n{"epoch": 2, "train": {"loss": 1.5}}\n')
    cache = tmp_path / "cache"
    for rec in ("vehicle_tracks_000", "vehicle_tracks_002"):  # test and train by the split rule
        save_samples(make_samples(n=24, recording=rec), cache / "DR_USA_Roundabout_FT" / f"{rec}.npz")
    _register()
    out = tmp_path / "figures"
    result = CliRunner().invoke(
        app, ["analyze", str(run / "best.pt"), "--data", str(cache), "--out", str(out), "--max-tsne", "60"]
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [
            "analysis_distance_speed.png",
            "analysis_tsne_what_features.png",
            "analysis_type_shares_patterns.png",
            "analysis_type_motion.png",
            "analysis_type_order.png",
            "analysis_training_curves.png",
            "type_analysis.json",
            "type_analysis.md",
        ]
    )
    report = json.loads((out / "type_analysis.json").read_text())
    test = report["splits"]["test"]
    assert test["window_steps"] > 0 and test["interacting_pairs"] <= test["window_pairs"]
    assert [c["claim"][:8] for c in test["claims"]][:2] == ["Noticing", "Noticing"]
    assert set(test["profile"]) == {"Noticing", "Yielding", "Caution"}
    assert "holds" in result.output or "FAILS" in result.output
    table = (out / "type_analysis.md").read_text()
    assert "| paper's claim | train | test |" in table and "| Noticing farther apart than Yielding" in table
    bad = CliRunner().invoke(app, ["analyze", str(tmp_path / "none.pt"), "--data", str(cache)])
    assert bad.exit_code == 1 and "no such checkpoint" in bad.output
    (run / "metrics.jsonl").write_text("not json\n")
    fresh = tmp_path / "fresh"
    bad = CliRunner().invoke(app, ["analyze", str(run / "best.pt"), "--data", str(cache), "--out", str(fresh)])
    assert bad.exit_code == 1 and "metrics.jsonl, line 1: not JSON" in bad.output
    assert not fresh.exists()  # refused before any figure or report was written


def test_rule_windows_of_a_crossing():
    """The TTC rule fires on the 1 s crossing: its window is reported in frames; the far pair gets None."""
    from idenet_viz.rule_windows import rule_windows

    tracks = tracks_from_columns(scenes.crossing(), source="x.csv")
    (window,) = rule_windows(tracks, [("1", "2")], None).values()
    assert window is not None and 1 <= window[0] < window[1] <= tracks.frame_id.max()
    far = tracks_from_columns(scenes.far_apart(), source="y.csv")
    assert rule_windows(far, [("1", "2")], None) == {("1", "2"): None}


def test_without_matplotlib_the_error_says_what_to_install(tmp_path):
    """``import idenet_viz`` works without matplotlib; drawing then names the extra to install."""
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    code = textwrap.dedent(
        """
        import importlib.abc, sys
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] == "matplotlib":
                    raise ImportError("blocked")
        sys.meta_path.insert(0, Block())
        from idenet_infer.tracks import tracks_from_columns
        from idenet_viz import plot_pair_results
        from tests import scenes
        try:
            plot_pair_results(tracks_from_columns(scenes.crossing()), [], sys.argv[1])
        except ImportError as err:
            print(err)
        """
    )
    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path)], cwd=repo, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "pip install 'idenet[viz]'" in proc.stdout


def test_pruned_pair_without_window_is_drawn(tmp_path):
    """A pair the SDK pruned (no window, NaN type probabilities) still gets a picture when asked for."""
    from dataclasses import replace

    tracks = tracks_from_columns(scenes.far_apart(), source="x.csv")
    base = fake_result(tracks, interacting=False)
    T = len(base.frames)
    pruned = replace(
        base,
        window=None,
        types=(None,) * T,
        pattern="",
        pruned=True,
        p_when=np.zeros(T, np.float32),
        p_types=np.full((T, 3), np.nan, np.float32),
    )
    (path,) = plot_pair_results(tracks, [pruned], tmp_path, interacting_only=False)
    assert_drawn(path)


def test_tsne_features_are_what_the_what_head_reads():
    """With types_from_motion the what head reads the causal encoder (mean and max over agents, 2H wide), with
    types_from_kinematics the kinematic signature (6 wide), else the pair features (H wide); the t-SNE embeds
    exactly that input."""
    torch = pytest.importorskip("torch")
    from idenet_train.model import IDENet, ModelConfig
    from idenet_viz.analysis import collect_steps
    from tests.synthetic_samples import make_samples

    samples = make_samples(4, min_len=12, max_len=12)
    for motion, width in ((True, 32), (False, 16)):
        torch.manual_seed(0)
        model = IDENet(ModelConfig(hidden=16, heads=2, when_offset=10.0, types_from_motion=motion)).eval()
        steps = collect_steps(model, samples, ["Noticing", "Yielding", "Caution"], with_features=True)
        assert steps.features.shape == (48, width)
        assert model.what_head[0].in_features == width
    model = IDENet(ModelConfig(hidden=16, heads=2, when_offset=10.0, types_from_kinematics=True)).eval()
    steps = collect_steps(model, samples, ["Noticing", "Yielding", "Caution"], with_features=True)
    assert steps.features.shape == (48, 6) and model.what_head.conv1.in_channels == 6  # the kinematic signature


@pytest.mark.realdata
def test_a_recording_lies_on_its_own_map_and_off_another_scenarios(data_root):
    pytest.importorskip("lanelet2")
    from idenet_infer.tracks import load_tracks
    from idenet_viz.map_layer import WRONG_MAP_SHARE, off_map_share

    tracks = load_tracks(data_root / "recorded_trackfiles" / "DR_USA_Roundabout_FT" / "vehicle_tracks_000.csv.gz")
    own = off_map_share(data_root / "maps" / "DR_USA_Roundabout_FT.osm", tracks.x, tracks.y)
    other = off_map_share(data_root / "maps" / "DR_USA_Intersection_MA.osm", tracks.x, tracks.y)
    assert own < 0.02 < WRONG_MAP_SHARE < 0.3 < other  # measured 0.014 and 0.334


def test_a_recording_that_counts_every_second_frame_is_drawn_from_the_right_rows():
    from idenet_infer import Tagger
    from idenet_viz.rule_windows import rule_windows

    scene = dict(scenes.crossing(1.0))
    doubled = dict(scene, frame_id=scene["frame_id"] * 2)  # ids 2, 4, 6, ... 100 ms apart
    tagger = Tagger()
    plain, sparse = tracks_from_columns(scene), tracks_from_columns(doubled)
    a, b = tagger.tag(plain)[0], tagger.tag(sparse)[0]
    assert b.frames.tolist() == (a.frames * 2).tolist()
    here, there = pair_plots.PairScene.from_tracks(plain, a), pair_plots.PairScene.from_tracks(sparse, b)
    np.testing.assert_array_equal(there.x, here.x)  # the same rows, not those of frames 2 f
    np.testing.assert_array_equal(there.y, here.y)
    (first,) = rule_windows(plain, [("1", "2")], None).values()
    (second,) = rule_windows(sparse, [("1", "2")], None).values()
    assert first is not None and second == (2 * first[0], 2 * first[1])  # in the input's ids, as results give


def test_every_pair_gets_a_picture_file_of_its_own():
    from idenet_viz.pair_plots import picture_stem

    assert picture_stem(12, 15) == "12-15"  # plain ids stay readable
    pairs = [("a-b", "c"), ("a", "b-c"), ("a/b", "c"), ("a_b", "c"), ("a%2Fb", "c")]
    stems = [picture_stem(*p) for p in pairs]
    assert len(set(stems)) == len(pairs) and all("/" not in s for s in stems)  # one file each, in the folder


def test_a_gif_of_a_25_hz_recording_plays_at_the_speed_of_the_pair(tmp_path):
    from PIL import Image

    from idenet_infer import Tagger
    from tests.test_readers import resampled

    tracks = tracks_from_columns(resampled(scenes.crossing(1.0), 25), source="x.csv")
    result = Tagger().tag(tracks)[0]  # 100 ms steps, in the input's 40 ms frame ids
    gif = pair_plots.animate_pair(tracks, result, tmp_path / "p.gif", max_frames=10)
    skip = -(-len(result.frames) // 10)
    with Image.open(gif) as im:
        assert im.info["duration"] == pytest.approx(100 * skip, abs=10)  # not 40 ms a step: 2.5x too fast
