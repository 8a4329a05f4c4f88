"""The track reader: valid forms it accepts and every bad input it must name (file, row, column)."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import COLUMNS, crossing, write_csv

from idenet_infer.pairs import DEFAULT_WIDTH_M, agent_features, co_present_pairs, padded_batch, pair_origins
from idenet_infer.tracks import TrackFileError, load_tracks, tracks_from_columns


@pytest.fixture
def scene() -> dict[str, np.ndarray]:
    return crossing()


@pytest.mark.parametrize("suffix", [".csv", ".csv.gz"])
def test_plain_and_gzip_files_read_the_same_rows(tmp_path, scene, suffix):
    tracks = load_tracks(write_csv(scene, tmp_path / f"vehicle_tracks_000{suffix}"))
    assert len(tracks) == 272
    assert tracks.ids == ("1", "2")
    assert tracks.frame_interval_ms == 100
    assert tracks.segments.tolist() == [[0, 136], [136, 272]]
    np.testing.assert_allclose(tracks.x[:136], scene["x"][:136])


def test_columns_in_any_order_and_extra_columns_are_ignored(tmp_path, scene):
    shuffled = {k: scene[k] for k in reversed(COLUMNS)}
    shuffled["lane_id"] = np.full(len(scene["x"]), "L7")
    tracks = load_tracks(write_csv(shuffled, tmp_path / "t.csv"))
    reference = tracks_from_columns(scene)
    np.testing.assert_allclose(tracks.y, reference.y)
    np.testing.assert_array_equal(tracks.frame_id, reference.frame_id)


def test_interleaved_tracks_are_grouped_in_order_of_first_appearance(scene):
    # rows of different tracks may interleave; inside a track frames must still increase
    order = np.argsort(np.r_[np.arange(136) * 2 + 1, np.arange(136) * 2], kind="stable")
    tracks = tracks_from_columns({k: v[order] for k, v in scene.items()})
    assert tracks.ids == ("2", "1")
    assert tracks.segments.tolist() == [[0, 136], [136, 272]]
    np.testing.assert_array_equal(tracks.frame_id[:136], np.arange(1, 137))
    assert tracks.track_of_row.tolist() == [0] * 136 + [1] * 136


def test_pedestrian_form_without_psi_length_width_reads_with_heading_from_velocity(tmp_path):
    cols = {
        "track_id": ["P1", "P1", "P1", "P2", "P2"],
        "frame_id": [1, 2, 3, 1, 2],
        "timestamp_ms": [100, 200, 300, 100, 200],
        "agent_type": ["pedestrian/bicycle"] * 5,
        "x": [0.0, 0.1, 0.2, 5.0, 5.0],
        "y": [0.0, 0.0, 0.0, 0.0, 0.1],
        "vx": [1.0, 1.0, 1.0, 0.0, 0.0],
        "vy": [0.0, 0.0, 0.0, 1.0, 1.0],
    }
    tracks = load_tracks(write_csv(cols, tmp_path / "pedestrian_tracks_000.csv"))
    assert tracks.ids == ("P1", "P2")
    np.testing.assert_allclose(tracks.psi_rad, [0, 0, 0, np.pi / 2, np.pi / 2])
    assert not tracks.is_vehicle.any()
    assert np.isnan(tracks.width).all()
    assert len(co_present_pairs(tracks, 1)) == 0
    assert agent_features(tracks, np.arange(5))[:, 6].tolist() == pytest.approx([DEFAULT_WIDTH_M] * 5)  # 1.8 m


def test_frame_gap_splits_a_track_into_pieces_named_with_hash_suffix(scene):
    keep = ~((scene["track_id"] == "1") & np.isin(scene["frame_id"], [50, 51, 52]))
    tracks = tracks_from_columns({k: v[keep] for k, v in scene.items()})
    assert tracks.ids == ("1", "1#1", "2")
    assert tracks.segments.tolist() == [[0, 49], [49, 133], [133, 269]]
    assert tracks.frame_id[49] == 53


def _bad(scene: dict[str, np.ndarray], column: str, row: int, value: object) -> dict[str, np.ndarray]:
    out = {k: v.astype(object) for k, v in scene.items()}
    out[column][row] = value
    return out


@pytest.mark.parametrize("suffix", [".csv", ".csv.gz"])
@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("x", "abc", "row 12, column x: 'abc' is not a number"),
        ("vy", "", "row 12, column vy: '' is not a number"),
        ("x", "nan", "row 12, column x: nan is not finite"),
        ("y", "inf", "row 12, column y: inf is not finite"),
        ("frame_id", "1.5", "row 12, column frame_id: '1.5' is not a whole number"),
    ],
)
def test_bad_value_is_named_with_file_row_and_column(tmp_path, scene, suffix, column, value, message):
    path = write_csv(_bad(scene, column, 10, value), tmp_path / f"bad{suffix}")
    with pytest.raises(TrackFileError) as err:
        load_tracks(path)
    assert str(path) in str(err.value)
    assert message in str(err.value)


@pytest.mark.parametrize("missing", ["track_id", "frame_id", "timestamp_ms", "x", "y", "vx", "vy"])
def test_missing_required_column_is_named(tmp_path, scene, missing):
    cols = {k: v for k, v in scene.items() if k != missing}
    with pytest.raises(TrackFileError, match=f"missing column\\(s\\) {missing}"):
        load_tracks(write_csv(cols, tmp_path / "t.csv"))


def test_duplicate_track_and_frame_is_rejected_with_its_row(tmp_path, scene):
    cols = {k: np.insert(v, 5, v[4]) for k, v in scene.items()}
    with pytest.raises(TrackFileError, match=r"row 7: duplicate \(track_id, frame_id\) = \(1, 5\)"):
        load_tracks(write_csv(cols, tmp_path / "t.csv"))


def test_frames_going_backwards_inside_a_track_are_rejected(tmp_path, scene):
    cols = {k: v.copy() for k, v in scene.items()}
    cols["frame_id"][[3, 4]] = cols["frame_id"][[4, 3]]
    cols["timestamp_ms"][[3, 4]] = cols["timestamp_ms"][[4, 3]]
    with pytest.raises(TrackFileError, match="row 6: frame_id 4 of track 1 is not after the previous frame"):
        load_tracks(write_csv(cols, tmp_path / "t.csv"))


def test_timestamp_off_the_frame_interval_is_rejected(tmp_path, scene):
    cols = {k: v.copy() for k, v in scene.items()}
    cols["timestamp_ms"][20] += 40
    with pytest.raises(TrackFileError, match="row 22, column timestamp_ms: 2140 is off the recording's frame interval"):
        load_tracks(write_csv(cols, tmp_path / "t.csv"))


@pytest.mark.parametrize(
    ("content", "message"),
    [(b"", "empty file"), (b"track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy\n", "no data rows below the header")],
)
@pytest.mark.parametrize("suffix", [".csv", ".csv.gz"])
def test_empty_file_and_header_only_file_are_rejected(tmp_path, content, message, suffix):
    path = tmp_path / f"t{suffix}"
    path.write_bytes(gzip.compress(content) if suffix.endswith(".gz") else content)
    with pytest.raises(TrackFileError, match=message):
        load_tracks(path)


def test_ragged_row_and_missing_file_and_corrupt_gzip_are_rejected(tmp_path, scene):
    path = write_csv(scene, tmp_path / "t.csv")
    path.write_text(path.read_text() + "1,2,3\n")
    with pytest.raises(TrackFileError, match="row 274 has 3 fields, the header has 11"):
        load_tracks(path)
    with pytest.raises(TrackFileError, match="no such file"):
        load_tracks(tmp_path / "absent.csv")
    (tmp_path / "bad.csv.gz").write_bytes(b"not gzip at all")
    with pytest.raises(TrackFileError, match="not a readable CSV track file"):
        load_tracks(tmp_path / "bad.csv.gz")


def test_load_tracks_given_a_table_says_which_function_reads_tables(scene):
    with pytest.raises(TrackFileError, match="reads a track file, not a dict: pass a table to tag_pairs"):
        load_tracks(scene)
    assert len(tracks_from_columns(scene)) == 272


@settings(max_examples=40, deadline=None)
@given(
    n_tracks=st.integers(1, 4),
    lengths=st.lists(st.integers(1, 30), min_size=4, max_size=4),
    starts=st.lists(st.integers(0, 50), min_size=4, max_size=4),
    seed=st.integers(0, 2**16),
)
def test_any_valid_recording_round_trips_rows_and_pairs_see_consistent_frames(n_tracks, lengths, starts, seed):
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(n_tracks):
        frames = starts[k] + 1 + np.arange(lengths[k])
        parts.append((np.full(len(frames), str(10 + k)), frames))
    tid = np.concatenate([p[0] for p in parts])
    frames = np.concatenate([p[1] for p in parts])
    n = len(frames)
    cols = {
        "track_id": tid,
        "frame_id": frames,
        "timestamp_ms": frames * 100,
        "agent_type": np.full(n, "car"),
        **{c: rng.normal(size=n) for c in ("x", "y", "vx", "vy", "psi_rad")},
    }
    # interleave the tracks at random while each keeps its own frame order
    slots = rng.permutation(n)
    perm = np.empty(n, dtype=np.int64)
    for k in range(n_tracks):
        mine = np.flatnonzero(tid == str(10 + k))
        perm[np.sort(slots[mine])] = mine
    tracks = tracks_from_columns({k: v[perm] for k, v in cols.items()})
    assert len(tracks) == n
    assert sorted(tracks.ids) == sorted(str(10 + k) for k in range(n_tracks))
    pairs = co_present_pairs(tracks, 1)
    feats, mask = padded_batch(tracks, pairs)
    origin_x = pair_origins(tracks, pairs)[:, 0]  # positions are relative to each pair's origin
    for i in range(len(pairs)):
        for side, t in ((0, pairs.a[i]), (1, pairs.b[i])):
            b0 = tracks.segments[t, 0]
            k0 = pairs.first_frame[i] - tracks.frame_id[b0]
            np.testing.assert_allclose(
                feats[i, : pairs.n_frames[i], side, 0] + origin_x[i],
                tracks.x[b0 + k0 : b0 + k0 + pairs.n_frames[i]],
                rtol=1e-6,
                atol=1e-4,  # float32 of a position within 1 km of the pair origin: 6e-5 m resolution
            )
    assert mask.sum() == pairs.n_frames.sum()


@pytest.mark.realdata
def test_a_real_recording_reads_every_row_and_track(data_root):
    """Its speed is tests/bench/test_bench_tracks.py's (a timed unit test failed on a loaded machine)."""
    tracks = load_tracks(data_root / "recorded_trackfiles" / "DR_USA_Intersection_MA" / "vehicle_tracks_000.csv.gz")
    assert len(tracks) == 30472
    assert len(tracks.ids) == 156


