"""No-learning baselines the network must beat, scored with the evaluation's own metric code.

Every method gives, per pair, a decision (interacting or not) and a window (inclusive steps, ``(-1, -1)``
when none); a pair decided not interacting has no window, as ``idenet-tag`` reports it. The methods:

- ``rules_no_map``: the labelling rules without a map, i.e. the TTC rule alone (``Samples.ttc_whether == 1``
  decides, its window ``ttc_start..ttc_end``);
- ``window_input``: the network's own TTC window input, thresholded: interacting when the graph's TTC
  interval (:func:`idenet_train.features.path_features`, index 10, times ``path_horizon_s``) drops below the
  rule's ``ttc_positive_s`` (3 s) at some step; window = the longest run of its in-window input (index 11);
- ``standstill``: a map-free stand-in for the stop rule, then ``window_input``: a car standing (speed below
  ``stop_speed_mps``) longer than ``standing_s`` while the other car's centre is inside a box ahead of it
  (``offset_m`` to ``offset_m + depth_m`` along its heading at the standstill's first step, ``width_m``
  wide; the other moving faster than ``stop_speed_mps`` with ``other_moving``) interacts with it; window
  from the other's approach within ``approach_m`` of the box to its last step in the box (the stop rule's
  window with the box for the map's front zone); where that never fires, ``window_input`` decides. Its
  constants are fitted by grid search on training recordings (:func:`fit_standstill`, every-pair F1);
  :data:`FITTED` holds the fit on all training recordings of the five scenarios;
- ``network``: a checkpoint's ``p_whether`` above its ``whether_threshold`` and the longest run of
  ``p_when > 0.5``.

:func:`baseline_table` scores them all on every pair (:func:`idenet_train.evaluate.every_pair_metrics`) and
on the paper's balanced subset (:func:`idenet_train.evaluate.whether_when_metrics`). Everything runs over
all steps of all pairs at once (numpy, and torch for the window input in length-sorted batches).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np
import torch

from idenet_train.dataset import ragged_rows
from idenet_train.evaluate import (
    Predictions,
    detection_metrics,
    every_pair_metrics,
    length_bins,
    predict,
    predicted_windows,
    robustness,
    type_metrics,
    whether_when_metrics,
)
from idenet_train.features import RULE, STEP_S, path_features
from idenet_train.labels import NOT_SURE, POSITIVE
from idenet_train.model import PRESETS, ModelConfig

#: Index of the TTC interval and of the in-window flag among :func:`path_features`' 12 features.
INTERVAL_INDEX, WINDOW_INDEX = 10, 11
#: Element budget of one [B,T,T] tensor when computing the window input (memory stays under ~1 GB).
PAIR_BUDGET = 8_000_000
#: The standstill heuristic looks this far (s) before and after a standstill for the other's approach and exit.
LOOKAROUND_S = 30.0
METHODS = ("rules_no_map", "window_input", "standstill", "network")


@dataclass(frozen=True)
class Decisions:
    """Per pair: the decision and the window (inclusive steps, -1 where none)."""

    decided: np.ndarray  # bool [N]
    start: np.ndarray  # int64 [N]
    end: np.ndarray  # int64 [N]

    def __post_init__(self) -> None:
        # a pair decided not interacting has no window (what idenet-tag reports)
        object.__setattr__(self, "start", np.where(self.decided, self.start, -1).astype(np.int64))
        object.__setattr__(self, "end", np.where(self.decided & (self.start >= 0), self.end, -1).astype(np.int64))

    @property
    def windows(self) -> list[tuple[int, int]]:
        return list(zip(self.start.tolist(), self.end.tolist(), strict=True))


@dataclass(frozen=True)
class StandstillParams:
    """Constants of the standstill heuristic (module docstring)."""

    standing_s: float = 3.0  # S: a standstill longer than this is a wait
    depth_m: float = 10.0  # D: the box's depth along the standing car's heading
    width_m: float = 4.0  # W: its width
    offset_m: float = 0.0  # where the box begins ahead of the standing car's centre
    other_moving: bool = False  # the other car counts only while it moves
    stop_speed_mps: float = RULE.stop_speed_mps
    approach_m: float = RULE.near_m

    def to_dict(self) -> dict:
        return asdict(self)


#: Fitted on every pair of all 97 training recordings of the five scenarios (150,712 pairs): the grid
#: :data:`GRID` with offsets 0, 3, 6 m gave S 3 s, D 16 m, W 4 m, offset 6 m, the other moving (F1 0.8566);
#: a finer grid around it (S 2.5-3.5 s, D 12-20 m, W 3-5 m, offset 5-10 m) moved the offset to 5 m (F1 0.8568,
#: when IoU@0.6 accuracy 0.927; the window input alone 0.631). docs/RESULTS.md gives the commands.
FITTED = StandstillParams(standing_s=3.0, depth_m=16.0, width_m=4.0, offset_m=5.0, other_moving=True)

#: The search space of :func:`fit_standstill`.
GRID: dict[str, tuple] = {
    "standing_s": (1.0, 2.0, 3.0, 4.0, 5.0),
    "depth_m": (8.0, 12.0, 16.0, 20.0, 24.0),
    "width_m": (3.0, 4.0, 6.0),
    "offset_m": (0.0, 3.0, 5.0, 7.0, 9.0),
    "other_moving": (False, True),
    "stop_speed_mps": (0.5, 1.0),
}


# ---------------------------------------------------------------------------------------------------------
# ragged helpers: all steps of all pairs concatenated, as Samples holds them


def _pair_of_step(offsets: np.ndarray) -> np.ndarray:
    return np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))


def longest_runs(active: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pair, the inclusive (start, end) step of the longest run of ``active`` [S] (earliest on ties, as
    the SDK's :func:`idenet_infer.results.longest_run`); -1 where there is none."""
    n = len(offsets) - 1
    start, end = np.full(n, -1, np.int64), np.full(n, -1, np.int64)
    active = np.asarray(active, bool)
    if not active.any():
        return start, end
    first_of_pair = np.zeros(len(active), bool)
    first_of_pair[offsets[:-1][np.diff(offsets) > 0]] = True
    begins = active & (first_of_pair | ~np.r_[False, active[:-1]])
    run = np.cumsum(begins) * active  # run ids 1.. on active steps
    ids = run[active]
    where = np.flatnonzero(active)
    first = where[np.r_[0, np.flatnonzero(np.diff(ids)) + 1]]  # first global step of each run
    length = np.bincount(ids)[1:]
    pair = _pair_of_step(offsets)[first]
    # longest per pair, earliest on ties: sort by (pair, -length, first)
    order = np.lexsort((first, -length, pair))
    keep = order[np.r_[True, pair[order][1:] != pair[order][:-1]]]
    p = pair[keep]
    start[p] = first[keep] - offsets[p]
    end[p] = start[p] + length[keep] - 1
    return start, end


