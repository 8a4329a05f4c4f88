"""The torch-free SDK: what ``tag_pairs`` and ``Tagger`` report on generated scenes, and how they batch.

Tests that judge the model's answers (a crossing interacts, far-apart cars do not) use the shipped model;
the mechanics (decoding, batching, pruning, errors) would hold for any model but use it too, so this file
needs no torch.
"""

from __future__ import annotations

import re
import threading
from pathlib import Path

import numpy as np
import pytest

from idenet_infer import (
    DEFAULT_MODEL,
    EVENT_COLUMNS,
    IdenetError,
    ModelError,
    Tagger,
    frame_columns,
    load_tracks,
    tag_pairs,
    tracks_from_columns,
)
from idenet_infer.batching import length_buckets
from idenet_infer.results import longest_run, pattern_of
from tests import scenes
from tests.dataset_helpers import combine

#: The TTC rule's window of ``scenes.crossing(1.0)`` (frames, inclusive): both cars within 20 m of the
#: collision point from frame 60, car 1 reaches it at frame 75 (computed with idenet_train.labels).
CROSSING_RULE_WINDOW = (60, 75)
#: How far (frames) a predicted window end may be from the rule's: 3 s. The shipped model's windows are
#: loose (validation mean window IoU about 0.35), so a tighter bound would test a claim it does not make.
WINDOW_TOLERANCE = 30


@pytest.fixture(scope="module")
def tagger() -> Tagger:
    return Tagger(threads=1)


@pytest.fixture(scope="module")
def mixed_recording():
    """Five scenes side by side: pairs of many lengths, some near and some far apart."""
    return tracks_from_columns(
        combine(scenes.crossing(1.0), scenes.stop_and_pass(), scenes.following(), scenes.merging(), scenes.far_apart())
    )


def test_shipped_model_describes_itself(tagger: Tagger) -> None:
    info = tagger.info
    assert tagger.path == DEFAULT_MODEL
    assert len(info.type_names) == 3 and len(set(info.type_names)) == 3
    assert info.frame_interval_ms == 100
    assert info.proximity_m == 60.0
    # the whether threshold is the model's own (the best every-pair F1 on validation), the when threshold 0.5
    assert info.whether_threshold == info.model_config["whether_threshold"] and 0.2 <= info.whether_threshold <= 0.8
    assert info.when_threshold == 0.5
    assert info.model_config["pos_scale"] > 1.0  # fitted scales travel with the model


def test_crossing_with_small_ttc_gap_interacts_inside_the_rule_window(tagger: Tagger) -> None:
    (pair,) = tag_pairs(scenes.crossing(ttc_gap_s=1.0), model=tagger)
    assert (pair.track_id_1, pair.track_id_2) == ("1", "2")
    assert pair.interacting and pair.p_interacting > 0.5 and not pair.pruned
    assert pair.window is not None
    start, end = CROSSING_RULE_WINDOW
    assert pair.window.start_frame <= end and pair.window.end_frame >= start  # overlaps the rule window
    assert abs(pair.window.start_frame - start) <= WINDOW_TOLERANCE
    assert abs(pair.window.end_frame - end) <= WINDOW_TOLERANCE
    assert pair.pattern and set(pair.pattern.split(">")) <= set(tagger.type_names)


def test_two_cars_parked_5_m_apart_for_5_minutes_do_not_interact(tagger: Tagger) -> None:
    # the model before labels v2 (trained on balanced pairs only) called this "interacting, yielding" throughout
    (pair,) = tag_pairs(scenes.parked(5.0, 300.0), model=tagger)
    assert not pair.pruned and len(pair.frames) == 3001
    assert not pair.interacting and pair.p_interacting < 0.1 and pair.window is None


def test_far_apart_cars_are_pruned_and_not_interacting(tagger: Tagger) -> None:
    (pair,) = tag_pairs(scenes.far_apart(), model=tagger)
    assert pair.pruned and pair.min_distance_m > 60.0
    assert not pair.interacting and pair.p_interacting == 0.0 and pair.window is None and pair.pattern == ""
    assert np.all(pair.p_when == 0) and np.all(np.isnan(pair.p_types))


