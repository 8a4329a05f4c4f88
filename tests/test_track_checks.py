"""The reader under careless input: what it accepts (BOM, blank lines, clock jitter), what it refuses
(naming file, row and column) and what it warns about (naming track and row), with bounded memory."""

from __future__ import annotations

import gzip
import tracemalloc
import warnings

import numpy as np
import pytest

import idenet_infer.track_csv as track_csv
from idenet_infer import Tagger, load_tracks, tracks_from_columns
from idenet_infer.tracks import TrackFileError, TrackWarning
from tests import scenes


@pytest.fixture
def scene() -> dict[str, np.ndarray]:
    return scenes.crossing(1.0)


def _warnings_of(columns) -> tuple[str, ...]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return tracks_from_columns(columns).warnings


def test_a_byte_order_mark_blank_lines_and_1_ms_jitter_read_like_the_clean_file(tmp_path, scene):
    clean = load_tracks(scenes.write_csv(scene, tmp_path / "clean.csv"))
    jittered = dict(scene, timestamp_ms=scene["timestamp_ms"] + np.tile([0, 1, -1], 91)[: len(scene["x"])])
    path = scenes.write_csv(jittered, tmp_path / "messy.csv")
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes() + b"\n\n")
    messy = load_tracks(path)
    assert messy.ids == clean.ids and messy.frame_interval_ms == 100
    np.testing.assert_array_equal(messy.x, clean.x)


def test_a_duplicated_column_is_refused(tmp_path, scene):
    path = scenes.write_csv(scene, tmp_path / "t.csv")
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0] + ",x", *(line + ",0" for line in lines[1:])]) + "\n")
    with pytest.raises(TrackFileError, match="column x appears twice in the header"):
        load_tracks(path)


def test_a_row_with_an_extra_field_is_refused_with_its_row(tmp_path, scene):
    path = scenes.write_csv(scene, tmp_path / "t.csv")
    lines = path.read_text().splitlines()
    lines[5] += ",7"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(TrackFileError, match="row 6 has 12 fields, the header has 11"):
        load_tracks(path)


def test_one_track_5_s_off_the_others_is_refused_naming_it(scene):
    off = dict(
        scene, timestamp_ms=np.where(scene["track_id"] == "2", scene["timestamp_ms"] + 5000, scene["timestamp_ms"])
    )
    with pytest.raises(TrackFileError, match="track 2 is 5000 ms off the other tracks"):
        tracks_from_columns(off)


def test_every_other_frame_missing_is_a_200_ms_recording_not_one_frame_pieces(scene):
    keep = scene["frame_id"] % 2 == 1
    tracks = tracks_from_columns({k: v[keep] for k, v in scene.items()})
    assert tracks.ids == ("1", "2") and tracks.frame_interval_ms == 200
    assert tracks.input_frames(tracks.frame_id[:3]).tolist() == [1, 3, 5]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        results = Tagger().tag(tracks)
    assert len(results) == 1 and results[0].interacting
    assert results[0].frames[:3].tolist() == [1, 2, 3] and results[0].timestamps_ms[:2].tolist() == [100, 200]