# ---------------------------------------------------------------------------------------------------------
# (a) the rules without a map


def rules_no_map(samples) -> Decisions:
    """The TTC rule's own verdict (the labelling rules without the map's stop lines)."""
    return Decisions(samples.ttc_whether == POSITIVE, samples.ttc_start.astype(np.int64), samples.ttc_end)


# ---------------------------------------------------------------------------------------------------------
# (b) the window input thresholded


def window_inputs(samples, cfg: ModelConfig | None = None, budget: int = PAIR_BUDGET) -> tuple[np.ndarray, np.ndarray]:
    """The graph's TTC interval (s) and in-window flag at every step [S], from the model's own
    :func:`path_features` on the raw features (``cfg`` default: the small preset)."""
    cfg = cfg or PRESETS["small"]
    if not cfg.window_features:
        cfg = replace(cfg, path_features=True, window_features=True)
    lengths = np.diff(samples.offsets)
    S = int(samples.offsets[-1])
    interval, window = np.zeros(S, np.float32), np.zeros(S, bool)
    order = np.argsort(lengths, kind="stable")
    i = 0
    while i < len(order):
        j = i + 1
        while j < len(order) and (j - i + 1) * int(lengths[order[j]]) ** 2 <= budget:
            j += 1
        index = order[i:j]
        T = int(lengths[index].max())
        raw = np.zeros((len(index), T, 2, samples.features.shape[-1]), np.float32)
        for b, k in enumerate(index):
            raw[b, : lengths[k]] = samples.features[samples.offsets[k] : samples.offsets[k + 1]]
        mask = torch.from_numpy(np.arange(T)[None, :] < lengths[index][:, None])
        x = torch.from_numpy(raw)
        with torch.no_grad():
            f = path_features(x[..., 0:2], x[..., 2:4], mask, cfg, x[:, 0, :, 6])[:, :, 0]  # [B,T,12]
        f = f.numpy()
        for b, k in enumerate(index):
            steps = slice(samples.offsets[k], samples.offsets[k + 1])
            interval[steps] = f[b, : lengths[k], INTERVAL_INDEX] * cfg.path_horizon_s
            window[steps] = f[b, : lengths[k], WINDOW_INDEX] > 0.5
        i = j
    return interval, window


