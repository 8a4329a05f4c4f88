"""The floor under ``idenet-tag`` on a full recording: imports, reading, and the network at its FLOP count.

For FT vehicle_tracks_000, 1 thread, CPU seconds (medians of 5):

- imports: ``python -c`` importing what a tagging run off a terminal imports (the command, numpy,
  onnxruntime; rich only draws the progress bar on a terminal), less a bare interpreter;
- parsing: the command line of ``idenet-tag FT/vehicle_tracks_000.csv.gz --out events.csv --threads 1``
  parsed up to the command's first line (typer 0.29 converts each option through pydantic);
- model: building the onnxruntime session of the shipped model;
- reading: ``load_tracks`` of the gzipped CSV;
- network: the FLOPs of the batches ``Tagger`` runs (the matrix products torch counts, plus the LSTMs',
  which its counter does not see, padded steps included as the graph runs them) over the single-core
  fp32 matrix-product rate torch reaches on this machine (1024 x 1024), against onnxruntime's CPU seconds.

Run (figures in docs/BENCHMARKS.md)::

    python -m pytest tests/bench/test_bench_floor.py --benchmark-enable -s -p no:cacheprovider
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.bench.child_cpu import run_measured
from tests.bench.test_bench_engines import RECORDING, recording_batches

torch = pytest.importorskip("torch", reason="the FLOP count needs torch (pip install 'idenet[train]')")

REPO = Path(__file__).resolve().parents[2]
#: the checkout first; idenet_cli comes from the installed project (or an entry already on PYTHONPATH)
ENV = os.environ | {"PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
TAG_IMPORTS = "import idenet_cli.tag, idenet_infer.tagger"
#: CPU seconds from handing typer the command line to the command's first call (imports done before).
PARSE = """
import sys, time
import idenet_cli.tag as tag, idenet_infer.tagger
reached = []
def first_call(*args, **kwargs):
    reached.append(time.process_time())
    raise SystemExit(0)
tag.build_options = first_call
sys.argv = ["idenet-tag", sys.argv[1], "--out", "events.csv", "--threads", "1"]
start = time.process_time()
try:
    tag.app(standalone_mode=False)
except SystemExit:
    pass
print(reached[0] - start)
"""


def child_cpu_s(code: str) -> float:
    """CPU seconds of a fresh interpreter running ``code``."""
    return run_measured([sys.executable, "-c", code], cwd=REPO, check=True, env=ENV)[1]


def parse_cpu_s(recording: Path) -> float:
    """:data:`PARSE` in a fresh interpreter: what typer costs a run once everything is imported."""
    proc = subprocess.run(
        [sys.executable, "-c", PARSE, str(recording)], cwd=REPO, check=True, env=ENV, capture_output=True, text=True
    )
    return float(proc.stdout)


def median_cpu_s(work, rounds: int = 5) -> float:
    seconds = []
    for _ in range(rounds):
        start = time.process_time()
        work()
        seconds.append(time.process_time() - start)
    return float(np.median(seconds))


def network_flops(model: torch.nn.Module, batches: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Multiply-adds x 2 of the exported part over ``batches``: torch's count plus the LSTMs'."""
    from idenet_export.onnx_export import TagGraph
    from torch.utils.flop_counter import FlopCounterMode

    graph = TagGraph(model).eval()
    lstms = [m for m in model.interaction.modules() if isinstance(m, torch.nn.LSTM)]
    per_sequence_step = sum(8 * m.hidden_size * (m.input_size + m.hidden_size) for m in lstms)
    flops = 0.0
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        for raw, mask in batches:
            graph(torch.from_numpy(raw), torch.from_numpy(mask))
            flops += raw.shape[0] * raw.shape[1] * 2 * per_sequence_step  # B x T x 2 agents
    return flops + counter.get_total_flops()


def matmul_rate_flops() -> float:
    a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    for _ in range(3):
        a @ b
    start = time.perf_counter()
    for _ in range(10):
        a @ b
    return 10 * 2 * 1024**3 / (time.perf_counter() - start)


@pytest.mark.realdata
def test_bench_floor_of_tagging_a_recording(benchmark, data_root: Path) -> None:
    if benchmark.disabled:
        pytest.skip("timing: runs with --benchmark-enable")
    from idenet_infer import Tagger, load_tracks
    from idenet_train.checkpoint import load_checkpoint
    from tests.bench.inference_models import checkpoint_path

    torch.set_num_threads(1)
    path = data_root / "recorded_trackfiles" / RECORDING

    def measure() -> dict[str, float]:
        bare = np.median([child_cpu_s("pass") for _ in range(5)])
        imports = np.median([child_cpu_s(TAG_IMPORTS) for _ in range(5)]) - bare
        parsing = float(np.median([parse_cpu_s(path) for _ in range(5)]))
        session = median_cpu_s(lambda: Tagger(threads=1))
        reading = median_cpu_s(lambda: load_tracks(path))
        tagger = Tagger(threads=1)
        batches = recording_batches(path, tagger)
        network = median_cpu_s(lambda: [tagger.run(raw, mask) for raw, mask in batches])
        flops = network_flops(load_checkpoint(checkpoint_path()).model, batches)
        rate = matmul_rate_flops()
        return {
            "imports_s": float(imports),
            "parsing_s": parsing,
            "session_s": session,
            "reading_s": reading,
            "network_s": network,
            "network_gflop": flops / 1e9,
            "matmul_gflop_per_s": rate / 1e9,
            "network_floor_s": flops / rate,
        }

    figures = benchmark.pedantic(measure, rounds=1, iterations=1)
    benchmark.extra_info.update(figures, load=os.getloadavg()[0])
    print(
        f"\nFT 000, 1 thread: imports {figures['imports_s']:.3f} s, parsing {figures['parsing_s']:.3f} s, session "
        f"{figures['session_s']:.3f} s, reading "
        f"{figures['reading_s']:.3f} s, network {figures['network_s']:.3f} s for {figures['network_gflop']:.2f} GFLOP "
        f"({figures['network_gflop'] / figures['network_s']:.1f} GFLOP/s; matmul rate "
        f"{figures['matmul_gflop_per_s']:.0f} GFLOP/s, so {figures['network_floor_s']:.3f} s at that rate); "
        f"load average {os.getloadavg()[0]:.1f}"
    )
