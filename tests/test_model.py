"""The network's contracts: shapes, masks, symmetries, padding invariance, causality, config checks."""

from __future__ import annotations

import pytest
import torch

from idenet_train.model import VARIANTS, IDENet, ModelConfig, preprocess

torch.manual_seed(0)


def _model(variant: str = "mixed", **kw) -> IDENet:
    torch.manual_seed(0)
    cfg = ModelConfig(variant=variant, hidden=32, heads=4, blocks=2, pos_scale=20.0, vel_scale=5.0, **kw)
    return IDENet(cfg).eval()


def _raw(B: int, T: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(1)
    raw = torch.randn(B, T, 2, 6, generator=g)
    raw[..., :2] = raw[..., :2] * 10 + 500.0  # recording coordinates far from the origin
    return raw


@pytest.mark.parametrize("variant", VARIANTS)
def test_outputs_have_documented_shapes_and_padded_steps_have_zero_when(variant):
    model = _model(variant)
    mask = torch.ones(3, 9, dtype=torch.bool)
    mask[1, 6:] = False
    out = model(_raw(3, 9), mask, torch.tensor([0.1, 1.0, 2.0]))
    assert out["p_whether"].shape == (3,)
    assert out["p_when"].shape == (3, 9)
    assert out["p_what"].shape == (3, 9, 3)
    assert out["future"].shape == (3, 9, 2, 5, 2)
    assert torch.allclose(out["p_what"].sum(-1), torch.ones(3, 9), atol=1e-6)
    assert out["p_when"][1, 6:].abs().max().item() == 0.0


@pytest.mark.parametrize("variant", VARIANTS)
def test_swapping_agents_leaves_pair_outputs_unchanged(variant):
    model = _model(variant)
    raw, mask = _raw(2, 8), torch.ones(2, 8, dtype=torch.bool)
    a = model(raw, mask)
    b = model(raw.flip(2), mask)
    for key in ("p_whether", "p_when", "p_what"):
        assert (a[key] - b[key]).abs().max().item() < 1e-5
    assert (a["future"] - b["future"].flip(2)).abs().max().item() < 1e-5  # per-agent outputs swap


@pytest.mark.parametrize("variant", VARIANTS)
def test_outputs_do_not_change_when_batched_with_longer_pairs(variant):
    model = _model(variant)
    short = _raw(1, 7)
    alone = model(short, torch.ones(1, 7, dtype=torch.bool))
    batch = torch.cat([torch.cat([short, torch.zeros(1, 13, 2, 6)], 1), _raw(1, 20)])
    mask = torch.ones(2, 20, dtype=torch.bool)
    mask[0, 7:] = False
    padded = model(batch, mask)
    assert (alone["p_whether"][0] - padded["p_whether"][0]).abs().item() < 1e-5
    for key in ("p_when", "p_what", "future"):
        assert (alone[key][0] - padded[key][0, :7]).abs().max().item() < 1e-5


@pytest.mark.parametrize("variant", VARIANTS)
def test_predictor_is_causal_in_its_input(variant):
    model = _model(variant)
    raw, mask = _raw(1, 12), torch.ones(1, 12, dtype=torch.bool)
    out = model(raw, mask)
    x = out["x"].clone()
    x[:, 8] += 3.0  # change step 8 only
    changed = model.predict(x, mask, out["p_when"], out["p_what"])
    assert (changed[:, :8] - out["future"][:, :8]).abs().max().item() < 1e-6
    assert (changed[:, 8] - out["future"][:, 8]).abs().max().item() > 1e-4


def test_preprocessing_centres_on_the_first_positions_and_scales():
    cfg = ModelConfig(pos_scale=2.0, vel_scale=4.0)
    raw = torch.zeros(1, 2, 2, 6)
    raw[0, 0, 0, :2] = torch.tensor([10.0, 0.0])
    raw[0, 0, 1, :2] = torch.tensor([14.0, 0.0])
    raw[0, 1, :, 2] = 8.0
    x = preprocess(raw, cfg)
    assert x[0, 0, :, 0].tolist() == [-1.0, 1.0]  # origin at 12, scaled by 2
    assert x[0, 1, :, 2].tolist() == [2.0, 2.0]
    rotated = preprocess(raw, cfg, torch.tensor([torch.pi / 2]))
    assert rotated[0, 0, 0, 1].item() == pytest.approx(-1.0, abs=1e-6)  # (-1, 0) -> (0, -1)


def test_rotation_of_the_input_is_the_angle_argument():
    model = _model()
    raw, mask = _raw(1, 6), torch.ones(1, 6, dtype=torch.bool)
    x = model.tag(raw, mask, torch.tensor([0.7]))["x"]
    assert torch.allclose(x[..., :2].norm(dim=-1), model.tag(raw, mask)["x"][..., :2].norm(dim=-1), atol=1e-5)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"variant": "gru"}, "unknown variant"), ({"hidden": 30, "heads": 4}, "divisible by heads")],
)
def test_invalid_configs_are_rejected_with_a_clear_message(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ModelConfig(**kwargs)
