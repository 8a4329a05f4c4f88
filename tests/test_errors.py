"""One error family and one exit-code table, documented once in the README."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from idenet_infer.dataset_tagging import DatasetError
from idenet_infer.errors import EXIT_CODES, IdenetError
from idenet_infer.model_info import ModelError
from idenet_infer.part_store import PartsError
from idenet_infer.tables import TableError
from idenet_infer.tracks import TrackFileError

REPO = Path(__file__).resolve().parents[1]


def test_every_error_a_user_can_cause_is_an_idenet_error_and_a_value_error():
    classes = [ModelError, DatasetError, PartsError, TableError]
    try:
        from idenet_export.pipeline import ExportError

        from idenet_infer.layout import DataError
        from idenet_train.checkpoint import CheckpointError
    except ImportError:  # the train extra is not installed
        pass
    else:
        classes += [DataError, ExportError, CheckpointError]
        assert issubclass(ExportError, RuntimeError)  # as before, for callers that caught RuntimeError
    assert all(issubclass(c, IdenetError) and issubclass(c, ValueError) for c in classes)
    assert issubclass(TrackFileError, ValueError)


def test_track_file_errors_are_idenet_errors_too():
    assert issubclass(TrackFileError, IdenetError)


def test_the_readme_documents_exactly_the_exit_codes_of_the_table():
    text = (REPO / "README.md").read_text()
    section = text[text.index("## Exit codes") :].split("\n## ")[0]
    codes = [int(m) for m in re.findall(r"^\| (\d+) \|", section, flags=re.M)]
    assert codes == sorted(EXIT_CODES) == [0, 1, 2, 130]


@pytest.mark.parametrize(
    ("args", "code"),
    [
        (["export", "missing.pt"], 1),
        (["evaluate", "missing.pt"], 1),
        (["analyze", "missing.pt"], 1),
        (["train", "--no-such-option"], 2),
        (["evaluate", "a.pt", "--seed", "many"], 2),
    ],
)
def test_every_idenet_command_exits_by_the_table(args, code, tmp_path, monkeypatch):
    pytest.importorskip("torch")
    from idenet_cli.main import _register, app

    monkeypatch.chdir(tmp_path)
    _register()
    result = CliRunner().invoke(app, args)
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output


def test_an_interrupt_exits_130_with_what_the_command_keeps(capsys, monkeypatch):
    import typer
    from idenet_cli._exit import TAG_INTERRUPTED, run

    app = typer.Typer()

    @app.command()
    def slow() -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("sys.argv", ["slow"])
    for note in (TAG_INTERRUPTED, "interrupted: idenet train continues with --resume"):
        with pytest.raises(SystemExit) as exit_info:
            run(app, note)
        assert exit_info.value.code == 130
        assert capsys.readouterr().err.strip().splitlines()[-1] == note
