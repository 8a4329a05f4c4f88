"""Evaluation of a trained IDE-Net on whole pairs: whether/when accuracy, type shares and confidence.

Definitions (the paper's, made exact where it is silent):
- whether accuracy: over pairs labelled 0/1, predicted interacting when p_whether is above the model's
  ``whether_threshold`` (fitted on validation; 0.5 before a run is finalized);
- when IoU@0.6 accuracy: over positive pairs with a labelled window; the predicted window is the
  **longest run of consecutive steps with p_when > 0.5** (no run: IoU 0); correct when IoU > 0.6;
- type shares: argmax type over the steps inside every pair's predicted window;
- confident share: of those window steps, the share whose top type probability exceeds 0.9;
- rotation agreement: of those window steps, the share whose argmax type is the same under two
  random rotations of the pair.

On **every pair** (the cache holds every co-present pair of a recording, what ``idenet-tag`` runs on),
the whether decision is scored as users meet it: precision, recall and F1 of ``p_whether`` above the
model's threshold (``ModelConfig.whether_threshold``, fitted on validation) over
pairs labelled 0/1 (not-sure pairs left out), per scenario and overall; recall and when IoU@0.6 accuracy
per rule source (pairs only the stop rule, only the TTC rule, or both call positive); the expected
calibration error over ten equal-width probability bins. The paper's figures above are computed on the
balanced subset (:func:`idenet_train.dataset.balanced_index`) of the same predictions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import torch

from idenet_infer.results import longest_run as sdk_longest_run
from idenet_infer.results import window_iou
from idenet_train.batching import lengths_of, make_batch, sequential_batches
from idenet_train.dataset import balanced_index, ragged_rows
from idenet_train.labels import NOT_SURE, RULE_BOTH, RULE_STOP, RULE_TTC
from idenet_train.model import IDENet

TYPE_NAMES = ("Noticing", "Yielding", "Caution")
IOU_THRESHOLD = 0.6
CONFIDENT = 0.9


@dataclass
class Predictions:
    """Per-pair and per-step outputs, laid out like Samples (steps concatenated, ``offsets`` [N+1])."""

    p_whether: np.ndarray  # [N]
    p_when: np.ndarray  # [S]
    p_what: np.ndarray  # [S,C]
    offsets: np.ndarray  # [N+1]
    whether_logit: np.ndarray | None = None  # [N] before calibration (ModelConfig.whether_scale/bias)

    def steps(self, i: int) -> slice:
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def subset(self, index: np.ndarray) -> Predictions:
        """The predictions of pairs ``index``, laid out like ``Samples.subset(index)``."""
        index = np.asarray(index, dtype=np.int64)
        lengths = np.diff(self.offsets)[index]
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        rows = ragged_rows(self.offsets[index], lengths)
        logit = None if self.whether_logit is None else self.whether_logit[index]
        return Predictions(self.p_whether[index], self.p_when[rows], self.p_what[rows], offsets, logit)


@torch.no_grad()
def predict(
    model: IDENet,
    samples,
    batch_size: int = 64,
    rotation_seed: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Predictions:
    """Run :meth:`IDENet.tag` over every whole pair; ``rotation_seed`` rotates each pair by a random angle;
    ``progress(done, total)`` after each batch, in pairs (every training pair takes minutes)."""
    model.eval()
    lengths = lengths_of(samples)
    n, S = len(lengths), int(samples.offsets[-1])
    p_whether = np.zeros(n, dtype=np.float32)
    logit = np.zeros(n, dtype=np.float32)
    p_when = np.zeros(S, dtype=np.float32)
    p_what = np.zeros((S, model.cfg.n_types), dtype=np.float32)
    angles = None
    if rotation_seed is not None:
        angles = np.random.default_rng(rotation_seed).uniform(0, 2 * np.pi, n).astype(np.float32)
    done = 0
    for index in sequential_batches(lengths, batch_size):
        batch = make_batch(samples, index)
        angle = None if angles is None else torch.from_numpy(angles[index])
        out = model.tag(batch.raw, batch.mask, angle)
        when, what = out["p_when"].numpy(), out["p_what"].numpy()
        p_whether[index] = out["p_whether"].numpy()
        logit[index] = out["whether_logit"].numpy()
        for b, i in enumerate(index):
            steps = slice(int(samples.offsets[i]), int(samples.offsets[i + 1]))
            p_when[steps] = when[b, : lengths[i]]
            p_what[steps] = what[b, : lengths[i]]
        done += len(index)
        if progress is not None:
            progress(done, n)
    return Predictions(p_whether, p_when, p_what, np.asarray(samples.offsets), logit)


def longest_run(active: np.ndarray) -> tuple[int, int]:
    """Inclusive (start, end) of the longest run of True in ``active``; (-1, -1) when there is none.

    The SDK's own window rule, so that the metric scores exactly the windows users are given.
    """
    return sdk_longest_run(active) or (-1, -1)


def predicted_windows(preds: Predictions, cut: float = 0.5) -> list[tuple[int, int]]:
    return [longest_run(preds.p_when[preds.steps(i)] > cut) for i in range(len(preds.p_whether))]


def positive_ious(samples, windows: list[tuple[int, int]]) -> np.ndarray:
    """IoU of each positive pair's predicted window with its labelled one (pairs with a labelled window)."""
    positives = np.flatnonzero((samples.whether == 1) & (samples.when_start >= 0))
    return np.array([window_iou(windows[i], (int(samples.when_start[i]), int(samples.when_end[i]))) for i in positives])


