"""Folder mode under careless and hostile use: nothing lost, nothing stale, nothing left running.

Uses the shipped model (no torch needed) on small generated datasets.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from idenet_infer.dataset_tagging import DatasetError, read_events, tag_dataset
from idenet_infer.part_store import PartsError, PartStore
from tests import scenes
from tests.dataset_helpers import combine, write_dataset

REPO = Path(__file__).resolve().parents[1]
#: the checkout first; idenet_cli comes from the installed project (or an entry already on PYTHONPATH)
ENV = os.environ | {"PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}


@pytest.fixture
def dataset(tmp_path: Path) -> tuple[Path, list[Path]]:
    root = tmp_path / "interaction"
    return root, write_dataset(root)


def test_an_out_that_is_a_recording_is_refused_and_the_recording_kept(dataset):
    root, files = dataset
    before = files[0].read_bytes()
    with pytest.raises(DatasetError, match=f"is the recording {files[0]}"):
        tag_dataset(root, files[0])
    link = root.parent / "link.csv"
    os.link(files[0], link)  # a hard link to it is the same file
    with pytest.raises(DatasetError, match="is the recording"):
        tag_dataset(root, link)
    assert files[0].read_bytes() == before


def test_tagging_another_folder_into_the_same_out_retags_instead_of_reusing_parts(tmp_path):
    a, b = tmp_path / "A" / "SCN", tmp_path / "B" / "SCN"
    for folder, scene in ((a, scenes.crossing(1.0)), (b, combine(scenes.following(), scenes.far_apart()))):
        folder.mkdir(parents=True)
        scenes.write_csv(scene, folder / "vehicle_tracks_000.csv")  # same key in both folders
    out = tmp_path / "events.csv"
    first = tag_dataset(tmp_path / "A", out)
    second = tag_dataset(tmp_path / "B", out)
    assert first.rows == 1 and len(second.done) == 1 and not second.skipped
    pairs = {(r["track_id_1"], r["track_id_2"]) for r in read_events(out)}
    assert second.rows == len(pairs) == 6 and ("1", "2") not in pairs  # B's six pairs, not A's crossing


def test_a_recording_edited_in_place_is_retagged(dataset, tmp_path):
    root, files = dataset
    out = tmp_path / "events.csv"
    tag_dataset(root, out)
    scenes.write_csv(scenes.crossing(1.0), files[0])  # now one pair
    os.utime(files[0], ns=(1, 1))  # even with an old modification time: the size differs
    again = tag_dataset(root, out)
    assert [r.path for r in again.done] == [files[0]] and len(again.skipped) == 4
    assert again.rows == 15 * 4 + 1


@pytest.mark.parametrize("damage", ["empty", "header only", "truncated", "one row removed", "no entry"])
def test_a_damaged_part_is_found_and_retagged(dataset, tmp_path, damage):
    root, _ = dataset
    out = tmp_path / "events.csv"
    clean = tag_dataset(root, out)
    part = out.with_name("events.csv.parts") / "SCN_Alpha__vehicle_tracks_001.csv"
    lines = part.read_text().splitlines(keepends=True)
    if damage == "no entry":
        part.with_suffix(".json").unlink()
    else:
        part.write_text(
            {
                "empty": "",
                "header only": lines[0],
                "truncated": "".join(lines)[:-9],
                "one row removed": "".join(lines[:-1]),
            }[damage]
        )
    again = tag_dataset(root, out)
    assert [r.name for r in again.done] == ["vehicle_tracks_001"] and len(again.skipped) == 4
    assert again.rows == clean.rows == 75
    assert read_events(out) == read_events(out)  # and the merged table reads


def test_a_second_run_into_the_same_out_is_refused_while_the_first_holds_the_lock(dataset, tmp_path):
    root, _ = dataset
    out = tmp_path / "events.csv"
    parts = out.with_name("events.csv.parts")
    first = tag_dataset(root, out)
    with open(parts / "manifest.json") as fh:
        settings = {k: v for k, v in json.load(fh).items() if k != "part_format"}
    holder = rf"another run \(pid {os.getpid()}\) is writing this output"
    with PartStore(parts, settings), pytest.raises(PartsError, match=holder):  # what a running first run holds
        tag_dataset(root, out)
    assert tag_dataset(root, out).rows == first.rows  # released: the next run goes ahead


def test_a_broken_manifest_is_an_error_naming_it(dataset, tmp_path):
    root, _ = dataset
    out = tmp_path / "events.csv"
    tag_dataset(root, out)
    manifest = out.with_name("events.csv.parts") / "manifest.json"
    manifest.write_text('{"model_sha256": ')
    with pytest.raises(DatasetError, match=f"{manifest}: not a readable manifest"):
        tag_dataset(root, out)


def test_an_unreadable_scenario_folder_is_reported_not_skipped(dataset, tmp_path, monkeypatch):
    root, _ = dataset
    locked = root / "recorded_trackfiles" / "SCN_Delta"
    locked.mkdir()
    scenes.write_csv(scenes.crossing(1.0), locked / "vehicle_tracks_000.csv")
    real = os.scandir

    def scandir(path="."):  # chmod 0 does not stop root, so the refusal is simulated where os.walk lists
        if Path(path) == locked:
            raise PermissionError(13, "Permission denied", str(path))
        return real(path)

    monkeypatch.setattr(os, "scandir", scandir)
    report = tag_dataset(root, tmp_path / "events.csv")
    assert [f.recording.scenario for f in report.failed] == ["SCN_Delta"] and not report.ok
    assert report.failed[0].reason == f"{locked}: folder cannot be read (Permission denied)"
    assert len(report.done) == 5 and report.rows == 75  # the readable ones are still tagged


def test_a_symlinked_scenario_folder_is_tagged(dataset, tmp_path):
    root, _ = dataset
    elsewhere = tmp_path / "elsewhere" / "SCN_Gamma"
    elsewhere.mkdir(parents=True)
    scenes.write_csv(scenes.crossing(1.0), elsewhere / "vehicle_tracks_000.csv")
    (root / "recorded_trackfiles" / "SCN_Gamma").symlink_to(elsewhere, target_is_directory=True)
    report = tag_dataset(root, tmp_path / "events.csv")
    assert [r.scenario for r in report.done] == ["SCN_Alpha"] * 3 + ["SCN_Beta"] * 2 + ["SCN_Gamma"]
    assert report.rows == 76


def test_more_workers_than_cores_are_capped_with_a_note(dataset, tmp_path, monkeypatch):
    import idenet_infer.dataset_tagging as dt

    monkeypatch.setattr(dt, "usable_cores", lambda: 1)
    report = tag_dataset(dataset[0], tmp_path / "events.csv", workers=64)
    assert report.notes == ("--workers 64 is more than the 1 usable cores: using 1",)
    assert report.ok and report.rows == 75


def _children(pid: int) -> set[int]:
    """Every descendant of ``pid`` (Linux /proc)."""
    found, todo = set(), [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            for child in (task / "children").read_text().split() if (task / "children").exists() else []:
                if int(child) not in found:
                    found.add(int(child))
                    todo.append(int(child))
    return found


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
        except FileNotFoundError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


def _slow_dataset(root: Path) -> int:
    """Three quick recordings, then one that takes about a second (80 cars 6 m apart: 3,160 pairs through the
    network); returns the rows of the whole dataset."""
    folder = root / "SCN"
    folder.mkdir(parents=True)
    for k in range(3):
        scenes.write_csv(scenes.crossing(1.0), folder / f"vehicle_tracks_00{k}.csv")
    many = combine(*[scenes.following() for _ in range(40)])
    many["x"] = many["x"] / 5.0
    scenes.write_csv(many, folder / "vehicle_tracks_009.csv")
    return 3 + 80 * 79 // 2


RUN = """
import sys
from idenet_infer.dataset_tagging import tag_dataset
report = tag_dataset(sys.argv[1], sys.argv[2], workers=2)
"""


def test_a_script_calling_tag_dataset_without_the_main_guard_is_told_why_its_workers_stop(dataset, tmp_path):
    """Spawned workers import the calling script again: a call at its top level would start the run in each
    (and fail on the run's lock); it stops there, saying what to write."""
    root, files = dataset
    script = tmp_path / "tag_all.py"  # no `if __name__ == "__main__":`
    script.write_text(RUN + "print(len(report.done), len(report.failed), report.failed[0].reason)\n")
    run = subprocess.run(
        [sys.executable, str(script), str(root), str(tmp_path / "events.csv")],
        cwd=REPO, env=ENV, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert 'call it under `if __name__ == "__main__":`' in run.stderr  # each worker's own error
    assert "another run" not in run.stderr  # the lock's misleading reason
    assert run.stdout.startswith(f"0 {len(files)} ") and "worker process died" in run.stdout
    assert "its error above" in run.stdout


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_workers_die_when_the_parent_is_killed_with_sigkill(tmp_path):
    _slow_dataset(tmp_path / "data")
    run = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(RUN), str(tmp_path / "data"), str(tmp_path / "events.csv")],
        cwd=REPO,
        env=ENV,
    )
    deadline = time.monotonic() + 60
    while len(_alive(_children(run.pid))) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    workers = _alive(_children(run.pid))
    assert len(workers) >= 2, "the workers never started"
    run.kill()
    run.wait()
    deadline = time.monotonic() + 10
    while _alive(workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(workers), f"still running {time.monotonic() - deadline + 10:.0f} s after kill -9"


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_ends_the_run_cleanly_keeping_the_finished_parts(tmp_path, signum):
    data, out = tmp_path / "data", tmp_path / "events.csv"
    rows = _slow_dataset(data)
    run = subprocess.Popen(
        [sys.executable, "-m", "idenet_cli.tag", str(data), "--out", str(out), "--workers", "2"],
        cwd=REPO,
        env=ENV,
        stderr=subprocess.PIPE,
        text=True,
        # a test run started in the background (`pytest &`) hands its children SIGINT ignored, as a shell
        # does for background jobs; the command, like any, keeps it so: give it the terminal's default
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    parts = tmp_path / "events.csv.parts"
    deadline = time.monotonic() + 60
    while len(list(parts.glob("*.json"))) < 3 and time.monotonic() < deadline:  # manifest + two entries
        time.sleep(0.05)
    workers = _alive(_children(run.pid))
    run.send_signal(signum)
    _, stderr = run.communicate(timeout=30)
    assert run.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    deadline = time.monotonic() + 10
    while _alive(workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(workers)
    kept = sorted(p.stem for p in parts.glob("SCN__*.json"))
    assert len(kept) >= 2 and not out.exists()
    resumed = tag_dataset(data, out, workers=1)
    assert sorted(r.key for r in resumed.skipped) == kept and resumed.ok and resumed.rows == rows


def test_outputs_inside_the_dataset_are_not_taken_for_recordings(dataset, tmp_path):
    root, _ = dataset
    inside = root / "recorded_trackfiles" / "SCN_Alpha"
    first = tag_dataset(root, inside / "events.csv")
    other = tag_dataset(root, tmp_path / "elsewhere.csv")  # sees the first run's table and its parts
    assert first.ok and other.ok and other.rows == first.rows == 75 and len(other.done) == 5
