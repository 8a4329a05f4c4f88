"""``idenet-tag FOLDER --out TABLE``: a folder of recordings gives what tagging each file alone gives.

In-process with typer's runner (one worker: no process start-up), plus one real process with two worker
processes. Rows are compared as the text of the table against the SDK's rows for each file alone, so the
folder mode can neither drop, add nor alter a pair.
"""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from idenet_cli.tag import app
from typer.testing import CliRunner

from idenet_infer import EVENT_COLUMNS, Tagger
from idenet_infer.dataset_tagging import DATASET_COLUMNS
from idenet_infer.tables import format_cell
from tests import scenes
from tests.dataset_helpers import combine
from tests.test_cli_tag import assert_one_line_error

REPO = Path(__file__).resolve().parents[1]
runner = CliRunner()
#: scenario/recording -> scene: near, far and pruned pairs, in two scenario folders.
RECORDINGS = {
    ("SCN_A", "vehicle_tracks_000"): lambda: scenes.crossing(1.0),
    ("SCN_A", "vehicle_tracks_001"): lambda: combine(scenes.following(), scenes.far_apart()),
    ("SCN_B", "vehicle_tracks_000"): lambda: scenes.stop_and_pass(),
}


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("data")
    for (scenario, name), scene in RECORDINGS.items():
        (root / scenario).mkdir(exist_ok=True)
        scenes.write_csv(scene(), root / scenario / f"{name}.csv")
    return root


@pytest.fixture(scope="module")
def alone(folder: Path) -> list[dict]:
    """Each file tagged alone with the shipped model, as the folder table's text would hold it."""
    tagger = Tagger()
    rows = []
    for scenario, name in RECORDINGS:
        for row in tagger.tag(folder / scenario / f"{name}.csv").to_rows():
            text = {c: format_cell(row[c]) for c in EVENT_COLUMNS}  # the one cell format of every table
            rows.append({"scenario": scenario, "recording": name, **text})
    return rows


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames or ()) == DATASET_COLUMNS
        return list(reader)


def key(row: dict) -> tuple[str, ...]:
    return row["scenario"], row["recording"], row["track_id_1"], row["track_id_2"]


def test_folder_gives_the_rows_of_each_file_alone_with_scenario_and_recording(
    folder: Path, alone: list[dict], tmp_path: Path
) -> None:
    out = tmp_path / "events.csv"
    result = invoke(folder, "--out", out)
    assert result.exit_code == 0, result.stderr
    assert sorted(read_csv(out), key=key) == sorted(alone, key=key)
    assert "3 recordings tagged, 0 skipped" in result.stderr and "0 failed" in result.stderr
    assert f"wrote {out} ({len(alone)} rows)" in result.stderr

    again = invoke(folder, "--out", out)  # resumes: everything is already in the parts
    assert again.exit_code == 0, again.stderr
    assert "0 recordings tagged, 3 skipped" in again.stderr
    assert sorted(read_csv(out), key=key) == sorted(alone, key=key)


def test_a_corrupt_recording_is_reported_and_the_others_are_tagged(
    folder: Path, alone: list[dict], tmp_path: Path
) -> None:
    data = tmp_path / "data"
    shutil.copytree(folder, data)
    (data / "SCN_A" / "vehicle_tracks_002.csv").write_text("hello,world\n1,2\n")
    out = tmp_path / "events.csv"
    result = invoke(data, "--out", out)
    assert result.exit_code == 1
    assert "failed SCN_A/vehicle_tracks_002:" in result.stderr and "missing column" in result.stderr
    assert_one_line_error(result, "1 of 4 recordings failed")
    assert sorted(read_csv(out), key=key) == sorted(alone, key=key)


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        ([], "tagging a folder needs --out"),
        (["--out", "{tmp}/events.txt"], "must end in .csv or .json or .parquet"),
        (["--out", "{tmp}/e.csv", "--frames", "{tmp}/frames.csv"], "--frames: single-file options"),
        (["--out", "{tmp}/e.csv", "--pairs", "1-2", "--plot", "{tmp}/p"], "--pairs, --plot: single-file options"),
        (["--out", "{tmp}/e.csv", "--workers", "0"], "--workers must be at least 1"),
    ],
)
def test_folder_refuses_single_file_options(args: list[str], fragment: str, folder: Path, tmp_path: Path) -> None:
    result = invoke(folder, *(a.format(tmp=tmp_path) for a in args))
    assert result.exit_code == 1
    assert_one_line_error(result, fragment)
    assert not list(tmp_path.iterdir())  # refused before any work: no table, no parts