def window_steps(preds: Predictions, windows: list[tuple[int, int]]) -> np.ndarray:
    """Global step indices of every step inside a predicted window."""
    parts = [np.arange(preds.offsets[i] + s, preds.offsets[i] + e + 1) for i, (s, e) in enumerate(windows) if s >= 0]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def whether_when_metrics(samples, preds: Predictions, whether_from_when: bool = False, threshold: float = 0.5) -> dict:
    """Whether accuracy and when IoU@0.6 accuracy (see the module docstring).

    ``whether_from_when`` reads the pair decision from the when head (a window exists), as the paper does
    for its when-only ablation.
    """
    windows = predicted_windows(preds)
    labelled = samples.whether != NOT_SURE
    decided = np.array([s >= 0 for s, _ in windows]) if whether_from_when else preds.p_whether > threshold
    whether_acc = float((decided[labelled] == (samples.whether[labelled] == 1)).mean()) if labelled.any() else None
    ious = positive_ious(samples, windows)
    return {
        "whether_acc": whether_acc,
        "when_iou_acc": float((ious > IOU_THRESHOLD).mean()) if len(ious) else None,
        "when_mean_iou": float(ious.mean()) if len(ious) else None,
        "n_labelled": int(labelled.sum()),
        "n_positive": len(ious),
    }


def fit_when_offset(samples, preds: Predictions, offset: float = 0.0) -> tuple[float, float]:
    """The when-logit offset that maximises when IoU@0.6 accuracy on ``samples``, and that accuracy.

    ``preds`` come from a model whose offset is ``offset``. Windows are read at ``p_when > 0.5``; moving
    that cut to ``q`` on these probabilities is the same as adding ``-logit(q)`` to the logit, so the
    search runs over cuts q in 0.05..0.95 (ties: the cut nearest 0.5, which leaves the model as it is).
    """
    if not ((samples.whether == 1) & (samples.when_start >= 0)).any():
        return offset, float("nan")
    best_cut, best_acc = best_cut_near_half(
        np.arange(0.05, 0.951, 0.05),
        lambda cut: float((positive_ious(samples, predicted_windows(preds, cut)) > IOU_THRESHOLD).mean()),
    )
    return offset - float(np.log(best_cut / (1 - best_cut))), best_acc


def best_cut_near_half(cuts: np.ndarray, score) -> tuple[float, float]:
    """The cut of ``cuts`` (rounded to 2 decimals) with the highest ``score(cut)``, and that score; ties go to
    the cut nearest 0.5, the one that changes a model least."""
    best_cut, best = 0.5, -1.0
    for cut in sorted(np.round(cuts, 2), key=lambda q: abs(q - 0.5)):
        value = score(float(cut))
        if value > best:
            best_cut, best = float(cut), value
    return best_cut, best


