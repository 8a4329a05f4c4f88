"""The one table format: every mode writes the same cells, and read_events gives back to_rows()."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from idenet_infer import EVENT_COLUMNS, Tagger, read_events, tracks_from_columns, write_events
from idenet_infer.dataset_tagging import tag_dataset
from idenet_infer.tables import TableError, format_cell
from tests import scenes
from tests.dataset_helpers import combine


@pytest.fixture(scope="module")
def rows() -> list[dict]:
    tracks = tracks_from_columns(combine(scenes.crossing(1.0), scenes.following(), scenes.far_apart()))
    rows = Tagger().tag(tracks).to_rows()
    assert any(r["interacting"] for r in rows) and any(r["start_frame"] is None for r in rows)
    return rows


@pytest.mark.parametrize("suffix", [".csv", ".json", ".parquet"])
def test_tag_pairs_rows_written_and_read_back_are_equal(rows, tmp_path, suffix):
    if suffix == ".parquet":
        pytest.importorskip("pyarrow")
    path = tmp_path / f"events{suffix}"
    assert write_events(path, rows) == len(rows) == 15
    assert read_events(path) == rows


@pytest.mark.parametrize("suffix", [".csv", ".json", ".parquet"])
def test_folder_mode_writes_the_cells_of_single_file_mode(rows, tmp_path, suffix):
    if suffix == ".parquet":
        pytest.importorskip("pyarrow")
    folder = tmp_path / "data" / "SCN"
    folder.mkdir(parents=True)
    scenes.write_csv(combine(scenes.crossing(1.0), scenes.following(), scenes.far_apart()), folder / "rec.csv")
    out = tmp_path / f"events{suffix}"
    report = tag_dataset(tmp_path / "data", out)
    assert report.ok and report.rows == 15
    table = read_events(out)
    assert [{c: r[c] for c in EVENT_COLUMNS} for r in table] == rows
    assert {(r["scenario"], r["recording"]) for r in table} == {("SCN", "rec")}


def test_csv_cells_are_lowercase_booleans_shortest_floats_and_empty_for_none(rows, tmp_path):
    path = tmp_path / "events.csv"
    write_events(path, rows)
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(EVENT_COLUMNS)
    interacting = next(r for r in rows if r["interacting"])
    assert format_cell(True) == "true" and format_cell(None) == "" and format_cell(0.9731) == "0.9731"
    first = lines[1 + rows.index(interacting)].split(",")
    assert first[2] == "true" and first[3] == repr(interacting["p_interacting"])


def test_a_nan_is_refused_and_the_json_written_is_always_valid(rows, tmp_path):
    path = tmp_path / "events.json"
    write_events(path, rows)
    before = path.read_text()
    bad = [dict(rows[0], p_interacting=float("nan"))]
    with pytest.raises(TableError, match=r"not written: column p_interacting of pair .* is nan"):
        write_events(path, bad)
    assert path.read_text() == before and json.loads(before) == rows  # old file kept, still valid JSON
    assert sorted(p.name for p in tmp_path.iterdir()) == ["events.json"]  # no temp file left


def test_a_table_cut_mid_row_is_an_error_naming_the_file(rows, tmp_path):
    path = tmp_path / "part.csv"
    write_events(path, rows)
    text = path.read_text()
    path.write_text(text[: len(text) - 7])  # a kill or a full disk mid-row
    with pytest.raises(TableError, match=f"{path}: cut mid-row"):
        read_events(path)
    path.write_text(text.replace("true", "maybe", 1))
    with pytest.raises(TableError, match=rf"{path}: row \d+: 'maybe' is not true or false"):
        read_events(path)


def test_tables_written_by_idenet_before_the_one_format_still_read(tmp_path):
    old = tmp_path / "old.csv"
    old.write_text(",".join(EVENT_COLUMNS) + "\n1,2,True,0.75,3,9,300,900,yielding\n")
    assert read_events(old)[0]["interacting"] is True and read_events(old)[0]["end_frame"] == 9


def test_a_single_file_table_round_trips_through_the_command(tmp_path):
    from idenet_cli.tag import app
    from typer.testing import CliRunner

    rec = scenes.write_csv(combine(scenes.crossing(1.0), scenes.following()), tmp_path / "rec.csv")
    for suffix in (".csv", ".json"):
        out = tmp_path / f"events{suffix}"
        result = CliRunner().invoke(app, [str(rec), "--out", str(out)])
        assert result.exit_code == 0, result.output
        assert read_events(out) == Tagger(threads=1).tag(rec).to_rows()


def test_parquet_rows_of_a_single_file_equal_the_csv_rows(rows, tmp_path: Path):
    pytest.importorskip("pyarrow")
    write_events(tmp_path / "e.parquet", rows)
    write_events(tmp_path / "e.csv", rows)
    assert read_events(tmp_path / "e.parquet") == read_events(tmp_path / "e.csv")


def test_integer_ids_of_a_table_input_are_written_as_text_in_every_format(rows, tmp_path):
    typed = [dict(r, track_id_1=int(r["track_id_1"]), track_id_2=int(r["track_id_2"])) for r in rows]
    for suffix in (".csv", ".parquet"):
        if suffix == ".parquet" and importlib.util.find_spec("pyarrow") is None:
            continue
        write_events(tmp_path / f"e{suffix}", typed)
        back = read_events(tmp_path / f"e{suffix}")
        assert [(r["track_id_1"], r["track_id_2"]) for r in back] == [
            (str(r["track_id_1"]), str(r["track_id_2"])) for r in typed
        ]
    write_events(tmp_path / "e.json", typed)
    assert read_events(tmp_path / "e.json") == typed  # JSON keeps the numbers


@pytest.mark.parametrize("suffix", [".csv", ".json", ".parquet"])
def test_numpy_scalars_in_rows_are_written_as_the_numbers_they_hold(rows, tmp_path, suffix):
    if suffix == ".parquet":
        pytest.importorskip("pyarrow")
    import numpy as np

    typed = [
        dict(r, interacting=np.bool_(r["interacting"]), p_interacting=np.float64(r["p_interacting"])) for r in rows
    ]
    write_events(tmp_path / f"e{suffix}", typed)
    assert read_events(tmp_path / f"e{suffix}") == rows
    if suffix == ".csv":  # not the repr numpy 2 gives: np.float64(0.5)
        assert "np." not in (tmp_path / "e.csv").read_text()


def test_a_case_files_rows_keep_their_case_id_by_default(tmp_path):
    scene = scenes.crossing(1.0)
    cases = [dict(r, case_id=c) for c in (1, 2) for r in Tagger().tag(tracks_from_columns(scene)).to_rows()]
    for suffix in (".csv", ".json"):
        write_events(tmp_path / f"cases{suffix}", cases)
        back = read_events(tmp_path / f"cases{suffix}")
        assert [r["case_id"] for r in back] == [str(c) if suffix == ".csv" else c for c in (1, 2)]
    write_events(tmp_path / "plain.csv", cases, EVENT_COLUMNS)  # the columns asked for, and only those
    assert "case_id" not in read_events(tmp_path / "plain.csv")[0]
    assert write_events(tmp_path / "none.csv", []) == 0
    assert (tmp_path / "none.csv").read_text().strip() == ",".join(EVENT_COLUMNS)


def test_a_row_without_a_column_or_not_a_dict_is_a_table_error_and_nothing_is_written(rows, tmp_path):
    short = [rows[0], {k: v for k, v in rows[1].items() if k != "pattern"}]
    with pytest.raises(TableError, match=r"e\.csv: not written: a row of pair .* has no column pattern"):
        write_events(tmp_path / "e.csv", short)
    with pytest.raises(TableError, match=r"e\.json: not written: a row is a tuple, not a dict"):
        write_events(tmp_path / "e.json", [rows[0], tuple(rows[1].values())])
    assert list(tmp_path.iterdir()) == []


def test_read_events_refuses_another_suffix_and_says_a_missing_table_is_missing(rows, tmp_path):
    write_events(tmp_path / "e.csv", rows)
    (tmp_path / "e.txt").write_text((tmp_path / "e.csv").read_text())
    with pytest.raises(TableError, match=r"e\.txt: a table ends in \.csv, \.json, \.parquet"):
        read_events(tmp_path / "e.txt")
    for name in ("missing.csv", "missing.parquet"):
        with pytest.raises(FileNotFoundError, match=f"{name}: no such table"):
            read_events(tmp_path / name)
