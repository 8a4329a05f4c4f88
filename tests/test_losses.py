"""Each loss against a hand-computed value, with masks and not-sure labels."""

from __future__ import annotations

import math

import pytest
import torch

from idenet_train.losses import (
    LossInputs,
    LossWeights,
    future_targets,
    prior_loss,
    rotation_loss,
    total_loss,
    traj_loss,
    uncertainty_loss,
    when_loss,
    when_targets,
    whether_loss,
)


def test_loss_weights_default_to_the_papers_appendix():
    w = LossWeights()
    assert (w.whether, w.when, w.traj, w.prior, w.uncertainty, w.rotation) == (0.233, 0.233, 0.007, 0.233, 0.007, 0.023)


def test_whether_loss_is_bce_over_labelled_pairs_only():
    p = torch.tensor([0.8, 0.4, 0.01])
    labels = torch.tensor([1, 0, -100])
    expected = -(math.log(0.8) + math.log(0.6)) / 2
    assert whether_loss(p, labels).item() == pytest.approx(expected, rel=1e-6)


def test_whether_loss_is_zero_when_every_pair_is_not_sure():
    assert whether_loss(torch.tensor([0.3]), torch.tensor([-100])).item() == 0.0


def test_when_targets_cover_the_inclusive_window_and_nothing_for_negatives():
    t = when_targets(torch.tensor([1, -1]), torch.tensor([2, -1]), 4)
    assert t.tolist() == [[0, 1, 1, 0], [0, 0, 0, 0]]


def test_when_loss_averages_bce_over_valid_steps_of_labelled_pairs():
    p = torch.tensor([[0.9, 0.2, 0.5], [0.1, 0.3, 0.0], [0.7, 0.7, 0.7]])
    mask = torch.tensor([[True, True, True], [True, True, False], [True, True, True]])
    start, end = torch.tensor([0, -1, 0]), torch.tensor([0, -1, 2])
    whether = torch.tensor([1, 0, -100])  # the third pair is not sure: ignored
    steps = [-math.log(0.9), -math.log(0.8), -math.log(0.5), -math.log(0.9), -math.log(0.7)]
    assert when_loss(p, start, end, whether, mask).item() == pytest.approx(sum(steps) / 5, rel=1e-6)


def test_future_targets_are_displacements_valid_only_inside_the_pair():
    pos = torch.zeros(1, 4, 2, 2)
    pos[0, :, 0, 0] = torch.tensor([0.0, 1.0, 3.0, 6.0])  # agent 0 x
    target, valid = future_targets(pos, torch.tensor([[True, True, True, False]]), horizon=2)
    assert target[0, 0, 0, :, 0].tolist() == [1.0, 3.0]  # from t=0: +1, +3
    assert target[0, 1, 0, :, 0].tolist() == [2.0, 5.0]
    assert valid[0].tolist() == [[True, True], [True, False], [False, False], [False, False]]


def test_traj_loss_is_mean_squared_error_per_agent_over_valid_horizons():
    pos = torch.zeros(1, 3, 2, 2)
    pos[0, :, 1, 1] = torch.tensor([0.0, 2.0, 4.0])  # agent 1 moves 2 per step in y
    future = torch.zeros(1, 3, 2, 1, 2)  # predicts no motion, horizon 1
    mask = torch.ones(1, 3, dtype=torch.bool)
    # valid (t, j): t=0 and t=1; squared error summed over agents: 4 each; per agent: 4 / 2
    assert traj_loss(future, pos, mask).item() == pytest.approx(2.0)


def test_prior_loss_is_the_negative_entropy_of_the_mean_type_distribution():
    p = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.2, 0.2, 0.6]]])
    mask = torch.tensor([[True, True, False]])  # the third step is padding
    expected = 2 * 0.5 * math.log(0.5)  # mean over valid steps is [0.5, 0.5, 0]
    assert prior_loss(p, mask).item() == pytest.approx(expected, abs=1e-6)


def test_prior_loss_is_minimal_at_the_uniform_mean():
    p = torch.eye(3).unsqueeze(0)
    assert prior_loss(p, torch.ones(1, 3, dtype=torch.bool)).item() == pytest.approx(-math.log(3), abs=1e-6)


def test_uncertainty_loss_is_mean_step_entropy():
    p = torch.tensor([[[1.0, 0.0, 0.0], [1 / 3, 1 / 3, 1 / 3], [0.5, 0.5, 0.0]]])
    mask = torch.tensor([[True, True, False]])
    assert uncertainty_loss(p, mask).item() == pytest.approx(math.log(3) / 2, abs=1e-6)


def test_rotation_loss_is_mse_over_valid_steps_and_types():
    p1 = torch.tensor([[[1.0, 0.0], [0.5, 0.5]]])
    p2 = torch.tensor([[[0.0, 1.0], [0.0, 0.0]]])
    mask = torch.tensor([[True, False]])
    assert rotation_loss(p1, p2, mask).item() == pytest.approx(1.0)


def test_total_loss_weights_terms_and_skips_zero_weights():
    B, T, C, k = 2, 3, 3, 5
    out = {
        "p_whether": torch.tensor([0.5, 0.5]),
        "p_when": torch.full((B, T), 0.5),
        "p_what": torch.full((B, T, C), 1 / 3),
        "future": torch.zeros(B, T, 2, k, 2),
        "x": torch.zeros(B, T, 2, 6),
    }
    batch = LossInputs(
        torch.ones(B, T, dtype=torch.bool), torch.tensor([1, 0]), torch.tensor([0, -1]), torch.tensor([1, -1])
    )
    total, terms = total_loss(out, out, batch, LossWeights(prior=0.0))
    assert "prior" not in terms
    expected = 0.233 * math.log(2) * 2 + 0.007 * 0.0 + 0.007 * math.log(3) + 0.023 * 0.0
    assert total.item() == pytest.approx(expected, rel=1e-5)