def test_co_present_pairs_are_every_pair_sharing_enough_frames_in_track_order():
    from idenet_infer.pairs import track_frame_ranges

    rng = np.random.default_rng(3)
    n = 300  # tracks of 2-60 frames starting anywhere in 400 frames, some at the same frame
    starts, lengths = rng.integers(0, 400, n), rng.integers(2, 61, n)
    track = np.repeat(np.arange(n), lengths)
    frame = np.concatenate([s + np.arange(k) for s, k in zip(starts, lengths, strict=True)])
    zeros = np.zeros(len(frame))
    tracks = tracks_from_columns(
        {
            "track_id": track,
            "frame_id": frame,
            "timestamp_ms": frame * 100,
            "x": zeros,
            "y": zeros,
            "vx": zeros,
            "vy": zeros,
        }
    )
    first, last = track_frame_ranges(tracks)
    for least in (1, 10, 40):
        expected = [
            (a, b, max(first[a], first[b]), min(last[a], last[b]) - max(first[a], first[b]) + 1)
            for a in range(n)
            for b in range(a + 1, n)
            if min(last[a], last[b]) - max(first[a], first[b]) + 1 >= least
        ]
        pairs = co_present_pairs(tracks, least)
        got = list(
            zip(pairs.a.tolist(), pairs.b.tolist(), pairs.first_frame.tolist(), pairs.n_frames.tolist(), strict=True)
        )
        assert got == expected and len(got) > 100


@pytest.mark.parametrize(
    ("values", "message"),
    [
        (lambda t: t.astype("datetime64[ms]"), "column timestamp_ms holds dates and times; give plain numbers"),
        (lambda t: t.astype("timedelta64[ms]"), "column timestamp_ms holds durations; give plain numbers"),
    ],
)
def test_timestamps_as_dates_or_durations_are_refused_not_read_as_raw_units(values, message):
    columns = dict(crossing(1.0))
    columns["timestamp_ms"] = values(np.asarray(columns["timestamp_ms"], dtype=np.int64))
    with pytest.raises(TrackFileError, match=message):  # a cast gave microseconds: 100,000 ms frames
        tracks_from_columns(columns)
