"""Samples, their cache, balancing, the split rule, data-root discovery and the ``idenet label`` command."""

from __future__ import annotations

import numpy as np
import pytest
import scenes
from idenet_cli.main import _register, app
from typer.testing import CliRunner

from idenet_infer.layout import DataError, recording_name, resolve_root, resolve_scenario, scenarios
from idenet_infer.tracks import tracks_from_columns
from idenet_train.dataset import Samples, balance, label_recording, load_samples, save_samples
from idenet_train.labels import LabelConfig
from idenet_train.splits import split_of


def _samples(columns, scenario="S", recording="vehicle_tracks_000") -> Samples:
    tracks = tracks_from_columns(columns)
    return label_recording(tracks, [], LabelConfig(), scenario=scenario, recording=recording)


def _mixed() -> Samples:
    """Positives, not-sure and negatives from three scenes and two scenarios."""
    return Samples.concat(
        [
            _samples(scenes.crossing(1.0), "A", "vehicle_tracks_000"),
            _samples(scenes.crossing(5.0), "A", "vehicle_tracks_001"),
            _samples(scenes.far_apart(), "A", "vehicle_tracks_002"),
            _samples(scenes.following(), "A", "vehicle_tracks_003"),
            _samples(scenes.far_apart(), "B", "vehicle_tracks_010"),
        ]
    )


def test_samples_hold_raw_features_of_both_cars_at_every_common_frame():
    cols = scenes.crossing(1.0)
    s = _samples(cols)
    assert s.features.dtype == np.float32
    assert s.pair(0).shape == (136, 2, 7)
    first = cols["track_id"] == "1"
    np.testing.assert_allclose(s.pair(0)[:, 0, 0], cols["x"][first], rtol=1e-6)
    np.testing.assert_allclose(s.pair(0)[:, 1, 3], cols["vy"][~first], rtol=1e-6)
    np.testing.assert_allclose(s.pair(0)[:, 1, 4:6], [[0.0, 1.0]] * 136, atol=1e-6)  # cos, sin of psi
    np.testing.assert_allclose(s.pair(0)[..., 6], 1.8, rtol=1e-6)  # width, from the file
    assert s.track_ids.tolist() == [["1", "2"]]
    assert s.first_frame.tolist() == [1]


def test_concat_and_subset_keep_pairs_intact():
    s = _mixed()
    assert len(s) == 5
    assert s.offsets.tolist() == [0, 136, 312, 463, 594, 745]
    sub = s.subset([3, 0])
    assert sub.offsets.tolist() == [0, 131, 267]
    np.testing.assert_array_equal(sub.pair(1), s.pair(0))
    np.testing.assert_array_equal(sub.pair(0), s.pair(3))
    assert sub.recording.tolist() == ["vehicle_tracks_003", "vehicle_tracks_000"]
    assert len(Samples.concat([])) == 0


def test_balance_keeps_positives_and_not_sure_and_as_many_negatives_per_scenario():
    parts = [_samples(scenes.crossing(1.0), "A", f"vehicle_tracks_{i:03d}") for i in range(3)]
    parts += [_samples(scenes.far_apart(), "A", f"vehicle_tracks_{i:03d}") for i in range(3, 10)]
    parts += [_samples(scenes.crossing(5.0), "A", "vehicle_tracks_010")]
    parts += [_samples(scenes.far_apart(), "B", "vehicle_tracks_000")]  # B has no positives: no negatives kept
    s = Samples.concat(parts)
    kept = balance(s, seed=1)
    assert (kept.whether == 1).sum() == 3
    assert (kept.whether == -100).sum() == 1
    assert (kept.whether == 0).sum() == 3
    assert set(kept.scenario.tolist()) == {"A"}
    again = balance(s, seed=1)
    assert again.recording.tolist() == kept.recording.tolist()
    other = [balance(s, seed=k).recording.tolist() for k in range(2, 8)]
    assert any(o != kept.recording.tolist() for o in other)