def test_a_gap_piece_never_takes_the_name_of_a_real_track(scene):
    cols = {k: v.copy() for k, v in scene.items()}
    cols["track_id"] = np.where(cols["track_id"] == "2", "13#1", "13").astype(object)
    keep = ~((cols["track_id"] == "13") & np.isin(cols["frame_id"], [50, 51]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tracks = tracks_from_columns({k: v[keep] for k, v in cols.items()})
    assert tracks.ids == ("13", "13#2", "13#1")
    assert tracks.segments.tolist() == [[0, 49], [49, 134], [134, 270]]


@pytest.mark.parametrize("kind", ["Car", "VAN", "truck_bus", "Trailer", "motorcycle"])
def test_vehicle_classes_of_other_datasets_are_paired_in_any_case(scene, kind):
    tracks = tracks_from_columns(dict(scene, agent_type=np.full(len(scene["x"]), kind)))
    assert tracks.is_vehicle.tolist() == [True, True] and tracks.warnings == ()


def test_unrecognised_agent_types_are_named_in_a_warning_and_agent_types_adds_them(scene):
    odd = dict(scene, agent_type=np.full(len(scene["x"]), "passenger_car"))
    with pytest.warns(
        TrackWarning, match="no vehicle among the agent types 'passenger_car'; name yours with --agent-types"
    ):
        tracks = tracks_from_columns(odd)
    assert not tracks.is_vehicle.any()
    assert tracks_from_columns(odd, agent_types=["Passenger_Car"]).is_vehicle.tolist() == [True, True]


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("x", 1e30, "row 10, column x (track 1): 1e+30 m is not a coordinate"),
        ("y", -1e79, "row 10, column y (track 1): -1e+79 m is not a coordinate"),
        ("width", -1.8, "row 10, column width (track 1): -1.8 m is not a size"),
        ("vx", 1e20, "row 10, column vx (track 1): 1e+20 m/s is not a speed"),
    ],
)
def test_values_no_recording_can_hold_are_refused_naming_track_and_row(scene, column, value, message):
    bad = {k: v.copy() for k, v in scene.items()}
    bad[column][10] = value
    with pytest.raises(TrackFileError, match=message.replace("(", r"\(").replace(")", r"\)").replace("+", r"\+")):
        tracks_from_columns(bad)


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("x", None, "a jump of 101 m in one frame (row 10, track 1)"),
        ("vx", 150.0, "speed 150 m/s above 100 m/s (row 10, track 1)"),
        ("width", 1e6, "width 1e+06 m above 50 m (row 10, track 1)"),
        ("psi_rad", 90.0, "heading 90 outside ±2π: degrees in psi_rad? (row 10, track 1)"),
    ],
)
def test_implausible_values_are_warned_about_naming_track_and_row(scene, column, value, message):
    bad = {k: v.copy() for k, v in scene.items()}
    if value is None:
        bad["x"][10:136] += 100.0  # the rest of track 1 shifted 100 m within one 0.1 s frame
    else:
        bad[column][10] = value
    assert any(w.endswith(message) for w in _warnings_of(bad)), _warnings_of(bad)


def test_widths_that_are_lengths_are_warned_about(scene):
    swapped = dict(scene, width=scene["length"], length=scene["width"])
    assert _warnings_of(swapped) == (
        "<tracks>: median width 4.60 m above median length 1.80 m: width and length swapped?",
    )


def test_a_file_beyond_the_size_limit_is_refused_before_reading_naming_the_limit(tmp_path, scene, monkeypatch):
    plain = scenes.write_csv(scene, tmp_path / "t.csv")
    packed = scenes.write_csv(scene, tmp_path / "t.csv.gz")
    monkeypatch.setattr(track_csv, "MAX_FILE_BYTES", 2**20 // 4)
    big = plain.read_bytes() * 20
    plain.write_bytes(big)
    packed.write_bytes(gzip.compress(big))
    for path in (plain, packed):
        with pytest.raises(TrackFileError, match=r"larger than the 0 MiB a track file may hold \(MAX_FILE_BYTES\)"):
            load_tracks(path)


def test_one_huge_cell_is_refused_or_ignored_without_gigabytes(tmp_path, scene):
    cols = {k: v.astype(object) for k, v in scene.items()}
    cols["note"] = np.full(len(scene["x"]), "")
    cols["note"][3] = "n" * 130_000  # an ignored column: read past
    ignored = scenes.write_csv(cols, tmp_path / "ignored.csv")
    cols["agent_type"][3] = "c" * 130_000
    refused = scenes.write_csv(cols, tmp_path / "refused.csv")
    tracemalloc.start()
    try:
        assert len(load_tracks(ignored)) == 272
        with pytest.raises(TrackFileError, match="row 5, column agent_type: longer than 64 characters"):
            load_tracks(refused)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20 * 2**20  # 20 MB for a 0.2 MB file, not the 7.9 GB of a table sized by its longest cell


@pytest.mark.parametrize("blank", ["", "  "])
def test_an_empty_track_id_is_refused_naming_its_row(scene, blank):
    columns = {k: np.asarray(v).astype(object) if k == "track_id" else v for k, v in scene.items()}
    columns["track_id"][4] = blank
    with pytest.raises(TrackFileError, match="row 4, column track_id: empty"):  # a table's rows count from 0
        tracks_from_columns(columns)


def test_row_numbers_must_name_every_row(scene):
    with pytest.raises(TrackFileError, match="3 row numbers for"):
        tracks_from_columns(scene, row_numbers=np.arange(3))