def type_metrics(preds: Predictions, preds_rotated: Predictions | None = None) -> dict:
    """Type shares, confident share and (given a second rotation) rotation agreement over window steps."""
    steps = window_steps(preds, predicted_windows(preds))
    C = preds.p_what.shape[1]
    if len(steps) == 0:
        return {"window_steps": 0, "type_shares": [None] * C, "confident_share": None, "rotation_agreement": None}
    what = preds.p_what[steps]
    top = what.argmax(axis=1)
    result = {
        "window_steps": len(steps),
        "type_shares": (np.bincount(top, minlength=C) / len(steps)).tolist(),
        "confident_share": float((what.max(axis=1) > CONFIDENT).mean()),
        "rotation_agreement": None,
    }
    if preds_rotated is not None:
        result["rotation_agreement"] = float((preds_rotated.p_what[steps].argmax(axis=1) == top).mean())
    return result


#: Per-step motion signatures of the naming rule, by key: distance between the cars (m), norm of their
#: relative velocity (m/s), the gap between their speeds (m/s; large when one car slows or waits while the
#: other proceeds), and whether the faster car brakes (0/1: its acceleration below ``BRAKE_MPS2``).
SIGNATURES = ("distance_m", "rel_speed_mps", "speed_gap_mps", "fast_brakes")
#: The deciding signatures must differ by at least this share for the names to count as stable.
NAME_MARGIN = 0.2
#: An acceleration below this (m/s^2) is braking.
BRAKE_MPS2 = -0.5
#: Steps either side of the central difference that gives the acceleration (0.5 s at 100 ms frames).
ACCEL_HALF_SPAN = 5


def step_accelerations(speed: np.ndarray, offsets: np.ndarray, frame_interval_ms: float = 100) -> np.ndarray:
    """Per step [S,2], each car's acceleration (m/s^2) from its ``speed`` [S,2] in pairs that start at
    ``offsets`` (a sample table's): the central difference over :data:`ACCEL_HALF_SPAN` steps either side,
    one-sided at the ends of its pair (0 in one-step pairs)."""
    speed = speed.astype(np.float64)
    lengths = np.diff(offsets)
    start = np.repeat(offsets[:-1], lengths)
    last = np.repeat(offsets[1:] - 1, lengths)
    s = np.arange(len(speed))
    lo, hi = np.maximum(s - ACCEL_HALF_SPAN, start), np.minimum(s + ACCEL_HALF_SPAN, last)
    span = np.maximum(hi - lo, 1)[:, None] * (frame_interval_ms / 1000)
    return (speed[hi] - speed[lo]) / span


def step_signature(samples) -> dict[str, np.ndarray]:
    """Per step, each of :data:`SIGNATURES` from the raw features."""
    f = samples.features
    speed = np.linalg.norm(f[:, :, 2:4], axis=-1)  # [S,2]
    accel = step_accelerations(speed, samples.offsets)
    fast = speed.argmax(axis=1)
    return {
        "distance_m": np.linalg.norm(f[:, 0, 0:2] - f[:, 1, 0:2], axis=-1),
        "rel_speed_mps": np.linalg.norm(f[:, 0, 2:4] - f[:, 1, 2:4], axis=-1),
        "speed_gap_mps": np.abs(speed[:, 0] - speed[:, 1]),
        "fast_brakes": (accel[np.arange(len(f)), fast] < BRAKE_MPS2).astype(np.float64),
    }


#: :func:`name_types`'s rule in one sentence, for reports that say how their types were named.
NAMING_RULE = (
    "Noticing: the type in which the faster car brakes most often; Caution: the one of the other two with the "
    "smaller mean relative speed; Yielding: the other"
)