def test_cache_round_trip_and_filters_by_scenario_and_split(tmp_path):
    s = _mixed()
    for scen in ("A", "B"):
        for rec in np.unique(s.recording[s.scenario == scen]):
            mask = (s.scenario == scen) & (s.recording == rec)
            save_samples(s.subset(mask), tmp_path / f"DR_USA_Roundabout_{scen}" / f"{rec}.npz")
    loaded = load_samples(tmp_path)
    assert len(loaded) == 5
    for name in ("features", "offsets", "whether", "when_start", "when_end", "track_ids", "first_frame"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(s, name))
    assert loaded.recording.tolist() == s.recording.tolist()
    assert len(load_samples(tmp_path, scenarios=["B"])) == 1
    assert load_samples(tmp_path, split="test").recording.tolist() == ["vehicle_tracks_000", "vehicle_tracks_010"]
    assert load_samples(tmp_path, split="val").recording.tolist() == ["vehicle_tracks_001"]
    assert len(load_samples(tmp_path, scenarios=["A"], split="train")) == 2
    with pytest.raises(FileNotFoundError, match="no sample cache"):
        load_samples(tmp_path / "absent")


@pytest.mark.parametrize(
    ("name", "split"),
    [
        ("vehicle_tracks_000", "test"),
        ("vehicle_tracks_010", "test"),
        ("vehicle_tracks_001", "val"),
        ("vehicle_tracks_041.csv.gz", "val"),
        ("vehicle_tracks_002", "train"),
        ("vehicle_tracks_019.npz", "train"),
    ],
)
def test_split_is_by_recording_number(name, split):
    assert split_of(name) == split


def test_split_rule_gives_every_scenario_a_test_and_val_file_and_80_percent_train():
    names = [f"vehicle_tracks_{i:03d}" for i in range(40)]
    splits = [split_of(n) for n in names]
    assert splits.count("test") == 4 and splits.count("val") == 4 and splits.count("train") == 32
    assert {split_of(n) for n in names[:6]} == {"train", "val", "test"}  # EP has only 6 recordings
    with pytest.raises(ValueError, match="recording number"):
        split_of("tracks")


def _fake_root(tmp_path):
    root = tmp_path / "interaction"
    for scen, scene in (("DR_USA_Roundabout_XX", scenes.crossing(1.0)), ("DR_USA_Intersection_YY", scenes.far_apart())):
        folder = root / "recorded_trackfiles" / scen
        folder.mkdir(parents=True)
        for i in range(2):
            scenes.write_csv(scene, folder / f"vehicle_tracks_{i:03d}.csv.gz")
        scenes.write_csv(scene, folder / "pedestrian_tracks_000.csv")
    return root


def test_data_root_from_argument_env_and_scenarios_by_short_name(tmp_path, monkeypatch):
    root = _fake_root(tmp_path)
    assert resolve_root(root) == root
    monkeypatch.setenv("IDENET_DATA", str(root))
    assert resolve_root() == root
    assert scenarios(root) == ["DR_USA_Intersection_YY", "DR_USA_Roundabout_XX"]
    assert resolve_scenario(root, "xx") == "DR_USA_Roundabout_XX"
    assert resolve_scenario(root, "DR_USA_Intersection_YY") == "DR_USA_Intersection_YY"
    with pytest.raises(DataError, match=r"unknown scenario 'ZZ'.*known: YY, XX"):
        resolve_scenario(root, "ZZ")
    with pytest.raises(DataError, match="has no recorded_trackfiles"):
        resolve_root(tmp_path / "nothing")
    assert recording_name(root / "a" / "vehicle_tracks_007.csv.gz") == "vehicle_tracks_007"


