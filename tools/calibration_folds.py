"""Does a calibration fitted on some recordings hold, bin by bin, on others? Two folds of the validation
recordings, each calibrated on the other.

Run from the repository root::

    python tools/calibration_folds.py --checkpoint models/idenet.pt --data cache/labels

The model's whether logit on every validation pair and on every third training recording; the validation
recordings split in two folds (alternating in sorted order, so each scenario is in both). For each fold, the
finalize step's calibration (Platt scaling, then the isotonic map: ``evaluate.fit_calibration``,
``evaluate.fit_isotonic``) fitted on the other fold alone, on the other fold plus the training third, and
on the training third alone, then scored on the fold: ECE, the largest gap between a bin's mean
probability and its positive rate over bins of at least ``--min-bin`` pairs, and every bin more than 0.05
off. Test recordings are never read. About 2 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from idenet_train.cache import DataError, load_split, resolve_cache, resolve_scenarios  # noqa: E402
from idenet_train.evaluate import calibration_error, fit_calibration, fit_isotonic  # noqa: E402

Part = tuple[np.ndarray, np.ndarray]  # (whether logit, label) per pair


def logits(checkpoint: Path, samples) -> np.ndarray:
    import torch

    from idenet_train.checkpoint import load_checkpoint
    from idenet_train.evaluate import predict

    torch.set_num_threads(1)
    model = load_checkpoint(checkpoint).model.eval()
    with torch.no_grad():
        return predict(model, samples).whether_logit.astype(np.float64)


def fit(parts: list[Part]) -> Callable[[np.ndarray], np.ndarray]:
    """The finalize step's calibration fitted on ``parts``: logit -> calibrated probability."""
    from types import SimpleNamespace

    logit = np.concatenate([p[0] for p in parts])
    labels = SimpleNamespace(whether=np.concatenate([p[1] for p in parts]))
    scale, bias = fit_calibration(labels, SimpleNamespace(whether_logit=logit))

    def platt(x: np.ndarray) -> np.ndarray:
        return 1 / (1 + np.exp(-(scale * x + bias)))

    knots, values = fit_isotonic(labels, platt(logit))
    return lambda x: np.interp(platt(x), knots, values) if knots else platt(x)


def score(calibrate: Callable[[np.ndarray], np.ndarray], part: Part, min_bin: int) -> dict:
    table = calibration_error(part[1], calibrate(part[0]))
    gaps = [abs(p - rate) for p, rate, n in table["bins"] if n >= min_bin]
    off = [(round(p, 3), round(rate, 3), n) for p, rate, n in table["bins"] if abs(p - rate) > 0.05]
    return {"ece": table["ece"], "largest_gap": max(gaps) if gaps else None, "bins_off": off}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=Path("models/idenet.pt"))
    parser.add_argument("--data", type=Path, default=Path("cache/labels"), help="label cache (idenet label)")
    parser.add_argument("--min-bin", type=int, default=100, help="pairs a bin needs to count in largest_gap")
    args = parser.parse_args(argv)
    try:
        cache = resolve_cache(args.data)
        names = resolve_scenarios(cache, None)
        val, train = load_split(cache, names, "val"), load_split(cache, names, "train")
    except (DataError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    if not args.checkpoint.is_file():
        print(f"error: {args.checkpoint}: no such checkpoint", file=sys.stderr)
        return 1
    third = set(sorted(set(zip(train.scenario, train.recording, strict=True)))[::3])
    train = train.subset(np.flatnonzero([r in third for r in zip(train.scenario, train.recording, strict=True)]))
    print(f"logits: {len(val)} validation pairs, {len(train)} training pairs", file=sys.stderr, flush=True)
    val_part, train_part = (logits(args.checkpoint, val), val.whether), (logits(args.checkpoint, train), train.whether)
    order = sorted(set(zip(val.scenario, val.recording, strict=True)))
    in_a = np.array([r in set(order[0::2]) for r in zip(val.scenario, val.recording, strict=True)])
    gap = f"largest gap (bins >= {args.min_bin} pairs)"
    print(f"| scored on | calibrated on | ECE | {gap} | bins > 0.05 off (p, rate, pairs) |")
    print("|---|---|---|---|---|")
    for name, fold in (("fold A", in_a), ("fold B", ~in_a)):
        scored = (val_part[0][fold], val_part[1][fold])
        other = (val_part[0][~fold], val_part[1][~fold])
        fits = {"the other fold": [other], "the other fold + training third": [other, train_part]}
        for label, parts in (fits | {"training third": [train_part]}).items():
            s = score(fit(parts), scored, args.min_bin)
            cells = f"{s['ece']:.4f} | {s['largest_gap']:.3f} | {s['bins_off']}"
            print(f"| {name} ({fold.sum()} pairs) | {label} | {cells} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
