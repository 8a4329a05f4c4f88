"""``idenet-tag RECORDING --plot DIR``: one picture per interacting (or named) pair, checked before tagging.

Runs in-process with typer's runner, plus one real process. The GIF test lowers the animation's frame
cap so that it takes seconds rather than the ~25 s of a full animation.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from idenet_cli.tag import app
from typer.testing import CliRunner

import idenet_viz.pair_plots
import idenet_viz.rule_windows
from idenet_viz import INSTALL_HINT
from tests import scenes
from tests.dataset_helpers import combine
from tests.test_cli_tag import assert_one_line_error
from tests.test_viz import write_osm

REPO = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
runner = CliRunner()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A crossing (tracks 01, 02: interacting) beside two cars far apart (11, 12: not interacting)."""
    folder = tmp_path_factory.mktemp("rec")
    return scenes.write_csv(combine(scenes.crossing(1.0), scenes.far_apart()), folder / "vehicle_tracks_000.csv")


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 20_000, f"{path}: {len(data)} bytes"  # a blank one is ~5 kB


def test_plot_writes_one_png_per_interacting_pair_into_a_new_folder(recording: Path, tmp_path: Path) -> None:
    plots = tmp_path / "plots"
    result = invoke(recording, "--plot", plots)
    assert result.exit_code == 0, result.stderr
    assert sorted(p.name for p in plots.iterdir()) == ["01-02.png"]
    assert_png(plots / "01-02.png")
    assert f"to {plots} (no map)" in result.stderr


def test_pairs_plots_exactly_the_named_pairs_interacting_or_not(recording: Path, tmp_path: Path) -> None:
    result = invoke(recording, "--plot", tmp_path, "--pairs", "11-12,01-02")
    assert result.exit_code == 0, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["01-02.png", "11-12.png"]