def test_far_apart_cars_asked_for_explicitly_run_the_network_and_do_not_interact(tagger: Tagger) -> None:
    (pair,) = tagger.tag(scenes.far_apart(), [(1, 2)])
    assert not pair.pruned and not np.isnan(pair.p_types).any()
    assert not pair.interacting and pair.p_interacting < 0.5


def test_result_fields_agree_with_each_other(tagger: Tagger, mixed_recording) -> None:
    results = tagger.tag(mixed_recording)
    assert len(results) > 5
    for pair in results:
        n = len(pair.frames)
        assert np.array_equal(pair.frames, np.arange(pair.frames[0], pair.frames[0] + n))
        assert np.array_equal(pair.timestamps_ms, pair.frames * 100)  # scenes: timestamp = frame * 100
        assert pair.p_when.shape == (n,) and pair.p_types.shape == (n, 3) and len(pair.types) == n
        inside = [t is not None for t in pair.types]
        if pair.window is None:
            assert not any(inside) and pair.pattern == ""
            continue
        assert pair.interacting
        w0, w1 = pair.window.start_frame - pair.frames[0], pair.window.end_frame - pair.frames[0]
        assert inside == [w0 <= i <= w1 for i in range(n)]
        assert np.all(pair.p_when[w0 : w1 + 1] > 0.5)
        assert pair.window.start_timestamp_ms == pair.window.start_frame * 100
        assert pair.pattern == pattern_of(pair.types)
        best = [tagger.type_names[c] for c in np.argmax(pair.p_types[w0 : w1 + 1], axis=1)]
        assert list(pair.types[w0 : w1 + 1]) == best


def test_rows_have_the_documented_columns(tagger: Tagger, mixed_recording) -> None:
    results = tagger.tag(mixed_recording)
    rows = results.to_rows()
    assert len(rows) == len(results) and all(tuple(r) == EVENT_COLUMNS for r in rows)
    frames = results.frame_rows()
    assert len(frames) == sum(len(p.frames) for p in results)
    assert tuple(frames[0]) == frame_columns(tagger.type_names)
    assert frame_columns(("noticing", "yielding", "caution"))[5:8] == ("p_noticing", "p_yielding", "p_caution")
    pruned = next(p for p in results if p.pruned)
    assert pruned.to_row()["start_frame"] is None
    assert all(pruned.frame_rows()[0][f"p_{t}"] is None for t in tagger.type_names)


def test_results_do_not_depend_on_batching(mixed_recording) -> None:
    one = Tagger(batch_size=1).tag(mixed_recording)
    many = Tagger(batch_size=64, max_batch_steps=100_000).tag(mixed_recording)
    for a, b in zip(one, many, strict=True):
        assert (a.track_id_1, a.track_id_2) == (b.track_id_1, b.track_id_2)
        assert abs(a.p_interacting - b.p_interacting) <= 1e-5
        np.testing.assert_allclose(a.p_when, b.p_when, atol=1e-5)
        np.testing.assert_allclose(a.p_types, b.p_types, atol=1e-5)


def test_one_network_call_per_batch_not_per_pair(mixed_recording, monkeypatch: pytest.MonkeyPatch) -> None:
    tagger = Tagger(batch_size=64)
    calls: list[int] = []
    real_run = tagger.run
    monkeypatch.setattr(tagger, "run", lambda raw, mask: calls.append(len(raw)) or real_run(raw, mask))
    results = tagger.tag(mixed_recording)
    ran = sum(not p.pruned for p in results)
    assert ran > 5 and len(calls) == 1 and calls == [ran]


def test_length_buckets_cover_every_pair_once_within_the_limits() -> None:
    n_frames = np.array([300, 10, 50, 10, 1000, 40, 60])
    batches = length_buckets(n_frames, batch_size=3, max_batch_steps=200)
    assert sorted(np.concatenate(batches).tolist()) == list(range(7))
    for b in batches:
        assert len(b) <= 3
        assert len(b) == 1 or len(b) * n_frames[b].max() <= 200  # a lone long pair may exceed the budget
    assert [n_frames[b].tolist() for b in batches] == [[10, 10, 40], [50, 60], [300], [1000]]


