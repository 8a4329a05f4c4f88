"""Other datasets and frame rates: levelXdata, INTERACTION case files, Argoverse 2, and resampling to the
model's 100 ms frames with results in the input's own frame ids and timestamps."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from idenet_infer import Tagger, load_tracks, tracks_from_columns
from idenet_infer.layout import find_root
from idenet_infer.readers import Cases
from idenet_infer.tracks import TrackFileError
from tests import scenes

#: Beside the INTERACTION root (``IDENET_DATA``'s or ../shared's), as the research data is laid out.
AV2 = (find_root() or Path(__file__).resolve().parents[1].parent / "shared" / "interaction").parent / "argoverse2"
AV2_SCENARIO = AV2 / "scenario_0a1e6f0a-1817-4a98-b02e-db8c9327d151.parquet"
SIZE_COLUMNS = ("x", "y", "vx", "vy", "psi_rad", "length", "width")


@pytest.fixture(scope="module")
def tagger() -> Tagger:
    return Tagger()


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def resampled(columns: dict[str, np.ndarray], hz: float) -> dict[str, np.ndarray]:
    """The 10 Hz scene at ``hz``, interpolated; input frame 0 is at the scene's first timestamp."""
    out: dict[str, list] = {k: [] for k in columns}
    t0 = columns["timestamp_ms"].min()
    for tid in dict.fromkeys(columns["track_id"].tolist()):
        rows = columns["track_id"] == tid
        ts = columns["timestamp_ms"][rows]
        first, last = -(-(ts[0] - t0) * hz // 1000), (ts[-1] - t0) * hz // 1000
        frames = np.arange(first, last + 1, dtype=np.int64)
        at = t0 + frames * 1000 / hz
        out["track_id"].append(np.full(len(frames), tid))
        out["agent_type"].append(np.full(len(frames), columns["agent_type"][rows][0]))
        out["frame_id"].append(frames)
        out["timestamp_ms"].append(np.round(at).astype(np.int64))
        for k in SIZE_COLUMNS:
            out[k].append(np.interp(at, ts, columns[k][rows]))
    return {k: np.concatenate(v) for k, v in out.items()}


def test_20_hz_is_decimated_to_the_10_hz_samples_and_tags_in_20_hz_frame_ids(tagger):
    scene = scenes.crossing(1.0)
    ten, twenty = tagger.tag(scene), tagger.tag(resampled(scene, 20))
    assert twenty.warnings[-1].endswith(
        "frames are 50 ms apart; the model reads 100 ms frames: resampled (1 frame in 2 kept)"
    )
    assert twenty[0].p_interacting == ten[0].p_interacting  # the same samples, the same network input
    # 10 Hz frames 1..136 at 100..13600 ms; 20 Hz frames from 0 at 100 ms: 10 Hz frame f is 20 Hz frame 2f - 2.
    start, end = ten[0].window.start_frame, ten[0].window.end_frame
    assert 50 <= start < end <= 80  # the rule's window is steps 59-74 (frames 60-75)
    assert (twenty[0].window.start_frame, twenty[0].window.end_frame) == (2 * start - 2, 2 * end - 2)
    assert twenty[0].window.start_timestamp_ms == ten[0].window.start_timestamp_ms == 100 * start
    assert twenty[0].frames[:3].tolist() == [0, 2, 4]


@pytest.mark.parametrize(
    ("hz", "interval", "first_frames"),
    [(25, "40", [0, 3, 5, 8]), (30, "33.33", [0, 3, 6, 9])],  # the input frames nearest 100, 200, 300, 400 ms
)
def test_other_rates_are_interpolated_and_keep_the_decision_and_the_window_to_one_frame(
    tagger, hz, interval, first_frames
):
    scene = scenes.crossing(1.0)
    other = resampled(scene, hz)  # at 30 Hz 0, 33, 67, 100, ... ms: no whole-ms interval fits every row
    ten, result = tagger.tag(scene), tagger.tag(other)
    assert result.warnings[-1].endswith(
        f"frames are {interval} ms apart; the model reads 100 ms frames: resampled (interpolated)"
    )
    assert result[0].interacting and abs(result[0].p_interacting - ten[0].p_interacting) < 0.01
    assert abs(result[0].window.start_timestamp_ms - ten[0].window.start_timestamp_ms) <= 100
    assert abs(result[0].window.end_timestamp_ms - ten[0].window.end_timestamp_ms) <= 100
    assert result[0].frames[:4].tolist() == first_frames
    assert result[0].timestamps_ms[:4].tolist() == [100, 200, 300, 400]


def _write(path: Path, header: list[str], rows) -> Path:
    lines = [",".join(header)] + [",".join(str(v) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_ind(columns: dict[str, np.ndarray], folder: Path, hz: float = 25.0, klass: str | list[str] = "car") -> Path:
    """An inD-style recording (00_tracks.csv + meta files): heading in degrees, 0-based frames; ``klass``
    one class for all tracks or one per track."""
    ids = list(dict.fromkeys(columns["track_id"].tolist()))
    number = {tid: k for k, tid in enumerate(ids)}
    header = [
        "recordingId",
        "trackId",
        "frame",
        "trackLifetime",
        "xCenter",
        "yCenter",
        "heading",
        "width",
        "length",
        "xVelocity",
        "yVelocity",
        "xAcceleration",
        "yAcceleration",
    ]
    rows = [
        (0, number[t], f, 0, x, y, np.degrees(p) % 360, w, ln, vx, vy, 0, 0)
        for t, f, x, y, p, w, ln, vx, vy in zip(
            columns["track_id"].tolist(),
            columns["frame_id"].tolist(),
            columns["x"],
            columns["y"],
            columns["psi_rad"],
            columns["width"],
            columns["length"],
            columns["vx"],
            columns["vy"],
            strict=True,
        )
    ]
    _write(folder / "00_recordingMeta.csv", ["recordingId", "locationId", "frameRate"], [(0, 1, hz)])
    _write(
        folder / "00_tracksMeta.csv",
        ["recordingId", "trackId", "width", "length", "class"],
        [(0, k, 1.8, 4.6, klass if isinstance(klass, str) else klass[k]) for k in range(len(ids))],
    )
    return _write(folder / "00_tracks.csv", header, rows)


def test_an_ind_recording_reads_with_its_meta_files_heading_in_degrees_and_tags_as_the_10_hz_scene(tmp_path, tagger):
    scene = scenes.crossing(1.0)
    path = write_ind(resampled(scene, 25), tmp_path, klass="truck_bus")
    tracks = load_tracks(path)
    assert tracks.ids == (0, 1) and tracks.frame_interval_ms == 40
    assert tracks.is_vehicle.tolist() == [True, True]  # inD's truck_bus is a vehicle
    np.testing.assert_allclose(tracks.psi_rad[0], scene["psi_rad"][0], atol=1e-9)  # degrees became radians
    assert not any("heading" in w for w in tracks.warnings)
    results, ten = tagger.tag(tracks), tagger.tag(scene)
    assert results[0].interacting and abs(results[0].p_interacting - ten[0].p_interacting) < 0.01
    assert (
        abs(results[0].window.start_timestamp_ms + 100 - ten[0].window.start_timestamp_ms) <= 100
    )  # inD frame 0 at 0 ms


def test_a_highd_recording_uses_its_box_corner_and_box_extent_as_length_and_width(tmp_path):
    scene = scenes.following()
    header = ["frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity", "laneId"]
    rows = [
        (f, int(t), x - 2.3, y - 0.9, 4.6, 1.8, vx, vy, 2)
        for t, f, x, y, vx, vy in zip(
            scene["track_id"].tolist(),
            scene["frame_id"].tolist(),
            scene["x"],
            scene["y"],
            scene["vx"],
            scene["vy"],
            strict=True,
        )
    ]
    path = _write(tmp_path / "01_tracks.csv", header, rows)
    _write(tmp_path / "01_recordingMeta.csv", ["id", "frameRate"], [(1, 10)])
    _write(
        tmp_path / "01_tracksMeta.csv",
        ["id", "width", "height", "class"],
        [(1, 4.6, 1.8, "Car"), (2, 4.6, 1.8, "Truck")],
    )
    tracks = load_tracks(path)
    np.testing.assert_allclose(tracks.x, scene["x"], atol=1e-9)  # centre = corner + half the box
    assert float(tracks.length[0]) == 4.6 and float(tracks.width[0]) == 1.8
    assert tracks.is_vehicle.tolist() == [True, True]  # "Car", "Truck": any case
    assert tracks.frame_interval_ms == 100 and tracks.warnings == ()


def test_a_levelx_meta_file_is_refused_naming_the_tracks_file(tmp_path):
    path = _write(tmp_path / "07_tracksMeta.csv", ["trackId", "class"], [(0, "car")])
    with pytest.raises(ValueError, match=r"a levelXdata meta file; give the 07_tracks\.csv beside it"):
        load_tracks(path)


def test_an_ind_pedestrian_of_size_zero_is_read_without_a_size_and_the_cars_still_pair(tmp_path, tagger):
    scene = resampled(scenes.crossing(1.0), 25)
    walker = {k: v[scene["track_id"] == scene["track_id"][0]].copy() for k, v in scene.items()}
    walker["track_id"][:], walker["y"] = "9", walker["y"] + 30.0
    walker["width"][:], walker["length"][:] = 0.0, 0.0  # what inD gives pedestrians and bicycles
    both = {k: np.concatenate([scene[k], walker[k]]) for k in scene}
    tracks = load_tracks(write_ind(both, tmp_path, klass=["car", "car", "pedestrian"]))
    assert tracks.is_vehicle.tolist() == [True, True, False]
    walking = tracks.track_of_row == 2
    assert np.isnan(tracks.width[walking]).all() and (tracks.width[~walking] > 0).all()
    assert [(p.track_id_1, p.track_id_2) for p in tagger.tag(tracks)] == [(0, 1)]


def test_a_levelx_frame_rate_that_is_no_whole_number_of_ms_reads_over_a_long_recording(tmp_path):
    hz, rows, header = 29.97, [], ["trackId", "frame", "xCenter", "yCenter", "heading", "width", "length"]
    for k in range(60):  # a 3 s car every 2 s for two minutes: an interval estimated track by track drifts 2 ms
        start = int(k * 2 * hz)
        rows += [(k, start + f, 10.0 * f / hz, -50.0 - 4 * (k % 5), 0.0, 1.8, 4.6, 10.0, 0.0) for f in range(90)]
    path = _write(tmp_path / "00_tracks.csv", [*header, "xVelocity", "yVelocity"], rows)
    _write(tmp_path / "00_recordingMeta.csv", ["recordingId", "frameRate"], [(0, hz)])
    _write(tmp_path / "00_tracksMeta.csv", ["trackId", "class"], [(k, "car") for k in range(60)])
    assert load_tracks(path).frame_interval_ms == pytest.approx(1000 / hz, abs=1e-9)  # the meta file's


@pytest.mark.parametrize(
    ("meta", "content", "message"),
    [
        ("recordingMeta", "recordingId,frameRate\n0,inf\n", "00_recordingMeta.csv: frameRate inf is not a positive"),
        ("tracksMeta", "trackId,class\n0,car\n1\n", "00_tracksMeta.csv: rows need trackId and class"),
        ("recordingMeta", b"\xff\xfe\x00bad", "00_recordingMeta.csv: not a readable meta file"),
    ],
)
def test_a_broken_levelx_meta_file_is_one_error_naming_it(tmp_path, meta, content, message):
    path = write_ind(resampled(scenes.crossing(1.0), 25), tmp_path)
    target = tmp_path / f"00_{meta}.csv"
    target.write_bytes(content) if isinstance(content, bytes) else target.write_text(content)
    with pytest.raises(TrackFileError, match=message):
        load_tracks(path)


def test_a_track_missing_from_the_tracks_meta_file_is_warned_about(tmp_path):
    path = write_ind(resampled(scenes.crossing(1.0), 25), tmp_path)
    (tmp_path / "00_tracksMeta.csv").write_text("recordingId,trackId,width,length,class\n0,0,1.8,4.6,car\n")
    with pytest.warns(UserWarning, match="1 tracks are not in 00_tracksMeta.csv"):
        tracks = load_tracks(path)
    assert tracks.warnings[0] == f"{path}: 1 tracks are not in 00_tracksMeta.csv (1): type unknown, not paired"


def test_a_gzipped_levelx_recording_finds_its_gzipped_meta_files_and_folder_mode_skips_them(tmp_path, tagger):
    import gzip

    from idenet_infer.dataset_tagging import tag_dataset

    folder = tmp_path / "ind"
    folder.mkdir()
    write_ind(resampled(scenes.crossing(1.0), 25), folder)
    for name in ("00_tracks.csv", "00_recordingMeta.csv", "00_tracksMeta.csv"):
        (folder / f"{name}.gz").write_bytes(gzip.compress((folder / name).read_bytes()))
        (folder / name).unlink()
    assert load_tracks(folder / "00_tracks.csv.gz").ids == (0, 1)
    report = tag_dataset(folder, tmp_path / "events.csv", model=tagger.path)
    assert (len(report.done), len(report.failed)) == (1, 0)  # the tracks, not their meta files


def write_cases(path: Path) -> Path:
    """Two 4 s cases of the crossing scene (frames 1-40 each) and a pedestrian with empty psi/length/width."""
    scene = scenes.crossing(1.0)
    header = [
        "case_id",
        "track_id",
        "frame_id",
        "timestamp_ms",
        "agent_type",
        "x",
        "y",
        "vx",
        "vy",
        "psi_rad",
        "length",
        "width",
    ]
    rows = []
    for case, start in ((1.0, 40), (2.0, 60)):
        for t in ("1", "2"):
            sel = np.flatnonzero(scene["track_id"] == t)[start : start + 40]
            for k, i in enumerate(sel, start=1):
                rows.append((case, t, k, 100 * k, "car", *(scene[c][i] for c in SIZE_COLUMNS)))
        rows += [
            (case, "P1", k, 100 * k, "pedestrian/bicycle", 30.0, 0.1 * k, 0.0, 1.0, "", "", "") for k in range(1, 41)
        ]
    return _write(path, header, rows)


def test_a_case_file_tags_each_case_on_its_own_with_a_case_id_column(tmp_path, tagger):
    cases = load_tracks(write_cases(tmp_path / "GL_val.csv"))
    assert isinstance(cases, Cases) and cases.case_ids == (1, 2)
    assert [t.ids for t in cases.tracks] == [("1", "2", "P1"), ("1", "2", "P1")]
    assert np.isnan(cases.tracks[0].width[-40:]).all()  # the pedestrian's empty cells
    results = tagger.tag(cases)
    assert [(p.case_id, p.track_id_1, p.track_id_2) for p in results] == [(1, "1", "2"), (2, "1", "2")]
    assert results.event_columns[0] == "case_id" and results.to_rows()[1]["case_id"] == 2
    assert all(p.frames[0] == 1 and len(p.frames) == 40 for p in results)
    assert results.frame_columns[0] == "case_id" and len(results.frame_table()["case_id"]) == 80


@pytest.mark.skipif(not AV2_SCENARIO.is_file(), reason=f"Argoverse 2 scenario not found at {AV2}")
def test_an_argoverse2_scenario_reads_at_10_hz_and_tags_its_vehicles(tagger):
    pytest.importorskip("pyarrow")
    tracks = load_tracks(AV2_SCENARIO)
    assert (len(tracks.ids), len(tracks)) == (58, 2434)
    assert tracks.frame_interval_ms == 100 and int(tracks.frame_id.max()) == 109
    assert set(tracks.agent_type.tolist()) == {"vehicle", "pedestrian", "static", "riderless_bicycle", "background"}
    assert int(tracks.is_vehicle.sum()) == 32
    results = tagger.tag(tracks)
    # the TTC rule (no map) calls none of the 339 pairs positive; the shipped model calls three of them
    # interacting (p 0.53, 0.52 and 0.48 at its threshold 0.39; the previous one two, at 0.44), where the
    # model before labels v2 called 27
    assert len(results) == 339 and len(results.interacting) <= 3
    first = results[0]
    assert first.timestamps_ms[0] == 100 * first.frames[0]


@pytest.mark.realdata
def test_an_ind_style_25_hz_file_made_from_ft_000_gives_the_10_hz_decisions(data_root, tmp_path, tagger):
    source = load_tracks(data_root / "recorded_trackfiles" / "DR_USA_Roundabout_FT" / "vehicle_tracks_000.csv.gz")
    columns = {k: getattr(source, k) for k in ("track_id", "frame_id", "timestamp_ms", "agent_type", *SIZE_COLUMNS)}
    ten = {(p.track_id_1, p.track_id_2): p.interacting for p in tagger.tag(source)}
    twentyfive = tagger.tag(load_tracks(write_ind(resampled(columns, 25), tmp_path)))
    number = dict(enumerate(dict.fromkeys(columns["track_id"].tolist())))
    got = {(number[p.track_id_1], number[p.track_id_2]): p.interacting for p in twentyfive}
    shared = got.keys() & ten.keys()
    agree = np.mean([got[k] == ten[k] for k in shared])
    assert len(shared) >= 0.98 * len(ten) and agree >= 0.99


def test_numpy_structured_arrays_read_like_the_mapping(tagger):
    scene = scenes.crossing(1.0)
    dtype = [(k, "U8" if scene[k].dtype.kind == "U" else scene[k].dtype) for k in scene]
    table = np.empty(len(scene["x"]), dtype=dtype)
    for k in scene:
        table[k] = scene[k]
    assert tagger.tag(table)[0].p_interacting == tagger.tag(scene)[0].p_interacting


@pytest.mark.parametrize("library", ["pandas", "polars", "pyarrow"])
def test_dataframes_tag_directly_and_integer_ids_stay_integers(library, tagger):
    lib = pytest.importorskip(library)
    scene = dict(scenes.crossing(1.0))
    scene["track_id"] = scene["track_id"].astype(np.int64) + 44  # ids 45 and 46
    frame = {
        "pandas": lambda d: lib.DataFrame(d),
        "polars": lambda d: lib.DataFrame(d),
        "pyarrow": lambda d: lib.table(d),
    }
    results = tagger.tag(
        frame[library]({k: list(v) if v.dtype.kind == "U" else v for k, v in scene.items()}), pairs=[(45, 46)]
    )
    pair = results[0]
    assert (pair.track_id_1, pair.track_id_2) == (45, 46) and type(pair.track_id_1) is int
    assert pair.p_interacting == tagger.tag(scene)[0].p_interacting


def test_float_ids_of_a_dataframe_come_back_as_integers_and_text_ids_name_them():
    scene = dict(scenes.crossing(1.0))
    scene["track_id"] = scene["track_id"].astype(float)  # what pandas makes of an int column with gaps
    tracks = tracks_from_columns(scene)
    assert tracks.ids == (1, 2) and type(tracks.ids[0]) is int


def write_av2(folder: Path, **change) -> Path:
    """The crossing scene as an Argoverse 2 scenario file, with ``change`` replacing whole columns."""
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    scene = scenes.crossing(1.0)
    columns = {
        "track_id": scene["track_id"].astype(str).tolist(),
        "object_type": ["vehicle"] * len(scene["x"]),
        "timestep": (scene["frame_id"] - scene["frame_id"].min()).tolist(),
        "position_x": scene["x"].tolist(),
        "position_y": scene["y"].tolist(),
        "heading": scene["psi_rad"].tolist(),
        "velocity_x": scene["vx"].tolist(),
        "velocity_y": scene["vy"].tolist(),
    }
    columns.update(change)
    path = folder / "scenario_test.parquet"
    pq.write_table(pa.table(columns), path)
    return path


@pytest.mark.parametrize(
    ("column", "bad", "message"),
    [
        ("timestep", None, "row 0, column timestep: empty"),
        ("timestep", "x", "row 0, column timestep: 'x' is not a whole number"),
        ("timestep", 0.7, "row 0, column timestep: '0.7' is not a whole number"),
        ("track_id", None, "row 0, column track_id: empty"),
    ],
)
def test_an_argoverse2_file_with_a_bad_timestep_or_track_id_names_it(tmp_path, column, bad, message):
    good = load_tracks(write_av2(tmp_path))
    assert len(good.ids) == 2 and good.frame_interval_ms == 100
    scene = scenes.crossing(1.0)
    values = scene["track_id"].tolist() if column == "track_id" else (scene["frame_id"] - 1).tolist()
    values = [str(v) for v in values] if isinstance(bad, str) else values
    values[0] = bad
    with pytest.raises(TrackFileError, match=re.escape(message)):
        load_tracks(write_av2(tmp_path, **{column: values}))


def test_an_argoverse2_file_over_the_size_limit_is_refused_before_reading(tmp_path, monkeypatch):
    import idenet_infer.track_csv as track_csv

    path = write_av2(tmp_path)
    monkeypatch.setattr(track_csv, "MAX_FILE_BYTES", path.stat().st_size - 1)
    import pyarrow.parquet as pq

    monkeypatch.setattr(pq, "read_table", lambda *a, **k: pytest.fail("read past the size limit"))
    with pytest.raises(TrackFileError, match=r"larger than the 0 MiB a track file may hold \(MAX_FILE_BYTES\)"):
        load_tracks(path)


def test_an_error_in_a_case_file_names_the_files_own_line(tmp_path):
    path = write_cases(tmp_path / "cases.csv")
    lines = path.read_text().splitlines()
    bad = next(k for k, line in enumerate(lines) if line.startswith("2.0,2,10,"))  # case 2, track 2, frame 10
    cells = lines[bad].split(",")
    cells[5] = "1e9"  # x
    lines[bad] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(TrackFileError, match=rf"case 2: row {bad + 1}, column x \(track 2\)"):
        load_tracks(path)
