"""``idenet-tag``: outputs, summary, help, and a one-line error (never a traceback) for every bad input.

Most cases run in-process with typer's runner; a few run the real command in a subprocess, where exit
statuses and stderr are exactly what a shell sees.
"""

from __future__ import annotations

import contextlib
import csv
import json
import subprocess
import sys
from pathlib import Path

import idenet_cli.tag
import idenet_cli.tag_output
import numpy as np
import pytest
from idenet_cli._options import parse_pairs
from idenet_cli.tag import app
from typer.testing import CliRunner

from idenet_infer import EVENT_COLUMNS, Tagger
from tests import scenes
from tests.dataset_helpers import combine

REPO = Path(__file__).resolve().parents[1]
runner = CliRunner()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Crossing, following and far-apart scenes in one file: 6 tracks, near and pruned pairs."""
    folder = tmp_path_factory.mktemp("rec")
    return scenes.write_csv(combine(scenes.crossing(1.0), scenes.following(), scenes.far_apart()), folder / "rec.csv")


@pytest.fixture(scope="module")
def type_names() -> tuple[str, ...]:
    return Tagger().type_names


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def assert_one_line_error(result, *fragments: str) -> None:
    """The run failed and stderr ends in exactly one ``error:`` line (progress messages may precede it)."""
    assert result.exit_code != 0
    lines = result.stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("error: ")]
    assert errors == lines[-1:], result.stderr
    for fragment in fragments:
        assert fragment in lines[-1]
    assert "Traceback" not in result.output + result.stderr


def test_events_csv_has_exactly_the_documented_columns_and_one_row_per_pair(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "events.csv"
    result = invoke(recording, "--out", out)
    assert result.exit_code == 0, result.stderr
    assert out.read_text().splitlines()[0] == ",".join(EVENT_COLUMNS)
    rows = read_csv(out)
    assert len(rows) == 15  # 6 tracks, all co-present: C(6, 2)
    for row in rows:
        assert row["interacting"] in ("true", "false") and 0.0 <= float(row["p_interacting"]) <= 1.0
        if row["interacting"] == "false":
            assert row["start_frame"] == row["end_frame"] == row["pattern"] == ""
    assert result.stdout == ""  # with --out, stdout stays clean; messages went to stderr
    assert f"wrote {out}" in result.stderr


def test_events_json_holds_the_same_records(recording: Path, tmp_path: Path) -> None:
    as_csv, as_json = tmp_path / "events.csv", tmp_path / "events.json"
    assert invoke(recording, "--out", as_csv).exit_code == 0
    assert invoke(recording, "--out", as_json).exit_code == 0
    records = json.loads(as_json.read_text())
    rows = read_csv(as_csv)
    assert [tuple(r) for r in records] == [EVENT_COLUMNS] * len(rows)
    for rec, row in zip(records, rows, strict=True):
        assert str(rec["p_interacting"]) == row["p_interacting"]
        assert ("" if rec["start_frame"] is None else str(rec["start_frame"])) == row["start_frame"]


def test_frames_csv_names_probability_columns_by_the_model_types(
    recording: Path, tmp_path: Path, type_names: tuple[str, ...]
) -> None:
    frames = tmp_path / "frames.csv"
    result = invoke(recording, "--pairs", "01-02", "--frames", frames)
    assert result.exit_code == 0, result.stderr
    header = frames.read_text().splitlines()[0].split(",")
    assert header == [
        "track_id_1",
        "track_id_2",
        "frame_id",
        "timestamp_ms",
        "p_when",
        *(f"p_{t}" for t in type_names),
        "type",
    ]
    rows = read_csv(frames)
    assert len(rows) == 136  # the crossing's common frames
    assert [int(r["frame_id"]) for r in rows] == list(range(1, 137))
    assert all(int(r["timestamp_ms"]) == 100 * int(r["frame_id"]) for r in rows)
    assert all(r["type"] in ("", *type_names) for r in rows)


def test_pairs_option_tags_only_the_named_pairs(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "events.csv"
    assert invoke(recording, "--pairs", "01-02,21-22", "--out", out).exit_code == 0
    assert [(r["track_id_1"], r["track_id_2"]) for r in read_csv(out)] == [("01", "02"), ("21", "22")]


def test_a_track_paired_with_itself_is_skipped_with_its_reason_and_the_others_tagged(
    recording: Path, tmp_path: Path
) -> None:
    out = tmp_path / "events.csv"
    result = invoke(recording, "--pairs", "01-02,01-01", "--out", out)
    assert result.exit_code == 0, result.stderr
    assert "skipped pair 01-01: pairs track 01 with itself" in result.stderr
    assert [(r["track_id_1"], r["track_id_2"]) for r in read_csv(out)] == [("01", "02")]


def test_min_overlap_drops_pairs_sharing_less_time(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "events.csv"
    assert invoke(recording, "--min-overlap", 14.5, "--out", out).exit_code == 0
    assert 0 < len(read_csv(out)) < 15


def test_summary_on_stdout_without_out(recording: Path) -> None:
    result = invoke(recording)
    assert result.exit_code == 0, result.stderr
    assert "15 pairs" in result.stdout and "interacting" in result.stdout


def test_summary_off_a_terminal_keeps_long_cells_whole(tmp_path: Path) -> None:
    scene = scenes.crossing(1.0)
    long_ids = {"1": "car-" + "e" * 40, "2": "car-" + "n" * 40}  # a pair cell of 89 characters
    scene["track_id"] = np.array([long_ids[str(i)] for i in scene["track_id"]])
    result = invoke(scenes.write_csv(scene, tmp_path / "long.csv"))
    assert result.exit_code == 0, result.stderr
    assert f"{long_ids['1']}-{long_ids['2']}" in result.stdout  # rich would cut it at 80 columns


def test_help_explains_outputs_and_gives_an_example() -> None:
    result = invoke("--help")
    assert result.exit_code == 0
    for word in (
        "--out",
        "--frames",
        "--model",
        "--threads",
        "--pairs",
        "--min-overlap",
        "Examples",
        "idenet-tag vehicle_tracks_000.csv.gz --out events.csv",
        "start_timestamp_ms",
        "pip install 'idenet[viz]'",
    ):
        assert word in result.stdout
    assert "\\[" not in result.stdout  # no rich-markup escapes left in the plain help


def test_help_prints_each_example_on_one_line() -> None:
    lines = [line.strip() for line in invoke("--help").stdout.splitlines()]
    examples = [line for line in lines if line.startswith("idenet-tag ")]
    assert len(examples) == 6
    assert (
        "idenet-tag vehicle_tracks_000.csv --plot plots/ --map DR_USA_Roundabout_FT.osm --pairs 12-15 --gif" in examples
    )


def test_every_default_minimum_overlap_is_the_training_samples_one() -> None:
    import inspect

    from idenet_infer import tag_pairs
    from idenet_infer.dataset_tagging import tag_dataset
    from idenet_infer.pairs import MIN_OVERLAP_S
    from idenet_train.labels import LabelConfig

    defaults = {
        "idenet-tag --min-overlap": inspect.signature(idenet_cli.tag.tag).parameters["min_overlap"].default,
        "tag_pairs": inspect.signature(tag_pairs).parameters["min_overlap_s"].default,
        "Tagger.tag": inspect.signature(Tagger.tag).parameters["min_overlap_s"].default,
        "tag_dataset": inspect.signature(tag_dataset).parameters["min_overlap_s"].default,
        "LabelConfig": LabelConfig().min_overlap_s,
    }
    assert defaults == dict.fromkeys(defaults, MIN_OVERLAP_S)


def test_help_shows_flags_as_flags_and_value_options_with_their_type() -> None:
    lines = {line.split()[0]: line for line in invoke("--help").stdout.splitlines() if line.startswith("  --")}
    for flag in ("--gif", "--version", "--help"):
        assert "<" not in lines[flag].split(flag)[1][:20], lines[flag]
    assert "<path>" in lines["--frames"]


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["{missing}"], ["no such file"]),
        (["{tmp}"], ["is a folder"]),
        (["{text}"], ["missing column"]),
        (["{binary}"], ["not a readable CSV track file"]),
        (["{truncated}"], ["not a readable CSV track file", "truncated gzip file"]),
        (["{corrupt}"], ["not a readable CSV track file", "corrupt gzip file"]),
        (["{badvalue}"], ["row 3, column x", "not a number"]),
        (["{rec}", "--threads", "0"], ["--threads must be from 1 to 1024, got 0"]),
        (["{rec}", "--min-overlap", "-1"], ["--min-overlap must be"]),
        (["{rec}", "--pairs", "01-"], ["'01-' is not TRACK_ID-TRACK_ID"]),
        (["{rec}", "--pairs", "01-01"], ["pairs track 01 with itself"]),
        (["{rec}", "--pairs", "01-01,01-99"], ["none of the 2 pairs can be tagged: pairs track 01 with", "; track 99"]),
        (["{rec}", "--pairs", "01-99"], ["track 99 is not in"]),
        (["{rec}", "--out", "{tmp}/events.txt"], ["must end in .csv or .json"]),
        (["{rec}", "--out", "{tmp}/nowhere/events.csv"], ["does not exist"]),
        (["{rec}", "--frames", "{tmp}/frames.json"], ["must end in .csv"]),
        (["{rec}", "--model", "{missing}"], ["no such model file"]),
        (["{rec}", "--model", "{text}"], ["not a readable ONNX model"]),
    ],
)
def test_bad_input_gives_one_error_line_and_exit_1(
    args: list[str], fragments: list[str], recording: Path, tmp_path: Path
) -> None:
    text = tmp_path / "notes.csv"
    text.write_text("hello,world\n1,2\n")
    binary = tmp_path / "image.csv.gz"
    binary.write_bytes(bytes(range(256)) * 4)
    columns = dict(scenes.crossing(1.0))
    columns["x"] = columns["x"].astype(object)
    columns["x"][1] = "abc"
    badvalue = scenes.write_csv(columns, tmp_path / "bad.csv")
    packed = scenes.write_csv(scenes.crossing(1.0), tmp_path / "whole.csv.gz").read_bytes()
    truncated = tmp_path / "truncated.csv.gz"
    truncated.write_bytes(packed[: len(packed) // 2])  # its last 4 bytes are no size: once "larger than 512 MiB"
    corrupt = tmp_path / "corrupt.csv.gz"
    corrupt.write_bytes(packed[:100] + bytes(b ^ 0x55 for b in packed[100:200]) + packed[200:])
    paths = {
        "missing": tmp_path / "missing.csv",
        "tmp": tmp_path,
        "text": text,
        "binary": binary,
        "badvalue": badvalue,
        "truncated": truncated,
        "corrupt": corrupt,
        "rec": recording,
    }
    result = invoke(*(a.format(**paths) for a in args))
    assert result.exit_code == 1
    assert_one_line_error(result, *fragments)


def test_failed_run_leaves_an_existing_output_untouched(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "events.csv"
    out.write_text("precious\n")
    result = invoke(recording, "--pairs", "01-99", "--out", out)
    assert result.exit_code == 1
    assert out.read_text() == "precious\n"


def test_write_failure_midway_leaves_existing_outputs_untouched_and_no_temp_files(
    recording: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out, frames = tmp_path / "events.csv", tmp_path / "frames.csv"
    out.write_text("old events\n")
    frames.write_text("old frames\n")
    real = idenet_cli.tag_output.table_writer

    @contextlib.contextmanager
    def fail_on_frames(path, columns):
        with real(path, columns) as write:
            if "frame_id" not in columns:
                yield write
                return

            def write_then_fail(rows):
                write(list(rows)[:3])  # part of the file, then the disk is full
                raise OSError(28, "No space left on device")

            yield write_then_fail

    monkeypatch.setattr(idenet_cli.tag_output, "table_writer", fail_on_frames)
    result = invoke(recording, "--out", out, "--frames", frames)
    assert_one_line_error(result, "No space left on device")
    assert out.read_text() == "old events\n" and frames.read_text() == "old frames\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["events.csv", "frames.csv"]


def test_parse_pairs_accepts_spaces_and_string_ids() -> None:
    assert parse_pairs("12-15, 3-9") == [("12", "15"), ("3", "9")]
    assert parse_pairs("P1-7") == [("P1", "7")]


def test_parse_pairs_splits_ids_holding_a_dash_where_both_sides_are_the_recordings_ids() -> None:
    assert parse_pairs("-1--2", ids={"-1", "-2"}) == [("-1", "-2")]
    assert parse_pairs("A-1-B-2", ids={"A-1", "B-2"}) == [("A-1", "B-2")]
    assert parse_pairs("A-1-B-2") == [("A", "1-B-2")]  # before the ids are known: the first split
    with pytest.raises(ValueError, match="'1-2-3' is ambiguous: it names '1' and '2-3' or '1-2' and '3'"):
        parse_pairs("1-2-3", ids={"1", "2-3", "1-2", "3"})


def test_negative_ids_listed_by_list_pairs_can_be_named_with_pairs(tmp_path: Path) -> None:
    scene = dict(scenes.crossing(1.0))
    scene["track_id"] = np.where(scene["track_id"] == "1", "-1", "-2")
    rec = scenes.write_csv(scene, tmp_path / "neg.csv")
    listed = invoke(rec, "--list", "pairs")
    assert listed.exit_code == 0 and listed.stdout.splitlines()[1].startswith("-1,-2,")
    out = tmp_path / "events.csv"
    result = invoke(rec, "--pairs=-1--2", "--out", out)
    assert result.exit_code == 0, result.output
    assert [(r["track_id_1"], r["track_id_2"]) for r in read_csv(out)] == [("-1", "-2")]


def test_a_pair_named_twice_gives_one_row_and_says_so(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "events.csv"
    result = invoke(recording, "--pairs", "01-02,01-02,02-01", "--out", out)
    assert result.exit_code == 0, result.output
    assert [(r["track_id_1"], r["track_id_2"]) for r in read_csv(out)] == [("01", "02")]
    assert "skipped pair 01-02: pair 01-02 is named before" in result.stderr
    assert "skipped pair 02-01: pair 02-01 is named before" in result.stderr


def test_ids_with_terminal_escapes_reach_neither_the_summary_nor_an_error_raw(tmp_path: Path) -> None:
    scene = dict(scenes.crossing(1.0))
    evil = "\x1b]0;pwned\x07X"
    scene["track_id"] = np.where(scene["track_id"] == "1", evil, "2")
    rec = scenes.write_csv(scene, tmp_path / "evil.csv")
    result = invoke(rec)
    assert result.exit_code == 0, result.output
    assert "\x1b" not in result.stdout + result.stderr and "\\x1b]0;pwned\\x07X" in result.stdout
    scene["frame_id"] = np.where(np.arange(len(scene["x"])) == 1, scene["frame_id"][0], scene["frame_id"])
    bad = invoke(scenes.write_csv(scene, tmp_path / "evil_dup.csv"))
    assert_one_line_error(bad, "duplicate (track_id, frame_id)")
    assert "\x1b" not in bad.stderr and "\\x1b" in bad.stderr


@pytest.mark.parametrize("markup", ["[/]", "[bold]X", "[link=http://x]Y"])
def test_ids_that_look_like_rich_markup_print_as_they_are(tmp_path: Path, markup: str) -> None:
    scene = dict(scenes.crossing(1.0))
    scene["track_id"] = np.where(scene["track_id"] == "1", markup, "2")
    result = invoke(scenes.write_csv(scene, tmp_path / "markup.csv"))
    assert result.exit_code == 0, result.output
    assert f"{markup}-2" in result.stdout and "\x1b" not in result.stdout


def run_command(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "idenet_cli.tag", *map(str, args)], cwd=REPO, capture_output=True, text=True, timeout=120
    )


def test_real_process_writes_events_and_exits_0(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "events.json"
    proc = run_command(recording, "--out", out, "--threads", 2)
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(out.read_text())) == 15
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    ("args", "status", "fragment"),
    [
        (["{missing}"], 1, "no such file"),
        (["{rec}", "--threads", "abc"], 2, "--threads"),
        (["{rec}", "--no-such-option"], 2, "No such option: --no-such-option"),
        ([], 2, "recording"),
    ],
)
def test_real_process_reports_errors_in_one_line(
    args: list[str], status: int, fragment: str, recording: Path, tmp_path: Path
) -> None:
    proc = run_command(*(a.format(missing=tmp_path / "missing.csv", rec=recording) for a in args))
    assert proc.returncode == status
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], proc.stderr


@pytest.mark.realdata
def test_the_dataset_test_file_tags_from_the_command_line(data_root: Path, tmp_path: Path) -> None:
    path = data_root / "recorded_trackfiles" / ".TestScenarioForScripts" / "vehicle_tracks_000.csv"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    out = tmp_path / "events.csv"
    result = invoke(path, "--out", out)
    assert result.exit_code == 0, result.stderr
    assert len(read_csv(out)) > 0


def test_the_progress_bar_is_rich_on_a_terminal_and_nothing_elsewhere(monkeypatch: pytest.MonkeyPatch) -> None:
    import io

    from idenet_cli._terminal import bar
    from rich.progress import Progress

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr("sys.stderr", io.StringIO())
    with bar("tagging", "pairs") as quiet:
        task = quiet.add_task("tag", total=None)
        quiet.update(task, completed=3, total=5)
        assert list(quiet.track([1, 2], description="plot")) == [1, 2]
    assert not isinstance(quiet, Progress)
    monkeypatch.setattr("sys.stderr", Terminal())
    assert isinstance(bar("tagging", "pairs"), Progress)