def test_pairs_can_be_named_by_id_and_unknown_ids_are_refused(tagger: Tagger, mixed_recording) -> None:
    results = tagger.tag(mixed_recording, [("01", "02"), (31, 32)])
    assert [(p.track_id_1, p.track_id_2) for p in results] == [("01", "02"), ("31", "32")]
    with pytest.raises(IdenetError, match="track 99 is not in"):
        tagger.tag(mixed_recording, [("01", "99")])
    unknown = [("01", str(90 + k)) for k in range(7)]  # none can be tagged: every reason, the first five shown
    shown = r"^none of the 7 pairs can be tagged: track 90 .*track 94 [^;]*; and 2 more$"
    with pytest.raises(IdenetError, match=shown):
        tagger.tag(mixed_recording, unknown)


def test_a_pair_is_tagged_once_however_often_it_is_named_and_never_with_itself(tagger: Tagger, mixed_recording) -> None:
    results = tagger.tag(mixed_recording, [("01", "02"), ("01", "02"), ("02", "01"), ("01", "01")])
    assert [(p.track_id_1, p.track_id_2) for p in results] == [("01", "02")]
    assert [reason for *_, reason in results.skipped] == [
        "pair 01-02 is named before",
        "pair 02-01 is named before",
        "pairs track 01 with itself",
    ]
    with pytest.raises(IdenetError, match="pairs track 01 with itself"):
        tagger.tag(mixed_recording, [("01", "01")])


@pytest.mark.parametrize(
    ("pairs", "message"),
    [
        (("01", "02"), re.escape("each item is a (track_id_1, track_id_2) pair, got '01'; one pair is [(a, b)]")),
        ([("01", "02", "03")], r"got \('01', '02', '03'\)"),
        ([1], "got 1;"),
        ("01-02", r"pairs is text \('01-02'\); give \(track_id_1, track_id_2\) tuples"),
    ],
)
def test_pairs_that_are_not_id_pairs_are_refused_naming_the_item(
    tagger: Tagger, mixed_recording, pairs, message
) -> None:
    # a lone ("01", "02") would iterate as "01" and "02", each read as two one-character ids
    with pytest.raises(IdenetError, match=message):
        tagger.tag(mixed_recording, pairs)


def test_a_pairs_object_must_index_the_tracks_it_is_tagged_with(tagger: Tagger, mixed_recording) -> None:
    from idenet_infer import Pairs, co_present_pairs

    pairs = co_present_pairs(mixed_recording)
    ids = [(mixed_recording.ids[a], mixed_recording.ids[b]) for a, b in zip(pairs.a, pairs.b, strict=True)]
    by_object, by_id = tagger.tag(mixed_recording, pairs), tagger.tag(mixed_recording, ids)
    assert [p.p_interacting for p in by_object] == [p.p_interacting for p in by_id]
    wrong = Pairs(pairs.a[:1], pairs.b[:1] + 100, pairs.first_frame[:1], pairs.n_frames[:1])
    with pytest.raises(IdenetError, match=r"pair 0 of the Pairs object .* is not two of its 10 tracks"):
        tagger.tag(mixed_recording, wrong)
    late = Pairs(pairs.a[:1], pairs.b[:1], pairs.first_frame[:1], pairs.n_frames[:1] + 1)  # a frame past one end
    with pytest.raises(IdenetError, match="over frames both cover"):
        tagger.tag(mixed_recording, late)
    columns = dict(scenes.crossing(1.0))
    columns["timestamp_ms"] = columns["frame_id"] * 50  # 20 Hz: resampled before tagging
    fast = tracks_from_columns(columns)
    with (
        pytest.warns(UserWarning),
        pytest.raises(IdenetError, match="resampled from 50 ms to 100 ms frames; name the pairs by their ids"),
    ):
        tagger.tag(fast, co_present_pairs(fast))
    with pytest.warns(UserWarning):
        assert len(tagger.tag(fast, [("1", "2")])) == 1  # by id they are found on the new frames


