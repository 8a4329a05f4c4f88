"""IDE-Net: a shared spatial-temporal encoder, the whether/when/what heads and the trajectory predictor.

Notation follows the paper. A batch holds B pairs of T steps; each step has the two agents' raw features
(:data:`idenet_infer.pairs.FEATURES`, recording coordinates) and a validity mask (pairs are padded at
the end). The preprocessing (coordinate invariance, orientation, rotation normalization, the extra inputs;
:mod:`idenet_train.features`) is part of the model so that the exported ONNX graph reads raw coordinates:
there is exactly one implementation of it. This module is the network.

    X = preprocess(raw)                              # [B, T, 2, F]
    Z = ST-Block^L(embed(X))                         # [B, T, 2, H], non-causal
    h_t = mean over agents of Z_t                    # pair feature per step
    p_when_t = sigmoid(MLP(h_t)),  p_what_t = softmax(MLP(h_t)),  p_whether = sigmoid(MLP(pool_t h_t))
    fused_t = (1 - p_when_t) g_0(Y_t) + p_when_t sum_c p_what_t,c g_c(Y_t),  Y = causal ST-Block^L(embed(X))
    future_t = MLP(fused_t)                          # next k positions of both agents
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from idenet_train.features import (
    AHEAD_FEATURES,
    KINEMATIC_FEATURES,
    KINEMATIC_TYPE_FEATURES,
    PATH_FEATURES,
    RELATIVE_FEATURES,
    STOP_FEATURES,
    WINDOW_FEATURES,
    kinematic_signature,
    preprocess,
)

VARIANTS = ("mixed", "lstm", "transformer")


@dataclass
class ModelConfig:
    """Architecture and preprocessing; saved in every checkpoint and the ONNX metadata."""

    variant: str = "mixed"  # "mixed" (Transformer across agents, then LSTM), "lstm", "transformer"
    hidden: int = 64
    heads: int = 4
    blocks: int = 2
    dropout: float = 0.01
    n_types: int = 3
    horizon: int = 5  # k future steps predicted at every step
    # Preprocessing (paper section "Data Preprocessing"); the scales are fitted on the training set.
    coordinate_invariance: bool = True  # origin at the mean of the two agents' initial positions
    normalization: str = "rotation"  # "rotation": divide by sqrt(E[(x^2+y^2)/2]); "zscore": per axis
    pos_scale: float = 1.0
    vel_scale: float = 1.0
    pos_mean: list[float] = field(default_factory=lambda: [0.0, 0.0])  # zscore ablation only
    pos_std: list[float] = field(default_factory=lambda: [1.0, 1.0])
    # Also give each agent the other's relative position, relative velocity and their distance (after the
    # same rotation and scaling): the interaction geometry a small model would otherwise have to learn.
    relative_features: bool = False
    # Also give each agent the other's position in its own heading frame (ahead, left), scaled like positions:
    # a waiting car's front zone (the stop rule, docs/LABELS.md rule 1) is a fixed box in that frame.
    ahead_features: bool = False
    # Also give each agent the geometry of the pair's paths over the whole pair (non-causal, so the trajectory
    # predictor never reads them): how far it still has to drive to the next point where its path meets the
    # other's, and how far it is from the other's path, both in metres clipped at path_horizon_m.
    path_features: bool = False
    # Paths "meet" closer than this; None: the sum of the two cars' half widths (raw "width"), as the TTC rule.
    conflict_radius_m: float | None = 2.0
    path_horizon_m: float = 50.0
    path_horizon_s: float = 10.0
    # Also give both agents the time-to-collision rule's reading of that geometry (needs path_features): the
    # pair's TTC interval at every step and whether the step lies in the rule's window (docs/LABELS.md, rule 2),
    # with the rule's distances. The network still decides which pairs and windows count.
    window_features: bool = False
    # Also give each agent what a waiting car shows without a map (docs/LABELS.md, rule 1, read map-free): whether
    # it stands, how long its standstill lasts, whether the other car is in the box ahead of it where the rule's
    # front zone would lie (the rule's stop reach plus the zone's depth, the zone's width), the other's distance
    # to that box, and whether it stands longer than the rule's stop_positive_s while the other enters the box.
    stop_features: bool = False
    # Read the what-types off the causal motion encoder (the trajectory predictor's, own and the pair's motion up
    # to t) instead of the interaction encoder: types then describe motion, not the rule inputs.
    types_from_motion: bool = False
    # Read the what-types off the two cars' motion alone (:func:`kinematic_signature`: each car's speed and
    # acceleration, slower car first, and their relative and closing speeds, over about 1.6 s
    # around the step) through a small convolution, never positions or the rule inputs: types describe how
    # the two cars move, cannot become distance bands, and are mirror- and rotation-invariant by construction.
    types_from_kinematics: bool = False
    # Calibration of p_whether on every pair (Platt scaling fitted on validation after training):
    # p = sigmoid(whether_scale * logit + whether_bias).
    whether_scale: float = 1.0
    whether_bias: float = 0.0
    # Then an isotonic map of that probability, fitted on the same pairs (where Platt's sigmoid is the wrong
    # shape: the middle of the range ran 0.07-0.10 under its positive rate): piecewise linear through these
    # knots (increasing probabilities, knots[0] = 0, knots[-1] = 1) to these values; empty: Platt alone.
    whether_knots: list[float] = field(default_factory=list)
    whether_values: list[float] = field(default_factory=list)
    # The pair interacts when the calibrated p_whether exceeds this (set on validation to the cut of the best
    # every-pair F1; 0.5 maximises accuracy, not F1). It travels in the ONNX metadata as thresholds.whether.
    whether_threshold: float = 0.5
    # The type logits are divided by this before the softmax (set after training, evaluate.fit_what_temperature):
    # a head trained to confident types has logits in the thousands, where float32 rounding of its input
    # alone moves a probability near a type boundary by 1e-4; the argmax, the type, never changes.
    what_temperature: float = 1.0
    # Added to the when head's logit; set after training on the validation split (evaluate.fit_when_offset)
    # so that windows read at the fixed threshold p_when > 0.5 score best there.
    when_offset: float = 0.0

    @property
    def causal_input_size(self) -> int:
        """Features per agent and step that depend only on that step (the trajectory predictor's input)."""
        return (
            KINEMATIC_FEATURES
            + (RELATIVE_FEATURES if self.relative_features else 0)
            + (AHEAD_FEATURES if self.ahead_features else 0)
        )

    @property
    def input_size(self) -> int:
        """Features per agent and step after preprocessing: the causal ones, then the path features."""
        path = (PATH_FEATURES + (WINDOW_FEATURES if self.window_features else 0)) if self.path_features else 0
        return self.causal_input_size + path + (STOP_FEATURES if self.stop_features else 0)

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; choose one of {', '.join(VARIANTS)}")
        if self.hidden % self.heads:
            raise ValueError(f"hidden ({self.hidden}) must be divisible by heads ({self.heads})")
        if self.window_features and not self.path_features:
            raise ValueError("window_features needs path_features")
        if self.types_from_motion and self.types_from_kinematics:
            raise ValueError("choose one of types_from_motion and types_from_kinematics")

    def to_dict(self) -> dict:
        return asdict(self)

    def unfitted(self) -> ModelConfig:
        """This config with everything fitted on validation after training (:data:`FITTED_AFTER_TRAINING`)
        back at its default: a model trained further is fitted afresh."""
        default = ModelConfig()
        return replace(self, **{name: getattr(default, name) for name in FITTED_AFTER_TRAINING})


#: The fields ``train.finalize`` fits on validation after the last epoch.
FITTED_AFTER_TRAINING = (
    "whether_scale",
    "whether_bias",
    "whether_knots",
    "whether_values",
    "whether_threshold",
    "what_temperature",
    "when_offset",
)


PRESETS: dict[str, ModelConfig] = {
    # CPU budget: a few minutes per epoch on all five scenarios, 1 thread; what each extra input adds at equal
    # budget is docs/RESULTS.md's input ablation
    "small": ModelConfig(
        hidden=32,
        heads=4,
        blocks=1,
        relative_features=True,
        ahead_features=True,
        path_features=True,
        window_features=True,
        stop_features=True,
        types_from_kinematics=True,
        conflict_radius_m=None,
    ),
    "paper": ModelConfig(hidden=384, heads=16, blocks=2),
}


#: The inputs beyond the paper's raw features, by config flag, with the names reports give them.
EXTRA_INPUTS = {
    "relative_features": "relative",
    "ahead_features": "ahead",
    "path_features": "path",
    "window_features": "window",
    "stop_features": "stop",
}


def extra_inputs(cfg: ModelConfig) -> dict[str, bool]:
    """The extra-input flags of ``cfg`` (to build another config with the same inputs)."""
    return {flag: getattr(cfg, flag) for flag in EXTRA_INPUTS}


class KinematicTypes(nn.Module):
    """The what head of ``types_from_kinematics``: two convolutions over time of :func:`kinematic_signature`
    (9 steps each, about 1.6 s in all, centred on the step) and a linear map to the type logits. Padded
    steps read as zeros at every layer, exactly as the convolution's own padding beyond a pair's end."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        H = cfg.hidden
        self.conv1 = nn.Conv1d(KINEMATIC_TYPE_FEATURES, H, 9, padding=4)
        self.conv2 = nn.Conv1d(H, H, 9, padding=4)
        self.out = nn.Linear(H, cfg.n_types)

    def forward(self, signature: Tensor, mask: Tensor) -> Tensor:
        """Type logits [B,T,C] from ``signature`` [B,T,6] (zero on padded steps) and validity ``mask`` [B,T]."""
        valid = mask.to(signature.dtype).unsqueeze(1)  # [B,1,T]
        h = F.gelu(self.conv1(signature.transpose(1, 2))) * valid
        h = F.gelu(self.conv2(h))
        return self.out(h.transpose(1, 2))


def piecewise_linear(x: Tensor, knots: Tensor, values: Tensor) -> Tensor:
    """The polyline through (``knots``, ``values``) [K] at ``x`` (any shape), constant outside the knots:
    ``values_0 + sum_k (values_k+1 - values_k) clamp((x - knots_k) / (knots_k+1 - knots_k), 0, 1)``, a sum
    of K - 1 ramps (no search, so the exported graph needs no loop)."""
    ramp = ((x.unsqueeze(-1) - knots[:-1]) / (knots[1:] - knots[:-1])).clamp(0, 1)
    return values[0] + (ramp * (values[1:] - values[:-1])).sum(dim=-1)


class Attention(nn.Module):
    """Multi-head self-attention over the token axis of [N, L, H]; ``allowed`` [N or 1, L, L] masks keys.
    Two tokens without a mask (the two agents) take any leading axes, [..., 2, H] (:meth:`_two_tokens`)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.heads = cfg.heads
        self.qkv = nn.Linear(cfg.hidden, 3 * cfg.hidden)
        self.out = nn.Linear(cfg.hidden, cfg.hidden)
        self.dropout = cfg.dropout

    def forward(self, x: Tensor, allowed: Tensor | None = None) -> Tensor:
        if x.shape[-2] == 2 and allowed is None:
            return self.out(self._two_tokens(x))
        N, L, H = x.shape
        q, k, v = self.qkv(x).view(N, L, 3, self.heads, H // self.heads).permute(2, 0, 3, 1, 4)
        mask = None if allowed is None else allowed.unsqueeze(1)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=self.dropout if self.training else 0)
        return self.out(y.transpose(1, 2).reshape(N, L, H))

    def _two_tokens(self, x: Tensor) -> Tensor:
        """The attention of two tokens (the two agents): a softmax over two keys is the sigmoid of the score
        difference, ``y = v_1 + sigmoid((q.k_0 - q.k_1) / sqrt(d)) (v_0 - v_1)``; no [2, 2] score matrices.

        Heads stay side by side on the last axis: one matmul with a 0/1 block per head sums each head's
        products and spreads the sum over that head's lanes (then the 1/sqrt(d), which onnxruntime folds into
        the matmul), so every broadcast is over tokens. ``x`` is [..., 2, H] (any leading axes: the spatial
        block passes [B, T, 2, H] without a reshape), and the sizes are the module's, not read from ``x``, so
        the export holds the block as a constant.
        """
        H = self.qkv.in_features
        d = H // self.heads
        q, k, v = self.qkv(x).split(H, dim=-1)  # [..., 2, H] each, heads side by side
        lane = torch.arange(H, device=x.device) // d
        same_head = (lane.unsqueeze(0) == lane.unsqueeze(1)).to(x.dtype)  # [H, H]
        k0, k1, v0, v1 = k[..., :1, :], k[..., 1:, :], v[..., :1, :], v[..., 1:, :]
        w0 = torch.sigmoid((q * (k0 - k1)) @ same_head / math.sqrt(d))  # [..., 2, H]: each query's weight on key 0
        if self.training and self.dropout > 0:  # as attention dropout: each (query, head, key) weight, all lanes
            keep = F.dropout(x.new_ones(2, *x.shape[:-1], self.heads), self.dropout).repeat_interleave(d, dim=-1)
            return keep[0] * w0 * v0 + keep[1] * (1 - w0) * v1
        return v1 + w0 * (v0 - v1)


class TransformerLayer(nn.Module):
    """Pre-norm Transformer layer: x + Attn(LN x), then x + MLP(LN x), GELU."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(cfg.hidden), nn.LayerNorm(cfg.hidden)
        self.attn = Attention(cfg)
        self.mlp = mlp(cfg.hidden, 4 * cfg.hidden, cfg.hidden, cfg.dropout)

    def forward(self, x: Tensor, allowed: Tensor | None = None) -> Tensor:
        x = x + self.attn(self.ln1(x), allowed)
        return x + self.mlp(self.ln2(x))


def mlp(d_in: int, d_hidden: int, d_out: int, dropout: float) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(d_hidden, d_out))


def mean_of_agents(z: Tensor) -> Tensor:
    """The two agents' mean of [B, T, 2, H]: ``(z_1 + z_2) / 2``, bit for bit ``z.mean(dim=2)`` in torch, but
    exported as two slices and an add, which onnxruntime runs about 3 % of the network faster than its
    ReduceMean over the strided agent axis (docs/BENCHMARKS.md)."""
    return (z[:, :, 0] + z[:, :, 1]) * 0.5


def reverse_valid(x: Tensor, lengths: Tensor) -> Tensor:
    """Reverse each sequence of [N, T, H] inside its valid length, leaving the padding in place.

    This makes a backward LSTM padding-invariant without packed sequences (which ONNX lacks).
    """
    T = x.shape[1]
    t = torch.arange(T, device=x.device).unsqueeze(0)
    idx = torch.where(t < lengths.unsqueeze(1), lengths.unsqueeze(1) - 1 - t, t)
    return x.gather(1, idx.unsqueeze(-1).expand_as(x))


class TemporalLSTM(nn.Module):
    """LSTM over time for every agent: bidirectional (non-causal) or forward only (causal)."""

    def __init__(self, cfg: ModelConfig, causal: bool) -> None:
        super().__init__()
        self.causal = causal
        size = cfg.hidden if causal else cfg.hidden // 2
        self.forward_lstm = nn.LSTM(cfg.hidden, size, batch_first=True)
        self.backward_lstm = None if causal else nn.LSTM(cfg.hidden, cfg.hidden - size, batch_first=True)
        self.ln = nn.LayerNorm(cfg.hidden)

    def forward(self, z: Tensor, lengths: Tensor) -> Tensor:
        B, T, A, H = z.shape
        normed = self.ln(z)
        seq = normed.permute(0, 2, 1, 3).reshape(B * A, T, H)  # sequence b * A + a: agent a of pair b
        out, _ = self.forward_lstm(seq)
        if self.backward_lstm is not None:
            agent_lengths = lengths.repeat_interleave(A)
            back, _ = self.backward_lstm(reverse_valid(seq, agent_lengths))
            out = torch.cat([out, reverse_valid(back, agent_lengths)], dim=-1)
        out = out.view(B, A, T, H).permute(0, 2, 1, 3)  # [B, T, A, H]
        exporting = torch.onnx.is_in_onnx_export() and self.backward_lstm is not None
        if exporting and self.forward_lstm.hidden_size == self.backward_lstm.hidden_size:
            out = OnnxBidirectionalLSTM.apply(out, normed, lengths, *onnx_lstm_weights(self))
        return z + out


def onnx_lstm_weights(temporal: TemporalLSTM) -> tuple[Tensor, Tensor, Tensor]:
    """The two directions' weights as one bidirectional ONNX LSTM takes them: W [2,4h,in], R [2,4h,h],
    B [2,8h], gates reordered from torch's (input, forget, cell, output) to ONNX's (input, output, forget,
    cell)."""

    def onnx_gates(w: Tensor) -> Tensor:
        i, f, g, o = w.chunk(4, dim=0)
        return torch.cat([i, o, f, g], dim=0)

    lstms = (temporal.forward_lstm, temporal.backward_lstm)
    w = torch.stack([onnx_gates(m.weight_ih_l0) for m in lstms])
    r = torch.stack([onnx_gates(m.weight_hh_l0) for m in lstms])
    b = torch.stack([torch.cat([onnx_gates(m.bias_ih_l0), onnx_gates(m.bias_hh_l0)]) for m in lstms])
    return w, r, b


class OnnxBidirectionalLSTM(torch.autograd.Function):
    """The export of :class:`TemporalLSTM`'s two directions as one ONNX LSTM node: ``direction``
    bidirectional with each sequence's valid length (``sequence_lens``), which runs the backward direction
    from each sequence's last valid step, exactly as :func:`reverse_valid` around a forward LSTM does. In
    torch it returns ``out``, the two directions computed as above; in the graph the node replaces them and
    the reversals (one LSTM call instead of two, no gathers: about 6 % of the network, outputs identical;
    docs/BENCHMARKS.md). The node reads the normed input [B, T, A, H] and writes [B, T, A, H] itself, with
    the sequences in the same order (b * A + a): the transposes and reshapes around it have constant
    shapes, none computed from the batch's size."""

    @staticmethod
    def forward(ctx, out: Tensor, normed: Tensor, lengths: Tensor, w: Tensor, r: Tensor, b: Tensor) -> Tensor:
        return out

    @staticmethod
    def symbolic(g, out, normed, lengths, w, r, b):  # torch.onnx builds the node through g
        agents = 2  # a sample is a pair
        hidden, inputs = w.type().sizes()[1] // 4, w.type().sizes()[2]

        def const(*values: int):
            return g.op("Constant", value_t=torch.tensor(values, dtype=torch.long))

        x = g.op("Transpose", normed, perm_i=[1, 0, 2, 3])  # [T, B, A, in]: ONNX LSTMs are time-major
        x = g.op("Reshape", x, const(0, -1, inputs))  # [T, B * A, in]
        per_agent = g.op("Expand", g.op("Unsqueeze", lengths, const(1)), const(1, agents))  # [B, A]
        y, _, _ = g.op(
            "LSTM",
            x,
            w,
            r,
            b,
            g.op("Cast", g.op("Reshape", per_agent, const(-1)), to_i=6),
            direction_s="bidirectional",
            hidden_size_i=hidden,
            outputs=3,
        )
        y = g.op("Reshape", y, const(0, 0, -1, agents, hidden))  # [T, 2, B * A, h] -> [T, 2, B, A, h]
        y = g.op("Transpose", y, perm_i=[2, 0, 3, 1, 4])  # [B, T, A, 2, h]
        return g.op("Reshape", y, const(0, 0, 0, -1))  # [B, T, A, 2h]


class SpatialTransformer(nn.Module):
    """Transformer across the two agents at every step: permutation-equivariant by construction."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.layer = TransformerLayer(cfg)

    def forward(self, z: Tensor) -> Tensor:
        return self.layer(z)  # [B, T, 2, H]: every step's two agents are the attention's tokens


class STBlock(nn.Module):
    """One Spatial-Temporal Block of the chosen variant; output length equals input length."""

    def __init__(self, cfg: ModelConfig, causal: bool) -> None:
        super().__init__()
        self.variant, self.causal = cfg.variant, causal
        if cfg.variant == "transformer":
            self.joint = TransformerLayer(cfg)
        else:
            self.spatial = SpatialTransformer(cfg) if cfg.variant == "mixed" else None
            self.temporal = TemporalLSTM(cfg, causal)

    def forward(self, z: Tensor, mask: Tensor, lengths: Tensor) -> Tensor:
        if self.variant == "transformer":
            return self._joint(z, mask)
        # LSTM only: each agent also reads the pair's mean, which keeps agent-permutation symmetry
        z = self.spatial(z) if self.spatial is not None else z + z.mean(dim=2, keepdim=True)
        return self.temporal(z, lengths)

    def _joint(self, z: Tensor, mask: Tensor) -> Tensor:
        """Attention over all (step, agent) tokens, masked by padding and, if causal, by time."""
        B, T, A, H = z.shape
        step = torch.arange(T, device=z.device).repeat_interleave(A)
        key_ok = mask.repeat_interleave(A, dim=1)  # [B, T*A]
        allowed = key_ok.unsqueeze(1) | ~key_ok.unsqueeze(2)  # padded queries see everything: no NaN rows
        if self.causal:
            allowed = allowed & (step.unsqueeze(0) <= step.unsqueeze(1)).unsqueeze(0)
        return self.joint(z.reshape(B, T * A, H), allowed).view(B, T, A, H)


def positional_encoding(T: int, H: int, device: torch.device) -> Tensor:
    """Sinusoidal encoding of the step index [T, H] (Vaswani et al.), for the Transformer-only variant."""
    t = torch.arange(T, device=device, dtype=torch.float32).unsqueeze(1)
    freq = torch.exp(torch.arange(0, H, 2, device=device, dtype=torch.float32) * (-math.log(10000.0) / H))
    pe = torch.zeros(T, H, device=device)
    pe[:, 0::2] = torch.sin(t * freq)
    pe[:, 1::2] = torch.cos(t * freq)
    return pe


class Encoder(nn.Module):
    """Embedding plus stacked ST-Blocks: [B,T,2,F] -> [B,T,2,H]."""

    def __init__(self, cfg: ModelConfig, causal: bool, input_size: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.embed = nn.Linear(input_size, cfg.hidden)
        self.blocks = nn.ModuleList(STBlock(cfg, causal) for _ in range(cfg.blocks))
        self.ln = nn.LayerNorm(cfg.hidden)

    def forward(self, x: Tensor, mask: Tensor, lengths: Tensor) -> Tensor:
        z = self.embed(x)
        if self.cfg.variant == "transformer":
            z = z + positional_encoding(z.shape[1], z.shape[-1], z.device)[None, :, None, :]
        for block in self.blocks:
            z = block(z, mask, lengths)
        return self.ln(z)


class IDENet(nn.Module):
    """The whole multi-task network; :meth:`tag` is the inference part that the ONNX graph holds."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        H, C = cfg.hidden, cfg.n_types
        self.interaction = Encoder(cfg, causal=False, input_size=cfg.input_size)  # shared feature extractor
        self.when_head = mlp(H, H, 1, cfg.dropout)
        if cfg.types_from_kinematics:
            self.what_head: nn.Module = KinematicTypes(cfg)
        else:
            self.what_head = mlp(2 * H if cfg.types_from_motion else H, H, C, cfg.dropout)
        self.whether_head = mlp(2 * H, H, 1, cfg.dropout)
        self.history = Encoder(cfg, causal=True, input_size=cfg.causal_input_size)  # the predictor's
        self.type_extractors = nn.ModuleList(mlp(2 * H, H, H, cfg.dropout) for _ in range(C + 1))
        self.future_head = mlp(H, H, cfg.horizon * 2, cfg.dropout)

    def tag(
        self, raw: Tensor, mask: Tensor, angle: Tensor | None = None, mirror: Tensor | None = None
    ) -> dict[str, Tensor]:
        """Whether/when/what probabilities (and the per-step pair features) for a padded batch."""
        mask = mask.bool()
        lengths = mask.sum(dim=1)
        cfg = self.cfg
        x = preprocess(raw, mask, cfg, angle, mirror)
        h = mean_of_agents(self.interaction(x, mask, lengths))  # [B, T, H]
        m = mask.unsqueeze(-1)
        mean_pool = (h * m).sum(1) / lengths.clamp(min=1).unsqueeze(-1)
        max_pool = h.masked_fill(~m, -1e4).amax(dim=1)
        whether_logit = self.whether_head(torch.cat([mean_pool, max_pool], -1))[..., 0]  # no If, as squeeze exports
        out = {
            "x": x,
            "features": h,
            "p_whether": self.calibrated(whether_logit),
            "whether_logit": whether_logit,
            "p_when": torch.sigmoid(self.when_head(h) + cfg.when_offset)[..., 0] * mask,
        }
        if cfg.types_from_kinematics:
            out["kinematics"] = kinematic_signature(raw[..., 0:2], raw[..., 2:4], mask)  # [B, T, 6]
            logits = self.what_head(out["kinematics"], mask)
        elif cfg.types_from_motion:
            y = self.history(x[..., : cfg.causal_input_size], mask, lengths)  # [B, T, 2, H], causal
            out["history"] = y
            logits = self.what_head(torch.cat([y.mean(dim=2), y.amax(dim=2)], -1))
        else:
            logits = self.what_head(h)
        out["what_logits"] = logits
        out["p_what"] = torch.softmax(logits / cfg.what_temperature, dim=-1)
        return out

    def calibrated(self, whether_logit: Tensor) -> Tensor:
        """p_whether [B] from the whether head's logit: Platt scaling, then the isotonic map if there is one."""
        cfg = self.cfg
        p = torch.sigmoid(cfg.whether_scale * whether_logit + cfg.whether_bias)
        if not cfg.whether_knots:
            return p
        return piecewise_linear(p, p.new_tensor(cfg.whether_knots), p.new_tensor(cfg.whether_values))

    def forward(
        self, raw: Tensor, mask: Tensor, angle: Tensor | None = None, mirror: Tensor | None = None
    ) -> dict[str, Tensor]:
        """All outputs including ``future`` [B,T,2,k,2]: the next k normalised positions, relative to step t."""
        out = self.tag(raw, mask, angle, mirror)
        out["future"] = self.predict(out["x"], mask, out["p_when"], out["p_what"], out.get("history"))
        return out

    def predict(self, x: Tensor, mask: Tensor, p_when: Tensor, p_what: Tensor, history: Tensor | None = None) -> Tensor:
        """Trajectory predictor: causal in ``x``; it sees the future only through the type probabilities.
        ``history`` is the causal encoder's output when :meth:`tag` already computed it."""
        mask = mask.bool()
        y = (
            history
            if history is not None
            else self.history(x[..., : self.cfg.causal_input_size], mask, mask.sum(dim=1))
        )
        B, T, A, _ = y.shape
        agent = torch.cat([y, y.mean(dim=2, keepdim=True).expand_as(y)], dim=-1)  # own state + the pair's
        p_when = p_when.unsqueeze(-1)
        weights = torch.cat([1 - p_when, p_when * p_what], dim=-1).unsqueeze(2)  # no-interaction + C types
        fused = sum(weights[..., c : c + 1] * g(agent) for c, g in enumerate(self.type_extractors))
        return self.future_head(fused).view(B, T, A, self.cfg.horizon, 2)
