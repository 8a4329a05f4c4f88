"""What a smaller network would save: the shipped graph against the same architecture at a smaller hidden
size, and against its preprocessing alone (the rule inputs every width computes), side by side.

Issue 14's 0.40x needs the network far cheaper than it is; this measures whether a narrower encoder gets
there. The narrower graphs have random weights (their cost does not depend on the values); the
preprocessing-only graph is ``features.preprocess`` (plus the what head's kinematic signature) exported as it
runs inside the shipped graph. All run the batches ``Tagger`` builds for FT vehicle_tracks_000 on 1 thread,
CPU seconds per pass, alternating round by round. Run (figures in docs/BENCHMARKS.md)::

    python -m pytest tests/bench/test_bench_width.py --benchmark-enable -s -p no:cacheprovider
"""

from __future__ import annotations

import io
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from idenet_infer import Tagger
from tests.bench.test_bench_engines import RECORDING, alternate, recording_batches
from tests.bench.test_bench_inference import _only_when_benchmarking  # noqa: F401 - the module's autouse skip

torch = pytest.importorskip("torch", reason="exporting the variants needs torch (pip install 'idenet[train]')")
ort = pytest.importorskip("onnxruntime")

WIDTHS = (16, 8)


class Preprocessing(torch.nn.Module):
    """The shipped graph's work before the encoder: the network input and the what head's signature."""

    def __init__(self, model) -> None:
        super().__init__()
        self.model = model

    def forward(self, raw, mask):
        from idenet_train.features import kinematic_signature, preprocess

        x = preprocess(raw, mask.bool(), self.model.cfg)
        return x, kinematic_signature(raw[..., 0:2], raw[..., 2:4], mask.bool())


def session(proto_bytes: bytes) -> ort.InferenceSession:
    """A session on 1 thread with the options ``Tagger`` gives its own."""
    from idenet_infer.tagger import _session

    return _session(proto_bytes, Path("<benchmark graph>"), threads=1)


def preprocessing_session(model) -> ort.InferenceSession:
    raw, mask = torch.zeros(2, 16, 2, 7), torch.ones(2, 16, dtype=torch.bool)
    buffer = io.BytesIO()
    with torch.no_grad():
        torch.onnx.export(
            Preprocessing(model).eval(),
            (raw, mask),
            buffer,
            input_names=["raw", "mask"],
            output_names=["x", "kinematics"],
            dynamic_axes={"raw": {0: "batch", 1: "time"}, "mask": {0: "batch", 1: "time"}},
            opset_version=17,
            dynamo=False,
        )
    return session(buffer.getvalue())


@pytest.mark.realdata
def test_bench_network_cost_by_width(benchmark, data_root: Path) -> None:
    from idenet_export.onnx_export import to_onnx

    from idenet_train.checkpoint import Checkpoint, load_checkpoint
    from idenet_train.model import IDENet
    from tests.bench.inference_models import checkpoint_path

    ckpt = load_checkpoint(checkpoint_path())
    cfg = ckpt.config
    sessions = {f"shipped h{cfg.hidden}": session(to_onnx(ckpt).SerializeToString())}
    for hidden in WIDTHS:
        narrow = Checkpoint(IDENet(replace(cfg, hidden=hidden)).eval(), ckpt.type_names, ckpt.frame_interval_ms)
        sessions[f"h{hidden}"] = session(to_onnx(narrow).SerializeToString())
    sessions["preprocessing only"] = preprocessing_session(ckpt.model)
    batches = recording_batches(data_root / "recorded_trackfiles" / RECORDING, Tagger(threads=1))

    def one_pass(s: ort.InferenceSession):
        return lambda: [s.run(None, {"raw": raw, "mask": mask}) for raw, mask in batches]

    runs = {name: one_pass(s) for name, s in sessions.items()}
    alternate(runs, 1, time.process_time)  # warm-up
    seconds = benchmark.pedantic(alternate, args=(runs, 5, time.process_time), rounds=1, iterations=1)
    medians = {name: float(np.median(s)) for name, s in seconds.items()}
    shipped = medians[next(iter(medians))]
    load = os.getloadavg()[0]
    benchmark.extra_info.update(median_s=medians, load=load)
    cells = ", ".join(f"{name} {m:.3f} CPU-s (x{m / shipped:.2f})" for name, m in medians.items())
    print(f"\nFT 000, {len(batches)} batches, 1 thread, medians of 5: {cells}; load average {load:.1f}")
    assert medians["preprocessing only"] < shipped