def window_input(samples, inputs: tuple[np.ndarray, np.ndarray] | None = None, cut_s: float = RULE.ttc_positive_s):
    """Interacting when the window input's interval drops below ``cut_s``; window = longest in-window run."""
    interval, window = inputs if inputs is not None else window_inputs(samples)
    below = np.zeros(len(samples), bool)
    if len(interval):
        np.logical_or.at(below, _pair_of_step(samples.offsets), interval < cut_s)
    start, end = longest_runs(window, samples.offsets)
    return Decisions(below, start, end)


# ---------------------------------------------------------------------------------------------------------
# (c) the standstill heuristic


@dataclass(frozen=True)
class _Runs:
    """Candidate standstills (one agent of one pair) and the pair's steps around each, expanded: the run's
    own steps and :data:`LOOKAROUND_S` either side."""

    pair: np.ndarray  # [R]
    duration_s: np.ndarray  # [R]
    seg: np.ndarray  # [R+1] offsets of each run's expanded steps
    local: np.ndarray  # [E] step inside the pair
    during: np.ndarray  # [E] bool: inside the standstill
    ahead: np.ndarray  # [E] float32, the other's centre along the standing car's heading at its first step
    left: np.ndarray  # [E] float32, to its left
    other_speed: np.ndarray  # [E] float32


def standstill_runs(
    samples, stop_speed_mps: float = RULE.stop_speed_mps, min_s: float = 0.5, around_s: float = LOOKAROUND_S
) -> _Runs:
    """Every standstill longer than ``min_s`` of either car of every pair, with the other car's position in
    the standing car's frame (at the standstill's first step) from ``around_s`` before the standstill to
    ``around_s`` after it (within the pair)."""
    f = samples.features
    offsets = np.asarray(samples.offsets)
    pair_of = _pair_of_step(offsets)
    first_of_pair = np.zeros(len(f), bool)
    first_of_pair[offsets[:-1][np.diff(offsets) > 0]] = True
    parts = []
    for a in (0, 1):
        standing = np.hypot(f[:, a, 2], f[:, a, 3]) < stop_speed_mps
        begins = standing & (first_of_pair | ~np.r_[False, standing[:-1]])
        ids = (np.cumsum(begins) * standing)[standing]
        where = np.flatnonzero(standing)
        if len(where) == 0:
            continue
        cut = np.r_[0, np.flatnonzero(np.diff(ids)) + 1]
        first, count = where[cut], np.diff(np.r_[cut, len(ids)])
        keep = count * STEP_S > min_s
        parts.append((np.full(keep.sum(), a), first[keep], count[keep]))
    if not parts:
        z = np.zeros(0)
        return _Runs(z.astype(np.int64), z, np.zeros(1, np.int64), z.astype(np.int64), z.astype(bool), z, z, z)
    agent, first, count = (np.concatenate(x) for x in zip(*parts, strict=True))
    pair = pair_of[first]
    margin = round(around_s / STEP_S)
    lo = np.maximum(first - margin, offsets[pair])  # global steps [lo, hi) of each run's expansion
    hi = np.minimum(first + count + margin, offsets[pair + 1])
    seg = np.r_[0, np.cumsum(hi - lo)].astype(np.int64)
    run_of = np.repeat(np.arange(len(pair)), hi - lo)
    g = lo[run_of] + np.arange(seg[-1]) - seg[run_of]  # global step
    a = agent[run_of]
    anchor = first[run_of]
    origin = f[anchor, a, 0:2]
    c, s = f[anchor, a, 4], f[anchor, a, 5]
    other = f[g, 1 - a]
    dx, dy = other[:, 0] - origin[:, 0], other[:, 1] - origin[:, 1]
    return _Runs(
        pair=pair,
        duration_s=count * STEP_S,
        seg=seg,
        local=g - offsets[pair][run_of],
        during=(g >= anchor) & (g < anchor + count[run_of]),
        ahead=(dx * c + dy * s).astype(np.float32),
        left=(dy * c - dx * s).astype(np.float32),
        other_speed=np.hypot(other[:, 2], other[:, 3]).astype(np.float32),
    )


