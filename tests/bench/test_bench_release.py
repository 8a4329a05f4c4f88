"""``idenet-tag`` on a full recording against release 5298a8e: CPU seconds of the whole command, side by side.

Both run as real processes (``python -m idenet_cli.tag FT/vehicle_tracks_000.csv.gz --out events.csv --threads 1``),
alternately, round after round, so that a machine that gets busier slows both alike; CPU is user + system
of the child. The release is a checkout of 5298a8e run with this interpreter::

    git worktree add /tmp/rel5298 5298a8e
    IDENET_BENCH_RELEASE=/tmp/rel5298 python -m pytest tests/bench/test_bench_release.py --benchmark-enable -s \
        -p no:cacheprovider

This checkout runs twice: with the release's model (``--model``: the same network, so the events must be
byte-identical and the ratio is what the code buys) and with its own shipped model (what users get; a
different network, so different events). Without ``IDENET_BENCH_RELEASE`` the benchmark skips. Figures in
docs/BENCHMARKS.md.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.bench.child_cpu import run_measured

REPO = Path(__file__).resolve().parents[2]
RECORDING = "DR_USA_Roundabout_FT/vehicle_tracks_000.csv.gz"
ROUNDS = 5


def command_cpu_s(checkout: Path, args: list[str]) -> float:
    """User + system CPU seconds of ``python -m idenet_cli.tag ARGS`` run from ``checkout`` (its own packages).

    A checkout from before ``cli/`` was installed as ``idenet_cli`` (5298a8e) runs ``python -m cli.tag``.
    """
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(checkout), os.environ.get("PYTHONPATH")])))
    module = "idenet_cli.tag" if '"idenet_cli" = "cli"' in (checkout / "pyproject.toml").read_text() else "cli.tag"
    command = [sys.executable, "-m", module, *args]
    return run_measured(command, cwd=checkout, env=env, check=True, capture_output=True)[1]


def same_tags(a: Path, b: Path) -> bool:
    """The two events tables agree in every cell, probabilities within one unit of their fourth decimal: the
    float64 pair origin of idenet_infer.pairs (issue 16) moves a float32 rounding, on FT 000 one pair's
    p_interacting from 0.5647 to 0.5646; decisions, windows and patterns stay the same."""
    import csv

    rows_a, rows_b = (list(csv.DictReader(p.open())) for p in (a, b))
    if len(rows_a) != len(rows_b):
        return False
    for x, y in zip(rows_a, rows_b, strict=True):
        if abs(float(x.pop("p_interacting")) - float(y.pop("p_interacting"))) > 1.5e-4 or x != y:
            return False
    return True


@pytest.mark.realdata
@pytest.mark.parametrize("frames", [False, True], ids=["events", "events+frames"])
def test_bench_idenet_tag_against_release(benchmark, data_root: Path, tmp_path: Path, frames: bool) -> None:
    if benchmark.disabled:
        pytest.skip("timing: runs with --benchmark-enable")
    release = os.environ.get("IDENET_BENCH_RELEASE")
    if not release:
        pytest.skip("set IDENET_BENCH_RELEASE to a checkout of 5298a8e (git worktree add /tmp/rel5298 5298a8e)")
    release_model = Path(release).resolve() / "idenet_infer" / "model" / "idenet.onnx"
    checkouts = {"release": Path(release).resolve(), "this": REPO, "this_shipped": REPO}
    recording = str(data_root / "recorded_trackfiles" / RECORDING)

    def args(name: str) -> list[str]:
        out = [recording, "--out", str(tmp_path / f"{name}.csv"), "--threads", "1"]
        out += ["--model", str(release_model)] if name == "this" else []
        return out + (["--frames", str(tmp_path / f"{name}.frames.csv")] if frames else [])

    def run() -> dict[str, list[float]]:
        cpu: dict[str, list[float]] = {name: [] for name in checkouts}
        for _ in range(ROUNDS):
            for name, checkout in checkouts.items():
                cpu[name].append(command_cpu_s(checkout, args(name)))
        return cpu

    cpu = benchmark.pedantic(run, rounds=1, iterations=1)
    medians = {name: float(np.median(seconds)) for name, seconds in cpu.items()}
    ratio = medians["this"] / medians["release"]
    shipped_ratio = medians["this_shipped"] / medians["release"]
    same_events = same_tags(tmp_path / "release.csv", tmp_path / "this.csv")
    load = os.getloadavg()[0]
    benchmark.extra_info.update(
        cpu_s=cpu, median_cpu_s=medians, ratio=ratio, shipped_ratio=shipped_ratio, same_events=same_events, load=load
    )
    print(
        f"\nidenet-tag FT 000{' --frames' if frames else ''}, 1 thread, {ROUNDS} rounds each, alternating: "
        f"release {medians['release']:.2f} CPU-s, this code with the release's model {medians['this']:.2f} CPU-s "
        f"(x{ratio:.2f}, same events: {same_events}), this code with its shipped model "
        f"{medians['this_shipped']:.2f} CPU-s (x{shipped_ratio:.2f}); load average {load:.1f}"
    )
    assert same_events, "with the release's model this code must give the release's events"
