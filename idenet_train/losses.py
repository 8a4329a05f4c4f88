"""The six IDE-Net losses (paper, "Learning via Auxiliary Tasks" and "Unsupervised What Task").

Shapes: B pairs, T steps, C types, k future steps. ``mask`` [B,T] marks valid steps; padded steps never
contribute. Whether labels are 1 / 0 / -100 (not sure); not-sure pairs are excluded from the supervised
whether and when losses, exactly as the paper's labelling appendix says.

    L_whether     = BCE(p_whether, l_whether)                         over labelled pairs
    L_when        = BCE(p_when_t, 1[start <= t <= end])                over valid steps of labelled pairs
    L_traj        = mean ||future_t,j - (pos_{t+j} - pos_t)||^2        over t + j < length
    L_prior       = sum_c p_c log p_c,  p_c = mean over valid steps of p_what_t,c
    L_uncertainty = mean over valid steps of  -sum_c p_what_t,c log p_what_t,c
    L_rotation    = mean over valid steps and c of (p1_what_t,c - p2_what_t,c)^2
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

NOT_SURE = -100
EPS = 1e-8


@dataclass
class LossWeights:
    """Weights of the total loss; defaults are the paper's hyper-parameter appendix."""

    whether: float = 0.233
    when: float = 0.233
    traj: float = 0.007
    prior: float = 0.233
    uncertainty: float = 0.007
    rotation: float = 0.023

    def to_dict(self) -> dict:
        return asdict(self)


def _zero(like: Tensor) -> Tensor:
    """A zero that stays in the graph, for a batch with nothing to supervise."""
    return like.sum() * 0.0


def whether_loss(p_whether: Tensor, whether: Tensor) -> Tensor:
    """BCE over pairs labelled 0 or 1; not-sure pairs are ignored."""
    labelled = whether != NOT_SURE
    if not labelled.any():
        return _zero(p_whether)
    return F.binary_cross_entropy(p_whether[labelled], whether[labelled].float())


def when_targets(when_start: Tensor, when_end: Tensor, T: int) -> Tensor:
    """Per-step 0/1 targets [B,T]: 1 on the inclusive window [start, end]; all 0 where start is -1."""
    t = torch.arange(T, device=when_start.device).unsqueeze(0)
    start, end = when_start.unsqueeze(1), when_end.unsqueeze(1)
    return ((t >= start) & (t <= end) & (start >= 0)).float()


def when_loss(p_when: Tensor, when_start: Tensor, when_end: Tensor, whether: Tensor, mask: Tensor) -> Tensor:
    """Per-step BCE on the valid steps of labelled pairs (negatives have an all-zero target)."""
    steps = mask.bool() & (whether != NOT_SURE).unsqueeze(1)
    if not steps.any():
        return _zero(p_when)
    target = when_targets(when_start, when_end, p_when.shape[1])
    return F.binary_cross_entropy(p_when[steps], target[steps])


def future_targets(pos: Tensor, mask: Tensor, horizon: int) -> tuple[Tensor, Tensor]:
    """Targets (pos[t+j] - pos[t]) [B,T,2,k,2] for j = 1..k and their validity [B,T,k] (t+j inside the pair)."""
    B, T = mask.shape
    lengths = mask.sum(dim=1, keepdim=True)
    t = torch.arange(T, device=pos.device)
    j = torch.arange(1, horizon + 1, device=pos.device)
    index = (t.unsqueeze(1) + j.unsqueeze(0)).clamp(max=T - 1)  # [T,k]
    future = pos[:, index.reshape(-1)].view(B, T, horizon, *pos.shape[2:])  # [B,T,k,2,2]
    target = (future - pos.unsqueeze(2)).permute(0, 1, 3, 2, 4)  # [B,T,2,k,2]
    valid = (t.unsqueeze(1) + j.unsqueeze(0)).unsqueeze(0) < lengths.unsqueeze(2)  # [B,T,k]
    return target, valid


def traj_loss(future: Tensor, pos: Tensor, mask: Tensor) -> Tensor:
    """Mean squared L2 error of the predicted displacements over both agents and every valid (t, j).

    ``pos`` [B,T,2,2] are the normalised, rotated positions the network read (``out["x"][..., :2]``),
    so the target lives in the same frame as the input and is scale-free across scenarios.
    """
    target, valid = future_targets(pos, mask.bool(), future.shape[3])
    if not valid.any():
        return _zero(future)
    sq = (future - target).square().sum(dim=-1).sum(dim=2)  # [B,T,k], summed over agents and x/y
    return sq[valid].mean() / 2  # per agent


def prior_loss(p_what: Tensor, mask: Tensor) -> Tensor:
    """Negative entropy of the batch-mean type distribution: minimal (-log C) when types are uniform."""
    p = p_what[mask.bool()].mean(dim=0)
    return (p * torch.log(p + EPS)).sum()


def uncertainty_loss(p_what: Tensor, mask: Tensor) -> Tensor:
    """Mean per-step entropy of the type distribution: zero when every step is one-hot."""
    p = p_what[mask.bool()]
    return -(p * torch.log(p + EPS)).sum(dim=-1).mean()


def rotation_loss(p_what_1: Tensor, p_what_2: Tensor, mask: Tensor) -> Tensor:
    """MSE between the type probabilities of the same pairs under two random rotations."""
    m = mask.bool()
    return (p_what_1[m] - p_what_2[m]).square().mean()


@dataclass
class LossInputs:
    """One batch's labels and validity, as :func:`total_loss` reads them."""

    mask: Tensor  # bool [B,T]
    whether: Tensor  # int [B]
    when_start: Tensor  # int [B]
    when_end: Tensor  # int [B]


def total_loss(
    out: dict[str, Tensor], out_rotated: dict[str, Tensor] | None, batch: LossInputs, weights: LossWeights
) -> tuple[Tensor, dict[str, float]]:
    """Weighted sum of the six losses and each term's value; a zero weight skips its term entirely.

    ``out`` is :meth:`IDENet.forward` on one rotation, ``out_rotated`` :meth:`IDENet.tag` on a second
    rotation of the same batch (None when the rotation weight is zero).
    """
    m = batch.mask
    terms: dict[str, Tensor] = {}
    if weights.whether:
        terms["whether"] = whether_loss(out["p_whether"], batch.whether)
    if weights.when:
        terms["when"] = when_loss(out["p_when"], batch.when_start, batch.when_end, batch.whether, m)
    if weights.traj:
        terms["traj"] = traj_loss(out["future"], out["x"][..., :2], m)
    if weights.prior:
        terms["prior"] = prior_loss(out["p_what"], m)
    if weights.uncertainty:
        terms["uncertainty"] = uncertainty_loss(out["p_what"], m)
    if weights.rotation and out_rotated is not None:
        terms["rotation"] = rotation_loss(out["p_what"], out_rotated["p_what"], m)
    total = sum(getattr(weights, name) * value for name, value in terms.items())
    return total, {name: float(value.detach()) for name, value in terms.items()}
