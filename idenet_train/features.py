"""The network's inputs, computed inside the graph from the raw pair: preprocessing and the rule geometry.

Everything here runs in torch on raw recording-frame features (:data:`idenet_infer.pairs.FEATURES`) and is
exported with the network, so training and inference share one implementation:

    X = preprocess(raw)        # [B,T,2,F]: coordinate invariance, rotation, scaling, the extra inputs
    path_features(...)         # where the two paths meet: the TTC rule's geometry (and, with the window
                               # input, the rule's verdict, ttc_window; pinned to labels.py by test_rule_parity)
    stop_features(...)         # a waiting car's evidence, the stop rule read without a map
    kinematic_signature(...)   # how the two cars move: the only input of the what head

The rule constants come from :class:`~idenet_train.labels.LabelConfig` (``RULE``), never copied.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import Tensor

from idenet_train.labels import LabelConfig

if TYPE_CHECKING:
    from idenet_train.model import ModelConfig

KINEMATIC_FEATURES = 6  # x, y, vx, vy, cos, sin of FEATURES: what the network reads (the width only sets a radius)
RELATIVE_FEATURES = 5  # dx, dy, dvx, dvy, distance to the other agent
AHEAD_FEATURES = 2  # the other agent ahead of and left of this one, along this one's heading
PATH_FEATURES = 10  # own and other's: way to the next meeting, gap to the other's path, the first meeting point
WINDOW_FEATURES = 2  # the pair's: TTC interval, inside the TTC rule's window
STOP_FEATURES = 5  # own: standing, standstill length, other in the front box, its distance to it, waited for it
KINEMATIC_TYPE_FEATURES = 6  # slower, then faster car: speed, acceleration; relative and closing speed
STEP_S = 0.1  # seconds per step: the INTERACTION frame interval the model is trained at (metadata frame_interval_ms)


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
        radius = (0.5 * width.sum(dim=-1))[:, None, None]
    else:
        radius = torch.full((B, 1, 1), cfg.conflict_radius_m, dtype=pos.dtype, device=pos.device)
    invalid = (~mask).to(pos.dtype) * _EXCLUDED
    step = (pos[:, 1:] - pos[:, :-1]).norm(dim=-1)
    arc = F.pad(step, (0, 0, 1, 0)).cumsum(dim=1)  # [B,T,2]: 0 at the first step
    # [B,t,u]: car 0 at t to car 1 at u, reduced block by block (_pair_reductions)
    reduce = _scripted_pair_reductions() if torch.jit.is_tracing() else _pair_reductions
    gap2, cost, index = reduce(pos[..., 0], pos[..., 1], invalid, arc, radius[:, :, 0].square(), _PAIR_BLOCK_ELEMENTS)
    gap = gap2.sqrt()  # [B,T,2]: each car to the other's path
    t = torch.arange(T, device=pos.device)
    togo = (_next_meeting_arc(arc, (gap < radius) & mask.unsqueeze(-1)) - arc).clamp(max=horizon)
    found = (cost < _EXCLUDED)[:, None, None]
    point = pos.gather(1, index[:, None, :, None].expand(-1, -1, -1, 2))  # [B,1,2,2]
    to_point = torch.where(found, (pos - point).norm(dim=-1).clamp(max=horizon), horizon)
    passed = (found & (t[None, :, None] >= index.unsqueeze(1))).to(pos.dtype)
    way = (arc.gather(1, index.unsqueeze(1)) - arc).clamp(min=0)  # [B,T,2] arc length to the point
    speed = vel.norm(dim=-1).clamp(min=_MIN_SPEED)
    time_to_point = way / speed
    ttc = torch.where(found, time_to_point.clamp(max=cfg.path_horizon_s), cfg.path_horizon_s)
    own = torch.stack(
        [togo / horizon, gap.clamp(max=horizon) / horizon, to_point / horizon, passed, ttc / cfg.path_horizon_s],
        dim=-1,
    )
    features = [own, own.flip(2)]
    if cfg.window_features:
        # the rule's following test: a car whose first position lies on the other's path follows it
        crossing = found[:, :, 0] & (gap[:, 0].amin(dim=-1, keepdim=True) >= radius[:, :, 0])
        pair = ttc_window(to_point, passed, time_to_point, speed, mask, crossing, cfg, rule)  # [B,T,2]
        features.append(pair.unsqueeze(2).expand(-1, -1, 2, -1))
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
        low = cost.gather(1, at)[:, 0]  # [:, 0], not squeeze(1): the export makes a squeeze of a dynamic axis an If
        better = low < best  # strictly: an earlier block keeps a tie, as the flattened argmin does
        best = torch.where(better, low, best)
        best_i = torch.where(better, start + at[:, 0], best_i)
        best_j = torch.where(better, j.gather(1, at)[:, 0], best_j)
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
    t = torch.arange(T, device=mask.device)[None]
    dtype = time_to_point.dtype
    valid = mask.to(dtype)
    reached = passed.amax(dim=-1) * valid  # [B,T]
    last = (mask.sum(dim=1, keepdim=True) - 1).clamp(min=0)
    end = torch.where(reached.amax(dim=1, keepdim=True) > 0, reached.argmax(dim=1, keepdim=True), last)
    before = (crossing & mask & (t < end)).to(dtype)
    near = (to_point.amax(dim=-1) <= rule.near_m).to(dtype) * before
    # off the exact threshold by a millisecond: grid-aligned scenes hit 8 s exactly, and which side of it a
    # quotient lands on would otherwise depend on the engine's last bit (torch and onnxruntime differ)
    soon = (time_to_point.amax(dim=-1) <= rule.ttc_negative_s + 1e-3).to(dtype) * before
    slow = (speed.amin(dim=-1) <= _MIN_SPEED).to(dtype)  # a standing car never arrives: no interval
    interval = (time_to_point[..., 0] - time_to_point[..., 1]).abs() + slow * _EXCLUDED
    acute = (interval + (1 - before) * _EXCLUDED).argmin(dim=1, keepdim=True)
    fallback = torch.where(before.amax(dim=1, keepdim=True) > 0, acute, end)
    fallback = torch.where(soon.amax(dim=1, keepdim=True) > 0, soon.argmax(dim=1, keepdim=True), fallback)
    start = torch.where(near.amax(dim=1, keepdim=True) > 0, near.argmax(dim=1, keepdim=True), fallback)
    window = (crossing & mask & (t >= start) & (t <= end)).to(dtype)
    horizon = cfg.path_horizon_s
    interval = torch.where(before > 0, interval.clamp(max=horizon), horizon) / horizon
    return torch.stack([interval, window], dim=-1)


def _run_sum(value: Tensor, run: Tensor) -> Tensor:
    """For ``value`` [B,T,2] and run ids ``run`` along the time axis (0 outside any run), each step's sum of
    ``value`` over its run."""
    B, T, A = run.shape
    total = torch.zeros(B, T + 1, A, dtype=value.dtype, device=value.device).scatter_add(1, run, value)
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
    still = standing.long()
    begins = (still - F.pad(still[:, :-1], (0, 0, 1, 0))).clamp(min=0)  # 1 where a standstill begins
    run = begins.cumsum(dim=1) * still
    steps = _run_sum(standing.to(pos.dtype), run)
    seen = _run_sum(in_box.to(pos.dtype), run)
    waited = ((steps * STEP_S > rule.stop_positive_s) & (seen > 0)).to(pos.dtype)
    standstill = (steps * STEP_S).clamp(max=horizon_s) / horizon_s
    features = [standing.to(pos.dtype), standstill, in_box.to(pos.dtype), box_distance, waited]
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
    t = torch.arange(T, device=pos.device)[None]
    ahead = torch.minimum(t + _DIFF_STEPS, length - 1)
    behind = (t - _DIFF_STEPS).clamp(min=0).expand(B, -1)
    dt = ((ahead - behind).clamp(min=1) * STEP_S).to(pos.dtype).unsqueeze(-1)  # [B,T,1]
    speed = vel.norm(dim=-1)  # [B,T,2]
    accel = (
        speed.gather(1, ahead.unsqueeze(-1).expand(-1, -1, 2)) - speed.gather(1, behind.unsqueeze(-1).expand(-1, -1, 2))
    ) / dt
    rel = pos[:, :, 1] - pos[:, :, 0]
    rel_vel = vel[:, :, 1] - vel[:, :, 0]
    closing = -(rel * rel_vel).sum(dim=-1) / rel.norm(dim=-1).clamp(min=0.1)  # [B,T]
    slow = (speed[..., 1] < speed[..., 0]).long().unsqueeze(-1)  # [B,T,1]: index of the slower car
    order = torch.cat([slow, 1 - slow], dim=-1)  # [B,T,2]: slower, faster
    features = [
        speed.gather(2, order) / _SPEED_UNIT,
        (accel.gather(2, order) / _ACCEL_UNIT).clamp(-2, 2),
        (rel_vel.norm(dim=-1) / _SPEED_UNIT).unsqueeze(-1),
        (closing / _SPEED_UNIT).clamp(-2, 2).unsqueeze(-1),
    ]
    return torch.cat(features, dim=-1) * mask.unsqueeze(-1).to(pos.dtype)