def _box_hits(runs: _Runs, p: StandstillParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per run: whether the other is in the box during the standstill, and the window (pair steps)."""
    R = len(runs.pair)
    if R == 0:
        return np.zeros(0, bool), np.zeros(0, np.int64), np.zeros(0, np.int64)
    lo, hi, half = p.offset_m, p.offset_m + p.depth_m, p.width_m / 2
    inside = (runs.ahead >= lo) & (runs.ahead <= hi) & (np.abs(runs.left) <= half)
    if p.other_moving:
        inside &= runs.other_speed >= p.stop_speed_mps
    big = np.iinfo(np.int64).max
    idx = np.arange(len(inside))
    starts = runs.seg[:-1]
    k = np.minimum.reduceat(np.where(inside & runs.during, idx, big), starts)
    fires = k < big
    k = np.where(fires, k, starts)
    run_of = np.repeat(np.arange(R), np.diff(runs.seg))
    after = idx >= k[run_of]
    out = np.minimum.reduceat(np.where(~inside & after, idx, big), starts)
    last = np.where(out < big, out - 1, runs.seg[1:] - 1)
    da = np.maximum(np.maximum(lo - runs.ahead, runs.ahead - hi), 0)
    db = np.maximum(np.abs(runs.left) - half, 0)
    far = da * da + db * db > p.approach_m**2
    before = np.maximum.reduceat(np.where(far & ~after, idx, -1), starts)
    begin = np.where(before >= 0, before + 1, starts)
    return fires, runs.local[begin], runs.local[last]


def _pair_windows(n: int, pair: np.ndarray, fires: np.ndarray, start: np.ndarray, end: np.ndarray) -> Decisions:
    """Per pair: fired when any of its runs fired; the window of the earliest-starting firing run."""
    decided, s, e = np.zeros(n, bool), np.full(n, -1, np.int64), np.full(n, -1, np.int64)
    r = np.flatnonzero(fires)
    if len(r):
        r = r[np.lexsort((start[r], pair[r]))]
        r = r[np.r_[True, pair[r][1:] != pair[r][:-1]]]
        decided[pair[r]] = True
        s[pair[r]], e[pair[r]] = start[r], end[r]
    return Decisions(decided, s, e)


def combine(first: Decisions, otherwise: Decisions) -> Decisions:
    """``first`` where it decides a pair interacting (its window), else ``otherwise``."""
    d = first.decided
    return Decisions(
        d | otherwise.decided, np.where(d, first.start, otherwise.start), np.where(d, first.end, otherwise.end)
    )


def standstill(
    samples, params: StandstillParams = FITTED, fallback: Decisions | None = None, runs: _Runs | None = None
) -> Decisions:
    """The standstill heuristic, else ``fallback`` (default: :func:`window_input`)."""
    runs = runs if runs is not None else standstill_runs(samples, params.stop_speed_mps)
    fires, start, end = _box_hits(runs, params)
    fires &= runs.duration_s > params.standing_s
    fallback = fallback if fallback is not None else window_input(samples)
    return combine(_pair_windows(len(samples), runs.pair, fires, start, end), fallback)


def _f1(labels: np.ndarray, decided: np.ndarray) -> float:
    """Every-pair F1 for the grid search: 0 where there is nothing to score."""
    return detection_metrics(labels, decided)["f1"] or 0.0


def fit_standstill(
    samples, fallback: Decisions | None = None, grid: dict[str, Sequence] | None = None, log: Callable | None = None
) -> tuple[StandstillParams, list[dict]]:
    """The grid point with the best every-pair F1 on ``samples`` (training recordings only), ties broken by
    when IoU@0.6 accuracy over the positives, then by grid order; and every point's scores.

    Args:
        samples: every pair of the training recordings.
        fallback: the decisions where the heuristic does not fire (default: :func:`window_input`).
        grid: values per :class:`StandstillParams` field (default :data:`GRID`).
    Returns:
        The fitted parameters and one ``{params..., "f1", "when_iou_acc"}`` row per grid point (when accuracy
        None where the F1 is below the best so far).
    """
    from idenet_train.evaluate import window_hits

    grid = dict(GRID if grid is None else grid)
    unknown = set(grid) - set(StandstillParams.__dataclass_fields__)
    if unknown:
        raise ValueError(f"unknown standstill parameter(s) {', '.join(sorted(unknown))}")
    if len(samples) == 0:
        raise ValueError("no samples to fit the standstill heuristic on")
    fallback = fallback if fallback is not None else window_input(samples)
    speeds = grid.pop("stop_speed_mps", (RULE.stop_speed_mps,))
    standing = grid.pop("standing_s", (StandstillParams.standing_s,))
    names = list(grid)
    positive = (samples.whether == POSITIVE) & (samples.when_start >= 0)
    rows, best, best_key = [], None, None
    for speed in speeds:
        runs = standstill_runs(samples, speed, min_s=min(standing) - STEP_S / 2)
        for values in itertools.product(*grid.values()):
            base = StandstillParams(stop_speed_mps=speed, **dict(zip(names, values, strict=True)))
            fires, start, end = _box_hits(runs, base)
            for S in standing:
                params = replace(base, standing_s=S)
                dec = combine(
                    _pair_windows(len(samples), runs.pair, fires & (runs.duration_s > S), start, end), fallback
                )
                f1 = _f1(samples.whether, dec.decided)
                when = None  # only where it can break a tie with the best F1 (it costs a pass over the pairs)
                if best_key is None or f1 >= best_key[0]:
                    hits = window_hits(samples, dec.windows)
                    when = float(hits[positive].mean()) if positive.any() else 0.0
                    if best_key is None or (f1, when) > best_key:
                        best, best_key = params, (f1, when)
                rows.append({**params.to_dict(), "f1": f1, "when_iou_acc": when})
            if log is not None:
                log(f"{base}: best so far {best_key}")
    return best, rows


def fit_on_cache(
    cache, scenarios: Sequence[str] | None = None, grid: dict[str, Sequence] | None = None, log: Callable | None = None
) -> tuple[StandstillParams, dict]:
    """:func:`fit_standstill` on every pair of the training recordings of ``scenarios`` in the label cache;
    returns the parameters and a record of the fit (scenarios, pairs, F1 and when accuracy, seconds)."""
    from idenet_train.dataset import load_samples

    t0 = time.perf_counter()
    train = load_samples(cache, scenarios, "train")
    fallback = window_input(train)
    params, rows = fit_standstill(train, fallback, grid, log)
    best = next(r for r in rows if StandstillParams(**{k: r[k] for k in params.to_dict()}) == params)
    record = {
        "scenarios": sorted(set(train.scenario.tolist())),
        "n_pairs": len(train),
        "recordings": len(set(zip(train.scenario.tolist(), train.recording.tolist(), strict=True))),
        "f1": best["f1"],
        "when_iou_acc": best["when_iou_acc"],
        "window_input_f1": _f1(train.whether, fallback.decided),
        "grid": {k: list(v) for k, v in (GRID if grid is None else grid).items()},
        "seconds": time.perf_counter() - t0,
    }
    return params, record


# ---------------------------------------------------------------------------------------------------------
# (d) the network


def network(model, samples, preds: Predictions | None = None) -> tuple[Decisions, Predictions]:
    """The network's decisions (``p_whether`` above the model's threshold, longest run of ``p_when > 0.5``)
    and its predictions."""
    preds = preds if preds is not None else predict(model, samples)
    windows = predicted_windows(preds)
    start = np.array([w[0] for w in windows], np.int64)
    end = np.array([w[1] for w in windows], np.int64)
    return Decisions(preds.p_whether > model.cfg.whether_threshold, start, end), preds


# ---------------------------------------------------------------------------------------------------------
# scoring


def as_predictions(samples, decisions: Decisions) -> Predictions:
    """Hard 0/1 predictions (one type) laid out like ``samples``, for the balanced metric code."""
    offsets = np.asarray(samples.offsets)
    p_when = np.zeros(int(offsets[-1]), np.float32)
    has = np.flatnonzero(decisions.start >= 0)
    if len(has):
        p_when[ragged_rows(offsets[has] + decisions.start[has], decisions.end[has] - decisions.start[has] + 1)] = 1.0
    return Predictions(decisions.decided.astype(np.float32), p_when, np.ones((len(p_when), 1), np.float32), offsets)


def score(samples, decisions: Decisions, balanced: np.ndarray) -> dict:
    """One method's figures: every pair (pooled, per scenario, per rule source, by pair length) and the
    paper's balanced whether/when accuracy on the pairs ``balanced``."""
    every = every_pair_metrics(samples, decisions.decided, decisions.windows)
    every["length_bins"] = length_bins(samples, decisions.decided)
    every["n_labelled"] = int((samples.whether != NOT_SURE).sum())
    preds = as_predictions(samples, decisions)
    return {"every_pair": every, "balanced": whether_when_metrics(samples.subset(balanced), preds.subset(balanced))}