def test_a_missing_track_id_or_agent_type_is_refused_not_made_a_value(tagger: Tagger) -> None:
    pd = pytest.importorskip("pandas")
    frame = pd.DataFrame(scenes.crossing(1.0))
    frame["track_id"] = frame["track_id"].astype(float)
    frame.loc[5, "track_id"] = np.nan  # what pandas reads for an empty cell of an integer column
    for table in (frame, frame.astype({"track_id": "Int64"})):
        with pytest.raises(IdenetError, match=r"row 5, column track_id: empty"):  # df.iloc[5]
            tracks_from_columns(table)
    ids = [None if i == 5 else str(v) for i, v in enumerate(scenes.crossing(1.0)["track_id"])]
    with pytest.raises(IdenetError, match=r"row 5, column track_id: empty"):
        tracks_from_columns(dict(scenes.crossing(1.0), track_id=ids))
    kinds = ["car"] * len(ids)
    kinds[5] = None
    with pytest.raises(IdenetError, match=r"row 5, column agent_type: empty"):
        tracks_from_columns(dict(scenes.crossing(1.0), agent_type=kinds))


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("x", lambda x: x[:-1], "column x has 99 values, track_id has 100"),
        ("x", lambda x: np.r_[x, 1.0, 2.0], "column x has 102 values, track_id has 100"),
        ("vy", lambda x: 0.0, r"column vy has shape \(\), track_id has 100"),
        ("vy", lambda x: np.zeros((100, 2)), r"column vy has shape \(100, 2\), track_id has 100"),
    ],
)
def test_a_column_that_is_not_one_value_per_row_is_refused(tagger: Tagger, column, value, message) -> None:
    columns = dict(scenes.crossing(1.0))
    keep = np.flatnonzero(np.isin(columns["frame_id"], np.unique(columns["frame_id"])[:50]))
    columns = {k: np.asarray(v)[keep] for k, v in columns.items()}
    assert len(columns["x"]) == 100
    columns[column] = value(columns[column])
    with pytest.raises(IdenetError, match=message):
        tagger.tag(columns)


def test_a_plain_column_mapping_and_a_dataframe_give_the_same_results(tagger: Tagger) -> None:
    columns = scenes.crossing(1.0)
    as_lists = {k: v.tolist() for k, v in columns.items()}
    a, b = tagger.tag(columns)[0], tagger.tag(as_lists)[0]
    assert a.p_interacting == pytest.approx(b.p_interacting, abs=1e-6)
    pd = pytest.importorskip("pandas")
    c = tagger.tag(pd.DataFrame(columns))[0]
    assert a.p_interacting == pytest.approx(c.p_interacting, abs=1e-6) and a.window == c.window


def test_a_bad_value_in_a_table_in_memory_is_named_by_its_position_not_a_csv_line(tagger: Tagger, tmp_path) -> None:
    columns = {k: np.asarray(v) for k, v in scenes.crossing(1.0).items()}
    columns["x"] = columns["x"].astype(float)
    columns["x"][7] = np.nan
    with pytest.raises(IdenetError, match=r"<tracks>: row 7, column x: nan is not finite"):
        tagger.tag(columns)  # df.iloc[7]
    pd = pytest.importorskip("pandas")
    with pytest.raises(IdenetError, match=r"<tracks>: row 7, column x"):
        tagger.tag(pd.DataFrame(columns))
    with pytest.raises(IdenetError, match=r"<tracks>: row 7, column x"):  # one numbering, however it is read
        tracks_from_columns(pd.DataFrame(columns))
    pd.DataFrame(columns).to_csv(tmp_path / "t.csv", index=False)
    with pytest.raises(IdenetError, match=r"t.csv: row 9, column x"):  # the file's line: header, then 1-based
        tagger.tag(tmp_path / "t.csv")


def test_min_overlap_drops_short_pairs(tagger: Tagger) -> None:
    columns = scenes.following(gap_s=2.0)  # the two cars share 13 s
    assert len(tagger.tag(columns, min_overlap_s=12.0)) == 1
    assert len(tagger.tag(columns, min_overlap_s=14.0)) == 0


