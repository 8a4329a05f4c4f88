"""A frames table written from pairs (column by column) is byte for byte the table of their frame rows.

``idenet-tag --frames`` hands :func:`idenet_infer.tables.table_writer` the pairs; the writer builds the CSV
lines per column instead of a dict per frame. Both paths go through the one writer, so each check writes
the same table both ways and compares the files.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from idenet_infer import Tagger, TagResults, load_tracks, read_events
from idenet_infer.tables import TableError, _probability_cells, format_cell, write_table
from tests import scenes
from tests.dataset_helpers import combine
from tests.test_readers import write_cases


def _both_ways(tmp_path, results: TagResults, suffix: str = ".csv") -> tuple[bytes, bytes]:
    """The frames table written from the pairs and from ``frame_rows()``."""
    fast, rows = tmp_path / f"fast{suffix}", tmp_path / f"rows{suffix}"
    n = write_table(fast, results.pairs, results.frame_columns)
    assert n == write_table(rows, results.frame_rows(), results.frame_columns) == sum(len(p.frames) for p in results)
    return fast.read_bytes(), rows.read_bytes()


@pytest.fixture(scope="module")
def results() -> TagResults:
    return Tagger().tag(combine(scenes.crossing(1.0), scenes.following(), scenes.far_apart()))


def test_pairs_write_the_csv_of_their_frame_rows_including_pruned_pairs(results, tmp_path) -> None:
    assert any(p.pruned for p in results) and any(p.window is not None for p in results)  # empty and typed cells
    fast, rows = _both_ways(tmp_path, results)
    assert fast == rows
    assert b",,," in fast  # the NaN type probabilities of a pruned pair: empty cells


def test_a_case_file_writes_the_same_case_id_column_both_ways(tmp_path) -> None:
    results = Tagger().tag(load_tracks(write_cases(tmp_path / "cases.csv")))
    assert results.has_cases and results.frame_columns[0] == "case_id"
    fast, rows = _both_ways(tmp_path, results)
    assert fast == rows and fast.startswith(b"case_id,track_id_1,")
    quoted = results.with_case('case "7", left')
    fast, rows = _both_ways(tmp_path, quoted)
    assert fast == rows and fast.splitlines()[1].startswith(b'"case ""7"", left",')


def test_ids_and_types_that_need_quoting_are_quoted_as_the_row_path_quotes_them(results, tmp_path) -> None:
    typed = next(p for p in results if p.window is not None)
    types = tuple(None if t is None else f'{t}, "odd"' for t in typed.types)
    odd = [
        dataclasses.replace(typed, track_id_1='car "7", left', track_id_2="12\n3", types=types),
        dataclasses.replace(typed, track_id_1="a\rb", track_id_2=7),  # a lone \r: unquoted by 3.11's csv
        dataclasses.replace(typed, track_id_1=True, track_id_2=" x "),
    ]
    fast, rows = _both_ways(tmp_path, dataclasses.replace(results, pairs=tuple(odd)))
    assert fast == rows and b'"car ""7"", left","12\n3",' in fast


def test_json_and_parquet_tables_of_pairs_are_their_frame_rows(results, tmp_path) -> None:
    fast, rows = _both_ways(tmp_path, results, ".json")
    assert fast == rows
    pytest.importorskip("pyarrow")
    _both_ways(tmp_path, results, ".parquet")
    assert read_events(tmp_path / "fast.parquet") == read_events(tmp_path / "rows.parquet")


@pytest.mark.parametrize(("column", "value"), [("p_when", np.nan), ("p_when", np.inf), ("p_types", -np.inf)])
def test_a_nan_or_infinity_is_refused_with_the_row_paths_message(results, tmp_path, column, value) -> None:
    pair = results[0]
    array = getattr(pair, column).copy()
    array[(3, 1) if column == "p_types" else 3] = value
    bad = dataclasses.replace(results, pairs=(dataclasses.replace(pair, **{column: array}),))
    messages = []
    for name, rows in (("fast", bad.pairs), ("rows", bad.frame_rows())):
        with pytest.raises(TableError) as err:
            write_table(tmp_path / f"{name}.csv", rows, bad.frame_columns)
        messages.append(str(err.value).split(": ", 1)[1])  # after the file name
        assert not (tmp_path / f"{name}.csv").exists()
    assert messages[0] == messages[1] and messages[0].startswith("not written: column p_")


def test_probability_cells_are_the_cells_of_the_values_rounded_to_four_decimals() -> None:
    rng = np.random.default_rng(0)
    halfway = (np.arange(10_000) + 0.5) / 10_000  # where rounding ties are decided
    odd = [np.nan, -0.0, 0.0, 1.0, -0.25, 1.5, 1e-5, 0.99995, 3e-9, -1e-9]
    values = np.concatenate([rng.random(100_000), halfway, odd]).astype(np.float32)
    rounded = np.round(values.astype(np.float64), 4)
    expected = ["" if math.isnan(v) else format_cell(v) for v in rounded.tolist()]
    assert _probability_cells(rounded) == expected
    assert _probability_cells(rounded[:12].reshape(3, 4)) == [expected[:4], expected[4:8], expected[8:12]]


@pytest.mark.parametrize("suffix", [".csv", ".json", ".parquet"])
def test_a_frames_table_reads_back_as_its_frame_rows_in_every_format(results, tmp_path, suffix) -> None:
    if suffix == ".parquet":
        pytest.importorskip("pyarrow")
    rows = results.frame_rows()
    assert any(r["type"] is None for r in rows) and any(r["type"] is not None for r in rows)
    write_table(tmp_path / f"frames{suffix}", results.pairs, results.frame_columns)
    back = read_events(tmp_path / f"frames{suffix}")
    assert [r["type"] for r in back] == [r["type"] for r in rows]  # None outside the window, also in a CSV