def name_types(samples, preds: Predictions) -> tuple[list[str], dict]:
    """Names in output order from each type's mean motion signature over window steps, and the signatures.

    The paper's definitions of its three types ("Noticing: two vehicles observe each other ... They slow
    down to avoid collisions, although the speeds may still be relatively high"; "Caution features the
    smallest relative speed"), turned into a rule that needs no distance band: **Noticing** is the type in
    which the faster car brakes most often; of the other two, **Caution** has the smaller relative speed and
    **Yielding** is the other (whether one car then slows or waits while the other proceeds is checked, not
    assumed: ``idenet analyze``). ``signature["margins"]`` gives, for each decision, how far apart the
    deciding signatures are (a share of the larger); below :data:`NAME_MARGIN` the names are not stable. A
    type that never wins a window step gets no signature and is named last.
    """
    C = preds.p_what.shape[1]
    if len(TYPE_NAMES) != C:
        return [f"type_{c}" for c in range(C)], {}
    steps = window_steps(preds, predicted_windows(preds))
    per_step = step_signature(samples)
    top = preds.p_what[steps].argmax(axis=1) if len(steps) else np.zeros(0, dtype=np.int64)
    means = {
        key: np.array([values[steps][top == c].mean() if (top == c).any() else np.nan for c in range(C)])
        for key, values in per_step.items()
    }
    brakes = np.nan_to_num(means["fast_brakes"], nan=-np.inf)
    noticing = int(np.argmax(brakes))
    rest = [c for c in range(C) if c != noticing]
    rel = np.nan_to_num(means["rel_speed_mps"], nan=np.inf)
    caution = min(rest, key=lambda c: rel[c])
    yielding = next(c for c in rest if c != caution)
    names = [""] * C
    names[yielding], names[caution], names[noticing] = "Yielding", "Caution", "Noticing"

    def margin(big: float, small: float) -> float | None:
        return float((big - small) / big) if np.isfinite(big) and np.isfinite(small) and big > 0 else None

    signature: dict = {
        names[c]: {key: _finite(means[key][c]) for key in SIGNATURES} | {"steps": int((top == c).sum())}
        for c in range(C)
    }
    signature["margins"] = {
        "noticing_fast_brakes": margin(brakes[noticing], max(brakes[c] for c in rest)),
        "caution_rel_speed": margin(rel[yielding], rel[caution]),
    }
    return names, signature


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def f1_score(tp: int, fp: int, fn: int) -> float | None:
    """F1 from the counts; None where there is nothing to score (no positive label and no positive call)."""
    return 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else None


def detection_metrics(labels: np.ndarray, decided: np.ndarray) -> dict:
    """Precision, recall and F1 of ``decided`` against ``labels`` (1/0; -100 left out), with the counts."""
    labelled = labels != NOT_SURE
    y, d = labels[labelled] == 1, decided[labelled]
    tp, fp, fn = int((y & d).sum()), int((~y & d).sum()), int((y & ~d).sum())
    precision = tp / (tp + fp) if tp + fp else None
    recall = tp / (tp + fn) if tp + fn else None
    return {"precision": precision, "recall": recall, "f1": f1_score(tp, fp, fn), "tp": tp, "fp": fp, "fn": fn}


def calibration_error(labels: np.ndarray, p: np.ndarray, bins: int = 10) -> dict:
    """Expected calibration error over equal-width bins of ``p`` (labelled pairs), and each bin's
    (mean p, positive rate, count)."""
    labelled = labels != NOT_SURE
    y, q = (labels[labelled] == 1).astype(np.float64), p[labelled].astype(np.float64)
    which = np.minimum((q * bins).astype(np.int64), bins - 1)
    table, ece = [], 0.0
    for b in range(bins):
        inside = which == b
        if inside.any():
            table.append((float(q[inside].mean()), float(y[inside].mean()), int(inside.sum())))
            ece += inside.mean() * abs(q[inside].mean() - y[inside].mean())
    return {"ece": float(ece) if len(y) else None, "bins": table}


def window_hits(samples, windows: list[tuple[int, int]]) -> np.ndarray:
    """Per pair, whether the predicted window has IoU > 0.6 with the labelled one (False without a label)."""
    hit = np.zeros(len(samples), dtype=bool)
    positives = np.flatnonzero((samples.whether == 1) & (samples.when_start >= 0))
    ious = positive_ious(samples, windows)
    hit[positives] = ious > IOU_THRESHOLD
    return hit