def test_a_recording_at_another_frame_rate_is_resampled_with_a_warning(tagger: Tagger) -> None:
    columns = dict(scenes.crossing(1.0))
    columns["timestamp_ms"] = columns["frame_id"] * 40  # claims 25 Hz: the same path, 2.5 times as fast
    with pytest.warns(UserWarning, match="frames are 40 ms apart; the model reads 100 ms frames: resampled"):
        results = tagger.tag(columns)
    note = "<tracks>: frames are 40 ms apart; the model reads 100 ms frames: resampled (interpolated)"
    assert results.warnings == (note,)
    assert results.metadata["warnings"] == list(results.warnings)


def test_one_tagger_can_be_shared_between_threads(tagger: Tagger, mixed_recording) -> None:
    expected = [p.p_interacting for p in tagger.tag(mixed_recording)]
    got: list[list[float]] = []
    threads = [
        threading.Thread(target=lambda: got.append([p.p_interacting for p in tagger.tag(mixed_recording)]))
        for _ in range(4)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert got == [expected] * 4


def test_unusable_model_files_raise_model_error(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="no such model file"):
        Tagger(tmp_path / "missing.onnx")
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a protobuf at all" * 10)
    with pytest.raises(ModelError, match="not a readable ONNX model"):
        Tagger(garbage)


def test_an_onnx_file_without_idenet_metadata_is_refused(tmp_path: Path) -> None:
    onnx = pytest.importorskip("onnx", reason="writing a foreign model needs onnx")
    model = onnx.load(DEFAULT_MODEL)
    del model.metadata_props[:]
    onnx.save(model, tmp_path / "foreign.onnx")
    with pytest.raises(ModelError, match=r"not an IDE-Net model \(metadata idenet.format missing\)"):
        Tagger(tmp_path / "foreign.onnx")


def test_longest_run_and_pattern_rules() -> None:
    assert longest_run(np.array([0, 1, 1, 0, 1, 1, 1, 0], bool)) == (4, 6)
    assert longest_run(np.array([1, 1, 0, 1, 1], bool)) == (0, 1)  # earliest on ties
    assert longest_run(np.zeros(5, bool)) is None
    assert pattern_of(["noticing", "noticing", "yielding", "caution", "caution"]) == "noticing>yielding>caution"
    assert pattern_of([None, "yielding", None]) == "yielding"


@pytest.mark.realdata
def test_the_dataset_test_file_tags_without_error(data_root: Path, tagger: Tagger) -> None:
    path = data_root / "recorded_trackfiles" / ".TestScenarioForScripts" / "vehicle_tracks_000.csv"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    results = tagger.tag(load_tracks(path))
    assert len(results) > 0
    assert all(0.0 <= p.p_interacting <= 1.0 for p in results)


@pytest.mark.parametrize(
    ("seconds", "frames"), [(0.0, 1), (0.15, 2), (0.25, 3), (0.3, 3), (0.35, 4), (1.0, 10), (1e300, 2**62)]
)
def test_a_minimum_overlap_rounds_its_frames_half_up(seconds, frames) -> None:
    from idenet_infer.pairs import overlap_frames

    assert overlap_frames(seconds, 100) == frames  # round() made 0.25 s 2 frames and 0.35 s 4


@pytest.mark.parametrize(
    ("option", "value"), [("threads", 2.5), ("threads", "2"), ("threads", True), ("batch_size", 8.0)]
)
def test_a_tagger_option_that_is_no_whole_number_is_refused(option, value) -> None:
    with pytest.raises(IdenetError, match=f"{option} must be a whole number, got {value!r}"):
        Tagger(**{option: value})


def test_tag_pairs_with_a_tagger_refuses_threads_it_would_ignore(tagger: Tagger) -> None:
    assert len(tag_pairs(scenes.crossing(1.0), model=tagger)) == 1
    with pytest.raises(IdenetError, match="threads and batch_size belong to the Tagger given as model"):
        tag_pairs(scenes.crossing(1.0), model=tagger, threads=2)
