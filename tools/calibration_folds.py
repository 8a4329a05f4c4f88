"""Does a calibration fitted on some recordings hold, bin by bin, on others? Each validation recording
calibrated without it.

Run from the repository root::

    python tools/calibration_folds.py --checkpoint models/idenet.pt --data cache/labels [--isotonic-bins N]
        [--train-every K]

The model's whether logit on every validation pair and on every third training recording. For each
validation recording, the finalize step's calibration (Platt scaling, then the isotonic map:
``evaluate.fit_whether_calibration``) is fitted without it: on the other validation
recordings, on those plus the training third, or on the training third alone (``--train-every K``: every
K-th training recording instead of every third, 1 for all of them); its pairs are then
calibrated by that fit. Pooled over all validation pairs, each calibrated by a map that never saw its
recording, and beside the in-sample fit on all of them (what finalize does): ECE, the largest gap between
a bin's mean probability and its positive rate, and every bin more than 0.05 off, over bins of at least
``--min-bin`` pairs (a smaller bin's rate is not known to 0.05). ``--isotonic-bins N`` fits the isotonic
map on bins of N pairs instead of finalize's :data:`~idenet_train.evaluate.ISOTONIC_BIN_PAIRS` (a coarser,
smoother map), 0 Platt scaling alone: does another shape of calibration hold better across recordings?
``--no-train`` leaves out the training third (the two rows that read it). With a single validation
recording there are no others to fit on: its row says so. Test recordings are never read.
About 1.2 minutes on the 2-core VM (0.5 without the training third).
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
from idenet_train.evaluate import (  # noqa: E402
    ISOTONIC_BIN_PAIRS,
    calibrated_whether,
    calibration_error,
    fit_whether_calibration,
)
from tools._cli import interruptible  # noqa: E402

Part = tuple[np.ndarray, np.ndarray]  # (whether logit, label) per pair


def load_model(checkpoint: Path):
    """The checkpoint's model, in eval mode (:class:`~idenet_train.checkpoint.CheckpointError`, a
    ``ValueError`` naming the file, for anything else)."""
    from idenet_train.checkpoint import load_checkpoint

    return load_checkpoint(checkpoint).model.eval()


def logits(model, samples) -> np.ndarray:
    """The model's whether logit on every pair of ``samples``."""
    import torch

    from idenet_train.evaluate import predict

    torch.set_num_threads(1)
    with torch.no_grad():
        return predict(model, samples).whether_logit.astype(np.float64)


def fit(parts: list[Part], isotonic_bins: int = ISOTONIC_BIN_PAIRS) -> Callable[[np.ndarray], np.ndarray]:
    """The finalize step's calibration (Platt, then the isotonic map on bins of ``isotonic_bins`` pairs; 0:
    Platt alone) fitted on ``parts``: logit -> calibrated probability."""
    from types import SimpleNamespace

    logit = np.concatenate([p[0] for p in parts])
    labels = SimpleNamespace(whether=np.concatenate([p[1] for p in parts]))
    fields = fit_whether_calibration(labels, logit, isotonic_bins)
    return lambda x: calibrated_whether(x, fields)


def score(p: np.ndarray, labels: np.ndarray, min_bin: int) -> dict:
    bins = [b for b in calibration_error(labels, p)["bins"] if b[2] >= min_bin]
    off = [(round(mean, 3), round(rate, 3), n) for mean, rate, n in bins if abs(mean - rate) > 0.05]
    gaps = [abs(mean - rate) for mean, rate, _ in bins]
    return {"ece": calibration_error(labels, p)["ece"], "largest_gap": max(gaps) if gaps else None, "bins_off": off}


def cross_fitted(val: Part, recording: np.ndarray, extra: list[Part] | None, isotonic_bins: int) -> np.ndarray | None:
    """Every validation pair calibrated by a fit without its recording (on the others, plus ``extra``;
    ``extra`` alone when there are no others to use: ``None`` for the others only, and then None where a
    single validation recording leaves no others to fit on)."""
    if extra is None and len(np.unique(recording)) < 2:
        return None
    p = np.empty(len(val[0]))
    for name in np.unique(recording):
        out = recording == name
        p[out] = fit([(val[0][~out], val[1][~out]), *(extra or [])], isotonic_bins)(val[0][out])
    return p


@interruptible()
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=Path("models/idenet.pt"))
    parser.add_argument("--data", type=Path, default=Path("cache/labels"), help="label cache (idenet label)")
    parser.add_argument("--min-bin", type=int, default=100, help="pairs a bin needs to count in largest_gap")
    parser.add_argument(
        "--isotonic-bins", type=int, default=ISOTONIC_BIN_PAIRS, help="pairs per isotonic bin; 0: Platt alone"
    )
    parser.add_argument("--no-train", action="store_true", help="leave out the rows that read the training third")
    parser.add_argument(
        "--train-every", type=int, default=3, help="read every K-th training recording (1: all of them)"
    )
    args = parser.parse_args(argv)
    if args.isotonic_bins < 0:
        print(f"error: --isotonic-bins {args.isotonic_bins}: give 0 (Platt alone) or more pairs", file=sys.stderr)
        return 1
    if args.train_every < 1:
        print(f"error: --train-every {args.train_every}: give 1 (every training recording) or more", file=sys.stderr)
        return 1
    try:
        model = load_model(args.checkpoint)  # a foreign file is refused before the data loads
        cache = resolve_cache(args.data)
        names = resolve_scenarios(cache, None)
        val, train = load_split(cache, names, "val"), load_split(cache, names, "train")
    except (DataError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    recording = np.char.add(np.char.add(val.scenario.astype(str), "/"), val.recording.astype(str))
    third = set(sorted(set(zip(train.scenario, train.recording, strict=True)))[:: args.train_every])
    train = train.subset(np.flatnonzero([r in third for r in zip(train.scenario, train.recording, strict=True)]))
    reads = "" if args.no_train else f", {len(train)} training pairs of {len(third)} recordings"
    share = "training third" if args.train_every == 3 else f"training recordings (every {args.train_every})"
    print(f"logits: {len(val)} validation pairs of {len(set(recording))} recordings{reads}", file=sys.stderr)
    bins = args.isotonic_bins
    val_part = (logits(model, val), val.whether)
    rows = {
        "all validation recordings (in-sample)": fit([val_part], bins)(val_part[0]),
        "the other validation recordings": cross_fitted(val_part, recording, None, bins),
    }
    if not args.no_train:
        train_part = (logits(model, train), train.whether)
        rows[f"the other validation recordings + {share}"] = cross_fitted(val_part, recording, [train_part], bins)
        rows[share] = fit([train_part], bins)(val_part[0])
    gap = f"largest gap (bins >= {args.min_bin} pairs)"
    print(f"| each validation recording calibrated on | ECE | {gap} | bins > 0.05 off (p, rate, pairs) |")
    print("|---|---|---|---|")
    for label, p in rows.items():
        if p is None:
            print(f"| {label} | n/a | n/a | one validation recording: no others to fit on |")
            continue
        s = score(p, val_part[1], args.min_bin)
        largest = "-" if s["largest_gap"] is None else f"{s['largest_gap']:.3f}"
        print(f"| {label} | {s['ece']:.4f} | {largest} | {s['bins_off'] or 'none'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
