"""The shipped graph against another export of a model, side by side: do a graph rewrite's outputs stay the
same, and what does it save?

Both graphs run the batches ``Tagger`` builds for FT vehicle_tracks_000 (1 thread), interleaved batch by
batch with the order flipped every round, so that a machine getting busier slows both alike; the figure
is the sum over batches of each batch's median CPU seconds. Then one 100-step pair (batch 1), wall-clock
median. ``IDENET_BENCH_GRAPH`` names the other graph, e.g. the shipped file of an earlier commit::

    git show 5de6cbb:idenet_infer/model/idenet.onnx > /tmp/before.onnx
    IDENET_BENCH_GRAPH=/tmp/before.onnx python -m pytest tests/bench/test_bench_graphs.py --benchmark-enable -s \
        -p no:cacheprovider

``IDENET_BENCH_GRAPH_NEW`` replaces the shipped graph in that comparison (to measure one rewrite of
several). Figures in docs/BENCHMARKS.md.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import numpy as np
import pytest

from idenet_infer import DEFAULT_MODEL, Tagger
from tests.bench.test_bench_engines import RECORDING, pair_100_steps, recording_batches

ROUNDS = 9


@pytest.mark.realdata
def test_bench_shipped_graph_against_another_export(benchmark, data_root: Path) -> None:
    if benchmark.disabled:
        pytest.skip("timing: runs with --benchmark-enable")
    other = os.environ.get("IDENET_BENCH_GRAPH")
    if not other:
        pytest.skip("set IDENET_BENCH_GRAPH to another ONNX export (e.g. git show REV:idenet_infer/model/idenet.onnx)")
    shipped = os.environ.get("IDENET_BENCH_GRAPH_NEW") or DEFAULT_MODEL
    taggers = {"other": Tagger(other, threads=1), "shipped": Tagger(shipped, threads=1)}
    batches = recording_batches(data_root / "recorded_trackfiles" / RECORDING, taggers["shipped"])
    difference = 0.0
    for raw, mask in batches:
        a, b = (t.run(raw, mask) for t in taggers.values())
        difference = max(difference, *(float(np.abs(x - y).max()) for x, y in zip(a, b, strict=True)))

    def run() -> dict[str, list[list[float]]]:
        seconds: dict[str, list[list[float]]] = {name: [[] for _ in batches] for name in taggers}
        for round_ in range(ROUNDS):
            order = list(taggers) if round_ % 2 else list(taggers)[::-1]
            for i, (raw, mask) in enumerate(batches):
                for name in order:
                    start = time.process_time()
                    taggers[name].run(raw, mask)
                    seconds[name][i].append(time.process_time() - start)
        return seconds

    seconds = benchmark.pedantic(run, rounds=1, iterations=1)
    totals = {name: sum(statistics.median(s) for s in per_batch) for name, per_batch in seconds.items()}
    raw, mask = pair_100_steps(np.random.default_rng(0))
    single: dict[str, list[float]] = {name: [] for name in taggers}
    for _ in range(300):
        for name, tagger in taggers.items():
            start = time.perf_counter()
            tagger.run(raw, mask)
            single[name].append(time.perf_counter() - start)
    batch1_ms = {name: 1e3 * statistics.median(s) for name, s in single.items()}
    load = os.getloadavg()[0]
    benchmark.extra_info.update(totals_cpu_s=totals, batch1_ms=batch1_ms, max_difference=difference, load=load)
    print(
        f"\nFT 000, {len(batches)} batches, 1 thread, interleaved, {ROUNDS} rounds: other {totals['other']:.3f}, "
        f"shipped {totals['shipped']:.3f} CPU-s (x{totals['shipped'] / totals['other']:.3f}); batch 1, 100 steps: "
        f"other {batch1_ms['other']:.3f}, shipped {batch1_ms['shipped']:.3f} ms; largest output difference "
        f"{difference:.2g}; load average {load:.1f}"
    )
