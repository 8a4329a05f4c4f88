"""Folder mode: parallel tagging of a dataset equals tagging each file alone, resumes, and survives bad files."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import idenet_infer
from idenet_infer.dataset_tagging import DATASET_COLUMNS, DatasetError, read_events, tag_dataset
from idenet_infer.recordings import discover_recordings
from idenet_infer.tables import write_events, write_table
from idenet_infer.tagger import Tagger
from tests import scenes
from tests.dataset_helpers import LAYOUT, by_pair, tagged_alone, untrained_model, write_dataset

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return untrained_model(tmp_path_factory.mktemp("model") / "idenet.onnx")


@pytest.fixture
def dataset(tmp_path: Path) -> tuple[Path, list[Path]]:
    root = tmp_path / "interaction"
    return root, write_dataset(root)


@pytest.mark.parametrize(("workers", "suffix"), [(1, ".csv"), (2, ".parquet")])
def test_folder_mode_gives_exactly_the_rows_of_tagging_each_file_alone(model, dataset, tmp_path, workers, suffix):
    root, files = dataset
    out = tmp_path / f"events{suffix}"
    report = tag_dataset(root, out, workers=workers, model=model)

    expected = tagged_alone(model, files)
    assert len(expected) == 5 * 15  # 5 recordings of 6 tracks: 15 co-present pairs each
    assert report.ok and report.rows == 75 and len(report.done) == 5 and not report.skipped
    table = read_events(out)
    assert list(table[0]) == list(DATASET_COLUMNS)
    assert by_pair(table) == by_pair(expected)
    assert table == by_pair(table)  # written in dataset order: scenario, recording, then the SDK's pair order


def test_progress_counts_every_recording_and_pair_once(model, dataset, tmp_path):
    root, _ = dataset
    updates = []
    tag_dataset(root, tmp_path / "events.csv", workers=2, model=model, progress=updates.append)
    assert [u.finished for u in updates] == [1, 2, 3, 4, 5]
    assert [u.total for u in updates] == [5] * 5
    assert updates[-1].pairs == 75
    assert {u.status for u in updates} == {"done"}


def test_rerun_skips_recordings_already_done(model, dataset, tmp_path):
    root, _ = dataset
    out = tmp_path / "events.csv"
    first = tag_dataset(root, out, model=model)
    again = tag_dataset(root, out, model=model)
    assert len(first.done) == 5 and len(again.skipped) == 5 and not again.done
    assert again.rows == 75


KILLED_RUN = """
import os, signal, sys
from idenet_infer.dataset_tagging import tag_dataset

def die_after_two(update):
    if update.finished == 2:
        os.kill(os.getpid(), signal.SIGKILL)