def every_pair_metrics(samples, decided: np.ndarray, windows: list[tuple[int, int]]) -> dict:
    """The whether decision and the when windows scored on every pair (see the module docstring): pooled,
    per scenario, and per rule source (recall and when accuracy of the pairs each rule calls positive)."""

    hit = window_hits(samples, windows)
    positive = (samples.whether == 1) & (samples.when_start >= 0)

    def block(mask: np.ndarray) -> dict:
        out = detection_metrics(samples.whether[mask], decided[mask])
        out["when_iou_acc"] = float(hit[mask & positive].mean()) if (mask & positive).any() else None
        out["n_positive"] = int((mask & positive).sum())
        return out

    result = block(np.ones(len(samples), dtype=bool))
    result["scenarios"] = {str(s): block(samples.scenario == s) for s in np.unique(samples.scenario)}
    sources = {"stop": RULE_STOP, "ttc": RULE_TTC, "both": RULE_BOTH}
    result["sources"] = {}
    for name, code in sources.items():
        mask = positive & (samples.rules == code)
        result["sources"][name] = {
            "n_positive": int(mask.sum()),
            "recall": float(decided[mask].mean()) if mask.any() else None,
            "when_iou_acc": float(hit[mask].mean()) if mask.any() else None,
        }
    return result


def fit_calibration(samples, whether_logit: np.ndarray, steps: int = 500) -> tuple[float, float]:
    """Platt scaling of the whether logit [N] on ``samples`` (every pair of validation): the (scale, bias) that
    minimise the log loss of ``sigmoid(scale * logit + bias)`` over labelled pairs (Newton's method)."""
    labelled = samples.whether != NOT_SURE
    x = whether_logit[labelled].astype(np.float64)
    y = (samples.whether[labelled] == 1).astype(np.float64)
    if len(np.unique(y)) < 2:
        return 1.0, 0.0
    w = np.array([1.0, 0.0])
    X = np.stack([x, np.ones_like(x)], axis=1)
    for _ in range(steps):
        p = 1 / (1 + np.exp(-(X @ w)))
        grad = X.T @ (p - y)
        hess = (X * (p * (1 - p))[:, None]).T @ X + 1e-9 * np.eye(2)
        delta = np.linalg.solve(hess, grad)
        w -= delta
        if np.abs(delta).max() < 1e-10:
            break
    return float(w[0]), float(w[1])


#: Pairs per bin of the isotonic calibration (:func:`fit_isotonic`): enough that a bin's positive rate is
#: within a few hundredths of its truth.
ISOTONIC_BIN_PAIRS = 200


def fit_isotonic(samples, p_whether: np.ndarray, bin_pairs: int = ISOTONIC_BIN_PAIRS) -> tuple[list, list]:
    """Knots and values of the isotonic map from (Platt-calibrated) ``p_whether`` to the positive rate on
    ``samples`` (every validation pair; ``ModelConfig.whether_knots``): the labelled pairs in bins of
    ``bin_pairs`` by p, each bin's mean p and positive rate, the rates made non-decreasing by
    ``scipy.optimize.isotonic_regression`` (weighted by the bins' sizes), then a rise of 1e-6 per knot so
    that the map stays strictly increasing and a decision threshold keeps its meaning. Knots 0 and 1 close
    the range."""
    from scipy.optimize import isotonic_regression

    labelled = samples.whether != NOT_SURE
    order = np.argsort(p_whether[labelled], kind="stable")
    p = p_whether[labelled][order].astype(np.float64)
    y = (samples.whether[labelled][order] == 1).astype(np.float64)
    if len(p) < 2 * bin_pairs or len(np.unique(y)) < 2:
        return [], []
    edges = np.linspace(0, len(p), len(p) // bin_pairs + 1).round().astype(np.int64)
    sizes = np.diff(edges)
    means = np.add.reduceat(p, edges[:-1]) / sizes
    rates = isotonic_regression(np.add.reduceat(y, edges[:-1]) / sizes, weights=sizes).x
    knots = np.concatenate([[0.0], means, [1.0]])
    values = np.concatenate([[rates[0]], rates, [rates[-1]]])
    rise = 1e-6 * np.arange(len(values))
    values = values * (1 - rise[-1]) + rise  # still within [0, 1]
    keep = np.r_[True, np.diff(knots) > 0]  # equal means (a run of identical p) would divide by zero
    return knots[keep].tolist(), values[keep].tolist()


def fit_whether_calibration(samples, whether_logit: np.ndarray, isotonic_bins: int = ISOTONIC_BIN_PAIRS) -> dict:
    """The calibration of p_whether that finalize fits on every validation pair, as ``ModelConfig`` fields:
    Platt scaling of the logit (:func:`fit_calibration`), then the isotonic map of Platt's probability
    (:func:`fit_isotonic` on bins of ``isotonic_bins`` pairs; 0: Platt alone, for comparisons)."""
    scale, bias = fit_calibration(samples, whether_logit)
    fields = {"whether_scale": scale, "whether_bias": bias, "whether_knots": [], "whether_values": []}
    if isotonic_bins == 0:
        return fields
    knots, values = fit_isotonic(samples, calibrated_whether(whether_logit, fields), isotonic_bins)
    return fields | {"whether_knots": knots, "whether_values": values}


def calibrated_whether(whether_logit: np.ndarray, fields: dict) -> np.ndarray:
    """p_whether from the logit under calibration ``fields`` (:func:`fit_whether_calibration`), in float64:
    what :meth:`IDENet.calibrated` computes in the graph."""
    logit = np.asarray(whether_logit, dtype=np.float64)
    p = 1 / (1 + np.exp(-(fields["whether_scale"] * logit + fields["whether_bias"])))
    return np.interp(p, fields["whether_knots"], fields["whether_values"]) if fields["whether_knots"] else p


#: Temperatures of the type logits tried by :func:`fit_what_temperature`, and the float32 rounding a type
#: probability may show against float64 at the chosen one (the export's parity tolerance is 1e-5).
WHAT_TEMPERATURES = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 70.0, 100.0, 200.0)
WHAT_ROUNDING = 5e-6


