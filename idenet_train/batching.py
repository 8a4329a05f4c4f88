"""Padded batches of variable-length pairs from a :class:`~idenet_train.dataset.Samples` table.

Training batches are length-bucketed (shuffle, then sort by length inside chunks of many batches) so
that little compute goes to padding, and long pairs may be cropped to ``max_len`` steps on a window that
contains the whole labelled interaction when it fits. Evaluation always reads whole pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from idenet_train.losses import LossInputs

BUCKET_CHUNK = 32  # batches per sorting chunk: enough to bucket well, small enough to keep batches random


@dataclass
class Batch:
    raw: Tensor  # float32 [B,T,2,F], recording coordinates, zero padding at the end
    mask: Tensor  # bool [B,T]
    whether: Tensor  # int64 [B], 1 / 0 / -100
    when_start: Tensor  # int64 [B], step in the (cropped) pair, -1 = none
    when_end: Tensor  # int64 [B], inclusive
    index: np.ndarray  # sample indices into the Samples table
    start: np.ndarray  # first step of the crop inside each whole pair (0 when uncropped)

    def loss_inputs(self) -> LossInputs:
        return LossInputs(self.mask, self.whether, self.when_start, self.when_end)


def lengths_of(samples) -> np.ndarray:
    return np.diff(samples.offsets)


def crop_start(length: int, max_len: int, start: int, end: int, rng: np.random.Generator) -> int:
    """A random crop offset keeping the labelled window [start, end] inside the crop when it fits.

    A window longer than ``max_len`` is cut at its end (the crop starts at the window's start).
    """
    if length <= max_len:
        return 0
    last = length - max_len
    if start < 0:
        return int(rng.integers(0, last + 1))
    lo, hi = max(0, end - max_len + 1), min(start, last)
    return int(rng.integers(lo, hi + 1)) if lo <= hi else min(start, last)


def make_batch(samples, index: np.ndarray, max_len: int | None = None, rng: np.random.Generator | None = None) -> Batch:
    """Gather and pad the pairs ``index``; crop to ``max_len`` (needs ``rng``) when given."""
    lengths = lengths_of(samples)[index]
    starts = np.zeros(len(index), dtype=np.int64)
    if max_len is not None:
        starts = np.array(
            [
                crop_start(int(n), max_len, int(samples.when_start[i]), int(samples.when_end[i]), rng)
                for i, n in zip(index, lengths, strict=True)
            ],
            dtype=np.int64,
        )
        lengths = np.minimum(lengths, max_len)
    T = int(lengths.max())
    F = samples.features.shape[-1]
    raw = np.zeros((len(index), T, 2, F), dtype=np.float32)
    for b, (i, s, n) in enumerate(zip(index, starts, lengths, strict=True)):
        first = samples.offsets[i] + s
        raw[b, :n] = samples.features[first : first + n]
    mask = np.arange(T)[None, :] < lengths[:, None]
    ws = samples.when_start[index].astype(np.int64)
    we = samples.when_end[index].astype(np.int64)
    has = ws >= 0
    ws = np.where(has, np.clip(ws - starts, 0, lengths - 1), -1)
    we = np.where(has, np.clip(we - starts, 0, lengths - 1), -1)
    return Batch(
        raw=torch.from_numpy(raw),
        mask=torch.from_numpy(mask),
        whether=torch.from_numpy(samples.whether[index].astype(np.int64)),
        when_start=torch.from_numpy(ws),
        when_end=torch.from_numpy(we),
        index=np.asarray(index),
        start=starts,
    )


def bucketed_batches(lengths: np.ndarray, batch_size: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Shuffled batches of similar lengths: shuffle, sort inside chunks, cut, shuffle the batches."""
    order = rng.permutation(len(lengths))
    chunk = batch_size * BUCKET_CHUNK
    batches = []
    for c in range(0, len(order), chunk):
        part = order[c : c + chunk]
        part = part[np.argsort(lengths[part], kind="stable")]
        batches += [part[i : i + batch_size] for i in range(0, len(part), batch_size)]
    return [batches[i] for i in rng.permutation(len(batches))]


def sequential_batches(lengths: np.ndarray, batch_size: int) -> list[np.ndarray]:
    """Deterministic batches sorted by length (for evaluation: whole pairs, little padding)."""
    order = np.argsort(lengths, kind="stable")
    return [order[i : i + batch_size] for i in range(0, len(order), batch_size)]
