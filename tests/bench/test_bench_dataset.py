"""Recordings per minute when tagging a whole scenario: 1 and 2 worker processes, and local Ray.

The 40 recordings of DR_USA_Roundabout_FT, shipped model (or IDENET_BENCH_MODEL), one round into a fresh
output so that nothing is resumed. Run (figures in docs/BENCHMARKS.md)::

    pytest tests/bench/test_bench_dataset.py -m realdata --benchmark-enable -s
"""

from __future__ import annotations

import os
import resource
import time
from pathlib import Path

import pytest

from idenet_infer.dataset_tagging import tag_dataset
from tests.dataset_helpers import write_dataset

SCENARIO = "DR_USA_Roundabout_FT"
MODES = [(1, None), (2, None), (2, "local")]


@pytest.mark.realdata
@pytest.mark.parametrize(("workers", "ray_address"), MODES, ids=["1-worker", "2-workers", "ray-local-2"])
def test_bench_recordings_per_minute(benchmark, data_root: Path, tmp_path: Path, workers: int, ray_address):
    if benchmark.disabled:
        pytest.skip("minutes of tagging: runs only with --benchmark-enable")
    if ray_address is not None:
        pytest.importorskip("ray", reason="Ray mode needs the ray extra: pip install 'idenet[ray]'")
    folder = data_root / "recorded_trackfiles" / SCENARIO
    model = os.environ.get("IDENET_BENCH_MODEL")

    def run(root: Path, out: Path):
        start, cpu = time.perf_counter(), cpu_seconds()
        report = tag_dataset(root, out, workers=workers, model=model, ray_address=ray_address)
        return report, time.perf_counter() - start, cpu_seconds() - cpu

    # one round: a second one into the same output would only resume
    report, seconds, cpu = benchmark.pedantic(run, args=(folder, tmp_path / "events.csv"), rounds=1, iterations=1)
    per_minute = len(report.done) / seconds * 60
    # CPU time per recording does not depend on how busy the machine is; Ray's actors are not our
    # children, so it is only known for the local modes.
    cpu_per_recording = None if ray_address else cpu / len(report.done)
    load = os.getloadavg()[0]  # other jobs on the machine lower the figures: record how busy it was
    benchmark.extra_info.update(
        recordings=len(report.done),
        pairs=report.rows,
        recordings_per_minute=per_minute,
        load_1min=load,
        cpu_s_per_recording=cpu_per_recording,
    )
    print(
        f"\n{workers} worker(s), ray={ray_address}: {len(report.done)} recordings, {report.rows} pairs, "
        f"{seconds:.1f} s, {per_minute:.1f} recordings/min, "
        f"CPU {cpu_per_recording or float('nan'):.2f} s per recording, load average {load:.1f}"
    )
    assert report.ok and len(report.done) == 40


def cpu_seconds() -> float:
    """User + system CPU time of this process and its finished children (the pool's workers)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.mark.parametrize(("workers", "ray_address"), MODES, ids=["1-worker", "2-workers", "ray-local-2"])
def test_bench_fixed_cost_per_run(benchmark, tmp_path: Path, workers: int, ray_address):
    """Start-up and shut-down of each executor: 5 tiny recordings (75 pairs, about 0.1 s of tagging)."""
    if benchmark.disabled:
        pytest.skip("runs only with --benchmark-enable")
    if ray_address is not None:
        pytest.importorskip("ray", reason="Ray mode needs the ray extra: pip install 'idenet[ray]'")
    write_dataset(tmp_path / "data")
    model = os.environ.get("IDENET_BENCH_MODEL")
    runs = iter(range(100))

    def fresh_output() -> tuple[tuple, dict]:
        return (tmp_path / "data", tmp_path / f"run{next(runs)}" / "events.csv"), {}

    def run(root: Path, out: Path):
        return tag_dataset(root, out, workers=workers, model=model, ray_address=ray_address)

    report = benchmark.pedantic(run, setup=fresh_output, rounds=3, iterations=1)
    assert report.ok and report.rows == 75
