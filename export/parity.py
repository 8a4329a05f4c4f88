"""onnxruntime against torch on the same inputs: the export's own acceptance check.

Inputs are random pairs in recording-like coordinates (offsets of hundreds of metres, so the in-graph
normalisation is exercised), at several batch sizes and lengths with mixed lengths inside a batch (so
padding is exercised), plus real pairs when a recording is given. Only valid steps are compared: padded
steps are masked and never read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import onnxruntime as ort
import torch

from idenet_infer.model_info import OUTPUT_NAMES
from idenet_infer.pairs import co_present_pairs, padded_batch
from idenet_infer.tracks import Tracks

from .onnx_export import TagGraph

TOLERANCE = 1e-5
BATCH_SIZES = (1, 4, 16)
LENGTHS = (10, 100, 300)


@dataclass(frozen=True)
class ParityReport:
    max_abs_diff: dict[str, float]  # per output, over all cases
    cases: int

    @property
    def ok(self) -> bool:
        return max(self.max_abs_diff.values()) <= TOLERANCE

    def __str__(self) -> str:
        diffs = ", ".join(f"{k} {v:.1e}" for k, v in self.max_abs_diff.items())
        return f"parity over {self.cases} batches: max |onnxruntime - torch| {diffs} (tolerance {TOLERANCE:.0e})"


def random_batch(rng: np.random.Generator, batch: int, length: int) -> tuple[np.ndarray, np.ndarray]:
    """Smooth random drives of two cars near a random point of a large map; lengths vary in the batch."""
    lengths = rng.integers(max(1, length // 2), length + 1, size=batch)
    lengths[0] = length  # the batch really is ``length`` long
    heading = rng.uniform(-np.pi, np.pi, (batch, 1, 2)) + np.cumsum(rng.normal(0, 0.03, (batch, length, 2)), 1)
    speed = np.clip(rng.uniform(0, 15, (batch, 1, 2)) + np.cumsum(rng.normal(0, 0.2, (batch, length, 2)), 1), 0, None)
    vel = speed[..., None] * np.stack([np.cos(heading), np.sin(heading)], -1)
    start = rng.uniform(-1000, 1000, (batch, 1, 1, 2)) + rng.uniform(-30, 30, (batch, 1, 2, 2))
    pos = start + np.cumsum(vel * 0.1, axis=1)
    width = np.broadcast_to(rng.uniform(1.6, 2.2, (batch, 1, 2, 1)), (batch, length, 2, 1))
    raw = np.concatenate([pos, vel, np.cos(heading)[..., None], np.sin(heading)[..., None], width], -1)
    mask = np.arange(length)[None, :] < lengths[:, None]
    return raw.astype(np.float32), mask


def real_batches(tracks: Tracks, max_pairs: int = 48) -> list[tuple[np.ndarray, np.ndarray]]:
    """Co-present pairs of a recording, spread over all lengths, as one batch of 1 and batches of 8."""
    pairs = co_present_pairs(tracks, 10)
    order = np.argsort(pairs.n_frames)
    pick = order[np.linspace(0, len(order) - 1, min(max_pairs, len(order))).astype(int)]
    out = [padded_batch(tracks, pairs.subset(pick[-1:]))]
    out += [padded_batch(tracks, pairs.subset(pick[i : i + 8])) for i in range(0, len(pick), 8)]
    return out


def check_parity(
    graph: TagGraph, session: ort.InferenceSession, batches: list[tuple[np.ndarray, np.ndarray]]
) -> ParityReport:
    """Max absolute difference of every output probability over ``batches``, on valid steps."""
    worst = dict.fromkeys(OUTPUT_NAMES, 0.0)
    graph.eval()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small batches: on a busy machine extra torch threads only spin (30x slower)
    try:
        for raw, mask in batches:
            with torch.no_grad():
                expected = [t.numpy() for t in graph(torch.from_numpy(raw), torch.from_numpy(mask))]
            got = session.run(list(OUTPUT_NAMES), {"raw": raw, "mask": mask})
            for name, e, g in zip(OUTPUT_NAMES, expected, got, strict=True):
                valid = np.ones(len(e), bool) if name == "p_whether" else mask
                diff = np.abs(e[valid] - g[valid])
                # a non-finite output (NaN weights) is no agreement: max() would let NaN through
                worst[name] = max(worst[name], float(diff.max()) if np.isfinite(diff).all() else np.inf)
    finally:
        torch.set_num_threads(threads)
    return ParityReport(worst, len(batches))


def parity_batches(tracks: Tracks | None, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The standard parity set: random batches at every batch size x length, plus real pairs if given."""
    rng = np.random.default_rng(seed)
    batches = [random_batch(rng, b, t) for b in BATCH_SIZES for t in LENGTHS]
    return batches + (real_batches(tracks) if tracks is not None else [])