def fit_what_temperature(model: IDENet, samples, batch_size: int = 64) -> float:
    """The smallest of :data:`WHAT_TEMPERATURES` at which the model in float32 moves no type probability on
    ``samples`` by more than :data:`WHAT_ROUNDING` from the same model in float64 (``ModelConfig.
    what_temperature``; the largest when none does). The types (argmax) are the same at every temperature."""
    import copy

    import torch

    wide = copy.deepcopy(model).double().eval()
    model.eval()
    worst = np.zeros(len(WHAT_TEMPERATURES))
    with torch.no_grad():
        for index in sequential_batches(lengths_of(samples), batch_size):
            batch = make_batch(samples, index)
            mask = batch.mask.bool()
            narrow = model.tag(batch.raw, batch.mask)["what_logits"].double()
            exact = wide.tag(batch.raw.double(), batch.mask)["what_logits"]
            for k, temperature in enumerate(WHAT_TEMPERATURES):
                moved = torch.softmax(narrow / temperature, -1) - torch.softmax(exact / temperature, -1)
                worst[k] = max(worst[k], float(moved.abs()[mask].max()) if mask.any() else 0.0)
    fine = np.flatnonzero(worst <= WHAT_ROUNDING)
    return WHAT_TEMPERATURES[int(fine[0]) if len(fine) else -1]


def fit_whether_threshold(samples, p_whether: np.ndarray) -> float:
    """The cut on (calibrated) ``p_whether`` with the best every-pair F1 on ``samples`` (validation): cuts
    0.20..0.80 by 0.01, ties to the one nearest 0.5."""
    return best_cut_near_half(
        np.arange(0.20, 0.801, 0.01), lambda cut: detection_metrics(samples.whether, p_whether > cut)["f1"] or 0.0
    )[0]


