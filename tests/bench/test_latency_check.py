"""CI latency check: onnxruntime must beat torch eager on the same weights, measured side by side.

Batch-1, one 10 s pair (100 steps), 2 threads. The two engines are timed alternately, round after round,
so a machine that gets busier slows both alike; medians over many rounds ignore stragglers. A real
regression fails every attempt, a burst of noise only one, so the check measures up to three times and
passes on the first clean attempt. CI runs::

    python -m pytest -q tests/bench/test_latency_check.py --benchmark-enable -p no:cacheprovider
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from tests.bench.inference_models import Models, build_models, pair_100_steps

ROUNDS = 60
WARMUP = 10
ATTEMPTS = 3
#: Generous: measured 2-3 ms on 2 cores with the path-feature model (docs/BENCHMARKS.md); 50 ms means something broke.
ABSOLUTE_BOUND_S = 0.05


def side_by_side(models: Models, raw: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """Median seconds per call of (onnxruntime fp32, torch eager), timed alternately."""
    ort_s, torch_s = [], []
    for i in range(WARMUP + ROUNDS):
        t0 = time.perf_counter()
        models.fp32.run(raw, mask)
        t1 = time.perf_counter()
        models.torch_run(raw, mask)
        t2 = time.perf_counter()
        if i >= WARMUP:
            ort_s.append(t1 - t0)
            torch_s.append(t2 - t1)
    return float(np.median(ort_s)), float(np.median(torch_s))


def test_onnxruntime_beats_torch_eager_and_stays_under_the_bound(benchmark, tmp_path: Path) -> None:
    if benchmark.disabled:
        pytest.skip("timing check: runs with --benchmark-enable (CI's latency step)")
    models = build_models(tmp_path)
    raw, mask = pair_100_steps(np.random.default_rng(0))
    attempts = []
    for _ in range(ATTEMPTS):
        ort_s, torch_s = side_by_side(models, raw, mask)
        attempts.append(f"onnxruntime {ort_s * 1e3:.2f} ms vs torch {torch_s * 1e3:.2f} ms")
        if ort_s < torch_s and ort_s < ABSOLUTE_BOUND_S:
            break
    else:
        pytest.fail(f"onnxruntime no faster than torch eager or over {ABSOLUTE_BOUND_S * 1e3:.0f} ms: {attempts}")
    benchmark.extra_info.update(ort_ms=ort_s * 1e3, torch_ms=torch_s * 1e3, speedup=torch_s / ort_s)
    benchmark.pedantic(models.fp32.run, args=(raw, mask), rounds=ROUNDS, iterations=1)
