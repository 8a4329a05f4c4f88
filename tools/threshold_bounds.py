"""How much could a recording-level input buy? The shipped network's every-pair F1 under thresholds that
know the scenario or the recording, up to thresholds chosen on the test labels themselves.

Run from the repository root::

    python tools/threshold_bounds.py --checkpoint models/idenet.pt --data cache/labels

Issue 12's pooled target (F1 0.95) is missed on labels whose stop-rule half depends on the map. An input
that tells the network something about the recording as a whole (a stop-controlled intersection, a
roundabout whose map has no stop positions) can move its decisions only as far as shifting the threshold
per recording moves them while the ranking of pairs within the recording stays. So the test split's
F1 under five choices of threshold on ``p_whether``, from honest to oracle:

- **one threshold**, the model's own (chosen on validation by finalize);
- **per scenario, chosen on validation** (needs the scenario's name: not map-free, an upper bound of a
  scenario-level input that generalises);
- **one threshold, per scenario, per recording, chosen on test** (oracles: the best any input of that
  level could do with this network's ranking).

Every threshold but the model's own is the F1-best of 0.05, 0.06, ..., 0.95 on the pairs it is chosen
on (a group without positives calls none); the cuts chosen per scenario on validation are
printed below the table. About 40 s on the 2-core VM.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from idenet_cli.evaluate_cmd import markdown_head, markdown_row  # noqa: E402

from idenet_infer.layout import short_name  # noqa: E402
from idenet_train.cache import DataError, load_split, resolve_cache, resolve_scenarios  # noqa: E402
from idenet_train.evaluate import detection_metrics  # noqa: E402
from idenet_train.labels import POSITIVE  # noqa: E402
from tools._cli import interruptible  # noqa: E402

#: The thresholds each choice is made from.
CUTS = np.round(np.arange(0.05, 0.951, 0.01), 2)


def f1(whether: np.ndarray, decided: np.ndarray) -> float:
    """Every-pair F1 of ``interacting`` (the rules' not-sure pairs left out, as ``idenet evaluate``); 0 where
    it is undefined (no positive and no call)."""
    return float(detection_metrics(whether, decided)["f1"] or 0.0)


def best_cut(whether: np.ndarray, p: np.ndarray) -> float:
    """The threshold of :data:`CUTS` with the best F1 on these pairs (the lowest on ties); inf (call none)
    where none of them is positive, since any call there is only a false positive of the pooled score."""
    if not (whether == POSITIVE).any():
        return float("inf")
    return float(CUTS[int(np.argmax([f1(whether, p > cut) for cut in CUTS]))])


def group_cuts(whether: np.ndarray, p: np.ndarray, groups: np.ndarray) -> dict[str, float]:
    """Each group's F1-best threshold on its own pairs."""
    return {str(g): best_cut(whether[groups == g], p[groups == g]) for g in np.unique(groups)}


def grouped_decisions(p: np.ndarray, groups: np.ndarray, cuts: dict[str, float]) -> np.ndarray:
    """Decisions with one threshold per group (``cuts``; a group without one gets none called)."""
    limit = np.array([cuts.get(str(g), np.inf) for g in groups])
    return p > limit


@interruptible()
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=REPO / "models" / "idenet.pt")
    parser.add_argument("--data", type=Path, default=Path("cache/labels"), help="label cache (idenet label)")
    args = parser.parse_args(argv)
    try:
        import torch

        from idenet_train.baselines import predict
        from idenet_train.checkpoint import load_checkpoint

        cache = resolve_cache(args.data)
        scenarios = resolve_scenarios(cache, None)
        torch.set_num_threads(1)
        model = load_checkpoint(args.checkpoint).model.eval()
        splits = {}
        for split in ("val", "test"):
            samples = load_split(cache, scenarios, split)
            with torch.no_grad():
                splits[split] = samples, predict(model, samples).p_whether
    except (DataError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    (val, p_val), (test, p) = splits["val"], splits["test"]
    y = test.whether
    recording = np.char.add(np.char.add(test.scenario.astype(str), "/"), test.recording.astype(str))
    val_cuts = group_cuts(val.whether, p_val, val.scenario)
    rows = {
        "one threshold, the model's (validation)": p > model.cfg.whether_threshold,
        "per scenario, chosen on validation": grouped_decisions(p, test.scenario, val_cuts),
        "one threshold, chosen on test (oracle)": p > best_cut(y, p),
        "per scenario, chosen on test (oracle)": grouped_decisions(p, test.scenario, group_cuts(y, p, test.scenario)),
        "per recording, chosen on test (oracle)": grouped_decisions(p, recording, group_cuts(y, p, recording)),
    }
    names = sorted(set(test.scenario))
    print(f"test: {len(test):,} pairs, {len(set(recording))} recordings; {args.checkpoint}")
    print()
    print(markdown_head(["thresholds", "F1", *(f"F1 {short_name(s)}" for s in names)]))
    for label, decided in rows.items():
        cells = [f"{f1(y[test.scenario == s], decided[test.scenario == s]):.3f}" for s in names]
        print(markdown_row([label, f"**{f1(y, decided):.3f}**", *cells]))
    print()
    chosen = ", ".join(f"{short_name(s)} {cut:.2f}" for s, cut in val_cuts.items())
    print(f"model's threshold {model.cfg.whether_threshold:.2f}; per scenario on validation: {chosen}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
