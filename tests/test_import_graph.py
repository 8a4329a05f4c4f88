"""The SDK and ``idenet-tag`` run where torch, pandas and lanelet2 cannot be imported.

Each check runs in a fresh interpreter whose import system refuses the training-side packages (a meta
path finder installed before anything else), tags a generated scene with the shipped model, and
reports which forbidden modules ended up loaded (none may). The wheel installs only the project's own
top-level names (``cli/`` and ``export/`` as ``idenet_cli`` and ``idenet_export``).
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

from tests import scenes

REPO = Path(__file__).resolve().parents[1]
#: Training/export-only packages: the SDK may use none of them. typer/rich/click are blocked for the SDK
#: (they belong to the command line only).
TRAINING_ONLY = ("torch", "pandas", "lanelet2", "onnx", "matplotlib", "scipy")
CLI_ONLY = ("typer", "rich", "click")

BLOCKER = textwrap.dedent(
    """
    import importlib.abc, sys
    BLOCKED = set(sys.argv[1].split(","))
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"{name} is blocked in this test")
            return None
    sys.meta_path.insert(0, Block())
    sys.argv = sys.argv[1:]
    """
)


def _run(blocked: tuple[str, ...], body: str, *args: str) -> subprocess.CompletedProcess:
    code = BLOCKER + textwrap.dedent(body)
    return subprocess.run(
        [sys.executable, "-c", code, ",".join(blocked), *args], cwd=REPO, capture_output=True, text=True, timeout=120
    )


def test_sdk_tags_a_scene_without_training_or_cli_packages(tmp_path: Path) -> None:
    track_file = scenes.write_csv(scenes.crossing(1.0), tmp_path / "vehicle_tracks_000.csv")
    blocked = TRAINING_ONLY + CLI_ONLY
    proc = _run(
        blocked,
        """
        import sys
        from idenet_infer import load_tracks, tag_pairs
        results = tag_pairs(load_tracks(sys.argv[1]))
        loaded = sorted({m.split(".")[0] for m in sys.modules} & BLOCKED)
        print(len(results), results[0].track_id_1, results[0].track_id_2, "loaded:", ",".join(loaded) or "none")
        """,
        str(track_file),
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["1", "1", "2", "loaded:", "none"]


def test_blocker_really_blocks() -> None:
    proc = _run(("torch",), "import torch\n")
    assert proc.returncode != 0 and "torch is blocked in this test" in proc.stderr


def _tag_a_scene(tmp_path: Path, blocked: tuple[str, ...]) -> tuple[subprocess.CompletedProcess, Path]:
    """``idenet-tag`` on a generated crossing with ``--out``, in a fresh interpreter where ``blocked`` cannot
    be imported."""
    track_file = scenes.write_csv(scenes.crossing(1.0), tmp_path / "vehicle_tracks_000.csv")
    out = tmp_path / "events.csv"
    proc = _run(
        blocked,
        """
        import sys
        from idenet_cli.tag import main
        sys.argv = ["idenet-tag", *sys.argv[1:]]
        main()
        """,
        str(track_file),
        "--out",
        str(out),
    )
    return proc, out


def test_idenet_tag_runs_without_training_packages(tmp_path: Path) -> None:
    proc, out = _tag_a_scene(tmp_path, TRAINING_ONLY)
    assert proc.returncode == 0, proc.stderr
    assert out.read_text().splitlines()[1].startswith("1,2,")


def test_idenet_tag_writing_to_a_log_runs_without_rich(tmp_path: Path) -> None:
    """Off a terminal there is no progress bar to draw and the messages are plain lines: rich (0.04 s of
    imports) is not needed, and blocking it proves it is not loaded."""
    proc, out = _tag_a_scene(tmp_path, ("rich",))
    assert proc.returncode == 0, proc.stderr
    assert out.read_text().splitlines()[1].startswith("1,2,")
    assert proc.stderr.splitlines()[-1] == f"wrote {out} (1 rows)"


def test_idenet_tag_help_loads_neither_numpy_nor_onnxruntime() -> None:
    """Help is printed in about 0.12 s CPU because the tagging packages are imported only to tag, and the help
    is click's plain text, not rich's (tests/bench/test_bench_help.py)."""
    proc = _run(
        (),
        """
        import contextlib, io, sys
        from idenet_cli.tag import main
        sys.argv = ["idenet-tag", "--help"]
        with contextlib.redirect_stdout(io.StringIO()) as out, contextlib.suppress(SystemExit):
            main()
        heavy = sorted({m.split(".")[0] for m in sys.modules} & {"numpy", "onnxruntime", "idenet_infer", "rich"})
        print("Usage" in out.getvalue(), "loaded:", ",".join(heavy) or "none")
        """,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["True", "loaded:", "none"]


def _has_setuptools_77() -> bool:
    if importlib.util.find_spec("setuptools") is None:
        return False
    import setuptools

    return int(setuptools.__version__.split(".")[0]) >= 77


def test_the_wheel_installs_only_the_projects_own_names(tmp_path: Path) -> None:
    """``pip install .`` puts no ``cli`` or ``export`` into site-packages, and the scripts name ``idenet_cli``.

    Built from a copy of the sources (pyproject.toml, README.md and the package folders), so that a stale
    ``build/`` of the checkout cannot leak into the wheel; about 3 s.
    """
    source = tmp_path / "src"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, source / name)
    for folder in sorted(p.parent for p in REPO.glob("*/__init__.py")):
        shutil.copytree(folder, source / folder.name, ignore=shutil.ignore_patterns("__pycache__"))
    # this interpreter's setuptools when it is new enough, else pip fetches setuptools>=77 (skip when offline)
    isolation = ["--no-build-isolation"] if _has_setuptools_77() else []
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-cache-dir",
            *isolation,
            str(source),
            "-w",
            str(tmp_path / "dist"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    unavailable = ("No matching distribution found for setuptools", "No module named pip")
    if proc.returncode != 0 and any(reason in proc.stderr for reason in unavailable):
        pytest.skip(f"pip wheel is unavailable here: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    (wheel,) = (tmp_path / "dist").glob("idenet-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        info = next(n.split("/")[0] for n in names if n.endswith(".dist-info/RECORD"))
        top_level = set(zf.read(f"{info}/top_level.txt").decode().split())
        entry_points = zf.read(f"{info}/entry_points.txt").decode()
    installed = {n.split("/")[0] for n in names if not n.startswith(info)}
    expected = {"idenet_infer", "idenet_train", "idenet_viz", "idenet_cli", "idenet_export"}
    assert installed == expected and top_level == expected
    assert {"idenet_cli/tag.py", "idenet_export/pipeline.py", "idenet_infer/model/idenet.onnx"} <= set(names)
    assert "idenet-tag = idenet_cli.tag:main" in entry_points and "idenet = idenet_cli.main:main" in entry_points