def test_gif_writes_an_animation_beside_the_picture(
    recording: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(idenet_viz.pair_plots, "MAX_GIF_FRAMES", 4)
    result = invoke(recording, "--plot", tmp_path, "--pairs", "01-02", "--gif")
    assert result.exit_code == 0, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["01-02.gif", "01-02.png"]
    assert (tmp_path / "01-02.gif").read_bytes()[:6] in (b"GIF87a", b"GIF89a")


def test_gif_of_many_pairs_says_how_long_it_will_take_before_it_starts(
    recording: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import idenet_cli.tag

    import idenet_viz

    drawn = []
    monkeypatch.setattr(idenet_cli.tag, "GIF_NOTE_PAIRS", 1)
    monkeypatch.setattr(idenet_viz, "plot_pair_results", lambda tracks, results, *a, **k: drawn.append(1) or [])
    result = invoke(recording, "--plot", tmp_path, "--pairs", "01-02,11-12", "--gif")
    assert result.exit_code == 0, result.stderr
    note = "note: --gif draws about 25 s per pair: 2 pairs take about 1 min (--pairs draws only those named)"
    assert note in result.stderr and len(drawn) == 2


def test_map_is_found_in_the_dataset_layout_and_brings_the_rule_windows(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("lanelet2")
    track_file = tmp_path / "recorded_trackfiles" / "SCN_Cross" / "vehicle_tracks_000.csv"
    track_file.parent.mkdir(parents=True)
    scenes.write_csv(scenes.crossing(1.0), track_file)
    (tmp_path / "maps").mkdir()
    osm = tmp_path / "maps" / "SCN_Cross.osm"
    east = [np.array([[-70.0, y], [40.0, y]]) for y in (2.0, -2.0)]
    north = [np.array([[x, -70.0], [x, 40.0]]) for x in (-2.0, 2.0)]
    write_osm(osm, {"line_thin": east + north, "stop_line": [scenes.STOP_LINE]})
    asked = []
    real = idenet_viz.rule_windows.rule_windows

    def spy(tracks, pair_ids, map_path):
        asked.append((list(pair_ids), Path(map_path)))
        return real(tracks, asked[-1][0], map_path)

    monkeypatch.setattr(idenet_viz.rule_windows, "rule_windows", spy)
    result = invoke(track_file, "--plot", tmp_path / "plots")
    assert result.exit_code == 0, result.stderr
    assert asked == [([("1", "2")], osm)]
    assert f"(map {osm})" in result.stderr
    assert_png(tmp_path / "plots" / "1-2.png")
    assert "warning" not in result.stderr  # the scene lies on its map
    elsewhere = tmp_path / "elsewhere.osm"  # another scenario's map: 5 km away
    write_osm(elsewhere, {"line_thin": [line + 5000.0 for line in east + north]})
    result = invoke(track_file, "--plot", tmp_path / "plots2", "--map", elsewhere)
    assert result.exit_code == 0, result.stderr
    assert f"warning: 100% of the positions lie off the lanes of {elsewhere}: is it this" in result.stderr


def test_an_argoverse2_scenario_is_drawn_on_the_map_archive_beside_it(tmp_path: Path) -> None:
    from tests.osm_maps import argoverse2_archive
    from tests.test_readers import write_av2

    scenario = write_av2(tmp_path)  # the crossing scene: car 1 east along y = 0, car 2 north along x = 0
    east = (np.array([[-70.0, 2.0], [40.0, 2.0]]), np.array([[-70.0, -2.0], [40.0, -2.0]]), "SOLID_WHITE", "NONE")
    north = (np.array([[-2.0, -70.0], [-2.0, 40.0]]), np.array([[2.0, -70.0], [2.0, 40.0]]), "DASHED_WHITE", "NONE")
    archive = argoverse2_archive(tmp_path / "log_map_archive_test.json", [east, north], [])
    result = invoke(scenario, "--plot", tmp_path / "plots")
    assert result.exit_code == 0, result.stderr
    assert f"wrote 1 pictures of 1 pairs to {tmp_path / 'plots'} (map {archive})" in result.stderr
    assert "warning" not in result.stderr
    assert_png(tmp_path / "plots" / "1-2.png")
    moved = [(left + 5000.0, right + 5000.0, a, b) for left, right, a, b in (east, north)]  # another place's
    elsewhere = argoverse2_archive(tmp_path / "elsewhere.json", moved, [])
    result = invoke(scenario, "--plot", tmp_path / "plots2", "--map", elsewhere)
    assert result.exit_code == 0, result.stderr
    assert f"warning: 100% of the positions lie off the lanes of {elsewhere}: is it this" in result.stderr


def test_no_rule_windows_without_a_map(recording: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(idenet_viz.rule_windows, "rule_windows", lambda *a: pytest.fail("rule windows without a map"))
    assert invoke(recording, "--plot", tmp_path).exit_code == 0


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--plot", "{tmp}/plots", "--map", "{tmp}/missing.osm"], "--map {tmp}/missing.osm: no such map file"),
        (["--plot", "{tmp}/no/plots"], "folder {tmp}/no does not exist"),
        (["--plot", "{rec}/plots"], "{rec} is a file, not a folder"),
        (["--plot", "{rec}"], "is a file, not a folder"),
        (
            ["--plot", "{tmp}/pair.png"],
            "--plot {tmp}/pair.png: names a folder for one picture per pair; give it no .png",
        ),
        (["--map", "{tmp}/missing.osm"], "--map and --gif belong to --plot DIR"),
        (["--gif"], "--map and --gif belong to --plot DIR"),
    ],
)
def test_bad_plot_options_fail_before_tagging(args: list[str], fragment: str, recording: Path, tmp_path: Path) -> None:
    result = invoke(recording, *(a.format(tmp=tmp_path, rec=recording) for a in args))
    assert result.exit_code == 1
    assert_one_line_error(result, fragment.format(tmp=tmp_path, rec=recording))
    assert "tagged" not in result.stderr  # refused before any work
    assert not (tmp_path / "plots").exists()


def test_plot_into_a_folder_that_cannot_be_written_fails_before_tagging(
    recording: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os

    real = os.access
    monkeypatch.setattr(
        os, "access", lambda path, mode: not (Path(path) == tmp_path and mode & os.W_OK) and real(path, mode)
    )
    for plot in (tmp_path, tmp_path / "plots"):  # the folder itself, or the one it would be made in
        result = invoke(recording, "--plot", plot)
        assert result.exit_code == 1
        assert_one_line_error(result, f"--plot {plot}: folder {tmp_path} is not writable")
        assert "tagged" not in result.stderr and list(tmp_path.iterdir()) == []


def test_plot_refuses_every_picture_suffix_matplotlib_writes_as_a_new_folder_name() -> None:
    from idenet_cli.tag_options import PICTURE_SUFFIXES
    from matplotlib.backend_bases import FigureCanvasBase

    assert {f".{s}" for s in FigureCanvasBase.get_supported_filetypes()} | {".gif"} <= PICTURE_SUFFIXES


def test_an_unreadable_map_found_in_the_dataset_layout_is_refused_before_tagging(tmp_path: Path) -> None:
    pytest.importorskip("lanelet2")
    track_file = tmp_path / "recorded_trackfiles" / "SCN_Cross" / "vehicle_tracks_000.csv"
    track_file.parent.mkdir(parents=True)
    scenes.write_csv(scenes.crossing(1.0), track_file)
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "SCN_Cross.osm").write_text("<osm>x")
    out = tmp_path / "events.csv"
    result = invoke(track_file, "--out", out, "--plot", tmp_path / "plots")
    assert_one_line_error(result, "SCN_Cross.osm: not a readable Lanelet2 map")
    assert "tagged" not in result.stderr and not out.exists()


def test_an_unreadable_map_is_refused_before_tagging_and_writes_no_events(recording: Path, tmp_path: Path) -> None:
    pytest.importorskip("lanelet2")
    bad = tmp_path / "bad.osm"
    bad.write_text("<osm>x")
    out = tmp_path / "events.csv"
    result = invoke(recording, "--out", out, "--plot", tmp_path / "plots", "--map", bad)
    assert_one_line_error(result, f"{bad}: not a readable Lanelet2 map")
    assert "tagged" not in result.stderr and not out.exists() and not (tmp_path / "plots").exists()


def test_plot_without_the_viz_extra_says_what_to_install(
    recording: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # "import matplotlib" now raises ImportError
    result = invoke(recording, "--plot", tmp_path / "plots")
    assert result.exit_code == 1
    assert_one_line_error(result, INSTALL_HINT)
    assert "pip install 'idenet[viz]'" in result.stderr
    assert not (tmp_path / "plots").exists()


def test_help_shows_both_modes_and_the_install_hints() -> None:
    result = invoke("--help")
    assert result.exit_code == 0
    text = " ".join(result.stdout.split())  # the help is wrapped to the terminal's width
    for wanted in (
        "--plot DIR",
        "--map",
        "--gif",
        "25 s per pair",
        "--workers N",
        "--ray ADDRESS",
        "Folders:",
        "pip install 'idenet[viz]'",
        "'idenet[parquet]'",
        "'idenet[ray]'",
        "idenet-tag DATA/ --out events.parquet --workers 8",
    ):
        assert wanted in text, wanted


def test_real_process_plots_and_exits_0(recording: Path, tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "idenet_cli.tag",
            str(recording),
            "--plot",
            str(tmp_path / "plots"),
            "--out",
            str(tmp_path / "events.csv"),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert_png(tmp_path / "plots" / "01-02.png")
    assert proc.stdout == "" and "Traceback" not in proc.stderr
