"""How often a wait seen without a map is an interaction, scenario by scenario, and how models call them.

Run from the repository root::

    python tools/wait_rates.py --data cache/labels --split train --split test \\
        --checkpoint GL=runs/xfer3-GL/best.pt --checkpoint all=models/idenet.pt

A pair is a *wait* when the model's stop input flags it: one car stands longer than the stop rule's
``stop_positive_s`` while the other enters the box ahead of it (``features.stop_features``, the last of its
five; the map's stop line replaced by the box). For every scenario and split: the labelled waits and the
share of them the rules call positive: where the map's stop lines lie decides that share, which is the
precision of calling every wait, and a model that learns it from some scenarios carries it to the
others. With ``--checkpoint X=PATH`` (X a scenario, or ``all``): that model's recall on the scenario's
positive waits and the share of its negative waits it calls interacting, on the ``--split`` recordings
other than train, labelled with the scenarios the checkpoint was trained on (its own record: with or
without the row's scenario). The table is printed once every row is computed (progress on stderr), so a
data error leaves no partial table. About 1-5 minutes for train and test on the 2-core VM.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from idenet_cli.evaluate_cmd import markdown_head, markdown_row  # noqa: E402

from idenet_infer.layout import short_name  # noqa: E402
from idenet_train.cache import DataError, load_split, resolve_cache, resolve_scenarios  # noqa: E402
from idenet_train.dataset import Samples  # noqa: E402
from idenet_train.labels import NOT_SURE, POSITIVE  # noqa: E402
from tools._cli import interruptible  # noqa: E402


def waits(samples: Samples, batch_size: int = 128) -> np.ndarray:
    """Per pair: whether the stop input's 'waited' flag is set for either car at any step (computed as the
    model computes it, from the raw features, so that the count is of what the network is shown)."""
    import torch

    from idenet_train.batching import lengths_of, make_batch, sequential_batches
    from idenet_train.features import stop_features
    from idenet_train.model import ModelConfig

    horizon = ModelConfig().path_horizon_s
    flagged = np.zeros(len(samples), dtype=bool)
    with torch.no_grad():
        for index in sequential_batches(lengths_of(samples), batch_size):
            batch = make_batch(samples, index)
            raw, mask = batch.raw, batch.mask.bool()
            features = stop_features(raw[..., 0:2], raw[..., 2:4], raw[..., 4:6], mask, horizon)
            flagged[index] = (features[..., 4] > 0).flatten(1).any(dim=1).numpy()
    return flagged


def wait_row(samples: Samples, flagged: np.ndarray, decided: np.ndarray | None = None) -> dict:
    """Labelled waits, their positive share (None without waits) and, given a model's decisions, its calls
    on them."""
    labelled = flagged & (samples.whether != NOT_SURE)
    positive = labelled & (samples.whether == POSITIVE)
    share = float(positive.sum() / labelled.sum()) if labelled.any() else None
    row = {"waits": int(labelled.sum()), "positive_share": share}
    if decided is not None:
        negative = labelled & ~positive
        row["recall"] = float(decided[positive].mean()) if positive.any() else None
        row["negatives_called"] = float(decided[negative].mean()) if negative.any() else None
    return row


def decider(checkpoint: Path) -> tuple[Callable[[Samples], np.ndarray], list[str]]:
    """The checkpoint's pair decisions, as the evaluation's network row makes them (``baselines.network``;
    the model is loaded once), and the scenarios it was trained on (its ``data["scenarios"]``)."""
    import torch

    from idenet_train.baselines import network
    from idenet_train.checkpoint import load_checkpoint

    torch.set_num_threads(1)
    ckpt = load_checkpoint(checkpoint)
    model = ckpt.model.eval()

    def decide(samples: Samples) -> np.ndarray:
        with torch.no_grad():
            return network(model, samples)[0].decided

    return decide, ckpt.scenarios


def trained_label(scenario: str, trained: list[str], known: list[str]) -> str:
    """The model cell of a row of ``scenario`` scored by a model trained on ``trained`` (of the cache's
    ``known`` scenarios): whether it saw the scenario, and on what it was trained."""
    if not trained:
        return "trained on unrecorded scenarios"
    if set(known) <= set(trained):
        return "trained on all"
    on = ", ".join(short_name(s) for s in trained)
    return f"trained {'with' if scenario in trained else 'without'} it (on {on})"


def _f(x: float | None) -> str:
    """A share for the table; n/a where there is none."""
    return "n/a" if x is None else f"{x:.3f}"


@interruptible()
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path("cache/labels"), help="label cache (idenet label)")
    parser.add_argument("--split", action="append", choices=("train", "val", "test"), help="repeat; default test")
    parser.add_argument("--checkpoint", action="append", default=[], metavar="X=PATH", help="X: a scenario or all")
    args = parser.parse_args(argv)
    splits = args.split or ["test"]
    try:
        cache = resolve_cache(args.data)
        scenarios = resolve_scenarios(cache, None)
        models = {}
        for item in args.checkpoint:
            name, sep, path = item.partition("=")
            if not sep or not Path(path).is_file():
                raise DataError(f"--checkpoint {item!r}: expected X=PATH of an existing checkpoint")
            models[name if name == "all" else resolve_scenarios(cache, [name])[0]] = decider(Path(path))
        lines = []  # printed once all are computed: a data error half way leaves no partial table
        for scenario in scenarios:
            for split in splits:
                samples = load_split(cache, [scenario], split)
                flagged = waits(samples)
                row = wait_row(samples, flagged)
                cells = [short_name(scenario), split, str(row["waits"]), _f(row["positive_share"])]
                lines.append(markdown_row(cells) + " | | |")  # the model's three cells empty
                for name in (scenario, "all"):
                    if name in models and split != "train":
                        decide, trained = models[name]
                        scored = wait_row(samples, flagged, decide(samples))
                        called = [_f(scored["recall"]), _f(scored["negatives_called"])]
                        lines.append(markdown_row([*cells, trained_label(scenario, trained, scenarios), *called]))
                print(f"{short_name(scenario)} {split}: {row['waits']:,} waits", file=sys.stderr, flush=True)
    except (DataError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    head = ["scenario", "split", "waits", "positive share", "model", "recall on positive waits"]
    print(markdown_head([*head, "negative waits called"]))
    for line in lines:
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