def test_find_root_is_resolve_root_without_the_error_and_maps_are_found_beside_the_tracks(tmp_path, monkeypatch):
    from idenet_infer.layout import find_root, is_dataset_root, map_for

    root = _fake_root(tmp_path)
    assert is_dataset_root(root) and not is_dataset_root(root / "recorded_trackfiles")
    assert find_root(root) == root and find_root(tmp_path / "nothing") is None
    monkeypatch.setenv("IDENET_DATA", str(tmp_path / "nothing"))
    assert find_root() is None
    track_file = root / "recorded_trackfiles" / "DR_USA_Roundabout_XX" / "vehicle_tracks_000.csv.gz"
    assert map_for(track_file) is None  # no maps/ folder yet
    (root / "maps").mkdir()
    (root / "maps" / "DR_USA_Roundabout_XX.osm").write_text("<osm/>")
    assert map_for(track_file) == root / "maps" / "DR_USA_Roundabout_XX.osm"
    assert map_for(tmp_path / "vehicle_tracks_000.csv") is None  # a file outside the layout


runner = CliRunner()
_register()


def test_label_command_caches_every_pair_and_the_balanced_protocol_is_drawn_when_loading(tmp_path):
    root = _fake_root(tmp_path)
    out = tmp_path / "cache"
    result = runner.invoke(app, ["label", "--data", str(root), "--out", str(out), "--seed", "3"])
    assert result.exit_code == 0, result.output
    assert "DR_USA_Roundabout_XX" in result.output and "#not-sure" in result.output
    xx = load_samples(out, scenarios=["XX"])
    assert xx.whether.tolist() == [1, 1]
    # YY has negatives only: all cached, none kept by the paper's balancing (no positives to balance against)
    assert load_samples(out, scenarios=["YY"]).whether.tolist() == [0, 0]
    assert len(load_samples(out, scenarios=["YY"], balanced=True)) == 0
    assert sorted(p.name for p in (out / "DR_USA_Roundabout_XX").iterdir()) == [
        "vehicle_tracks_000.npz",
        "vehicle_tracks_001.npz",
    ]


def test_build_cache_reports_each_recording_and_replaces_a_scenarios_stale_files(tmp_path):
    from idenet_train.cache import build_cache

    root, out = _fake_root(tmp_path), tmp_path / "cache"
    stale = out / "DR_USA_Roundabout_XX" / "vehicle_tracks_009.npz"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"from an earlier labelling")
    seen = []
    stats = build_cache(out, root, ["XX"], on_recording=lambda s, p, done, total: seen.append((p.name, done, total)))
    assert seen == [("vehicle_tracks_000.csv.gz", 0, 2), ("vehicle_tracks_001.csv.gz", 1, 2)]
    assert stats == [("DR_USA_Roundabout_XX", 2, 2, 0, 0)]  # two positives, no negatives to balance against
    assert sorted(p.name for p in stale.parent.iterdir()) == ["vehicle_tracks_000.npz", "vehicle_tracks_001.npz"]


def test_a_bad_track_file_leaves_the_scenarios_cache_as_it_was(tmp_path):
    from idenet_infer.tracks import TrackFileError
    from idenet_train.cache import build_cache

    root, out = _fake_root(tmp_path), tmp_path / "cache"
    build_cache(out, root, ["XX"])
    before = {p.name: p.read_bytes() for p in (out / "DR_USA_Roundabout_XX").iterdir()}
    (root / "recorded_trackfiles" / "DR_USA_Roundabout_XX" / "vehicle_tracks_001.csv.gz").write_bytes(b"not gzip")
    with pytest.raises((TrackFileError, OSError)):
        build_cache(out, root, ["XX"])
    assert {p.name: p.read_bytes() for p in (out / "DR_USA_Roundabout_XX").iterdir()} == before


def test_an_interrupt_while_writing_the_cache_leaves_every_recordings_file_whole(tmp_path, monkeypatch):
    import idenet_train.dataset
    from idenet_train.cache import build_cache

    root, out = _fake_root(tmp_path), tmp_path / "cache"
    build_cache(out, root, ["XX"])
    folder = out / "DR_USA_Roundabout_XX"
    names, pairs = sorted(p.name for p in folder.iterdir()), len(load_samples(out))
    assert len(names) >= 2
    real, saved = idenet_train.dataset.save_samples, []

    def interrupted_after_one(samples, path):
        if saved:
            raise KeyboardInterrupt
        saved.append(path)
        return real(samples, path)

    monkeypatch.setattr(idenet_train.dataset, "save_samples", interrupted_after_one)
    with pytest.raises(KeyboardInterrupt):
        build_cache(out, root, ["XX"])
    assert sorted(p.name for p in folder.iterdir()) == names  # none deleted, no temporary left
    assert len(load_samples(out)) == pairs  # every file whole


