"""idenet-tag with other datasets: --agent-types, --list, partial --pairs, case files and bad input."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from idenet_cli.tag import app
from typer.testing import CliRunner

from tests import scenes
from tests.test_readers import write_cases

runner = CliRunner()


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def crossing(tmp_path: Path) -> Path:
    return scenes.write_csv(scenes.crossing(1.0), tmp_path / "vehicle_tracks_000.csv")


def test_agent_types_pairs_a_class_the_reader_does_not_know(tmp_path):
    columns = dict(scenes.crossing(1.0), agent_type=np.full(272, "passenger_car"))
    path = scenes.write_csv(columns, tmp_path / "t.csv")
    plain = invoke(path)
    assert plain.exit_code == 0 and "warning: " in plain.stderr and "'passenger_car'" in plain.stderr
    assert "0 pairs" in plain.stdout
    named = invoke(path, "--agent-types", "passenger_car")
    assert named.exit_code == 0 and "1 pairs, 1 interacting" in named.stdout


def test_list_pairs_prints_the_pairs_pairs_can_name_without_tagging(crossing):
    result = invoke(crossing, "--list", "pairs")
    assert result.exit_code == 0
    assert result.stdout.splitlines() == ["track_id_1,track_id_2,first_frame,last_frame,n_frames", "1,2,1,136,136"]
    tracks = invoke(crossing, "--list", "tracks")
    assert tracks.stdout.splitlines()[1] == "1,car,true,1,136,136"  # booleans as every table writes them


def test_pairs_with_bad_ones_tags_the_good_ones_and_names_each_bad_one(crossing, tmp_path):
    out = tmp_path / "e.csv"
    result = invoke(crossing, "--pairs", "1-2,1-99,2-7", "--out", out)
    assert result.exit_code == 0
    assert "skipped pair 1-99: track 99 is not in" in result.stderr
    assert "skipped pair 2-7: track 7 is not in" in result.stderr
    assert len(list(csv.DictReader(out.open()))) == 1


def test_pairs_with_only_bad_ones_is_one_error_line_and_exit_1(crossing):
    result = invoke(crossing, "--pairs", "1-2", "--min-overlap", "20")
    assert result.exit_code == 1
    assert result.stderr.strip().splitlines()[-1] == (
        "error: tracks 1 and 2 share 136 frames, fewer than the 200 of --min-overlap 20 s"
    )


def test_a_case_file_writes_a_case_id_column_in_both_tables(tmp_path):
    out, frames = tmp_path / "e.csv", tmp_path / "f.csv"
    result = invoke(write_cases(tmp_path / "cases.csv"), "--out", out, "--frames", frames)
    assert result.exit_code == 0, result.stderr
    events = list(csv.DictReader(out.open()))
    assert [(e["case_id"], e["track_id_1"], e["track_id_2"]) for e in events] == [("1", "1", "2"), ("2", "1", "2")]
    assert next(csv.reader(frames.open()))[:3] == ["case_id", "track_id_1", "track_id_2"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--list", "everything"], "error: --list must be tracks or pairs, got 'everything'"),
        (["--agent-types", " , "], "error: --agent-types needs agent type names"),
    ],
)
def test_bad_reader_options_are_one_error_line(crossing, args, message):
    result = invoke(crossing, *args)
    assert result.exit_code == 1 and result.stderr.strip().startswith(message)
    assert "Traceback" not in result.output + result.stderr


@pytest.mark.parametrize("extra", [[], ["--out", "events.csv"]])
def test_list_of_a_folder_says_it_takes_one_track_file_whatever_else_is_given(crossing, extra):
    folder = crossing.parent
    result = invoke(folder, "--list", "pairs", *extra)
    assert result.exit_code == 1
    assert result.stderr == f"error: --list prints one track file's tracks or pairs; {folder} is a folder\n"


def test_a_duplicated_column_is_one_error_line_and_exit_1(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("track_id,frame_id,timestamp_ms,x,y,vx,vy,x\n1,1,100,0,0,1,0,0\n")
    result = invoke(path)
    assert result.exit_code == 1
    assert result.stderr.strip() == f"error: {path}: column x appears twice in the header"