@pytest.mark.parametrize("args", [["--workers", "2"], ["--ray", "local"]])
def test_a_single_file_refuses_folder_options(args: list[str], folder: Path) -> None:
    result = invoke(folder / "SCN_B" / "vehicle_tracks_000.csv", *args)
    assert_one_line_error(result, "--workers and --ray tag a folder")


def test_real_process_with_two_workers_writes_the_same_table(folder: Path, alone: list[dict], tmp_path: Path) -> None:
    out = tmp_path / "events.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "idenet_cli.tag", str(folder), "--out", str(out), "--workers", "2"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert sorted(read_csv(out), key=key) == sorted(alone, key=key)
    assert proc.stdout == "" and "Traceback" not in proc.stderr


def with_gap(scene: dict) -> dict:
    """``scene`` with frames 20-24 of its first track removed: the reader warns and splits that track."""
    first = scene["track_id"] == scene["track_id"][0]
    frames = scene["frame_id"] - scene["frame_id"][first].min()
    keep = ~(first & (frames >= 20) & (frames < 25))
    return {k: np.asarray(v)[keep] for k, v in scene.items()}


def test_folder_mode_prints_the_readers_warnings_as_warning_lines_also_when_resuming(tmp_path: Path) -> None:
    root = tmp_path / "data"
    (root / "S").mkdir(parents=True)
    scenes.write_csv(with_gap(scenes.crossing(1.0)), root / "S" / "vehicle_tracks_000.csv")
    out = tmp_path / "events.csv"
    for run in ("first", "resumed"):
        result = invoke(root, "--out", out)
        assert result.exit_code == 0, (run, result.output)
        warning = [line for line in result.stderr.splitlines() if "gaps" in line]
        assert warning == [
            f"warning: {root / 'S' / 'vehicle_tracks_000.csv'}: 1 gaps in the tracks' frames; each gap "
            "starts a new track (<id>#k)"
        ], (run, result.stderr)
        assert "TrackWarning" not in result.stderr and "readers.py" not in result.stderr


def test_upper_case_suffixes_are_track_files_in_a_folder_as_alone(folder: Path, tmp_path: Path) -> None:
    root = tmp_path / "upper"
    root.mkdir()
    shutil.copy(folder / "SCN_A" / "vehicle_tracks_000.csv", root / "vehicle_tracks_000.CSV")
    result = invoke(root, "--out", tmp_path / "events.csv")
    assert result.exit_code == 0, result.output
    rows = read_csv(tmp_path / "events.csv")
    assert {r["recording"] for r in rows} == {"vehicle_tracks_000"} and len(rows) == 1


def test_part_keys_are_one_to_one_and_keep_the_datasets_own_names() -> None:
    from idenet_infer.recordings import Recording

    key = lambda scenario, name: Recording(scenario, name, Path(".")).key  # noqa: E731
    assert key("DR_USA_Roundabout_FT", "vehicle_tracks_000") == "DR_USA_Roundabout_FT__vehicle_tracks_000"
    assert key("S/T", "vehicle_tracks_000") == "S__T__vehicle_tracks_000"  # as parts written before
    clashing = [("a/b", "v"), ("a__b", "v"), ("x_", "y"), ("x", "_y"), ("S/a_", "n"), ("S/a", "_n"), ("p%5F", "q")]
    assert len({key(*k) for k in clashing}) == len(clashing)


def test_a_nested_folder_and_a_folder_named_with_its_separator_are_two_recordings(folder: Path, tmp_path: Path) -> None:
    root = tmp_path / "nested"
    for sub in ("a/b", "a__b"):
        (root / sub).mkdir(parents=True)
        shutil.copy(folder / "SCN_A" / "vehicle_tracks_000.csv", root / sub / "vehicle_tracks_000.csv")
    result = invoke(root, "--out", tmp_path / "events.csv")
    assert result.exit_code == 0, result.output
    assert sorted(r["scenario"] for r in read_csv(tmp_path / "events.csv")) == ["a/b", "a__b"]


def test_upper_case_levelx_files_are_one_recording_read_with_their_meta_files(tmp_path: Path) -> None:
    from tests.test_readers import write_ind

    (tmp_path / "made").mkdir()
    source = write_ind(scenes.crossing(1.0), tmp_path / "made")
    root = tmp_path / "levelx"
    root.mkdir()
    for path in source.parent.iterdir():
        shutil.copy(path, root / path.name.replace(".csv", ".CSV"))
    result = invoke(root, "--out", tmp_path / "events.csv")
    assert result.exit_code == 0, result.output
    assert {r["recording"] for r in read_csv(tmp_path / "events.csv")} == {"00_tracks"}
