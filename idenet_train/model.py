"""IDE-Net: a shared spatial-temporal encoder, the whether/when/what heads and the trajectory predictor.

Notation follows the paper. A batch holds B pairs of T steps; each step has the two agents' raw features
(:data:`idenet_infer.pairs.FEATURES`, recording coordinates) and a validity mask (pairs are padded at
the end). The preprocessing (coordinate invariance, orientation, rotation normalization) is part of the
model so that the exported ONNX graph reads raw coordinates: there is exactly one implementation of it.

    X = preprocess(raw)                              # [B, T, 2, F]
    Z = ST-Block^L(embed(X))                         # [B, T, 2, H], non-causal
    h_t = mean over agents of Z_t                    # pair feature per step
    p_when_t = sigmoid(MLP(h_t)),  p_what_t = softmax(MLP(h_t)),  p_whether = sigmoid(MLP(pool_t h_t))
    fused_t = (1 - p_when_t) g_0(Y_t) + p_when_t sum_c p_what_t,c g_c(Y_t),  Y = causal ST-Block^L(embed(X))
    future_t = MLP(fused_t)                          # next k positions of both agents
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field, replace

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from idenet_train.labels import LabelConfig

VARIANTS = ("mixed", "lstm", "transformer")
KINEMATIC_FEATURES = 6  # x, y, vx, vy, cos, sin of FEATURES: what the network reads (the width only sets a radius)
RELATIVE_FEATURES = 5  # dx, dy, dvx, dvy, distance to the other agent
AHEAD_FEATURES = 2  # the other agent ahead of and left of this one, along this one's heading
PATH_FEATURES = 10  # own and other's: way to the next meeting, gap to the other's path, the first meeting point
WINDOW_FEATURES = 2  # the pair's: TTC interval, inside the TTC rule's window
STOP_FEATURES = 5  # own: standing, standstill length, other in the front box, its distance to it, waited for it
KINEMATIC_TYPE_FEATURES = 6  # slower, then faster car: speed, acceleration; relative and closing speed
STEP_S = 0.1  # seconds per step: the INTERACTION frame interval the model is trained at (metadata frame_interval_ms)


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


def rotate(xy: Tensor, angle: Tensor) -> Tensor:
    """Rotate the last-axis 2-vectors of ``xy`` [B, ...,2] by one angle per pair ``angle`` [B]."""
    c, s = torch.cos(angle), torch.sin(angle)
    shape = (-1,) + (1,) * (xy.dim() - 2)
    c, s = c.view(shape), s.view(shape)
    x, y = xy[..., 0], xy[..., 1]
    return torch.stack([c * x - s * y, s * x + c * y], dim=-1)


def preprocess(
    raw: Tensor, mask: Tensor, cfg: ModelConfig, angle: Tensor | None = None, mirror: Tensor | None = None
) -> Tensor:
    """Raw recording-frame features [B,T,2,F] and validity [B,T] -> network input [B,T,2,cfg.input_size].

    Coordinate invariance subtracts the mean of the two agents' first positions (step 0 is always
    valid: padding is at the end). ``angle`` rotates positions, velocities and headings together
    (orientation invariance, training only). Then positions and velocities are scaled, and the optional
    relative and ahead features and the path (and window) features (:func:`path_features`, measured in metres
    on the raw positions, which no rotation or shift changes) are appended.
    """
    pos, vel, heading = raw[..., 0:2], raw[..., 2:4], raw[..., 4:6]
    width = raw[:, 0, :, 6] if cfg.conflict_radius_m is None else None  # [B,2] m, constant along a track
    path = path_features(pos, vel, mask.bool(), cfg, width) if cfg.path_features else None  # metres
    stop = stop_features(pos, vel, heading, mask.bool(), cfg.path_horizon_s) if cfg.stop_features else None
    if cfg.coordinate_invariance:
        pos = pos - pos[:, :1].mean(dim=2, keepdim=True)
    if mirror is not None:
        flip = torch.stack([torch.ones_like(mirror), 1 - 2 * mirror], dim=-1).view(-1, 1, 1, 2)
        pos, vel, heading = pos * flip, vel * flip, heading * flip
    if angle is not None:
        pos, vel, heading = rotate(pos, angle), rotate(vel, angle), rotate(heading, angle)
    if cfg.normalization == "zscore":
        mean, std = pos.new_tensor(cfg.pos_mean), pos.new_tensor(cfg.pos_std)
        pos = (pos - mean) / std
    else:
        pos = pos / cfg.pos_scale
    vel = vel / cfg.vel_scale
    features = [pos, vel, heading]
    rel_pos = pos.flip(2) - pos  # the other agent, seen from each agent
    if cfg.relative_features:
        rel_vel = vel.flip(2) - vel
        features += [rel_pos, rel_vel, rel_pos.norm(dim=-1, keepdim=True)]
    if cfg.ahead_features:
        c, s = heading.unbind(-1)
        ahead, left = rel_pos[..., 0] * c + rel_pos[..., 1] * s, rel_pos[..., 1] * c - rel_pos[..., 0] * s
        features.append(torch.stack([ahead, left], dim=-1))
    if path is not None:
        features.append(path)
    if stop is not None:
        features.append(stop)
    return torch.cat(features, dim=-1)


#: Added to a length (m) to exclude it from a minimum; far above any path length in a recording.
_EXCLUDED = 1e6
#: The TTC rule whose geometry the window input reads: its constants live in LabelConfig only.
RULE = LabelConfig()
#: Speeds are clamped at this (m/s) before dividing by them; a car this slow never arrives.
_MIN_SPEED = RULE.min_speed_mps
#: Elements of one [B, rows, T] block of the step-to-step comparison (16 MB per float tensor): the time axis
#: of car 0 is cut into blocks of at most this size, so memory is O(B x T) whatever the pair's length.
_PAIR_BLOCK_ELEMENTS = 1 << 22


def path_features(
    pos: Tensor, vel: Tensor, mask: Tensor, cfg: ModelConfig, width: Tensor | None = None, rule: LabelConfig = RULE
) -> Tensor:
    """Where the two paths meet, seen from every agent and step: [B,T,2,10] (12 with ``window_features``),
    each in [0, 1].

    The time-to-collision rule's geometry, from the pair's own positions ``pos`` [B,T,2,2] in metres and
    velocities ``vel`` in m/s (and, where ``cfg.conflict_radius_m`` is None, the cars' ``width`` [B,2] in m). For
    agent a at step t, in this order:

    - togo: arc length from its position at t to its first position at or after t that lies within
      the conflict radius of any position of the other agent (the next place its path meets the other's);
    - gap: distance from its position at t to the other's path;
    - to_point: straight-line distance to its own point of the paths' first meeting, the pair of positions
      (one on each path, closer than the radius) with the least summed arc length from the pair's start;
    - passed: 1 once it has reached that point;
    - ttc: arc length still to drive to that point over its current speed, clipped at ``path_horizon_s``.

    Lengths and times are clipped (also "none") and divided by their horizon; the last five features are
    the other agent's. With ``cfg.window_features`` two features of the pair follow (:func:`ttc_window`).
    Rotation- and translation-invariant; O(T^2) time and O(T) memory per pair (:func:`_pair_reductions`).
    """
    B, T = mask.shape
    horizon = cfg.path_horizon_m
    if cfg.conflict_radius_m is None:
        if width is None:
            raise ValueError("conflict_radius_m=None reads the cars' widths: pass width")
        radius = (0.5 * width.sum(dim=-1)).view(B, 1, 1)
    else:
        radius = torch.full((B, 1, 1), cfg.conflict_radius_m, dtype=pos.dtype, device=pos.device)
    invalid = (~mask).to(pos.dtype) * _EXCLUDED
    step = (pos[:, 1:] - pos[:, :-1]).norm(dim=-1)
    arc = torch.cat([torch.zeros_like(step[:, :1]), step], dim=1).cumsum(dim=1)  # [B,T,2]
    # [B,t,u]: car 0 at t to car 1 at u, reduced block by block (_pair_reductions)
    reduce = _scripted_pair_reductions() if torch.jit.is_tracing() else _pair_reductions
    gap2, cost, index = reduce(pos[..., 0], pos[..., 1], invalid, arc, radius.view(B, 1).square(), _PAIR_BLOCK_ELEMENTS)
    gap = gap2.sqrt()  # [B,T,2]: each car to the other's path
    t = torch.arange(T, device=pos.device)
    togo = (_next_meeting_arc(arc, (gap < radius) & mask.unsqueeze(-1)) - arc).clamp(max=horizon)
    found = (cost < _EXCLUDED).view(B, 1, 1)
    point = pos.gather(1, index.view(B, 1, 2, 1).expand(B, 1, 2, 2))  # [B,1,2,2]
    to_point = torch.where(found, (pos - point).norm(dim=-1).clamp(max=horizon), torch.full_like(togo, horizon))
    passed = (found & (t.view(1, T, 1) >= index.unsqueeze(1))).to(pos.dtype)
    way = (arc.gather(1, index.unsqueeze(1)) - arc).clamp(min=0)  # [B,T,2] arc length to the point
    speed = vel.norm(dim=-1).clamp(min=_MIN_SPEED)
    time_to_point = way / speed
    ttc = torch.where(found, time_to_point.clamp(max=cfg.path_horizon_s), torch.full_like(way, cfg.path_horizon_s))
    own = torch.stack(
        [togo / horizon, gap.clamp(max=horizon) / horizon, to_point / horizon, passed, ttc / cfg.path_horizon_s],
        dim=-1,
    )
    features = [own, own.flip(2)]
    if cfg.window_features:
        # the rule's following test: a car whose first position lies on the other's path follows it
        crossing = found.view(B, 1) & (gap[:, 0] >= radius.view(B, 1)).all(dim=-1, keepdim=True)
        pair = ttc_window(to_point, passed, time_to_point, speed, mask, crossing, cfg, rule)  # [B,T,2]
        features.append(pair.unsqueeze(2).expand(B, T, 2, WINDOW_FEATURES))
    return torch.cat(features, dim=-1)


def _pair_reductions(
    x: Tensor, y: Tensor, invalid: Tensor, arc: Tensor, radius2: Tensor, block_elements: int = _PAIR_BLOCK_ELEMENTS
) -> tuple[Tensor, Tensor, Tensor]:
    """What :func:`path_features` needs of the comparison of every step of car 0 with every step of car 1,
    computed over blocks of car 0's steps so that no [B,T,T] tensor exists.

    ``x``, ``y`` [B,T,2] positions (m), ``invalid`` [B,T] the padding penalty, ``arc`` [B,T,2] arc lengths,
    ``radius2`` [B,1] the squared conflict radius. Returns the squared gap of each car to the other's path
    [B,T,2] (valid steps; padded steps read at least the penalty), and the first meeting: the least
    ``arc_0(i) + arc_1(j)`` over close pairs (i, j) [B] (inf when none) with its steps [B,2], the first in
    row-major (i, j) order on ties, exactly as one argmin over the flattened [B,T*T] costs. Arc length never
    decreases, so for each i the best j is car 1's first step close to it: a maximum over j of
    ``close * (T - j)``, which runs far faster than an argmin over the block.
    TorchScript-compatible: the export scripts it into a loop.
    """
    B, T = invalid.shape
    rows = max(1, block_elements // max(1, B * T))
    # padded steps move the penalty away, in opposite directions for the two cars: never close, never a gap
    x0, x1 = x[..., 0] + invalid, (x[..., 1] - invalid).unsqueeze(1)  # [B,T], [B,1,T]
    y1, arc1 = y[:, None, :, 1], arc[..., 1]
    earlier = (T - torch.arange(T, device=x.device)).to(x.dtype)  # [T]: larger for earlier steps, never 0
    gap0 = torch.zeros((B, 0), dtype=x.dtype, device=x.device)
    gap1 = torch.full((B, T), math.inf, dtype=x.dtype, device=x.device)
    best = torch.full((B,), math.inf, dtype=x.dtype, device=x.device)
    best_i = torch.zeros((B,), dtype=torch.long, device=x.device)
    best_j = torch.zeros((B,), dtype=torch.long, device=x.device)
    for start in range(0, T, rows):
        stop = min(start + rows, T)
        # [B,rows,T]: car 0 at start..stop to car 1 at every step, squared; every broadcast [B,r,1] - [B,1,T]
        d2 = (x0[:, start:stop, None] - x1).square() + (y[:, start:stop, 0:1] - y1).square()
        gap0 = torch.cat([gap0, d2.amin(dim=2)], dim=1)
        gap1 = torch.minimum(gap1, d2.amin(dim=1))
        first = ((d2 < radius2.unsqueeze(2)).to(x.dtype) * earlier).amax(dim=2)  # [B,r]: T - j, 0 when none
        j = (T - first).long().clamp(max=T - 1)
        cost = torch.where(first > 0, arc[:, start:stop, 0] + arc1.gather(1, j), math.inf)  # [B,r]
        at = cost.argmin(dim=1, keepdim=True)
        low = cost.gather(1, at).squeeze(1)
        better = low < best  # strictly: an earlier block keeps a tie, as the flattened argmin does
        best = torch.where(better, low, best)
        best_i = torch.where(better, start + at.squeeze(1), best_i)
        best_j = torch.where(better, j.gather(1, at).squeeze(1), best_j)
    return torch.stack([gap0, gap1], dim=-1), best, torch.stack([best_i, best_j], dim=1)


@functools.lru_cache(maxsize=1)
def _scripted_pair_reductions():
    """:func:`_pair_reductions` as TorchScript, so that the ONNX export keeps its loop over blocks (a trace
    would unroll it for the example's length)."""
    return torch.jit.script(_pair_reductions)


def _next_meeting_arc(arc: Tensor, meets: Tensor) -> Tensor:
    """Arc length [B,T,2] at each car's first step at or after t where ``meets`` [B,T,2] (``_EXCLUDED`` when
    there is none): the minimum of the arc length over later meeting steps, since arc length never decreases.

    O(T): the meetings before t count the rank of that first meeting; each meeting is scattered to the slot
    of its rank, and every step gathers the slot of its rank.
    """
    B, T, A = arc.shape
    count = meets.long()
    rank = count.cumsum(dim=1) - count  # [B,T,2] meetings before t
    slot = torch.where(meets, rank, torch.full_like(rank, T))  # slot T collects the other steps, never read
    table = torch.full((B, T + 1, A), _EXCLUDED, dtype=arc.dtype, device=arc.device).scatter(1, slot, arc)
    return table.gather(1, rank)


def ttc_window(
    to_point: Tensor,
    passed: Tensor,
    time_to_point: Tensor,
    speed: Tensor,
    mask: Tensor,
    crossing: Tensor,
    cfg: ModelConfig,
    rule: LabelConfig = RULE,
) -> Tensor:
    """The time-to-collision rule (docs/LABELS.md, rule 2) on the first meeting point: [B,T,2] per step, the
    pair's TTC interval (clipped at ``path_horizon_s``, divided by it; 1 once a car has reached its point)
    and 1 inside the rule's window, else 0.

    ``to_point`` [B,T,2] is each car's distance to its point (m), ``passed`` whether it has reached it,
    ``time_to_point`` the arc length still to drive there over ``speed`` (m/s, clamped at ``_MIN_SPEED``),
    ``crossing`` [B,1] whether the pair has a
    point and neither car starts on the other's path. The window runs from the first step at which both are
    within the rule's ``near_m`` of their points (else the first step at which both are within
    ``ttc_negative_s`` of them, else the step of the smallest interval) to the first step at which one has
    reached it (else the last valid step). The distances and times are the labelling rule's (``rule``).
    """
    T = mask.shape[1]
    t = torch.arange(T, device=mask.device).view(1, T)
    dtype = time_to_point.dtype
    valid = mask.to(dtype)
    reached = passed.amax(dim=-1) * valid  # [B,T]
    last = (mask.sum(dim=1, keepdim=True) - 1).clamp(min=0)
    end = torch.where(reached.amax(dim=1, keepdim=True) > 0, reached.argmax(dim=1, keepdim=True), last)
    before = (crossing & mask & (t < end)).to(dtype)
    near = (to_point <= rule.near_m).all(dim=-1).to(dtype) * before
    # off the exact threshold by a millisecond: grid-aligned scenes hit 8 s exactly, and which side of it a
    # quotient lands on would otherwise depend on the engine's last bit (torch and onnxruntime differ)
    soon = (time_to_point <= rule.ttc_negative_s + 1e-3).all(dim=-1).to(dtype) * before
    slow = (speed <= _MIN_SPEED).any(dim=-1).to(dtype)  # a standing car never arrives: no interval
    interval = (time_to_point[..., 0] - time_to_point[..., 1]).abs() + slow * _EXCLUDED
    acute = (interval + (1 - before) * _EXCLUDED).argmin(dim=1, keepdim=True)
    fallback = torch.where(before.amax(dim=1, keepdim=True) > 0, acute, end)
    fallback = torch.where(soon.amax(dim=1, keepdim=True) > 0, soon.argmax(dim=1, keepdim=True), fallback)
    start = torch.where(near.amax(dim=1, keepdim=True) > 0, near.argmax(dim=1, keepdim=True), fallback)
    window = (crossing & mask & (t >= start) & (t <= end)).to(dtype)
    horizon = cfg.path_horizon_s
    interval = torch.where(before > 0, interval.clamp(max=horizon), torch.full_like(interval, horizon)) / horizon
    return torch.stack([interval, window], dim=-1)


def _run_sum(value: Tensor, run: Tensor, T: int) -> Tensor:
    """For [N,T] ``value`` and run ids ``run`` (0 outside any run), each step's sum of ``value`` over its run."""
    total = torch.zeros(run.shape[0], T + 1, dtype=value.dtype, device=value.device).scatter_add(1, run, value)
    return total.gather(1, run) * (run > 0).to(value.dtype)


def stop_features(
    pos: Tensor, vel: Tensor, heading: Tensor, mask: Tensor, horizon_s: float, rule: LabelConfig = RULE
) -> Tensor:
    """A waiting car's evidence without a map, for every agent and step: [B,T,2,5], each in [0, 1].

    From raw positions ``pos`` [B,T,2,2] (m), velocities ``vel`` (m/s) and headings ``heading`` (cos, sin):

    - standing: speed below the stop rule's ``stop_speed_mps``;
    - standstill: the length of the standstill run this step belongs to, clipped at ``horizon_s`` (the
      model's ``path_horizon_s``) and divided by it;
    - in_box: the other car's centre inside the box ahead of this one, ``stop_reach_m + front_zone_depth_m``
      deep and ``front_zone_width_m`` wide (where the rule's front zone lies when a stop line is just ahead);
    - box_distance: the other's distance to that box, over ``near_m``, clipped at 1;
    - waited: 1 on a standstill longer than ``stop_positive_s`` during which the other is in the box at some
      step (the stop rule's verdict, with the box for the map's line).

    Reflection-, rotation- and translation-invariant; O(T) per pair (run lengths by scatter-add).
    """
    B, T = mask.shape
    valid = mask.unsqueeze(-1)  # [B,T,1]
    standing = (vel.norm(dim=-1) < rule.stop_speed_mps) & valid  # [B,T,2]
    rel = pos.flip(2) - pos
    c, s = heading.unbind(-1)
    ahead, left = rel[..., 0] * c + rel[..., 1] * s, rel[..., 1] * c - rel[..., 0] * s
    depth, half = rule.stop_reach_m + rule.front_zone_depth_m, rule.front_zone_width_m / 2
    in_box = (ahead >= 0) & (ahead <= depth) & (left.abs() <= half) & valid
    da = torch.maximum(torch.maximum(-ahead, ahead - depth), torch.zeros_like(ahead))
    db = (left.abs() - half).clamp(min=0)
    box_distance = (da.square() + db.square()).sqrt().clamp(max=rule.near_m) / rule.near_m
    # standstill runs per agent: ids 1, 2, ... on standing steps, 0 elsewhere
    flat = standing.permute(0, 2, 1).reshape(B * 2, T)
    previous = torch.cat([torch.zeros_like(flat[:, :1]), flat[:, :-1]], dim=1)
    run = torch.cumsum((flat & ~previous).long(), dim=1) * flat.long()
    steps = _run_sum(flat.to(pos.dtype), run, T)
    seen = _run_sum(in_box.permute(0, 2, 1).reshape(B * 2, T).to(pos.dtype), run, T)
    waited = ((steps * STEP_S > rule.stop_positive_s) & (seen > 0)).to(pos.dtype)
    standstill = (steps * STEP_S).clamp(max=horizon_s) / horizon_s

    def per_agent(values: Tensor) -> Tensor:  # [B*2,T] -> [B,T,2]
        return values.view(B, 2, T).permute(0, 2, 1)

    features = [standing.to(pos.dtype), per_agent(standstill), in_box.to(pos.dtype), box_distance, per_agent(waited)]
    return torch.stack(features, dim=-1)


#: What :func:`kinematic_signature` divides by: speeds (m/s) and accelerations (m/s^2).
_SPEED_UNIT, _ACCEL_UNIT = 10.0, 3.0
#: Steps on either side of t in the central difference that gives the acceleration (0.4 s in all).
_DIFF_STEPS = 2


def kinematic_signature(pos: Tensor, vel: Tensor, mask: Tensor) -> Tensor:
    """How the two cars move at every step, as the paper tells its types apart: [B,T,6].

    From raw positions ``pos`` [B,T,2,2] (m), velocities ``vel`` (m/s) and validity ``mask`` [B,T]: the
    slower car's speed and acceleration, then the faster car's, then the relative speed |v_a - v_b| and the
    closing speed (how fast their distance shrinks). Slower first, so "one car waits while the other
    proceeds" reads the same whichever car is listed first. Accelerations are central differences over
    ``_DIFF_STEPS`` steps each way, inside the pair's valid steps. No position or distance enters, only the
    direction between the cars for the closing speed; nor the heading or turn rate, which at a roundabout
    would make types of the path's shape rather than of the negotiation (with turn rates, validation types
    split by turning and failed four of the paper's six claims; without, all six held). Invariant to
    rotation, mirror image and translation of the scene, and to the order of the two cars.
    """
    B, T = mask.shape
    length = mask.sum(dim=1, keepdim=True).clamp(min=1)  # [B,1]
    t = torch.arange(T, device=pos.device).view(1, T)
    ahead = torch.minimum(t + _DIFF_STEPS, length - 1)
    behind = (t - _DIFF_STEPS).clamp(min=0).expand(B, T)
    dt = ((ahead - behind).clamp(min=1) * STEP_S).to(pos.dtype).unsqueeze(-1)  # [B,T,1]
    speed = vel.norm(dim=-1)  # [B,T,2]
    accel = (
        speed.gather(1, ahead.unsqueeze(-1).expand(B, T, 2)) - speed.gather(1, behind.unsqueeze(-1).expand(B, T, 2))
    ) / dt
    rel = pos[:, :, 1] - pos[:, :, 0]
    rel_vel = vel[:, :, 1] - vel[:, :, 0]
    closing = -(rel * rel_vel).sum(dim=-1) / rel.norm(dim=-1).clamp(min=0.1)  # [B,T]
    slow = (speed[..., 1] < speed[..., 0]).long().view(B, T, 1)  # index of the slower car
    order = torch.cat([slow, 1 - slow], dim=-1)  # [B,T,2]: slower, faster
    features = [
        speed.gather(2, order) / _SPEED_UNIT,
        (accel.gather(2, order) / _ACCEL_UNIT).clamp(-2, 2),
        (rel_vel.norm(dim=-1) / _SPEED_UNIT).unsqueeze(-1),
        (closing / _SPEED_UNIT).clamp(-2, 2).unsqueeze(-1),
    ]
    return torch.cat(features, dim=-1) * mask.unsqueeze(-1).to(pos.dtype)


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
    """Multi-head self-attention over the token axis of [N, L, H]; ``allowed`` [N or 1, L, L] masks keys."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.heads = cfg.heads
        self.qkv = nn.Linear(cfg.hidden, 3 * cfg.hidden)
        self.out = nn.Linear(cfg.hidden, cfg.hidden)
        self.dropout = cfg.dropout

    def forward(self, x: Tensor, allowed: Tensor | None = None) -> Tensor:
        N, L, H = x.shape
        if L == 2 and allowed is None:
            return self.out(self._two_tokens(x))
        q, k, v = self.qkv(x).view(N, L, 3, self.heads, H // self.heads).permute(2, 0, 3, 1, 4)
        mask = None if allowed is None else allowed.unsqueeze(1)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=self.dropout if self.training else 0)
        return self.out(y.transpose(1, 2).reshape(N, L, H))

    def _two_tokens(self, x: Tensor) -> Tensor:
        """The attention of two tokens (the two agents): a softmax over two keys is the sigmoid of the score
        difference, ``y = v_1 + sigmoid((q.k_0 - q.k_1) / sqrt(d)) (v_0 - v_1)``; no [2, 2] score matrices.

        Heads stay side by side on the last axis: one matmul with a block of 1/sqrt(d) per head sums each
        head's products and spreads the score over that head's lanes, so every broadcast is over tokens.
        """
        H = x.shape[-1]
        d = H // self.heads
        q, k, v = self.qkv(x).split(H, dim=-1)  # [N, 2, H] each, heads side by side
        lane = torch.arange(H, device=x.device) // d
        per_head = (lane.unsqueeze(0) == lane.unsqueeze(1)).to(x.dtype) / math.sqrt(d)  # [H, H]
        w0 = torch.sigmoid((q * (k[:, :1] - k[:, 1:])) @ per_head)  # [N, 2, H]: each query's weight on key 0
        if self.training and self.dropout > 0:  # as attention dropout: each (query, head, key) weight, all lanes
            N = x.shape[0]
            keep = F.dropout(x.new_ones(2, N, 2, self.heads), self.dropout).repeat_interleave(d, dim=-1)
            return keep[0] * w0 * v[:, :1] + keep[1] * (1 - w0) * v[:, 1:]
        return v[:, 1:] + w0 * (v[:, :1] - v[:, 1:])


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
        seq = self.ln(z).permute(0, 2, 1, 3).reshape(B * A, T, H)
        out, _ = self.forward_lstm(seq)
        if self.backward_lstm is not None:
            agent_lengths = lengths.repeat_interleave(A)
            back, _ = self.backward_lstm(reverse_valid(seq, agent_lengths))
            out = torch.cat([out, reverse_valid(back, agent_lengths)], dim=-1)
        return z + out.view(B, A, T, H).permute(0, 2, 1, 3)


class SpatialTransformer(nn.Module):
    """Transformer across the two agents at every step: permutation-equivariant by construction."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.layer = TransformerLayer(cfg)

    def forward(self, z: Tensor) -> Tensor:
        B, T, A, H = z.shape
        return self.layer(z.reshape(B * T, A, H)).view(B, T, A, H)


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
        h = self.interaction(x, mask, lengths).mean(dim=2)  # [B, T, H]
        m = mask.unsqueeze(-1)
        mean_pool = (h * m).sum(1) / lengths.clamp(min=1).unsqueeze(-1)
        max_pool = h.masked_fill(~m, -1e4).amax(dim=1)
        whether_logit = self.whether_head(torch.cat([mean_pool, max_pool], -1)).squeeze(-1)
        out = {
            "x": x,
            "features": h,
            "p_whether": self.calibrated(whether_logit),
            "whether_logit": whether_logit,
            "p_when": torch.sigmoid(self.when_head(h) + cfg.when_offset).squeeze(-1) * mask,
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
