"""Grouping pairs into network batches of similar length.

A batch is padded to its longest pair, so pairs are sorted by length and cut into consecutive groups:
padding stays small, and a group also stops growing when its padded size (pairs x steps) would pass a
budget, which bounds memory for long pairs. The network masks padding, so a pair's result does not
depend on the batch it lands in.
"""

from __future__ import annotations

import numpy as np


def length_buckets(n_frames: np.ndarray, batch_size: int, max_batch_steps: int) -> list[np.ndarray]:
    """Indices into ``n_frames``, one array per batch: at most ``batch_size`` pairs and, unless a single
    pair is longer, at most ``max_batch_steps`` padded steps; shortest pairs first."""
    if batch_size < 1 or max_batch_steps < 1:
        raise ValueError("batch_size and max_batch_steps must be positive")
    order = np.argsort(n_frames, kind="stable")
    batches: list[np.ndarray] = []
    start = 0
    while start < len(order):
        stop = start + 1
        # sorted ascending: the padded size of order[start:stop + 1] is (stop + 1 - start) * n[order[stop]]
        while (
            stop < len(order)
            and stop - start < batch_size
            and (stop + 1 - start) * int(n_frames[order[stop]]) <= max_batch_steps
        ):
            stop += 1
        batches.append(order[start:stop])
        start = stop
    return batches