def baseline_table(
    samples,
    checkpoint=None,
    params: StandstillParams = FITTED,
    seed: int = 0,
    batch_size: int = 64,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Every method of the module scored on ``samples`` (one split's every pair).

    Args:
        samples: every co-present pair of the split's recordings (``load_samples(..., balanced=False)``).
        checkpoint: a :class:`~idenet_train.checkpoint.Checkpoint`, an :class:`~idenet_train.model.IDENet`
            or a checkpoint path for the network row; None leaves it out.
        params: the standstill heuristic's constants (fitted on training recordings).
        seed: of the balanced subset and of the network's random rotations.
    Returns:
        ``{"methods": {name: score(...)}, "standstill_params": ..., "network": extras or None, "seconds": ...}``;
        the network's extras are its calibration, rotation and mirror agreement and the paper's type metrics.
    Raises:
        ValueError: for empty samples or a path that is no checkpoint.

    Example:
        >>> table = baseline_table(load_samples("cache/labels", split="val"), "runs/v2/best.pt")
        >>> table["methods"]["standstill"]["every_pair"]["f1"]
    """
    from idenet_train.dataset import balanced_index

    if len(samples) == 0:
        raise ValueError("no samples to score")
    say = log or (lambda _msg: None)
    t0 = time.perf_counter()
    balanced = balanced_index(samples, seed)
    decisions = {"rules_no_map": rules_no_map(samples)}
    say(f"window input on {len(samples)} pairs ...")
    decisions["window_input"] = window_input(samples)
    decisions["standstill"] = standstill(samples, params, decisions["window_input"])
    network_extras = None
    if checkpoint is not None:
        model = _model_of(checkpoint)
        say("network: predictions, a random rotation and the mirror image ...")
        decisions["network"], preds = network(model, samples, predict(model, samples, batch_size))
        rotated = predict(model, samples, batch_size, rotation_seed=seed)
        network_extras = {**robustness(model, samples, preds, batch_size), **type_metrics(preds, rotated)}
    methods = {name: score(samples, d, balanced) for name, d in decisions.items()}
    if network_extras is not None:
        methods["network"]["every_pair"]["calibration"] = network_extras["calibration"]
    return {
        "methods": methods,
        "standstill_params": params.to_dict(),
        "network": network_extras,
        "n_pairs": len(samples),
        "seconds": time.perf_counter() - t0,
    }


def _model_of(checkpoint):
    from idenet_train.checkpoint import Checkpoint, load_checkpoint
    from idenet_train.model import IDENet

    if isinstance(checkpoint, IDENet):
        return checkpoint
    if isinstance(checkpoint, Checkpoint):
        return checkpoint.model
    return load_checkpoint(checkpoint).model
