"""What the *what* types mean: per-type motion, their order inside windows, stable names and robustness.

The paper (its section "Differences among Learned Interaction Patterns" and the user study) reads its
three types as: **Noticing** farther apart than Yielding and faster than Caution; **Yielding** one car
slows or waits while the other proceeds; **Caution** the smallest relative speed; within a window they
follow each other as N -> Y -> C; each appears in a sizeable share of the interacting pairs (0.60 / 0.90 /
0.50). This module measures each of those on a model's predictions so that the claims are checked, not
assumed (:func:`paper_claims`), and measures whether the types survive new recordings (names per split,
:func:`names_by_split`) and harmless changes of the input (:func:`robustness`).

Definitions:
- a *window step* lies inside its pair's predicted window (the longest run of ``p_when > 0.5``), on every
  pair as :func:`idenet_train.evaluate.type_metrics` counts them; its type is the argmax of ``p_what``;
- an *interacting pair* is one ``idenet-tag`` reports as interacting: ``p_whether`` above the model's
  ``whether_threshold`` and a window;
  pattern and appearance shares are over those pairs (the ``pattern`` column users see);
- per step, the *slow car* is the slower of the two, the other the *fast car*; accelerations are the
  central difference of the speed over ``evaluate.ACCEL_HALF_SPAN`` steps either side, inside the pair;
- a step is *yield-like* (one car slows or waits while the other proceeds) when the slow car waits
  (speed below ``WAIT_MPS``) or brakes (below ``BRAKE_MPS2``) while the fast car drives (above
  ``PROCEED_MPS``) without braking;
- time to the conflict point: each car's remaining arc length to its point of the paths' first meeting
  over its speed (:func:`idenet_train.features.path_features`, the TTC rule's geometry), for steps at which
  both cars still have that point ahead and reach it within the model's ``path_horizon_s``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from itertools import pairwise

import numpy as np

from idenet_train.evaluate import (
    BRAKE_MPS2,
    NAME_MARGIN,
    Predictions,
    name_types,
    predict,
    predicted_windows,
    reflect,
    step_accelerations,
    window_steps,
)

#: The paper's order of the types inside a window.
ORDER = ("Noticing", "Yielding", "Caution")
#: A car slower than this (m/s) is waiting.
WAIT_MPS = 1.0
#: A car faster than this (m/s) proceeds.
PROCEED_MPS = 2.0
#: Runs of one type shorter than this many steps (0.5 s) are merged into the run before them in the
#: "merged" transitions and patterns, so that flickers of a step or two are not counted as changes.
MIN_RUN_STEPS = 5
#: The paper's thresholds: share of type changes in N -> Y -> C order, share of pairs each type appears in.
ORDER_SHARE = 0.7
APPEAR_SHARE = 0.3
#: The issue's robustness targets: per-frame agreement under a mirror image, a rotation, 0.1 m noise.
TARGETS = {"mirror": 0.95, "rotation": 0.99, "noise": 0.97}
#: Largest gap between the train and test type shares for the types to count as generalising.
SHARE_GAP = 0.03


@dataclass(frozen=True)
class WindowTypes:
    """The types a model gives one sample table: per window step its type, per pair its window."""

    names: tuple[str, ...]  # per output index
    windows: list[tuple[int, int]]  # [N] inclusive window per pair, (-1, -1) without one
    interacting: np.ndarray  # [N] bool: p_whether above the threshold and a window (what idenet-tag reports)
    steps: np.ndarray  # [M] global step index of every window step
    pair: np.ndarray  # [M] its pair
    type_index: np.ndarray  # [M] argmax type

    def shares(self, among: np.ndarray | None = None) -> np.ndarray:
        """Share of each output type among the window steps (those where ``among`` [M] is true)."""
        types = self.type_index if among is None else self.type_index[among]
        counts = np.bincount(types, minlength=len(self.names)).astype(np.float64)
        return counts / max(1.0, counts.sum())

    def sequences(self, interacting_only: bool = True) -> list[tuple[int, np.ndarray]]:
        """(pair, types of its window steps in time order) per pair with a window."""
        bounds = np.flatnonzero(np.diff(np.r_[-1, self.pair, -1]))  # run starts (pairs are in order)
        out = []
        for a, b in pairwise(bounds):
            i = int(self.pair[a])
            if not interacting_only or self.interacting[i]:
                out.append((i, self.type_index[a:b]))
        return out


def window_types(preds: Predictions, names: Sequence[str], whether_threshold: float = 0.5) -> WindowTypes:
    """The window steps and their types from ``preds`` (windows as :mod:`idenet_train.evaluate` reads them);
    a pair interacts above ``whether_threshold`` (the model's ``ModelConfig.whether_threshold``)."""
    windows = predicted_windows(preds)
    steps = window_steps(preds, windows)
    lengths = np.array([e - s + 1 if s >= 0 else 0 for s, e in windows], dtype=np.int64)
    has = np.array([s >= 0 for s, _ in windows], dtype=bool)
    return WindowTypes(
        names=tuple(names),
        windows=windows,
        interacting=has & (preds.p_whether > whether_threshold),
        steps=steps,
        pair=np.repeat(np.arange(len(windows)), lengths),
        type_index=preds.p_what[steps].argmax(axis=1) if len(steps) else np.zeros(0, dtype=np.int64),
    )


def step_motion(samples, frame_interval_ms: float = 100) -> dict[str, np.ndarray]:
    """Per step: ``distance_m`` [S], ``rel_speed_mps`` [S], ``speed_mps`` [S,2], ``accel_mps2`` [S,2]."""
    f = samples.features
    speed = np.linalg.norm(f[:, :, 2:4], axis=-1).astype(np.float64)  # [S,2]
    return {
        "distance_m": np.linalg.norm(f[:, 0, 0:2] - f[:, 1, 0:2], axis=-1).astype(np.float64),
        "rel_speed_mps": np.linalg.norm(f[:, 0, 2:4] - f[:, 1, 2:4], axis=-1).astype(np.float64),
        "speed_mps": speed,
        "accel_mps2": step_accelerations(speed, samples.offsets, frame_interval_ms),
    }


def time_to_point(samples, pairs: Sequence[int], cfg) -> np.ndarray:
    """Per step [S,2], each car's time (s) to its point of the paths' first meeting, NaN where a car has
    passed it, the paths never meet, or it lies beyond ``cfg.path_horizon_s`` (pairs not in ``pairs``: NaN)."""
    import torch

    from idenet_train.features import path_features

    out = np.full((int(samples.offsets[-1]), 2), np.nan)
    cfg = replace(cfg, window_features=False)
    with torch.no_grad():
        for i in pairs:
            rows = slice(int(samples.offsets[i]), int(samples.offsets[i + 1]))
            raw = torch.from_numpy(np.ascontiguousarray(samples.features[rows], dtype=np.float32))[None]
            mask = torch.ones(raw.shape[:2], dtype=torch.bool)
            path = path_features(raw[..., 0:2], raw[..., 2:4], mask, cfg, raw[:, 0, :, 6])[0].numpy()  # [T,2,10]
            passed, ttc = path[:, :, 3], path[:, :, 4] * cfg.path_horizon_s
            out[rows] = np.where((passed < 0.5) & (path[:, :, 4] < 1.0), ttc, np.nan)
    return out


def _stats(values: np.ndarray) -> dict[str, float | None]:
    values = values[np.isfinite(values)]
    if not len(values):
        return {"mean": None, "median": None, "q25": None, "q75": None}
    q25, median, q75 = np.percentile(values, [25, 50, 75])
    return {"mean": float(values.mean()), "median": float(median), "q25": float(q25), "q75": float(q75)}


def step_table(samples, wt: WindowTypes, cfg, frame_interval_ms: int = 100) -> dict[str, np.ndarray]:
    """Per window step, the motion each type is described by (keys of :func:`type_profile`)."""
    motion = step_motion(samples, frame_interval_ms)
    s = wt.steps
    speed, accel = motion["speed_mps"][s], motion["accel_mps2"][s]
    slow = speed.argmin(axis=1)
    rows = np.arange(len(s))
    slow_speed, fast_speed = speed[rows, slow], speed[rows, 1 - slow]
    slow_accel, fast_accel = accel[rows, slow], accel[rows, 1 - slow]
    ttp = time_to_point(samples, np.unique(wt.pair), cfg)[s]
    return {
        "distance_m": motion["distance_m"][s],
        "rel_speed_mps": motion["rel_speed_mps"][s],
        "slow_speed_mps": slow_speed,
        "fast_speed_mps": fast_speed,
        "slow_accel_mps2": slow_accel,
        "fast_accel_mps2": fast_accel,
        "speed_gap_mps": fast_speed - slow_speed,
        "slow_decelerates": (slow_accel < fast_accel).astype(np.float64),
        "yield_like": (
            ((slow_speed < WAIT_MPS) | (slow_accel < BRAKE_MPS2))
            & (fast_speed > PROCEED_MPS)
            & (fast_accel >= BRAKE_MPS2)
        ).astype(np.float64),
        "both_brake": ((slow_accel < BRAKE_MPS2) & (fast_accel < BRAKE_MPS2)).astype(np.float64),
        "ttp_first_s": np.nanmin(np.where(np.isnan(ttp), np.inf, ttp), axis=1),
        "ttp_second_s": np.nanmax(np.where(np.isnan(ttp), -np.inf, ttp), axis=1),
        "point_ahead": np.isfinite(ttp).all(axis=1).astype(np.float64),
    }


def type_profile(table: dict[str, np.ndarray], wt: WindowTypes) -> dict[str, dict]:
    """Per type name: its steps, share of window steps and of interacting pairs it appears in, and the
    statistics (mean, median, quartiles) of every quantity of :func:`step_table`; shares of steps for the
    0/1 quantities (``slow_decelerates``, ``yield_like``, ``both_brake``, ``point_ahead``). The times to the
    conflict point are over the steps with the point ahead of both cars."""
    shares = wt.shares()
    appear = appearance(wt)
    ahead = table["point_ahead"] > 0
    out = {}
    for c, name in enumerate(wt.names):
        sel = wt.type_index == c
        entry: dict = {"steps": int(sel.sum()), "step_share": float(shares[c]), "pair_share": appear[name]}
        for key, values in table.items():
            if key in ("slow_decelerates", "yield_like", "both_brake", "point_ahead"):
                entry[key] = float(values[sel].mean()) if sel.any() else None
            elif key.startswith("ttp_"):
                entry[key] = _stats(values[sel & ahead])
            else:
                entry[key] = _stats(values[sel])
        out[name] = entry
    return out


def appearance(wt: WindowTypes) -> dict[str, float | None]:
    """Share of interacting pairs in whose window each type appears at least once."""
    seqs = wt.sequences()
    if not seqs:
        return {name: None for name in wt.names}
    return {name: float(np.mean([(types == c).any() for _, types in seqs])) for c, name in enumerate(wt.names)}


def merge_short_runs(types: np.ndarray, min_run: int) -> np.ndarray:
    """``types`` with every run shorter than ``min_run`` steps given the type of the run before it (the
    first run keeps its own), so that one-step flickers do not count as changes."""
    types = np.asarray(types).copy()
    if min_run <= 1 or len(types) == 0:
        return types
    starts = np.flatnonzero(np.diff(np.r_[-1, types]))
    ends = np.r_[starts[1:], len(types)]
    for s, e in zip(starts[1:], ends[1:], strict=True):
        if e - s < min_run:
            types[s:e] = types[s - 1]
    return types


def transitions(wt: WindowTypes, min_run: int = 1) -> dict:
    """Type changes inside the windows of interacting pairs: the count of each ``"A>B"`` change (by name)
    and the share of changes that go forward in the paper's order N -> Y -> C (``in_order_share``)."""
    rank = {name: ORDER.index(name) if name in ORDER else len(ORDER) for name in wt.names}
    counts: Counter[str] = Counter()
    forward = 0
    for _, types in wt.sequences():
        types = merge_short_runs(types, min_run)
        change = np.flatnonzero(types[1:] != types[:-1])
        for k in change:
            a, b = wt.names[types[k]], wt.names[types[k + 1]]
            counts[f"{a}>{b}"] += 1
            forward += rank[a] < rank[b]
    n = sum(counts.values())
    return {
        "min_run": min_run,
        "changes": n,
        "in_order_share": forward / n if n else None,
        "counts": dict(counts.most_common()),
        "windows_with_change": sum(1 for _, t in wt.sequences() if (np.diff(merge_short_runs(t, min_run)) != 0).any()),
    }


def patterns(wt: WindowTypes, min_run: int = 1) -> dict[str, float]:
    """Share of interacting pairs per pattern, in the SDK's format (``noticing>yielding``), commonest first."""
    seqs = wt.sequences()
    counts: Counter[str] = Counter()
    for _, types in seqs:
        types = merge_short_runs(types, min_run)
        names = [wt.names[int(types[0])].lower()] if len(types) else []
        for k in np.flatnonzero(types[1:] != types[:-1]):
            names.append(wt.names[int(types[k + 1])].lower())
        counts[">".join(names)] += 1
    return {p: c / len(seqs) for p, c in counts.most_common()}


def paper_claims(profile: dict[str, dict], order: dict) -> list[dict]:
    """The paper's claims about the types, each with ``holds`` (None when a type is missing) and the
    numbers it was decided on (means over window steps; pair shares over interacting pairs)."""

    def mean(name: str, key: str) -> float | None:
        entry = profile.get(name, {}).get(key)
        return entry.get("mean") if isinstance(entry, dict) else entry

    def compare(values: dict[str, float | None], test: Callable[..., bool]) -> bool | None:
        return None if any(v is None for v in values.values()) else bool(test(*values.values()))

    claims = []

    def add(claim: str, values: dict, test: Callable[..., bool]) -> None:
        claims.append({"claim": claim, "holds": compare(values, test), "values": values})

    add(
        "Noticing farther apart than Yielding (mean distance, m)",
        {"Noticing": mean("Noticing", "distance_m"), "Yielding": mean("Yielding", "distance_m")},
        lambda n, y: n > y,
    )
    add(
        "Noticing faster than Caution (mean relative speed, m/s)",
        {"Noticing": mean("Noticing", "rel_speed_mps"), "Caution": mean("Caution", "rel_speed_mps")},
        lambda n, c: n > c,
    )
    add(
        "Caution the smallest relative speed (mean, m/s)",
        {name: mean(name, "rel_speed_mps") for name in ORDER},
        lambda n, y, c: c < n and c < y,
    )
    add(
        "Yielding: one car slows or waits while the other proceeds (share of yield-like steps, highest in Yielding)",
        {name: mean(name, "yield_like") for name in ORDER},
        lambda n, y, c: y > n and y > c,
    )
    add(
        f"type changes in the order N > Y > C: at least {ORDER_SHARE:.0%}",
        {"in_order_share": order.get("in_order_share")},
        lambda s: s >= ORDER_SHARE,
    )
    add(
        f"each type in at least {APPEAR_SHARE:.0%} of interacting pairs",
        {name: profile.get(name, {}).get("pair_share") for name in ORDER},
        lambda *shares: min(shares) >= APPEAR_SHARE,
    )
    return claims


@dataclass(frozen=True)
class TypeReport:
    """:func:`describe_types` of one split: the window types, the per-step table and the summary."""

    types: WindowTypes
    table: dict[str, np.ndarray]  # per window step, :func:`step_table`
    summary: dict  # JSON-ready


def describe_types(samples, preds: Predictions, names: Sequence[str], cfg, frame_interval_ms: int = 100) -> TypeReport:
    """Everything above for one sample table and its predictions: shares, per-type profile, transitions
    (raw, and with runs under ``MIN_RUN_STEPS`` steps merged), patterns and the paper's claims."""
    wt = window_types(preds, names, cfg.whether_threshold)
    table = step_table(samples, wt, cfg, frame_interval_ms)
    profile = type_profile(table, wt)
    order = transitions(wt)
    merged = transitions(wt, min_run=MIN_RUN_STEPS)
    summary = {
        "pairs": len(samples),
        "window_pairs": sum(1 for s, _ in wt.windows if s >= 0),
        "interacting_pairs": int(wt.interacting.sum()),
        "window_steps": len(wt.steps),
        "type_shares": dict(zip(names, wt.shares().tolist(), strict=True)),
        "profile": profile,
        "transitions": order,
        "transitions_merged": merged,
        "patterns": patterns(wt),
        "patterns_merged": patterns(wt, min_run=MIN_RUN_STEPS),
        "claims": paper_claims(profile, order),
        "claims_merged": paper_claims(profile, merged),
    }
    return TypeReport(wt, table, summary)


def claim_lines(summary: dict) -> list[str]:
    """The paper's claims as printable lines: verdict, claim, the numbers it was decided on."""
    verdict = {True: "holds", False: "FAILS", None: "n/a"}
    lines = []
    for claim in summary["claims"]:
        values = ", ".join(f"{k} {_fmt(v)}" for k, v in claim["values"].items())
        lines.append(f"{verdict[claim['holds']]:>5}  {claim['claim']}: {values}")
    return lines


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}"