def test_label_command_one_scenario_by_short_name(tmp_path):
    root = _fake_root(tmp_path)
    result = runner.invoke(app, ["label", "--data", str(root), "--scenario", "XX", "--out", str(tmp_path / "c")])
    assert result.exit_code == 0, result.output
    assert [p.name for p in (tmp_path / "c").iterdir()] == ["DR_USA_Roundabout_XX"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scenario", "QQ"], "error: unknown scenario 'QQ'"),
        (["--data", "MISSING"], "has no recorded_trackfiles/ folder"),
    ],
)
def test_label_command_bad_input_is_one_error_line_and_exit_1(tmp_path, args, message):
    root = _fake_root(tmp_path)
    args = [str(tmp_path / a) if a == "MISSING" else a for a in args]
    if "--data" not in args:
        args += ["--data", str(root)]
    result = runner.invoke(app, ["label", "--out", str(tmp_path / "c"), *args])
    assert result.exit_code == 1
    assert message in result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_label_command_names_a_broken_track_file(tmp_path):
    root = _fake_root(tmp_path)
    bad = root / "recorded_trackfiles" / "DR_USA_Roundabout_XX" / "vehicle_tracks_001.csv.gz"
    cols = {k: v.astype(object) for k, v in scenes.crossing(1.0).items()}
    cols["y"][3] = "oops"
    scenes.write_csv(cols, bad)
    result = runner.invoke(app, ["label", "--data", str(root), "--out", str(tmp_path / "c")])
    assert result.exit_code == 1
    assert f"error: {bad}: row 5, column y: 'oops' is not a number" in result.output


@pytest.mark.parametrize("damage", ["truncated", "empty", "text", "missing key"])
def test_a_damaged_cache_file_is_an_error_naming_it(tmp_path, damage):
    from idenet_infer.layout import DataError
    from idenet_train.cache import build_cache

    root, out = _fake_root(tmp_path), tmp_path / "cache"
    build_cache(out, root, ["XX"])
    path = sorted((out / "DR_USA_Roundabout_XX").iterdir())[0]
    data = path.read_bytes()
    if damage == "missing key":
        with np.load(path) as npz:
            kept = {k: npz[k] for k in npz.files if k != "rules"}
        np.savez(path.with_suffix(""), **kept)  # np.savez adds the .npz back
    else:
        path.write_bytes({"truncated": data[: len(data) // 2], "empty": b"", "text": b"hi\n"}[damage])
    with pytest.raises(DataError, match=f"{path}: not a readable label cache file"):
        load_samples(out)


def test_a_scenario_named_twice_is_loaded_once(tmp_path):
    from idenet_train.cache import build_cache, resolve_scenarios

    root, out = _fake_root(tmp_path), tmp_path / "cache"
    build_cache(out, root, ["XX"])
    assert resolve_scenarios(out, ["XX", "xx", "DR_USA_Roundabout_XX"]) == ["DR_USA_Roundabout_XX"]


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (lambda s: {"features": s.features[..., :6]}, "features of shape"),  # a cache from before widths
        (lambda s: {"whether": s.whether[:-1]}, "whether holds"),
        (lambda s: {"offsets": s.offsets + 5}, "offsets do not cut"),  # would train on wrong pair boundaries
    ],
)
def test_a_cache_file_of_another_version_or_with_arrays_that_do_not_fit_is_refused(tmp_path, damage, reason):
    from dataclasses import replace

    from tests.synthetic_samples import make_samples

    path = tmp_path / "FT" / "vehicle_tracks_002.npz"
    samples = make_samples(6, seed=0, scenario="FT", recording="vehicle_tracks_002")
    save_samples(replace(samples, **damage(samples)), path)
    with pytest.raises(DataError, match=f"{path}: not a readable label cache file \\({reason}"):
        load_samples(tmp_path)