def evaluate(
    model: IDENet,
    samples,
    batch_size: int = 64,
    seed: int = 0,
    whether_from_when: bool = False,
    types: bool = True,
    preds: Predictions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """All metrics for one split: on every pair (``every_pair``, calibration), and the paper's whether/when
    figures on the balanced subset, plus (``types``) the type metrics under a second rotation. ``preds`` are
    the model's on ``samples`` if at hand (as for :func:`robustness`), else they are computed; ``progress``
    follows the passes of the network it makes (:func:`predict`)."""
    preds = preds if preds is not None else predict(model, samples, batch_size, progress=progress)
    windows = predicted_windows(preds)
    every = every_pair_metrics(samples, preds.p_whether > model.cfg.whether_threshold, windows)
    every["calibration"] = calibration_error(samples.whether, preds.p_whether)
    index = balanced_index(samples, seed)
    metrics = whether_when_metrics(
        samples.subset(index), preds.subset(index), whether_from_when, model.cfg.whether_threshold
    )
    metrics["every_pair"] = every
    if types:
        metrics.update(type_metrics(preds, predict(model, samples, batch_size, rotation_seed=seed, progress=progress)))
    return metrics


def named_shares(metrics: dict, type_names: list[str]) -> dict[str, float | None]:
    """Type shares keyed by name, in the canonical order Noticing, Yielding, Caution."""
    shares = dict(zip(type_names, metrics["type_shares"], strict=True))
    return {name: shares.get(name) for name in sorted(shares, key=_canonical)}


def _canonical(name: str) -> int:
    return TYPE_NAMES.index(name) if name in TYPE_NAMES else len(TYPE_NAMES)


#: Pair length bins (steps) of :func:`length_bins`: [0, 50), [50, 200), [200, 400), [400, inf).
LENGTH_BINS = (0, 50, 200, 400)
#: Raw features that change sign under the reflection y -> -y (idenet_infer.pairs.FEATURES: y, vy, sin psi).
MIRRORED_FEATURES = (1, 3, 5)


def length_bins(samples, decided: np.ndarray, edges: tuple[int, ...] = LENGTH_BINS) -> dict[str, dict]:
    """Whether accuracy of ``decided`` over labelled pairs in each length bin (steps), keyed ``"50-200"``,
    ``"400+"`` and so on, with the pair counts (accuracy None for an empty bin)."""
    lengths = np.diff(samples.offsets)
    labelled = samples.whether != NOT_SURE
    out = {}
    for k, lo in enumerate(edges):
        hi = edges[k + 1] if k + 1 < len(edges) else None
        inside = labelled & (lengths >= lo) & (lengths < (hi if hi is not None else np.inf))
        name = f"<{hi}" if lo == 0 else (f"{lo}+" if hi is None else f"{lo}-{hi}")
        correct = decided[inside] == (samples.whether[inside] == 1)
        out[name] = {"n": int(inside.sum()), "whether_acc": float(correct.mean()) if inside.any() else None}
    return out


def reflect(samples):
    """The mirror image of every pair (y -> -y, with vy and sin psi): the same Samples otherwise."""
    features = samples.features.copy()
    features[..., list(MIRRORED_FEATURES)] *= -1
    return replace(samples, features=features)


def mirror_agreement(preds: Predictions, preds_mirrored: Predictions, threshold: float = 0.5) -> dict:
    """How often the mirror image gets the same answer: the share of pairs with the same decision
    (``p_whether > threshold``), of pairs with the same predicted window, and of the original's window steps with
    the same argmax type."""
    decided, mirrored = preds.p_whether > threshold, preds_mirrored.p_whether > threshold
    windows, windows_m = predicted_windows(preds), predicted_windows(preds_mirrored)
    steps = window_steps(preds, windows)
    types = preds.p_what[steps].argmax(axis=1) == preds_mirrored.p_what[steps].argmax(axis=1)
    return {
        "decision_agreement": float((decided == mirrored).mean()) if len(decided) else None,
        "window_agreement": float(np.mean([a == b for a, b in zip(windows, windows_m, strict=True)]))
        if windows
        else None,
        "type_agreement": float(types.mean()) if len(steps) else None,
        "window_steps": len(steps),
    }


def robustness(model: IDENet, samples, preds: Predictions | None = None, batch_size: int = 64) -> dict:
    """What every-pair users meet beyond the averages: agreement with the mirror image
    (:func:`mirror_agreement`), whether accuracy by pair length (:func:`length_bins`) and the calibration
    bins of ``p_whether`` (:func:`calibration_error`). ``preds`` are the model's on ``samples`` if at hand."""
    preds = preds if preds is not None else predict(model, samples, batch_size)
    return {
        "mirror": mirror_agreement(preds, predict(model, reflect(samples), batch_size), model.cfg.whether_threshold),
        "length_bins": length_bins(samples, preds.p_whether > model.cfg.whether_threshold),
        "calibration": calibration_error(samples.whether, preds.p_whether),
    }