# -- robustness -------------------------------------------------------------------------------------------


def rotate_features(features: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Raw features [S,2,F] rotated about the origin by ``angle`` [S] (radians, one per step)."""
    out = np.array(features, copy=True)
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    for i in (0, 2, 4):  # position, velocity, heading (cos, sin)
        x, y = features[..., i], features[..., i + 1]
        out[..., i], out[..., i + 1] = c * x - s * y, s * x + c * y
    return out


def noisy_features(features: np.ndarray, sigma_m: float, rng: np.random.Generator) -> np.ndarray:
    """Raw features with independent Gaussian noise of ``sigma_m`` metres on every x and y."""
    out = np.array(features, copy=True)
    out[..., 0:2] += rng.normal(0.0, sigma_m, out[..., 0:2].shape).astype(out.dtype)
    return out


def transformed(samples, kind: str, seed: int = 0, noise_m: float = 0.1):
    """``samples`` under one of ``mirror``, ``rotation`` (one random angle per pair) or ``noise``."""
    rng = np.random.default_rng(seed)
    if kind == "mirror":
        return reflect(samples)
    if kind == "rotation":
        angle = rng.uniform(0, 2 * np.pi, len(samples.offsets) - 1)
        features = rotate_features(samples.features, np.repeat(angle, np.diff(samples.offsets)))
    elif kind == "noise":
        features = noisy_features(samples.features, noise_m, rng)
    else:
        raise ValueError(f"unknown transform {kind!r}; choose mirror, rotation or noise")
    return replace(samples, features=features.astype(samples.features.dtype))


def agreement(preds: Predictions, other: Predictions) -> float | None:
    """Share of ``preds``' window steps whose argmax type ``other`` gives too."""
    steps = window_steps(preds, predicted_windows(preds))
    if not len(steps):
        return None
    return float((preds.p_what[steps].argmax(axis=1) == other.p_what[steps].argmax(axis=1)).mean())


def robustness(model, samples, seed: int = 0, noise_m: float = 0.1, batch_size: int = 64) -> dict:
    """Per-frame type agreement over the window steps under a mirror image, a random rotation per pair and
    ``noise_m`` of position noise, each with its target (:data:`TARGETS`) and whether it is met."""
    base = predict(model, samples, batch_size)
    out: dict = {"window_steps": len(window_steps(base, predicted_windows(base)))}
    for kind in ("mirror", "rotation", "noise"):
        value = agreement(base, predict(model, transformed(samples, kind, seed, noise_m), batch_size))
        out[kind] = {
            "agreement": value,
            "target": TARGETS[kind],
            "met": None if value is None else value >= TARGETS[kind],
        }
    return out


def trajectory_gain(model, samples, batch_size: int = 64) -> dict:
    """What the types buy the paper's downstream task: the trajectory predictor's error (the training loss,
    mean squared displacement error in normalised units) on ``samples`` with each step's type probabilities,
    and with every step given the batch's mean type probabilities instead (the same decoders, no per-step
    type). ``gain`` is the share of the error the per-step types remove."""
    import torch

    from idenet_train.batching import lengths_of, make_batch, sequential_batches
    from idenet_train.losses import traj_loss

    model.eval()
    sums, steps = np.zeros(2), 0
    with torch.no_grad():
        for index in sequential_batches(lengths_of(samples), batch_size):
            batch = make_batch(samples, index)
            mask = batch.mask.bool()
            out = model.tag(batch.raw, batch.mask)
            mean = out["p_what"][mask].mean(dim=0).expand_as(out["p_what"])
            n = int(mask.sum())
            for k, p_what in enumerate((out["p_what"], mean)):
                future = model.predict(out["x"], mask, out["p_when"], p_what)
                sums[k] += float(traj_loss(future, out["x"][..., :2], mask)) * n
            steps += n
    typed, mean = sums / max(steps, 1)
    return {"error_with_types": typed, "error_mean_types": mean, "gain": float(1 - typed / mean) if mean else None}


def shares_by_scenario(wt: WindowTypes, scenario: np.ndarray) -> dict[str, dict[str, float]]:
    """Type shares among the window steps of each scenario (``scenario`` [N] per pair): the pooled shares
    mix the scenarios in whatever proportion a split's recordings hold them."""
    step_scenario = scenario[wt.pair]
    return {
        str(name): dict(zip(wt.names, wt.shares(step_scenario == name).tolist(), strict=True))
        for name in np.unique(step_scenario)
    }


def share_gap(train: dict[str, float], test: dict[str, float]) -> dict:
    """The largest difference between the train and test type shares, and whether it is within
    :data:`SHARE_GAP`."""
    gap = max(abs(train[name] - test[name]) for name in train)
    return {"gap": float(gap), "limit": SHARE_GAP, "met": bool(gap <= SHARE_GAP)}


# -- stable names -----------------------------------------------------------------------------------------


def names_by_split(model, splits: dict[str, object], batch_size: int = 64) -> dict:
    """Name the types on each split's samples separately (:func:`idenet_train.evaluate.name_types`) and
    say whether the names agree and every deciding margin is at least :data:`NAME_MARGIN`.

    ``splits`` maps a split name to its samples (e.g. :func:`idenet_train.train.naming_pairs` of each).
    """
    per_split = {}
    for split, samples in splits.items():
        names, signature = name_types(samples, predict(model, samples, batch_size))
        per_split[split] = {"names": names, "signature": signature}
    margins = [
        m for entry in per_split.values() for m in entry["signature"].get("margins", {}).values() if m is not None
    ]
    first = next(iter(per_split.values()))["names"] if per_split else []
    agree = all(entry["names"] == first for entry in per_split.values())
    return {
        "splits": per_split,
        "agree": agree,
        "min_margin": min(margins) if margins else None,
        "margin_limit": NAME_MARGIN,
        "stable": bool(agree and margins and min(margins) >= NAME_MARGIN),
    }