tag_dataset(sys.argv[1], sys.argv[2], model=sys.argv[3], progress=die_after_two)
"""


def test_resume_after_a_killed_run_gives_the_same_table_as_one_clean_run(model, dataset, tmp_path):
    root, _ = dataset
    out = tmp_path / "resumed.parquet"
    killed = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(KILLED_RUN), str(root), str(out), str(model)],
        cwd=REPO,
        capture_output=True,
        env=os.environ | {"PYTHONPATH": str(REPO)},
    )
    assert killed.returncode == -9
    parts = out.with_name(out.name + ".parts")
    assert sorted(p.name for p in parts.glob("*.csv")) == [
        "SCN_Alpha__vehicle_tracks_000.csv",
        "SCN_Alpha__vehicle_tracks_001.csv",
    ]
    assert not out.exists()
    # a part being written when the process died: only its temp file exists, half written
    (parts / "SCN_Alpha__vehicle_tracks_002.csv.tmp").write_text("track_id_1,track_id_2,interac")

    resumed = tag_dataset(root, out, workers=2, model=model)
    assert [r.name for r in resumed.skipped] == ["vehicle_tracks_000", "vehicle_tracks_001"]
    assert len(resumed.done) == 3 and resumed.rows == 75
    clean = tag_dataset(root, tmp_path / "clean.parquet", model=model)
    assert clean.rows == 75
    assert read_events(out) == read_events(tmp_path / "clean.parquet")


def test_a_corrupt_file_is_reported_with_its_reason_and_the_others_are_tagged(model, dataset, tmp_path):
    root, files = dataset
    bad = root / "recorded_trackfiles" / "SCN_Beta" / "vehicle_tracks_009.csv"
    columns = scenes.crossing()
    columns["x"] = columns["x"].astype(object)
    columns["x"][3] = "abc"
    scenes.write_csv(columns, bad)
    out = tmp_path / "events.csv"

    report = tag_dataset(root, out, workers=2, model=model)
    assert not report.ok
    assert [f.recording.path for f in report.failed] == [bad]
    assert f"{bad}: row 5, column x:" in report.failed[0].reason and "abc" in report.failed[0].reason
    assert len(report.done) == 5 and report.rows == 75
    assert by_pair(read_events(out)) == by_pair(tagged_alone(model, files))

    retry = tag_dataset(root, out, model=model)  # a failed recording has no part: the rerun tries it again
    assert len(retry.skipped) == 5 and len(retry.failed) == 1


def test_resuming_with_another_model_setting_is_refused(model, dataset, tmp_path):
    root, _ = dataset
    out = tmp_path / "events.csv"
    tag_dataset(root, out, model=model)
    with pytest.raises(DatasetError, match="another model or settings"):
        tag_dataset(root, out, model=model, min_overlap_s=2.0)


@pytest.mark.parametrize("taken", ["events.csv.parts", "events.csv.parts/manifest.json"])
def test_a_parts_path_taken_by_the_wrong_kind_of_entry_is_refused_naming_it(model, dataset, tmp_path, taken):
    root, _ = dataset
    blocker = tmp_path / taken
    if taken.endswith(".parts"):
        blocker.write_text("not a folder")
    else:
        blocker.mkdir(parents=True)
    with pytest.raises(DatasetError, match=f"{blocker}: is not a (folder|file)"):
        tag_dataset(root, tmp_path / "events.csv", model=model)
    assert not (tmp_path / "events.csv").exists()


def test_any_folder_of_track_files_is_a_dataset_and_tables_inside_it_are_not_recordings(model, tmp_path):
    folder = tmp_path / "my_recordings"
    folder.mkdir()
    scenes.write_csv(scenes.crossing(), folder / "morning.csv")
    scenes.write_csv(scenes.following(), folder / "evening.csv.gz")
    scenes.write_csv(scenes.far_apart(), folder / "pedestrian_tracks_000.csv")
    out = folder / "events.csv"  # inside the dataset: its parts must not be picked up as recordings

    tagger = Tagger(model)  # a single file's --out and --frames tables left beside the recordings
    write_events(folder / "morning.events.csv", tagger.tag(folder / "morning.csv").to_rows())
    results = tagger.tag(folder / "morning.csv")
    write_table(folder / "morning.frames.csv", results.pairs, results.frame_columns)

    first = tag_dataset(folder, out, model=model)
    second = tag_dataset(folder, out, model=model)
    assert [(r.scenario, r.name) for r in first.done] == [("my_recordings", "evening"), ("my_recordings", "morning")]
    assert not first.failed  # the frames table was tried as a recording and failed the run
    assert len(second.skipped) == 2 and not second.done and second.rows == 2
    assert [r["recording"] for r in read_events(out)] == ["evening", "morning"]


def test_discovery_follows_the_official_layout_and_skips_hidden_folders(dataset):
    root, files = dataset
    hidden = root / "recorded_trackfiles" / ".TestScenarioForScripts"
    hidden.mkdir()
    scenes.write_csv(scenes.crossing(), hidden / "vehicle_tracks_000.csv")
    found = discover_recordings(root)
    assert [r.path for r in found] == files
    assert [r.key for r in found][:2] == ["SCN_Alpha__vehicle_tracks_000", "SCN_Alpha__vehicle_tracks_001"]
    assert len(found) == sum(len(v) for v in LAYOUT.values())


def test_parquet_without_pyarrow_is_refused_before_tagging(model, dataset, tmp_path, monkeypatch):
    root, _ = dataset
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    with pytest.raises(DatasetError, match=r"pip install 'idenet\[parquet\]'"):
        tag_dataset(root, tmp_path / "events.parquet", model=model)
    assert not (tmp_path / "events.parquet.parts").exists()


def test_an_empty_folder_is_an_error(model, tmp_path):
    with pytest.raises(DatasetError, match="no track files"):
        tag_dataset(tmp_path, tmp_path / "events.csv", model=model)


def test_ray_mode_without_ray_is_refused_before_tagging(model, dataset, tmp_path, monkeypatch):
    root, _ = dataset
    monkeypatch.setitem(sys.modules, "ray", None)
    monkeypatch.delitem(sys.modules, "idenet_infer.ray", raising=False)
    monkeypatch.delattr(idenet_infer, "ray", raising=False)  # a Ray test before this one imported it
    with pytest.raises(DatasetError, match=r"pip install 'idenet\[ray\]'"):
        tag_dataset(root, tmp_path / "events.csv", model=model, ray_address="local")
    assert not (tmp_path / "events.csv.parts").exists()


def test_the_core_sdk_never_imports_ray_or_pyarrow():
    code = "import sys, idenet_infer.dataset_tagging; print('ray' in sys.modules, 'pyarrow' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["False", "False"]


def test_folder_mode_reads_what_the_readers_read_case_files_levelx_and_argoverse2_names(model, tmp_path):
    from tests.test_readers import resampled, write_cases, write_ind

    root = tmp_path / "mixed"
    (root / "ind").mkdir(parents=True)
    write_ind(resampled(scenes.crossing(1.0), 25), root / "ind")  # 00_tracks.csv and its two meta files
    (root / "cases").mkdir()
    write_cases(root / "cases" / "GL_val.csv")
    (root / "av2" / "0a1e").mkdir(parents=True)
    av2 = root / "av2" / "0a1e" / "scenario_0a1e.parquet"
    av2.write_bytes(b"not parquet")  # discovered by its name; fails as a file, the others are tagged
    (root / "av2" / "0a1e" / "summary.parquet").write_bytes(b"not a scenario")  # not an Argoverse 2 name
    found = [(r.scenario, r.name) for r in discover_recordings(root)]
    assert found == [("av2/0a1e", "scenario_0a1e"), ("cases", "GL_val"), ("ind", "00_tracks")]

    out = tmp_path / "events.csv"
    report = tag_dataset(root, out, model=model)
    assert [f.recording.path for f in report.failed] == [av2]
    assert "not a readable Parquet file" in report.failed[0].reason or "pyarrow" in report.failed[0].reason
    rows = read_events(out)
    assert tuple(rows[0]) == ("scenario", "recording", "case_id", *DATASET_COLUMNS[2:])
    cases = [(r["case_id"], r["track_id_1"], r["track_id_2"]) for r in rows if r["recording"] == "GL_val"]
    assert cases == [("1", "1", "2"), ("2", "1", "2")]  # the case of each pair survives the parts
    assert {r["case_id"] for r in rows if r["recording"] == "00_tracks"} == {""}
    again = tag_dataset(root, out, model=model)  # resumes from the parts, case_id included
    assert {r.name for r in again.skipped} == {"GL_val", "00_tracks"} and read_events(out) == rows


def test_agent_types_reach_every_recording_and_are_part_of_the_settings(model, tmp_path):
    scene = scenes.crossing(1.0)
    scene["agent_type"] = np.full(len(scene["track_id"]), "passenger_car")
    (tmp_path / "data").mkdir()
    scenes.write_csv(scene, tmp_path / "data" / "rec.csv")
    out = tmp_path / "events.csv"
    assert tag_dataset(tmp_path / "data", out, model=model).rows == 0  # not a vehicle class: no pairs
    with pytest.raises(DatasetError, match="another model or settings"):
        tag_dataset(tmp_path / "data", out, model=model, agent_types=["passenger_car"])
    other = tmp_path / "other.csv"
    assert tag_dataset(tmp_path / "data", other, model=model, agent_types=["passenger_car"]).rows == 1
