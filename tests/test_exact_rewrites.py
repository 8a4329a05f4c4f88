"""The fast forms of the path features and the two-agent attention compute what their definitions say.

The path features compare every step of one car with every step of the other. They are computed block by
block (memory O(T)), and the next meeting step is found with a scan instead of a [T, T] minimum; the
attention of two tokens is a sigmoid instead of a softmax. Each is checked here against its plain
definition, and the exported graph against torch on a pair long enough to need several blocks.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the model needs torch (pip install 'idenet[train]')")

import torch.nn.functional as F  # noqa: E402

import idenet_train.features as features_module  # noqa: E402
from idenet_train.features import path_features  # noqa: E402
from idenet_train.model import Attention, ModelConfig  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
EXCLUDED = 1e6


def _standing_and_driving(B: int = 3, T: int = 40) -> tuple[torch.Tensor, torch.Tensor]:
    """Positions [B,T,2,2] with stretches where a car stands (equal arc lengths: ties) and padded ends."""
    g = torch.Generator().manual_seed(3)
    pos = torch.cumsum(torch.randn(B, T, 2, 2, generator=g), dim=1) * 0.7
    pos[:, :, 1] += pos[:, :1, 0] - pos[:, :1, 1] + 1.0  # both start 1.4 m apart
    pos[:, :4] = pos[:, :1].clone()  # and stand for 4 steps: 16 first meetings of summed way 0
    pos[:, 5:15, 0] = pos[:, 5:6, 0]  # car 0 stands for 10 steps
    pos[:, 20:30, 1] = pos[:, 20:21, 1]
    mask = torch.ones(B, T, dtype=torch.bool)
    mask[1, 31:] = False
    mask[2, 12:] = False
    return pos, mask


def _inputs(pos: torch.Tensor, mask: torch.Tensor):
    invalid = (~mask).float() * EXCLUDED
    step = (pos[:, 1:] - pos[:, :-1]).norm(dim=-1)
    arc = torch.cat([torch.zeros_like(step[:, :1]), step], dim=1).cumsum(dim=1)
    return pos[..., 0], pos[..., 1], invalid, arc


def test_pair_reductions_in_blocks_equal_the_flattened_minimum_bit_for_bit():
    pos, mask = _standing_and_driving()
    x, y, invalid, arc = _inputs(pos, mask)
    B, T = mask.shape
    radius2 = torch.tensor([[9.0], [9.0], [0.0]])  # the last pair never comes that close: no first meeting
    # the definition: every step of car 0 against every step of car 1 at once, padding as a penalty
    d2 = (x[:, :, 0:1] - x[:, None, :, 1]).square() + (y[:, :, 0:1] - y[:, None, :, 1]).square()
    d2 = d2 + invalid.unsqueeze(2) + invalid.unsqueeze(1)
    far = (d2 >= radius2.unsqueeze(2)).float() * EXCLUDED
    cost = (arc[:, :, 0].unsqueeze(2) + arc[:, :, 1].unsqueeze(1) + far).view(B, T * T)
    first, least = cost.argmin(dim=1), cost.amin(dim=1)
    found = least < EXCLUDED
    assert found.tolist() == [True, True, False]
    assert (cost == least.unsqueeze(1)).sum(dim=1)[:2].min() > 1  # ties, which must resolve the same way
    for rows in (1, 7, T, 10 * T):  # blocks of 1 step, of 7 (a ragged last block), one block, more than needed
        gap2, best, index = features_module._pair_reductions(x, y, invalid, arc, radius2, rows * B * T)
        valid = mask.unsqueeze(-1).expand(B, T, 2)
        assert torch.equal(gap2[valid], torch.stack([d2.amin(dim=2), d2.amin(dim=1)], dim=-1)[valid])
        assert (gap2[~valid] >= EXCLUDED).all()
        assert torch.equal(best, torch.where(found, least, math.inf))
        assert torch.equal(index[found], torch.stack([first // T, first % T], dim=1)[found])


def test_next_meeting_arc_is_the_least_arc_length_of_a_meeting_step_at_or_after_each_step():
    g = torch.Generator().manual_seed(5)
    arc = torch.rand(4, 30, 2, generator=g).cumsum(dim=1)
    meets = torch.rand(4, 30, 2, generator=g) < 0.2
    meets[3] = False  # a pair whose paths never meet
    got = features_module._next_meeting_arc(arc, meets)
    later = torch.arange(30).view(1, 30) >= torch.arange(30).view(30, 1)  # [t, u]: u at or after t
    for b in range(4):
        for a in range(2):
            allowed = later & meets[b, :, a].view(1, 30)
            expected = torch.where(allowed, arc[b, :, a].view(1, 30), torch.tensor(math.inf)).amin(dim=1)
            expected = torch.where(expected.isinf(), torch.tensor(EXCLUDED), expected)
            assert torch.equal(got[b, :, a], expected)


def test_path_features_do_not_depend_on_the_block_size(monkeypatch: pytest.MonkeyPatch):
    cfg = ModelConfig(path_features=True, window_features=True, conflict_radius_m=3.0)
    pos, mask = _standing_and_driving()
    vel = torch.ones_like(pos)
    whole = path_features(pos, vel, mask, cfg)
    monkeypatch.setattr(features_module, "_PAIR_BLOCK_ELEMENTS", 3 * 3 * 40)  # blocks of 3 steps
    assert torch.equal(path_features(pos, vel, mask, cfg), whole)


@pytest.mark.parametrize("training", [False, True])
def test_two_token_attention_is_the_softmax_attention(training: bool):
    torch.manual_seed(0)
    attention = Attention(ModelConfig(hidden=32, heads=4, dropout=0.0)).train(training)
    x = torch.randn(50, 2, 32) * 3
    N, L, H = x.shape
    q, k, v = attention.qkv(x).view(N, L, 3, 4, 8).permute(2, 0, 3, 1, 4)
    softmax = attention.out(F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(N, L, H))
    assert (attention(x) - softmax).abs().max().item() < 1e-5


@pytest.mark.parametrize("training", [False, True])
def test_two_token_attention_over_every_step_at_once_is_each_step_alone_bit_for_bit(training: bool):
    """The spatial block hands [B, T, 2, H] to the attention without a reshape (fewer graph nodes); the
    result, and in training the dropout draws, are those of the [B * T, 2, H] form."""
    attention = Attention(ModelConfig(hidden=32, heads=4, dropout=0.3)).train(training)
    x = torch.randn(5, 7, 2, 32, generator=torch.Generator().manual_seed(1)) * 3
    torch.manual_seed(2)
    steps = attention(x.reshape(35, 2, 32)).view(5, 7, 2, 32)
    torch.manual_seed(2)
    assert torch.equal(attention(x), steps)


def test_two_token_attention_drops_each_heads_weight_on_a_key_as_a_whole_in_training():
    torch.manual_seed(0)
    attention = Attention(ModelConfig(hidden=32, heads=4, dropout=0.5)).train()
    with torch.no_grad():  # v is the token itself: token 0 all ones, token 1 all zeros
        attention.qkv.weight[64:] = torch.eye(32)
        attention.qkv.bias[64:] = 0.0
    x = torch.stack([torch.ones(500, 32), torch.zeros(500, 32)], dim=1)
    y = attention._two_tokens(x).view(500, 2, 4, 8)  # [N, query, head, lane]: 2 x weight on key 0, or 0
    assert torch.equal(y, y[..., :1].expand_as(y))  # one draw for all lanes of a head
    dropped = (y[..., 0] == 0).float().mean().item()
    assert 0.45 < dropped < 0.55
    assert not torch.equal(attention._two_tokens(x), attention._two_tokens(x))
    attention.eval()
    assert torch.equal(attention(x), attention(x))


def test_exported_graph_runs_pairs_of_several_blocks_as_torch_does_in_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    pytest.importorskip("onnx", reason="export needs onnx (pip install 'idenet[train]')")
    from idenet_export.onnx_export import TagGraph, to_onnx, write_atomic
    from idenet_export.parity import random_batch

    from idenet_infer import Tagger
    from idenet_train.checkpoint import Checkpoint
    from idenet_train.model import PRESETS, IDENet, extra_inputs

    torch.manual_seed(0)
    inputs = extra_inputs(PRESETS["small"])
    cfg = ModelConfig(hidden=16, heads=2, blocks=1, pos_scale=20.0, vel_scale=5.0, conflict_radius_m=None, **inputs)
    model = IDENet(cfg).eval()
    tagger = Tagger(write_atomic(to_onnx(Checkpoint(model, ["a", "b", "c"])), tmp_path / "m.onnx"))
    T = 1600  # 2 x 1600 x 1600 elements: two blocks in the graph
    assert features_module._PAIR_BLOCK_ELEMENTS < 2 * T * T <= 2 * features_module._PAIR_BLOCK_ELEMENTS
    raw, mask = random_batch(np.random.default_rng(2), 2, T)
    got = tagger.run(raw, mask)
    monkeypatch.setattr(features_module, "_PAIR_BLOCK_ELEMENTS", 2 * T * T)  # torch: one block
    with torch.no_grad():
        expected = [t.numpy() for t in TagGraph(model)(torch.from_numpy(raw), torch.from_numpy(mask))]
    np.testing.assert_allclose(got[0], expected[0], atol=1e-5)
    np.testing.assert_allclose(got[1][mask], expected[1][mask], atol=1e-5)
    np.testing.assert_allclose(got[2][mask], expected[2][mask], atol=1e-5)


def test_a_ten_minute_pair_tags_in_a_fraction_of_the_quadratic_memory():
    """6,000 common steps: one [T, T] float tensor alone is 144 MB, and the 5298a8e graph peaked at 736 MB."""
    script = "from tests.bench.test_bench_long_pair import measure; import json; print(json.dumps(measure(10)))"
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, check=True)
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    assert figures["frames"] == 6000
    assert figures["peak_rss_mb"] - figures["rss_before_mb"] < 144
