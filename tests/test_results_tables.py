"""Results as tables: numpy columns equal to the row dicts, pandas and pyarrow frames, a short repr."""

from __future__ import annotations

import numpy as np
import pytest

from idenet_infer import Tagger
from tests import scenes
from tests.dataset_helpers import combine


@pytest.fixture(scope="module")
def results():
    return Tagger().tag(combine(scenes.crossing(1.0), scenes.far_apart()))


def test_the_columnar_frames_table_holds_the_frame_rows(results):
    table, rows = results.frame_table(), results.frame_rows()
    assert list(table) == list(results.frame_columns) and len(table["frame_id"]) == len(rows) == 831
    assert table["frame_id"].tolist() == [r["frame_id"] for r in rows]
    assert table["type"].tolist() == [r["type"] for r in rows]
    np.testing.assert_allclose(np.round(table["p_when"].astype(np.float64), 4), [r["p_when"] for r in rows])


def test_to_pandas_and_to_arrow_give_the_events_and_frames_tables(results):
    pd = pytest.importorskip("pandas")
    pa = pytest.importorskip("pyarrow")
    events = results.to_pandas()
    assert isinstance(events, pd.DataFrame) and list(events.columns) == list(results.event_columns)
    assert events["interacting"].tolist() == [r["interacting"] for r in results.to_rows()]
    frames = results.to_arrow(frames=True)
    assert isinstance(frames, pa.Table) and frames.num_rows == 831
    assert frames.column_names == list(results.frame_columns)


def test_to_arrow_writes_integer_ids_beside_a_gap_piece_as_text():
    pytest.importorskip("pyarrow")
    columns = {k: np.asarray(v) for k, v in scenes.crossing(1.0).items()}
    columns["track_id"] = columns["track_id"].astype(np.int64)
    keep = ~((columns["track_id"] == 2) & np.isin(columns["frame_id"], [50, 51]))  # a gap: piece "2#1"
    results = Tagger().tag({k: v[keep] for k, v in columns.items()}, [(1, 2), (1, "2#1")])
    assert [p.track_id_2 for p in results] == [2, "2#1"]
    for frames in (False, True):
        table = results.to_arrow(frames=frames)
        assert str(table.schema.field("track_id_2").type) == "string"
        assert set(table.column("track_id_2").to_pylist()) == {"2", "2#1"}


def test_the_repr_is_one_short_line(results):
    text = repr(results)
    assert text.startswith("TagResults('<tracks>': ") and "\n" not in text and len(text) < 200
    assert repr(results[0]).startswith("PairResult('01'-'02': interacting p=")
