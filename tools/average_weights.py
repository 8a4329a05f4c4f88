"""Average the weights of checkpoints fine-tuned from one start (a "model soup"), for selection on validation.

Run from the repository root::

    python tools/average_weights.py runs/v4-ft5/best.pt runs/v4-ft5s1/best.pt --out runs/soup2/best.pt
    idenet train --data cache/labels --out runs/soup2 --finalize

Runs that share their first stage sit in one basin of the loss, where the mean of their weights can score
better than either. The average keeps the first checkpoint's configuration, type names and validation
metrics; its calibration, when offset, type temperature and those metrics are stale until ``--finalize``
refits and rescores them on validation, so what marks a finished run (and its epoch and time) is dropped.
The checkpoints must have one architecture, one model configuration and frame interval (but for what the
finalize step refits: :data:`~idenet_train.model.FITTED_AFTER_TRAINING`) and name their types in one order
(a what head whose types came out permuted would be averaged across types). ``--out`` must be a new ``.pt``
file, none of the inputs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from idenet_cli._options import check_not_input, check_writable  # noqa: E402

from idenet_train.checkpoint import Checkpoint, load_checkpoint, save_checkpoint  # noqa: E402
from idenet_train.model import FITTED_AFTER_TRAINING  # noqa: E402
from tools._cli import interruptible  # noqa: E402


def config_difference(first: Checkpoint, other: Checkpoint) -> tuple[str, object, object] | None:
    """The first field of the model configuration (those the finalize step refits aside:
    :data:`~idenet_train.model.FITTED_AFTER_TRAINING`), or the frame interval, in which ``other`` differs from
    ``first``: (field, other's value, first's value); None where they agree."""
    a, b = first.config.to_dict(), other.config.to_dict()
    for key in sorted(set(a) | set(b)):
        if key not in FITTED_AFTER_TRAINING and a.get(key) != b.get(key):
            return f"model config {key}", b.get(key), a.get(key)
    if first.frame_interval_ms != other.frame_interval_ms:
        return "frame_interval_ms", other.frame_interval_ms, first.frame_interval_ms
    return None


def average(paths: list[Path]) -> Checkpoint:
    """The first checkpoint with every floating-point weight replaced by the mean over ``paths``."""
    checkpoints = [load_checkpoint(p) for p in paths]
    first = checkpoints[0]
    states = [c.model.state_dict() for c in checkpoints]
    for path, c, state in zip(paths, checkpoints, states, strict=True):
        if state.keys() != states[0].keys() or any(state[k].shape != states[0][k].shape for k in state):
            raise ValueError(f"{path}: another architecture than {paths[0]}")
        if c.type_names != first.type_names:
            raise ValueError(f"{path}: types {c.type_names}, {paths[0]}: {first.type_names}; not averaged")
        differs = config_difference(first, c)
        if differs is not None:
            field, theirs, mine = differs
            raise ValueError(f"{path}: {field} {theirs!r}, {paths[0]}: {mine!r}; not averaged")
    mean = {
        k: (sum(s[k].double() for s in states) / len(states)).to(v.dtype) if v.is_floating_point() else v
        for k, v in states[0].items()
    }
    first.model.load_state_dict(mean)
    first.data = {**first.data, "init": " + ".join(map(str, paths))}
    stale = ("val_before_offset", "best_epoch", "train_seconds")  # a finished run's marks (train.finalized)
    first.metrics = {k: v for k, v in first.metrics.items() if k not in stale}
    return first


@interruptible("--out was not written")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", type=Path, nargs="+", help="two or more checkpoints of one architecture")
    parser.add_argument("--out", type=Path, required=True, help="the averaged checkpoint (e.g. RUN/best.pt)")
    args = parser.parse_args(argv)
    try:
        if len(args.checkpoints) < 2:
            raise ValueError("give at least two checkpoints to average")
        check_writable(args.out, "--out", (".pt",), make_folder=True)  # before the checkpoints are read
        check_not_input(args.out, "--out", args.checkpoints)
        for p in args.checkpoints:
            if not p.is_file():
                raise ValueError(f"{p}: no such checkpoint")
        soup = average(args.checkpoints)
        save_checkpoint(args.out, soup)  # atomic: an interrupted write leaves no partial file
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"{args.out}: the mean of {len(args.checkpoints)} checkpoints; refit with idenet train --finalize")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
